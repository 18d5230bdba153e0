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
    spacing ε (mean nearest-neighbour distance): 0.00178733
    connected components: 3 of the symmetrised 10-nearest-neighbour graph (sizes 239674, 978, 755)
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
                             f"(default {DEFAULT_NEIGHBORS})")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def summarize(cloud, *, neighbors: int = DEFAULT_NEIGHBORS) -> dict:
    """The facts ``pcshape info`` prints, as a JSON-ready dict."""
    import warnings

    import numpy as np

    from .. import memory
    from ..cloud import distinct_spacing
    from ..graph import knn_component_sizes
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
    eps_unit = distinct_spacing(unit)
    eps: float | None = None if eps_unit is None else eps_unit * size
    k = int(min(neighbors, n - 1))
    sizes = knn_component_sizes(unit, k) if k >= 1 else np.array([n])
    if size > HUGE:
        merged = n_unique - len(np.unique(unit, axis=0))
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
        "spacing": eps,
        "components": int(len(sizes)),
        "component_sizes": sorted((int(s) for s in sizes), reverse=True),
        "component_graph": f"symmetrised {k}-nearest-neighbour graph",
        "fields": extras,
    }


# past this bounding-box size, squared distances in the file's units overflow float64
HUGE = 1e150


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
        "spacing ε (mean nearest-neighbour distance): "
        + (_fmt(s["spacing"]) if s["spacing"] is not None else "undefined (all points identical)"),
    ]
    sizes = s["component_sizes"]
    shown = ", ".join(map(str, sizes[:8])) + (", ..." if len(sizes) > 8 else "")
    lines.append(f"connected components: {s['components']} of the {s['component_graph']}"
                 + (f" (sizes {shown})" if s["components"] > 1 else ""))
    lines.append("fields: " + (", ".join(s["fields"]) if s["fields"] else "none (coordinates only)"))
    print("\n".join(lines))
    stages.done()
    return 0
