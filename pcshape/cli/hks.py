"""``pcshape hks FILE -o OUT.ply``: the operator, its eigensystem and the heat kernel signature."""
from __future__ import annotations

import argparse

from ._common import (Stages, about_file, add_bandwidth_argument, add_fast_argument,
                      add_operator_argument, beside_input_fields, check_output_path, load_cloud,
                      operator_options, parse_positive_float, parse_positive_int)

HELP = "heat kernel signature: SPCL operator, eigensystem, HKS per point, written to a PLY"
EXAMPLE = """\
pcshape hks bunny.ply -k 300 --times 15 -o bunny-hks.ply
    # 15 log-spaced t from 4 ln10/λ_max to 4 ln10/λ_1; properties hks_t…, coloured by the first
pcshape hks armadillo.obj -t 0.002 0.01 0.1 -o armadillo-hks.ply --save-eig armadillo-eig.npz
    # the paper's t values (cloud scaled into the unit box first); keeps the eigensystem
pcshape hks kinect-frame.pcd --subsample 30000 -o frame-hks.ply
    # solved on a 30,000-point voxel subsample, interpolated to every point of the frame
"""

DEFAULT_K = 300
DEFAULT_TIMES = 15


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="point cloud or mesh to analyse")
    parser.add_argument("-o", "--output", metavar="OUT.ply", required=True,
                        help="PLY to write: the points with one hks_t<t> property per t, "
                             "coloured by the first")
    parser.add_argument("-k", type=parse_positive_int, default=DEFAULT_K,
                        help=f"number of eigenpairs (default {DEFAULT_K}; clamped to what the "
                             "cloud allows, with a warning)")
    when = parser.add_mutually_exclusive_group()
    when.add_argument("-t", "--t", dest="t", type=parse_positive_float, nargs="+", metavar="T",
                      help="diffusion time(s), in the unit-box units of the paper "
                           "(unless --no-normalize)")
    when.add_argument("--times", type=parse_positive_int, metavar="N", default=None,
                      help=f"N log-spaced times over the spectrum's range (default {DEFAULT_TIMES} "
                           "when no -t is given)")
    add_operator_argument(parser)
    add_bandwidth_argument(parser)
    parser.add_argument("--scale", choices=("none", "max", "trace"), default="none",
                        help="HKS scaling: none; max (each t scaled to a maximum of 1, as the "
                             "paper plots it); trace (divided by the heat trace, Sun et al.)")
    parser.add_argument("--no-normalize", dest="normalize", action="store_false",
                        help="work in the file's own units instead of scaling into the unit "
                             "bounding box (the written coordinates are the file's either way)")
    add_fast_argument(parser)
    parser.add_argument("--subsample", type=subsample_arg, metavar="N", default=None,
                        help="solve on an N-point voxel subsample (one original point per "
                             "occupied cell) and interpolate the HKS to every point from its 4 "
                             "nearest subsample points; for clouds too large for the memory "
                             "budget (--save-eig then saves the subsample's eigensystem)")
    parser.add_argument("--save-eig", metavar="EIG.npz", default=None,
                        help="also save the eigensystem (reload with pcshape.Eigensystem.load)")
    parser.add_argument("--cache", metavar="DIR", default=None,
                        help="reuse eigensystems from (and store them in) this folder, keyed by "
                             "the operator and every parameter; default $PCSHAPE_CACHE if set. "
                             "A corrupt or foreign cache file is recomputed")
    from ..plot import add_png_argument

    add_png_argument(parser)


def subsample_arg(text: str) -> int:
    """``--subsample N``: a whole number of at least 4 (the subsample gets an operator)."""
    value = parse_positive_int(text)
    if value < 4:
        raise argparse.ArgumentTypeError(f"must be at least 4 points, got {value}")
    return value


def subsample_for(cloud, n_sub: int | None, stages: Stages):
    """``cloud.subsample(n_sub)`` (voxel) for ``--subsample``, or None for every point (no
    option, or ``n_sub`` at least the cloud's size: said in a note).

    The "subsample" stage (its ``-v`` timing) is there only when a subsample is taken:
    ``-v`` printed ``subsample: 0.00 s`` on every run without the option."""
    if n_sub is None:
        return None
    if n_sub >= len(cloud):
        stages.note(f"note: --subsample {n_sub} is not fewer than the {len(cloud)} points: "
                    "running on all of them")
        return None
    with stages.stage("subsample"):
        return cloud.subsample(n_sub, method="voxel")


def compute(cloud, *, k: int, t=None, n_times: int | None = None, method: str = "spcl",
            scale: str = "none", normalize: bool = True, stages: Stages | None = None,
            cache=None, eigen: str = "exact", subsample_option: str | None = None,
            n_full: int | None = None, bandwidth: str = "global"):
    """Operator, eigensystem and HKS of ``cloud``: returns ``(op, eig, times, hks (n, len(t)))``.

    Shared by ``pcshape hks`` and ``pcshape example`` so that both run exactly one code path.
    ``bandwidth``: the SPCL's kernel width (``--bandwidth``; "local" and "auto" only with
    the SPCL).
    ``subsample_option``: the command's subsampling option, named by the memory refusal.
    ``n_full``: the points of the whole cloud when ``cloud`` may be its subsample: the memory
    check then also counts the interpolation to every point (and the suggested subsample
    leaves room for it).
    """
    import contextlib

    import numpy as np

    from .. import eigensystem, hks, hks_times, laplacian
    from ..signatures import check_times

    from ..memory import check_run_budget

    stage = stages.stage if stages is not None else (lambda name: contextlib.nullcontext(None))
    n = len(cloud)
    k_used = min(k, n - 1)
    # refuse before minutes of operator building: the k eigenvectors plus the Lanczos basis
    # (about 2k vectors) are the largest allocation of the run
    check_run_budget(n, k_used, fast=eigen == "fast", subsample_option=subsample_option,
                     n_full=n_full, command="hks" if n_full is not None else None)
    work = cloud.normalized() if normalize else cloud
    with stage("operator"):
        op = laplacian(work, method=method, **operator_options(method, bandwidth))
    with stage("eigensystem") as report:
        eig = eigensystem(op, k=k, method=eigen, progress=report, cache=cache)
    if t is None:
        times = np.asarray(hks_times(eig, n_times or DEFAULT_TIMES), dtype=np.float64)
    else:
        times = np.asarray(t, dtype=np.float64)
        check_times(eig, times)
    with stage("hks"):
        # the times are hks_times' or were checked above (check_times): not warned twice
        h = np.asarray(hks(eig, times, scale=None if scale == "none" else scale, check=False),
                       dtype=np.float64).reshape(len(cloud), len(times))
    return op, eig, times, h


def hks_fields(times, h) -> dict:
    """PLY property name -> column, one per t (names stay distinct even for close t)."""
    from ._common import field_name

    names: dict = {}
    for j, t in enumerate(times):
        name = field_name("hks", float(t))
        if name in names:  # two t equal to 3 significant digits: fall back to full precision
            name = f"hks_t{float(t)!r}"
        base, copy = name, 2
        while name in names:  # the full value may be what an earlier t rounded to, or equal
            name, copy = f"{base}_{copy}", copy + 1
        names[name] = h[:, j]
    return names


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ..io.atomic import atomic_outputs
    from ._common import colorize

    stages = Stages(args)
    out = check_output_path(args.output, suffixes=(".ply",))
    if args.save_eig is not None:
        check_output_path(args.save_eig, suffixes=(".npz",))
    if args.png is not None:
        check_output_path(args.png, suffixes=(".png",))
    operator_options(args.method, args.bandwidth)  # --bandwidth local without spcl: refused now
    with stages.stage("read"):
        cloud = load_cloud(args.file)
    with about_file(args.file):
        sub = subsample_for(cloud, args.subsample, stages)
        op, eig, times, h = compute(cloud if sub is None else sub.cloud, k=args.k, t=args.t,
                                    n_times=args.times, method=args.method, scale=args.scale,
                                    normalize=args.normalize, stages=stages,
                                    cache=args.cache, eigen=args.eigen,
                                    subsample_option="--subsample", n_full=len(cloud),
                                    bandwidth=args.bandwidth)
        if sub is not None:
            from ..solvers import interpolation_matrix

            with stages.stage("interpolate"):
                # every point from its 4 nearest subsample points, inverse-squared-distance
                # weights (as the fast eigensolver extends its eigenvectors); a subsample
                # point keeps its own value. Weights are scale-free: the file's units do.
                h = interpolation_matrix(sub.cloud.points, cloud.points) @ h
    # the PLY, --save-eig's npz and --png's picture are replaced together, at the end
    with atomic_outputs():
        with stages.stage("write"):
            colored = replace(cloud, colors=colorize(h[:, 0]))
            fields = beside_input_fields(cloud, hks_fields(times, h))
            colored.write(out, **fields)
            if args.save_eig is not None:
                eig.save(args.save_eig)
        if args.png is not None:
            from ..plot import save_field_png

            with stages.stage("picture"):
                save_field_png(args, cloud, h[:, 0], title=f"HKS, t = {times[0]:.3g}",
                               label="HKS", clip=1)
    # the property names, not t formatted anew: `view` and other tools want the names, and
    # "t = 1e+06" beside a property hks_t1e06 read as two different things
    stages.note(f"wrote {out}: {len(cloud)} points, {len(times)} HKS field(s) "
                f"({', '.join(fields)}), k = {eig.k}, operator {op.method}"
                + ("" if args.bandwidth == "global" else
                   f" ({args.bandwidth} bandwidth)" if args.bandwidth == "local" else
                   f" (auto bandwidth: {op.params.get('bandwidth_used', 'global')})")
                + ("" if sub is None else
                   f"; solved on a {len(sub.index)}-point voxel subsample, interpolated"))
    if args.save_eig is not None:
        stages.note(f"wrote {args.save_eig}: {eig.k} eigenpairs"
                    + ("" if sub is None else f" of the {len(sub.index)}-point subsample"))
    if args.png is not None:
        stages.note(f"wrote {args.png}")
    stages.done()
    return 0
