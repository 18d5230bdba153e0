"""SIGTERM, SIGHUP and SIGKILL of a command mid-write (issue 8: nothing lost, nothing left).

``timeout``, ``kill``, SLURM and ``docker stop`` send SIGTERM; a closed terminal SIGHUP.
Python dies of them at once by default, which left full-size hidden temporary files (up to
69 MB each) that nothing removed. Each test runs ``python -m pcshape`` in a subprocess whose
first ``os.fsync`` (the output's temporary file, complete, about to be renamed) blocks and
drops a marker file: the signal then lands mid-write every time, with no timing involved.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

# loaded by the child through PYTHONPATH: its first fsync announces itself and waits
SITECUSTOMIZE = textwrap.dedent(r"""
    import os, time
    _marker = os.environ.get("PCSHAPE_TEST_FSYNC_MARKER")
    if _marker:
        _real = os.fsync
        def fsync(fd):
            if not os.path.exists(_marker):
                with open(_marker, "w"):
                    pass
                while True:  # until the test's signal arrives
                    time.sleep(0.05)
            return _real(fd)
        os.fsync = fsync
""")

WAIT = 120  # seconds: generous bounds on waiting for an event, not timing assertions


@pytest.fixture()
def cloud(tmp_path) -> Path:
    from pcshape import datasets

    path = tmp_path / "in" / "sphere.xyz"
    path.parent.mkdir()
    shape = datasets.sphere(300, seed=1)
    np.savetxt(path, np.asarray(getattr(shape, "points", shape)), fmt="%.6f")
    return path


def _default_signals() -> None:
    # under nohup or `trap '' TERM` the child would inherit ignored signals, which pcshape
    # then leaves ignored (as it should): the tests send them, so they start at the default
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        signal.signal(getattr(signal, name), signal.SIG_DFL)


def _start(tmp_path: Path, args: list[str]) -> tuple[subprocess.Popen, Path]:
    hook = tmp_path / "hook"
    hook.mkdir(exist_ok=True)
    (hook / "sitecustomize.py").write_text(SITECUSTOMIZE)
    marker = tmp_path / "fsync-reached"
    if marker.exists():
        marker.unlink()
    env = dict(os.environ, OMP_NUM_THREADS="1", PCSHAPE_TEST_FSYNC_MARKER=str(marker),
               PYTHONPATH=os.pathsep.join([str(hook), str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "pcshape", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_signals)
    deadline = time.monotonic() + WAIT
    while not marker.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f"the command never reached its first fsync (rc {proc.returncode}): {err}")
        time.sleep(0.02)
    return proc, marker


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGINT"])
def test_signal_mid_write_cleans_up(tmp_path, cloud, sig):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.ply").write_bytes(b"old output")
    proc, _ = _start(tmp_path, ["hks", str(cloud), "-k", "10", "-t", "0.1", "-q",
                                "-o", str(out / "old.ply")])
    assert _hidden(out), "the temporary file should exist while the write is held"
    signum = getattr(signal, sig)
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:  # never leave a held child behind a failed test
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + signum, err
    assert err.strip().splitlines() == ["pcshape: error: interrupted"]
    assert (out / "old.ply").read_bytes() == b"old output"
    assert sorted(p.name for p in out.iterdir()) == ["old.ply"]


def test_sigterm_mid_set_cleans_up(tmp_path, cloud):
    """pcshape segment's set: three temporaries, none left, the old set whole."""
    out = tmp_path / "seg"
    out.mkdir()
    names = ("labels.txt", "segments.json", "segments.ply")
    for name in names:
        (out / name).write_text("old " + name)
    proc, _ = _start(tmp_path, ["segment", str(cloud), "-k", "10", "--segments", "3", "-q",
                                "-o", str(out)])
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=WAIT)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["pcshape: error: interrupted"]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    assert all((out / n).read_text() == "old " + n for n in names)


def test_sigkill_leftover_removed_by_next_run(tmp_path, cloud):
    """SIGKILL cannot be caught: its temporary stays, until the next command writing into
    that folder finds it belongs to a dead process and removes it (and only it)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / ".mine.tmp").write_text("a user's own hidden file")
    proc, marker = _start(tmp_path, ["hks", str(cloud), "-k", "10", "-t", "0.1", "-q",
                                     "-o", str(out / "a.ply")])
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=WAIT)
    leftovers = [n for n in _hidden(out) if n != ".mine.tmp"]
    assert len(leftovers) == 1 and ".pcshape-" in leftovers[0] and f"-{proc.pid}-" in leftovers[0]
    assert (out / leftovers[0]).stat().st_size > 0
    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-m", "pcshape", "hks", str(cloud), "-k", "10",
                           "-t", "0.1", "-q", "-o", str(out / "b.ply")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=WAIT)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == [".mine.tmp", "b.ply"]



def test_ignored_signals_stay_ignored():
    """`nohup pcshape ...` was killed by SIGHUP (exit 129, no output): the handler replaced
    the SIG_IGN the caller had asked for."""
    from pcshape.cli import _termination_as_interrupt

    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with _termination_as_interrupt([]):
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) != signal.SIG_IGN
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, old)
