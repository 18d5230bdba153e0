"""What the commands print besides their results: warnings that name the input file, warnings
and notes on a line of their own beside the live progress line, ``-v``'s stages, and what a
failed ``pcshape segment`` leaves behind."""
from __future__ import annotations

import errno
import io
import json
import os
import sys
import warnings
from argparse import Namespace
from types import SimpleNamespace

import numpy as np
import pytest

from pcshape import datasets
from pcshape.cli._common import Stages, run_command
from pcshape.errors import PcshapeWarning

from _clihelp import run_cli, spheres_xyz_with_nan


@pytest.fixture(scope="module")
def xyz_with_nan(tmp_path_factory):
    # rows 5 and 301 of the file are invalid
    return spheres_xyz_with_nan(tmp_path_factory.mktemp("in"), 600, seed=4, rows=[5, 300])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("tiny") / "tiny.xyz"
    pts = datasets.sphere(60, seed=5).points
    np.savetxt(path, np.insert(pts, [7], np.nan, axis=0))  # one NaN row: the reader warns
    return path


# ------------------------------------------------------------------ warnings name the file
def warning_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("pcshape: warning: ")]


def test_a_single_file_commands_warnings_name_the_file_once(tiny, tmp_path, capsys):
    # "pcshape: warning: k=300 eigenpairs asked of a 59-point cloud" named no file, where
    # pcshape index writes "warning: NAME: ..."; the reader's NaN warning already named it
    rc, _, err = run_cli(["hks", tiny, "-k", "300", "-t", "0.1", "-o", tmp_path / "t.ply"],
                         capsys)
    assert rc == 0, err
    lines = warning_lines(err)
    assert any("k=300 eigenpairs asked" in ln for ln in lines), err
    assert any("NaN/inf" in ln for ln in lines), err
    for ln in lines:
        assert ln.startswith(f"pcshape: warning: {tiny}: "), ln
        assert ln.count(str(tiny)) == 1, ln  # never doubled


def test_query_warnings_name_the_query_file_and_the_database_its_own(monkeypatch, capsys):
    # pcshape query's "this index was built by another version" is about its database and
    # starts with its path (ShapeIndex.warn_if_other_code(source)): left as it is; the
    # query shape's own warnings take the query file's name
    def run(args):
        warnings.warn(f"{args.db}: this index was built by another version of pcshape",
                      PcshapeWarning)
        warnings.warn("the operator's graph has 2 connected components", PcshapeWarning)
        return 0

    rc = run_command(SimpleNamespace(__name__="pcshape.cli.query", run=run),
                     Namespace(verbose=0, quiet=True, file="q.off", db="db.npz"))
    err = capsys.readouterr().err.splitlines()
    assert rc == 0
    assert err == ["pcshape: warning: db.npz: this index was built by another version of pcshape",
                   "pcshape: warning: q.off: the operator's graph has 2 connected components"]


def test_view_warnings_name_its_file_but_not_a_result_folder(tmp_path, capsys):
    # view's input is args.source, not args.file: its warnings named no file
    def run(args):
        warnings.warn("a field is constant", PcshapeWarning)
        return 0

    module = SimpleNamespace(__name__="pcshape.cli.view", run=run)
    ply = tmp_path / "a.ply"
    ply.write_text("")
    rc = run_command(module, Namespace(verbose=0, quiet=True, source=str(ply)))
    assert rc == 0
    assert capsys.readouterr().err.splitlines() == [f"pcshape: warning: {ply}: a field is constant"]
    # a folder's warnings are about the files in it, which they name themselves
    rc = run_command(module, Namespace(verbose=0, quiet=True, source=str(tmp_path)))
    assert capsys.readouterr().err.splitlines() == ["pcshape: warning: a field is constant"]


def test_name_in_message():
    from pcshape.cli._common import name_in_message

    assert name_in_message("k clamped", None) == "k clamped"
    assert name_in_message("k clamped", "a.off") == "a.off: k clamped"
    assert name_in_message("a.off: dropped 3 points", "a.off") == "a.off: dropped 3 points"
    absolute = os.path.abspath("a.off")
    assert name_in_message(f"{absolute}: dropped", "a.off") == f"{absolute}: dropped"
    assert name_in_message("read a.off again", "a.off") == "read a.off again"
    # another file of the command line (the database, the cache) names its own warning
    assert name_in_message("db.npz: built by other code", "q.off", ["db.npz"]) \
        == "db.npz: built by other code"
    # a longer name that holds the subject does not name it
    assert name_in_message("xa.off and a.offset", "a.off") == "a.off: xa.off and a.offset"


# ------------------------------------------------------- progress line and messages (tty)
class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def screen(text: str) -> list[str]:
    """The lines a terminal shows for ``text``: ``\\r`` goes to the line's start, ``ESC[K``
    erases to its end, other characters overwrite."""
    lines, line, col = [], [], 0
    i = 0
    while i < len(text):
        if text.startswith("\x1b[K", i):
            del line[col:]
            i += 3
            continue
        c = text[i]
        if c == "\r":
            col = 0
        elif c == "\n":
            lines.append("".join(line).rstrip())
            line, col = [], 0
        else:
            if col < len(line):
                line[col] = c
            else:
                line.append(c)
            col += 1
        i += 1
    if line:
        lines.append("".join(line).rstrip())
    return lines


class _Command:
    """A command that warns and notes while a stage's live line is on the terminal."""

    bar = False

    @classmethod
    def run(cls, args: Namespace) -> int:
        stages = Stages(args)
        with stages.stage("eigensystem"):
            if cls.bar:
                with stages.progress(total=3, desc="files") as bar:
                    bar.update(1)
                    warnings.warn("the operator's graph has 2 connected components",
                                  PcshapeWarning)
                    stages.note("note: 1 segment(s) of 42 points never merged")
            else:
                warnings.warn("the operator's graph has 2 connected components",
                              PcshapeWarning)
                stages.note("note: 1 segment(s) of 42 points never merged")
        return 0


@pytest.mark.parametrize("bar", [False, True], ids=["live line", "tqdm bar"])
def test_warnings_and_notes_are_not_glued_to_the_progress_line(monkeypatch, bar):
    # a terminal showed "eigensystem... 0.0 spcshape: warning: ..." and
    # "segmentation... 0.3 snote: ...": the live line ends in ESC[K without a newline
    tty = FakeTTY()
    monkeypatch.setattr(sys, "stderr", tty)
    monkeypatch.setattr(sys, "stdout", tty)  # one terminal for both, as at a shell
    monkeypatch.setattr(_Command, "bar", bar)
    command = SimpleNamespace(__name__="pcshape.cli.hks", run=_Command.run)
    rc = run_command(command, Namespace(verbose=0, quiet=False, file="camel_b.obj"))
    assert rc == 0
    shown = screen(tty.getvalue())
    for mark in ("pcshape: warning: ", "note: "):  # each on a line of its own
        assert all(ln.startswith(mark) for ln in shown if mark in ln), shown
    assert ("pcshape: warning: camel_b.obj: the operator's graph has 2 connected components"
            in shown), shown
    assert "note: 1 segment(s) of 42 points never merged" in shown, shown
    assert shown[-1].startswith("eigensystem... ") and shown[-1].endswith(" s"), shown


def test_the_live_line_comes_back_after_a_message():
    tty = FakeTTY()
    stages = Stages(Namespace(verbose=0, quiet=False), stream=tty)
    with stages.stage("operator"):
        from pcshape.cli._common import emit

        emit("pcshape: warning: x", tty)
        after = tty.getvalue()
    assert after.endswith("pcshape: warning: x\noperator... 0.0 s\x1b[K")
    assert screen(tty.getvalue())[0] == "pcshape: warning: x"


# ------------------------------------------------------------------------ -v's stages
def test_verbose_shows_the_subsample_stage_only_when_subsampling(xyz_with_nan, tmp_path,
                                                                 capsys):
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["hks", path, "-k", "15", "-t", "0.1", "-v", "-o", tmp_path / "a.ply"],
                         capsys)
    assert rc == 0, err
    assert "pcshape: operator:" in err and "pcshape: subsample:" not in err
    rc, _, err = run_cli(["segment", path, "--segments", "3", "-k", "15", "-v",
                          "--subsample", "5000", "-o", tmp_path / "s"], capsys)
    assert rc == 0, err  # 5000 is not fewer than the 600 points: no subsample taken
    assert "pcshape: operator:" in err and "pcshape: subsample:" not in err
    rc, _, err = run_cli(["segment", path, "--segments", "3", "-k", "15", "-v",
                          "--subsample", "300", "-o", tmp_path / "s"], capsys)
    assert rc == 0, err
    assert "pcshape: subsample:" in err


# ------------------------------------------------------------------- segment's outputs
def test_unassigned_points_count_the_minus_one_rows_of_labels_txt(xyz_with_nan, tmp_path,
                                                                  capsys):
    # cli.md: "the points labelled -1"; milk_cartoon's JSON said 0 beside 65,793 rows of -1
    path, n_rows = xyz_with_nan
    for extra, out in (([], tmp_path / "a"), (["--subsample", "300"], tmp_path / "b")):
        rc, _, err = run_cli(["segment", path, "--segments", "3", "-k", "15", "-q", *extra,
                              "-o", out], capsys)
        assert rc == 0, err
        labels = np.loadtxt(out / "labels.txt", dtype=int)
        summary = json.loads((out / "segments.json").read_text())
        assert len(labels) == n_rows and (labels == -1).sum() == 2
        assert summary["unassigned_points"] == 2
        sizes = sum(s["size"] for s in summary["segments"])
        assert sizes + summary["unassigned_points"] == summary["n_input_points"]


def _full_disk(monkeypatch):
    import pcshape

    def full_disk(self, target, **fields):
        raise OSError(errno.ENOSPC, "No space left on device", str(target))

    monkeypatch.setattr(pcshape.PointCloud, "write", full_disk)


def test_a_failed_first_run_leaves_no_empty_output_folder(xyz_with_nan, tmp_path, capsys,
                                                          monkeypatch):
    path, _ = xyz_with_nan
    _full_disk(monkeypatch)
    out = tmp_path / "new" / "seg"  # both folders made by the run
    rc, _, err = run_cli(["segment", path, "--segments", "3", "-k", "15", "-q", "-o", out],
                         capsys)
    assert rc == 1 and "No space left on device" in err
    assert not out.exists() and not out.parent.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_failed_run_keeps_folders_that_were_there(xyz_with_nan, tmp_path, capsys,
                                                     monkeypatch):
    path, _ = xyz_with_nan
    _full_disk(monkeypatch)
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, _, err = run_cli(["segment", path, "--segments", "3", "-k", "15", "-q", "-o", empty],
                         capsys)
    assert rc == 1 and empty.is_dir()  # it existed before: kept, empty as it was
    # a new OUTDIR inside an existing folder: only the new one goes
    rc, _, err = run_cli(["segment", path, "--segments", "3", "-k", "15", "-q",
                          "-o", empty / "seg"], capsys)
    assert rc == 1 and empty.is_dir() and not (empty / "seg").exists()


def test_the_live_line_says_when_a_stage_compiles_kernels():
    # a cold numba cache spends about a minute compiling (operator... 43.9 s, 1.8 s later)
    # with nothing on the terminal to say why; a kernel loaded or compiled already says nothing
    from pcshape._numba import njit

    def fresh_kernel(x):
        return x + 1.0

    fresh_kernel.__module__ = "pcshape._test_compile_notice"  # one of pcshape's kernels
    kernel = njit(cache=False)(fresh_kernel)
    tty = FakeTTY()
    stages = Stages(Namespace(verbose=0, quiet=False), stream=tty)
    with stages.stage("operator"):
        kernel(1.0)
    with stages.stage("eigensystem"):
        kernel(2.0)  # compiled already: no compile event
    lines = screen(tty.getvalue())
    assert lines[0].startswith("operator... ") and lines[0].endswith(
        "(kernels compiled and cached: later runs skip that)"), lines
    assert lines[1].startswith("eigensystem... ") and lines[1].endswith(" s"), lines
