"""``pcshape query FILE --db DB``: the closest shapes of a database, with distances."""
from __future__ import annotations

import argparse

from ._common import Stages, check_input_file, parse_positive_int

HELP = "closest shapes in a database built by 'pcshape index', with distances"
EXAMPLE = """\
pcshape query chair.ply --db shapes.npz --top 5
    # rank, distance, name and class of the 5 closest shapes (described exactly like the database)
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="point cloud or mesh to look up")
    parser.add_argument("--db", metavar="DB", required=True, help="database (.npz) from 'pcshape index'")
    parser.add_argument("--top", type=parse_positive_int, default=5,
                        help="number of shapes to list (default 5)")


def run(args: argparse.Namespace) -> int:
    from ..similarity import ShapeIndex
    from ..similarity.pipeline import describe

    stages = Stages(args)
    path = check_input_file(args.file)
    from ..errors import InputError

    with stages.stage("database"):
        index = ShapeIndex.load(check_input_file(args.db))
    if index.build is None:
        raise InputError("this database does not record how it was built; rebuild it with "
                         "'pcshape index'", args.db)
    if len(index) == 0:  # before describing the query: nothing to compare it with
        raise InputError("the database is empty (no shapes to compare with); rebuild it with "
                         "'pcshape index'", args.db)
    with stages.stage("descriptor"):
        index.warn_if_other_code()
        descriptor = describe(path, index.build)
    try:
        result = index.query(descriptor, top=min(args.top, len(index)))
    except ValueError as exc:  # it was "pcshape: error: ValueError: ...", exit 1, naming no file
        raise InputError(f"{path} cannot be compared with this database's shapes ({exc})",
                         args.db) from None
    width = max(len(n) for n in result.names)
    print(f"{'rank':>4}  {'distance':>10}  {'name':<{width}}  label")
    for rank, (name, dist, label) in enumerate(result, 1):
        print(f"{rank:>4}  {dist:>10.5f}  {name:<{width}}  {'' if label is None else label}")
    stages.done()
    return 0
