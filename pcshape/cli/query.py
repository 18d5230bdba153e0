"""``pcshape query FILE --db DB``: the closest shapes of a database, with distances."""
from __future__ import annotations

import argparse

from ._common import Stages, check_input_file, parse_positive_int

HELP = "closest shapes in a database built by 'pcshape index', with distances"
EXAMPLE = """\
pcshape query chair.ply --db shapes.npz --top 5
    # rank, distance, name and class of the 5 closest shapes (described exactly like the database)
pcshape query chair.ply --db shapes.npz --json
    # the same as one JSON object: {"query", "database", "descriptor", "shapes", "results":
    # [{"rank", "name", "distance", "label", "index"}, ...]}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="point cloud or mesh to look up")
    parser.add_argument("--db", metavar="DB", required=True, help="database (.npz) from 'pcshape index'")
    parser.add_argument("--top", type=parse_positive_int, default=5,
                        help="number of shapes to list (default 5)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object instead of the table (fields: "
                             "docs/similarity.md)")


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
        # named by the database's path, so that it is not taken for the query file's
        index.warn_if_other_code(args.db)
        descriptor = describe(path, index.build)
    try:
        result = index.query(descriptor, top=min(args.top, len(index)))
    except ValueError as exc:  # it was "pcshape: error: ValueError: ...", exit 1, naming no file
        raise InputError(f"{path} cannot be compared with this database's shapes ({exc})",
                         args.db) from None
    if args.json:
        import json

        print(json.dumps({
            "query": path, "database": args.db, "descriptor": index.kind, "shapes": len(index),
            "results": [{"rank": rank, "name": name, "distance": dist, "label": label,
                         "index": int(i)}
                        for rank, ((name, dist, label), i)
                        in enumerate(zip(result, result.indices.tolist()), 1)]},
            indent=2, ensure_ascii=False))
        stages.done()
        return 0
    names = [_shown(n) for n in result.names]
    width = max(_width(n) for n in names)
    print(f"{'rank':>4}  {'distance':>10}  {'name':<{width}}  label")
    for rank, (name, dist, label) in enumerate(zip(names, result.distances.tolist(),
                                                   result.labels), 1):
        pad = " " * (width - _width(name))  # display columns, not code points (CJK names)
        print(f"{rank:>4}  {dist:>10.5f}  {name}{pad}  {'-' if label is None else _shown(label)}")
    stages.done()
    return 0


def _shown(text: str) -> str:
    """``text`` as is when it is one plain word (printable, no white space, no leading quote,
    not ``-``, the mark of no label), else as a Python string literal (``repr``): so that
    every row splits into four fields at white space, and a name with a newline stays on its
    row (``'a\\nb.off'``)."""
    if text and text != "-" and text.isprintable() and not any(c.isspace() for c in text) \
            and text[0] not in "'\"":
        return text
    return repr(text)


def _width(text: str) -> int:
    """Terminal columns of ``text``: 2 for East Asian wide characters, 0 for combining ones."""
    import unicodedata

    return sum(0 if unicodedata.combining(c) else
               2 if unicodedata.east_asian_width(c) in "WF" else 1 for c in text)
