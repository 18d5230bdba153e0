"""Atomic output: write to a temporary file in the same folder, then rename into place.

An existing file at the destination is only ever replaced by a complete new one, so a
crash or ``kill -9`` mid-write leaves either the old file or the new one, never a torn one.
"""
from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from typing import IO, Iterator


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


def _temp_beside(path: str, suffix: str) -> tuple[int, str]:
    """mkstemp in ``path``'s folder; errors name ``path``, not the temporary file."""
    if os.path.isdir(path):
        raise IsADirectoryError(errno.EISDIR, "is a directory, not a file", path)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    try:
        os.makedirs(folder, exist_ok=True)
        return tempfile.mkstemp(prefix="." + os.path.splitext(base)[0] + ".", suffix=suffix,
                                dir=folder)
    except OSError as exc:
        raise type(exc)(exc.errno, f"cannot write into {folder}: {exc.strerror}",
                        path) from None


def _replace(tmp: str, path: str) -> None:
    try:
        os.replace(tmp, path)
    except OSError as exc:
        raise type(exc)(exc.errno, exc.strerror, path) from None


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", **open_kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success fsync it and rename it to ``path``."""
    path = os.fspath(path)
    fd, tmp = _temp_beside(path, ".tmp")
    try:
        os.fchmod(fd, _output_mode(path))
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_path(path: str | os.PathLike) -> "contextlib.AbstractContextManager[str]":
    """A temporary path beside ``path`` for libraries that insist on writing by name.

    On success the temporary file is renamed to ``path``; on failure it is removed.
    """
    return _atomic_path(os.fspath(path))


@contextlib.contextmanager
def _atomic_path(path: str) -> Iterator[str]:
    fd, tmp = _temp_beside(path, ".tmp" + os.path.splitext(path)[1])
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fchmod(fh.fileno(), _output_mode(path))
            os.fsync(fh.fileno())
        _replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class OutputSet:
    """Temporary paths for files that must replace their old versions together.

    Obtained from :func:`atomic_outputs`; :meth:`path` gives a temporary beside each final
    path (with its extension, for writers that dispatch on it).
    """

    def __init__(self) -> None:
        self._pending: list[tuple[str, str]] = []

    def path(self, final: str | os.PathLike) -> str:
        """A temporary path to write ``final``'s new content to."""
        final = os.fspath(final)
        fd, tmp = _temp_beside(final, ".tmp" + os.path.splitext(final)[1])
        os.close(fd)
        self._pending.append((tmp, final))
        return tmp

    def _commit(self) -> None:
        for tmp, final in self._pending:  # everything on disk before anything replaced
            with open(tmp, "rb+") as fh:
                os.fchmod(fh.fileno(), _output_mode(final))
                os.fsync(fh.fileno())
        for tmp, final in self._pending:
            _replace(tmp, final)
        self._pending.clear()

    def _discard(self) -> None:
        for tmp, _ in self._pending:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self._pending.clear()


@contextlib.contextmanager
def atomic_outputs() -> Iterator[OutputSet]:
    """Write several files that describe one result, so that they are replaced as a set.

    Each file goes to a temporary beside it (``outputs.path(final)``); only when the block
    ends without an error are they all synced and renamed into place, so a failure part way
    (a full disk while writing the third file) leaves the previous run's files as they were,
    not a new ``labels.txt`` beside an old ``segments.json``.
    """
    outputs = OutputSet()
    try:
        yield outputs
        outputs._commit()
    except BaseException:
        outputs._discard()
        raise
