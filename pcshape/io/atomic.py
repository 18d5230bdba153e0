"""Atomic output: write to a temporary file in the same folder, then rename into place.

An existing file at the destination is only ever replaced by a complete new one, so a
crash or ``kill -9`` mid-write leaves either the old file or the new one, never a torn one.

* Temporary files are named ``.STEM.pcshape-HOST-PID-XXXXXXXX.tmp[.EXT]`` (``HOST`` a short
  tag of this machine and PID namespace, ``STEM`` shortened with a hash where the whole name
  would pass the file system's name limit). The first write into a folder removes the ones of
  that pattern left by dead processes of this machine (``kill -9``, a power cut); nothing else.
* An output that is a symbolic link is written through: its target is replaced (in the
  target's folder), the link stays.
* Errors (``No space left on device`` while writing, syncing or renaming) name the output.
* :func:`atomic_outputs` replaces several files as a set; ``atomic_write`` and
  ``atomic_path`` called inside its block (by ``PointCloud.write``, ``Eigensystem.save``,
  the picture writers) join the set instead of replacing their file at once. The renames of
  a set hold an exclusive ``flock`` on each folder they touch, so two commands writing the
  same outputs at once leave one command's complete set, never a mix.
"""
from __future__ import annotations

import contextlib
import contextvars
import errno
import hashlib
import os
import re
import signal
import socket
import tempfile
import threading
from typing import IO, Iterator

# the set that atomic_write/atomic_path join, inside an ``atomic_outputs`` block (per thread
# and per task: a contextvar, so a worker thread's writes are its own)
_ACTIVE: contextvars.ContextVar["OutputSet | None"] = contextvars.ContextVar(
    "pcshape_atomic_outputs", default=None)

_RANDOM = 8  # characters mkstemp puts between prefix and suffix
_MAX_EXT = 16  # a longer "extension" is no writer's format: not kept on the temporary name
_TEMP_NAME = re.compile(r"^\..*\.pcshape-(?P<host>[0-9a-f]{6})-(?P<pid>[0-9]+)-[a-z0-9_]{%d}"
                        r"\.tmp(\.[^.]*)?$" % _RANDOM)
_swept: set[str] = set()
_swept_lock = threading.Lock()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _output_mode(path: str) -> int:
    """The permissions a plain ``open(path, "w")`` would give: an existing file's, else umask's.

    (``mkstemp`` creates 0600 files, which would make outputs unreadable to other users.)
    """
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        return 0o666 & ~_umask()


def _host_tag() -> str:
    """Six hex digits naming this machine and PID namespace.

    A PID only says "dead" on the machine (and in the PID namespace) that wrote it: a folder
    on NFS or a bind mount is shared with processes whose PIDs we cannot check, and their
    temporary files must be left alone.
    """
    try:
        namespace = str(os.stat("/proc/self/ns/pid").st_ino)
    except OSError:
        namespace = ""
    return hashlib.sha1(f"{socket.gethostname()}/{namespace}".encode()).hexdigest()[:6]


_HOST = _host_tag()


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return True  # not a PID we wrote: leave the file
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: alive, another user's
        return True
    return True


def remove_stale_temporaries(folder: str | os.PathLike) -> list[str]:
    """Remove pcshape temporary files in ``folder`` left by dead processes of this machine.

    Only regular files of this module's naming pattern, with this machine's tag and the PID
    of a process that no longer exists, are removed (a ``kill -9`` or a power cut mid-write
    leaves one, up to the size of the output). Returns the names removed.
    """
    folder = os.fspath(folder)
    removed = []
    own = os.getpid()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _TEMP_NAME.match(entry.name)
        if match is None or match["host"] != _HOST:
            continue
        pid = int(match["pid"])
        try:
            if pid == own or not entry.is_file(follow_symlinks=False) or _pid_alive(pid):
                continue
            os.unlink(entry.path)
        except OSError:
            continue
        removed.append(entry.name)
    return removed


def _sweep_once(folder: str) -> None:
    """Stale temporaries are looked for once per folder and process (a scandir each)."""
    key = os.path.abspath(folder)
    with _swept_lock:
        if key in _swept:
            return
        _swept.add(key)
    remove_stale_temporaries(key)


def _name_max(folder: str) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        return 255


def _temp_affixes(folder: str, base: str, suffix: str) -> tuple[str, str]:
    """mkstemp's prefix and suffix for an output named ``base``, within the name limit.

    ``.STEM.pcshape-HOST-PID-`` + 8 random characters + ``.tmp.EXT`` adds about 40 bytes;
    a stem that would pass the limit keeps its start and gets a hash of the whole in place
    of its end, so any name the file system accepts can be written.
    """
    stem, ext = os.path.splitext(base)
    if len(ext) > _MAX_EXT:
        stem, ext = base, ""
    suffix = suffix + ext
    tail = f".pcshape-{_HOST}-{os.getpid()}-"
    room = _name_max(folder) - len(os.fsencode("." + tail + suffix)) - _RANDOM
    if len(os.fsencode(stem)) > room:
        digest = "~" + hashlib.sha1(os.fsencode(stem)).hexdigest()[:10]
        keep = stem
        while keep and len(os.fsencode(keep + digest)) > room:
            keep = keep[:-1]
        stem = keep + digest
    return "." + stem + tail, suffix


def _resolve(path: str) -> str:
    """Where ``path``'s content goes: a symbolic link's target (the link stays a link)."""
    if os.path.islink(path):
        return os.path.realpath(path)
    return path


def _named(exc: OSError, path: str) -> OSError:
    """``exc`` naming the output ``path`` (not a temporary file, not nothing)."""
    return type(exc)(exc.errno, exc.strerror or str(exc), path)


def _temp_beside(path: str, suffix: str, shown: str | None = None) -> tuple[int, str]:
    """mkstemp in ``path``'s folder; errors name ``shown`` (the user's path), not the temporary."""
    shown = path if shown is None else shown
    if os.path.isdir(path):
        raise IsADirectoryError(errno.EISDIR, "is a directory, not a file", shown)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    try:
        os.makedirs(folder, exist_ok=True)
        _sweep_once(folder)
        prefix, suffix = _temp_affixes(folder, base, suffix)
        return tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot write into {folder}: {exc.strerror}",
                        shown) from None


def _replace(tmp: str, path: str, shown: str | None = None) -> None:
    try:
        os.replace(tmp, path)
    except OSError as exc:
        raise _named(exc, path if shown is None else shown) from None


def _sync_file(tmp: str, final: str, shown: str) -> None:
    try:
        with open(tmp, "rb+") as fh:
            os.fchmod(fh.fileno(), _output_mode(final))
            os.fsync(fh.fileno())
    except OSError as exc:
        raise _named(exc, shown) from None


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", **open_kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync it and rename it to ``path``.

    Inside an :func:`atomic_outputs` block the rename waits for the block's end, with the
    other files of the set.
    """
    shown = os.fspath(path)
    final = _resolve(shown)
    outputs = _ACTIVE.get()
    fd, tmp = _temp_beside(final, ".tmp", shown)
    try:
        try:
            os.fchmod(fd, _output_mode(final))
            with os.fdopen(fd, mode, **open_kwargs) as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:  # a full disk while writing, flushing or closing
            if exc.filename not in (None, tmp):
                raise
            raise _named(exc, shown) from None
        if outputs is not None and not outputs._owns(final):
            outputs._adopt(tmp, final, shown)
        else:  # also when the file written is itself a temporary of the set
            _replace(tmp, final, shown)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_path(path: str | os.PathLike) -> "contextlib.AbstractContextManager[str]":
    """A temporary path beside ``path`` for libraries that insist on writing by name.

    On success the temporary file is renamed to ``path`` (inside :func:`atomic_outputs`: at
    the block's end, with the set); on failure it is removed.
    """
    return _atomic_path(os.fspath(path))


@contextlib.contextmanager
def _atomic_path(shown: str) -> Iterator[str]:
    final = _resolve(shown)
    outputs = _ACTIVE.get()
    fd, tmp = _temp_beside(final, ".tmp", shown)  # _temp_affixes adds the extension
    os.close(fd)
    try:
        try:
            yield tmp
        except OSError as exc:
            if exc.filename not in (None, tmp):
                raise
            raise _named(exc, shown) from None
        _sync_file(tmp, final, shown)
        if outputs is not None and not outputs._owns(final):
            outputs._adopt(tmp, final, shown)
        else:
            _replace(tmp, final, shown)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def _folders_locked(folders: list[str]) -> Iterator[None]:
    """Exclusive ``flock`` on each folder (sorted, so two sets cannot deadlock).

    The folder itself is locked, so no lock file is left among the outputs. Where a folder
    cannot be flock-ed (NFS emulates flock with POSIX locks, which need a file open for
    writing), a hidden ``.pcshape.lock`` file in it is used; where that fails too (no lock
    daemon, a read-only lock file), the set is committed unlocked, as before.
    """
    try:
        import fcntl
    except ImportError:  # not POSIX: no locking
        yield
        return
    held: list[int] = []
    try:
        for folder in sorted(set(folders)):
            for opener in (lambda: os.open(folder, os.O_RDONLY),
                           lambda: os.open(os.path.join(folder, ".pcshape.lock"),
                                           os.O_RDWR | os.O_CREAT, 0o666)):
                try:
                    fd = opener()
                except OSError:
                    continue
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX)
                except OSError:  # EBADF/ENOLCK/EOPNOTSUPP: try the next way, else go unlocked
                    os.close(fd)
                    continue
                except BaseException:
                    os.close(fd)
                    raise
                held.append(fd)
                break
        yield
    finally:
        for fd in held:  # closing releases the lock
            os.close(fd)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Ctrl-C, SIGTERM and SIGHUP wait until the renames are done (in the main thread).

    A signal between two renames would leave half a new set beside half the old one; the
    renames take microseconds, so holding the signals off costs nothing. The Python-level
    handlers are swapped for ones that only note the signal, which is then raised again
    after the renames: blocking the signal in this thread alone (pthread_sigmask) let the
    kernel hand it to another thread (the progress ticker, a BLAS thread), and Python then
    raised in this one between two renames anyway. Ignored signals stay ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield  # handlers can only be set in the main thread; other threads never run them
        return
    noted: list[int] = []
    previous = {}
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        num = getattr(signal, name, None)
        if num is None or signal.getsignal(num) in (signal.SIG_IGN, None):
            continue
        previous[num] = signal.signal(num, lambda signum, frame: noted.append(signum))
    try:
        yield
    finally:
        for num, old in previous.items():
            signal.signal(num, old)
        if noted:
            signal.raise_signal(noted[0])  # now, with the caller's own handler


class OutputSet:
    """Temporary paths for files that must replace their old versions together.

    Obtained from :func:`atomic_outputs`; :meth:`path` gives a temporary beside each final
    path (with its extension, for writers that dispatch on it).
    """

    def __init__(self) -> None:
        # (temporary, final path, the user's name for it, synced already)
        self._pending: list[tuple[str, str, str, bool]] = []
        self._current: str | None = None

    def path(self, final: str | os.PathLike) -> str:
        """A temporary path to write ``final``'s new content to."""
        shown = os.fspath(final)
        resolved = _resolve(shown)
        fd, tmp = _temp_beside(resolved, ".tmp", shown)  # _temp_affixes adds the extension
        os.close(fd)
        self._add(tmp, resolved, shown, False)
        self._current = shown
        return tmp

    def _owns(self, path: str) -> bool:
        path = os.path.abspath(path)
        return any(os.path.abspath(tmp) == path for tmp, *_ in self._pending)

    def _adopt(self, tmp: str, final: str, shown: str) -> None:
        """A complete, synced temporary written by atomic_write/atomic_path inside the block."""
        self._add(tmp, final, shown, True)

    def _add(self, tmp: str, final: str, shown: str, synced: bool) -> None:
        key = os.path.abspath(final)
        for i, (old, other, *_) in enumerate(self._pending):
            if os.path.abspath(other) == key:  # the same output written twice: the last wins
                with contextlib.suppress(OSError):
                    os.unlink(old)
                del self._pending[i]
                break
        self._pending.append((tmp, final, shown, synced))

    def _name_error(self, exc: OSError) -> OSError | None:
        """``exc`` naming the output being written, where it names none or a temporary."""
        for tmp, _, shown, _ in self._pending:
            if exc.filename == tmp:
                return _named(exc, shown)
        if exc.filename is None and self._current is not None:
            return _named(exc, self._current)
        return None

    def _commit(self) -> None:
        for tmp, final, shown, synced in self._pending:  # everything on disk first
            if not synced:
                _sync_file(tmp, final, shown)
        folders = [os.path.dirname(os.path.abspath(final)) for _, final, *_ in self._pending]
        with _folders_locked(folders), _signals_held():
            for tmp, final, shown, _ in self._pending:
                _replace(tmp, final, shown)
            self._pending.clear()
            for folder in sorted(set(folders)):  # the renames themselves on disk
                with contextlib.suppress(OSError):
                    fd = os.open(folder, os.O_RDONLY)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)

    def _discard(self, since: int = 0) -> None:
        for tmp, *_ in self._pending[since:]:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        del self._pending[since:]


@contextlib.contextmanager
def atomic_outputs() -> Iterator[OutputSet]:
    """Write several files that describe one result, so that they are replaced as a set.

    Each file goes to a temporary beside it (``outputs.path(final)``, or any
    ``atomic_write``/``atomic_path`` inside the block); only when the block ends without an
    error are they all synced and renamed into place, under an exclusive lock on their
    folders, so a failure part way (a full disk while writing the third file) leaves the
    previous run's files as they were, not a new ``labels.txt`` beside an old
    ``segments.json``, and two commands committing at once leave one's complete set.
    A block inside another joins the outer set.
    """
    outer = _ACTIVE.get()
    if outer is not None:
        mark = len(outer._pending)
        try:
            yield outer
        except BaseException:
            outer._discard(mark)
            raise
        return
    outputs = OutputSet()
    token = _ACTIVE.set(outputs)
    try:
        try:
            yield outputs
        except OSError as exc:
            named = outputs._name_error(exc)
            if named is None:
                raise
            raise named from None
        finally:
            _ACTIVE.reset(token)
        outputs._commit()
    except BaseException:
        outputs._discard()
        raise
