"""Shared command-line plumbing: error reporting, verbosity, progress display."""
from __future__ import annotations

import argparse
import contextlib
import sys
import time
import warnings
from typing import Any, Iterator

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars or notes")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="print timings per stage (-vv: tracebacks on failure)")


def error(message: str) -> None:
    print(f"pcshape: error: {message}", file=sys.stderr)


def run_command(module: Any, args: argparse.Namespace) -> int:
    """Run a subcommand, turning every failure into one line and an exit status."""
    from ..errors import InputError, MemoryBudgetError, PcshapeWarning

    def show_warning(message, category, filename, lineno, file=None, line=None):
        if not getattr(args, "quiet", False):
            print(f"pcshape: warning: {message}", file=sys.stderr)

    warnings.showwarning = show_warning
    warnings.simplefilter("default", PcshapeWarning)
    try:
        return int(module.run(args) or 0)
    except InputError as exc:
        error(str(exc))
        return EXIT_BAD_INPUT
    except MemoryBudgetError as exc:
        error(str(exc))
        return EXIT_FAILURE
    except KeyboardInterrupt:
        error("interrupted")
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a failure of ours: one line, traceback with -vv
        if getattr(args, "verbose", 0) >= 2:
            import traceback
            traceback.print_exc()
        error(f"{type(exc).__name__}: {exc}")
        return EXIT_FAILURE


class Stages:
    """Per-stage timing (printed with ``-v``) and progress bars (on a terminal, unless ``-q``)."""

    def __init__(self, args: argparse.Namespace):
        self.verbose = getattr(args, "verbose", 0)
        self.quiet = getattr(args, "quiet", False)
        self.show_progress = not self.quiet and sys.stderr.isatty()

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        if self.show_progress:
            print(f"{name}...", end="", file=sys.stderr, flush=True)
        try:
            yield
        finally:
            elapsed = time.perf_counter() - start
            if self.show_progress:
                print(f" {elapsed:.1f} s", file=sys.stderr)
            elif self.verbose:
                print(f"pcshape: {name}: {elapsed:.2f} s", file=sys.stderr)

    def progress(self, total: int | None = None, desc: str = "") -> Any:
        """A tqdm bar when on a terminal, otherwise a silent stand-in with the same API."""
        if self.show_progress:
            from tqdm import tqdm
            return tqdm(total=total, desc=desc, file=sys.stderr, leave=False)
        return _Silent()

    def note(self, message: str) -> None:
        if not self.quiet:
            print(message)


class _Silent:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> "_Silent":
        return self

    def __exit__(self, *exc: Any) -> None:
        pass

    def __call__(self, done: int, total: int | None = None) -> None:
        pass
