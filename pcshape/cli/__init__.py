"""The ``pcshape`` command line: a thin layer over the library.

Each subcommand lives in its own module of this package and exposes ``HELP``
(one line), ``EXAMPLE`` (a worked example shown by ``--help``), ``add_arguments(parser)``
and ``run(args) -> int``. Heavy imports happen inside ``run`` so start-up stays fast.

Exit status: 0 success, 2 bad input (``pcshape: error: FILE: what is wrong``), 1 failure.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

# subcommand -> module in this package; a module that is absent is simply not offered yet
COMMANDS: dict[str, str] = {
    "example": ".example",
    "info": ".info",
    "hks": ".hks",
    "segment": ".segment",
    "edges": ".edges",
    "index": ".index",
    "query": ".query",
    "view": ".view",
}


def _load_commands() -> dict[str, object]:
    modules = {}
    for name, mod in COMMANDS.items():
        try:
            modules[name] = importlib.import_module(mod, __name__)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith(__name__):
                continue  # that command is not built yet
            raise
    return modules


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    from ._common import add_common_arguments

    parser = argparse.ArgumentParser(
        prog="pcshape",
        description="Shape analysis of 3D point clouds without meshing (SPCL, heat signatures, "
                    "segmentation, retrieval).",
        epilog="Run 'pcshape COMMAND --help' for a worked example of each command.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"pcshape {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = _load_commands()
    for name, module in modules.items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP,
                           epilog="example:\n  " + module.EXAMPLE.strip().replace("\n", "\n  "),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        add_common_arguments(p)
        module.add_arguments(p)
    return parser, modules


def main(argv: Sequence[str] | None = None) -> int:
    from ._common import run_command

    parser, modules = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    return run_command(modules[args.command], args)
