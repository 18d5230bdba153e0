"""Shared command-line plumbing: error reporting, verbosity, progress display, input/output.

Rules every command follows (see ``docs/cli.md``):

* bad input -> one line ``pcshape: error: FILE: what is wrong`` on stderr, exit status 2;
* a single-file command's warnings name its file: ``pcshape: warning: FILE: what happened``;
* any other failure -> one line ``pcshape: error: ...``, exit status 1 (``-vv`` adds the traceback);
* progress only on a terminal (stderr is a TTY) and never with ``-q``; ``-v`` prints per-stage timings;
* every output file is written atomically (:mod:`pcshape.io.atomic`).

Nothing heavy is imported at module level: ``pcshape --help`` must stay instant.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import threading
import time
import warnings
from typing import Any, Iterator, Sequence

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2
#: ``pcshape index --strict``: the database was written, but without some of the files
EXIT_PARTIAL = 3


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("common options")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="no progress display, no notes, no summary of what was written (errors and "
                        "warnings still shown)")
    g.add_argument("-v", "--verbose", action="count", default=0,
                   help="print timings per stage (-vv: also tracebacks on failure)")
    g.add_argument("--memory-budget", metavar="SIZE", default=None,
                   help="refuse requests that would allocate more than SIZE (e.g. 4GB; "
                        "none: no limit); default: $PCSHAPE_MEMORY_BUDGET or half the "
                        "machine's memory")


def add_fast_argument(parser: argparse.ArgumentParser) -> None:
    """``--fast``: ``args.eigen`` becomes ``"fast"`` (``pcshape.eigensystem``'s method)."""
    parser.add_argument("--fast", dest="eigen", action="store_const", const="fast",
                        default="exact",
                        help="approximate eigenpairs (eigensystem method='fast'): about 3x faster "
                             "on 150,000 points, HKS correlation >= 0.99 with the exact ones; "
                             "meant for large clouds in one piece (a scan in many fragments "
                             "falls back to the exact solve after failed tries, slower than "
                             "asking for it; docs/performance.md)")


OPERATORS = ("spcl", "pcdl", "robust")


def add_operator_argument(parser: argparse.ArgumentParser, flag: str = "--method", *,
                          use: str = "") -> None:
    """The Laplace-operator choice (``args.method`` or ``args.operator``, after ``flag``).

    ``use`` says what the operator serves, where that is not the whole command's job."""
    parser.add_argument(flag, choices=OPERATORS, default="spcl",
                        help=f"Laplace operator{use} (default spcl, the paper's symmetric "
                             "point-cloud Laplacian; robust needs the extra pcshape[robust])")


BANDWIDTHS = ("global", "local", "auto")


def add_bandwidth_argument(parser: argparse.ArgumentParser) -> None:
    """``--bandwidth global|local|auto``: the SPCL's kernel width (``pcshape.spcl(bandwidth=)``)."""
    parser.add_argument("--bandwidth", choices=BANDWIDTHS, default="global",
                        help="SPCL kernel width: global (default, the paper's one width for "
                             "the whole cloud), local (each point's follows its spacing) or "
                             "auto (local where the density varies more than 4:1 between "
                             "its 1st and 99th percentiles); on unevenly sampled "
                             "clouds local keeps the fine-scale HKS close to the surface's, "
                             "not the low eigenvalues, and smooths noise less where the "
                             "sampling is dense (docs/operator.md); spcl only")


def operator_options(method: str, bandwidth: str, flag: str = "--method") -> dict[str, Any]:
    """The keyword arguments of ``pcshape.laplacian(cloud, method, ...)`` that
    ``--bandwidth`` gives: none for the default, so that every operator is built exactly as
    without the option. ``InputError`` (exit 2, one line) for ``--bandwidth local`` or
    ``auto`` with an operator other than the SPCL, which has no such setting: it would be
    ignored silently."""
    if bandwidth == "global":
        return {}
    if method != "spcl":
        from ..errors import InputError

        raise InputError(f"--bandwidth {bandwidth} applies to {flag} spcl only, not {method} "
                         "(the SPCL's kernel width)")
    return {"bandwidth": bandwidth}


def error(message: str) -> None:
    # keep it one line whatever the message holds
    message = " ".join(str(message).split())
    print(f"pcshape: error: {message}", file=sys.stderr)


def _oserror_message(exc: OSError) -> str:
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.filename is not None:
        return f"{os.fspath(exc.filename)}: {reason}"
    return reason


def _bad_cache(option: str | None) -> str | None:
    """Why the eigensystem cache folder (``--cache``, else ``PCSHAPE_CACHE``) is unusable:
    an existing entry that is not a folder; None when it is usable or not asked for."""
    from ..spectrum import CACHE_ENV

    folder = option if option is not None else os.environ.get(CACHE_ENV, "").strip() or None
    if folder is None or os.path.isdir(folder) or not os.path.lexists(folder):
        return None
    where = "--cache" if option is not None else f"{CACHE_ENV}={folder!r}"
    return (f"{where}: {folder} exists and is not a folder; the eigensystem cache "
            "is a folder: name another one, or move the file away")


def run_command(module: Any, args: argparse.Namespace) -> int:
    """Run a subcommand, turning every failure into one line and an exit status."""
    from ..errors import InputError, MemoryBudgetError, MissingDependency, PcshapeWarning

    verbose = getattr(args, "verbose", 0)

    # a single-file command's warnings name its file, as pcshape index's do ("FILE: ...")
    subject = getattr(args, "file", getattr(args, "source", None))
    if (not isinstance(subject, (str, os.PathLike)) or os.path.isdir(subject)
            or str(getattr(module, "__name__", "")).rpartition(".")[2]
            not in INPUT_NAMING_COMMANDS):
        subject = None
    subject = os.fspath(subject) if subject is not None else None
    named = [os.fspath(getattr(args, a)) for a in NAMED_ARGUMENTS
             if isinstance(getattr(args, a, None), (str, os.PathLike))]

    def show_warning(message, category, filename, lineno, file=None, line=None):
        text = name_in_message(" ".join(str(message).split()), subject, named)
        emit(f"pcshape: warning: {text}", sys.stderr)

    saved_env = os.environ.get("PCSHAPE_MEMORY_BUDGET")
    with warnings.catch_warnings():
        warnings.showwarning = show_warning
        # other libraries' warnings (numpy round-off notes, ...) mean nothing to a user of the
        # command line: shown with -v only; ours say what was cleaned or clamped, always shown
        warnings.simplefilter("default" if verbose else "ignore")
        warnings.simplefilter("always", PcshapeWarning)
        try:
            from ..memory import ENV_VAR, parse_budget

            # the option, else the environment: a bad size is a usage error before any work
            budget = getattr(args, "memory_budget", None)
            given = budget if budget is not None else os.environ.get(ENV_VAR) or None
            if given is not None:
                try:
                    parse_budget(given)
                except ValueError as exc:
                    where = "--memory-budget" if budget is not None else f"{ENV_VAR}={given!r}"
                    error(f"{where}: {exc}")
                    return EXIT_BAD_INPUT
            if budget is not None:
                os.environ[ENV_VAR] = budget
            if hasattr(args, "cache"):
                bad = _bad_cache(args.cache)
                if bad:  # found only when the cache was written, as "File exists", exit 1
                    error(bad)
                    return EXIT_BAD_INPUT
            return int(module.run(args) or 0)
        except InputError as exc:
            error(str(exc))
            return EXIT_BAD_INPUT
        except MissingDependency as exc:  # an option that needs an extra: a usage problem
            error(str(exc))
            return EXIT_BAD_INPUT
        except MemoryBudgetError as exc:
            error(_budget_message(str(exc), getattr(args, "memory_budget", None), saved_env))
            return EXIT_FAILURE
        except KeyboardInterrupt:
            error("interrupted")
            return 130
        except BrokenPipeError:
            with contextlib.suppress(Exception):
                sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the exit flush
            return EXIT_OK
        except MemoryError:
            error("out of memory; try fewer points, a smaller -k, or a lower --memory-budget "
                  "so that oversized requests are refused up front")
            return EXIT_FAILURE
        except OSError as exc:  # unwritable output folder, disk full...
            if verbose >= 2:
                import traceback
                traceback.print_exc()
            error(_oserror_message(exc))
            return EXIT_FAILURE
        except Exception as exc:  # a failure of ours: one line, traceback with -vv
            if verbose >= 2:
                import traceback
                traceback.print_exc()
            error(f"{type(exc).__name__}: {exc}")
            return EXIT_FAILURE
        finally:
            if getattr(args, "memory_budget", None) is not None:
                if saved_env is None:
                    os.environ.pop("PCSHAPE_MEMORY_BUDGET", None)
                else:
                    os.environ["PCSHAPE_MEMORY_BUDGET"] = saved_env


#: the commands whose warnings are about their one input file (``args.file``; ``view``'s
#: ``args.source`` when it is a file: a result folder's warnings name its files), and so name
#: it; ``pcshape query``'s warning about its database ("this index was built by another
#: version of pcshape") starts with the database's path, so it is left as it is
INPUT_NAMING_COMMANDS = ("info", "hks", "segment", "edges", "query", "view")

#: the command-line arguments that hold paths: a warning that starts with one of them
#: ("cache/: could not ...", "db.npz: ...") already names its file
NAMED_ARGUMENTS = ("file", "db", "output", "cache", "png", "save_eig")


def name_in_message(text: str, subject: str | None, named: Sequence[str] = ()) -> str:
    """``text`` prefixed with ``"SUBJECT: "``, the input file of a single-file command, so
    that a warning names its file and the problem on one line (``pcshape index`` gives
    ``"NAME: ..."`` the same way); as is where there is no subject, where it already starts
    with a path of the command line (``subject`` or one of ``named``, as given or absolute),
    or where it names ``subject`` anywhere (the reader's "FILE: dropped ... NaN" warning)."""
    if not subject:
        return text
    for path in (subject, *named):
        for form in {path, os.path.abspath(path)}:
            if form and text.startswith(f"{form}: "):
                return text
    import re

    # the subject as a whole word of the message: "bun0.pcd" is not named in "xbun0.pcd"
    for form in {subject, os.path.abspath(subject)}:
        if re.search(rf"(?<![\w./-]){re.escape(form)}(?![\w/-]|\.\w)", text):
            return text
    return f"{subject}: {text}"


def emit(text: str, stream: Any) -> None:
    """Print the line ``text`` to ``stream`` (a warning to stderr, a note to stdout) on a
    line of its own: a live progress line on the terminal (it ends in ``\\033[K`` with no
    newline) is cleared first and drawn again below, and a tqdm bar is cleared and
    refreshed; otherwise they came out glued, ``eigensystem... 0.0 spcshape: warning: ...``."""
    ticker = _LIVE.get("ticker")
    if ticker is not None and ticker.interject(text, stream):
        return
    tqdm_module = sys.modules.get("tqdm")
    if tqdm_module is not None and getattr(tqdm_module.tqdm, "_instances", None):
        with tqdm_module.tqdm.external_write_mode(file=stream):
            print(text, file=stream)
        return
    print(text, file=stream)


def _budget_message(message: str, option: str | None, env: str | None) -> str:
    """The refusal's way out, named after how this run's budget was set: ``pcshape.memory``
    can only suggest the environment variable, which ``--memory-budget`` overrides."""
    from ..memory import ENV_VAR

    tail = f"raise the budget with {ENV_VAR}=<size> (e.g. {ENV_VAR}=64GB)"
    if tail not in message:
        return message
    if option is not None:
        way = "raise the budget set by --memory-budget (e.g. --memory-budget 64GB)"
    elif env and env.strip():
        way = f"raise the budget set by {ENV_VAR}={env.strip()!r} (e.g. {ENV_VAR}=64GB)"
    else:
        way = ("raise the default budget (half the machine's memory) with --memory-budget "
               f"<size> or {ENV_VAR}=<size> (e.g. --memory-budget 64GB)")
    return message.replace(tail, way)


# --------------------------------------------------------------------------- input
def check_input_file(path: str | os.PathLike) -> str:
    """Fail early, with the file's name, on a path that cannot be read at all (the same
    check and words as ``pcshape.read``: :func:`pcshape.io.check_file`)."""
    from ..io import check_file

    return check_file(path)


@contextlib.contextmanager
def about_file(path: str | os.PathLike) -> Iterator[None]:
    """Name ``path`` in an :class:`InputError` raised inside that does not name a file.

    (The operator, for instance, refuses collinear points without knowing where they came
    from; the user needs to know which input was refused.)
    """
    from ..errors import InputError

    try:
        yield
    except InputError as exc:
        if exc.path is None:
            raise InputError(exc.reason, path) from None
        raise


def load_cloud(path: str | os.PathLike) -> Any:
    """Read a point cloud for a command (``pcshape.read``), checking the path first."""
    from ..io import read

    return read(check_input_file(path))


def parse_positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def parse_positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return value


# -------------------------------------------------------------------------- output
def colorize(values: Any, *, robust: bool = True) -> Any:
    """Map a scalar field to RGB ``uint8`` with a perceptually uniform ramp (viridis anchors).

    ``robust`` clips to the 1st..99th percentile so that a few extreme points do not wash
    the colours out (heat signatures are heavy-tailed at small t).
    """
    import numpy as np

    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    if not finite.any():
        return np.full((len(v), 3), 128, dtype=np.uint8)
    lo, hi = (np.percentile(v[finite], [1, 99]) if robust else (v[finite].min(), v[finite].max()))
    if not hi > lo:
        lo, hi = float(v[finite].min()), float(v[finite].max())
    s = np.zeros_like(v) if not hi > lo else np.clip((v - lo) / (hi - lo), 0.0, 1.0)
    s = np.where(finite, s, 0.0)
    # viridis at 0, 1/8, ..., 1 (matplotlib's table, sampled): no matplotlib import needed
    anchors = np.array([
        [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
        [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]], dtype=np.float64)
    x = np.linspace(0.0, 1.0, len(anchors))
    rgb = np.stack([np.interp(s, x, anchors[:, c]) for c in range(3)], axis=1)
    return np.round(rgb).astype(np.uint8)


def field_name(prefix: str, t: float) -> str:
    """A PLY property name for a signature at time ``t``: ``hks_t0.1``, ``hks_t0.00123``."""
    return f"{prefix}_t{t:.3g}".replace("+", "")


def beside_input_fields(cloud: Any, fields: dict[str, Any]) -> dict[str, Any]:
    """``fields`` renamed where the input already has a field of that name (``_2``, ``_3``,
    …), with a warning, so that writing the cloud back loses none of the input's columns
    (``curvature`` from a PCD, ``hks_t0.1`` from an earlier run)."""
    from ..errors import PcshapeWarning

    taken = {str(k).lower() for k in getattr(cloud, "fields", {}) or {}}
    out: dict[str, Any] = {}
    for name, value in fields.items():
        new, copy = name, 2
        while new.lower() in taken:
            new, copy = f"{name}_{copy}", copy + 1
        if new != name:
            warnings.warn(f"the input already has a field {name!r}; the new one is written "
                          f"as {new!r}", PcshapeWarning, stacklevel=2)
        out[new] = value
        taken.add(new.lower())
    return out


def drop_stale_viewer(outdir: str, stages: "Stages") -> None:
    """Remove ``OUTDIR/viewer.html`` of an earlier run once new results replace its data.

    The viewer embeds the results it was made from; left beside new ones it would show the
    old shape. Only a file pcshape wrote (its generator tag) is removed, with a note."""
    path = os.path.join(outdir, "viewer.html")
    try:
        with open(path, "rb") as fh:
            head = fh.read(2048)
    except OSError:
        return
    if b'<meta name="generator" content="pcshape' in head:
        with contextlib.suppress(OSError):
            os.remove(path)
            stages.note(f"note: removed {path}, made from an earlier run's results "
                        f"(pcshape view {outdir} makes one of these)")


def check_output_path(path: str | os.PathLike, *, suffixes: tuple[str, ...] = ()) -> str:
    """Validate an output path up front (before minutes of computing are spent)."""
    from ..errors import InputError

    path = os.fspath(path)
    if os.path.isdir(path):
        raise InputError("is a directory; give a file name", path)
    if suffixes and not path.lower().endswith(suffixes):
        raise InputError(f"output must end with {' or '.join(suffixes)}", path)
    folder = os.path.dirname(os.path.abspath(path))
    probe = folder
    while not os.path.exists(probe):  # the folder will be created: check its first existing parent
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise InputError(f"cannot create the folder {folder}: {probe} is a file", path)
    if not os.access(probe, os.W_OK):
        raise InputError(f"folder {probe} is not writable", path)
    try:  # access() says yes to root everywhere, /proc included: try it
        fd, tmp = tempfile.mkstemp(prefix=".pcshape-probe.", dir=probe)
    except OSError as exc:
        raise InputError(f"cannot write into the folder {probe}: {exc.strerror}", path) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)
    return path


# ------------------------------------------------------------------------ progress
class Stages:
    """Per-stage timing (printed with ``-v``) and progress display (on a terminal, unless ``-q``).

    On a terminal each stage shows a live line ``operator... 3.2 s`` while it runs (the steps
    have no meaningful percentage), and :meth:`progress` gives a tqdm bar for loops with a
    known length. Off a terminal nothing is shown except, with ``-v``, one timing line per
    stage — logs of batch jobs stay clean.
    """

    def __init__(self, args: argparse.Namespace, *, stream: Any = None):
        self.verbose = getattr(args, "verbose", 0)
        self.quiet = getattr(args, "quiet", False)
        self.stream = stream if stream is not None else sys.stderr
        self.show_progress = not self.quiet and _isatty(self.stream)
        self.timings: dict[str, float] = {}
        self._start = time.perf_counter()
        if self.show_progress:  # the live line says when a stage compiles kernels
            from .._numba import add_compile_hook

            add_compile_hook(_compile_started)

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[Any]:
        """Time a stage; yields ``report(done, total)`` for steps that can say how far they are."""
        start = time.perf_counter()
        ticker = _Ticker(name, self.stream, start) if self.show_progress else None
        self._ticker = ticker
        _LIVE["ticker"] = ticker  # warnings and notes clear its line first (emit)
        ok = False
        try:
            yield ticker.report if ticker is not None else _Silent()
            ok = True
        finally:
            elapsed = time.perf_counter() - start
            self.timings[name] = self.timings.get(name, 0.0) + elapsed
            if ticker is not None:
                ticker.stop(elapsed, ok)
            self._ticker = None
            _LIVE["ticker"] = None
            if self.verbose and not self.show_progress:
                print(f"pcshape: {name}: {elapsed:.2f} s", file=self.stream)

    def progress(self, total: int | None = None, desc: str = "") -> Any:
        """A tqdm bar when on a terminal, otherwise a silent stand-in with the same API."""
        if self.show_progress:
            from tqdm import tqdm

            if getattr(self, "_ticker", None) is not None:  # one live line at a time
                self._ticker.pause()
            return tqdm(total=total, desc=desc, file=self.stream, leave=False)
        return _Silent()

    def done(self) -> None:
        """With ``-v``, the total wall time."""
        if self.verbose:
            total = time.perf_counter() - self._start
            print(f"pcshape: total: {total:.2f} s", file=self.stream)

    def note(self, message: str) -> None:
        if not self.quiet:
            emit(message, sys.stdout)


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


#: the stage's live progress line now on the terminal, if any (one command per process)
_LIVE: dict[str, Any] = {"ticker": None}


def _compile_started(dispatcher: Any) -> None:
    """numba started compiling one of pcshape's kernels (a cache miss): the live line says so."""
    ticker = _LIVE.get("ticker")
    if ticker is not None:
        ticker.compiling = True


class _Ticker:
    """A terminal line that shows a stage's elapsed time while it runs."""

    def __init__(self, name: str, stream: Any, start: float):
        self.name, self.stream, self.start = name, stream, start
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._fraction = ""
        self._open = False  # the line is on the terminal without its newline yet
        self._write(0.0)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    #: shown while (and once) numba compiled one of pcshape's kernels during the stage: a
    #: cold cache's first run spends about a minute there (``operator... 43.9 s`` of which
    #: 42 s compiling, against 1.8 s later), which looked like a hang
    COMPILING = " (compiling pcshape's kernels: first run only)"
    COMPILED = " (kernels compiled and cached: later runs skip that)"

    def _write(self, elapsed: float, end: str = "") -> None:
        with self._lock:
            self.stream.write(f"\r{self.name}... {elapsed:.1f} s{self._fraction}"
                              f"{self._compile_text(bool(end))}\033[K{end}")
            self.stream.flush()
            self._open = not end

    compiling = False  # set by _compile_started, from the compiling thread

    def _compile_text(self, final: bool) -> str:
        if not self.compiling:
            return ""
        return self.COMPILED if final else self.COMPILING

    def interject(self, text: str, stream: Any) -> bool:
        """Print the line ``text`` to ``stream`` above the live line: the line is cleared,
        ``text`` printed, and the line drawn again (while it still runs). False, and nothing
        printed, when the line is not on the terminal (a tqdm bar took it: :meth:`pause`)."""
        with self._lock:
            if not self._open:
                return False
            self.stream.write("\r\033[K")
            self.stream.flush()
            print(text, file=stream)
            with contextlib.suppress(Exception):
                stream.flush()
            if not self._stop.is_set():
                elapsed = time.perf_counter() - self.start
                self.stream.write(f"{self.name}... {elapsed:.1f} s{self._fraction}"
                                  f"{self._compile_text(False)}\033[K")
                self.stream.flush()
            else:  # stopping: the final time is written next, on a line of its own
                self._open = False
        return True

    def report(self, done: int, total: int | None = None) -> None:
        """Progress reported by the stage itself (e.g. the eigen-solver's iterations)."""
        self._fraction = f" ({done}/{total})" if total else f" ({done})"

    def _loop(self) -> None:
        while not self._stop.wait(0.25):
            self._write(time.perf_counter() - self.start)

    def pause(self) -> None:
        """Stop refreshing (a tqdm bar takes the line); the final time is still written."""
        if not self._stop.is_set():
            self._stop.set()
            self._thread.join()
            with self._lock:
                if self._open:
                    self.stream.write("\n")
                    self.stream.flush()
                self._open = False

    def stop(self, elapsed: float, ok: bool) -> None:
        self._stop.set()
        self._thread.join()
        self._write(elapsed, "\n" if ok else " (failed)\n")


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
