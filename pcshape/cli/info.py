"""``pcshape info FILE``: what is in a point-cloud file, and whether it is usable."""
from __future__ import annotations

import argparse

from ._common import Stages, load_cloud, parse_positive_int

HELP = "summarise a point-cloud file: points, dropped points, bounding box, spacing ε, components"
EXAMPLE = """\
pcshape info ../shared/data/scans/milk_cartoon_all_small_clorox.pcd
    file: ../shared/data/scans/milk_cartoon_all_small_clorox.pcd
    points: 241407 (65793 dropped of 307200 in the file)
    bounding box: [-1.0608, -0.869233, 0.501] .. [1.15249, 0.219669, 2.063] (size 2.21329 x ...)
    spacing ε (mean nearest-neighbour distance): 0.00178733 (median 0.00142286; 2 stray ...)
    connected components: 28 of the symmetrised 10-nearest-neighbour graph without edges longer
        than 0.0133 (the SPCL kernel's reach) (sizes 239381, 978, 755, 98, 59, 30, 21, 10, ...)
    fields: colors, alpha
    pcshape: warning: ...: dropped 65793 of 307200 points with NaN/inf coordinates
pcshape info scan.ply --json          # the same facts as one JSON object
"""

DEFAULT_NEIGHBORS = 10


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # the suffixes of pcshape.io's readers, written out: importing pcshape.io (and numpy) to
    # list them would slow every command's start; tests/test_cli.py checks they agree
    parser.add_argument("file", metavar="FILE", help="point cloud or mesh (.ply .pcd .xyz .txt "
                                                     ".csv .pts .asc .npy .off .obj .stl)")
    parser.add_argument("--neighbors", type=parse_positive_int, default=DEFAULT_NEIGHBORS,
                        metavar="K",
                        help="components are those of the symmetrised K-nearest-neighbour graph "
                             "without edges longer than the SPCL kernel's reach "
                             f"(default {DEFAULT_NEIGHBORS})")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def summarize(cloud, *, neighbors: int = DEFAULT_NEIGHBORS) -> dict:
    """The facts ``pcshape info`` prints, as a JSON-ready dict."""
    import warnings

    import numpy as np

    from .. import memory
    from ..errors import PcshapeWarning

    pts = cloud.points
    n = len(pts)
    n_input = len(cloud.valid_mask) if cloud.valid_mask is not None else n
    lo, hi = cloud.bounds()
    # before the first pass over the points: np.unique(axis=0) alone sorts a copy of them.
    # n·K·48 B (the graph alone) put a 2M-point sphere at 0.96 GB; it peaked at 1.45 GB
    need = memory.info_run_bytes(n, neighbors)
    hint = "use a smaller --neighbors"
    budget = memory.memory_budget()
    if budget is not None and need > budget:
        k_fit = memory.info_neighbors_within_budget(n, budget)
        hint = (f"use --neighbors {k_fit} or fewer" if 1 <= k_fit < neighbors else
                "no --neighbors fits: summarise a smaller cloud (a crop or a subsample)")
    memory.check_budget(need, f"the {neighbors}-nearest-neighbour graph, duplicate and "
                        f"spacing passes of {n} points", hint=hint)
    n_unique = len(np.unique(pts, axis=0))
    # ε and the components are computed on the unit-box points, as every command works: in
    # the file's units, squared distances overflow past ~1e154 (the KD-tree then returns
    # neighbour n) and underflow below ~1e-154 (every distance 0)
    unit, size = _unit_box(pts, lo, hi, cloud.source)
    # one sort and one neighbour table serve the spacing and the components (a 1M-point
    # sphere sorted its points four times and built two neighbour tables)
    exact = np.unique(unit, axis=0, return_inverse=True)
    k = int(min(neighbors, n - 1))
    if k >= 1:
        from ..graph import distinct_knn

        table = distinct_knn(unit, k, exact=exact)
        sizes, reach_unit = _reach_components(unit, table)
    else:
        table, sizes, reach_unit = None, np.array([n]), None
    spacing = _spacing_summary(unit, exact, table)
    if size > HUGE:
        merged = n_unique - len(exact[0])
        warnings.warn(f"{cloud.source + ': ' if cloud.source else ''}the bounding box is "
                      f"{size:.3g} across: past {HUGE:.0e} squared distances overflow "
                      "float64, so every command works on the unit-box points"
                      + (f", where {merged} of the {n_unique} distinct points merge"
                         if merged else "")
                      + " (a corrupt file, or binary data read with the wrong type or byte "
                        "order?)", PcshapeWarning, stacklevel=2)
    extras = []
    if cloud.normals is not None:
        extras.append("normals")
    if cloud.colors is not None:
        extras.append("colors")
    extras.extend(sorted(cloud.fields))
    return {
        "file": cloud.source,
        "points": n,
        "points_in_file": n_input,
        "dropped": n_input - n,
        "duplicates": n - n_unique,
        "bbox_min": lo.tolist(),
        "bbox_max": hi.tolist(),
        "bbox_size": (hi - lo).tolist(),
        "spacing": _scaled(spacing["mean"], size),
        "spacing_median": _scaled(spacing["median"], size),
        "strays": spacing["strays"],
        "stray_factor": STRAY_FACTOR,
        "spacing_without_strays": _scaled(spacing["mean_without_strays"], size),
        "components": int(len(sizes)),
        "component_sizes": sorted((int(s) for s in sizes), reverse=True),
        "component_graph": f"symmetrised {k}-nearest-neighbour graph"
                           + (" without edges longer than the SPCL kernel's reach"
                              if reach_unit is not None else ""),
        "component_reach": _scaled(reach_unit, size),
        "fields": extras,
    }


# past this bounding-box size, squared distances in the file's units overflow float64
HUGE = 1e150

# a point whose nearest distinct neighbour is farther than this × the median nearest-neighbour
# distance is a stray: one such point at 1e4 from an 800-point unit sphere made the mean 12.5
# where the sphere's own is 0.062
STRAY_FACTOR = 10.0

def _scaled(v: float | None, size: float) -> float | None:
    """A unit-box length in the file's units (None stays None)."""
    return None if v is None else float(v) * size


def _spacing_summary(unit, exact, table) -> dict:
    """Nearest-*distinct*-neighbour statistics, per point (copies counted).

    ``mean`` is ``PointCloud.spacing()`` (ε); it is not robust, so the median, the count of
    strays (nearest neighbour > ``STRAY_FACTOR`` × the median) and the mean over the others
    come with it. All None when every point coincides. ``exact``: the points' ``np.unique``
    (rows, inverse); ``table``: their :func:`~pcshape.graph.distinct_knn` or None. Its first
    column is the nearest distinct distance, the same to the bit, unless its duplicate
    groups (points within 1e-8 of the bulk's diagonal) merged points that are not copies."""
    import numpy as np

    from ..cloud import nearest_distinct_distances

    if table is not None and len(table[1]) == len(exact[0]) and table[1].shape[1] >= 1:
        group, _, dist = table
        d, inverse = dist[:, 0], group
    else:
        d, inverse = nearest_distinct_distances(unit, exact=exact)
    if len(d) < 2:
        return {"mean": None, "median": None, "strays": 0, "mean_without_strays": None}
    per_point = d[inverse]
    median = float(np.median(per_point))
    stray = per_point > STRAY_FACTOR * median
    return {"mean": float(per_point.mean()), "median": median, "strays": int(stray.sum()),
            "mean_without_strays": float(per_point[~stray].mean()) if not stray.all() else None}


def _reach_components(unit, table):
    """Component sizes of the symmetrised k-NN graph of the distinct points (``table``,
    their :func:`~pcshape.graph.distinct_knn`) without the
    edges longer than the SPCL kernel's reach, and that reach (unit-box units; None when the
    points have no distinct neighbours).

    A k-NN graph alone joins every part of at most k points to the rest, however far (1000 +
    5 points 100 apart were one component, the operator's two). The reach is the operator's
    cut-off ``CUTOFF · KERNEL_WIDTH · ε`` with ε estimated without building it: ε is
    √(2 %-trimmed mean local area), and a disc through a point's k-th neighbour holds about
    k points' area, so the local area is π r_k² / k. On 15 clouds (random and Fibonacci
    sphere samplings, a torus, fused spheres, ball and cube, the 8 scans of
    ../shared/data/scans, the audit's two) the reach is 0.89-1.09 × the operator's; the
    operator's steep-edge cut and anisotropic widening of √t are not modelled. Copies of a
    point join its component."""
    import math

    import numpy as np

    from ..graph import component_sizes
    from ..operator.spcl import CUTOFF, KERNEL_WIDTH, sampling_area

    group, idx, dist = table
    m = len(idx)
    if m < 2:
        return np.array([len(unit)], dtype=np.int64), None
    kth = dist[:, -1]
    kth = kth[np.isfinite(kth)]  # the KD-tree's "no neighbour" is at inf
    # the operator's ε is √ of its sampling_area (a 2 %-trimmed mean local area, without
    # the gaps of far strays), read here the same way: a median undershot it by 0.6-0.8x on
    # depth scans, whose far side is sparse, and cut those into hundreds of pieces
    area = np.pi * kth ** 2 / idx.shape[1]
    reach = CUTOFF * KERNEL_WIDTH * math.sqrt(sampling_area(area))
    return component_sizes(group, idx, (idx < m) & (dist <= reach)), reach


def _unit_box(pts, lo, hi, source):
    """``pts`` in the unit box (lower corner at 0, longest side 1) and the box's longest side.

    A side that overflows float64 (points near ±1.8e308) cannot be worked with: refused."""
    import numpy as np

    from ..errors import InputError

    with np.errstate(over="ignore", invalid="ignore"):
        size = float((hi - lo).max())
    if not np.isfinite(size):
        raise InputError(f"the bounding box's size overflows float64 (coordinates from "
                         f"{lo.min():.3g} to {hi.max():.3g}): no distance can be computed "
                         "(a corrupt file, or binary data read with the wrong type or byte "
                         "order?)", source)
    return ((pts - lo) / size if size > 0 else np.zeros_like(pts)), size




def _fmt(v: float, digits: int = 6) -> str:
    return f"{v:.{digits}g}"


def _box_digits(lo: list[float], hi: list[float]) -> list[int]:
    """Per axis, the significant digits that show the box's extent to 4 digits.

    6 digits printed 4.2e6 ± 1.35 as ``4.2e+06 .. 4.2e+06``: a coordinate needs
    log10(|coordinate| / extent) more digits than the extent's own 4 (at least 6, at most
    17, float64's round-trip digits)."""
    import math

    out = []
    for a, b in zip(lo, hi):
        extent, top = b - a, max(abs(a), abs(b))
        if not (extent > 0 and math.isfinite(extent)) or top == 0:
            out.append(6)
            continue
        out.append(min(17, max(6, math.ceil(math.log10(top / extent)) + 4)))
    return out


def _spacing_text(s: dict) -> str:
    """ε, then the median, and the strays and the mean without them where there are any."""
    if s["spacing"] is None:
        return "undefined (all points identical)"
    text = f"{_fmt(s['spacing'])} (median {_fmt(s['spacing_median'])}"
    if s["strays"]:
        text += (f"; {s['strays']} stray point{'s' if s['strays'] > 1 else ''} with no neighbour "
                 f"within {s['stray_factor']:g} x the median"
                 + (f": without {'them' if s['strays'] > 1 else 'it'} the mean is "
                    f"{_fmt(s['spacing_without_strays'])}"
                    if s["spacing_without_strays"] is not None else ""))
    return text + ")"


def run(args: argparse.Namespace) -> int:
    stages = Stages(args)
    with stages.stage("read"):
        cloud = load_cloud(args.file)
    with stages.stage("summary"):
        s = summarize(cloud, neighbors=args.neighbors)
    if args.json:
        import json

        print(json.dumps(s, indent=2))
        stages.done()
        return 0
    digits = _box_digits(s["bbox_min"], s["bbox_max"])
    lines = [
        f"file: {s['file'] or args.file}",
        f"points: {s['points']} ({s['dropped']} dropped of {s['points_in_file']} in the file"
        + (f"; {s['duplicates']} exact duplicates" if s["duplicates"] else "") + ")",
        "bounding box: [" + ", ".join(map(_fmt, s["bbox_min"], digits)) + "] .. ["
        + ", ".join(map(_fmt, s["bbox_max"], digits)) + "] (size "
        + " x ".join(map(_fmt, s["bbox_size"])) + ")",
        "spacing ε (mean nearest-neighbour distance): " + _spacing_text(s),
    ]
    sizes = s["component_sizes"]
    shown = ", ".join(map(str, sizes[:8])) + (", ..." if len(sizes) > 8 else "")
    graph = s["component_graph"]
    if s["component_reach"] is not None:
        graph = graph.replace(" without edges longer than the SPCL kernel's reach",
                              f" without edges longer than {_fmt(s['component_reach'], 3)} "
                              "(the SPCL kernel's reach)")
    lines.append(f"connected components: {s['components']} of the {graph}"
                 + (f" (sizes {shown})" if s["components"] > 1 else ""))
    lines.append("fields: " + (", ".join(s["fields"]) if s["fields"] else "none (coordinates only)"))
    print("\n".join(lines))
    stages.done()
    return 0
