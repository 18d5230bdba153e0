"""Batch indexing: folders and globs, labels, bad files skipped, Dask (local and a given
scheduler), checkpoints surviving kill -9, and the index/query commands."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pcshape import datasets
from pcshape.batch import expand, index_files, part_key, read_labels
from pcshape.cli import main
from pcshape.errors import InputError
from pcshape.similarity import ShapeIndex, build_params

# 20 eigenpairs of 300-point clouds: the HKS converges for t >~ 4 ln10 / λ_20 ≈ 0.1
BUILD = {"method": "robust", "k": 20, "descriptor_params": {"t": 0.1}}
SHAPES = {"sphere": datasets.sphere, "torus": datasets.torus, "cube": datasets.cube}


@pytest.fixture()
def collection(tmp_path):
    """Two samples of three shapes (clouds in .npy and .xyz), a bad file, a labels CSV."""
    folder = tmp_path / "shapes"
    (folder / "sub").mkdir(parents=True)
    for name, make in SHAPES.items():
        for seed in range(2):
            pts = make(n=300, seed=seed).points
            if seed == 0:
                np.save(folder / f"{name}{seed}.npy", pts)
            else:
                np.savetxt(folder / "sub" / f"{name}{seed}.xyz", pts)
    (folder / "broken.ply").write_text("this is not a ply file\n")
    (folder / "notes.md").write_text("ignored: not a cloud format\n")
    labels = tmp_path / "labels.csv"
    labels.write_text("name,label\n" + "".join(f"{n}{s},{n}\n" for n in SHAPES for s in range(2)))
    return folder, labels


def _same_index(a: ShapeIndex, b: ShapeIndex) -> None:
    assert a.names == b.names
    assert a.labels == b.labels
    assert a.params == b.params and a.build == b.build
    assert np.allclose(a.values, b.values, rtol=1e-7, atol=1e-10)


def test_expand_and_labels(collection, tmp_path):
    folder, labels = collection
    names = [n for n, _ in expand(folder)]
    assert names == sorted(["broken.ply", "cube0.npy", "sphere0.npy", "torus0.npy",
                            "sub/cube1.xyz", "sub/sphere1.xyz", "sub/torus1.xyz"])
    assert [n for n, _ in expand(str(folder / "**" / "*.xyz"))] == [
        "sub/cube1.xyz", "sub/sphere1.xyz", "sub/torus1.xyz"]
    assert read_labels(labels)["torus1"] == "torus"
    with pytest.raises(InputError, match="no such file"):
        expand(tmp_path / "nowhere")
    bad = tmp_path / "bad.csv"
    bad.write_text("just-a-name\n")
    with pytest.raises(InputError, match="bad.csv: line 1"):
        read_labels(bad)


def test_numeric_labels_from_a_dict_are_stored_as_text(tmp_path):
    """ShapeIndex.add refuses non-text labels; a dict of class ids crashed index_files after
    every file was described, writing nothing."""
    folder = tmp_path / "two"
    folder.mkdir()
    for seed in range(2):
        np.save(folder / f"s{seed}.npy", datasets.sphere(n=300, seed=seed).points)
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, jobs=0, labels={"s0": 1, "s1": float("nan")})
    assert ShapeIndex.load(db).labels == ["1", None]  # a NaN (pandas' missing value): none


def test_a_budget_refusal_keeps_its_message(tmp_path, monkeypatch):
    """MemoryBudgetError is a MemoryError: it was reported as a bare 'out of memory'."""
    from pcshape.batch import Failure, describe_file

    path = tmp_path / "s.npy"
    np.save(path, datasets.sphere(n=300, seed=0).points)
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "1kB")
    failure = describe_file(str(path), {**BUILD, "descriptor": "feature_vector"})
    assert isinstance(failure, Failure)
    assert "memory budget of 1 kB" in failure.reason and "out of memory" != failure.reason


def test_labels_csv_with_a_byte_order_mark(tmp_path):
    # Excel's "CSV UTF-8" starts with a BOM: it stuck to the first name ('\ufeffname')
    path = tmp_path / "labels.csv"
    path.write_text("x.ply,sphere\ny.ply,torus\n", encoding="utf-8-sig")
    assert read_labels(path) == {"x.ply": "sphere", "y.ply": "torus"}
    path.write_text("name,label\nx,sphere\n", encoding="utf-8-sig")  # the header is skipped
    assert read_labels(path) == {"x": "sphere"}


def _checkpoints(parts: Path) -> list[Path]:
    """The finished checkpoints: a write in flight is a hidden ``.NAME.pcshape-....tmp.npz``
    beside them, which ``*.npz`` also matches (a kill then counted 3 where the rerun found 2)."""
    return [p for p in parts.glob("*.npz") if not p.name.startswith(".")]


def test_in_process_batch_skips_bad_files_and_resumes(collection, tmp_path):
    folder, labels = collection
    db = tmp_path / "db.npz"
    errors = []
    report = index_files(folder, db, build=BUILD, labels=labels, jobs=0,
                         on_error=lambda name, why: errors.append(name))
    assert errors == ["broken.ply"] and [n for n, _ in report.failed] == ["broken.ply"]
    assert len(report.computed) == 6 and report.reused == []
    index = ShapeIndex.load(db)
    assert len(index) == 6
    assert index.labels[index.names.index("sub/torus1.xyz")] == "torus"
    assert len(list(Path(str(db) + ".parts").glob("*.npz"))) == 6
    # a rerun reuses every checkpoint and writes the same database
    rerun = index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    assert rerun.computed == [] and len(rerun.reused) == 6
    _same_index(ShapeIndex.load(db), index)
    # checkpoints are keyed by content and build parameters, not by name
    path = folder / "cube0.npy"
    full = build_params(**BUILD)
    assert part_key(path, full) != part_key(path, build_params(**{**BUILD, "k": 12}))
    copy = tmp_path / "renamed.npy"
    copy.write_bytes(path.read_bytes())
    assert part_key(copy, full) == part_key(path, full)
    # every entry is its own file's descriptor, computed as describe() would. (It checked
    # that each shape's nearest was its twin; at 300 points, 20 eigenpairs and t = 0.1 the
    # torus and cube feature vectors are not that far apart (a torus 0.010 from a cube,
    # 0.016 from its twin), and the check held or failed with round-off of the operator.)
    from pcshape.similarity import describe

    for name in index.names:
        np.testing.assert_allclose(index.values[index.names.index(name)],
                                   describe(folder / name, build_params(**BUILD)).values)


def test_the_code_fingerprint_covers_the_descriptor_code_only(tmp_path):
    # a help string or a plot edit must not make every checkpoint stale; an operator edit must
    import shutil

    import pcshape.batch as batch

    root = tmp_path / "pcshape"
    shutil.copytree(Path(batch.__file__).parent, root,
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    before = batch._fingerprint_of(root)
    assert before == batch.code_fingerprint()
    for name in ("cli/segment.py", "plot.py", "viewer/__init__.py", "evaluate/retrieval.py"):
        (root / name).write_text((root / name).read_text() + "\n# edited\n")
    assert batch._fingerprint_of(root) == before
    for name in ("operator/spcl.py", "similarity/descriptors.py"):
        edited, text = root / name, (root / name).read_text()
        edited.write_text(text + "\n# edited\n")
        assert batch._fingerprint_of(root) != before, name
        edited.write_text(text)


def test_checkpoints_of_other_code_are_recomputed(collection, tmp_path, monkeypatch):
    # an upgrade (or a change of the operator's defaults) must not mix old descriptors in
    import pcshape.batch as batch

    folder, _ = collection
    db = tmp_path / "db.npz"
    monkeypatch.setattr(batch, "_CODE_FINGERPRINT", "an-older-pcshape")
    old = batch.part_key(folder / "cube0.npy", build_params(**BUILD))
    assert index_files(folder, db, build=BUILD, jobs=0).reused == []
    monkeypatch.setattr(batch, "_CODE_FINGERPRINT", None)  # the real fingerprint again
    assert batch.code_fingerprint() != "an-older-pcshape"
    assert batch.part_key(folder / "cube0.npy", build_params(**BUILD)) != old
    report = index_files(folder, db, build=BUILD, jobs=0)
    assert report.reused == [] and len(report.computed) == 6


def test_torn_checkpoint_is_recomputed(collection, tmp_path):
    folder, _ = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, jobs=0)
    part = sorted(Path(str(db) + ".parts").glob("*.npz"))[0]
    part.write_bytes(part.read_bytes()[:100])  # what a crash could leave without atomic writes
    report = index_files(folder, db, build=BUILD, jobs=0)
    assert len(report.computed) == 1 and len(report.reused) == 5


def test_a_list_of_files_with_one_base_name_keeps_every_file(tmp_path):
    """a/x.npy and b/x.npy: named by base name alone, one replaced the other (reported as a
    duplicate) and a rerun differed from the first run."""
    from pcshape.similarity import describe

    paths = []
    for folder, make in (("a", datasets.sphere), ("b", datasets.torus)):
        (tmp_path / folder).mkdir()
        paths.append(tmp_path / folder / "x.npy")
        np.save(paths[-1], make(n=300, seed=0).points)
    assert [n for n, _ in expand([str(p) for p in paths])] == ["a/x.npy", "b/x.npy"]
    # files of one folder keep their base names; a file listed twice is one entry
    assert [n for n, _ in expand([paths[0]])] == ["x.npy"]
    assert len(expand([paths[0], tmp_path / "b" / ".." / "a" / "x.npy"])) == 1
    db = tmp_path / "db.npz"
    first = index_files(paths, db, build=BUILD, jobs=0, labels={"x": "thing"})
    assert first.failed == [] and first.index.names == ["a/x.npy", "b/x.npy"]
    assert first.index.labels == ["thing", "thing"]
    for name, path in zip(first.index.names, paths):  # each entry is its own file's descriptor
        assert np.allclose(first.index.values[first.index.names.index(name)],
                           describe(path, build_params(**BUILD)).values)
    rerun = index_files(paths, db, build=BUILD, jobs=0, labels={"x": "thing"})
    assert rerun.computed == [] and rerun.reused == ["a/x.npy", "b/x.npy"]
    _same_index(rerun.index, first.index)


@pytest.mark.slow
def test_dask_scheduler_address(collection, tmp_path):
    """--scheduler: a running dask.distributed scheduler, here a LocalCluster started by the test."""
    from distributed import LocalCluster
    from distributed.diagnostics.plugin import SchedulerPlugin

    class Finished(SchedulerPlugin):
        def __init__(self):
            self.keys = set()

        def transition(self, key, start, finish, *args, **kwargs):
            if finish == "memory":
                self.keys.add(str(key))

    folder, labels = collection
    seen = Finished()
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                      dashboard_address=None) as cluster:
        cluster.scheduler.add_plugin(seen)
        report = index_files(folder, tmp_path / "db.npz", build=BUILD, labels=labels,
                             scheduler=cluster.scheduler_address)
    # every file (the broken one too) went through that scheduler
    assert len([k for k in seen.keys if k.startswith("pcshape-describe-")]) == 7
    assert len(report.computed) == 6 and [n for n, _ in report.failed] == ["broken.ply"]
    reference = index_files(folder, tmp_path / "ref.npz", build=BUILD, labels=labels, jobs=0)
    _same_index(report.index, reference.index)


def _index_command(folder, db, labels, jobs=1):
    return [sys.executable, "-m", "pcshape", "index", str(folder), "-o", str(db), "--labels",
            str(labels), "--jobs", str(jobs), "--method", "robust", "-k", "20", "-t", "0.1"]


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_same_database(tmp_path):
    """SIGKILL the whole ``pcshape index`` process group mid-run; the rerun skips the
    checkpointed files and ends with the database of an uninterrupted run."""
    folder = tmp_path / "many"
    folder.mkdir()
    names = []
    for i in range(12):
        make = list(SHAPES.values())[i % 3]
        np.save(folder / f"s{i:02d}.npy", make(n=800, seed=i).points)
        names.append(f"s{i:02d},{list(SHAPES)[i % 3]}")
    labels = tmp_path / "labels.csv"
    labels.write_text("\n".join(names) + "\n")
    db = tmp_path / "db.npz"
    parts = Path(str(db) + ".parts")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(_index_command(folder, db, labels), env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if len(_checkpoints(parts)) >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)  # the command and its Dask workers, at once
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    done = len(_checkpoints(parts))
    assert 3 <= done < 12
    assert not db.exists()
    rerun = subprocess.run(_index_command(folder, db, labels, jobs=1), env=env,
                           capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{done} from checkpoints" in rerun.stdout
    # the uninterrupted run (in this process: the same code path per file, without Dask)
    reference = index_files(folder, tmp_path / "ref.npz", build=BUILD, labels=labels, jobs=0)
    assert len(reference.computed) == 12
    _same_index(ShapeIndex.load(db), reference.index)


def test_index_and_query_commands(collection, tmp_path, capsys):
    folder, labels = collection
    db = tmp_path / "db.npz"
    code = main(["index", str(folder), "-o", str(db), "--labels", str(labels), "--jobs", "0",
                 "--method", "robust", "-k", "20", "-t", "0.1"])
    out, err = capsys.readouterr()
    assert code == 0
    assert "6 shapes (6 computed, 0 from checkpoints, 1 skipped)" in out
    assert "skipped broken.ply: " in err
    # the sphere: its twin lies 0.006 away, every other shape 0.012 or more (the torus's
    # twin, 0.016, is farther than a cube, 0.010, at 300 points and 20 eigenpairs)
    code = main(["query", str(folder / "sub" / "sphere1.xyz"), "--db", str(db), "--top", "3"])
    out, _ = capsys.readouterr()
    assert code == 0
    lines = out.strip().splitlines()
    assert lines[0].split() == ["rank", "distance", "name", "label"]
    assert len(lines) == 4
    first = lines[1].split()
    assert first[2] == "sub/sphere1.xyz" and float(first[1]) == pytest.approx(0.0, abs=1e-9)
    assert lines[2].split()[3] == "sphere"


def test_d2_checkpoints_do_not_depend_on_the_eigensystem_parameters(collection, tmp_path):
    """D2 uses no eigensystem, yet its checkpoints were keyed on -k and --method: a rerun
    with another -k recomputed all 6 files, to the same values. Now they are reused; the
    spectral descriptors' keys still change with k."""
    folder, labels = collection
    db = tmp_path / "d2.npz"
    first = index_files(folder, db, build={"descriptor": "d2", "k": 20}, labels=labels, jobs=0)
    assert len(first.computed) == 6
    again = index_files(folder, db, build={"descriptor": "d2", "k": 30, "method": "pcdl"},
                        labels=labels, jobs=0)
    assert again.computed == [] and len(again.reused) == 6
    assert np.array_equal(ShapeIndex.load(db).values, first.index.values)
    path = folder / "cube0.npy"
    assert (part_key(path, build_params(descriptor="d2", k=20))
            == part_key(path, build_params(descriptor="d2", k=30, method="robust")))
    assert (part_key(path, build_params(descriptor="d2", seed=0))
            != part_key(path, build_params(descriptor="d2", seed=1)))
    assert (part_key(path, build_params(descriptor="shapedna", k=20))
            != part_key(path, build_params(descriptor="shapedna", k=30)))


def test_prune_removes_only_the_checkpoints_the_database_was_not_built_from(collection,
                                                                           tmp_path, capsys):
    """The checkpoint folder only grew: every other build and every edited file left its
    parts for good. --prune removes those the new database was not built from, and nothing
    else (the label store, a user's file); without it they stay."""
    folder, labels = collection
    db = tmp_path / "db.npz"
    parts = Path(str(db) + ".parts")
    index_files(folder, db, build={"descriptor": "d2", "seed": 0}, labels=labels, jobs=0)
    first = set(_checkpoints(parts))
    assert len(first) == 6
    index_files(folder, db, build={"descriptor": "d2", "seed": 1}, labels=labels, jobs=0)
    assert len(_checkpoints(parts)) == 12  # kept: a rerun of the first build reuses them
    (parts / "notes.npz").write_bytes(b"the user's own")
    # named like a checkpoint, but a link (to a file of the user's): not ours to delete
    (tmp_path / "kept.npz").write_bytes(b"elsewhere")
    link = parts / ("ab" * 16 + ".npz")
    link.symlink_to(tmp_path / "kept.npz")
    upper = parts / ("AB" * 16 + ".npz")  # not part_key's lower-case hex digits
    upper.write_bytes(b"the user's own")
    code = main(["index", str(folder), "-o", str(db), "--jobs", "0", "--descriptor", "d2",
                 "--prune"])
    out, _ = capsys.readouterr()
    assert code == 0
    assert f"{db}.parts: removed 6 checkpoints the database was not built from" in out
    # seed 0, the default: the database's parts
    assert set(_checkpoints(parts)) == first | {parts / "notes.npz", link, upper}
    assert (tmp_path / "kept.npz").exists()
    assert (parts / "notes.npz").exists() and (parts / "labels.json").exists()
    again = index_files(folder, db, build={"descriptor": "d2"}, jobs=0, prune=True)
    assert len(again.reused) == 6 and again.pruned == []
    assert ShapeIndex.load(db).labels == again.index.labels and "sphere" in again.index.labels


def test_copies_of_a_file_are_described_once(collection, tmp_path, monkeypatch):
    """Two files of identical bytes share a checkpoint key, yet each was described: a
    collection with copies paid for every copy. Now one description serves all of them."""
    from pcshape import batch

    folder, labels = collection
    (folder / "copy.npy").write_bytes((folder / "sphere0.npy").read_bytes())
    (folder / "sub" / "again.npy").write_bytes((folder / "sphere0.npy").read_bytes())
    calls = []
    real = batch.describe_file

    def counting(path, build):
        calls.append(os.path.basename(path))
        return real(path, build)

    monkeypatch.setattr(batch, "describe_file", counting)
    done = []
    report = index_files(folder, tmp_path / "db.npz", build={"descriptor": "d2"},
                         labels=labels, jobs=0, progress=lambda d, t: done.append((d, t)))
    assert len(calls) == 7  # 9 files: 3 copies, described once (the first by name)
    assert sum(calls.count(n) for n in ("copy.npy", "sphere0.npy", "again.npy")) == 1
    assert len(report.computed) == 8 and {"copy.npy", "sub/again.npy"} <= set(report.computed)
    assert len(report.failed) == 1
    assert done[-1] == (9, 9)
    index = report.index
    values = {name: index.values[i] for i, name in enumerate(index.names)}
    assert np.array_equal(values["copy.npy"], values["sphere0.npy"])
    assert np.array_equal(values["sub/again.npy"], values["sphere0.npy"])


def test_strict_index_exits_3_when_a_file_was_skipped(collection, tmp_path, capsys):
    """A script could not tell a database that lost a file from a complete one: both exited
    0. With --strict the skipped file makes the status 3 and one error line, and the database
    of the other files is written all the same; a run that skipped nothing still exits 0."""
    folder, labels = collection
    db = tmp_path / "db.npz"
    argv = ["index", str(folder), "-o", str(db), "--labels", str(labels), "--jobs", "0",
            "--descriptor", "d2", "--strict"]
    assert main(argv) == 3
    _, err = capsys.readouterr()
    errors = [line for line in err.splitlines() if line.startswith("pcshape: error:")]
    assert errors == [f"pcshape: error: {db}: 1 of 7 files skipped (broken.ply); --strict "
                      "asks for every file"]
    assert len(ShapeIndex.load(db)) == 6
    (folder / "broken.ply").rename(tmp_path / "broken.ply")
    try:
        assert main(argv) == 0
    finally:
        (tmp_path / "broken.ply").rename(folder / "broken.ply")
    assert "error" not in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["query", "{missing}", "--db", "{db}"], "no such file"),
    (["query", "{cloud}", "--db", "{cloud}"], "not a pcshape shape index"),
    (["index", "{nowhere}", "-o", "{out}"], "no such file or folder"),
    (["index", "{folder}", "-o", "{tmp}/out.txt"], "must end with .npz"),
    (["query", "{cloud}", "--db", "{text}"], "not a pcshape shape index"),
    (["index", "{folder}", "-o", "{eig}"], "exists and is not a pcshape shape index"),
    (["index", "{folder}", "-o", "{out}", "--jobs", "0", "--scheduler", "tcp://127.0.0.1:1"],
     "give one or the other"),
    # the option, not the folder, is at fault (it said "FOLDER: -t applies to ...")
    (["index", "{folder}", "-o", "{out}", "--descriptor", "d2", "-t", "0.1"],
     "pcshape: error: -t is the feature vector's HKS time; --descriptor d2 has no such parameter"),
    (["index", "{folder}", "-o", "{out}", "--descriptor", "shapedna", "--scale", "box"],
     "pcshape: error: --scale applies to the feature vector and the HKS histogram"),
])
def test_command_errors_are_one_line(collection, tmp_path, capsys, argv, message):
    folder, _ = collection
    subs = {"missing": tmp_path / "missing.ply", "db": tmp_path / "db.npz",
            "cloud": folder / "cube0.npy", "nowhere": tmp_path / "nowhere",
            "out": tmp_path / "o.npz", "folder": folder, "tmp": tmp_path}
    (tmp_path / "text.npz").write_text("not an index\n")
    subs["text"] = tmp_path / "text.npz"
    subs["eig"] = tmp_path / "eig.npz"
    np.savez(subs["eig"], values=np.arange(3.0))  # someone's own .npz: never replaced
    before = subs["eig"].read_bytes()
    argv = [a.format(**subs) for a in argv]
    assert main(argv) == 2
    assert subs["eig"].read_bytes() == before
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pcshape: error: ") and message in err[0]


def test_index_scale_option_reaches_the_descriptors(collection, tmp_path):
    # the paper's axis-aligned box, on request; the default is the rotation-invariant area
    folder, _ = collection
    for scale in ("box", None):
        db = tmp_path / f"{scale}.npz"
        argv = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust",
                "-k", "20", "-t", "0.1"] + (["--scale", scale] if scale else [])
        assert main(argv) == 0
        index = ShapeIndex.load(db)
        assert index.build["descriptor_params"].get("scale", "area") == (scale or "area")
        assert index.params["scale"] == (scale or "area")


def test_index_scale_without_t_keeps_the_build_t(collection, tmp_path):
    """--scale alone replaced the build's descriptor_params {"t": 0.005} with {"scale": S},
    so the database was built with the function's t = 0.001 (also for --scale area, the
    default); -t and --scale now merge into the build defaults."""
    folder, _ = collection
    for scale in ("area", "box"):
        db = tmp_path / f"{scale}.npz"
        argv = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust",
                "-k", "20", "-q", "--scale", scale]
        assert main(argv) == 0
        index = ShapeIndex.load(db)
        assert index.params["t"] == 0.005 and index.params["scale"] == scale
        assert index.build["descriptor_params"] == {"scale": scale, "t": 0.005}
    # the API likewise
    assert build_params(descriptor_params={"scale": "box"})["descriptor_params"] == {
        "scale": "box", "t": 0.005}


def test_query_warns_about_an_index_of_other_code(collection, tmp_path, capsys):
    import warnings

    import pcshape
    import pcshape.batch as batch

    folder, _ = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, jobs=0)
    index = ShapeIndex.load(db)
    assert index.code == batch.code_fingerprint()
    with warnings.catch_warnings():
        warnings.simplefilter("error", pcshape.PcshapeWarning)  # same code: silent
        index.query(folder / "cube0.npy", top=2)
    index.code = "an-older-pcshape"
    index.save(db)
    older = ShapeIndex.load(db)
    assert older.code == "an-older-pcshape"
    with pytest.warns(pcshape.PcshapeWarning, match="another version of pcshape"):
        result = older.query(folder / "cube0.npy", top=2)
    assert result.names[0] == "cube0.npy"
    from pcshape.cli import main

    capsys.readouterr()
    assert main(["query", str(folder / "cube0.npy"), "--db", str(db), "--top", "2"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"pcshape: warning: {db}: this index was built by another" in err
    # the query's own warnings name the query file (they named no file)
    two = tmp_path / "two.npy"
    cube = np.load(folder / "cube0.npy")
    np.save(two, np.vstack([cube, cube[:40] + 50.0]))
    index.save(db)
    capsys.readouterr()
    assert main(["query", str(two), "--db", str(db), "--top", "2"]) == 0
    err = capsys.readouterr().err
    assert f"pcshape: warning: {two}: the operator's graph has 2 connected components" in err, err


def test_a_damaged_index_of_ours_is_rebuilt(collection, tmp_path, capsys):
    """An index cut short by something outside pcshape (its writes are atomic) still has its
    checkpoints beside it: the rerun rebuilds it instead of refusing it as foreign."""
    folder, _ = collection
    db = tmp_path / "db.npz"
    args = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust", "-k", "10"]
    assert main(args) == 0
    whole = db.read_bytes()
    db.write_bytes(whole[: len(whole) // 2])
    assert main(args) == 0
    assert len(ShapeIndex.load(db).names) == 6


def test_a_run_that_describes_nothing_leaves_the_database_alone(collection, tmp_path, capsys):
    """A wrong -k made every file fail, and the 6-shape database was replaced by an empty
    one (exit 1): now it is left as it was and the command says so in one error line."""
    folder, labels = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    before = db.read_bytes()
    with pytest.raises(InputError, match="no file could be described .7 of 7 skipped; 6 like "
                                         "cube0.npy: the cloud has 300 points.*left unchanged "
                                         ".6 shapes.") as caught:
        index_files(folder, db, build={**BUILD, "k": 3000}, jobs=0)
    assert caught.value.path == str(folder) and len(caught.value.report.failed) == 7
    assert db.read_bytes() == before
    capsys.readouterr()
    args = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust", "-k", "3000"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"pcshape: error: {folder}: no file could be described")
    assert err[-1].endswith("left unchanged (6 shapes)")
    assert all(line.startswith("pcshape: warning: skipped ") for line in err[:-1])
    assert db.read_bytes() == before and len(ShapeIndex.load(db)) == 6
    # a new database: not written, and no empty checkpoint folder left behind
    fresh = tmp_path / "fresh.npz"
    assert main(["index", str(folder), "-o", str(fresh), "--jobs", "0", "-k", "3000"]) == 2
    assert "fresh.npz not written" in capsys.readouterr().err
    assert not fresh.exists() and not Path(str(fresh) + ".parts").exists()


def test_nothing_described_by_a_failure_of_ours_is_exit_1(collection, tmp_path, capsys,
                                                          monkeypatch):
    import pcshape.similarity.pipeline as pipeline
    from pcshape.batch import BatchError

    folder, _ = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, jobs=0)
    before = db.read_bytes()

    for part in Path(str(db) + ".parts").glob("*.npz"):  # nothing to reuse
        part.unlink()

    real = pipeline.describe

    def broken(path, build):  # the clouds hit a bug of ours; broken.ply stays bad input
        if str(path).endswith(".ply"):
            return real(path, build)
        raise RuntimeError("a bug")

    monkeypatch.setattr(pipeline, "describe", broken)
    with pytest.raises(BatchError, match="6 like cube0.npy: RuntimeError: a bug.*left unchanged"):
        index_files(folder, db, build=BUILD, jobs=0)
    capsys.readouterr()
    args = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust", "-k", "20",
            "-t", "0.1"]
    assert main(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("pcshape: error: ") and "no file could be described" in err[-1]
    assert db.read_bytes() == before


def test_a_database_that_loses_shapes_says_so(collection, tmp_path, capsys):
    import pcshape

    folder, labels = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    (folder / "cube0.npy").write_bytes(b"damaged")       # fails this time
    (folder / "sub" / "torus1.xyz").unlink()             # gone from the folder
    with pytest.warns(pcshape.PcshapeWarning) as said:
        report = index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    messages = [str(w.message) for w in said]
    assert any("db.npz: the new database lacks 2 of the 6 shapes of the one it replaces (1 "
               "could not be described this time: cube0.npy; 1 no longer in " in m
               for m in messages), messages
    # the labels file still names the removed torus1: said too
    assert any("label(s) name no file" in m and "'torus1'" in m for m in messages), messages
    assert report.dropped == ["cube0.npy", "sub/torus1.xyz"] and len(ShapeIndex.load(db)) == 4
    # the command: the warning is one line, after the skip lines
    capsys.readouterr()
    (folder / "sub" / "cube1.xyz").write_bytes(b"damaged")
    args = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust", "-k", "20",
            "-t", "0.1"]
    assert main(args) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("pcshape: warning: ") and "lacks 1 of the 4 shapes" in err[-1]
    assert "sub/cube1.xyz" in err[-1]


def test_query_of_an_empty_database(tmp_path, capsys):
    # it was "ValueError: top must be a positive integer, got 0" and exit 1
    db = tmp_path / "empty.npz"
    ShapeIndex("feature_vector", build=build_params(**BUILD)).save(db)
    cloud = tmp_path / "c.npy"
    np.save(cloud, datasets.sphere(n=300, seed=0).points)
    assert main(["query", str(cloud), "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"pcshape: error: {db}: the database is empty (no shapes to compare with); "
                   "rebuild it with 'pcshape index'"]


def test_skip_warnings_are_not_written_onto_the_progress_bar(collection, tmp_path, monkeypatch):
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    folder, _ = collection
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    args = ["index", str(folder), "-o", str(tmp_path / "db.npz"), "--jobs", "0", "--method",
            "robust", "-k", "20", "-t", "0.1"]
    assert main(args) == 0
    text = term.getvalue()
    at = text.index("pcshape: warning: skipped broken.ply")
    assert "describing" in text[:at]           # the bar was shown before it
    assert text[at - 1] in "\r\n"              # and cleared: the line starts with the warning


@pytest.mark.slow
@pytest.mark.parametrize("when", ["workers starting", "first checkpoint"])
def test_ctrl_c_with_local_workers_is_one_line(tmp_path, when):
    """Ctrl-C goes to the whole process group: each Dask worker printed its own
    KeyboardInterrupt traceback (36-117 lines) before the command's one line."""
    import psutil

    folder = tmp_path / "many"
    folder.mkdir()
    for i in range(12):
        np.save(folder / f"s{i:02d}.npy", list(SHAPES.values())[i % 3](n=800, seed=i).points)
    db = tmp_path / "db.npz"
    parts = Path(str(db) + ".parts")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "pcshape", "index", str(folder), "-o", str(db), "--jobs",
               "2", "--method", "robust", "-k", "20", "-t", "0.1"]
    proc = subprocess.Popen(command, env=env, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if when == "workers starting":
                try:
                    workers = [c for c in psutil.Process(proc.pid).children(recursive=True)
                               if "spawn_main" in " ".join(c.cmdline())]
                except psutil.Error:  # a process came or went meanwhile
                    workers = []
                if len(workers) >= 2:
                    break
            elif _checkpoints(parts):
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run finished before it could be interrupted"
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["pcshape: error: interrupted"], err
    assert not db.exists()


# ------------------------------------------------------------- audit a2 / a3 (session 10)
@pytest.mark.parametrize("option, message", [
    (["-k", "1"], "argument -k: must be at least 2, got 1"),
    (["--mesh-samples", "2"], "argument --mesh-samples: must be at least 4, got 2"),
    # the parser cannot know t_max: build_params refuses it before any file is described
    (["-t", "2"], "pcshape: error: the feature vector's t (2.0) must be <= its t_max (1.0)"),
])
def test_index_usage_errors_are_exit_2_before_any_work(collection, tmp_path, capsys, option,
                                                       message):
    """-k 1 and --mesh-samples 2 were "pcshape: error: ValueError: k must be >= 2, got 1",
    exit 1; -t 2 failed on every file and then exited 1."""
    folder, _ = collection
    db = tmp_path / "db.npz"
    assert main(["index", str(folder), "-o", str(db), "--jobs", "0", *option]) == 2
    err = capsys.readouterr().err
    assert message in err and "ValueError" not in err and "skipped" not in err
    assert not db.exists() and not Path(str(db) + ".parts").exists()


def test_the_parser_minimums_are_build_params_minimums():
    import pcshape.cli.index as cli_index
    from pcshape.similarity import pipeline

    assert (cli_index.MIN_K, cli_index.MIN_MESH_SAMPLES) == (pipeline.MIN_K, pipeline.MIN_MESH_SAMPLES)
    for bad, match in (({"k": pipeline.MIN_K - 1}, "k must be >= 2"),
                       ({"mesh_samples": pipeline.MIN_MESH_SAMPLES - 1}, "mesh_samples must be >= 4"),
                       ({"descriptor_params": {"tt": 0.1}}, "feature_vector has no parameter.* tt"),
                       ({"descriptor_params": {"t": 2.0}}, "t .2.0. must be <= its t_max")):
        with pytest.raises(ValueError, match=match):
            build_params(**bad)


def _rewrite(db: Path, out: Path, **json_changes) -> Path:
    """``db`` with keys of its JSON arrays changed (``build={"k": 50}``) written to ``out``."""
    import json

    with np.load(db, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    for key, changes in json_changes.items():
        arrays[key] = np.array(json.dumps({**json.loads(str(arrays[key])), **changes}))
    np.savez(out, **arrays)
    return out


@pytest.mark.parametrize("key, changes, shown", [
    ("build", {"descriptor_params": {"t": 0.2}}, "t=0.1 (the build gives 0.2)"),
    ("params", {"t": 0.2}, "t=0.2 (the build gives 0.1)"),
    ("build", {"k": 30}, "eigenpairs=20 (the build gives 30)"),
    ("build", {"method": "spcl"}, "operator='robust' (the build gives 'spcl')"),
])
def test_load_refuses_params_that_disagree_with_the_build(collection, tmp_path, capsys, key,
                                                          changes, shown):
    """It loaded, and the query failed with "ValueError: descriptor built with incompatible
    parameters", exit 1 — or, for another k, compared descriptors of two different k."""
    folder, _ = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, jobs=0)
    bad = _rewrite(db, tmp_path / "bad.npz", **{key: changes})
    with pytest.raises(InputError, match=f"bad.npz: corrupt shape index: the descriptors' "
                                         f"parameters disagree with the build .*{re.escape(shown)}"):
        ShapeIndex.load(bad)
    capsys.readouterr()
    assert main(["query", str(folder / "cube0.npy"), "--db", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pcshape: error: {bad}: corrupt shape index")


def test_an_index_refuses_a_first_descriptor_its_build_would_not_give(collection):
    from pcshape.similarity import describe

    folder, _ = collection
    other = describe(folder / "cube0.npy", {**BUILD, "k": 12})
    index = ShapeIndex("feature_vector", build=build_params(**BUILD))
    with pytest.raises(ValueError, match="eigenpairs=12 .the build gives 20."):
        index.add("cube0", other)
    with pytest.raises(ValueError, match="t=0.3 .the build gives 0.1."):
        ShapeIndex("feature_vector", params={"t": 0.3}, build=build_params(**BUILD))


def test_a_query_that_cannot_be_compared_is_an_input_error_naming_the_database(
        collection, tmp_path, capsys, monkeypatch):
    import dataclasses

    import pcshape.similarity.pipeline as pipeline

    folder, _ = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, jobs=0)
    real = pipeline.describe
    monkeypatch.setattr(pipeline, "describe", lambda path, build: dataclasses.replace(
        real(path, build), params={**real(path, build).params, "nu": 3}))
    capsys.readouterr()
    assert main(["query", str(folder / "cube0.npy"), "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pcshape: error: {db}: {folder / 'cube0.npy'} "
                                               "cannot be compared with this database's shapes")
    assert "nu=3 (index: 10)" in err[0]


def test_a_file_where_the_checkpoint_folder_goes(collection, tmp_path, capsys):
    """It was "pcshape: error: ro.npz.parts: File exists", exit 1."""
    folder, _ = collection
    db = tmp_path / "ro.npz"
    parts = tmp_path / "ro.npz.parts"
    parts.write_text("someone's file\n")
    with pytest.raises(InputError, match="ro.npz.parts: is not a folder, but .*ro.npz keeps its "
                                         "checkpoints in a folder of that name"):
        index_files(folder, db, build=BUILD, jobs=0)
    assert main(["index", str(folder), "-o", str(db), "--jobs", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"pcshape: error: {parts}: is not a folder")
    assert parts.read_text() == "someone's file\n" and not db.exists()


def test_labels_csv_repeats_extra_columns_and_contradictions(tmp_path):
    import pcshape

    path = tmp_path / "labels.csv"
    path.write_text("name,label,notes\nx,ball,round\ny,ring,\nx,ball\n")
    with pytest.warns(pcshape.PcshapeWarning) as caught:
        assert read_labels(path) == {"x": "ball", "y": "ring"}
    texts = [str(w.message) for w in caught]
    assert any("1 row(s) repeat a name with the same label (first: line 4, 'x', as on line 2)"
               in t for t in texts)
    # the header's third column and y's empty trailing cell are no extra column
    assert any("1 row(s) have more than two columns (first: line 2)" in t for t in texts)
    path.write_text("x,ball\ny,ring\nx,cube\n")  # the second x silently won
    with pytest.raises(InputError, match="labels.csv: line 3: 'x' is labelled 'cube', but line "
                                         "1 labels it 'ball'"):
        read_labels(path)


def test_label_names_with_or_without_folder_or_extension():
    from pcshape.batch import label_for

    for key in ("a/x.ply", "a/x", "x.ply", "x"):  # 'a/x' did not match a/x.ply
        assert label_for("a/x.ply", {key: "chair"}) == "chair", key
    assert label_for("a/x.ply", {"b/x": "chair", "x.off": "cup"}) is None
    # the most specific name wins
    assert label_for("a/x.ply", {"x": "any", "a/x": "this one"}) == "this one"


def test_label_rows_that_name_no_file_are_warned_about(collection, tmp_path):
    import pcshape

    folder, labels = collection
    labels.write_text(labels.read_text() + "sub/sphere1,sphere\ntorsu0,torus\nsub/cube1.xyz,box\n")
    with pytest.warns(pcshape.PcshapeWarning) as caught:
        report = index_files(folder, tmp_path / "db.npz", build=BUILD, labels=labels, jobs=0)
    texts = [str(w.message) for w in caught]
    assert any(t.startswith(f"{labels}: 1 of 9 label(s) name no file of {folder}: 'torsu0'")
               for t in texts), texts
    # sub/cube1.xyz is 'box' as its full name, 'cube' as cube1: said, and the full name wins
    assert any("1 file(s) are given two different labels (first: sub/cube1.xyz, 'box'" in t
               for t in texts), texts
    assert report.index.labels[report.index.names.index("sub/cube1.xyz")] == "box"


def test_files_the_labels_do_not_name_are_warned_about(collection, tmp_path):
    # a shape added to the folder but not to labels.csv was indexed unlabelled in silence
    import pcshape

    folder, labels = collection
    rows = [r for r in labels.read_text().splitlines() if "cube0" not in r]
    labels.write_text("\n".join(rows) + "\n")
    with pytest.warns(pcshape.PcshapeWarning) as caught:
        report = index_files(folder, tmp_path / "db.npz", build=BUILD, labels=labels, jobs=0)
    texts = [str(w.message) for w in caught]
    # of the shapes indexed: broken.ply has no row either, but it is no shape
    assert any(t.startswith(f"{labels}: 1 of 6 shape(s) have no label there and are indexed "
                            "unlabelled: 'cube0.npy'") for t in texts), texts
    assert report.index.labels[report.index.names.index("cube0.npy")] is None


def test_a_rerun_without_labels_keeps_the_labels_of_the_database(collection, tmp_path, capsys):
    """Re-indexing without --labels dropped every label of the database it replaced."""
    import pcshape

    folder, labels = collection
    db = tmp_path / "db.npz"
    first = index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    np.save(folder / "extra.npy", datasets.sphere(n=300, seed=7).points)  # a new, unlabelled file
    again = index_files(folder, db, build=BUILD, jobs=0)
    index = ShapeIndex.load(db)
    assert dict(zip(index.names, index.labels)) == {**dict(zip(first.index.names,
                                                               first.index.labels)),
                                                    "extra.npy": None}
    assert again.kept_labels == first.index.names
    capsys.readouterr()
    args = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust", "-k", "20",
            "-t", "0.1"]
    assert main(args) == 0
    assert "6 shapes keep the labels the database it replaces gave them" in capsys.readouterr().out
    # --labels sets them anew: a shape the CSV leaves out loses its label, and is named
    labels.write_text("".join(f"{n}{s},{n}\n" for n in SHAPES for s in range(2) if n != "cube"))
    with pytest.warns(pcshape.PcshapeWarning, match="db.npz: 2 shape.s. labelled in the database "
                                                    "it replaces have no label in .*cube0.npy"):
        report = index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    assert report.kept_labels == []
    assert report.index.labels[report.index.names.index("cube0.npy")] is None


def test_missing_output_folders_are_created_as_by_every_command_but_not_left_empty(
        collection, tmp_path, capsys):
    """`pcshape hks ... -o new/dir/x.ply` creates new/dir (atomic_write); so does index. A run
    that described nothing left new/dir/db.npz.parts behind (only the parts folder went)."""
    folder, _ = collection
    db = tmp_path / "new" / "dir" / "db.npz"
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "b.ply").write_text("not a ply\n")
    assert main(["index", str(bad), "-o", str(db), "--jobs", "0"]) == 2
    assert "db.npz not written" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
    assert main(["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust", "-k",
                 "20", "-t", "0.1"]) == 0
    assert len(ShapeIndex.load(db)) == 6


def test_a_file_refused_by_the_index_is_counted_once(collection, tmp_path, capsys, monkeypatch):
    """A file described but then refused by the index (its descriptor's shape) was counted as
    computed and as skipped: "20 shapes (21 computed, ... 74 skipped)"."""
    import dataclasses

    import pcshape.similarity.pipeline as pipeline

    folder, _ = collection
    real = pipeline.describe

    def odd(path, build):  # torus0's descriptor has one row too few
        d = real(path, build)
        return dataclasses.replace(d, values=d.values[:-1]) if "torus0" in str(path) else d

    monkeypatch.setattr(pipeline, "describe", odd)
    db = tmp_path / "db.npz"
    report = index_files(folder, db, build=BUILD, jobs=0)
    assert sorted(n for n, _ in report.failed) == ["broken.ply", "torus0.npy"]
    assert "torus0.npy" not in report.computed and len(report.computed) == 5
    args = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust", "-k", "20",
            "-t", "0.1"]
    capsys.readouterr()
    assert main(args) == 0  # the rerun takes torus0 from its checkpoint, refused again
    assert "5 shapes (0 computed, 5 from checkpoints, 2 skipped)" in capsys.readouterr().out


def test_worker_warnings_are_shown_once_each(tmp_path, capsys):
    """--method pcdl showed no warning that the PCDL is solved through its symmetric part:
    describe_file ignored every PcshapeWarning (and workers cannot print to the command)."""
    folder = tmp_path / "two"
    folder.mkdir()
    for i, make in enumerate((datasets.sphere, datasets.torus)):
        np.save(folder / f"s{i}.npy", make(n=200, seed=i).points)
    db = tmp_path / "db.npz"
    args = ["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "pcdl", "-k", "10"]
    for _ in range(2):  # computed, then from checkpoints: the same warning
        assert main(args) == 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert err[0].startswith("pcshape: warning: s0.npy: the stiffness is not symmetric")
        assert err[0].endswith("symmetric part (L + Lᵀ)/2 (likewise 1 other file: s1.npy)")


def test_worker_warnings_keep_their_file_and_drop_its_path(tmp_path, monkeypatch):
    import warnings

    import pcshape
    import pcshape.similarity.pipeline as pipeline
    from pcshape.batch import Described, describe_file

    path = tmp_path / "s.npy"
    np.save(path, datasets.sphere(n=300, seed=0).points)

    def noisy(p, build):
        warnings.warn(f"{p}: dropped 2 of 302 points with NaN/inf coordinates",
                      pcshape.PcshapeWarning)
        warnings.warn("a round-off note", RuntimeWarning)  # not ours: not passed on
        return real(p, build)

    real = pipeline.describe
    monkeypatch.setattr(pipeline, "describe", noisy)
    out = describe_file(str(path), {**BUILD})
    assert isinstance(out, Described)
    assert out.warnings == ("dropped 2 of 302 points with NaN/inf coordinates",)


def test_the_local_cluster_silences_distributed_logs(monkeypatch):
    """Under load a worker logged "Failed to communicate with scheduler during heartbeat"
    and a ~20-line traceback at ERROR (exit 0, the database fine): the local cluster is
    made with its logs silenced below CRITICAL."""
    import logging

    import distributed

    from pcshape.batch import dask_client

    made = {}

    class FakeCluster:
        def __init__(self, **kwargs):
            made.update(kwargs)

        def close(self):
            made["closed"] = True

    class FakeClient:
        def __init__(self, cluster):
            self.cluster = cluster

        def close(self):
            pass

    monkeypatch.setattr(distributed, "LocalCluster", FakeCluster)
    monkeypatch.setattr(distributed, "Client", FakeClient)
    with dask_client(jobs=2) as client:
        assert isinstance(client, FakeClient)
    assert made["silence_logs"] >= logging.CRITICAL and made["n_workers"] == 2
    assert made["closed"]


# ------------------------------------------------ FIFOs and dangling links among the inputs
def _run_with_timeout(code: str, cwd: Path) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter: a FIFO that blocks fails the test instead of hanging it."""
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True,
                          timeout=120)


def test_read_labels_refuses_a_fifo(tmp_path):
    os.mkfifo(tmp_path / "labels.csv")
    done = _run_with_timeout(
        "from pcshape.batch import read_labels\nfrom pcshape import InputError\n"
        "try:\n    read_labels('labels.csv')\nexcept InputError as e:\n    print('REFUSED', e)\n",
        tmp_path)
    assert "REFUSED labels.csv: not a regular file" in done.stdout, done.stderr


def test_fifos_and_dangling_links_are_named_as_skipped(tmp_path):
    shp = tmp_path / "shp"
    shp.mkdir()
    for name in ("sphere", "torus"):
        np.savetxt(shp / f"{name}.xyz", SHAPES[name](300, seed=0).points)
    os.mkfifo(shp / "fifo.xyz")
    os.symlink("nowhere.xyz", shp / "dangling.xyz")
    assert [n for n, _ in expand(shp)] == ["dangling.xyz", "fifo.xyz", "sphere.xyz", "torus.xyz"]
    assert expand(shp / "fifo.xyz") == [("fifo.xyz", str(shp / "fifo.xyz"))]
    done = _run_with_timeout(
        "from pcshape.batch import index_files\n"
        "r = index_files('shp', 'db.npz', build={'k': 10}, jobs=0)\n"
        "print(sorted(r.computed), sorted(r.failed))\n", tmp_path)
    assert done.stdout.strip() == (
        "['sphere.xyz', 'torus.xyz'] [('dangling.xyz', 'no such file (a dangling symbolic "
        "link)'), ('fifo.xyz', 'not a regular file')]"), done.stderr


def test_dask_waits_hold_sigterm_as_they_hold_ctrl_c():
    """SIGTERM and SIGHUP, which the command line turns into Terminated, are deferred around
    Dask's calls like Ctrl-C and delivered on leaving; an ignored signal stays ignored."""
    import os
    import signal

    from pcshape.batch import _sigint_held

    class Stop(Exception):
        pass

    def stop(signum, frame):
        raise Stop(signum)

    before = {num: signal.getsignal(num) for num in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        for num in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(num, stop)
            reached_the_end = False
            with pytest.raises(Stop) as caught:
                with _sigint_held(block=False) as interrupted:
                    os.kill(os.getpid(), num)
                    for _ in range(100):  # a handler runs between bytecodes: let it
                        if interrupted():
                            break
                        time.sleep(0.01)
                    held = interrupted()
                    reached_the_end = True  # a signal not held raised Stop before here
            assert reached_the_end and held
            assert caught.value.args == (num,)
            assert signal.getsignal(num) is stop  # the caller's handler is back
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with _sigint_held(block=True) as interrupted:
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            assert not interrupted()
    finally:
        for num, handler in before.items():
            signal.signal(num, handler)


def test_a_file_that_fails_for_one_run_gets_its_label_back(collection, tmp_path, capsys):
    """A file that failed (or was away) for one run lost its label for good: the label came
    only from the database replaced, which no longer had the shape."""
    import pcshape

    folder, labels = collection
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    good = (folder / "cube0.npy").read_bytes()
    (folder / "cube0.npy").write_bytes(good[:100])  # torn: skipped this time
    with pytest.warns(pcshape.PcshapeWarning, match=r"lacks 1 of the 6 .*cube0.npy.*the label "
                                                    r"of 1 is kept in .*labels.json"):
        index_files(folder, db, build=BUILD, jobs=0)
    assert "cube0.npy" not in ShapeIndex.load(db)
    (folder / "cube0.npy").write_bytes(good)
    (folder / "sub" / "torus1.xyz").rename(tmp_path / "torus1.xyz")  # away for a run
    capsys.readouterr()
    assert main(["index", str(folder), "-o", str(db), "--jobs", "0", "--method", "robust",
                 "-k", "20", "-t", "0.1"]) == 0
    assert "1 shape back in the database gets back the label it had: cube0.npy" in \
        capsys.readouterr().out
    (tmp_path / "torus1.xyz").rename(folder / "sub" / "torus1.xyz")
    report = index_files(folder, db, build=BUILD, jobs=0)
    assert report.restored_labels == ["sub/torus1.xyz"]
    index = ShapeIndex.load(db)
    assert dict(zip(index.names, index.labels)) == {
        "cube0.npy": "cube", "sphere0.npy": "sphere", "torus0.npy": "torus",
        "sub/cube1.xyz": "cube", "sub/sphere1.xyz": "sphere", "sub/torus1.xyz": "torus"}
    # --labels still sets them anew, the store with them: a label it removes stays removed
    labels.write_text("".join(f"{n}{s},{n}\n" for n in SHAPES for s in range(2) if n != "cube"))
    with pytest.warns(pcshape.PcshapeWarning):
        index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    (folder / "cube0.npy").write_bytes(good[:100])
    with pytest.warns(pcshape.PcshapeWarning):
        index_files(folder, db, build=BUILD, jobs=0)
    (folder / "cube0.npy").write_bytes(good)
    index = index_files(folder, db, build=BUILD, jobs=0).index
    assert index.labels[index.names.index("cube0.npy")] is None
    # ... also for a file away during the --labels run: the old label came back (review)
    (folder / "sub" / "torus1.xyz").rename(tmp_path / "torus1.xyz")
    labels.write_text("".join(f"{n}{s},{n}\n" for n in SHAPES for s in range(2) if n != "torus")
                      + "torus1,ring\n")
    with pytest.warns(pcshape.PcshapeWarning):
        index_files(folder, db, build=BUILD, labels=labels, jobs=0)
    (tmp_path / "torus1.xyz").rename(folder / "sub" / "torus1.xyz")
    index = index_files(folder, db, build=BUILD, jobs=0).index
    assert index.labels[index.names.index("sub/torus1.xyz")] == "ring"
    assert index.labels[index.names.index("torus0.npy")] is None


def _two_pieces(n: int) -> np.ndarray:
    """``n`` points on two unit spheres 5 apart: a cloud with two zero modes."""
    rng = np.random.default_rng(0)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v[n // 2:, 0] += 5.0
    return v


def test_the_build_not_the_first_file_decides_the_index_params(collection, tmp_path):
    """A small two-piece cloud whose ShapeDNA has one value fewer, named to sort first, set
    the index's params: every other file was skipped as incompatible."""
    folder, _ = collection
    # the SPCL's 40 pairs of 40 points: 38 non-zero eigenvalues, not 39
    np.save(folder / "0small.npy", _two_pieces(40))
    build = {"descriptor": "shapedna", "method": "spcl", "k": 40}
    report = index_files(folder, tmp_path / "db.npz", build=build, jobs=0)
    assert dict(report.failed).keys() == {"0small.npy", "broken.ply"}
    assert "k=38 (index: 39)" in dict(report.failed)["0small.npy"]
    assert len(report.index) == 6 and report.index.params["k"] == 39
    assert ShapeIndex.load(tmp_path / "db.npz").names == report.index.names


def test_a_damaged_checkpoint_is_recomputed(collection, tmp_path):
    """A checkpoint with the right key but values that disagree with its params was trusted:
    the other files were skipped, and the database written was one load calls corrupt, on
    every rerun."""
    import pcshape

    folder, _ = collection
    db = tmp_path / "db.npz"
    build = {**BUILD, "descriptor": "d2", "descriptor_params": {}}
    first = index_files(folder, db, build=build, jobs=0)
    key = part_key(str(folder / "cube0.npy"), build_params(**build))
    part = Path(f"{db}.parts") / f"{key}.npz"
    with np.load(part) as data:
        arrays = dict(data)
    arrays["values"] = arrays["values"][:60]
    np.savez(part, **arrays)
    with pytest.warns(pcshape.PcshapeWarning, match=r"cube0.npy: its checkpoint .* is damaged "
                                                    r"\(values of shape \(60,\), where its "
                                                    r"params give \(64,\)\); recomputed"):
        report = index_files(folder, db, build=build, jobs=0)
    assert report.computed == ["cube0.npy"] and len(report.reused) == 5
    _same_index(ShapeIndex.load(db), first.index)
    assert index_files(folder, db, build=build, jobs=0).computed == []  # rewritten, whole


def test_an_existing_file_with_pattern_characters_is_that_file(tmp_path):
    """'scan[1].off' was read as a pattern: it matched scan1.off, or nothing at all."""
    folder = tmp_path / "br"
    folder.mkdir()
    for name in ("scan[1].xyz", "scan1.xyz", "a*b?.xyz"):
        (folder / name).write_text("0 0 0\n")
    assert expand(folder / "scan[1].xyz") == [("scan[1].xyz", str(folder / "scan[1].xyz"))]
    assert expand(folder / "a*b?.xyz") == [("a*b?.xyz", str(folder / "a*b?.xyz"))]
    (folder / "scan[1].xyz").unlink()
    assert [n for n, _ in expand(folder / "scan[1].xyz")] == ["scan1.xyz"]  # a pattern again


def test_a_folder_source_follows_linked_folders_as_a_glob_does(tmp_path):
    """os.walk left symbolically linked subfolders out, silently, while 'DIR/**/*' took them."""
    tie = tmp_path / "tie"
    (tie / "deeper").mkdir(parents=True)
    for name in ("t1.xyz", "deeper/t2.xyz"):
        (tie / name).write_text("0 0 0\n")
    folder = tmp_path / "lnk"
    folder.mkdir()
    (folder / "own.xyz").write_text("0 0 0\n")
    (folder / "linked").symlink_to(tie)
    names = [n for n, _ in expand(folder)]
    assert names == ["linked/deeper/t2.xyz", "linked/t1.xyz", "own.xyz"]
    assert [n for n, _ in expand(str(folder / "**" / "*.xyz"))] == names
    # never round a cycle: a link to an ancestor, and one to itself, are not walked into
    (tie / "deeper" / "loop").symlink_to(folder)
    (tie / "self").symlink_to(tie)
    assert [n for n, _ in expand(folder)] == names
    # ... and a ** pattern neither: Python's glob went round them (each file 41 times as
    # linked/deeper/loop/linked/..., or, with two links, a walk that did not end)
    import threading

    got: list = []
    walk = threading.Thread(target=lambda: got.append(
        [n for n, _ in expand(str(folder / "**" / "*.xyz"))]), daemon=True)
    walk.start()
    walk.join(60)  # a bound for the broken case only (it ran on past 30 s); it takes < 0.1 s
    assert got == [names]
    assert [n for n, _ in expand(str(folder / "**" / "deeper" / "t?.xyz"))] == [
        "linked/deeper/t2.xyz"]


def test_hidden_folders_are_skipped_like_hidden_files(tmp_path):
    """Hidden files were skipped but files in hidden folders indexed: a notebook's
    .ipynb_checkpoints/a-checkpoint.off duplicated a.off in the database."""
    folder = tmp_path / "hid"
    (folder / ".ipynb_checkpoints").mkdir(parents=True)
    (folder / "sub" / ".cache").mkdir(parents=True)
    for name in ("a.xyz", ".hidden.xyz", ".ipynb_checkpoints/a-checkpoint.xyz",
                 "sub/b.xyz", "sub/.cache/b.xyz"):
        (folder / name).write_text("0 0 0\n")
    assert [n for n, _ in expand(folder)] == ["a.xyz", "sub/b.xyz"]
    assert [n for n, _ in expand(str(folder / "**" / "*.xyz"))] == ["a.xyz", "sub/b.xyz"]
    # a hidden folder named as the source is searched
    assert [n for n, _ in expand(folder / "sub" / ".cache")] == ["b.xyz"]


def test_query_json_and_text_for_awkward_names(tmp_path, capsys):
    """query had no machine-readable output, and its table could not be split: a missing
    label left 3 fields, a name with a space 5, a newline in a name broke the row in two, and
    CJK names misaligned the columns (str.ljust counts code points, not columns)."""
    import json

    folder = tmp_path / "odd"
    folder.mkdir()
    names = ["a b.xyz", "a\nb.xyz", "日本.xyz", "plain.xyz"]
    for seed, name in enumerate(names):
        np.savetxt(folder / name, datasets.sphere(n=300, seed=seed).points)
    db = tmp_path / "db.npz"
    index_files(folder, db, build=BUILD, jobs=0,
                labels={"a b": "with space", "日本": "-", "plain": "ball"})
    query = str(folder / "plain.xyz")
    assert main(["query", query, "--db", str(db), "--top", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["query"] == query and out["database"] == str(db)
    assert out["descriptor"] == "feature_vector" and out["shapes"] == 4
    rows = out["results"]
    assert [r["rank"] for r in rows] == [1, 2, 3, 4]
    assert sorted(r["name"] for r in rows) == sorted(names)
    index = ShapeIndex.load(db)
    assert rows[0] == {"rank": 1, "name": "plain.xyz", "distance": 0.0, "label": "ball",
                       "index": index.names.index("plain.xyz")}
    by_name = {r["name"]: r for r in rows}
    assert by_name["a\nb.xyz"]["label"] is None and by_name["日本.xyz"]["label"] == "-"
    assert [r["distance"] for r in rows] == [float(d) for d in
                                             index.query(query, top=4).distances]
    assert main(["query", query, "--db", str(db), "--top", "4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5  # the header and 4 rows: the newline stays inside its row
    import shlex

    table = {shlex.split(line)[2]: shlex.split(line)[3] for line in lines[1:]
             if "\\n" not in line}
    assert table == {"a b.xyz": "with space", "日本.xyz": "-", "plain.xyz": "ball"}
    assert any(line.split()[2:] == ["'a\\nb.xyz'", "-"] for line in lines)
    assert any("'-'" in line for line in lines)  # the label "-", not the mark of none
    # the label column starts at one display column on every row (日本 is 4 columns wide)
    from pcshape.cli.query import _width

    shown = ("ball", "'with space'", "'-'", "-")
    starts = {_width(line[:-len(next(t for t in shown if line.endswith("  " + t)))])
              for line in lines[1:]}
    assert len(starts) == 1
