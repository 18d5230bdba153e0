"""``pcshape segment FILE -o OUTDIR``: segment a point cloud and write labels, a PLY and a summary."""
from __future__ import annotations

import argparse
from typing import Any

from ._common import (Stages, about_file, add_bandwidth_argument, add_fast_argument,
                      add_operator_argument, beside_input_fields, check_output_path,
                      drop_stale_viewer, load_cloud, operator_options, parse_positive_float,
                      parse_positive_int)
from .hks import subsample_arg, subsample_for

HELP = "segment a point cloud (persistence of HKS maxima, heat walk or curvature) into parts"
EXAMPLE = """\
pcshape segment camel.ply --segments 7 -o camel-seg
    # camel-seg/labels.txt (one label per input point, -1 for dropped points),
    # camel-seg/segments.ply (coloured by segment), camel-seg/segments.json (sizes, peaks, τ,
    # the persistence diagram; τ, t and peak values are those of the cloud scaled into the
    # unit box, as pcshape.segment(pcshape.read("camel.ply").normalized(), n_segments=7) gives)
pcshape segment parts.pcd --auto --types auto -o parts-seg
    # number of segments at the widest relative gap of the lifespans, then segment types by
    # the minimum of the clustering balance
pcshape segment scan.xyz --tau 0.02 -t 0.001 --remove-outliers -o scan-seg
pcshape segment kinect-frame.pcd --subsample 30000 -o frame-seg
    # segments a 30,000-point voxel subsample; every point of the frame takes the label of its
    # nearest subsample point along the neighbour graph (labels.txt: one row per input row)
"""

DEFAULT_K = 300
DEFAULT_NU = 10
METHODS = ("persistence", "heatwalk", "curvature")


def _samples_arg(text: str) -> int:
    value = parse_positive_int(text)
    if value < 4:
        # the samples get an operator of their own, which needs 4 points
        raise argparse.ArgumentTypeError(f"must be at least 4 samples, got {value}")
    return value


def _types_arg(text: str):
    if text == "auto":
        return "auto"
    try:
        return parse_positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or a positive integer, got {text!r}") from None


def _tau_arg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value == value or value < 0:  # NaN or negative
        raise argparse.ArgumentTypeError(f"τ must be a number >= 0, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="point cloud (or mesh: its vertices) to segment")
    parser.add_argument("-o", "--output", metavar="OUTDIR", required=True,
                        help="folder to write labels.txt, segments.ply and segments.json into")
    parser.add_argument("--method", choices=METHODS, default="persistence",
                        help="persistence (default; the paper's Algorithm 1 on the HKS), heatwalk "
                             "or curvature")
    how = parser.add_mutually_exclusive_group()
    how.add_argument("--segments", type=parse_positive_int, metavar="K",
                     help="number of segments (τ chosen from the sorted lifespans)")
    how.add_argument("--tau", type=_tau_arg, metavar="X",
                     help="merge threshold τ (a segment survives if its lifespan > τ), in HKS "
                          "values of the cloud scaled into the unit box, as this command works "
                          "(the same τ on the file's own units gives other segments); "
                          "pcshape.segment(pcshape.read(FILE).normalized(), tau=X) gives these "
                          "segments")
    how.add_argument("--auto", action="store_true",
                     help="choose the number of segments at the widest relative lifespan gap (the default)")
    parser.add_argument("--types", type=_types_arg, metavar="auto|N", default=None,
                        help="also group segments into types: N, or auto (clustering balance)")
    parser.add_argument("-t", "--t", dest="t", type=parse_positive_float, metavar="T", default=None,
                        help="HKS diffusion time in unit-box units (default T_FACTOR/λ_1, see "
                             "docs/segmentation.md)")
    # defaults None, resolved in run(): a value the chosen method ignores is refused only if given
    parser.add_argument("-k", type=parse_positive_int, default=None,
                        help=f"number of eigenpairs (default {DEFAULT_K}; clamped to the cloud)")
    add_operator_argument(parser, "--operator")
    add_bandwidth_argument(parser)
    parser.add_argument("--nu", type=parse_positive_int, default=None,
                        help=f"persistence only: neighbours per point in the segmentation graph "
                             f"(default {DEFAULT_NU})")
    parser.add_argument("--decimate", type=_samples_arg, metavar="M", default=None,
                        help="heat walk only: run on M farthest-point samples (operator and "
                             "eigenpairs on the samples) and carry the labels back to every point; "
                             "needed above 50,000 points")
    parser.add_argument("--subsample", type=subsample_arg, metavar="N", default=None,
                        help="segment an N-point voxel subsample (one original point per occupied "
                             "cell) and give every point the label of its nearest subsample point "
                             "along the 8-nearest-neighbour graph; for clouds too large for the "
                             "memory budget (any method; not with --decimate)")
    parser.add_argument("--remove-outliers", action="store_true",
                        help="drop never-merged segments under 1%% of the points (label -1)")
    add_fast_argument(parser)
    parser.add_argument("--cache", metavar="DIR", default=None,
                        help="reuse eigensystems from (and store them in) this folder")
    from ..plot import add_png_argument

    add_png_argument(parser)


def _json_float(x: float):
    import math

    return None if not math.isfinite(x) else float(x)


def segments_summary(seg: Any, types: Any, to_input: Any) -> dict[str, Any]:
    """The ``segments.json`` record of a segmentation (``pcshape segment`` and ``pcshape
    example`` write the same layout); ``to_input`` maps point indices to input rows."""
    labels = seg.labels
    summary: dict[str, Any] = {
        "method": seg.method, "n_segments": int(seg.n_segments),
        "unassigned_points": int((labels < 0).sum()),
        "tau": _json_float(seg.params.get("tau", float("nan"))),
        "t": _json_float(seg.params.get("t", float("nan"))),
        "k": seg.params.get("k"), "operator": seg.params.get("operator"),
        # the SPCL's kernel width (null for the other operators, which have none)
        "bandwidth": seg.params.get("bandwidth"),
        "bandwidth_used": seg.params.get("bandwidth_used", seg.params.get("bandwidth")),
        # the heat walk's dissipator region (its id, or null when none formed or, with
        # "dissipator_removed": true, --remove-outliers dropped it): not a part
        **({"dissipator": (None if seg.params["dissipator"] is None
                           else int(seg.params["dissipator"])),
            **({"dissipator_removed": True} if seg.params.get("dissipator_removed") else {}),
            # the samples the walk ran on (null: every point); k is then the samples' pairs
            "decimate": seg.params.get("decimate")}
           if seg.method == "heatwalk" and "dissipator" in seg.params else {}),
        "segments": [
            {"id": i, "size": int(seg.sizes[i]), "peak": int(to_input[seg.peak[i]]),
             "peak_value": float(seg.peak_value[i]),
             **({"leaves": int(seg.leaves[i])} if seg.leaves is not None else {}),
             **({"type": int(types.segment_types[i])} if types is not None else {})}
            for i in range(seg.n_segments)],
    }
    if seg.diagram is not None:
        d = seg.diagram
        summary["diagram"] = {"births": [float(b) for b in d.births],
                              "deaths": [_json_float(x) for x in d.deaths],
                              "peaks": [int(to_input[p]) for p in d.peaks],
                              "note": "deaths null: never merged (one per connected component)"}
    if types is not None:
        summary["types"] = {"n_types": int(types.n_types),
                            "balance": [_json_float(x) for x in types.balance]}
    return summary


#: neighbours per point of the graph along which --subsample's labels reach every point
SPREAD_NEIGHBORS = 8


def spread_labels(points: Any, index: Any, sub_labels: Any) -> Any:
    """Labels of ``points[index]`` carried to every point: each point takes the label of the
    subsample point nearest to it along the symmetric ``SPREAD_NEIGHBORS``-nearest-neighbour
    graph (multi-source Dijkstra, Euclidean edge lengths), so labels do not jump across thin
    gaps; a point in a graph component without a subsample point takes the Euclidean nearest.

    ``propagate_labels`` reads only ``op.points`` and ``op.neighbors``: it gets a KD-tree's
    neighbour lists on all points (n × 8 indices, 40 MB on 241k points), not an operator,
    whose building on all points is what the subsample is there to avoid.
    """
    from types import SimpleNamespace

    import numpy as np
    from scipy.spatial import cKDTree

    from ..graph import propagate_labels

    pts = np.asarray(points, dtype=np.float64)
    kk = min(SPREAD_NEIGHBORS + 1, len(pts))
    _, nbr = cKDTree(pts).query(pts, k=kk)
    graph = SimpleNamespace(points=pts, neighbors=np.asarray(nbr, dtype=np.int64)[:, 1:])
    return np.asarray(propagate_labels(graph, np.asarray(index, dtype=np.int64),
                                       np.asarray(sub_labels, dtype=np.int64)), dtype=np.int64)


def run(args: argparse.Namespace) -> int:
    import os
    import warnings

    import numpy as np

    from .. import eigensystem, laplacian
    from ..memory import check_run_budget
    from ..segmentation.outliers import remove_small_segments
    from ..segmentation.pipeline import group_types, segment
    from ..errors import InputError, PcshapeWarning

    stages = Stages(args)
    outdir = os.fspath(args.output)
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise InputError("exists and is not a folder", outdir)
    for name in ("labels.txt", "segments.ply", "segments.json"):
        check_output_path(os.path.join(outdir, name))
    # options that the chosen method would ignore: refused before any computing
    if args.method != "persistence" and args.tau is not None:
        raise InputError(f"--tau applies to --method persistence only, not {args.method}")
    if args.method == "curvature" and args.t is not None:
        raise InputError("-t applies to --method persistence and heatwalk (the HKS), not "
                         "curvature")
    if args.method == "heatwalk" and args.segments is not None:
        raise InputError("--segments applies to --method persistence and curvature, not "
                         "heatwalk (the walk finds its own regions)")
    if args.decimate is not None and args.method != "heatwalk":
        raise InputError(f"--decimate applies to --method heatwalk only, not {args.method}")
    if args.subsample is not None and args.decimate is not None:
        raise InputError("--subsample and --decimate cannot be used together: both run the "
                         "heat walk on fewer points (--decimate: farthest-point samples, "
                         "--subsample: a voxel subsample); choose one")
    if args.nu is not None and args.method != "persistence":
        raise InputError(f"--nu applies to --method persistence only, not {args.method}")
    op_options = operator_options(args.operator, args.bandwidth, "--operator")
    if op_options and args.method == "curvature":
        # measured: a 1500-point cube's labels are the same under both bandwidths
        raise InputError(f"--bandwidth {args.bandwidth} cannot be used with --method curvature: "
                         "it reads the operator's normals and neighbours only, which the "
                         "kernel width does not change")
    # the curvature segmentation solves no eigensystem; a decimated walk solves its own, exact
    # and uncached, on the samples
    no_eig = ("--method curvature" if args.method == "curvature" else
              "--decimate" if args.decimate is not None else None)
    if no_eig is not None:
        given = [flag for flag, used in (("-k", args.k is not None and args.method == "curvature"),
                                         ("--fast", args.eigen == "fast"),
                                         ("--cache", args.cache is not None)) if used]
        if given:
            raise InputError(f"{', '.join(given)} cannot be used with {no_eig}: "
                             + ("it solves no eigensystem" if args.method == "curvature" else
                                "the walk solves its own exact eigensystem on the samples, "
                                "not cached"))
    if args.k is None:
        args.k = DEFAULT_K
    if args.nu is None:
        args.nu = DEFAULT_NU
    if args.png is not None:
        check_output_path(args.png, suffixes=(".png",))
    with stages.stage("read"):
        cloud = load_cloud(args.file)
    n = len(cloud)
    with about_file(args.file):
        sub = subsample_for(cloud, args.subsample, stages)
        base = cloud if sub is None else sub.cloud   # the points segmented
        n_work = len(base)
        if args.method == "heatwalk" and args.decimate is None:
            from ..segmentation.heatwalk import check_walk_size

            check_walk_size(n_work, min(args.k, n_work - 1),
                            advice=("run it on farthest-point samples, e.g. --decimate 10000"
                                    if sub is None else
                                    "ask for a smaller subsample, e.g. --subsample 10000"))
        work = base.normalized()
        # a decimated heat walk solves its own, small eigensystem on the samples
        need_eig = args.method == "persistence" or (args.method == "heatwalk"
                                                    and args.decimate is None)
        if need_eig:
            k_used = min(args.k, n_work - 1)
            # n_full: the labels' spreading to every point counts too (1.78 GB on 2M points)
            check_run_budget(n_work, k_used, fast=args.eigen == "fast",
                             subsample_option="--subsample", n_full=n, command="segment")
        with stages.stage("operator"):
            op = laplacian(work, method=args.operator, **op_options)
        eig = None
        if need_eig:
            with stages.stage("eigensystem") as report:
                eig = eigensystem(op, k=args.k, method=args.eigen, progress=report,
                                  cache=args.cache)
        with stages.stage("segmentation") as report:
            # each method gets only the arguments it uses: segment() refuses the others,
            # and one the CLI resolved (-k, --nu) must not pass there by equalling its default
            kwargs: dict[str, Any] = {}
            if args.method == "persistence":
                kwargs.update(eig=eig, t=args.t, n_segments=args.segments, nu=args.nu,
                              tau="auto" if args.tau is None and args.segments is None
                              else args.tau)
            elif args.method == "heatwalk":
                # rows of the kernel done in the current pass (the walk makes several)
                kwargs.update(t=args.t, progress=report)
                if args.decimate is None:
                    kwargs.update(eig=eig)
                else:  # the walk solves -k pairs on the samples itself
                    kwargs.update(decimate=args.decimate, k=args.k)
            else:
                kwargs.update(n_segments=args.segments)
            seg = segment(work, method=args.method, op=op, **kwargs)
            # methods without a merge record (heat walk, curvature): every small segment
            # counts, as remove_small_segments does (a walk on a featureless sphere left
            # 1-point regions that nothing pointed out)
            with warnings.catch_warnings():
                if not args.remove_outliers:  # only counted for the note: nothing is dropped
                    warnings.simplefilter("ignore", PcshapeWarning)
                keep, cleaned = remove_small_segments(seg)
            n_small = seg.n_segments - cleaned.n_segments
            if n_small:
                dropped = int((~keep).sum() - (seg.labels < 0).sum())
                of = "" if sub is None else " of the subsample"  # not input rows: said so
                patches = f"{n_small} segment(s) of {dropped} points{of}"
                how = (" never merged and" if seg.leaves is not None else "")
                if args.remove_outliers:
                    # --segments 6 that ends with 3 must say why
                    stages.note(f"note: --remove-outliers dropped {patches} that{how} held "
                                f"under 1% of the points each: {cleaned.n_segments} of "
                                f"{seg.n_segments} segments left")
                else:
                    stages.note(f"note: {patches}{how} hold under 1% of the points; "
                                "--remove-outliers drops them")
            if args.remove_outliers:
                seg = cleaned
            # after the outliers, on the segments written; N above their count: warned and
            # clamped, as segment(types=N) does (one helper)
            types = (group_types(seg, args.types, stacklevel=1) if args.types is not None
                     else None)

    labels = seg.labels
    point_types = None if types is None else types.point_types
    if sub is not None:
        with stages.stage("spread labels"):
            labels = spread_labels(cloud.points, sub.index, seg.labels)
            if types is not None:
                point_types = np.where(labels >= 0,
                                       types.segment_types[np.maximum(labels, 0)], -1)
    # the folders this run creates (OUTDIR and any missing parents, deepest first): removed
    # again if the run fails while they are still empty (a full disk left an empty OUTDIR)
    created = []
    probe = os.path.abspath(outdir)
    while not os.path.exists(probe):
        created.append(probe)
        probe = os.path.dirname(probe)
    try:
        _write_outputs(args, stages, outdir, cloud, sub, seg, types, labels, point_types, n)
    except BaseException:
        for folder in created:
            try:
                os.rmdir(folder)  # only ever an empty folder: never one holding anything
            except OSError:
                break
        raise
    extra = (f", {types.n_types} type{'s' if types.n_types != 1 else ''}" if types is not None
             else "")
    tau = _json_float(seg.params.get("tau", float("nan")))
    drop_stale_viewer(outdir, stages)
    stages.note(f"wrote {outdir}: {seg.n_segments} segment{'s' if seg.n_segments != 1 else ''}"
                f"{extra} of {n} points"
                + ("" if sub is None else f" (segmented on a {len(sub.index)}-point subsample)")
                + (f" (τ = {tau:.4g})" if tau is not None else ""))
    if args.png is not None:
        stages.note(f"wrote {args.png}")
    stages.done()
    return 0


def _write_outputs(args: argparse.Namespace, stages: Stages, outdir: str, cloud: Any,
                   sub: Any, seg: Any, types: Any, labels: Any, point_types: Any,
                   n: int) -> None:
    """labels.txt, segments.ply, segments.json (and --png) of ``pcshape segment``, replaced
    together: a failure while writing any of them leaves the previous run's set untouched."""
    import json
    import os
    from dataclasses import replace

    import numpy as np

    from ..io.atomic import atomic_outputs

    with stages.stage("write"):
        os.makedirs(outdir, exist_ok=True)
        input_labels = cloud.to_input_order(labels, fill=-1)
        from ..plot import label_rgb8

        colors = label_rgb8(labels)  # the pictures' and the viewer's colours
        fields = {"segment": labels.astype(np.int32)}
        if types is not None:
            fields["type"] = point_types.astype(np.int32)
        to_input = (np.arange(n) if cloud.valid_mask is None
                    else np.nonzero(np.asarray(cloud.valid_mask))[0])
        summary = {"file": os.fspath(args.file), "n_points": n,
                   "n_input_points": int(len(input_labels)),
                   **segments_summary(seg, types,
                                      to_input if sub is None else to_input[sub.index])}
        # the rows of labels.txt labelled -1, as documented: the input's invalid (NaN) rows
        # too, not only the valid points left without a segment (milk_cartoon gave 0 beside
        # 65,793 rows of -1)
        summary["unassigned_points"] = int((input_labels < 0).sum())
        if sub is not None:
            # sizes count every point; the subsample's own counts are kept beside them
            sizes = np.bincount(labels[labels >= 0], minlength=seg.n_segments)
            for entry in summary["segments"]:
                entry["subsample_size"] = entry["size"]
                entry["size"] = int(sizes[entry["id"]])
            summary["subsample"] = {
                "n_points": int(len(sub.index)), "method": "voxel",
                "voxel": float(sub.voxel), "spread_neighbors": SPREAD_NEIGHBORS,
                "note": "the segmentation ran on these input points (one per occupied cell of "
                        "side voxel, file units); every point took the label of its nearest "
                        "subsample point along the spread_neighbors-nearest-neighbour graph. "
                        "size counts every point, subsample_size the subsample's; peaks "
                        "(and diagram peaks) are input rows of subsample points"}
        # the three files describe one result: a failure while writing any of them leaves
        # the previous run's set untouched
        with atomic_outputs() as outputs:
            with open(outputs.path(os.path.join(outdir, "labels.txt")), "w") as fh:
                np.savetxt(fh, input_labels, fmt="%d")
            ply = outputs.path(os.path.join(outdir, "segments.ply"))
            replace(cloud, colors=colors).write(ply, **beside_input_fields(cloud, fields))
            with open(outputs.path(os.path.join(outdir, "segments.json")), "w") as fh:
                json.dump(summary, fh, indent=1)
            if args.png is not None:  # --png's picture belongs to the set (timed in "write")
                from ..plot import save_field_png

                save_field_png(args, cloud, labels, categorical=True, label="segment",
                               title=f"{seg.method}: {seg.n_segments} segments")
