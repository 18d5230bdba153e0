"""Issue 8, command-line side: every case of the bad-input corpus (tests/badinput.py) makes
``pcshape info`` and ``pcshape hks`` exit within 10 s with status 2 and one line
``pcshape: error: FILE: ...`` or produce a valid result (with a warning where points were
dropped) — never a traceback, never a hang, never exit status 1 (a failure of ours).

All cases run in-process through :func:`pcshape.cli.main` (fast); a handful also run as real
processes, where a hang in C code could not hide from the timeout.
"""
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

from badinput import make_corpus
from pcshape.cli import main

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 10.0


class _Hang(BaseException):
    """Raised by the alarm; a BaseException so that no ``except Exception`` swallows it."""


def _alarm(signum, frame):
    raise _Hang()


def run_inprocess(argv: list[str]) -> tuple[int, str, str, float]:
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, LIMIT_S)
    start = time.perf_counter()
    try:
        with redirect_stdout(out), redirect_stderr(err):
            rc = main(argv)
    except _Hang:
        rc = None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return rc, out.getvalue(), err.getvalue(), time.perf_counter() - start


def judge(case, command: str, rc, out: str, err: str, elapsed: float, output: Path | None):
    """The problems with one run (an empty list when it behaved)."""
    problems = []
    if rc is None or elapsed > LIMIT_S:
        return [f"did not finish within {LIMIT_S:.0f} s"]
    if "Traceback" in err or "Traceback" in out:
        problems.append("printed a traceback")
    lines = err.splitlines()
    errors = [ln for ln in lines if ln.startswith("pcshape: error: ")]
    others = [ln for ln in lines if not ln.startswith(("pcshape: error: ", "pcshape: warning: "))]
    if others:
        problems.append(f"unexpected stderr lines {others[:2]}")
    if rc == 2:
        if len(errors) != 1:
            problems.append(f"exit 2 with {len(errors)} error lines")
        elif not errors[0].startswith(f"pcshape: error: {case.path}: "):
            problems.append(f"error line does not start with the file name: {errors[0]!r}")
        if case.must_fail is False and command == "info":
            problems.append(f"a readable file was refused by info: {errors}")
    elif rc == 0:
        if case.must_fail:
            problems.append("accepted a file that must be refused")
        if errors:
            problems.append("exit 0 with an error line")
        if case.warns and not any(ln.startswith("pcshape: warning: ") for ln in lines):
            problems.append("points were dropped without a warning")
        if command == "hks" and output is not None:
            problems.extend(_check_hks_output(case, output))
    else:
        problems.append(f"exit status {rc} (expected 0 or 2): {err.strip()!r}")
    return problems


def _check_hks_output(case, output: Path) -> list[str]:
    import pcshape
    from plyfile import PlyData

    if not output.exists():
        return ["exit 0 but no output written"]
    import warnings

    v = PlyData.read(str(output))["vertex"].data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pcshape.PcshapeWarning)  # the CLI already showed it
        n = len(pcshape.read(case.path).points)
    fields = [name for name in v.dtype.names if name.startswith("hks_t")]
    problems = []
    if len(v) != n:
        problems.append(f"output has {len(v)} points, the file {n}")
    if not fields:
        problems.append("output has no hks field")
    for name in fields:
        if not (np.all(np.isfinite(v[name])) and np.all(v[name] > 0)):
            problems.append(f"{name} is not finite and positive")
    return problems


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    cases = make_corpus(tmp_path_factory.mktemp("badinput"))
    assert len(cases) >= 50
    _compile_kernels(cases, tmp_path_factory.mktemp("warm"))
    return cases


def _compile_kernels(cases, folder: Path) -> None:
    """Run one good case with no time limit first, so that the limit times the handling of
    each input, not numba compiling the operator's kernels. With a cold cache (a fresh
    install, or a kernel's source just edited) the first compile takes over 10 s; the alarm
    then interrupted it in every good case in turn, none of which got to cache it, and 8 of
    117 cases "did not finish" (NUMBA_CACHE_DIR set to an empty folder reproduces it)."""
    good = next(c for c in cases if c.must_fail is False and not c.warns)
    with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()):
        rc = main(["hks", good.path, "-k", "8", "-t", "0.05", "-o", str(folder / "warm.ply")])
    assert rc == 0, f"the good case {good.kind} failed: exit status {rc}"


@pytest.mark.parametrize("command", ["info", "hks"])
def test_every_bad_input_gets_one_line_or_a_valid_result(corpus, tmp_path, command, recwarn):
    failures = []
    slowest = (0.0, "")
    for i, case in enumerate(corpus):
        output = tmp_path / f"out{i}.ply" if command == "hks" else None
        argv = [command, case.path]
        if command == "hks":
            argv += ["-k", "8", "-t", "0.05", "-o", str(output)]
        rc, out, err, elapsed = run_inprocess(argv)
        slowest = max(slowest, (elapsed, case.kind))
        for problem in judge(case, command, rc, out, err, elapsed, output):
            failures.append(f"{case.kind} ({Path(case.path).name}): {problem}")
    assert not failures, f"{len(failures)} of {len(corpus)} cases misbehaved:\n" + "\n".join(failures)
    print(f"\n{command}: {len(corpus)} cases, slowest {slowest[0]:.2f} s ({slowest[1]})")


# hostile cases where a hang or a crash would live in C code or the OS, out of SIGALRM's reach
SUBPROCESS_KINDS = ("fifo-would-block", "pcd-lzf-claims-1.2GB-from-16-bytes",
                    "ply-binary-count-1e12", "xyz-mixed-nan-inf")


def test_a_handful_as_real_processes(corpus, tmp_path):
    picked = [c for c in corpus if c.kind in SUBPROCESS_KINDS]
    # if the corpus renames its cases, still run a spread of them as processes
    if len(picked) < len(SUBPROCESS_KINDS):
        picked = corpus[:: max(1, len(corpus) // len(SUBPROCESS_KINDS))][:len(SUBPROCESS_KINDS)]
    failures = []
    for i, case in enumerate(picked):
        output = tmp_path / f"p{i}.ply"
        # hks only: it reads the file exactly as info does, then goes on to compute
        for argv in (["hks", case.path, "-k", "8", "-t", "0.05", "-o", str(output)],):
            try:
                r = subprocess.run([sys.executable, "-m", "pcshape", *argv], capture_output=True,
                                   text=True, timeout=LIMIT_S, cwd=ROOT)
            except subprocess.TimeoutExpired:
                failures.append(f"{case.kind}: {argv[0]} did not exit within {LIMIT_S:.0f} s")
                continue
            for problem in judge(case, argv[0], r.returncode, r.stdout, r.stderr, 0.0,
                                 output if argv[0] == "hks" else None):
                failures.append(f"{case.kind}: {argv[0]}: {problem}")
    assert not failures, "\n".join(failures)


def test_outputs_keep_every_input_column(tmp_path):
    """A field the input already has is never replaced: the new one gets a suffix, with a
    warning (edges' curvature over a PCD's curvature; an HKS re-run on its own output)."""
    import pcshape
    from pcshape import datasets

    cloud = datasets.load("sphere", n=600, seed=0)
    mine = np.linspace(0.0, 1.0, 600)
    src = tmp_path / "in.ply"
    pcshape.PointCloud(cloud.points, fields={"curvature": mine}).write(src)
    rc, _, err, _ = run_inprocess(["edges", str(src), "-o", str(tmp_path / "e.ply")])
    assert rc == 0 and "written as 'curvature_2'" in err
    back = pcshape.read(tmp_path / "e.ply")
    np.testing.assert_allclose(back.fields["curvature"], mine)
    assert "curvature_2" in back.fields and "sharp" in back.fields
    out = tmp_path / "h.ply"
    for k, src in (("20", tmp_path / "e.ply"), ("10", out)):
        rc, _, err, _ = run_inprocess(["hks", str(src), "-k", k, "-t", "0.05", "-o", str(out)])
        assert rc == 0
    back = pcshape.read(out)
    assert {"hks_t0.05", "hks_t0.05_2", "curvature", "curvature_2"} <= set(back.fields)
    assert not np.allclose(back.fields["hks_t0.05"], back.fields["hks_t0.05_2"])


def test_bad_budget_variable_and_missing_extra_are_usage_errors(tmp_path, monkeypatch):
    import pcshape
    from pcshape import datasets

    src = tmp_path / "in.ply"
    pcshape.PointCloud(datasets.load("sphere", n=300, seed=0).points).write(src)
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "banana")
    rc, _, err, _ = run_inprocess(["info", str(src)])
    assert rc == 2 and "PCSHAPE_MEMORY_BUDGET='banana'" in err and "ValueError" not in err
    monkeypatch.delenv("PCSHAPE_MEMORY_BUDGET")
    monkeypatch.setitem(sys.modules, "robust_laplacian", None)  # as if not installed
    rc, _, err, _ = run_inprocess(["hks", str(src), "-k", "5", "--method", "robust",
                                   "-o", str(tmp_path / "h.ply")])
    assert rc == 2 and "pip install 'pcshape[robust]'" in err and "ImportError" not in err


def test_segment_refuses_t_with_curvature(tmp_path):
    import pcshape
    from pcshape import datasets

    src = tmp_path / "in.ply"
    pcshape.PointCloud(datasets.load("cube", n=300, seed=0).points).write(src)
    rc, _, err, _ = run_inprocess(["segment", str(src), "--method", "curvature", "-t", "0.1",
                                   "-o", str(tmp_path / "out")])
    assert rc == 2 and "-t applies to" in err and not (tmp_path / "out").exists()


def _info_json(path) -> tuple[int, dict | None, str]:
    import json

    rc, out, err, _ = run_inprocess(["info", str(path), "--json"])
    return rc, (json.loads(out) if rc == 0 else None), err


def test_info_on_coordinates_whose_squared_distances_overflow(tmp_path):
    """Random doubles (a binary PLY's payload of random bytes): the box is ~1e307 across, the
    KD-tree's squared distances overflow and it answered neighbour n (exit 1, ValueError)."""
    import pcshape

    rng = np.random.default_rng(0)
    pts = rng.choice([-1.0, 1.0], (300, 3)) * 10.0 ** rng.uniform(-300, 307, (300, 3))
    src = tmp_path / "randdbl.ply"
    pcshape.PointCloud(pts).write(src)
    rc, s, err = _info_json(src)
    assert rc == 0, err
    assert s["components"] >= 1 and sum(s["component_sizes"]) == 300
    assert np.isfinite(s["spacing"]) and s["spacing"] > 0
    warning = [ln for ln in err.splitlines() if "overflow float64" in ln]
    assert len(warning) == 1 and warning[0].startswith(f"pcshape: warning: {src}: ")
    assert "distinct points merge" in warning[0]
    # a real shape at that scale is summarised like the shape itself
    base = pcshape.datasets.load("sphere", n=400, seed=0).points
    np.save(tmp_path / "big.npy", base * 1e300)
    np.save(tmp_path / "one.npy", base)
    rc, big, err = _info_json(tmp_path / "big.npy")
    _, one, _ = _info_json(tmp_path / "one.npy")
    assert rc == 0 and big["components"] == one["components"] == 1
    assert big["spacing"] / 1e300 == pytest.approx(one["spacing"], rel=1e-9)
    # a box whose side overflows float64 itself: one line, exit 2
    np.save(tmp_path / "max.npy", np.vstack([base, [[1.7e308, 0, 0], [-1.7e308, 0, 0]]]))
    rc, _, err = _info_json(tmp_path / "max.npy")
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith(f"pcshape: error: {tmp_path / 'max.npy'}: the bounding box's size "
                          "overflows float64")


def test_info_spacing_and_components_at_tiny_scales_and_few_distinct_points(tmp_path):
    import pcshape

    base = pcshape.datasets.load("sphere", n=400, seed=0).points
    np.save(tmp_path / "one.npy", base)
    _, one, _ = _info_json(tmp_path / "one.npy")
    for scale in (1e-300, 1e-200):  # squared distances underflow to 0 in the file's units
        np.save(tmp_path / "tiny.npy", base * scale)
        rc, s, err = _info_json(tmp_path / "tiny.npy")
        assert rc == 0, err
        assert s["components"] == 1 and s["spacing"] / scale == pytest.approx(one["spacing"],
                                                                             rel=1e-6)
    # 8 distinct corners, each repeated ~25 times: a KD-tree's 9 nearest see only copies
    corners = np.random.default_rng(1).integers(0, 2, (200, 3)).astype(bool)
    np.save(tmp_path / "bool.npy", corners)
    rc, s, err = _info_json(tmp_path / "bool.npy")
    assert rc == 0, err
    assert s["spacing"] == pytest.approx(1.0) and s["duplicates"] == 192
    assert s["components"] == 1  # on the distinct points (each corner's copies made 8 before)


def test_budget_refusal_names_how_the_budget_was_set(tmp_path, monkeypatch):
    """--memory-budget 10kB was told to raise PCSHAPE_MEMORY_BUDGET, which it overrides."""
    import pcshape
    from pcshape import datasets
    from pcshape.cli._common import _budget_message

    src = tmp_path / "in.ply"
    pcshape.PointCloud(datasets.load("sphere", n=300, seed=0).points).write(src)
    monkeypatch.delenv("PCSHAPE_MEMORY_BUDGET", raising=False)
    rc, _, err, _ = run_inprocess(["info", str(src), "--memory-budget", "10kB"])
    assert rc == 1 and err.count("\n") == 1 and "over the memory budget of 10 kB" in err
    assert "raise the budget set by --memory-budget (e.g. --memory-budget 64GB)" in err
    assert "PCSHAPE_MEMORY_BUDGET" not in err
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "10kB")
    rc, _, err, _ = run_inprocess(["info", str(src)])
    assert rc == 1 and err.count("\n") == 1
    assert "raise the budget set by PCSHAPE_MEMORY_BUDGET='10kB'" in err
    assert "--memory-budget" not in err
    # the option wins over the variable, and its message says so
    rc, _, err, _ = run_inprocess(["info", str(src), "--memory-budget", "20kB"])
    assert rc == 1 and "budget of 20 kB" in err and "set by --memory-budget" in err
    # neither set: the default, and both ways to raise it
    tail = "or raise the budget with PCSHAPE_MEMORY_BUDGET=<size> (e.g. PCSHAPE_MEMORY_BUDGET=64GB)"
    msg = _budget_message(f"x would need 9 GB, over the memory budget of 8 GB: {tail}", None, None)
    assert msg.endswith("or raise the default budget (half the machine's memory) with "
                        "--memory-budget <size> or PCSHAPE_MEMORY_BUDGET=<size> "
                        "(e.g. --memory-budget 64GB)")


def test_symbolic_link_loop_is_not_called_dangling(tmp_path):
    (tmp_path / "a.xyz").symlink_to(tmp_path / "b.xyz")
    (tmp_path / "b.xyz").symlink_to(tmp_path / "a.xyz")
    (tmp_path / "self.xyz").symlink_to(tmp_path / "self.xyz")
    (tmp_path / "dangling.xyz").symlink_to(tmp_path / "nowhere.xyz")
    for name in ("a.xyz", "self.xyz"):
        rc, _, err, _ = run_inprocess(["info", str(tmp_path / name)])
        assert rc == 2 and err == f"pcshape: error: {tmp_path / name}: a symbolic link loop\n"
    rc, _, err, _ = run_inprocess(["info", str(tmp_path / "dangling.xyz")])
    assert rc == 2 and err.endswith(": no such file (a dangling symbolic link)\n")


def test_api_and_command_line_word_a_path_problem_alike(tmp_path, monkeypatch):
    """pcshape.read said "is not a regular file", the CLI "not a regular file" (and so on for
    directories, dangling links, unreadable files): one check now, one wording."""
    import os

    import pcshape

    (tmp_path / "dangling.xyz").symlink_to(tmp_path / "nowhere.xyz")
    (tmp_path / "loop.xyz").symlink_to(tmp_path / "loop.xyz")
    (tmp_path / "dir.xyz").mkdir()
    os.mkfifo(tmp_path / "fifo.xyz")
    (tmp_path / "empty.xyz").write_bytes(b"")
    (tmp_path / "locked.xyz").write_text("0 0 0\n1 0 0\n0 1 0\n0 0 1\n")
    expected = {"missing.xyz": "no such file",
                "dangling.xyz": "no such file (a dangling symbolic link)",
                "loop.xyz": "a symbolic link loop", "dir.xyz": "is a directory, not a file",
                "fifo.xyz": "not a regular file", "/dev/null": "not a regular file",
                "empty.xyz": "file is empty", "locked.xyz": "permission denied"}
    real_access = os.access
    monkeypatch.setattr(os, "access",  # chmod 000 does not stop root
                        lambda p, mode: "locked" not in os.fspath(p) and real_access(p, mode))
    for name, what in expected.items():
        path = str(tmp_path / name)
        with pytest.raises(pcshape.InputError) as api:
            pcshape.read(path)
        assert str(api.value) == f"{path}: {what}"
        for argv in (["info"], ["hks", "-o", str(tmp_path / "o.ply")]):
            rc, _, err, _ = run_inprocess([*argv, path, "-q"])
            assert rc == 2 and err == f"pcshape: error: {path}: {what}\n", (argv, err)
