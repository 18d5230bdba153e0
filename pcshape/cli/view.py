"""``pcshape view FILE_OR_OUTDIR -o viewer.html``: one self-contained interactive HTML viewer."""
from __future__ import annotations

import argparse

from ._common import Stages, check_output_path, parse_positive_int

HELP = "write a self-contained HTML viewer (orbit, zoom, every per-point field, point picking)"
EXAMPLE = """\
pcshape hks armadillo.obj -t 0.002 0.01 0.1 -o arm-hks.ply
pcshape view arm-hks.ply -o arm.html       # a menu of hks_t0.002, hks_t0.01, hks_t0.1, colours
pcshape view seg-out/ -o seg.html          # a folder: its PLYs + labels.txt, other tables
    # open arm.html in any browser, no network needed; arm.html#field=hks_t0.01 opens that field
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="FILE_OR_OUTDIR",
                        help="a point-cloud file (every PLY property becomes a field) or a result "
                             "folder (its PLYs plus every table with one row per point)")
    parser.add_argument("-o", "--output", metavar="OUT.html", default=None,
                        help="HTML file to write (default: FILE's name with .html, or "
                             "OUTDIR/viewer.html)")
    parser.add_argument("--field", default=None, metavar="NAME", help="field shown first")
    parser.add_argument("--title", default=None, help="title shown in the page")
    parser.add_argument("--up", choices=("x", "y", "z", "-x", "-y", "-z"), default="y",
                        help="the data's vertical axis (default y, as in most OBJ/OFF/PLY "
                             "meshes; --up=-y for a depth camera's frames, whose y points "
                             "down)")
    parser.add_argument("--max-points", type=parse_positive_int, default=None, metavar="N",
                        help="above N points show a random subsample of N (default 250000; the "
                             "page says so)")


def _default_output(source: str) -> str:
    import os

    if os.path.isdir(source):
        return os.path.join(source, "viewer.html")
    return os.path.splitext(os.path.basename(source))[0] + ".html"


def run(args: argparse.Namespace) -> int:
    import os

    from ..errors import InputError
    from ..viewer import DEFAULT_MAX_POINTS, write_viewer

    if not os.path.exists(args.source):
        raise InputError("no such file or folder", args.source)
    out = check_output_path(args.output or _default_output(args.source), suffixes=(".html", ".htm"))
    stages = Stages(args)
    with stages.stage("viewer"):
        info = write_viewer(args.source, out, initial=args.field, title=args.title, up=args.up,
                            max_points=args.max_points or DEFAULT_MAX_POINTS)
    shown = (f"{info.n_points:,} point{'s' if info.n_points != 1 else ''}"
             if info.n_shown == info.n_points
             else f"{info.n_shown:,} of {info.n_points:,} points (random subsample)")
    for note in info.notes:
        stages.note(f"  {note}")
    stages.note(f"wrote {out}: {shown}, {len(info.fields)} field(s) "
                f"({', '.join(info.fields) or 'none'}), {info.bytes / 1e6:.1f} MB")
    stages.done()
    return 0
