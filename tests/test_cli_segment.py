"""``pcshape segment``: outputs in input order, summary contents, argument errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from pcshape import datasets
from pcshape.cli import main

from _clihelp import run_cli, spheres_xyz_with_nan


@pytest.fixture(scope="module")
def xyz_with_nan(tmp_path_factory):
    # rows 5 and 301 of the file are invalid
    return spheres_xyz_with_nan(tmp_path_factory.mktemp("in"), 600, seed=4, rows=[5, 300])


def test_a_failed_write_leaves_the_previous_result_whole(xyz_with_nan, tmp_path, capsys,
                                                          monkeypatch):
    # labels.txt, segments.ply and segments.json describe one result: when the PLY cannot be
    # written (a full disk), the new labels must not sit beside the old summary
    path, _ = xyz_with_nan
    out = tmp_path / "seg"
    rc, _, err = run_cli(["segment", path, "--segments", "4", "-k", "15", "-q", "-o", out], capsys)
    assert rc == 0, err
    before = {name: (out / name).read_bytes()
              for name in ("labels.txt", "segments.ply", "segments.json")}
    import errno

    import pcshape

    def full_disk(self, target, **fields):
        raise OSError(errno.ENOSPC, "No space left on device", str(target))

    monkeypatch.setattr(pcshape.PointCloud, "write", full_disk)
    rc, _, err = run_cli(["segment", path, "--segments", "3", "-k", "15", "-q", "-o", out],
                         capsys)
    assert rc != 0 and "No space left" in err
    assert {name: (out / name).read_bytes() for name in before} == before
    assert sorted(p.name for p in out.iterdir()) == sorted(before)  # no temporaries left


def test_segment_writes_labels_in_input_order(xyz_with_nan, tmp_path, capsys):
    path, n_rows = xyz_with_nan
    out = tmp_path / "seg"
    rc, stdout, err = run_cli([ "segment", path, "--segments", "4", "--types", "2", "-k", "15",
                               "-q", "-o", out], capsys)
    assert rc == 0, err
    labels = np.loadtxt(out / "labels.txt", dtype=int)
    assert len(labels) == n_rows
    assert labels[5] == -1 and labels[301] == -1
    assert set(np.unique(labels[labels >= 0])) == {0, 1, 2, 3}
    summary = json.loads((out / "segments.json").read_text())
    assert summary["n_segments"] == 4 and summary["n_input_points"] == n_rows
    assert summary["n_points"] == n_rows - 2
    sizes = [s["size"] for s in summary["segments"]]
    assert sum(sizes) == n_rows - 2
    assert sorted(np.bincount(labels[labels >= 0]).tolist()) == sorted(sizes)
    for s in summary["segments"]:  # peaks are indices into the input file
        assert labels[s["peak"]] == s["id"]
    assert summary["types"]["n_types"] == 2 and len(summary["types"]["balance"]) == 4
    d = summary["diagram"]
    assert len(d["births"]) == len(d["deaths"]) >= 4 and d["deaths"][0] is None
    assert summary["tau"] is not None and summary["t"] > 0
    # segments.ply holds the valid points, in input order, coloured and labelled by segment
    import pcshape

    ply = pcshape.read(out / "segments.ply")
    valid = np.ones(n_rows, dtype=bool)
    valid[[5, 301]] = False
    assert len(ply.points) == n_rows - 2
    np.testing.assert_allclose(ply.points, np.loadtxt(path)[valid], rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(ply.fields["segment"], labels[valid])
    assert ply.colors is not None and ply.colors.shape == (n_rows - 2, 3)
    # one colour per segment, distinct between segments
    seg_colors = {int(i): np.unique(ply.colors[ply.fields["segment"] == i], axis=0)
                  for i in range(4)}
    assert all(len(c) == 1 for c in seg_colors.values())
    assert len({tuple(c[0]) for c in seg_colors.values()}) == 4
    # the colours of the pictures and the viewer (segment had a palette of its own)
    from pcshape.plot import label_colors

    np.testing.assert_array_equal(
        ply.colors, np.round(label_colors(ply.fields["segment"])[0] * 255).astype(np.uint8))
    # each point carries its segment's type
    seg_type = np.array([s["type"] for s in summary["segments"]])
    np.testing.assert_array_equal(ply.fields["type"], seg_type[labels[valid]])


def test_segment_fast_eigensystem(xyz_with_nan, tmp_path, capsys):
    path, n_rows = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "--segments", "4", "-k", "15", "--fast", "-q",
                          "-o", tmp_path / "fast"], capsys)
    assert rc == 0, err
    rc, _, err = run_cli(["segment", path, "--segments", "4", "-k", "15", "-q",
                          "-o", tmp_path / "exact"], capsys)
    assert rc == 0, err
    fast = np.loadtxt(tmp_path / "fast" / "labels.txt", dtype=int)
    exact = np.loadtxt(tmp_path / "exact" / "labels.txt", dtype=int)
    assert len(fast) == n_rows and fast[5] == -1
    # the four spheres' segments agree up to label names (Rand index over valid points)
    from pcshape.evaluate import rand_index_error

    keep = exact >= 0
    assert rand_index_error(fast[keep], exact[keep]) < 0.05


def test_segment_auto_and_tau(xyz_with_nan, tmp_path, capsys):
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "--auto", "-k", "15", "-q", "-o", tmp_path / "a"], capsys)
    assert rc == 0, err
    auto = json.loads((tmp_path / "a" / "segments.json").read_text())
    # with τ just below the auto τ, at least as many segments survive
    tau = auto["tau"] * 0.999
    rc, _, err = run_cli(["segment", path, "--tau", tau, "-k", "15", "-q", "-o", tmp_path / "b"], capsys)
    assert rc == 0, err
    b = json.loads((tmp_path / "b" / "segments.json").read_text())
    assert b["n_segments"] >= auto["n_segments"] >= 1


def test_segment_errors(xyz_with_nan, tmp_path, capsys):
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "--segments", "3", "--tau", "0.1", "-o", tmp_path / "x"],
                         capsys)  # argparse: mutually exclusive
    assert rc == 2 and "not allowed" in err
    missing = tmp_path / "missing.ply"
    rc, _, err = run_cli(["segment", missing, "-o", tmp_path / "y"], capsys)
    assert rc == 2 and err.count("\n") == 1 and "missing.ply" in err
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2\n3 4\n")
    rc, _, err = run_cli(["segment", bad, "-o", tmp_path / "z"], capsys)
    assert rc == 2 and err.startswith("pcshape: error:") and "Traceback" not in err
    afile = tmp_path / "afile"
    afile.write_text("")
    rc, _, err = run_cli(["segment", path, "-o", afile], capsys)
    assert rc == 2 and "folder" in err


def test_heatwalk_decimate(xyz_with_nan, tmp_path, capsys):
    path, n_rows = xyz_with_nan
    out = tmp_path / "hw"
    rc, _, err = run_cli(["segment", path, "--method", "heatwalk", "--decimate", "300", "-k", "40",
                          "-t", "0.01", "-o", out], capsys)
    assert rc == 0, err
    labels = np.loadtxt(out / "labels.txt", dtype=int)
    assert len(labels) == n_rows and labels[5] == -1 and labels[301] == -1
    assert (np.delete(labels, [5, 301]) >= 0).all()  # every valid point carried back a label
    summary = json.loads((out / "segments.json").read_text())
    assert summary["n_segments"] >= 2 and summary["decimate"] == 300 and summary["k"] == 40
    rc, _, err = run_cli(["segment", path, "--decimate", "300", "-o", tmp_path / "p"], capsys)
    assert rc == 2 and "--decimate applies to --method heatwalk only" in err


def test_heatwalk_on_too_many_points_is_refused_before_any_computing(tmp_path, capsys,
                                                                    monkeypatch):
    """It used to build the operator and solve the eigensystem first (100,000 points, k = 10:
    39 s) and then advise the Python keyword decimate=."""
    import pcshape.operator

    path = tmp_path / "big.npy"
    np.save(path, datasets.sphere(50_001, seed=0).points)
    monkeypatch.setattr(pcshape.operator, "laplacian", lambda *a, **k: pytest.fail("built"))
    rc, _, err = run_cli(["segment", path, "--method", "heatwalk", "-o", tmp_path / "o"], capsys)
    assert rc == 2 and "50001 points" in err and "--decimate 10000" in err, err
    assert "decimate=" not in err and "max_points" not in err


def test_help_has_example(capsys):
    try:
        main(["segment", "--help"])
    except SystemExit:
        pass
    assert "example:" in capsys.readouterr().out


def test_segment_notes_and_removes_small_fragments(tmp_path, capsys):
    # a sphere and, far from it, two small patches of a scan's stray returns: each its own
    # component, on which the HKS is flat (tied maxima), i.e. never-merged segments
    rng = np.random.default_rng(3)
    sphere = datasets.sphere(2000, seed=3).points
    ps = [np.c_[rng.uniform(0, 0.15, (12, 2)), np.zeros(12)] + c for c in ((4, 0, 0), (0, 4, 0))]
    path = tmp_path / "scan.xyz"
    np.savetxt(path, np.vstack([sphere, *ps]))
    rc, stdout, err = run_cli(["segment", path, "--auto", "-k", "30", "-o", tmp_path / "a"], capsys)
    assert rc == 0, err
    assert "note: 2 segment(s) of 24 points never merged" in stdout and "--remove-outliers" in stdout
    rc, stdout, err = run_cli(["segment", path, "--auto", "-k", "30", "--remove-outliers",
                               "-o", tmp_path / "b"], capsys)
    assert rc == 0, err
    # fewer segments than the automatic count found, and the run says why
    assert "--remove-outliers dropped 2 segment(s) of 24 points" in stdout
    labels = np.loadtxt(tmp_path / "b" / "labels.txt", dtype=int)
    assert (labels[2000:] == -1).all() and (labels[:2000] >= 0).all()
    assert json.loads((tmp_path / "b" / "segments.json").read_text())["unassigned_points"] == 24


def test_more_types_than_segments_is_clamped_with_a_warning(xyz_with_nan, tmp_path, capsys):
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "--segments", "4", "--types", "50", "-k", "15",
                          "-o", tmp_path / "s"], capsys)
    assert rc == 0, err
    assert f"pcshape: warning: {path}: 50 types asked of 4 segments; using 4" in err
    assert json.loads((tmp_path / "s" / "segments.json").read_text())["types"]["n_types"] == 4


def test_too_few_eigenpairs_is_a_bad_request(xyz_with_nan, tmp_path, capsys):
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "-k", "1", "-o", tmp_path / "s"], capsys)
    last = err.strip().splitlines()[-1]  # after the warning about the file's NaN rows
    assert rc == 2 and "Traceback" not in err
    assert last.startswith(f"pcshape: error: {path}: all 1 eigenvalue(s) of the eigensystem are zero")


@pytest.mark.parametrize("argv, message", [
    (["--method", "heatwalk", "--segments", "3"], "--segments applies to --method persistence"),
    (["--method", "heatwalk", "--tau", "0.1"], "--tau applies to --method persistence only"),
    (["--method", "curvature", "--tau", "0.1"], "--tau applies to --method persistence only"),
    (["--method", "curvature", "-k", "50"], "-k cannot be used with --method curvature"),
    (["--method", "curvature", "--fast"], "--fast cannot be used with --method curvature"),
    (["--method", "curvature", "--cache", "c"], "--cache cannot be used with --method curvature"),
    (["--method", "curvature", "--nu", "8"], "--nu applies to --method persistence only"),
    (["--method", "heatwalk", "--nu", "8"], "--nu applies to --method persistence only"),
    (["--method", "heatwalk", "--decimate", "50", "--fast"], "--fast cannot be used with "
                                                              "--decimate"),
    (["--method", "heatwalk", "--decimate", "50", "--cache", "c"], "--cache cannot be used "
                                                                    "with --decimate"),
])
def test_options_the_method_would_ignore_are_refused_up_front(xyz_with_nan, tmp_path, capsys,
                                                              argv, message):
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, *argv, "-o", tmp_path / "s"], capsys)
    assert rc == 2 and message in err and not (tmp_path / "s").exists()


@pytest.mark.parametrize("argv, k", [
    (["--segments", "3", "-k", "15"], None),
    (["--method", "heatwalk", "-k", "15"], None),
    (["--method", "heatwalk", "--decimate", "200", "-k", "15"], 15),
    (["--method", "curvature", "--segments", "3"], None),
])
def test_each_method_gets_only_the_arguments_it_uses(xyz_with_nan, tmp_path, capsys,
                                                     monkeypatch, argv, k):
    # the CLI passed k=args.k to every method: curvature ran only because the CLI's
    # DEFAULT_K equalled segment()'s, and with eig k is eig's own count (segment refuses others)
    import pcshape.cli.segment as cli_segment
    import pcshape.segmentation.pipeline as pipeline

    import functools

    given: list[dict] = []
    real = pipeline.segment

    @functools.wraps(real)  # segment() reads its own signature for its defaults
    def recording(*args, **kwargs):
        given.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "segment", recording)
    monkeypatch.setattr(cli_segment, "DEFAULT_K", 200)  # no longer segment()'s 300
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, *argv, "-q", "-o", tmp_path / "s"], capsys)
    assert rc == 0, err
    (kwargs,) = given
    assert kwargs.get("k") == k
    method = argv[1] if argv[0] == "--method" else "persistence"
    uses_eig = method == "persistence" or (method == "heatwalk" and "--decimate" not in argv)
    assert ("eig" in kwargs) == uses_eig and ("t" in kwargs) == (method != "curvature")


def test_curvature_runs_whatever_the_default_k(xyz_with_nan, tmp_path, capsys, monkeypatch):
    # DEFAULT_K = 200 made --method curvature fail with rc 1: "k (...) does not apply to
    # method='curvature'"
    import pcshape.cli.segment as cli_segment

    monkeypatch.setattr(cli_segment, "DEFAULT_K", 200)
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "--method", "curvature", "-q", "-o",
                          tmp_path / "c"], capsys)
    assert rc == 0, err
    assert json.loads((tmp_path / "c" / "segments.json").read_text())["k"] is None


@pytest.mark.parametrize("samples", ["2", "3"])
def test_decimate_below_four_samples_is_a_usage_error(xyz_with_nan, tmp_path, capsys, samples):
    # the samples get an operator of their own: 2 and 3 passed the parser, then failed in it
    path, _ = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "--method", "heatwalk", "--decimate", samples,
                          "-o", tmp_path / "s"], capsys)
    assert rc == 2 and "at least 4 samples" in err and not (tmp_path / "s").exists()


def test_heatwalk_summary_names_the_dissipator(xyz_with_nan, tmp_path, capsys):
    path, _ = xyz_with_nan
    rc, _, _ = run_cli(["segment", path, "--method", "heatwalk", "-k", "40", "-o",
                        tmp_path / "hw"], capsys)
    summary = json.loads((tmp_path / "hw" / "segments.json").read_text())
    assert rc == 0 and "dissipator" in summary
    d = summary["dissipator"]
    assert d is None or 0 <= d < summary["n_segments"]
    persistence = tmp_path / "p"
    run_cli(["segment", path, "-k", "40", "-o", persistence], capsys)
    assert "dissipator" not in json.loads((persistence / "segments.json").read_text())


def test_small_heat_walk_regions_are_pointed_out(tmp_path, capsys):
    # a walk on a featureless sphere leaves regions of 1-5 points; the note that points at
    # --remove-outliers was given for the persistence method only
    path = tmp_path / "sphere.xyz"
    np.savetxt(path, datasets.sphere(1500, seed=0).points)
    rc, out, err = run_cli(["segment", path, "--method", "heatwalk", "-k", "40", "-o",
                            tmp_path / "hw"], capsys)
    assert rc == 0 and "hold under 1% of the points" in out and "never merged" not in out
    n_all = json.loads((tmp_path / "hw" / "segments.json").read_text())["n_segments"]
    rc, _, err = run_cli(["segment", path, "--method", "heatwalk", "-k", "40",
                          "--remove-outliers", "-o", tmp_path / "clean"], capsys)
    labels = np.loadtxt(tmp_path / "clean" / "labels.txt", dtype=int)
    assert rc == 0 and (labels == -1).any() and labels.max() + 1 < n_all


def test_heat_walk_shows_its_progress_on_a_terminal(tmp_path, capsys, monkeypatch):
    import pcshape.cli._common as common

    monkeypatch.setattr(common, "_isatty", lambda stream: True)
    path = tmp_path / "sphere.xyz"
    np.savetxt(path, datasets.sphere(600, seed=0).points)
    rc, _, err = run_cli(["segment", path, "--method", "heatwalk", "-k", "30", "-o",
                          tmp_path / "hw"], capsys)
    assert rc == 0 and "segmentation... " in err and "/600)" in err


# ------------------------------------------------------------------ --subsample
def test_subsample_labels_every_input_row(xyz_with_nan, tmp_path, capsys):
    # the segmentation runs on a voxel subsample; labels.txt still has one row per input
    # row, -1 exactly on the NaN rows, and every point the label of a nearby subsample point
    import pcshape
    from scipy.spatial import cKDTree

    path, n_rows = xyz_with_nan
    out = tmp_path / "sub"
    rc, stdout, err = run_cli(["segment", path, "--segments", "4", "--types", "2", "-k", "15",
                               "--subsample", "250", "-o", out], capsys)
    assert rc == 0, err
    assert "segmented on a" in stdout
    labels = np.loadtxt(out / "labels.txt", dtype=int)
    assert len(labels) == n_rows
    np.testing.assert_array_equal(np.nonzero(labels < 0)[0], [5, 301])
    summary = json.loads((out / "segments.json").read_text())
    with pytest.warns(pcshape.PcshapeWarning, match="dropped 2 of"):
        cloud = pcshape.read(path)
    sub = cloud.subsample(250)
    rows = np.nonzero(cloud.valid_mask)[0]
    sub_rows = rows[sub.index]
    info = summary["subsample"]
    assert info["n_points"] == len(sub.index) and info["voxel"] == pytest.approx(sub.voxel)
    assert summary["n_points"] == n_rows - 2 and summary["n_input_points"] == n_rows
    sizes = np.bincount(labels[rows], minlength=4)
    sub_sizes = np.bincount(labels[sub_rows], minlength=4)
    for s in summary["segments"]:
        assert s["size"] == sizes[s["id"]] and s["subsample_size"] == sub_sizes[s["id"]]
        assert s["peak"] in set(sub_rows.tolist()) and labels[s["peak"]] == s["id"]
    assert sum(s["size"] for s in summary["segments"]) == n_rows - 2
    assert set(summary["diagram"]["peaks"]) <= set(sub_rows.tolist())
    # the subsample's own segmentation: the same as segmenting the subsample directly
    work = sub.cloud.normalized()
    op = pcshape.spcl(work)
    seg = pcshape.segment(work, op=op, eig=pcshape.eigensystem(op, k=15), n_segments=4)
    from pcshape.evaluate import rand_index_error

    assert rand_index_error(labels[sub_rows], seg.labels) < 1e-9
    # other points: the label of their nearest subsample point, but for a few at borders
    nearest = cKDTree(sub.cloud.points).query(cloud.points)[1]
    assert (labels[rows] == labels[sub_rows][nearest]).mean() > 0.97
    ply = pcshape.read(out / "segments.ply")
    assert len(ply.points) == n_rows - 2
    seg_type = np.array([s["type"] for s in summary["segments"]])
    np.testing.assert_array_equal(ply.fields["type"], seg_type[labels[rows]])


def test_subsample_refusals_and_notes(xyz_with_nan, tmp_path, capsys):
    path, n_rows = xyz_with_nan
    rc, _, err = run_cli(["segment", path, "--method", "heatwalk", "--decimate", "100",
                          "--subsample", "300", "-o", tmp_path / "x"], capsys)
    assert rc == 2 and "--subsample and --decimate cannot be used together" in err
    assert not (tmp_path / "x").exists()
    rc, _, err = run_cli(["segment", path, "--subsample", "3", "-o", tmp_path / "x"], capsys)
    assert rc == 2 and "at least 4 points" in err
    # N at least the cloud's size: a note, and the run of all points
    out = tmp_path / "all"
    rc, stdout, err = run_cli(["segment", path, "--segments", "4", "-k", "15",
                               "--subsample", "5000", "-o", out], capsys)
    assert rc == 0, err
    assert "--subsample 5000 is not fewer than the 600 points: running on all of them" in stdout
    summary = json.loads((out / "segments.json").read_text())
    assert "subsample" not in summary and summary["n_points"] == n_rows - 2


def test_memory_refusal_names_a_subsample_that_fits(xyz_with_nan, tmp_path, capsys,
                                                     monkeypatch):
    import pcshape.memory
    from pcshape.memory import eigensystem_run_bytes, full_cloud_bytes

    # the process base (260 MB) would let any 600-point run through: this checks the
    # arithmetic of the suggestion; tests/test_reliability.py checks the constants
    monkeypatch.setattr(pcshape.memory, "RUN_BASE_BYTES", 0.0)

    path, _ = xyz_with_nan
    # the stages on every point come first (spreading the labels), then half the full solve
    budget = full_cloud_bytes(600, "segment") + 0.5 * eigensystem_run_bytes(600, 15)
    rc, _, err = run_cli(["segment", path, "--segments", "4", "-k", "15", "-o", tmp_path / "x",
                          "--memory-budget", str(int(budget))], capsys)
    assert rc == 1 and "the eigensystem of 15 eigenpairs on 600 points" in err
    import re

    n_fit = int(re.search(r"--subsample (\d+) \(fits", err).group(1))
    assert 250 <= n_fit <= 300   # the most that fits, rounded down to 2 digits
    rc, _, err = run_cli(["segment", path, "--segments", "4", "-k", "15", "-o", tmp_path / "x",
                          "--memory-budget", str(int(budget)), "--subsample", n_fit], capsys)
    assert rc == 0, err


def test_tau_is_documented_in_unit_box_units_and_the_api_reproduces_the_cli(xyz_with_nan,
                                                                             tmp_path, capsys):
    # the command normalises the cloud before segmenting: --tau, t and peak_value are
    # unit-box values, and pcshape.segment(read(f).normalized(), ...) gives labels.txt
    import pcshape

    try:
        main(["segment", "--help"])
    except SystemExit:
        pass
    text = " ".join(capsys.readouterr().out.split())
    assert "unit box" in text and "pcshape.segment(pcshape.read(FILE).normalized()" in text
    path, _ = xyz_with_nan
    out = tmp_path / "seg"
    rc, _, err = run_cli(["segment", path, "--tau", "0.05", "-k", "20", "-q", "-o", out], capsys)
    assert rc == 0, err
    with pytest.warns(pcshape.PcshapeWarning, match="dropped 2"):
        cloud = pcshape.read(path)
    seg = pcshape.segment(cloud.normalized(), tau=0.05, k=20)
    labels = np.loadtxt(out / "labels.txt", dtype=np.int64)
    assert np.array_equal(labels, cloud.to_input_order(seg.labels))
    summary = json.loads((out / "segments.json").read_text())
    assert summary["tau"] == pytest.approx(0.05)
    assert summary["segments"][0]["peak_value"] == pytest.approx(
        float(seg.peak_value.max()), rel=1e-9)


def test_remove_outliers_writes_the_dissipator_s_new_id(tmp_path, capsys):
    """torus(2000), -k 60: segments.json said "n_segments": 11, "dissipator": 16 after
    --remove-outliers (the ids ran 0..10; the dissipator's points were segment 10)."""
    path = tmp_path / "torus.xyz"
    np.savetxt(path, datasets.torus(1200, seed=3).points)
    base = ["segment", path, "--method", "heatwalk", "-k", "30", "--types", "auto", "-q"]
    rc, _, err = run_cli(base + ["-o", tmp_path / "all"], capsys)
    assert rc == 0, err
    rc, _, err = run_cli(base + ["--remove-outliers", "-o", tmp_path / "clean"], capsys)
    assert rc == 0, err
    before = json.loads((tmp_path / "all" / "segments.json").read_text())
    after = json.loads((tmp_path / "clean" / "segments.json").read_text())
    old_labels = np.loadtxt(tmp_path / "all" / "labels.txt", dtype=int)
    labels = np.loadtxt(tmp_path / "clean" / "labels.txt", dtype=int)
    assert before["dissipator"] is not None and after["n_segments"] < before["n_segments"]
    d = after["dissipator"]
    assert d == after["n_segments"] - 1 and "dissipator_removed" not in after
    assert (labels[old_labels == before["dissipator"]] == d).all()
    assert [s["id"] for s in after["segments"]] == list(range(after["n_segments"]))
    assert len(after["types"]["balance"]) == after["n_segments"]
