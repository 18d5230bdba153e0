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

The kernels' *calls* have the same hole. A compiled kernel that returns arrays runs Python
code (numba's ``_numba_unpickle``) as it boxes its result; a Ctrl-C that arrived during the
computation is raised there, and numba's compiled wrapper does not expect an exception
there. The run then dies with "SystemError: CPUDispatcher(...) returned a result with an
exception set" or a segmentation fault (``pcshape hks`` on 300,000 points, SIGINT / SIGHUP /
SIGTERM 6 s in, during the SPCL's geometry kernel: 5 of 16 runs exit 130 / 129 / 143 as
documented, 8 crash with exit 139, 3 with the SystemError; numba issue 2324). So :func:`njit`
here makes dispatchers whose calls from the main thread keep these signals in the same way,
and hand them over once the call has returned (or at a compile's safe point, where raising
is safe). Calls between kernels are native and do not pass through this.
"""
from __future__ import annotations

import signal
import threading
from typing import Any

import numba
from numba import prange
from numba.core import event
from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import CPUDispatcher

__all__ = ["add_compile_hook", "numba", "njit", "prange"]

_NAMES = ("SIGINT", "SIGTERM", "SIGHUP")


def _swap_in(handler: Any) -> dict[int, Any]:
    """Install ``handler`` for each of :data:`_NAMES` that has a Python handler; the handlers
    it replaced. Ignored, the system's default (the process dies: nothing is lost) or set
    outside Python: left alone."""
    previous = {}
    for name in _NAMES:
        num = getattr(signal, name, None)
        current = signal.getsignal(num) if num is not None else None
        if callable(current) and current != handler:
            previous[num] = current
            signal.signal(num, handler)
    return previous


def _swap_back(previous: dict[int, Any], handler: Any) -> None:
    """Put back what :func:`_swap_in` replaced, where ``handler`` is still installed (not
    where the caller has set another since)."""
    for num, old in previous.items():
        if signal.getsignal(num) == handler:
            signal.signal(num, old)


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
    #: true while kept signals are handed to the caller's handlers at a safe point: a
    #: kernel call's own keeping handler (_CALLS) may raise then
    delivering = False

    def _deliver(self, frame: Any = None) -> None:
        """Hand the kept signals to the caller's handlers, in arrival order; one that
        raises ends the delivery (the others stay kept for the next safe point)."""
        self.delivering = True
        try:
            while self._kept:
                signum = self._kept.pop(0)
                handler = self._previous.get(signum) or signal.getsignal(signum)
                if callable(handler) and handler != self._handler:
                    handler(signum, frame)
        finally:
            self.delivering = False

    def at_safe_point(self) -> None:
        if (threading.current_thread() is threading.main_thread() and self._kept
                and not _in_llvm_call()):
            self._deliver()

    def _install(self) -> None:
        if self._previous:
            return  # ours already (a nested acquisition)
        self._previous = _swap_in(self._handler)

    def _restore(self) -> None:
        previous, self._previous = self._previous, {}
        _swap_back(previous, self._handler)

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


class _SignalsKeptDuringCalls:
    """Keeps Ctrl-C, SIGTERM and SIGHUP while the main thread is inside a kernel's call,
    and hands them to the handlers it replaced once the outermost call returns. At a
    compile's safe point (the compile listener hands its kept signals to this handler,
    ``_KEPT.delivering``) they are handed over at once: raising is safe there."""

    def __init__(self) -> None:
        self._depth = 0
        self._previous: dict[int, Any] = {}
        self._kept: list[int] = []

    def _handler(self, signum: int, frame: Any) -> None:
        if signum not in self._kept:
            self._kept.append(signum)
        if _KEPT.delivering:
            self._deliver(frame)

    def _deliver(self, frame: Any = None) -> None:
        while self._kept:
            signum = self._kept.pop(0)
            handler = self._previous.get(signum)
            if handler is None:  # restored already: whatever is installed now
                handler = signal.getsignal(signum)
            if callable(handler) and handler != self._handler:
                handler(signum, frame)

    def enter(self) -> bool:
        """Start keeping (main thread only: no other thread runs signal handlers)."""
        if threading.current_thread() is not threading.main_thread():
            return False
        self._depth += 1
        if self._depth == 1:
            self._previous = _swap_in(self._handler)
        return True

    def leave(self) -> None:
        self._depth -= 1
        if self._depth:
            return
        previous, self._previous = self._previous, {}
        _swap_back(previous, self._handler)
        # the handlers are back: the kept signals are raised again, all pending at once, so
        # that Python runs them as it runs any: one whose handler raises leaves the others
        # for its next check (handing them over one by one lost every one after a raise)
        kept = [num for num in self._kept if callable(signal.getsignal(num))]
        self._kept = []
        if not kept:
            return
        if hasattr(signal, "pthread_sigmask"):
            mask = signal.pthread_sigmask(signal.SIG_BLOCK, kept)
            try:
                for signum in kept:
                    signal.raise_signal(signum)  # pending until the mask is restored
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        else:  # no signal masks (Windows): one by one
            for signum in kept:
                signal.raise_signal(signum)


_CALLS = _SignalsKeptDuringCalls()


class _CompileHooks(event.Listener):
    """Calls each hook of :func:`add_compile_hook` as a compile of one of pcshape's kernels
    starts. numba broadcasts ``numba:compile`` on a cache miss only (a kernel loaded from
    its on-disk cache sends none), so this is how a run learns that it is paying the one-off
    compile: about a minute on a cold cache, against seconds for the work itself."""

    def __init__(self) -> None:
        self.hooks: list[Any] = []

    def on_start(self, event: event.Event) -> None:
        dispatcher = (event.data or {}).get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", None) or ""
        if not module.startswith("pcshape.") or not self.hooks:
            return
        for hook in list(self.hooks):
            try:
                hook(dispatcher)
            except Exception:  # a display hook must never break a compile
                pass

    def on_end(self, event: event.Event) -> None:
        pass


_COMPILES = _CompileHooks()
event.register("numba:compile", _COMPILES)


def add_compile_hook(hook: Any) -> None:
    """Call ``hook(dispatcher)`` whenever one of pcshape's kernels starts compiling (not when
    it is loaded from numba's cache), in the compiling thread. Added once per hook."""
    if hook not in _COMPILES.hooks:
        _COMPILES.hooks.append(hook)


class SignalSafeDispatcher(CPUDispatcher):
    """A numba dispatcher whose calls from Python keep Ctrl-C, SIGTERM and SIGHUP until the
    kernel has returned (module docstring). Calls from other kernels are native."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if not _CALLS.enter():
            return super().__call__(*args, **kwargs)
        try:
            return super().__call__(*args, **kwargs)
        finally:
            _CALLS.leave()


def _signal_safe(dispatcher: Any) -> Any:
    if type(dispatcher) is CPUDispatcher:
        dispatcher.__class__ = SignalSafeDispatcher
    return dispatcher


def njit(*args: Any, **kwargs: Any) -> Any:
    """``numba.njit``, making :class:`SignalSafeDispatcher` s: ``@njit``, ``@njit(...)``."""
    made = numba.njit(*args, **kwargs)
    if isinstance(made, CPUDispatcher):
        return _signal_safe(made)

    def decorate(func: Any) -> Any:
        return _signal_safe(made(func))

    return decorate
