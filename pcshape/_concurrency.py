"""Process-wide state that pcshape changes for a while, made safe for calls from threads.

Python's warning filters and the BLAS thread pools belong to the whole process. The
stdlib's ``warnings.catch_warnings()`` and threadpoolctl's ``threadpool_limits`` save that
state on entry and put it back on exit, so two calls that overlap in threads (A enters, B
enters, A leaves, B leaves) end with B restoring what it saw on entry, A's change included:
after 3 threads ran ``eigensystem(method="fast")`` every warning of the process stayed
ignored.

* :func:`quiet_notes` hides pcshape's own :class:`~pcshape.errors.PcshapeWarning` notes,
  in the calling thread (context) only, for as long as it is entered: an internal call
  (the fast mode's subsample) says nothing the user's call has not said. It neither
  snapshots nor restores the filter list, so no interleaving can leave it changed.
* :func:`filters_lock` is the one lock under which pcshape's remaining (short, third-party)
  ``catch_warnings`` blocks run, so that they never overlap each other or a
  :func:`quiet_notes` entry or exit.

Long computations never run under the lock: only the few list and pool updates do.
"""
from __future__ import annotations

import contextlib
import contextvars
import threading
import warnings
from collections.abc import Iterator

# one lock for every change pcshape makes to warnings.filters
_LOCK = threading.RLock()

# how many quiet_notes blocks the current context (thread, or asyncio task) is inside
_QUIET_DEPTH: contextvars.ContextVar[int] = contextvars.ContextVar("pcshape_quiet_notes",
                                                                   default=0)


class _InQuietBlock:
    """Stands in a warning filter's *message* slot, which the warnings machinery calls as
    ``.match(text)`` (a compiled regex elsewhere): matches only in a context inside
    :func:`quiet_notes`, so the filter is inert for every other thread."""

    def match(self, text: str) -> bool:
        return _QUIET_DEPTH.get() > 0

    def __repr__(self) -> str:  # how warnings.filters shows it
        return "<pcshape: inside an internal call>"


_MATCHER = _InQuietBlock()
_quiet_users = 0  # quiet_notes blocks open in all threads together (under _LOCK)


def _filter() -> tuple:
    from .errors import PcshapeWarning

    return ("ignore", _MATCHER, PcshapeWarning, None, 0)


def _has_filter() -> bool:
    return any(f[1] is _MATCHER for f in warnings.filters)


@contextlib.contextmanager
def quiet_notes() -> Iterator[None]:
    """Hide the :class:`~pcshape.errors.PcshapeWarning` s that the calling thread emits
    inside the block; warnings of every other category, and every other thread's, pass.

    One filter (``ignore`` PcshapeWarning, its message matcher true only inside such a
    block) is at the front of ``warnings.filters`` while any thread is inside one; the
    last block to leave removes it by identity, so the list is left as the block found it
    (plus whatever other code changed meanwhile). Adding or removing it does not bump the
    filters' version, and needs not: it only ignores, so it never records a warning in a
    ``__warningregistry__``, and outside the block it matches nothing.
    """
    global _quiet_users
    token = _QUIET_DEPTH.set(_QUIET_DEPTH.get() + 1)
    with _LOCK:
        _quiet_users += 1
        # also when other blocks are open: user code may have replaced the list meanwhile
        if not _has_filter():
            warnings.filters.insert(0, _filter())
    try:
        yield
    finally:
        _QUIET_DEPTH.reset(token)
        with _LOCK:
            _quiet_users -= 1
            if _quiet_users == 0:
                warnings.filters[:] = [f for f in warnings.filters if f[1] is not _MATCHER]


def filters_lock() -> threading.RLock:
    """The lock to hold around a ``warnings.catch_warnings()`` block (keep it to short,
    third-party calls: every other thread's pcshape block waits for it)."""
    return _LOCK
