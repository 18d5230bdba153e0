"""describe(): point clouds above the build's cloud_points are described from a voxel
subsample of about that many points (meshes keep their own mesh_samples). At full size a
209,280-point Kinect frame spent 398.8 s on its descriptor in `pcshape query`."""
from __future__ import annotations

import json
import warnings
import zipfile

import numpy as np
import pytest

import pcshape
from pcshape import datasets
from pcshape.cli import main
from pcshape.similarity import ShapeIndex, build_params, describe, descriptor_distance

K = 20


@pytest.fixture(scope="module")
def torus():
    return datasets.load("torus", 3000)


def test_a_cloud_above_the_cap_is_described_from_its_voxel_subsample(torus):
    cap = 1200
    sub = torus.subsample(cap, seed=0).cloud
    assert len(sub.points) < len(torus.points)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        capped = describe(torus, {"k": K, "cloud_points": cap})
        of_sub = describe(sub, {"k": K, "cloud_points": 0})
        full = describe(torus, {"k": K, "cloud_points": 0})
    assert descriptor_distance(capped, of_sub) == 0.0
    assert descriptor_distance(capped, full) > 0.0   # the cap did thin it
    # a cloud within the cap is described as it is
    assert descriptor_distance(describe(sub, {"k": K}), of_sub) == 0.0


def test_a_mesh_keeps_its_own_sample_count(tmp_path):
    pytest.importorskip("trimesh")
    import trimesh

    path = tmp_path / "ball.off"
    trimesh.creation.icosphere(subdivisions=3).export(path)
    build = {"k": K, "mesh_samples": 1500}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = describe(path, {**build, "cloud_points": 500})
        b = describe(path, {**build, "cloud_points": 0})
    assert descriptor_distance(a, b) == 0.0


@pytest.mark.parametrize("bad", [1, 3, -1, True, 2.5, "5000"])
def test_bad_cloud_points_are_refused(bad):
    with pytest.raises(ValueError, match="cloud_points"):
        build_params(cloud_points=bad)


def test_cloud_points_never_thin_a_cloud_below_2k(torus):
    """--cloud-points 50 with -k 100 was accepted, then every cloud was refused in turn
    ("the cloud has 50 points; ... need at least 100"): the subsample keeps at least about
    2 k points."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        low = describe(torus, {"k": K, "cloud_points": 10})
        at_2k = describe(torus.subsample(2 * K, seed=0).cloud, {"k": K, "cloud_points": 0})
    assert descriptor_distance(low, at_2k) == 0.0


def test_cli_cloud_points_option(tmp_path, torus, capsys):
    folder = tmp_path / "shapes"
    folder.mkdir()
    np.save(folder / "torus.npy", torus.points)
    db = tmp_path / "db.npz"
    assert main(["index", str(folder), "-o", str(db), "--cloud-points", "2"]) == 2
    assert "--cloud-points" in capsys.readouterr().err
    assert main(["index", str(folder), "-o", str(db), "-k", str(K), "--jobs", "0",
                 "--cloud-points", "1000", "-q"]) == 0
    assert ShapeIndex.load(db).build["cloud_points"] == 1000


def test_an_index_written_before_the_key_describes_queries_at_full_size(tmp_path, torus):
    """Its entries were described from every point: a query must be too, not thinned to
    today's default."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = describe(torus, {"k": K, "cloud_points": 0})
    index = ShapeIndex.from_descriptors([("torus", d, None)],
                                        build=build_params(k=K, cloud_points=0))
    path = tmp_path / "old.npz"
    index.save(path)
    # the file as an older pcshape wrote it: no cloud_points in its build
    with zipfile.ZipFile(path) as z:
        arrays = {name[:-4]: np.load(z.open(name), allow_pickle=False) for name in z.namelist()}
    build = json.loads(str(arrays["build"]))
    del build["cloud_points"]
    arrays["build"] = np.array(json.dumps(build, sort_keys=True))
    np.savez(path, **arrays)
    old = ShapeIndex.load(path)
    assert old.build["cloud_points"] == 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = old.query(torus.points, top=1)
    assert result.distances[0] == 0.0
