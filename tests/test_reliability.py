"""Reliability (issue 8): memory guards, the eigensystem cache under corruption, interruptions."""
from __future__ import annotations

import io
import signal
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from pcshape import MemoryBudgetError
from pcshape.cli import main

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def small():
    from pcshape import datasets, eigensystem, spcl

    cloud = datasets.load("sphere", n=600, seed=1)
    op = spcl(cloud)
    return cloud, op, eigensystem(op, k=20)


@pytest.fixture
def cloud_file(tmp_path, small) -> Path:
    path = tmp_path / "sphere.npy"
    np.save(path, small[0].points)
    return path


# ---------------------------------------------------------------------- memory guards
def test_dense_heat_kernel_refused_up_front(small, monkeypatch):
    from pcshape import heat_kernel

    _, _, eig = small
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "1MB")  # 600² doubles = 2.9 MB
    with pytest.raises(MemoryBudgetError) as exc:
        heat_kernel(eig, 0.1, "all")
    msg = str(exc.value)
    assert "1 MB" in msg and "2.88 MB" in msg  # the budget and the size asked for
    assert "rows=" in msg and "PCSHAPE_MEMORY_BUDGET" in msg  # the ways out
    assert heat_kernel(eig, 0.1, rows=[0, 1]).shape == (2, 600)  # the way out works
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "none")
    assert heat_kernel(eig, 0.1, "all").shape == (600, 600)


def test_oversized_eigensystem_refused_before_solving(small, monkeypatch):
    from pcshape import eigensystem

    import pcshape.solvers
    import pcshape.spectrum

    _, op, _ = small
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "100kB")

    def attempted(*args, **kwargs):
        raise AssertionError("the solve was attempted before the budget refused it")

    # refused, not attempted: neither solver may be entered
    monkeypatch.setattr(pcshape.spectrum, "dense_solve", attempted)
    monkeypatch.setattr(pcshape.solvers, "shift_invert", attempted)
    with pytest.raises(MemoryBudgetError, match=r"eigensystem of 20 eigenpairs on 600 points.*"
                                                r"fewer eigenpairs"):
        eigensystem(op, k=20)


def test_default_budget_is_half_the_machine(monkeypatch):
    import psutil

    from pcshape.memory import memory_budget

    monkeypatch.delenv("PCSHAPE_MEMORY_BUDGET", raising=False)
    assert memory_budget() == psutil.virtual_memory().total // 2


def test_cli_memory_budget_option_and_environment(cloud_file, tmp_path, monkeypatch):
    out = tmp_path / "o.ply"
    rc, _, err = run_cli("hks", cloud_file, "-k", "20", "-o", out, "--memory-budget", "50kB")
    assert rc == 1 and not out.exists()
    assert err.startswith("pcshape: error: the eigensystem of 20 eigenpairs on 600 points")
    assert "50 kB" in err and err.count("\n") == 1
    # nothing on a 600-point cloud fits: the way out is the budget, and no "--subsample 600"
    assert "--memory-budget" in err and "--subsample 600" not in err
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "50kB")
    rc, _, err = run_cli("hks", cloud_file, "-k", "20", "-o", out)
    assert rc == 1 and "50 kB" in err
    rc, _, err = run_cli("hks", cloud_file, "-k", "20", "-o", out, "-q", "--memory-budget", "4GB")
    assert rc == 0 and out.exists(), err
    # the words that lift the limit in the variable lift it on the command line too
    for word in ("none", "unlimited", "0"):
        out.unlink()
        rc, _, err = run_cli("hks", cloud_file, "-k", "20", "-o", out, "-q", "--memory-budget", word)
        assert rc == 0 and out.exists(), err


def test_a_run_with_few_eigenpairs_is_priced_by_its_points_too(tmp_path):
    # the guard priced a run at 64 bytes per point and eigenpair alone: a 209,280-point scan at
    # k = 50 was estimated at 0.67 GB and peaked at 3.0 GB, through a 1 GB budget
    from pcshape.memory import eigensystem_run_bytes

    # the measured peaks (docs/reliability.md): table scene and milk_cartoon at k = 50 with
    # --fast and exact, at k = 300 exact; a 70,000-point sphere at k = 10
    assert eigensystem_run_bytes(209_280, 50, fast=True) >= 3.0e9
    assert eigensystem_run_bytes(241_407, 50, fast=True) >= 4.34e9
    assert eigensystem_run_bytes(209_280, 50) >= 2.2e9
    assert eigensystem_run_bytes(241_407, 300) >= 5.0e9
    assert 0.64e9 <= eigensystem_run_bytes(70_000, 10, backend="cholmod") <= 1e9
    # SuperLU (the default install): its fill grows like n log n. Peaks of pcshape hks -k 10
    # (fifteenth session): random spheres, 70k / 100k points 1.98 / 2.85 GB; the table scene
    # 7.41 GB (estimated 2.13 GB before, which let a 2 GB budget through a 2.85 GB run)
    assert eigensystem_run_bytes(70_000, 10, backend="superlu") >= 1.98e9
    assert eigensystem_run_bytes(100_000, 10, backend="superlu") >= 2.85e9
    assert eigensystem_run_bytes(209_280, 10, backend="superlu") >= 7.41e9
    assert eigensystem_run_bytes(209_280, 10, backend="superlu") <= 1.1 * 7.41e9
    assert eigensystem_run_bytes(15_000, 300, backend="superlu") >= 0.69e9
    for backend in ("superlu", "cholmod"):
        assert eigensystem_run_bytes(15_000, 300, backend=backend) <= 1e9
    path = tmp_path / "big.npy"
    from pcshape import datasets

    np.save(path, datasets.sphere(70_000, seed=0).points)
    out = tmp_path / "o.ply"
    rc, _, err = run_cli("hks", path, "-k", "10", "--fast", "-o", out, "--memory-budget", "1GB")
    assert rc == 1 and not out.exists() and "the eigensystem of 10 eigenpairs on 70000 points" in err
    assert "subsample the cloud" in err


# ----------------------------------------------------------------- eigensystem cache
def test_corrupt_or_foreign_cache_is_recomputed(cloud_file, tmp_path):
    cache = tmp_path / "cache"
    a, b, c = tmp_path / "a.ply", tmp_path / "b.ply", tmp_path / "c.ply"
    assert run_cli("hks", cloud_file, "-k", "20", "-t", "0.1", "-o", a, "--cache", cache)[0] == 0
    (entry,) = list(cache.glob("*.npz"))
    # truncated (a crash mid-copy, a full disk)
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    rc, _, err = run_cli("hks", cloud_file, "-k", "20", "-t", "0.1", "-o", b, "--cache", cache)
    assert rc == 0 and "pcshape: warning:" in err and "recomputing" in err
    assert a.read_bytes() == b.read_bytes()
    # foreign: a valid npz that is not an eigensystem
    np.savez(entry, values=np.arange(3.0))
    rc, _, err = run_cli("hks", cloud_file, "-k", "20", "-t", "0.1", "-o", c, "--cache", cache)
    assert rc == 0 and "recomputing" in err
    assert a.read_bytes() == c.read_bytes()
    # and the cache was repaired: the next run is a silent hit
    rc, _, err = run_cli("hks", cloud_file, "-k", "20", "-t", "0.1", "-o", c, "--cache", cache)
    assert rc == 0 and err == ""


def test_bad_eigensystem_file_is_an_input_error(tmp_path):
    from pcshape import Eigensystem, InputError

    bad = tmp_path / "eig.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(InputError, match=str(bad)):
        Eigensystem.load(bad)


# --------------------------------------------------------------------- interruptions
def test_ctrl_c_is_one_line_and_leaves_no_output(tmp_path):
    """SIGINT mid-computation: exit 130, one line, no traceback, no partial output file."""
    from pcshape import datasets

    big = tmp_path / "big.npy"
    np.save(big, datasets.load("torus", n=20000, seed=0).points)
    out = tmp_path / "o.ply"
    proc = subprocess.Popen([sys.executable, "-m", "pcshape", "hks", str(big), "-k", "200",
                             "-o", str(out), "-v"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        # wait until the work has started (the read stage is reported with -v)
        deadline = time.monotonic() + 60
        line = ""
        while "pcshape: read:" not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    # 130, or death by SIGINT itself (what `python -m` does after a caught Ctrl-C): a shell
    # shows both as $? = 130, and both tell a calling loop to stop
    assert proc.returncode in (130, -signal.SIGINT), err
    assert err.strip().splitlines()[-1] == "pcshape: error: interrupted"
    assert "Traceback" not in err
    assert not out.exists() and list(tmp_path.glob(".o*")) == []


def _llvm_calls_back(reached):
    """A ctypes callback run under llvmlite's lock, as its object-cache callbacks are."""
    import ctypes

    from llvmlite.binding import ffi

    def callback():
        signal.raise_signal(signal.SIGINT)
        reached.append("callback ran to its end")

    with ffi.lib._lock:
        ctypes.CFUNCTYPE(None)(callback)()
    reached.append("LLVM call returned")


def test_ctrl_c_inside_a_numba_callback_is_raised_after_the_compile():
    """LLVM calls numba back through ctypes while compiling or loading the cache; a
    KeyboardInterrupt raised in such a callback is printed as "Exception ignored" and lost,
    and a cold-cache run interrupted there ran on to write its output (exit 0, not 130)."""
    import pcshape._numba as kept
    from numba.core.compiler_lock import global_compiler_lock

    assert not kept._in_llvm_call()  # the probe reads this llvmlite's lock (else: held)
    reached: list[str] = []
    handler = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with global_compiler_lock:
            with global_compiler_lock:  # re-entrant: its release is the next safe point
                _llvm_calls_back(reached)
            reached.append("not reached: raised at the inner release")
    assert reached == ["callback ran to its end", "LLVM call returned"]
    assert signal.getsignal(signal.SIGINT) is handler


def test_ctrl_c_while_compiling_lands_at_the_next_compiler_pass():
    """Also where Python drops exceptions outside LLVM: a __del__ (or weakref callback)
    run by the garbage collector amid numba's allocations."""
    import gc

    import pcshape._numba  # noqa: F401
    from numba.core import event
    from numba.core.compiler_lock import global_compiler_lock

    reached: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        with global_compiler_lock:
            _llvm_calls_back(reached)
            with event.trigger_event("numba:run_pass", data={}):
                reached.append("not reached: raised as the pass starts")
    assert reached == ["callback ran to its end", "LLVM call returned"]

    class Collected:
        def __del__(self):
            signal.raise_signal(signal.SIGINT)
            reached.append("__del__ ran to its end")

    with pytest.raises(KeyboardInterrupt):
        with global_compiler_lock:
            obj = Collected()
            obj.cycle = obj
            del obj
            gc.collect()
            reached.append("compile went on to its release")
    assert reached[2:] == ["__del__ ran to its end", "compile went on to its release"]


def test_ctrl_c_while_waiting_for_another_threads_compile_is_at_once():
    """numba broadcasts the lock's start before acquiring it: a Ctrl-C while the main thread
    waited for a worker's compile left pcshape's handler installed for good."""
    import threading

    import pcshape._numba  # noqa: F401
    from numba.core import event
    from numba.core.compiler_lock import global_compiler_lock

    handler = signal.getsignal(signal.SIGINT)
    held, done = threading.Event(), threading.Event()

    def compile_elsewhere():
        with global_compiler_lock:
            held.set()
            done.wait(30)

    worker = threading.Thread(target=compile_elsewhere)
    worker.start()
    held.wait(30)
    main = threading.main_thread().ident
    threading.Timer(0.3, lambda: signal.pthread_kill(main, signal.SIGINT)).start()
    try:
        with pytest.raises(KeyboardInterrupt):
            with global_compiler_lock:
                pass
    finally:
        done.set()
        worker.join()
    assert signal.getsignal(signal.SIGINT) is handler
    # an end event skipped by an exception in the other gap: the next signal puts it right
    event.start_event("numba:compiler_lock")
    with pytest.raises(KeyboardInterrupt):
        signal.raise_signal(signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is handler


_SPIN = """
import os, signal, sys, threading, time
import numpy as np
from pcshape._numba import njit

@njit(cache=False)
def spin(n):
    out = np.zeros(4)
    for i in range(n):
        out[i % 4] += np.sqrt(i + 1.0)
    return out, out * 2.0, out > 1.0   # a tuple of arrays, as most of pcshape's kernels

spin(10)
def shoot():
    time.sleep(0.2)
    os.kill(os.getpid(), signal.SIGINT)
threading.Thread(target=shoot, daemon=True).start()
try:
    spin(600_000_000)  # about 1.5 s of native code: the signal lands inside
except KeyboardInterrupt:
    print("interrupted cleanly")
    sys.exit(7)
print("finished")
"""


def test_ctrl_c_during_a_kernel_is_raised_after_it_returns():
    """A Ctrl-C that arrived while a kernel ran was raised inside numba's boxing of the
    result (it calls _numba_unpickle): "SystemError: CPUDispatcher(...) returned a result
    with an exception set" in 3 of 3 runs of this script, and segmentation faults in
    pcshape's own runs (numba issue 2324). The dispatchers of pcshape._numba.njit keep it
    until the call has returned."""
    run = subprocess.run([sys.executable, "-c", _SPIN], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 7, run.stderr[-2000:]
    assert run.stdout.strip() == "interrupted cleanly"


def test_a_signal_kept_during_a_call_goes_to_the_callers_handler_after_it():
    from pcshape import _numba

    seen = []

    def mine(signum, frame):
        seen.append(signum)

    before = signal.signal(signal.SIGINT, mine)
    try:
        assert _numba._CALLS.enter()
        signal.raise_signal(signal.SIGINT)  # inside: kept
        assert seen == [] and signal.getsignal(signal.SIGINT) is not mine
        _numba._CALLS.leave()
        assert seen == [signal.SIGINT] and signal.getsignal(signal.SIGINT) is mine
    finally:
        signal.signal(signal.SIGINT, before)
    with pytest.raises(KeyboardInterrupt):  # Python's own handler, after the call
        assert _numba._CALLS.enter()
        try:
            signal.raise_signal(signal.SIGINT)
        finally:
            _numba._CALLS.leave()
    assert signal.getsignal(signal.SIGINT) is before
    # two kept signals, the first handler raising: the second still reaches its handler
    # (the first version handed them over in a loop, and the raise lost SIGTERM)
    terms = []
    old_term = signal.signal(signal.SIGTERM, lambda signum, frame: terms.append(signum))
    try:
        with pytest.raises(KeyboardInterrupt):
            assert _numba._CALLS.enter()
            try:
                signal.raise_signal(signal.SIGINT)
                signal.raise_signal(signal.SIGTERM)
            finally:
                _numba._CALLS.leave()
        for _ in range(3):  # the next checks of pending signals
            pass
        assert terms == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, old_term)


def test_every_kernel_of_pcshape_keeps_signals_during_its_calls():
    """A kernel made with numba.njit directly would have the old hole again."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import pcshape
    from pcshape._numba import SignalSafeDispatcher
    from pcshape.segmentation import heatwalk

    kernels = {}
    for info in pkgutil.walk_packages(pcshape.__path__, "pcshape."):
        if info.name.startswith(("pcshape.cli", "pcshape.viewer", "pcshape.__main__")):
            continue
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if isinstance(value, CPUDispatcher):
                kernels[f"{info.name}.{name}"] = value
    for name in dir(heatwalk):  # kernels made on first use
        factory = getattr(heatwalk, name)
        if name.endswith("_kernel") and callable(getattr(factory, "cache_info", None)):
            kernels[f"heatwalk.{name}()"] = factory()
    assert len(kernels) >= 25
    plain = sorted(n for n, k in kernels.items() if not isinstance(k, SignalSafeDispatcher))
    assert plain == []


def test_compiling_in_another_thread_holds_nothing():
    import threading

    import pcshape._numba  # noqa: F401
    from numba.core.compiler_lock import global_compiler_lock

    seen = []

    def compile_elsewhere():
        with global_compiler_lock:
            seen.append(signal.getsignal(signal.SIGINT))

    handler = signal.getsignal(signal.SIGINT)
    worker = threading.Thread(target=compile_elsewhere)
    worker.start()
    worker.join()
    assert seen == [handler]


# ----------------------------------------------------------------- memory guards at scale
# exp12 large-input audit: following the refusal's --subsample 47000 at a 1 GB budget, the
# 2M-point sphere peaked at 2.02 GB (segment) and 2.07 GB (hks); the guard counted neither the
# stages on every point nor a smooth surface's eigensystem. Measured peaks (docs/reliability.md).
def test_subsample_estimate_covers_the_measured_peaks():
    from pcshape.memory import eigensystem_run_bytes, full_cloud_bytes, subsample_run_bytes

    assert eigensystem_run_bytes(29_540, 300) >= 1.32e9
    assert eigensystem_run_bytes(92_827, 300) >= 4.11e9
    assert subsample_run_bytes(2_000_000, 46_622, 300, "hks") >= 2.07e9
    assert subsample_run_bytes(2_000_000, 46_622, 300, "segment") >= 2.02e9
    # --subsample 2000 -k 20: what the stages on every point hold, 2M and 500k points
    assert full_cloud_bytes(2_000_000, "segment") >= 1.78e9
    assert full_cloud_bytes(500_000, "segment") >= 0.58e9
    assert full_cloud_bytes(2_000_000, "hks") >= 0.81e9
    assert full_cloud_bytes(500_000, "hks") >= 0.40e9


@pytest.mark.parametrize("command", ["hks", "segment"])
def test_suggested_subsample_fits_beside_the_full_cloud(monkeypatch, command):
    from pcshape.memory import ENV_VAR, check_run_budget, subsample_run_bytes

    monkeypatch.setenv(ENV_VAR, "3GB")
    with pytest.raises(MemoryBudgetError) as exc:
        check_run_budget(2_000_000, 300, n_full=2_000_000, command=command)
    import re

    n_fit = int(re.search(r"--subsample (\d+) \(fits the budget", str(exc.value)).group(1))
    # the most that fits the budget less the stages on every point, to two digits
    assert subsample_run_bytes(2_000_000, n_fit, 300, command) <= 3e9
    assert subsample_run_bytes(2_000_000, int(n_fit * 1.1), 300, command) > 3e9
    check_run_budget(n_fit, 300, n_full=2_000_000, command=command)   # and it then passes


def test_no_subsample_is_suggested_when_the_full_cloud_alone_is_over(monkeypatch):
    import re

    from pcshape.memory import ENV_VAR, check_run_budget

    # the audit's case: segment on 2M points at 1 GB, where the label spreading alone peaks
    # at 1.78 GB; the same on a small cloud under a tiny budget
    for budget, n in (("1GB", 2_000_000), ("100MB", 5_000)):
        monkeypatch.setenv(ENV_VAR, budget)
        with pytest.raises(MemoryBudgetError) as exc:
            check_run_budget(n, 300, n_full=n, command="segment")
        msg = str(exc.value)
        assert f"no --subsample fits: segment's stages on all {n} points alone need" in msg
        assert "(fits the budget" not in msg and "\n" not in msg
        # a suggested subsample is smaller than the cloud (5,000 points: none is named)
        suggested = [int(x) for x in re.findall(r"--subsample (\d+)", msg)]
        assert all(x < n for x in suggested) and (n > 10_000) == bool(suggested)
        # a run already on a subsample is priced with the stages on every point
        with pytest.raises(MemoryBudgetError, match="with the segment stages on all"):
            check_run_budget(min(n, 1_000), 10, n_full=n, command="segment")


def test_edges_refuses_before_the_operator_in_its_own_options(tmp_path, monkeypatch):
    # it refused after 22.7 s and 1.37 GB on 1M points, naming kernel_width, cutoff, epsilon
    import pcshape.operator
    from pcshape import datasets
    from pcshape.memory import RUN_BASE_BYTES, edges_run_bytes

    assert edges_run_bytes(1_000_000) >= 3.18e9 and edges_run_bytes(500_000) >= 1.88e9

    def no_operator(*args, **kwargs):
        raise AssertionError("the operator was built before the budget check")

    monkeypatch.setattr(pcshape.operator, "laplacian", no_operator)
    path = tmp_path / "c.npy"
    np.save(path, datasets.sphere(2_000, seed=0).points)
    out = tmp_path / "e.ply"
    budget = str(int(RUN_BASE_BYTES + 1e6))   # room for about 290 points beside the process
    rc, _, err = run_cli("edges", path, "-o", out, "--memory-budget", budget)
    assert rc == 1 and not out.exists() and err.count("\n") == 1, err
    assert "edges on 2000 points" in err and "give it at most 290 points" in err
    assert "kernel_width" not in err and "epsilon" not in err


def test_info_estimate_covers_the_measured_peaks(tmp_path):
    from pcshape import datasets
    from pcshape.memory import RUN_BASE_BYTES, info_run_bytes

    # n·K·48 B put the 2M-point sphere at 0.96 GB; it peaked at 1.45 GB (1M: 0.87 GB; K = 30: 1.67)
    assert info_run_bytes(2_000_000, 10) >= 1.45e9
    assert info_run_bytes(1_000_000, 10) >= 0.87e9
    assert info_run_bytes(1_000_000, 30) >= 1.67e9
    assert info_run_bytes(250_000, 10) >= 0.357e9
    path = tmp_path / "c.npy"
    np.save(path, datasets.sphere(1_000, seed=0).points)
    # room for K = 3 on 1000 points, not the default 10: told which K fits
    budget = str(int(RUN_BASE_BYTES + 1_000 * (250 + 48 * 3.5)))
    rc, out, err = run_cli("info", path, "--memory-budget", budget)
    assert rc == 1 and "use --neighbors 3 or fewer" in err and err.count("\n") == 1, err
    assert run_cli("info", path, "--neighbors", "3", "--memory-budget", budget)[0] == 0
    rc, _, err = run_cli("info", path, "--memory-budget", "1MB")
    assert rc == 1 and "no --neighbors fits" in err


def test_info_neighbors_within_budget_is_the_largest_that_fits():
    from pcshape.memory import info_neighbors_within_budget, info_run_bytes

    for n, budget in ((1_000, 3e8), (250_000, 1e9), (2_000_000, 4e9)):
        k = info_neighbors_within_budget(n, budget)
        assert k >= 1 and info_run_bytes(n, k) <= budget < info_run_bytes(n, k + 1)
    assert info_neighbors_within_budget(2_000_000, 1e8) < 1
