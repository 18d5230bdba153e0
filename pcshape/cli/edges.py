"""``pcshape edges FILE -o OUT.ply``: sharp-edge points from the operator's normals."""
from __future__ import annotations

import argparse

from ._common import (Stages, about_file, add_operator_argument, beside_input_fields,
                      check_output_path, load_cloud, parse_positive_float)

HELP = "sharp edges: points where the SPCL normals jump by more than an angle, written to a PLY"
EXAMPLE = """\
pcshape edges fandisk.off -o fandisk-edges.ply
    # property sharp (1 on an edge), curvature (degrees); edge points red, others grey
pcshape edges part.ply --angle 45 -o part-edges.ply
    # only creases sharper than 45 degrees
pcshape edges scan.pcd --rule pairs --no-refine -o scan-edges.ply
    # a noisy scan: the rule and normals that flag the least (docs/curvature.md)
"""

EDGE_COLOR = (220, 40, 40)
OTHER_COLOR = (190, 190, 190)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..segmentation import EDGE_ANGLE, EDGE_RADIUS  # not .curvature: it imports numba

    parser.add_argument("file", metavar="FILE", help="point cloud or mesh to analyse")
    parser.add_argument("-o", "--output", metavar="OUT.ply", required=True,
                        help="PLY to write: the points with properties sharp (0/1) and "
                             "curvature (degrees: the largest normal turn among the "
                             "neighbours, jumps above --angle left out, so low on the "
                             "creases themselves), edge points coloured red")
    parser.add_argument("--angle", type=parse_positive_float, default=EDGE_ANGLE, metavar="A",
                        help=f"degrees between normals that make a sharp edge (default "
                             f"{EDGE_ANGLE:g}; must be below 90)")
    parser.add_argument("--radius", type=parse_positive_float, default=EDGE_RADIUS,
                        metavar="R", help=f"half-width of the flagged band in point spacings "
                                          f"(default {EDGE_RADIUS:g})")
    parser.add_argument("--rule", choices=("crease", "pairs"), default="crease",
                        help="crease (default): points within --radius of the estimated crease "
                             "line; pairs: points that have a neighbour within --radius whose "
                             "normal differs by more than --angle (flags less on noisy scans)")
    parser.add_argument("--no-refine", dest="refine", action="store_false",
                        help="compare the operator's own PCA normals, not the refined ones "
                             "(a wider band at creases, fewer points flagged on noisy scans)")
    add_operator_argument(parser, use=" whose normals are used (pcdl's are the SPCL's own "
                                      "PCA normals: it flags the same points, from the SPCL)")
    from ..plot import add_png_argument

    add_png_argument(parser)


def check_edges_budget(n: int, path: str) -> None:
    """Refuse (:class:`~pcshape.errors.MemoryBudgetError`) ``pcshape edges`` on ``n`` points
    over the memory budget before the operator is built: the operator's own check came after
    the neighbour search (23 s and 1.37 GB into a 1M-point run under a 1 GB budget) and named
    library parameters the command does not have."""
    from ..memory import check_budget, edges_run_bytes, largest_fitting, memory_budget
    from ..memory import EDGES_POINT_BYTES

    budget = memory_budget()
    fit = largest_fitting(EDGES_POINT_BYTES, budget) if budget is not None else 0
    way = (f"pcshape edges has no --subsample: give it at most {fit} points, e.g. a voxel "
           f"subsample written with python -c \"import pcshape; pcshape.read('{path}')"
           f".subsample({fit}).cloud.write('sub.ply')\"" if fit >= 4 else
           "no cloud fits beside the process itself")
    check_budget(edges_run_bytes(n), f"edges on {n} points (operator, normals, edge "
                 f"detection: {EDGES_POINT_BYTES / 1e3:.1f} kB per point)", hint=way)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np

    from ..errors import InputError
    from ..operator import laplacian
    from ..segmentation.curvature import curvature, sharp_edges

    if not args.angle < 90:
        raise InputError(f"--angle must be below 90 degrees, got {args.angle:g}")
    stages = Stages(args)
    out = check_output_path(args.output, suffixes=(".ply",))
    if args.png is not None:
        check_output_path(args.png, suffixes=(".png",))
    with stages.stage("read"):
        cloud = load_cloud(args.file)
    check_edges_budget(len(cloud), args.file)
    with about_file(args.file):
        with stages.stage("operator"):
            # the PCD Laplacian takes the SPCL's local geometry (normals, neighbours, ε)
            # whole and only weighs its rows differently: the same edges, built 13x faster
            # (6000-point cube 2.6 s against 33 s, 691 points flagged by both)
            op = laplacian(cloud.normalized(),
                           method="spcl" if args.method == "pcdl" else args.method)
        with stages.stage("edges"):
            sharp = sharp_edges(op, args.angle, radius=args.radius, refine=args.refine,
                                rule=args.rule)
            curv = curvature(op, edge_angle=args.angle)
    with stages.stage("write"):
        colors = np.where(sharp[:, None], np.array(EDGE_COLOR, np.uint8),
                          np.array(OTHER_COLOR, np.uint8)).astype(np.uint8)
        replace(cloud, colors=colors).write(out, **beside_input_fields(
            cloud, {"sharp": sharp.astype(np.uint8), "curvature": curv}))
    stages.note(f"wrote {out}: {len(cloud)} points, {int(sharp.sum())} on sharp edges "
                f"(angle {args.angle:g} degrees)")
    if sharp.mean() > 0.3:  # a CAD part's creases hold a few per cent of its points
        stages.note(f"note: {100 * sharp.mean():.0f}% of the points are flagged: either the "
                    f"points crowd along the creases (a CAD mesh's vertices; the band is "
                    f"{args.radius:g} spacings wide on each side) or the normals turn by more "
                    f"than {args.angle:g} degrees between neighbours almost everywhere (sensor "
                    f"noise, or a sampling too coarse for the surface's curvature); a smaller "
                    f"--radius narrows the band, a larger --angle keeps the strongest creases, "
                    f"--rule pairs --no-refine flags the least on a noisy scan")
    if args.png is not None:
        from ..plot import save_field_png

        with stages.stage("picture"):
            save_field_png(args, cloud, colors, title=f"{int(sharp.sum())} points on sharp edges "
                           f"(red; angle {args.angle:g}°)")
        stages.note(f"wrote {args.png}")
    stages.done()
    return 0
