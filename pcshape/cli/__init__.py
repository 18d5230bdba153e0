"""The ``pcshape`` command line: a thin layer over the library.

Each subcommand lives in its own module of this package and exposes ``HELP``
(one line), ``EXAMPLE`` (a worked example shown by ``--help``), ``add_arguments(parser)``
and ``run(args) -> int``. Heavy imports happen inside ``run`` so start-up stays fast.

Exit status: 0 success, 2 bad input (``pcshape: error: FILE: what is wrong``), 1 failure;
interrupted: 130 (Ctrl-C), 143 (SIGTERM: ``timeout``, ``kill``, SLURM, ``docker stop``), 129
(SIGHUP), each after one line ``pcshape: error: interrupted`` and the removal of the
command's temporary files.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import re
import signal
import sys
import threading
from typing import Iterator, Sequence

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
            _unavailable(name, exc)
        except Exception as exc:  # one broken command must not take the others down
            _unavailable(name, exc)
    return modules


def _unavailable(name: str, exc: BaseException) -> None:
    print(f"pcshape: warning: command {name!r} is unavailable ({type(exc).__name__}: {exc})",
          file=sys.stderr)


def build_parser(argv: Sequence[str] | None = None
                 ) -> tuple[argparse.ArgumentParser, dict[str, object]]:
    """The parser and the command modules.

    With ``argv``, only the command it names gets its full set of arguments: a command's
    ``add_arguments`` may import what its defaults come from, and ``pcshape info`` must not
    pay for ``pcshape edges``'s imports (start-up time, issue 7).
    """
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
    # the top-level parser has no options that take a value: the first word is the command
    wanted = None if argv is None else next((a for a in argv if not a.startswith("-")), "")
    for name, module in modules.items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP,
                           epilog="example:\n  " + module.EXAMPLE.strip().replace("\n", "\n  "),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        if wanted is None or name == wanted:
            add_common_arguments(p)
            module.add_arguments(p)
    return parser, modules


_COMMON_FLAGS = re.compile(r"^(-v+|-q|--verbose|--quiet)$")


def _common_flags_after_command(argv: list[str]) -> list[str]:
    """``pcshape -v info x`` as ``pcshape info -v x``: -v/-q are every command's options."""
    lead = 0
    while lead < len(argv) and _COMMON_FLAGS.match(argv[lead]):
        lead += 1
    if 0 < lead < len(argv) and not argv[lead].startswith("-"):
        return [argv[lead], *argv[:lead], *argv[lead + 1:]]
    return argv


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread as Ctrl-C is.

    A KeyboardInterrupt, so that every ``except KeyboardInterrupt``/``except BaseException``
    that cleans up after Ctrl-C (temporary files, checkpoints) does the same for these."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def _termination_as_interrupt(received: list[int]) -> Iterator[None]:
    """SIGTERM/SIGHUP raise :class:`Terminated` while the command runs; handlers restored after.

    Python's default for them is to die at once, leaving full-size temporary files behind
    (up to 69 MB each, measured). Only the first signal raises: a second one while cleaning
    up must not cut the cleanup short (SIGKILL still ends the process)."""
    names = [n for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n)]
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set in the main thread (main() called elsewhere)
        return

    def handler(signum, frame):
        received.append(signum)
        if len(received) == 1:
            raise Terminated(signum)

    previous = {}
    try:
        for name in names:
            num = getattr(signal, name)
            if signal.getsignal(num) == signal.SIG_IGN:
                continue  # nohup, `trap '' TERM`: the caller asked for the signal to be ignored
            previous[num] = signal.signal(num, handler)
        yield
    finally:
        for num, old in previous.items():
            signal.signal(num, old)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pcshape`` console script; returns the exit status."""
    received: list[int] = []
    try:
        with _termination_as_interrupt(received):
            status = _main(argv)
    except KeyboardInterrupt:  # a signal between the command's end and the handlers' removal
        from ._common import error

        error("interrupted")
        status = 130
    return 128 + received[0] if received else status


def _main(argv: Sequence[str] | None) -> int:
    from ._common import EXIT_FAILURE, error, run_command

    try:
        argv = _common_flags_after_command(sys.argv[1:] if argv is None else [str(a) for a in argv])
        parser, modules = build_parser(argv)
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        error("interrupted")
        return 130
    except SystemExit as exc:  # argparse: --help/--version (0) or a usage error (2, its own message)
        return exc.code if isinstance(exc.code, int) else EXIT_FAILURE
    except Exception as exc:  # a broken installation: still one line, no traceback
        error(f"cannot start: {type(exc).__name__}: {exc}")
        return EXIT_FAILURE
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    return run_command(modules[args.command], args)
