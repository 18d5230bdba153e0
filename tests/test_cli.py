"""The command line: help, errors, progress/verbosity, and what info/hks/example write."""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from pcshape.cli import COMMANDS, build_parser, main
from pcshape.cli._common import Stages, colorize, field_name

ROOT = Path(__file__).resolve().parents[1]


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def sphere_points(n: int, seed: int = 0, center=(0.0, 0.0, 0.0), radius: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    return np.asarray(center) + radius * x / np.linalg.norm(x, axis=1, keepdims=True)


def read_ply(path: Path):
    from plyfile import PlyData

    return PlyData.read(str(path))["vertex"].data


@pytest.fixture(scope="module")
def small_cloud(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cloud") / "sphere.npy"
    np.save(path, sphere_points(800, seed=3))
    return path


@pytest.fixture(scope="module")
def hks_run(tmp_path_factory, small_cloud):
    """One `pcshape hks` run shared by several tests (the operator is the slow part)."""
    out = tmp_path_factory.mktemp("hks")
    argv = ["hks", str(small_cloud), "-k", "30", "-t", "0.01", "0.1", "-o", str(out / "h.ply"),
            "--save-eig", str(out / "eig.npz"), "-v"]
    from contextlib import redirect_stderr, redirect_stdout

    so, se = io.StringIO(), io.StringIO()
    with redirect_stdout(so), redirect_stderr(se):
        rc = main(argv)
    return rc, so.getvalue(), se.getvalue(), out


# ---------------------------------------------------------------------------- help
def test_every_command_help_shows_a_worked_example(capsys):
    parser, modules = build_parser()
    # every registered command loads: a missing or broken module is a failure, not "not yet"
    assert set(modules) == set(COMMANDS), sorted(set(COMMANDS) - set(modules))
    assert "unavailable" not in capsys.readouterr().err
    for name in modules:
        assert main([name, "--help"]) == 0
        out = capsys.readouterr().out
        assert "example:" in out and f"pcshape {name}" in out.split("example:")[1], name


def test_info_help_lists_every_format_read_accepts(capsys):
    # it left out .asc and .pts; the list is written out (no numpy at start), so checked here
    from pcshape.io import supported_extensions

    assert main(["info", "--help"]) == 0
    out = capsys.readouterr().out
    listed = out.split("point cloud or mesh (")[1].split(")")[0].split()
    assert sorted(listed) == supported_extensions()


def test_main_help_and_version(capsys):
    assert main(["--version"]) == 0
    assert "pcshape" in capsys.readouterr().out
    assert main([]) == 2  # no command: the overview, on stderr
    assert "COMMAND" in capsys.readouterr().err


def test_the_version_is_the_installed_packages():
    # written twice (pyproject.toml and pcshape/__init__.py); the installed metadata is the
    # pyproject's, so a bump of one alone fails here
    from importlib.metadata import version

    import pcshape

    assert version("pcshape") == pcshape.__version__


def test_registry_modules_follow_the_contract():
    import importlib

    for name, mod in COMMANDS.items():
        module = importlib.import_module(mod, "pcshape.cli")  # each one must exist
        for attr in ("HELP", "EXAMPLE", "add_arguments", "run"):
            assert hasattr(module, attr), (name, attr)


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("command", ["info", "hks"])
def test_missing_file_is_one_line_exit_2(capsys, tmp_path, command):
    missing = tmp_path / "nope.ply"
    argv = [command, missing] + (["-o", tmp_path / "o.ply"] if command == "hks" else [])
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 2
    assert err == f"pcshape: error: {missing}: no such file\n"


def test_directory_and_unreadable_file(capsys, tmp_path):
    rc, _, err = run_cli(capsys, "info", tmp_path)
    assert rc == 2 and err.startswith(f"pcshape: error: {tmp_path}: is a directory")
    if os.geteuid() != 0:  # root reads anything
        f = tmp_path / "locked.xyz"
        f.write_text("0 0 0\n")
        f.chmod(0)
        rc, _, err = run_cli(capsys, "info", f)
        assert rc == 2 and err == f"pcshape: error: {f}: permission denied\n"


def test_bad_output_paths_fail_before_computing(capsys, small_cloud, tmp_path):
    rc, _, err = run_cli(capsys, "hks", small_cloud, "-o", tmp_path / "out.txt")
    assert rc == 2 and "output must end with .ply" in err and err.count("\n") == 1
    rc, _, err = run_cli(capsys, "hks", small_cloud, "-o", tmp_path)
    assert rc == 2 and "is a directory" in err
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc, _, err = run_cli(capsys, "hks", small_cloud, "-o", blocker / "sub" / "o.ply")
    assert rc == 2 and "is a file" in err


def test_usage_errors_exit_2_without_traceback(capsys, small_cloud):
    for argv in (["hks", small_cloud], ["hks", small_cloud, "-o", "x.ply", "-k", "0"],
                 ["hks", small_cloud, "-o", "x.ply", "-t", "-1"],
                 ["hks", small_cloud, "-o", "x.ply", "-t", "0.1", "--times", "3"],
                 ["nosuchcommand"], ["info", small_cloud, "--memory-budget", "lots"]):
        rc, _, err = run_cli(capsys, *argv)
        assert rc == 2, argv
        assert "Traceback" not in err


def test_internal_failure_is_one_line_exit_1(capsys, monkeypatch, small_cloud):
    import pcshape.cli.info as info

    def broken(*a, **k):
        raise RuntimeError("something inside\nbroke")

    monkeypatch.setattr(info, "summarize", broken)
    rc, _, err = run_cli(capsys, "info", small_cloud)
    assert rc == 1
    assert err == "pcshape: error: RuntimeError: something inside broke\n"
    rc, _, err = run_cli(capsys, "info", small_cloud, "-vv")
    assert rc == 1 and "Traceback" in err  # -vv is the way to get one


def test_memory_budget_refusal_names_budget_and_way_out(capsys, small_cloud, tmp_path):
    rc, _, err = run_cli(capsys, "hks", small_cloud, "-k", "30", "-o", tmp_path / "o.ply",
                         "--memory-budget", "10kB")
    assert rc == 1
    assert err.count("\n") == 1 and err.startswith("pcshape: error: ")
    # the way out is the option the user gave, not the environment variable it overrides
    assert "10 kB" in err and "set by --memory-budget" in err
    assert not (tmp_path / "o.ply").exists()
    assert "PCSHAPE_MEMORY_BUDGET" not in os.environ or os.environ["PCSHAPE_MEMORY_BUDGET"] != "10kB"


# ------------------------------------------------------------------------------ info
def test_info_reports_points_bbox_spacing_components(capsys, tmp_path):
    pts = np.vstack([sphere_points(300, 1), sphere_points(200, 2, center=(5.0, 0, 0), radius=0.5)])
    pts = np.vstack([pts, [[np.nan, 0, 0], [np.inf, 1, 1]]])
    path = tmp_path / "two.npy"
    np.save(path, pts)
    rc, out, err = run_cli(capsys, "info", path)
    assert rc == 0
    assert "points: 500 (2 dropped of 502 in the file)" in out
    assert "connected components: 2 of the symmetrised 10-nearest-neighbour graph without edges " \
           "longer than" in out and "(the SPCL kernel's reach) (sizes 300, 200)" in out
    assert "dropped 2" in err and err.startswith("pcshape: warning:")
    rc, out, _ = run_cli(capsys, "info", path, "--json", "-q")
    s = json.loads(out)
    finite = pts[np.isfinite(pts).all(axis=1)]
    assert s["points"] == 500 and s["dropped"] == 2 and s["components"] == 2
    assert np.allclose(s["bbox_min"], finite.min(axis=0)) and np.allclose(s["bbox_max"], finite.max(axis=0))
    from scipy.spatial import cKDTree

    d, _ = cKDTree(finite).query(finite, k=2)
    assert s["spacing"] == pytest.approx(d[:, 1].mean())


def test_info_on_identical_points_is_a_report_not_a_crash(capsys, tmp_path):
    path = tmp_path / "same.npy"
    np.save(path, np.ones((10, 3)))
    rc, out, _ = run_cli(capsys, "info", path)
    assert rc == 0 and "undefined (all points identical)" in out and "9 exact duplicates" in out


# ------------------------------------------------------------------------------- hks
def test_hks_writes_one_property_per_t_coloured_by_the_first(hks_run, small_cloud):
    from pcshape import Eigensystem, hks

    rc, out, err, folder = hks_run
    assert rc == 0, err
    v = read_ply(folder / "h.ply")
    names = v.dtype.names
    assert {"x", "y", "z", "red", "green", "blue", "hks_t0.01", "hks_t0.1"} <= set(names)
    pts = np.load(small_cloud)
    assert np.allclose(np.c_[v["x"], v["y"], v["z"]], pts)
    eig = Eigensystem.load(folder / "eig.npz")
    assert eig.k == 30 and eig.n_points == len(pts)
    expect = np.asarray(hks(eig, np.array([0.01, 0.1])))
    assert np.allclose(v["hks_t0.01"], expect[:, 0], rtol=1e-5)
    assert np.allclose(v["hks_t0.1"], expect[:, 1], rtol=1e-5)
    rgb = np.c_[v["red"], v["green"], v["blue"]]
    assert np.array_equal(rgb, colorize(v["hks_t0.01"]))
    assert "wrote" in out and str(folder / "h.ply") in out
    # the note names the properties as written: it said "t = 1e+06" beside a hks_t1e06
    assert "(hks_t0.01, hks_t0.1)" in out


def test_hks_fast_uses_the_approximate_solver_and_agrees(capsys, tmp_path):
    from pcshape import Eigensystem

    path = tmp_path / "ellipsoid.npy"
    np.save(path, sphere_points(3000, seed=4) * [1.0, 0.6, 0.35])
    rc, out, err = run_cli(capsys, "hks", path, "-k", "20", "-t", "0.05", "--fast",
                           "--save-eig", tmp_path / "fast.npz", "-o", tmp_path / "fast.ply")
    assert rc == 0, err
    rc, out, err = run_cli(capsys, "hks", path, "-k", "20", "-t", "0.05",
                           "-o", tmp_path / "exact.ply")
    assert rc == 0, err
    assert Eigensystem.load(tmp_path / "fast.npz").params["info"]["solver"] == "fast-subspace"
    fast, exact = read_ply(tmp_path / "fast.ply"), read_ply(tmp_path / "exact.ply")
    assert np.corrcoef(fast["hks_t0.05"], exact["hks_t0.05"])[0, 1] > 0.99


def test_verbose_prints_stage_timings_off_a_terminal(hks_run):
    _, _, err, _ = hks_run
    for stage in ("read", "operator", "eigensystem", "hks", "write", "total"):
        assert f"pcshape: {stage}: " in err
    assert "\r" not in err  # no progress display when stderr is not a terminal


def test_quiet_prints_nothing(capsys, small_cloud, tmp_path):
    rc, out, err = run_cli(capsys, "hks", small_cloud, "-k", "10", "--times", "3", "-q",
                           "-o", tmp_path / "q.ply")
    assert rc == 0 and out == "" and err == ""
    v = read_ply(tmp_path / "q.ply")
    assert len([n for n in v.dtype.names if n.startswith("hks_t")]) == 3


def test_k_larger_than_cloud_is_clamped_with_a_warning(capsys, tmp_path):
    path = tmp_path / "tiny.npy"
    np.save(path, sphere_points(60, 5))
    rc, out, err = run_cli(capsys, "hks", path, "-k", "300", "-t", "0.1", "-o", tmp_path / "t.ply")
    assert rc == 0, err
    assert "pcshape: warning:" in err and "k=300" in err
    assert "Traceback" not in err


# -------------------------------------------------------------------------- progress
class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_only_on_a_terminal_and_never_with_quiet():
    import time

    tty = FakeTTY()
    stages = Stages(Namespace(verbose=0, quiet=False), stream=tty)
    with stages.stage("operator"):
        time.sleep(0.6)
    text = tty.getvalue()
    assert text.startswith("\roperator... 0.0 s") and text.endswith(" s\x1b[K\n")
    assert text.count("\r") >= 2  # the line was refreshed while the stage ran
    tty = FakeTTY()
    stages = Stages(Namespace(verbose=0, quiet=False), stream=tty)
    with stages.stage("eigensystem") as report:
        report(40, 100)
        time.sleep(0.3)
    assert "(40/100)" in tty.getvalue()
    quiet = FakeTTY()
    stages = Stages(Namespace(verbose=0, quiet=True), stream=quiet)
    with stages.stage("operator"):
        pass
    assert quiet.getvalue() == ""
    pipe = io.StringIO()
    stages = Stages(Namespace(verbose=0, quiet=False), stream=pipe)
    with stages.stage("operator"):
        pass
    assert pipe.getvalue() == "" and stages.progress(10).__class__.__name__ == "_Silent"


def test_failed_stage_is_marked_on_a_terminal():
    tty = FakeTTY()
    stages = Stages(Namespace(verbose=0, quiet=False), stream=tty)
    with pytest.raises(ValueError):
        with stages.stage("eigensystem"):
            raise ValueError
    assert tty.getvalue().endswith("(failed)\n")


def test_colorize_and_field_names():
    c = colorize(np.r_[np.linspace(0, 1, 101), np.nan, 1e9])
    assert c.dtype == np.uint8 and c.shape == (103, 3)
    assert tuple(c[0]) == (68, 1, 84) and tuple(c[-1]) == (253, 231, 37)  # viridis ends
    assert tuple(colorize(np.zeros(4))[0]) == (68, 1, 84)  # constant field: no division by zero
    assert field_name("hks", 0.1) == "hks_t0.1" and field_name("hks", 1.234e-5) == "hks_t1.23e-05"


@pytest.mark.parametrize("times", [(0.10001, 0.1), (0.1, 0.10001), (0.1, 0.1, 0.1)])
def test_hks_field_names_never_overwrite_a_column(times):
    from pcshape.cli.hks import hks_fields

    h = np.arange(2.0 * len(times)).reshape(2, len(times))
    fields = hks_fields(times, h)
    assert len(fields) == len(times)  # one column each: none lost to a name clash
    assert [v.tolist() for v in fields.values()] == [h[:, j].tolist() for j in range(len(times))]


# --------------------------------------------------------------------------- example
def test_example_writes_its_results_and_says_where(capsys, tmp_path):
    out_dir = tmp_path / "ex"
    rc, out, err = run_cli(capsys, "example", "-o", out_dir, "-n", "1200", "-k", "40")
    assert rc == 0, err
    assert str(out_dir.resolve()) in out
    v = read_ply(out_dir / "hks.ply")
    assert len(v) == 1200 and any(n.startswith("hks_t") for n in v.dtype.names)
    vals = np.loadtxt(out_dir / "eigenvalues.txt")
    assert len(vals) == 40 and np.all(np.diff(vals) >= -1e-9) and abs(vals[0]) < 1e-6 * vals[-1]
    labels = np.loadtxt(out_dir / "labels.txt", dtype=int)
    summary = json.loads((out_dir / "segments.json").read_text())
    assert len(labels) == 1200 and summary["n_segments"] == len(np.unique(labels[labels >= 0]))
    # the layout of pcshape segment's segments.json (it had its own: sizes / peaks / params)
    assert [s["size"] for s in summary["segments"]] == np.bincount(labels[labels >= 0]).tolist()
    assert {"method", "tau", "t", "k", "operator", "diagram", "types"} <= set(summary)
    seg_ply = read_ply(out_dir / "segmented.ply")
    # the properties of pcshape segment's PLY
    assert len(seg_ply) == 1200 and np.array_equal(seg_ply["segment"], labels)
    types = {s["id"]: s["type"] for s in summary["segments"]}
    assert np.array_equal(seg_ply["type"], [types[i] for i in labels])
    # the pictures' and the viewer's colours (a tab10 of its own, grey at 7, cycled every 10)
    from pcshape.plot import label_colors

    rgb = np.stack([seg_ply["red"], seg_ply["green"], seg_ply["blue"]], axis=1)
    np.testing.assert_array_equal(rgb, np.round(label_colors(labels)[0] * 255))
    for name, _ in [line.split(None, 1) for line in out.splitlines()[1:]]:
        assert (out_dir / name).exists(), name


def test_example_refuses_a_file_as_output_folder(capsys, tmp_path):
    f = tmp_path / "f"
    f.write_text("")
    rc, _, err = run_cli(capsys, "example", "-o", f)
    assert rc == 2 and err == f"pcshape: error: {f}: exists and is not a folder\n"


# ------------------------------------------------------------------- real processes
def test_console_script_and_module_entry_points(small_cloud):
    for cmd in ([sys.executable, "-m", "pcshape", "info", str(small_cloud)],):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        assert "points: 800" in r.stdout
    r = subprocess.run([sys.executable, "-m", "pcshape", "info", "/no/such.ply"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and r.stderr == "pcshape: error: /no/such.ply: no such file\n"


def test_installed_console_script(small_cloud, tmp_path):
    """The ``pcshape`` executable that ``pip install`` puts on PATH (not ``python -m``)."""
    import shutil

    exe = shutil.which("pcshape")
    if exe is None:
        pytest.skip("no pcshape console script on PATH (package not installed)")
    # run from an unrelated folder: the script must find the installed package itself
    r = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "unavailable" not in r.stderr
    import re

    for name in COMMANDS:  # each command on its own line of the command list
        assert re.search(rf"^\s+{name}\s", r.stdout, re.M), name
    r = subprocess.run([exe, "info", str(small_cloud)], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "points: 800" in r.stdout


def test_example_offers_every_built_in_shape():
    from pcshape import datasets
    from pcshape.cli.example import SHAPES

    assert sorted(SHAPES) == sorted(datasets.names())


def test_readme_opens_with_the_two_set_up_commands():
    text = (ROOT / "README.md").read_text()
    block = text.split("```bash\n", 1)[1].split("```", 1)[0]
    assert block.splitlines() == ['pip install . && pcshape example -o pcshape-example',
                                  'pip install ".[test]" && python -m pytest -q -n auto '
                                  '--dist loadfile']


def test_ci_runs_the_readmes_second_command():
    """The brief's promise: .ci/run installs the test extras and runs what the README's
    second command runs (the same pytest options; CI adds only -p no:cacheprovider)."""
    text = (ROOT / "README.md").read_text()
    second = text.split("```bash\n", 1)[1].split("```", 1)[0].splitlines()[1]
    install, run = second.split(" && ")
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert install == 'pip install ".[test]"'
    assert 'python3 -m pip install --quiet ".[test]"' in ci
    options = run.split("pytest", 1)[1].split()
    pytest_line = [line for line in ci if "-m pytest" in line and not line.startswith("#")]
    assert len(pytest_line) == 1
    assert pytest_line[0].split("pytest", 1)[1].split() == options[:1] + [
        "-p", "no:cacheprovider"] + options[1:]


def test_a_bar_inside_a_stage_takes_the_line():
    tty = FakeTTY()
    stages = Stages(Namespace(verbose=0, quiet=False), stream=tty)
    with stages.stage("indexing"):
        with stages.progress(total=3, desc="files") as bar:
            bar.update(3)
        paused = tty.getvalue()
    assert paused.startswith("\rindexing... 0.0 s") and "files" in paused
    assert tty.getvalue().endswith(" s\x1b[K\n")  # the stage's final time, on its own line


def test_common_flags_may_come_before_the_command(small_cloud, capsys):
    from pcshape.cli import _common_flags_after_command as move

    assert move(["-v", "info", "x"]) == ["info", "-v", "x"]
    assert move(["-q", "-vv", "segment", "x", "-o", "y"]) == ["segment", "-q", "-vv", "x", "-o", "y"]
    assert move(["info", "-v", "x"]) == ["info", "-v", "x"] and move(["--version"]) == ["--version"]
    assert main(["-v", "info", str(small_cloud)]) == 0
    out, err = capsys.readouterr()
    assert "points: 800" in out and "total:" in err


def test_info_box_has_the_digits_to_tell_min_from_max_far_from_the_origin(capsys, tmp_path):
    # 6 significant digits printed y of 4.2e6 ± 1 as "4.2e+06 .. 4.2e+06"
    import re

    pts = sphere_points(400, seed=5) + np.array([5e5, 4.2e6, 300.0])
    path = tmp_path / "far.npy"
    np.save(path, pts)
    rc, out, _ = run_cli(capsys, "info", path)
    assert rc == 0
    line = next(ln for ln in out.splitlines() if ln.startswith("bounding box:"))
    lo, hi = re.match(r"bounding box: \[(.*)\] \.\. \[(.*)\] \(size", line).groups()
    lo = [float(v) for v in lo.split(", ")]
    hi = [float(v) for v in hi.split(", ")]
    assert all(a < b for a, b in zip(lo, hi)), line
    # the extent can be read back from the printed corners to 4 digits
    assert np.allclose(np.subtract(hi, lo), pts.max(0) - pts.min(0), rtol=1e-3)
    # near the origin the box keeps its 6 digits
    np.save(path, sphere_points(400, seed=5))
    rc, out, _ = run_cli(capsys, "info", path)
    line = next(ln for ln in out.splitlines() if ln.startswith("bounding box:"))
    assert max(len(v.strip("-").replace(".", "").lstrip("0"))
               for v in re.findall(r"-?[\d.]+(?:e[-+]\d+)?", line.split("(size")[0])) <= 6


def test_no_help_imports_numba_or_matplotlib():
    """`pcshape edges --help` imported the curvature module (numba, scipy) to show two
    defaults: 1.3-1.6 s against 0.1-0.2 s for the other commands. Checked by what is
    imported, not by a clock."""
    code = ("import sys\nfrom pcshape.cli import COMMANDS, main\nheavy = {}\n"
            "for name in COMMANDS:\n"
            "    try:\n        main([name, '--help'])\n    except SystemExit:\n        pass\n"
            "    heavy[name] = sorted(m for m in ('numba', 'matplotlib', 'dask') if m in sys.modules)\n"
            "print(repr(heavy), file=sys.stderr)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    heavy = eval(run.stderr.strip().splitlines()[-1])
    assert set(heavy) == set(COMMANDS)
    assert all(not mods for mods in heavy.values()), heavy
