"""numba, as pcshape's compiled kernels import it: with Ctrl-C kept while numba compiles.

LLVM hands object code to numba through ctypes callbacks (while compiling, and while loading
from or saving to the on-disk cache), and a ``KeyboardInterrupt`` raised inside one is
printed as "Exception ignored on calling ctypes callback function" and dropped. A Ctrl-C
during the SPCL's cold-cache compile (30-45 s) was then lost in 2 of 20 runs (measured, under
load: one ran on and wrote its output, exit 0; one died of "no compiled object yet", exit 1).

Importing this module registers listeners on numba's events. While numba's compiler lock is
held (compiling, loading or saving the cache: every place LLVM calls back into Python) in the
main thread, Ctrl-C, SIGTERM and SIGHUP go to a handler that acts at once, as the caller's
own handler would, unless this thread is inside an LLVM call (it holds llvmlite's lock, which
every such call takes and every callback runs under). There the signal is noted, and raised at
the next point that is safe: the start or end of a compiler pass outside LLVM, or the release
of the compiler lock. Raising on the LLVM lock's own release is not safe: llvmlite runs its
release callbacks before it releases that lock, so an exception there leaves it held.
"""
from __future__ import annotations

import signal
import threading
from typing import Any, Callable

import numba
from numba import njit, prange
from numba.core import event

__all__ = ["numba", "njit", "prange"]

_NAMES = ("SIGINT", "SIGTERM", "SIGHUP")


def _in_llvm_call() -> bool:
    """Whether this thread holds llvmlite's lock (True where that cannot be told)."""
    try:
        from llvmlite.binding import ffi

        # the RLock inside llvmlite's _LLVMLock: owned from its acquisition to its release,
        # release callbacks included (a depth counted in public lock callbacks is not)
        return bool(ffi.lib._lock._lock._is_owned())
    except Exception:  # another llvmlite: keep the signal until the compiler lock's release
        return True


class _SignalsKeptWhileCompiling(event.Listener):
    """On ``numba:compiler_lock`` (re-entrant, so nested): swaps the handlers in on the
    outermost acquisition, puts the caller's back on its release and delivers a kept signal."""

    def __init__(self) -> None:
        self._depth = 0
        self._previous: dict[int, Any] = {}
        self._kept: list[int] = []

    def _handler(self, signum: int, frame: Any) -> None:
        if _in_llvm_call():
            self._kept.append(signum)  # maybe inside a callback: an exception would be lost
        else:
            self._previous[signum](signum, frame)

    def deliver_if_safe(self) -> None:
        if self._kept and not _in_llvm_call():
            signum = self._kept[0]
            self._kept.clear()
            self._previous[signum](signum, None)

    def on_start(self, event: event.Event) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signal handlers run in the main thread only
        self._depth += 1
        if self._depth > 1:
            return
        self._kept.clear()
        self._previous = {}
        for name in _NAMES:
            num = getattr(signal, name, None)
            current = signal.getsignal(num) if num is not None else None
            # ignored, the system's default (the process dies: nothing is lost) or not set
            # from Python: left alone
            if callable(current):
                self._previous[num] = current
                signal.signal(num, self._handler)

    def on_end(self, event: event.Event) -> None:
        if threading.current_thread() is not threading.main_thread() or self._depth == 0:
            return
        self._depth -= 1
        if self._depth > 0:
            return
        previous, self._previous = self._previous, {}
        for num, handler in previous.items():
            signal.signal(num, handler)
        if self._kept:  # the compiler lock is released before this event: safe to raise
            signum = self._kept[0]
            self._kept.clear()
            previous[signum](signum, None)


class _AtCompilerPasses(event.Listener):
    """On ``numba:run_pass``: a compiler pass's start and end, in Python outside LLVM."""

    def __init__(self, deliver: Callable[[], None]) -> None:
        self._deliver = deliver

    def on_start(self, event: event.Event) -> None:
        if threading.current_thread() is threading.main_thread():
            self._deliver()

    on_end = on_start


_KEPT = _SignalsKeptWhileCompiling()
event.register("numba:compiler_lock", _KEPT)  # once: a module is imported once
event.register("numba:run_pass", _AtCompilerPasses(_KEPT.deliver_if_safe))
