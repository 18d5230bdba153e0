"""``pcshape index DIR_OR_GLOB -o DB``: a shape database of many files, on Dask, resumable."""
from __future__ import annotations

import argparse
import os
import sys
import warnings

from ._common import (Stages, add_bandwidth_argument, add_operator_argument, check_output_path,
                      operator_options, parse_positive_float)

HELP = "shape database: a descriptor of every cloud/mesh file, on Dask, resumable (kill -9 safe)"
EXAMPLE = """\
pcshape index scans/ -o shapes.npz --labels classes.csv --jobs 4
    # every readable file under scans/ (meshes: 5,000 area samples), 4 local worker processes;
    # checkpoints in shapes.npz.parts/ - rerunning after a crash computes only what is missing
pcshape index 'data/**/*.ply' -o shapes.npz --scheduler tcp://10.0.0.5:8786
    # the same on the workers of a running dask.distributed scheduler
pcshape index models/ -o dna.npz --descriptor shapedna -k 200
"""

DESCRIPTORS = ("feature_vector", "shapedna", "hks_histogram", "d2")
# pcshape.similarity.pipeline.MIN_K and MIN_MESH_SAMPLES (a test checks they agree): not
# imported, which would take NumPy and the descriptors into every 'pcshape --help'
MIN_K, MIN_MESH_SAMPLES = 2, 4


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be at least 0, got {value}")
    return value


def _int_at_least(minimum: int):
    """An argparse type: a whole number >= ``minimum`` (the least build_params accepts, so
    that ``-k 1`` is a usage error, not a ValueError after the files were listed)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    return parse


def _cloud_points(text: str) -> int:
    """``--cloud-points``: 0 (every point) or a whole number >= MIN_MESH_SAMPLES."""
    value = _int_at_least(0)(text)
    if 0 < value < MIN_MESH_SAMPLES:
        raise argparse.ArgumentTypeError(f"must be 0 (every point) or at least "
                                         f"{MIN_MESH_SAMPLES}, got {value}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="DIR_OR_GLOB",
                        help="a folder (searched recursively), a quoted glob pattern, or one file")
    parser.add_argument("-o", "--output", metavar="DB", required=True,
                        help="the database to write (.npz); checkpoints go to DB.parts/ "
                             "(the path plus .parts)")
    parser.add_argument("--labels", metavar="CSV", default=None,
                        help="class labels: CSV rows 'name,label' (name with or without folder "
                             "or extension); without it, a rebuilt database keeps its labels")
    parser.add_argument("--jobs", type=_non_negative_int, default=None, metavar="N",
                        help="worker processes of the local Dask cluster (default: CPU count; "
                             "0: no Dask, compute in this process)")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="address of a running dask.distributed scheduler "
                             "(e.g. tcp://host:8786) instead of a local cluster")
    parser.add_argument("--descriptor", choices=DESCRIPTORS, default="feature_vector",
                        help="descriptor (default: feature_vector, the paper's persistent-HKS "
                             "feature vector; see docs/similarity.md)")
    parser.add_argument("-t", "--t", dest="t", type=parse_positive_float, default=None,
                        help="feature vector: HKS time of the feature points, in the units of "
                             "--scale (default 0.005, where the HKS of 100 eigenpairs has "
                             "converged; about 0.5/k for other k)")
    parser.add_argument("--scale", choices=("area", "box", "pca_box", "rms"), default=None,
                        help="feature vector and HKS histogram: the size that gives t its "
                             "meaning (default area: the shape scaled to unit area, rotation "
                             "invariant; box: the paper's axis-aligned unit box, which moves "
                             "with a rotation; docs/similarity.md)")
    add_operator_argument(parser)
    add_bandwidth_argument(parser)
    parser.add_argument("-k", type=_int_at_least(MIN_K), default=100,
                        help="eigenpairs per shape (default 100)")
    parser.add_argument("--mesh-points", choices=("area", "vertices"), default="area",
                        help="meshes: area-uniform samples (default) or their vertices")
    parser.add_argument("--mesh-samples", type=_int_at_least(MIN_MESH_SAMPLES), default=5000,
                        metavar="N",
                        help="area samples per mesh (default 5000)")
    parser.add_argument("--cloud-points", type=_cloud_points, default=5000, metavar="N",
                        help="point clouds with more points are described from a voxel "
                             "subsample of about N points, never under 2 k (default 5000, as "
                             "many as a mesh's samples; 0: every point)")
    parser.add_argument("--prune", action="store_true",
                        help="once the database is written, remove the checkpoints in "
                             "DB.parts/ it was not built from (other builds, edited or "
                             "removed files, older versions); by default they are kept")
    parser.add_argument("--strict", action="store_true",
                        help="exit with status 3 when a file was skipped (the database of the "
                             "others is written all the same; a rerun computes only what is "
                             "missing); without it, skipped files are warnings and the exit "
                             "status is 0")


def run(args: argparse.Namespace) -> int:
    from ..batch import index_files

    if operator_options(args.method, args.bandwidth) and args.descriptor == "d2":
        from ..errors import InputError

        # d2 is a distance histogram: the option would be ignored silently
        raise InputError(f"--bandwidth {args.bandwidth} applies to the spectral descriptors; "
                         "--descriptor d2 builds no operator")
    # the index records the bandwidth in its build: 'pcshape query' describes with it
    build = {"descriptor": args.descriptor, "method": args.method, "k": args.k,
             "bandwidth": args.bandwidth,
             "mesh_points": args.mesh_points, "mesh_samples": args.mesh_samples,
             "cloud_points": args.cloud_points}
    if args.t is not None:
        if args.descriptor != "feature_vector":
            from ..errors import InputError

            raise InputError(f"-t is the feature vector's HKS time; --descriptor {args.descriptor} "
                             "has no such parameter (leave -t out, or use --descriptor "
                             "feature_vector)")
        build["descriptor_params"] = {"t": args.t}
    if args.scale is not None:
        if args.descriptor not in ("feature_vector", "hks_histogram"):
            from ..errors import InputError

            raise InputError(f"--scale applies to the feature vector and the HKS histogram; "
                             f"--descriptor {args.descriptor} has no scale")
        build["descriptor_params"] = {**build.get("descriptor_params", {}), "scale": args.scale}
    from ..similarity.pipeline import build_params

    try:  # what the parser cannot check (-t above the feature vector's t_max): before any work
        build_params(**build)
    except ValueError as exc:
        from ..errors import InputError

        raise InputError(str(exc)) from None
    check_output_path(args.output, suffixes=(".npz",))
    if args.scheduler is not None and args.jobs is not None:
        from ..errors import InputError

        raise InputError("--jobs sets the local workers; with --scheduler the scheduler's "
                         "workers compute (give one or the other)")
    if os.path.exists(args.output):
        # replace an index, never a file of another kind the user happened to name
        from ..errors import InputError
        from ..similarity.index import ShapeIndex

        try:
            ShapeIndex.load(args.output)
        except InputError:
            # a damaged index of ours (its checkpoint folder beside it) is rebuilt from them
            if not os.path.isdir(args.output + ".parts"):
                raise InputError("exists and is not a pcshape shape index; not replacing it "
                                 "(remove it or name another file)", args.output) from None
    stages = Stages(args)
    bar = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = stages.progress(total=total, desc="describing")
            bar.update(done)
            progress.last = done
            return
        bar.update(done - progress.last)
        progress.last = done

    progress.last = 0

    def on_error(name: str, reason: str) -> None:
        line = " ".join(f"pcshape: warning: skipped {name}: {reason}".split())
        if hasattr(bar, "write"):  # a tqdm bar: printed above it, not onto its line
            bar.write(line, file=sys.stderr)
        else:
            print(line, file=sys.stderr)

    from ..batch import BatchError
    from ._common import EXIT_FAILURE, EXIT_PARTIAL, error

    # warnings of the run (a database that lost shapes) are shown once the bar is gone
    caught: list = []
    failure = None
    try:
        with warnings.catch_warnings(record=True) as caught:
            report = index_files(args.source, args.output, build=build, labels=args.labels,
                                 jobs=args.jobs, scheduler=args.scheduler, progress=progress,
                                 on_error=on_error, prune=args.prune)
    except BatchError as exc:  # no file described, and not only for bad input: exit 1
        failure = exc
    finally:
        if bar is not None:
            bar.close()
        for w in caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    if failure is not None:
        error(str(failure))
        return EXIT_FAILURE
    stages.note(f"{args.output}: {len(report.index)} shapes ({len(report.computed)} computed, "
                f"{len(report.reused)} from checkpoints, {len(report.failed)} skipped) "
                f"in {report.seconds:.1f} s")
    if report.kept_labels:
        stages.note(f"{args.output}: {len(report.kept_labels)} shapes keep the labels the database "
                    "it replaces gave them (--labels CSV sets all labels anew)")
    if report.restored_labels:
        shown = ", ".join(report.restored_labels[:3]) + (", ..." if len(report.restored_labels) > 3
                                                          else "")
        back = len(report.restored_labels)
        stages.note(f"{args.output}: {back} shape{'s' if back > 1 else ''} back in the database "
                    f"get{'' if back > 1 else 's'} back the label{'s' if back > 1 else ''} "
                    f"{'they' if back > 1 else 'it'} had: {shown}")
    if report.pruned:
        count = len(report.pruned)
        stages.note(f"{args.output}.parts: removed {count} checkpoint{'s' if count > 1 else ''} "
                    "the database was not built from (--prune)")
    stages.done()
    if args.strict and report.failed:
        # a script's check: the database is there, the shapes of these files are not
        total = len(report.failed) + len(report.computed) + len(report.reused)
        first = report.failed[0][0]
        error(f"{args.output}: {len(report.failed)} of {total} files skipped ({first}"
              + (", ..." if len(report.failed) > 1 else "") + "); --strict asks for every file")
        return EXIT_PARTIAL
    return 0
