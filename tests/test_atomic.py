"""Nothing lost: an output is only ever replaced by a complete new one (issue 8).

A writer process rewrites a large file over and over (each version recognisable from its
content) and is killed with SIGKILL at a random moment; the file at the final path must then
be a complete, readable version — the old one or a newer one — never a torn one.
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

from pcshape.io.atomic import atomic_path, atomic_write

ROOT = Path(__file__).resolve().parents[1]

WRITER = textwrap.dedent(r"""
    import sys
    import numpy as np
    kind, path, size, version = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    if kind == "raw":
        from pcshape.io.atomic import atomic_write
    elif kind == "npz":
        from pcshape.spectrum import Eigensystem
    else:
        from pcshape.cloud import PointCloud
    import time

    def write_version(path, version):
        if kind == "raw":
            payload = bytes([version % 251]) * size
            with atomic_write(path, "wb") as fh:
                fh.write(b"v%d\n" % version)
                for start in range(0, size, 1 << 16):  # many small writes: a long window to hit
                    fh.write(payload[start:start + (1 << 16)])
                fh.write(b"\nend %d\n" % version)
        elif kind == "npz":
            m = size // 8
            Eigensystem(values=np.full(4, float(version)), vectors=np.full((m // 4, 4), float(version)),
                        mass=np.full(m // 4, float(version)), params={"version": version}).save(path)
        else:
            n = size // 24
            PointCloud(np.full((n, 3), float(version))).write(path, version=np.full(n, float(version)))

    # one complete write elsewhere first, so that lazy imports are behind us and the parent
    # learns how long one version takes on this machine: its kill then lands mid-write often
    started = time.perf_counter()
    write_version(sys.argv[5], version)
    print("ready %.6f" % (time.perf_counter() - started), flush=True)
    while True:
        write_version(path, version)
        version += 1
""")


def _version(kind: str, path: Path, size: int) -> int:
    """The version held by ``path``; fails the test if the file is not a complete version."""
    if kind == "raw":
        data = path.read_bytes()
        head, _, rest = data.partition(b"\n")
        version = int(head[1:])
        assert len(data) == len(head) + 1 + size + len(b"\nend %d\n" % version), "torn file"
        assert rest.endswith(b"\nend %d\n" % version), "torn file"
        assert rest[:size] == bytes([version % 251]) * size, "mixed versions"
        return version
    if kind == "npz":
        from pcshape.spectrum import Eigensystem

        eig = Eigensystem.load(path)
        version = int(eig.values[0])
        assert eig.vectors.shape == (size // 8 // 4, 4)
        assert np.all(eig.vectors == version) and np.all(eig.mass == version)
        return version
    from plyfile import PlyData

    ply = PlyData.read(str(path))
    vertex = ply["vertex"].data
    n = size // 24
    assert len(vertex) == n
    version = int(vertex["x"][0])
    for name in ("x", "y", "z", "version"):
        assert np.all(vertex[name] == version), "mixed versions"
    return version


def _write_initial(kind: str, path: Path, size: int) -> None:
    """Version 0, written the same way (so the old file is a complete file)."""
    code = WRITER.replace("while True:", "for _ in [0]:")
    warm = path.parent.parent / f"warmup-{path.name}"
    subprocess.run([sys.executable, "-c", code, kind, str(path), str(size), "0", str(warm)],
                   check=True, cwd=ROOT, capture_output=True, timeout=60)


@pytest.mark.parametrize("kind,size,trials", [
    ("raw", 4_000_000, 6),
    pytest.param("npz", 4_000_000, 5, marks=pytest.mark.slow),
    pytest.param("ply", 2_400_000, 5, marks=pytest.mark.slow),
])
def test_sigkill_leaves_old_or_new_file(tmp_path, kind, size, trials):
    if kind == "ply":
        pytest.importorskip("plyfile")
    target = tmp_path / f"out.{kind}"
    _write_initial(kind, target, size)
    assert _version(kind, target, size) == 0
    rng = np.random.default_rng(1234)
    seen = [0]
    torn_windows = 0  # kills that landed while a temporary file existed: the case that matters
    warm = tmp_path.parent / f"warmup-{target.name}"  # outside tmp_path: not a leftover
    trial = 0
    # at least `trials` kills, and more (up to 4x) until one has landed mid-write: how often
    # a kill does depends on how the machine's write speed compares with its other work
    while trial < trials or (torn_windows == 0 and trial < 4 * trials):
        first = 1000 * (trial + 1)  # each writer's versions start above the last one's
        trial += 1
        proc = subprocess.Popen([sys.executable, "-c", WRITER, kind, str(target), str(size),
                                 str(first), str(warm)],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            ready = proc.stdout.readline().split()
            if not ready or ready[0] != b"ready":  # the writer died before writing: show why
                proc.wait(timeout=30)
                pytest.fail(f"writer did not start: {proc.stderr.read().decode()[-2000:]}")
            one_write = float(ready[1])
            time.sleep(float(rng.uniform(0.0, 3.0 * one_write)))
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
            proc.stdout.close()
            proc.stderr.close()
        leftovers = [p for p in tmp_path.iterdir() if p.name != target.name]
        torn_windows += bool(leftovers)
        seen.append(_version(kind, target, size))
        assert all(p.name.startswith(".") and ".tmp" in p.name for p in leftovers), leftovers
        for p in leftovers:  # a crashed writer's temporary file: hidden, never the output itself
            p.unlink()
    # versions only move forward: the final path was never rolled back or emptied
    assert seen == sorted(seen)
    # the test only proves something if some kills hit mid-write
    assert torn_windows >= 1, "no kill landed during a write; make the files larger"


def test_exception_mid_write_keeps_old_file(tmp_path):
    target = tmp_path / "labels.txt"
    target.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as fh:
            fh.write("half of the new")
            raise RuntimeError("disk on fire")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.txt"]


def test_atomic_path_replaces_only_on_success(tmp_path):
    target = tmp_path / "eig.npz"
    np.savez(target, a=np.zeros(3))
    with pytest.raises(KeyError):
        with atomic_path(target) as tmp:
            assert tmp.endswith(".npz") and os.path.dirname(tmp) == str(tmp_path)
            np.savez(tmp, a=np.ones(3))
            raise KeyError("late failure")
    with np.load(target) as data:
        assert np.all(data["a"] == 0)
    with atomic_path(target) as tmp:
        np.savez(tmp, a=np.ones(3))
    with np.load(target) as data:
        assert np.all(data["a"] == 1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eig.npz"]


def test_atomic_outputs_replace_all_or_nothing(tmp_path):
    from pcshape.io.atomic import atomic_outputs

    names = ("labels.txt", "segments.ply", "segments.json")
    for name in names:
        (tmp_path / name).write_text("old " + name)
    with pytest.raises(OSError):
        with atomic_outputs() as outputs:
            Path(outputs.path(tmp_path / names[0])).write_text("new")
            Path(outputs.path(tmp_path / names[1])).write_text("new")
            raise OSError(28, "No space left on device")  # while writing the third
    assert all((tmp_path / n).read_text() == "old " + n for n in names)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)
    with atomic_outputs() as outputs:
        for name in names:
            tmp = outputs.path(tmp_path / name)
            assert tmp.endswith(os.path.splitext(name)[1]) and Path(tmp).parent == tmp_path
            Path(tmp).write_text("new " + name)
        assert (tmp_path / names[0]).read_text() == "old " + names[0]  # nothing replaced yet
    assert all((tmp_path / n).read_text() == "new " + n for n in names)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)


def test_atomic_write_creates_missing_folder(tmp_path):
    target = tmp_path / "new" / "deeper" / "segments.json"
    with atomic_write(target, "w") as fh:
        fh.write("{}")
    assert target.read_text() == "{}"


def test_outputs_get_ordinary_permissions(tmp_path):
    """mkstemp makes 0600 files; an output must get what open() would give (umask), or keep
    the mode of the file it replaces."""
    old_mask = os.umask(0o022)
    try:
        new = tmp_path / "new.ply"
        with atomic_write(new) as fh:
            fh.write(b"x")
        assert new.stat().st_mode & 0o777 == 0o644
        with atomic_path(tmp_path / "new.npz") as tmp:
            Path(tmp).write_bytes(b"x")
        assert (tmp_path / "new.npz").stat().st_mode & 0o777 == 0o644
        new.chmod(0o640)
        with atomic_write(new) as fh:
            fh.write(b"y")
        assert new.stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old_mask)


@pytest.mark.parametrize("writer", ["write", "path"])
def test_errors_name_the_output_not_the_temporary_file(tmp_path, writer):
    (tmp_path / "a_dir.ply").mkdir()
    (tmp_path / "a_file").write_text("x")
    for target, kind in ((tmp_path / "a_dir.ply", IsADirectoryError),
                         (tmp_path / "a_file" / "out.ply", OSError)):
        with pytest.raises(kind) as info:
            if writer == "write":
                with atomic_write(target) as fh:
                    fh.write(b"x")
            else:
                with atomic_path(target) as tmp:
                    Path(tmp).write_bytes(b"x")
        assert info.value.filename == str(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir.ply", "a_file"]


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_output_check_tries_the_folder(tmp_path):
    """os.access says yes to root everywhere; the check must find out before computing."""
    from pcshape.cli._common import check_output_path
    from pcshape.errors import InputError

    with pytest.raises(InputError, match="cannot write into the folder /proc"):
        check_output_path("/proc/out.ply")
    assert check_output_path(tmp_path / "sub" / "out.ply") == str(tmp_path / "sub" / "out.ply")
    assert list(tmp_path.iterdir()) == []
