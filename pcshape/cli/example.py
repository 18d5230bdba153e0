"""``pcshape example``: the whole pipeline on a built-in shape, results written to a folder.

This is what the README's first command runs on a fresh machine, so it must work from a
plain ``pip install .`` (no test extras, no data files) and finish in seconds.
"""
from __future__ import annotations

import argparse
import os

from ._common import Stages, drop_stale_viewer, parse_positive_int

HELP = "run the whole pipeline on a built-in shape and write every result to a folder"
EXAMPLE = """\
pcshape example -o pcshape-example
    # fused spheres: operator, eigensystem, HKS, segmentation; prints what it wrote
pcshape example -o torus-out --shape torus -n 4000 -k 150
"""

DEFAULT_SHAPE = "fused_spheres"
# measured on 2 cores (docs/cli.md): n=3000, k=100 runs the whole example in a few seconds
DEFAULT_N = 3000
DEFAULT_K = 100
DEFAULT_TIMES = 8
# pcshape.datasets.names(), spelt out so that --help does not import NumPy (a test keeps them equal)
SHAPES = ("fused_spheres", "sphere", "fibonacci_sphere", "torus", "ball_and_cube", "cube",
          "capped_cylinder", "mechanical_part", "square_grid")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", metavar="OUTDIR", default="pcshape-example",
                        help="folder for the results (created; existing results replaced "
                             "atomically; default pcshape-example)")
    parser.add_argument("--shape", choices=SHAPES, default=DEFAULT_SHAPE,
                        help=f"built-in shape from pcshape.datasets (default {DEFAULT_SHAPE})")
    parser.add_argument("-n", type=parse_positive_int, default=DEFAULT_N,
                        help=f"number of points (default {DEFAULT_N})")
    parser.add_argument("-k", type=parse_positive_int, default=DEFAULT_K,
                        help=f"number of eigenpairs (default {DEFAULT_K})")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")


def make_shape(name: str, n: int, seed: int):
    """The built-in shape ``name`` with ``n`` points, as a PointCloud."""
    from .. import datasets
    from ..cloud import PointCloud
    from ..errors import InputError

    if n < 50:
        raise InputError(f"-n {n}: the example needs at least 50 points")
    shape = datasets.load(name, n=n, seed=seed)
    return shape if isinstance(shape, PointCloud) else PointCloud.from_points(shape)


def run(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from ..errors import InputError
    from ..io.atomic import atomic_outputs, atomic_write
    from ._common import colorize
    from .hks import compute, hks_fields

    stages = Stages(args)
    outdir = os.fspath(args.output)
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise InputError("exists and is not a folder", outdir)
    with stages.stage("shape"):
        cloud = make_shape(args.shape, args.n, args.seed)
    op, eig, times, h = compute(cloud, k=args.k, n_times=DEFAULT_TIMES, stages=stages)
    labels, point_types, summary = _segment(op, eig, stages)
    written: list[tuple[str, str]] = []

    def path(name: str) -> str:
        return os.path.join(outdir, name)

    # the six files describe one run: written to temporaries and renamed together at the end,
    # so an interruption, a full disk or a failing picture leaves the previous run's set
    # whole (they were written in three steps: a Ctrl-C after the HKS left the new hks.ply
    # beside the old labels, which pcshape view then combined)
    with atomic_outputs():
        with stages.stage("write"):
            os.makedirs(outdir, exist_ok=True)
            cloud.__class__(cloud.points, colors=colorize(h[:, 0])).write(
                path("hks.ply"), **hks_fields(times, h))
            written.append(("hks.ply", f"{len(cloud)} points, HKS at {len(times)} times "
                                       "(properties hks_t...), coloured by the smallest t"))
            with atomic_write(path("eigenvalues.txt"), "w") as fh:
                fh.write(f"# {eig.k} smallest eigenvalues of L phi = lambda M phi "
                         f"({op.method} operator, {len(cloud)} points of {args.shape}, "
                         "unit box)\n")
                np.savetxt(fh, eig.values, fmt="%.10g")
            written.append(("eigenvalues.txt", f"{eig.k} eigenvalues, ascending"))
            with atomic_write(path("labels.txt"), "w") as fh:
                np.savetxt(fh, labels, fmt="%d")
            from ..plot import label_rgb8

            palette = label_rgb8(labels)  # the pictures' and the viewer's colours
            # the properties pcshape segment's PLY has, so one reader serves both
            fields = {"segment": labels.astype(np.int32)}
            if point_types is not None:
                fields["type"] = point_types.astype(np.int32)
            cloud.__class__(cloud.points, colors=palette).write(path("segmented.ply"), **fields)
            with atomic_write(path("segments.json"), "w") as fh:
                json.dump(summary, fh, indent=2)
                fh.write("\n")
        written.append(("labels.txt", f"segment label of each point "
                                      f"({summary['n_segments']} segments)"))
        written.append(("segmented.ply", "the points coloured by segment (properties "
                                         "'segment' and 'type')"))
        written.append(("segments.json", "segment sizes, peaks, types and parameters (the "
                                         "layout of pcshape segment's)"))
        with stages.stage("picture"):
            from ..plot import plot_panels

            plot_panels([(cloud, h[:, 0], f"HKS, t = {times[0]:.3g}"),
                         (cloud, labels, f"{summary['n_segments']} segments")],
                        clip=1, up="z", view=(20, 70), path=path("example.png"))
        written.append(("example.png", "picture of the HKS and the segments "
                                       "(pcshape view OUTDIR: an interactive one)"))

    drop_stale_viewer(outdir, stages)
    stages.note(f"pcshape example: {args.shape}, {len(cloud)} points, k = {eig.k}; "
                f"results in {os.path.abspath(outdir)}/")
    width = max(len(name) for name, _ in written)
    for name, what in written:
        stages.note(f"  {name:<{width}}  {what}")
    stages.done()
    return 0


def _segment(op, eig, stages):
    """Persistence segmentation of the HKS (automatic τ), segments grouped into types."""
    import json

    import numpy as np

    from ..segmentation.pipeline import segment

    with stages.stage("segmentation"):
        seg = segment(op.points, op=op, eig=eig, types="auto")
    from .segment import segments_summary

    labels = np.asarray(seg.labels, dtype=np.int64)
    types = seg.params.get("types")
    # the layout of pcshape segment's segments.json, so one reader serves both
    summary = {"n_points": int(len(labels)),
               **segments_summary(seg, types, np.arange(len(labels)))}
    return (labels, None if types is None else np.asarray(types.point_types),
            json.loads(json.dumps(summary, default=_jsonable)))


def _jsonable(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
