"""numba, as pcshape's compiled kernels import it: with Ctrl-C kept while numba compiles.

A ``KeyboardInterrupt`` that Python raises where exceptions cannot propagate is printed as
"Exception ignored ..." and dropped. While numba compiles there are two such places: LLVM's
ctypes callbacks to numba (compiling, loading from or saving to the on-disk cache) and the
weakref callbacks and ``__del__`` methods the garbage collector runs amid numba's many
allocations. A Ctrl-C during the SPCL's cold-cache compile (30-45 s) was lost in 2 of 20
runs (measured under load: one ran on and wrote its output, exit 0; one died of "no
compiled object yet", exit 1). A Ctrl-C at an unlucky moment can also leave numba's own
first-time set-up half done, breaking every later compile in the process.

Importing this module registers listeners on numba's events (process-wide: they serve
every numba compile in the process, the user's own included). While the main thread holds
numba's compiler lock, Ctrl-C, SIGTERM and SIGHUP go to a handler that only keeps them; they
are handed to the caller's own handlers at the next safe point: the start or end of a
compiler pass, or the compiler lock's acquisition or release, outside any LLVM call (numba
expects exceptions there; on a cold compile of the pipeline's kernels such points came a
median of under 1 ms apart, 58 ms at the 99th percentile, 2.5 s at most). A signal that
arrives while this thread does not hold the lock (waiting for another thread's compile, or
after an end event that an exception skipped) puts the caller's handlers back and is
handled at once. Not at the LLVM lock's release: llvmlite runs its release callbacks before
releasing it, and an exception there would leave it held.
"""
from __future__ import annotations

import signal
import threading
from typing import Any

import numba
from numba import njit, prange
from numba.core import event
from numba.core.compiler_lock import global_compiler_lock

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


def _compiling() -> bool:
    """Whether this thread holds numba's compiler lock."""
    return bool(global_compiler_lock.is_locked())


class _SignalsKeptWhileCompiling(event.Listener):
    """Swaps the handlers in when the main thread asks for the compiler lock, hands kept
    signals over at safe points, and puts the caller's handlers back when the main thread
    no longer holds the lock. Ownership of the lock, not a count of events, decides: numba
    broadcasts the start before acquiring and the end after releasing, so an exception in
    either gap skips one of them."""

    def __init__(self) -> None:
        self._previous: dict[int, Any] = {}
        self._kept: list[int] = []

    # -- the handler ------------------------------------------------------------------
    def _handler(self, signum: int, frame: Any) -> None:
        if signum not in self._kept:  # Python too runs a handler once per burst of one signal
            self._kept.append(signum)
        if not _compiling():  # waiting for the lock, or an end event was skipped: at once
            self._restore()
            self._deliver(frame)

    # -- safe points ------------------------------------------------------------------
    def _deliver(self, frame: Any = None) -> None:
        """Hand the kept signals to the caller's handlers, in arrival order; one that
        raises ends the delivery (the others stay kept for the next safe point)."""
        while self._kept:
            signum = self._kept.pop(0)
            handler = self._previous.get(signum) or signal.getsignal(signum)
            if callable(handler) and handler != self._handler:
                handler(signum, frame)

    def at_safe_point(self) -> None:
        if (threading.current_thread() is threading.main_thread() and self._kept
                and not _in_llvm_call()):
            self._deliver()

    def _install(self) -> None:
        if self._previous:
            return  # ours already (a nested acquisition)
        for name in _NAMES:
            num = getattr(signal, name, None)
            current = signal.getsignal(num) if num is not None else None
            # ignored, the system's default (the process dies: nothing is lost) or set
            # outside Python: left alone
            if callable(current) and current != self._handler:
                self._previous[num] = current
                signal.signal(num, self._handler)

    def _restore(self) -> None:
        previous, self._previous = self._previous, {}
        for num, handler in previous.items():
            if signal.getsignal(num) == self._handler:  # not if the caller set another since
                signal.signal(num, handler)

    # -- numba's events -----------------------------------------------------------------
    def on_start(self, event: event.Event) -> None:
        if threading.current_thread() is not threading.main_thread():
            return  # signal handlers run in the main thread only
        self.at_safe_point()
        self._install()

    def on_end(self, event: event.Event) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        if _compiling():  # a nested release: the outer compile goes on
            self.at_safe_point()
            return
        self._restore()  # the lock is released before this event: safe to raise
        self._deliver()


class _AtCompilerPasses(event.Listener):
    """A compiler pass's start and end: numba's own Python, outside LLVM."""

    def __init__(self, kept: _SignalsKeptWhileCompiling) -> None:
        self._kept = kept

    def on_start(self, event: event.Event) -> None:
        self._kept.at_safe_point()

    on_end = on_start


_KEPT = _SignalsKeptWhileCompiling()
event.register("numba:compiler_lock", _KEPT)  # once: a module is imported once
event.register("numba:run_pass", _AtCompilerPasses(_KEPT))
