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


# ---------------------------------------------------------------- sets, locks, names, links
_LOCKED_COMMIT = textwrap.dedent(r"""
    import sys
    from pathlib import Path
    from pcshape.io.atomic import atomic_outputs
    folder = Path(sys.argv[1])
    with atomic_outputs() as outputs:
        for name in ("labels.txt", "segments.ply", "segments.json"):
            Path(outputs.path(folder / name)).write_text("new " + name)
        print("written", flush=True)
""")


def _flock_waiters(pid: int) -> bool:
    """Whether ``pid`` waits for a flock (``/proc/locks`` lists waiters after ``->``)."""
    with open("/proc/locks") as fh:
        return any("->" in line and "FLOCK" in line and f" {pid} " in line for line in fh)


@pytest.mark.skipif(not os.path.exists("/proc/locks"), reason="needs Linux's /proc/locks")
def test_set_commit_waits_for_the_folder_lock(tmp_path):
    """Two commands committing the same set at once interleaved their renames (3 of 25 races
    of two `pcshape segment -o out` left labels/json of one run and the PLY of the other):
    a set's renames now hold an exclusive flock on the folder."""
    import fcntl

    names = ("labels.txt", "segments.ply", "segments.json")
    for name in names:
        (tmp_path / name).write_text("old " + name)
    fd = os.open(tmp_path, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # as another committer would, mid-commit
    proc = subprocess.Popen([sys.executable, "-c", _LOCKED_COMMIT, str(tmp_path)], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "written"
        deadline = time.monotonic() + 60  # a generous bound on waiting, not a timing check
        while not _flock_waiters(proc.pid):
            assert proc.poll() is None, "the set was committed without taking the lock"
            assert time.monotonic() < deadline, "the committer never waited for the lock"
            time.sleep(0.01)
        assert all((tmp_path / n).read_text() == "old " + n for n in names)
    finally:
        os.close(fd)  # releases the lock
        proc.wait(timeout=60)
        proc.stdout.close()
    assert proc.returncode == 0
    assert all((tmp_path / n).read_text() == "new " + n for n in names)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)


def test_racing_sets_leave_one_complete_set(tmp_path):
    """Threads committing different versions of one set: after each race, one version."""
    import threading

    from pcshape.io.atomic import atomic_outputs

    names = [f"f{i}.txt" for i in range(6)]

    def commit(version, barrier):
        with atomic_outputs() as outputs:
            temps = [outputs.path(tmp_path / name) for name in names]
            for tmp in temps:
                Path(tmp).write_text(version)
            barrier.wait()
    for _ in range(30):
        barrier = threading.Barrier(2)
        threads = [threading.Thread(target=commit, args=(v, barrier)) for v in "ab"]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
        assert len({(tmp_path / n).read_text() for n in names}) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == names


def test_writes_inside_a_set_join_it(tmp_path):
    """PointCloud.write / Eigensystem.save / pictures use atomic_write; inside atomic_outputs
    they are replaced with the set, at its end, or not at all (pcshape example wrote hks.ply
    and eigenvalues.txt before segmenting, and the picture after the set)."""
    from pcshape.io.atomic import atomic_outputs

    a, b = tmp_path / "a.ply", tmp_path / "b.npz"
    a.write_text("old a")
    b.write_text("old b")
    with pytest.raises(RuntimeError):
        with atomic_outputs():
            with atomic_write(a, "w") as fh:
                fh.write("new a")
            with atomic_path(b) as tmp:
                Path(tmp).write_text("new b")
            assert a.read_text() == "old a"
            raise RuntimeError("the picture failed")
    assert (a.read_text(), b.read_text()) == ("old a", "old b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.ply", "b.npz"]
    with atomic_outputs() as outputs:
        with atomic_write(a, "w") as fh:
            fh.write("new a")
        with atomic_path(b) as tmp:
            Path(tmp).write_text("new b")
        c = outputs.path(tmp_path / "c.ply")
        with atomic_write(c, "w") as fh:  # a writer given one of the set's temporaries
            fh.write("new c")
        assert a.read_text() == "old a"
    assert (a.read_text(), b.read_text(), (tmp_path / "c.ply").read_text()) == \
        ("new a", "new b", "new c")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.ply", "b.npz", "c.ply"]


def test_write_errors_name_the_output(tmp_path, monkeypatch):
    """A full disk said only 'No space left on device', naming no file."""
    from pcshape.io.atomic import atomic_outputs

    target = tmp_path / "out.ply"
    target.write_text("old")
    with pytest.raises(OSError) as info:
        with atomic_write(target, "w") as fh:
            fh.write("x")
            raise OSError(28, "No space left on device")  # what fh.write raises
    assert info.value.filename == str(target) and info.value.errno == 28

    def full(fd):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    for writer in ("write", "path", "set"):
        with pytest.raises(OSError) as info:
            if writer == "write":
                with atomic_write(target, "w") as fh:
                    fh.write("x")
            elif writer == "path":
                with atomic_path(target) as tmp:
                    Path(tmp).write_text("x")
            else:
                with atomic_outputs() as outputs:
                    Path(outputs.path(target)).write_text("x")
        assert info.value.filename == str(target), writer
        assert info.value.errno == 28
    with pytest.raises(OSError) as info:  # a bare error while the set's file is written
        with atomic_outputs() as outputs:
            outputs.path(target)
            raise OSError(28, "No space left on device")
    assert info.value.filename == str(target)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.ply"]


def test_long_names_fit(tmp_path):
    """A 250-character name (any name the file system takes) failed: the temporary's ~14
    extra characters passed the 255-byte limit."""
    from pcshape.io.atomic import atomic_outputs

    limit = os.pathconf(tmp_path, "PC_NAME_MAX")
    names = ["a" * (limit - 4) + ".ply", "é" * ((limit - 5) // 2) + ".json", "b" * limit]
    for name in names:
        with atomic_write(tmp_path / name, "w") as fh:
            fh.write(name)
        with atomic_path(tmp_path / name) as tmp:
            assert len(os.fsencode(os.path.basename(tmp))) <= limit
            assert tmp.endswith(os.path.splitext(name)[1])
            Path(tmp).write_text(name)
    with atomic_outputs() as outputs:
        for name in names:
            Path(outputs.path(tmp_path / name)).write_text("set " + name)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)
    assert all((tmp_path / n).read_text() == "set " + n for n in names)


@pytest.mark.parametrize("writer", ["write", "path", "set"])
def test_symbolic_link_written_through(tmp_path, writer):
    """An output that was a link became a regular file (the link lost, its target stale):
    the target is replaced, atomically in its own folder, and the link stays."""
    from pcshape.io.atomic import atomic_outputs

    (tmp_path / "data").mkdir()
    real = tmp_path / "data" / "real.ply"
    real.write_text("old")
    real.chmod(0o640)
    link = tmp_path / "link.ply"
    link.symlink_to(os.path.join("data", "real.ply"))
    dangling = tmp_path / "dangling.ply"
    dangling.symlink_to(os.path.join("data", "new.ply"))
    for path in (link, dangling):
        if writer == "write":
            with atomic_write(path, "w") as fh:
                fh.write("new")
        elif writer == "path":
            with atomic_path(path) as tmp:
                assert os.path.dirname(tmp) == str(tmp_path / "data")
                Path(tmp).write_text("new")
        else:
            with atomic_outputs() as outputs:
                Path(outputs.path(path)).write_text("new")
        assert path.is_symlink() and path.read_text() == "new"
    assert real.read_text() == "new" and real.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in (tmp_path / "data").iterdir()) == ["new.ply", "real.ply"]


def test_stale_temporaries_of_dead_processes_removed(tmp_path):
    """kill -9 leaves a full-size temporary; the next write into the folder removes those of
    pcshape's own pattern whose process is gone, on this machine, and nothing else."""
    import pcshape.io.atomic as atomic

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(timeout=60)
    alive = os.getppid()
    host = atomic._HOST
    other = "0" * 6 if host != "0" * 6 else "1" * 6
    stale = [f".out.pcshape-{host}-{dead.pid}-abcd_123.tmp",
             f".labels.pcshape-{host}-{dead.pid}-x1y2z3w4.tmp.txt"]
    kept = [f".out.pcshape-{host}-{alive}-abcd_123.tmp",       # its process still runs
            f".out.pcshape-{other}-{dead.pid}-abcd_123.tmp",   # another machine's (NFS)
            f".out.pcshape-{host}-{dead.pid}-abc.tmp",         # not our pattern
            ".out.ply.tmp", "notes.txt", "out.ply"]
    for name in stale + kept:
        (tmp_path / name).write_text("x")
    (tmp_path / f".d.pcshape-{host}-{dead.pid}-abcd_123.tmp").mkdir()  # not a file
    kept.append(f".d.pcshape-{host}-{dead.pid}-abcd_123.tmp")
    with atomic_write(tmp_path / "out.ply", "w") as fh:
        fh.write("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept)


# ------------------------------------------------------------ the commands' output sets
def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_example_files_are_one_set(tmp_path, monkeypatch, capsys):
    """pcshape example wrote hks.ply and eigenvalues.txt before segmenting and the picture
    after its set: a failure (or Ctrl-C) late left new HKS files beside old segments, which
    pcshape view combined. Now all six are replaced together or not at all."""
    import pcshape.plot
    from pcshape.cli import main

    out = tmp_path / "ex"
    args = ["example", "-o", str(out), "-n", "300", "-k", "10", "-q"]
    assert main(args + ["--shape", "torus"]) == 0
    before = _snapshot(out)
    assert sorted(before) == ["eigenvalues.txt", "example.png", "hks.ply", "labels.txt",
                              "segmented.ply", "segments.json"]

    def picture_fails(*a, **k):
        raise OSError(28, "No space left on device", str(out / "example.png"))
    monkeypatch.setattr(pcshape.plot, "plot_panels", picture_fails)
    capsys.readouterr()
    assert main(args + ["--shape", "sphere"]) == 1
    assert "example.png: No space left on device" in capsys.readouterr().err
    assert _snapshot(out) == before  # hidden temporaries gone too
    monkeypatch.undo()
    assert main(args + ["--shape", "sphere"]) == 0
    after = _snapshot(out)
    assert sorted(after) == sorted(before)
    assert all(after[name] != before[name] for name in after)


def test_hks_png_and_save_eig_are_one_set(tmp_path, monkeypatch, capsys):
    """With --png/--save-eig the PLY (and the npz) had been replaced when a later file
    failed; a full disk named no file."""
    import pcshape.plot
    from pcshape import datasets
    from pcshape.cli import main

    shape = datasets.sphere(300, seed=1)
    src = tmp_path / "s.xyz"
    np.savetxt(src, np.asarray(getattr(shape, "points", shape)), fmt="%.6f")
    outs = [tmp_path / "h.ply", tmp_path / "e.npz", tmp_path / "h.png"]
    for p in outs:
        p.write_bytes(b"old")
    args = ["hks", str(src), "-k", "10", "-t", "0.1", "-q", "-o", str(outs[0]),
            "--save-eig", str(outs[1]), "--png", str(outs[2])]

    def picture_fails(*a, **k):
        raise RuntimeError("no picture")
    monkeypatch.setattr(pcshape.plot, "save_field_png", picture_fails)
    assert main(args) == 1
    assert all(p.read_bytes() == b"old" for p in outs)
    monkeypatch.undo()

    def full(fd):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    capsys.readouterr()
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"pcshape: error: {outs[0]}: No space left on device"
    assert all(p.read_bytes() == b"old" for p in outs)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.npz", "h.ply", "h.png", "s.xyz"]
    assert main(args) == 0
    assert all(p.read_bytes() != b"old" for p in outs)


def test_the_temporaries_written_are_the_ones_the_sweep_knows(tmp_path):
    """OutputSet.path and atomic_path put the extension on twice (".tmp.txt.txt"), a name
    the stale-temporary pattern did not match: a SIGKILLed `pcshape segment` left its
    temporaries for good."""
    import os

    from pcshape.io.atomic import _TEMP_NAME, atomic_outputs, atomic_path

    seen = []
    with atomic_outputs() as outputs:
        seen.append(outputs.path(tmp_path / "labels.txt"))
        with open(seen[-1], "w") as fh:
            fh.write("x")
    with atomic_path(tmp_path / "cloud.ply") as tmp:
        seen.append(tmp)
        with open(tmp, "w") as fh:
            fh.write("x")
    for tmp in seen:
        name = os.path.basename(tmp)
        assert _TEMP_NAME.match(name), name
        assert name.count(".txt") + name.count(".ply") == 1, name


def test_a_signal_during_the_renames_waits_for_them(tmp_path, monkeypatch):
    """Blocking the signals in the main thread alone let the kernel give Ctrl-C to another
    thread, and Python raised between the renames: a.txt new, b.txt old."""
    import os
    import signal
    import threading

    import pcshape.io.atomic as atomic

    for name in ("a.txt", "b.txt"):
        (tmp_path / name).write_text("old")
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)  # any other thread
    other.start()
    real = os.replace

    def replace(src, dst):
        real(src, dst)
        if str(dst).endswith("a.txt"):
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C arriving between the two renames

    monkeypatch.setattr(atomic.os, "replace", replace)
    try:
        with pytest.raises(KeyboardInterrupt):
            with atomic.atomic_outputs() as outputs:
                for name in ("a.txt", "b.txt"):
                    with open(outputs.path(tmp_path / name), "w") as fh:
                        fh.write("new")
    finally:
        stop.set()
    assert [(tmp_path / n).read_text() for n in ("a.txt", "b.txt")] == ["new", "new"]
