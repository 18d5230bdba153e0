"""Descriptors of many files on Dask, resumable: the engine of ``pcshape index``.

Every readable cloud or mesh file becomes one descriptor (:func:`pcshape.similarity.describe`),
computed by Dask workers — a :class:`distributed.LocalCluster` of processes by default, or
the workers of a running ``dask.distributed`` scheduler (``scheduler="tcp://host:8786"``), so a
collection too large for one machine runs on many without code changes.

Resumable: each finished file is checkpointed at once, atomically, as
``<db>.parts/<key>.npz`` where ``key`` hashes the file's *content*, the build parameters and
pcshape's own source (:func:`code_fingerprint`: another version's checkpoints are recomputed).
A rerun (after a crash, Ctrl-C or ``kill -9``) reuses every part whose key matches and
computes only the rest; the database is assembled from the parts in sorted-name order, so
an interrupted-then-resumed run ends with the same database as an uninterrupted one.
A file that cannot be read or described is reported and skipped; the batch goes on. When no
file at all could be described, nothing is written (an existing database is left as it was)
and :func:`index_files` raises; when the new database lacks shapes the existing one had, it
warns.
"""
from __future__ import annotations

import contextlib
import csv
import glob
import hashlib
import json
import os
import posixpath
import re
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from ._args import user_stacklevel
from .errors import InputError

PART_FORMAT = "pcshape.indexpart/1"
# file types pcshape can read (pcshape.read's registry; meshes are sampled)
EXTENSIONS = (".ply", ".pcd", ".xyz", ".txt", ".csv", ".pts", ".asc", ".npy", ".off", ".obj", ".stl")


@dataclass(frozen=True, eq=False)
class BatchReport:
    """What :func:`index_files` did.

    Attributes
    ----------
    index : ShapeIndex
        The database (also written to ``db``).
    computed, reused : list[str]
        Names described in this run, and names taken from checkpoints of an earlier run.
        Files of identical bytes (copies under two names) are described once and each
        listed as computed.
    failed : list[tuple[str, str]]
        ``(name, reason)`` of every file that was skipped.
    dropped : list[str]
        Names the database at ``db`` held before this run that the new one lacks (files that
        failed this time, or are no longer in the source); a ``PcshapeWarning`` says so.
    seconds : float
    kept_labels : list[str]
        Without ``labels``: the names whose label was taken from the database at ``db``
        that this run replaces (labels belong to names; ``labels`` sets them all anew).
    restored_labels : list[str]
        Without ``labels``: the names not in the database replaced (a file that failed, or
        was away, for a run) whose label was taken from ``<db>.parts/labels.json``, where
        every run keeps the labels of all the shapes it has seen.
    pruned : list[str]
        With ``prune=True``: the checkpoint files removed from ``<db>.parts/`` (those of
        other builds, of edited or removed files, of other versions of pcshape).

    ``computed``, ``reused`` and ``failed`` are disjoint and together every file found: a
    file described but then refused by the index counts as failed only.
    """

    index: Any
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0
    dropped: list[str] = field(default_factory=list)
    kept_labels: list[str] = field(default_factory=list)
    restored_labels: list[str] = field(default_factory=list)
    pruned: list[str] = field(default_factory=list)


class BatchError(RuntimeError):
    """No file could be described, and not only because of bad input (a worker died, an
    internal error): nothing was written. ``report`` is the :class:`BatchReport` of the run.

    When every failure was bad input (unreadable files, a ``k`` larger than the clouds), an
    :class:`~pcshape.InputError` is raised instead, with the same ``report`` attribute.
    """

    def __init__(self, message: str, report: BatchReport):
        super().__init__(message)
        self.report = report


# ------------------------------------------------------------------------- inputs
def expand(source: str | os.PathLike | Sequence[str | os.PathLike]) -> list[tuple[str, str]]:
    """``(name, path)`` of every readable file in a folder (recursively), a glob or a list.

    Names are paths relative to the folder (or to the glob's fixed leading folder), with
    ``/`` separators; sorted. Files with extensions pcshape cannot read are ignored, and so
    are hidden files and, in a folder, hidden subfolders (names starting with ``.``);
    linked subfolders are followed, never round a cycle. A list's
    names are paths relative to the listed files' deepest common folder (so files of one
    folder keep their base names, and ``a/x.ply`` and ``b/x.ply`` stay two shapes); a file
    listed twice is one entry.
    """
    if isinstance(source, (list, tuple)):
        return _list_names([os.fspath(p) for p in source])
    source = os.fspath(source)
    if os.path.isdir(source):
        root = source
        paths = _walk(source)
    elif os.path.lexists(source):  # a FIFO or dangling link too: index_files says what it is
        # before the pattern test: 'scan[1].off' that exists is that file (as a pattern it
        # matched scan1.off, silently, or nothing)
        return [(os.path.basename(source), source)]
    elif glob.has_magic(source):
        root = _fixed_prefix(source)
        if "**" in Path(source).parts and os.path.isdir(root):
            paths = _recursive_glob(root, source)
        else:
            paths = glob.glob(source, recursive=True)
    else:
        raise InputError("no such file or folder, and no file matches it as a pattern", source)
    # FIFOs, devices and dangling links stay in: index_files names each as skipped (isfile
    # left them out without a word)
    paths = [p for p in paths if not os.path.isdir(p)
             and os.path.splitext(p)[1].lower() in EXTENSIONS
             and not os.path.basename(p).startswith(".")]
    out = sorted((Path(os.path.relpath(p, root)).as_posix(), p) for p in paths)
    if not out:
        raise InputError(f"no readable cloud or mesh files ({' '.join(EXTENSIONS)})", source)
    return out


def _walk(root: str) -> list[str]:
    """Every file under the folder ``root``, through symbolically linked folders too (as the
    ``**`` of a glob goes; ``os.walk``'s default left them out without a word), but never
    into a folder that holds itself (a link to an ancestor: a cycle), nor into a hidden
    folder (a name starting with ``.``; ``root`` itself may be one)."""
    paths: list[str] = []
    ancestors = {root: frozenset({os.path.realpath(root)})}
    for dirpath, dirnames, files in os.walk(root, followlinks=True):
        above = ancestors.pop(dirpath)
        keep = []
        for d in dirnames:
            sub = os.path.join(dirpath, d)
            real = os.path.realpath(sub)
            # hidden folders are skipped as hidden files are (and as a glob's * skips them):
            # a notebook's .ipynb_checkpoints/ put a duplicate of every shape in the database
            if not d.startswith(".") and real not in above:
                keep.append(d)
                ancestors[sub] = above | {real}
        dirnames[:] = keep
        paths.extend(os.path.join(dirpath, f) for f in files)
    return paths


def _list_names(paths: list[str]) -> list[tuple[str, str]]:
    # base names alone would collide (a/x.ply, b/x.ply): one shape silently replaced the
    # other, and the name -> checkpoint map crossed their descriptors
    if not paths:
        return []
    absolute = [os.path.abspath(p) for p in paths]
    try:
        root: str | None = os.path.commonpath([os.path.dirname(a) for a in absolute])
    except ValueError:  # no common folder (different drives on Windows): absolute names
        root = None
    out: dict[str, str] = {}
    for path, full in zip(paths, absolute):
        name = Path(full if root is None else os.path.relpath(full, root)).as_posix()
        out.setdefault(name, path)
    return sorted(out.items())


def _recursive_glob(root: str, pattern: str) -> list[str]:
    """The files a ``**`` pattern matches under its fixed folder ``root``, found by
    :func:`_walk`: Python's glob follows a link to a folder above it round and round (a
    folder with one such link gave each of its files 41 times, as ``a/up/a/up/.../x.off``,
    until the path grew too long; with two links the walk grew exponentially and did not
    end). Segments match as glob's do (``**`` any number of folders, ``*`` ``?`` ``[..]``
    within one name, case-sensitive)."""
    import fnmatch
    from functools import lru_cache

    pat = Path(os.path.relpath(pattern, root)).parts if root != "." else Path(pattern).parts
    out = []
    for path in _walk(root):
        names = Path(os.path.relpath(path, root)).parts

        @lru_cache(maxsize=None)
        def match(i: int, j: int, names: tuple = names) -> bool:
            if i == len(pat):
                return j == len(names)
            if pat[i] == "**":  # zero or more folders (or, last, anything below)
                return any(match(i + 1, m) for m in range(j, len(names) + 1))
            return j < len(names) and fnmatch.fnmatchcase(names[j], pat[i]) and match(i + 1, j + 1)

        if match(0, 0):
            out.append(path)
    return out


def _fixed_prefix(pattern: str) -> str:
    parts = Path(pattern).parts
    fixed = []
    for part in parts[:-1]:
        if glob.has_magic(part):
            break
        fixed.append(part)
    return os.path.join(*fixed) if fixed else "."


def read_labels(path: str | os.PathLike) -> dict[str, str]:
    """Class labels from a CSV of ``name,label`` rows (a header row ``name,label`` is skipped).

    A name matches a file by its name in the index (``a/x.ply``), or that name without its
    extension (``a/x``), its base name (``x.ply``) or its base name without extension
    (``x``) — whichever the CSV uses; the most specific match wins (:func:`label_for`).
    A name given twice with two labels is an :class:`~pcshape.InputError` (which one was
    meant?); given twice with the same label, or rows with more than two columns, a
    ``PcshapeWarning`` (the repeat, and the columns after the second, are ignored).
    """
    from .errors import PcshapeWarning

    from .io import check_file

    # a FIFO blocked open() forever, a device never ends: refused as pcshape.read refuses them
    path = check_file(path, allow_empty=True)
    try:
        # utf-8-sig: Excel's "CSV UTF-8" starts with a BOM, which would stick to the first name
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise InputError(f"cannot read labels ({exc.strerror or exc})", path) from None
    except UnicodeDecodeError:
        raise InputError("labels file is not UTF-8 text", path) from None
    labels: dict[str, str] = {}
    line_of: dict[str, int] = {}
    repeats: list[tuple[int, str]] = []
    wide: list[int] = []
    for i, row in enumerate(rows, 1):
        row = [c.strip() for c in row]
        if not row or not any(row) or row[0].startswith("#"):
            continue
        if len(row) < 2:
            raise InputError(f"line {i}: expected 'name,label', got {','.join(row)!r}", path)
        if i == 1 and row[0].lower() == "name" and row[1].lower() == "label":
            continue
        if any(row[2:]):  # trailing empty cells (a spreadsheet's export) are no column
            wide.append(i)
        name, label = row[0], row[1]
        if name in labels:
            if labels[name] != label:
                raise InputError(f"line {i}: {name!r} is labelled {label!r}, but line "
                                 f"{line_of[name]} labels it {labels[name]!r} (give each "
                                 "name once)", path)
            repeats.append((i, name))
            continue
        labels[name], line_of[name] = label, i
    if repeats:
        i, name = repeats[0]
        warnings.warn(f"{path}: {len(repeats)} row(s) repeat a name with the same label (first: "
                      f"line {i}, {name!r}, as on line {line_of[name]}); the repeats are ignored",
                      PcshapeWarning, stacklevel=user_stacklevel())
    if wide:
        warnings.warn(f"{path}: {len(wide)} row(s) have more than two columns (first: line "
                      f"{wide[0]}); only the first two, name and label, are read",
                      PcshapeWarning, stacklevel=user_stacklevel())
    return labels


def _no_label(value: Any) -> bool:
    """None, or a float NaN (a missing value read with pandas)."""
    return value is None or (isinstance(value, (float, np.floating)) and np.isnan(value))


def _label_keys(name: str) -> list[str]:
    """The names a labels CSV may give the shape ``name``, most specific first."""
    base = name.rsplit("/", 1)[-1]
    keys = (name, posixpath.splitext(name)[0], base, posixpath.splitext(base)[0])
    return list(dict.fromkeys(k for k in keys if k))


def label_for(name: str, labels: dict[str, str]) -> str | None:
    """The label of the shape ``name``: from its full name, else that name without extension,
    else its base name, else its base name without extension (``a/x.ply``, ``a/x``,
    ``x.ply``, ``x``); None when ``labels`` has none of them."""
    for key in _label_keys(name):
        if key in labels:
            return labels[key]
    return None


def _check_labels(names: list[str], labels: dict[str, str], where: str, source: Any) -> None:
    """Warn about label rows that name no file (typos: those shapes silently got no label)
    and about files two rows give different labels (``a/x.ply`` and ``x``)."""
    from .errors import PcshapeWarning

    used: set[str] = set()
    clashes: list[tuple[str, str, str]] = []
    for name in names:
        keys = [k for k in _label_keys(name) if k in labels]
        used.update(keys)
        other = next((k for k in keys[1:] if labels[k] != labels[keys[0]]), None) if keys else None
        if other is not None:
            clashes.append((name, keys[0], other))
    unused = [k for k in labels if k not in used]
    if unused:
        shown = ", ".join(repr(k) for k in unused[:5]) + (", ..." if len(unused) > 5 else "")
        place = "the files given" if isinstance(source, (list, tuple)) else os.fspath(source)
        warnings.warn(f"{where}: {len(unused)} of {len(labels)} label(s) name no file of "
                      f"{place}: {shown} (a name matches with or without its folder and "
                      "extension)", PcshapeWarning, stacklevel=user_stacklevel())
    if clashes:
        name, key, other = clashes[0]
        warnings.warn(f"{where}: {len(clashes)} file(s) are given two different labels (first: "
                      f"{name}, {labels[key]!r} as {key!r} and {labels[other]!r} as {other!r}); "
                      "the most specific name's label is used", PcshapeWarning,
                      stacklevel=user_stacklevel())


_CODE_FINGERPRINT: str | None = None


#: pcshape's modules that cannot change a descriptor (the command line, pictures, the viewer,
#: the scoring of results, the built-in shapes): editing them keeps every checkpoint valid
_NOT_DESCRIPTOR_CODE = ("cli/", "viewer/", "evaluate/", "plot.py", "datasets.py", "__main__.py")


def code_fingerprint() -> str:
    """A hash of the source files of pcshape that compute descriptors.

    Every module from reading a file to the descriptor (readers, operators, solvers,
    signatures, segmentation, similarity, this driver) counts; the command line, plotting,
    the viewer, evaluation and the built-in shapes do not (``_NOT_DESCRIPTOR_CODE``). Part of
    every checkpoint's key, so that checkpoints left by another version of pcshape (an
    upgrade, or a change of the operator's defaults) are recomputed instead of being mixed
    into a database with descriptors of the current code.
    """
    global _CODE_FINGERPRINT
    if _CODE_FINGERPRINT is None:
        _CODE_FINGERPRINT = _fingerprint_of(Path(__file__).resolve().parent)
    return _CODE_FINGERPRINT


def _fingerprint_of(root: Path) -> str:
    h = hashlib.sha256()
    try:
        for src in sorted(root.rglob("*.py")):
            name = src.relative_to(root).as_posix()
            if name.startswith(_NOT_DESCRIPTOR_CODE):
                continue
            h.update(name.encode() + b"\0")
            h.update(src.read_bytes())
    except OSError:  # sources not readable as files (a zipped install): the version only
        from . import __version__

        h = hashlib.sha256(f"pcshape {__version__}".encode())
    return h.hexdigest()[:16]


def part_key(path: str, build: dict[str, Any]) -> str:
    """Hash of the file's bytes, the build parameters its descriptor depends on
    (:func:`~pcshape.similarity.pipeline.descriptor_build`) and the code (names the
    checkpoint)."""
    from .similarity.pipeline import descriptor_build

    h = hashlib.sha256()
    h.update(code_fingerprint().encode() + b"\0")
    h.update(json.dumps(descriptor_build(build), sort_keys=True).encode())
    h.update(b"\0")
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:32]


# ------------------------------------------------------------------- checkpoints
def _write_part(path: Path, key: str, described: "Described") -> None:
    from .io.atomic import atomic_write

    descriptor = described.descriptor
    with atomic_write(path, "wb") as fh:
        np.savez(fh, format=np.array(PART_FORMAT), key=np.array(key), kind=np.array(descriptor.kind),
                 params=np.array(json.dumps(descriptor.params, sort_keys=True)),
                 values=np.asarray(descriptor.values, dtype=np.float64),
                 n_valid=np.array(int(getattr(descriptor, "n_valid", 0) or len(descriptor.values))),
                 warnings=np.array(list(described.warnings), dtype=str))


def _part_problem(kind: str, params: Any, values: np.ndarray, n_valid: int) -> str | None:
    """What is wrong with a descriptor's record (its values' shape against its params, NaN,
    ``n_valid``), or None: what :meth:`ShapeIndex.load` would call corrupt."""
    from .similarity.index import _shape_of

    if not isinstance(params, dict):
        return f"params are not a JSON object but {type(params).__name__}"
    expected = _shape_of(kind, params)
    if expected is not None and values.shape != expected:
        return f"values of shape {values.shape}, where its params give {expected}"
    if not np.isfinite(values).all():
        return "NaN or inf values"
    if values.ndim == 0 or not 0 <= n_valid <= values.shape[0]:
        return f"n_valid {n_valid} outside 0..{values.shape[0] if values.ndim else 0}"
    return None


def _read_part(path: Path, key: str, want: str | None = None) -> "Described | str | None":
    """The checkpointed descriptor and the warnings describing it gave; None when missing,
    foreign or unreadable; the problem, as text, when its contents are damaged (values that
    disagree with its params, another kind than ``want``, the build's): both are recomputed."""
    from .similarity.descriptors import Descriptor, FeatureVector

    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["format"]) != PART_FORMAT or str(data["key"]) != key:
                return None
            kind = str(data["kind"])
            params = json.loads(str(data["params"]))
            values = np.asarray(data["values"], dtype=np.float64)
            n_valid = int(data["n_valid"])
            notes = tuple(str(w) for w in data["warnings"]) if "warnings" in data else ()
    except Exception:  # torn or foreign: recompute it
        return None
    if want is not None and kind != want:
        return f"a {kind!r} descriptor in a {want!r} build"
    problem = _part_problem(kind, params, values, n_valid)
    if problem is not None:  # it made every rerun write a database that load refuses
        return problem
    if kind == "feature_vector":
        return Described(FeatureVector(kind=kind, values=values, params=params, n_valid=n_valid),
                         notes)
    return Described(Descriptor(kind=kind, values=values, params=params), notes)


@dataclass(frozen=True)
class Failure:
    """A worker's report that one file could not be described."""

    reason: str
    #: the file or the build parameters are at fault (an InputError), not pcshape or a worker
    bad_input: bool = False
    #: the texts of the PcshapeWarnings that describing the file gave (see :class:`Described`)
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Described:
    """A worker's descriptor of one file, with the texts of the PcshapeWarnings that
    describing it gave (the file's own path taken off their front): a worker's warnings
    would otherwise go to its own log or nowhere; :func:`index_files` shows them, once each."""

    descriptor: Any
    warnings: tuple[str, ...] = ()


def describe_file(path: str, build: dict[str, Any]) -> "Described | Failure":
    """Worker task: the descriptor of one file (:class:`Described`), or a :class:`Failure`
    saying why not.

    Failures are returned rather than raised so that a bad file is one line in the report,
    not a traceback in every worker's log; warnings are returned too, for the same reason
    (and so that the command shows them, which a worker process cannot).
    """
    from ._concurrency import capture_warnings
    from .errors import MemoryBudgetError, PcshapeWarning
    from .similarity.pipeline import describe

    caught: list = []

    def notes() -> tuple[str, ...]:
        out = []
        for w in caught:
            if not issubclass(w.category, PcshapeWarning):
                continue  # other libraries' warnings: the command shows those with -v only
            text = " ".join(str(w.message).split())
            for prefix in (f"{path}: ", f"{os.path.abspath(path)}: "):
                if text.startswith(prefix):
                    text = text[len(prefix):]
            if text not in out:
                out.append(text)
        return tuple(out)

    try:
        # this thread's warnings only: a given scheduler's workers run several tasks in
        # threads, where catch_warnings mixed up the files' notes; every file's, not once a
        # process (other libraries' are recorded and dropped by notes())
        with capture_warnings() as caught:
            descriptor = describe(path, build)
        return Described(descriptor, notes())
    except InputError as exc:
        return Failure(exc.reason, bad_input=True, warnings=notes())
    except MemoryBudgetError as exc:  # the size, the budget and the way out: keep them
        return Failure(str(exc), warnings=notes())
    except MemoryError:
        return Failure("out of memory", warnings=notes())
    except Exception as exc:  # one bad file never aborts the batch
        return Failure(f"{type(exc).__name__}: {exc}", warnings=notes())


# -------------------------------------------------------------------------- Dask
@contextlib.contextmanager
def _sigint_held(block: bool = True) -> Iterator[Callable[[], bool]]:
    """Hold Ctrl-C off (and SIGTERM / SIGHUP where the command line turns them into
    :class:`~pcshape.cli.Terminated`), and deliver the first that came on leaving; yields
    ``interrupted()``, true once one has come, for loops that stop themselves at a point of
    their choosing (and leave the block, which then raises).

    A Ctrl-C at a terminal goes to the whole process group: the Dask workers got it too and
    each printed a KeyboardInterrupt traceback (2-6 of them, 36-117 lines, before the
    command's one-line "interrupted"). With ``block`` (while the workers start), SIGINT is
    also blocked in this thread, so the threads started meanwhile (Dask's event loop, which
    spawns the workers) and the worker processes inherit a blocked SIGINT and never see it;
    the command alone stops, and closes its cluster, which ends the workers. Without
    ``block`` (while waiting for results) a KeyboardInterrupt raised inside Dask's own calls
    left its event loop logging tracebacks of its own; ``interrupted()`` lets the caller
    stop between them instead. SIGTERM and SIGHUP (``timeout``, ``kill``, a closed terminal)
    are sent to this process, not its workers, so they are deferred the same way but never
    blocked: a worker that inherited a blocked SIGTERM would outlive its cluster's close.
    A signal the caller ignores (``nohup``, ``trap '' INT``) or left at the system's default
    is not touched.
    """
    import signal
    import threading

    pending: list[int] = []
    if (threading.current_thread() is not threading.main_thread()
            or not hasattr(signal, "pthread_sigmask")):
        yield lambda: False
        return
    held = [num for num in (getattr(signal, name, None) for name in ("SIGINT", "SIGTERM", "SIGHUP"))
            if num is not None and callable(signal.getsignal(num))]
    if not held:
        yield lambda: False
        return
    if block and signal.SIGINT in held:
        from multiprocessing import resource_tracker

        # started now, not by the first worker's queue: starting it unblocks SIGINT in the
        # starting thread (CPython's bpo-33613 guard), and that thread then spawns the workers
        resource_tracker.ensure_running()
    previous = {num: signal.signal(num, lambda signum, frame: pending.append(signum))
                for num in held}
    mask = (signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            if block and signal.SIGINT in held else None)
    try:
        yield lambda: bool(pending)
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a pending Ctrl-C lands here,
        for num, handler in previous.items():                 # in `pending`
            signal.signal(num, handler)
    if pending:
        first = pending[0]
        if previous[first] is signal.default_int_handler:
            raise KeyboardInterrupt
        previous[first](first, None)


@contextlib.contextmanager
def dask_client(jobs: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler`` when given, else to a new LocalCluster of
    ``jobs`` single-threaded worker processes (default: the number of CPUs).

    The local workers never receive Ctrl-C (:func:`_sigint_held`): an interrupt stops this
    process, which closes the cluster and so the workers, without their tracebacks. The local
    cluster's Dask logs are silenced below CRITICAL (a worker's late heartbeat under load
    printed an ERROR traceback though the run went on); a given scheduler's are left alone.
    """
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot reach the Dask scheduler ({exc})", scheduler) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = max(1, int(jobs or os.cpu_count() or 1))
    cluster = client = None
    try:
        with _sigint_held():
            # CRITICAL, not ERROR: a worker whose heartbeat is late under load logged "Failed
            # to communicate with scheduler during heartbeat" and a ~20-line traceback at
            # ERROR, though the run then finished fine; failures that matter reach us as the
            # tasks' results or exceptions (Failure), never through Dask's logs
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
            client = Client(cluster)
        yield client
    finally:
        with _sigint_held():  # a second Ctrl-C must not leave the workers running
            for closing in (client, cluster):
                if closing is not None:
                    with contextlib.suppress(Exception):
                        closing.close()


# -------------------------------------------------------------------------- main
def index_files(source: Any, db: str | os.PathLike, *, build: dict[str, Any] | None = None,
                labels: str | os.PathLike | dict[str, str] | None = None, jobs: int | None = None,
                scheduler: str | None = None,
                progress: Callable[[int, int], Any] | None = None,
                on_error: Callable[[str, str], Any] | None = None,
                prune: bool = False) -> BatchReport:
    """Describe every readable file of ``source`` and write the database ``db`` (``.npz``).

    Parameters
    ----------
    source : folder, glob pattern, file, or list of paths
    db : path
        The :class:`~pcshape.ShapeIndex` file to write; checkpoints go to ``<db>.parts/``
        (kept after the run, so adding files later only computes the new ones). Missing
        folders are created, as for every output of pcshape — and removed again when no
        file could be described; a file (not a folder) at ``<db>.parts`` is an
        :class:`~pcshape.InputError` before any work.
    build : dict, optional
        Build parameters (:func:`pcshape.similarity.build_params`): descriptor, its
        parameters, Laplacian, k, mesh sampling.
    labels : CSV path or dict, optional
        Class label of each file (:func:`read_labels`, matched by :func:`label_for`); a
        ``PcshapeWarning`` names the labels that match no file. Not given: every shape keeps
        the label the database at ``db`` gave it, by name (``BatchReport.kept_labels``);
        given, they replace all labels, and a warning names the shapes that lose one.
    jobs : int, optional
        Worker processes of the local cluster (default: the CPU count). ``jobs=0`` computes
        in this process without Dask (debugging, tiny batches).
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler; its workers must be able to read
        the files (same paths) and import pcshape.
    progress : callable ``progress(done, total)``, optional
    on_error : callable ``on_error(name, reason)``, optional
        Called for each skipped file (they are also listed in the report).
    prune : bool
        Once the database is written, remove the checkpoints in ``<db>.parts/`` that it was
        not built from (``BatchReport.pruned``): those of other builds, of edited or removed
        files, of other pcshape versions. Off by default: the folder then serves every
        build written to ``db`` and files that are away for a run. The label store and
        anything not named like a checkpoint are left alone. Not for a folder that another
        run is writing at the same time.
    """
    from .similarity.pipeline import build_params

    start = time.perf_counter()
    build = build_params(**(build or {}))
    db = Path(db)
    parts = Path(os.fspath(db) + ".parts")
    if parts.exists() and not parts.is_dir():  # mkdir said only "File exists", exit 1
        raise InputError(f"is not a folder, but {os.fspath(db)} keeps its checkpoints in a "
                         "folder of that name (move the file away, or name another database)",
                         parts)
    files = expand(source)
    if isinstance(labels, (str, os.PathLike)):  # a labels CSV inside the folder is not a shape
        own = os.path.abspath(labels)
        files = [(n, p) for n, p in files if os.path.abspath(p) != own]
    # a dict's labels may be numbers (a class id): stored as text, as a CSV's are. ShapeIndex.add
    # refuses non-text labels, which crashed the run after every file was described
    label_map = read_labels(labels) if isinstance(labels, (str, os.PathLike)) else {
        str(key): None if _no_label(value) else str(value) for key, value in (labels or {}).items()}
    if labels is not None:
        _check_labels([n for n, _ in files], label_map,
                      os.fspath(labels) if isinstance(labels, (str, os.PathLike)) else "labels",
                      source)
    previous_index = _previous(db)
    previous = None if previous_index is None else previous_index.names
    previous_names = set(previous or ())
    old_labels = {} if previous_index is None else {
        n: lab for n, lab in zip(previous_index.names, previous_index.labels) if lab is not None}
    # labels of shapes that were in an earlier database but not in the one replaced (a file
    # that failed or was away for one run): the database alone forgot them for good
    stored_labels = _read_label_store(parts)
    created: list[Path] = []  # the folders this run creates, deepest first
    folder = Path(os.path.abspath(parts))
    while not folder.exists() and folder != folder.parent:
        created.append(folder)
        folder = folder.parent
    try:
        parts.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the checkpoint folder ({exc.strerror or exc})",
                         parts) from None

    failed: list[tuple[str, str]] = []
    not_input: list[str] = []  # failures that are not the input's fault (exit 1, not 2)

    def fail(name: str, reason: str, bad_input: bool = True) -> None:
        failed.append((name, reason))
        if not bad_input:
            not_input.append(name)
        if on_error is not None:
            on_error(name, reason)

    keys: dict[str, str] = {}
    results: dict[str, Any] = {}
    notes: dict[str, tuple[str, ...]] = {}  # the warnings describing each file gave
    reused: list[str] = []
    todo: list[tuple[str, str]] = []
    # files of identical bytes have one key: described once, the others take its outcome
    first_of_key: dict[str, str] = {}
    twins: dict[str, list[str]] = {}
    from .io import check_file

    for name, path in files:
        try:
            check_file(path)  # hashing a FIFO would block forever: refused by name first
            keys[name] = part_key(path, build)
        except InputError as exc:
            fail(name, exc.reason)
            continue
        except OSError as exc:
            fail(name, f"cannot read ({exc.strerror or exc})")
            continue
        found = _read_part(parts / f"{keys[name]}.npz", keys[name], build["descriptor"])
        if isinstance(found, str):
            from .errors import PcshapeWarning

            warnings.warn(f"{name}: its checkpoint {parts / keys[name]}.npz is damaged "
                          f"({found}); recomputed", PcshapeWarning, stacklevel=user_stacklevel())
            found = None
        if found is not None:
            results[name], notes[name] = found.descriptor, found.warnings
            reused.append(name)
        elif keys[name] in first_of_key:
            twins[first_of_key[keys[name]]].append(name)
        else:
            first_of_key[keys[name]] = name
            twins[name] = []
            todo.append((name, path))
    total = len(files)
    done = len(reused) + len(failed)
    if progress is not None:
        progress(done, total)

    computed: list[str] = []

    def done_one(name: str, outcome: Any) -> None:
        nonlocal done
        d = None if isinstance(outcome, Failure) else outcome.descriptor
        problem = None if d is None else _part_problem(
            d.kind, d.params, np.asarray(d.values, dtype=np.float64),
            int(getattr(d, "n_valid", 0) or len(d.values)))
        if d is not None and problem is None:  # checkpoint at once: a crash loses nothing
            _write_part(parts / f"{keys[name]}.npz", keys[name], outcome)
        for each in [name, *twins[name]]:
            notes[each] = outcome.warnings
            if isinstance(outcome, Failure):
                fail(each, outcome.reason, outcome.bad_input)
            elif problem is not None:  # never checkpointed: every rerun would read it back
                fail(each, f"its descriptor has {problem}", bad_input=False)
            else:
                results[each] = outcome.descriptor
                computed.append(each)
            done += 1
        if progress is not None:
            progress(done, total)

    if todo and jobs == 0 and not scheduler:
        for name, path in todo:
            done_one(name, describe_file(path, build))
    elif todo:
        from distributed import as_completed

        with dask_client(jobs, scheduler) as client, _sigint_held(block=False) as interrupted:
            futures = {client.submit(describe_file, os.path.abspath(path), build, pure=False,
                                     key=f"pcshape-describe-{keys[name]}-{i}"): name
                       for i, (name, path) in enumerate(todo)}
            finished = as_completed(futures)
            stopped = False
            while not finished.is_empty():
                if interrupted():  # stop here, between Dask's calls, not inside one:
                    stopped = True  # leaving the block delivers the signal (Ctrl-C, SIGTERM)
                    break
                if not finished.has_ready():
                    time.sleep(0.02)
                    continue
                future = next(finished)
                name = futures[future]
                try:
                    outcome = future.result()
                except Exception as exc:  # a worker died, or the task could not run
                    outcome = Failure(f"{type(exc).__name__}: {exc}")
                done_one(name, outcome)
                future.release()
        if stopped:  # the signal's handler returned: the results are incomplete all the same
            raise KeyboardInterrupt

    if labels is None:  # labels belong to names: a rerun without --labels keeps them
        def label_of(name: str) -> str | None:
            if name in previous_names:
                return old_labels.get(name)
            return stored_labels.get(name)  # back after a run without it
    else:
        def label_of(name: str) -> str | None:
            return label_for(name, label_map)
    index = _assemble(files, results, build, label_of, fail)
    if labels is not None and label_map:
        # a shape added to the folder but not to the labels file: no row names it (a row that
        # says "no label" is meant; a file that failed is no shape; a shape that loses the
        # label the old database gave it is named by the warning below)
        unlabelled = [n for n in index.names if label_for(n, label_map) is None
                      and not any(k in label_map for k in _label_keys(n))
                      and n not in old_labels]
        if unlabelled:
            from .errors import PcshapeWarning

            where = os.fspath(labels) if isinstance(labels, (str, os.PathLike)) else "labels"
            shown = ", ".join(repr(k) for k in unlabelled[:5]) + (", ..." if len(unlabelled) > 5
                                                                 else "")
            warnings.warn(f"{where}: {len(unlabelled)} of {len(index)} shape(s) have no label "
                          f"there and are indexed unlabelled: {shown}", PcshapeWarning,
                          stacklevel=user_stacklevel())
    # a file described but then refused by the index counted as computed and as skipped
    computed = [n for n in computed if n in index]
    reused = [n for n in reused if n in index]
    _show_worker_warnings([n for n, _ in files], notes)
    dropped = [] if previous is None else [n for n in previous if n not in index]
    kept = [n for n in index.names if n in old_labels] if labels is None else []
    restored = [n for n, lab in zip(index.names, index.labels) if lab is not None
                and n not in old_labels and n in stored_labels] if labels is None else []
    report = BatchReport(index=index, computed=sorted(computed), reused=sorted(reused),
                         failed=sorted(failed), seconds=time.perf_counter() - start,
                         dropped=dropped, kept_labels=kept, restored_labels=restored)
    if len(index) == 0:  # never replace a user's database by an empty one
        for folder in created:  # nor leave an empty checkpoint folder (or its parents) behind
            try:
                folder.rmdir()
            except OSError:
                break
        raise _nothing_described(source, db, files, failed, not_input, previous, report)
    from .errors import PcshapeWarning

    lost = [n for n, lab in zip(index.names, index.labels) if lab is None and n in old_labels]
    if labels is not None and lost:
        shown = ", ".join(lost[:3]) + (", ..." if len(lost) > 3 else "")
        where = os.fspath(labels) if isinstance(labels, (str, os.PathLike)) else "the labels given"
        warnings.warn(f"{os.fspath(db)}: {len(lost)} shape(s) labelled in the database it "
                      f"replaces have no label in {where}, and lose it: {shown} (without "
                      "labels, a rerun keeps the database's labels)", PcshapeWarning,
                      stacklevel=user_stacklevel())
    if dropped:
        failed_names = {n for n, _ in failed}
        now_failed = [n for n in dropped if n in failed_names]
        gone = len(dropped) - len(now_failed)
        why = []
        if now_failed:
            shown = ", ".join(now_failed[:3]) + (", ..." if len(now_failed) > 3 else "")
            why.append(f"{len(now_failed)} could not be described this time: {shown}")
        if gone:
            where = "the files given" if isinstance(source, (list, tuple)) else os.fspath(source)
            why.append(f"{gone} no longer in {where}")
        labelled = [n for n in dropped if n in old_labels]
        if labelled:
            why.append(f"the label{'s' if len(labelled) > 1 else ''} of {len(labelled)} "
                       f"{'are' if len(labelled) > 1 else 'is'} kept in {parts / LABEL_STORE} "
                       "for when the file returns")
        warnings.warn(f"{os.fspath(db)}: the new database lacks {len(dropped)} of the "
                      f"{len(previous)} shapes of the one it replaces ({'; '.join(why)})",
                      PcshapeWarning, stacklevel=user_stacklevel())
    # every label known by name: those of the database replaced, then this run's
    store = {**stored_labels, **old_labels}
    found = [n for n, _ in files] if labels is not None else []
    for name in found:  # --labels sets the label of every file it was given for
        store.pop(name, None)
    if labels is not None:
        # ... and of every file it names that is away this run: it sets all labels anew,
        # so a stored label it does not give is dropped (one it gives replaces it)
        for name in list(store):
            lab = label_for(name, label_map)
            if lab is None:
                del store[name]
            else:
                store[name] = lab
    for name, lab in zip(index.names, index.labels):
        store.pop(name, None)
        if lab is not None:
            store[name] = lab
    for name in found:
        lab = label_for(name, label_map)
        if lab is not None:
            store[name] = lab
    _write_label_store(parts, store)
    index.save(db)
    if prune:
        import dataclasses

        used = {keys[name] for name in index.names}
        report = dataclasses.replace(report, pruned=_prune_parts(parts, used))
    return report


def _prune_parts(parts: Path, keep: set[str]) -> list[str]:
    """Remove the checkpoints of ``parts`` whose key is not in ``keep``; their file names."""
    removed = []
    for path in sorted(parts.glob("*.npz")):
        key = path.stem
        # only our own names (part_key's 32 hex digits): a user's file there is not ours
        if len(key) != 32 or key in keep or not path.is_file() or path.is_symlink() \
                or any(c not in "0123456789abcdef" for c in key):
            continue
        try:
            path.unlink()
        except FileNotFoundError:
            continue
        removed.append(path.name)
    return removed


#: the labels of every shape an index at ``db`` had, by name, in ``<db>.parts/``
LABEL_STORE = "labels.json"
LABEL_FORMAT = "pcshape.labels/1"


def _read_label_store(parts: Path) -> dict[str, str]:
    """The label store of a checkpoint folder ({} when missing, foreign or damaged: the
    labels of the database replaced still count)."""
    try:
        with open(parts / LABEL_STORE, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("format") != LABEL_FORMAT \
            or not isinstance(data.get("labels"), dict):
        return {}
    return {n: lab for n, lab in data["labels"].items()
            if isinstance(n, str) and isinstance(lab, str) and "\0" not in lab}


def _write_label_store(parts: Path, labels: dict[str, str]) -> None:
    from .io.atomic import atomic_write

    with atomic_write(parts / LABEL_STORE, "w", encoding="utf-8") as fh:
        json.dump({"format": LABEL_FORMAT, "labels": dict(sorted(labels.items()))}, fh,
                  ensure_ascii=False, indent=0)


def _previous(db: Path) -> Any:
    """The shape index at ``db`` before this run (None: none, or unreadable)."""
    from .similarity.index import ShapeIndex

    if not db.exists():
        return None
    try:
        return ShapeIndex.load(db)
    except InputError:
        return None


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _show_worker_warnings(names: list[str], notes: dict[str, tuple[str, ...]]) -> None:
    """One ``PcshapeWarning`` per kind of warning the workers' files gave: the first file's
    text, and how many other files gave the same text up to its numbers (the PCDL's
    asymmetry warning, say, on every file of the batch, each with its own max |L - Lᵀ|)."""
    from .errors import PcshapeWarning

    groups: dict[str, list[tuple[str, str]]] = {}
    for name in names:
        for text in notes.get(name, ()):
            groups.setdefault(_NUMBER.sub("#", text), []).append((name, text))
    for found in groups.values():
        name, text = found[0]
        others = [n for n, _ in found[1:]]
        if others:
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            text += f" (likewise {len(others)} other file{'s' if len(others) > 1 else ''}: {shown})"
        warnings.warn(f"{name}: {text}", PcshapeWarning, stacklevel=user_stacklevel())


def _nothing_described(source, db, files, failed, not_input, previous, report) -> Exception:
    """The error of a run in which no file could be described: the commonest reason, and
    what became of the database."""
    where = os.fspath(source) if not isinstance(source, (list, tuple)) else None
    if not files:  # e.g. the folder held only the labels CSV
        return InputError(f"no readable cloud or mesh files ({' '.join(EXTENSIONS)})", where)
    counts: dict[str, int] = {}
    for _, reason in failed:
        counts[reason] = counts.get(reason, 0) + 1
    reason = max(counts, key=counts.get)  # the first of the commonest, in name order
    example = next(n for n, r in failed if r == reason)
    if previous is not None:
        kept = f"{os.fspath(db)} left unchanged ({len(previous)} shapes)"
    else:
        kept = f"{os.fspath(db)} {'left unchanged' if db.exists() else 'not written'}"
    message = (f"no file could be described ({len(failed)} of {len(files)} skipped; "
               f"{'all' if counts[reason] == len(failed) else str(counts[reason])} like "
               f"{example}: {reason}); {kept}")
    exc: Exception = (BatchError(message if where is None else f"{where}: {message}", report)
                      if not_input else InputError(message, where))
    exc.report = report  # type: ignore[attr-defined]
    return exc


def _assemble(files, results, build, label_of, fail) -> Any:
    """The index of every described file, in sorted-name order (so reruns agree);
    ``label_of(name)`` gives each one's label."""
    from .similarity.index import ShapeIndex
    from .similarity.pipeline import index_params

    # the build's params, not the first file's: one odd file that sorted first (a small
    # cloud's shorter ShapeDNA) had every other file refused as incompatible
    index = ShapeIndex(build["descriptor"], index_params(build), build=build)
    index.code = code_fingerprint()
    for name, _ in files:
        descriptor = results.get(name)
        if descriptor is None:
            continue
        try:
            index.add(name, descriptor, label_of(name))
        except ValueError as exc:  # e.g. a cloud too small for k eigenpairs
            fail(name, str(exc))
    return index


__all__ = ["BatchError", "BatchReport", "Described", "EXTENSIONS", "Failure", "code_fingerprint",
           "dask_client", "describe_file", "expand", "index_files", "label_for", "part_key",
           "read_labels"]
