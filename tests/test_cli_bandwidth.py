"""``--bandwidth global|local|auto`` (the SPCL's kernel width) on every command that builds an
SPCL whose kernel counts: hks, segment, index (and query, which follows the index's record).

A small unevenly sampled sphere (from pcshape.datasets), a few eigenpairs: fast."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pcshape
from pcshape import datasets
from pcshape.cli import main
from pcshape.similarity import ShapeIndex
from pcshape.similarity.pipeline import (build_params, describe, descriptor_build,
                                         index_params)


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def uneven_sphere(n: int = 400, seed: int = 0) -> np.ndarray:
    """A unit sphere about 4:1 denser on its upper half (the case the local width serves)."""
    pts = datasets.sphere(n=2 * n, seed=seed).points
    keep = (pts[:, 2] > 0) | (np.arange(len(pts)) % 4 == 0)
    return pts[keep][:n]


@pytest.fixture(scope="module")
def cloud_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bw") / "uneven.npy"
    np.save(path, uneven_sphere())
    return path


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------------- hks
def test_hks_bandwidth_local_builds_the_local_spcl(capsys, cloud_file, tmp_path):
    eigs = {}
    for bw in ("global", "local"):
        out = tmp_path / f"{bw}.ply"
        rc, stdout, err = run_cli(capsys, "hks", cloud_file, "-k", "8", "-t", "0.01",
                                  "-o", out, "--save-eig", tmp_path / f"{bw}.npz",
                                  "--bandwidth", bw)
        assert rc == 0, err
        assert ("(local bandwidth)" in stdout) == (bw == "local")
        eigs[bw] = pcshape.Eigensystem.load(tmp_path / f"{bw}.npz")
    assert eigs["local"].params["operator"]["bandwidth"] == "local"
    assert eigs["global"].params["operator"]["bandwidth"] == "global"
    # the very operator pcshape.laplacian(..., bandwidth="local") builds on the unit-box cloud
    cloud = pcshape.read(cloud_file).normalized()
    want = pcshape.eigensystem(pcshape.laplacian(cloud, bandwidth="local"), 8).values
    np.testing.assert_allclose(eigs["local"].values, want, rtol=1e-6, atol=1e-9)
    assert not np.allclose(eigs["local"].values, eigs["global"].values, rtol=1e-3)


@pytest.mark.parametrize("method", ["pcdl", "robust"])
def test_hks_bandwidth_local_with_another_operator_is_a_usage_error(capsys, cloud_file,
                                                                    tmp_path, method):
    out = tmp_path / "h.ply"
    rc, stdout, err = run_cli(capsys, "hks", cloud_file, "-k", "8", "-o", out,
                              "--method", method, "--bandwidth", "local")
    assert rc == 2
    assert one_error_line(err) == (f"pcshape: error: --bandwidth local applies to --method "
                                   f"spcl only, not {method} (the SPCL's kernel width)")
    assert not out.exists()
    # the default is no option at all: the other operators still run with it
    rc, _, err = run_cli(capsys, "hks", cloud_file, "-k", "8", "-t", "0.01", "-o", out,
                         "--method", "pcdl", "--bandwidth", "global")
    assert rc == 0, err


def test_bandwidth_choices_are_checked_by_the_parser(capsys, cloud_file, tmp_path):
    for command in (["hks", cloud_file, "-o", tmp_path / "h.ply"],
                    ["segment", cloud_file, "-o", tmp_path / "seg"],
                    ["index", cloud_file, "-o", tmp_path / "db.npz"]):
        rc, _, err = run_cli(capsys, *command, "--bandwidth", "wide")
        assert rc == 2
        assert "invalid choice: 'wide'" in err


# ------------------------------------------------------------------------ segment
def test_segment_bandwidth_is_used_and_recorded(capsys, cloud_file, tmp_path):
    summaries = {}
    for bw in ("global", "local"):
        out = tmp_path / bw
        rc, _, err = run_cli(capsys, "segment", cloud_file, "-o", out, "-k", "12",
                             "--segments", "3", "--bandwidth", bw)
        assert rc == 0, err
        summaries[bw] = json.loads((out / "segments.json").read_text())
    assert summaries["global"]["bandwidth"] == "global"
    assert summaries["local"]["bandwidth"] == "local"
    # the same as pcshape.segment with the local operator, on the unit-box cloud
    cloud = pcshape.read(cloud_file).normalized()
    seg = pcshape.segment(cloud, n_segments=3, k=12,
                          op=pcshape.spcl(cloud, bandwidth="local"))
    assert seg.params["bandwidth"] == "local"
    labels = np.loadtxt(tmp_path / "local" / "labels.txt", dtype=np.int64)
    np.testing.assert_array_equal(labels, seg.labels)
    assert summaries["local"]["tau"] == pytest.approx(seg.params["tau"])


@pytest.mark.parametrize("argv, message", [
    (["--operator", "pcdl"],
     "--bandwidth local applies to --operator spcl only, not pcdl (the SPCL's kernel width)"),
    (["--method", "curvature"],
     "--bandwidth local cannot be used with --method curvature: it reads the operator's "
     "normals and neighbours only, which the kernel width does not change"),
])
def test_segment_bandwidth_local_where_it_would_be_lost_is_a_usage_error(capsys, cloud_file,
                                                                         tmp_path, argv,
                                                                         message):
    out = tmp_path / "seg"
    rc, _, err = run_cli(capsys, "segment", cloud_file, "-o", out, *argv,
                         "--bandwidth", "local")
    assert rc == 2
    assert one_error_line(err) == f"pcshape: error: {message}"
    assert not out.exists()


def test_segment_records_no_bandwidth_for_other_operators(capsys, cloud_file, tmp_path):
    rc, _, err = run_cli(capsys, "segment", cloud_file, "-o", tmp_path / "s", "-k", "12",
                         "--segments", "3", "--operator", "pcdl")
    assert rc == 0, err
    assert json.loads((tmp_path / "s" / "segments.json").read_text())["bandwidth"] is None


# ------------------------------------------------------------------- index, query
@pytest.fixture(scope="module")
def shapes(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("shapes")
    np.save(folder / "uneven0.npy", uneven_sphere(300, seed=0))
    np.save(folder / "uneven1.npy", uneven_sphere(300, seed=1))
    np.save(folder / "torus0.npy", datasets.torus(n=300, seed=0).points)
    return folder


@pytest.fixture(scope="module")
def local_db(shapes, tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("db") / "local.npz"
    assert main(["-q", "index", str(shapes), "-o", str(db), "--jobs", "0", "-k", "10",
                 "--bandwidth", "local"]) == 0
    return db


def test_index_records_the_local_bandwidth(local_db):
    index = ShapeIndex.load(local_db)
    assert index.build["bandwidth"] == "local"
    assert index.params["operator_params"] == {"bandwidth": "local"}
    assert len(index) == 3


def test_query_describes_with_the_index_bandwidth(capsys, local_db, shapes):
    rc, out, err = run_cli(capsys, "query", shapes / "uneven1.npy", "--db", local_db,
                           "--top", "1", "--json")
    assert rc == 0, err
    result = json.loads(out)["results"][0]
    # the shape finds its own entry at distance 0: described with the local kernel, as
    # the index was (a global description is refused, below)
    assert result["name"] == "uneven1.npy" and result["distance"] == pytest.approx(0, abs=1e-9)


def test_an_index_refuses_descriptors_of_the_other_bandwidth(local_db, shapes, tmp_path):
    local = ShapeIndex.load(local_db)
    global_build = {**local.build, "bandwidth": "global"}
    shape = shapes / "uneven1.npy"
    with pytest.raises(ValueError, match=r"operator_params=None \(index: \{'bandwidth': "
                                         r"'local'\}\).*build both operators alike"):
        local.query(describe(shape, global_build))
    # and the other way round: a default index refuses a local description
    default = ShapeIndex("feature_vector", index_params(global_build), build=global_build)
    default.add("uneven0", describe(shapes / "uneven0.npy", global_build))
    with pytest.raises(ValueError, match=r"operator_params=\{'bandwidth': 'local'\} "
                                         r"\(index: None\)"):
        default.query(describe(shape, local.build))
    # an index whose build says local cannot hold entries of the default operator
    with pytest.raises(ValueError, match="operator_params absent, the operator's defaults"):
        ShapeIndex("feature_vector", index_params(global_build), build=local.build)


def test_bandwidth_keys_the_checkpoints_of_spectral_builds_only():
    local, default = build_params(bandwidth="local"), build_params()
    assert descriptor_build(local) != descriptor_build(default)
    d2_local = build_params(descriptor="d2", bandwidth="local")
    assert descriptor_build(d2_local) == descriptor_build(build_params(descriptor="d2"))
    with pytest.raises(ValueError, match="bandwidth='local' applies to method 'spcl' only"):
        build_params(bandwidth="local", method="robust")
    with pytest.raises(ValueError, match="bandwidth must be 'global', 'local' or 'auto'"):
        build_params(bandwidth="wide")


def test_index_rerun_with_the_other_bandwidth_recomputes(capsys, shapes, tmp_path):
    db = tmp_path / "db.npz"
    argv = ["index", shapes, "-o", db, "--jobs", "0", "-k", "10"]
    assert run_cli(capsys, *argv, "--bandwidth", "local")[0] == 0
    rc, out, err = run_cli(capsys, *argv)
    assert rc == 0, err
    assert "3 computed, 0 from checkpoints" in out
    assert ShapeIndex.load(db).build["bandwidth"] == "global"
    assert "operator_params" not in ShapeIndex.load(db).params


@pytest.mark.parametrize("argv, message", [
    (["--method", "pcdl"],
     "--bandwidth local applies to --method spcl only, not pcdl (the SPCL's kernel width)"),
    (["--descriptor", "d2"],
     "--bandwidth local applies to the spectral descriptors; --descriptor d2 builds no "
     "operator"),
])
def test_index_bandwidth_local_where_it_would_be_lost_is_a_usage_error(capsys, shapes,
                                                                       tmp_path, argv,
                                                                       message):
    db = tmp_path / "db.npz"
    rc, _, err = run_cli(capsys, "index", shapes, "-o", db, "--jobs", "0", *argv,
                         "--bandwidth", "local")
    assert rc == 2
    assert one_error_line(err) == f"pcshape: error: {message}"
    assert not db.exists()


def test_auto_bandwidth_says_what_it_chose(capsys, cloud_file, tmp_path):
    """``--bandwidth auto`` on the uneven sphere: local (the density varies), said in the
    hks note and recorded by segment; on an even sphere: global, the default operator."""
    rc, stdout, err = run_cli(capsys, "hks", cloud_file, "-k", "8", "-t", "0.01",
                              "-o", tmp_path / "auto.ply", "--bandwidth", "auto")
    assert rc == 0, err
    assert "(auto bandwidth: local)" in stdout
    even = tmp_path / "even.npy"
    np.save(even, datasets.sphere(400, seed=3).points)
    for path, used in ((cloud_file, "local"), (even, "global")):
        out = tmp_path / f"seg_{used}"
        rc, _, err = run_cli(capsys, "segment", path, "-o", out, "-k", "12", "--bandwidth", "auto")
        assert rc == 0, err
        summary = json.loads((out / "segments.json").read_text())
        assert summary["bandwidth"] == "auto" and summary["bandwidth_used"] == used
