"""Sharp edges (pcshape.sharp_edges) and the ``pcshape edges`` command."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import pcshape
from pcshape import datasets
from pcshape.segmentation.curvature import sharp_edges

from _meshgt import DATA, distance_to_sharp_edges


def _cube_edge_distance(points: np.ndarray) -> np.ndarray:
    # on the cube's surface, the distance to the nearest edge is 1/2 minus the middle |coord|
    return 0.5 - np.sort(np.abs(points), axis=1)[:, 1]


def test_cube_edges_are_a_thin_band():
    cloud = datasets.cube(n=6000).with_noise(0.1)
    op = pcshape.laplacian(cloud.points, method="spcl")
    flagged = sharp_edges(op)
    eps = cKDTree(cloud.points).query(cloud.points, k=2)[0][:, 1].mean()
    d = _cube_edge_distance(cloud.points)
    assert (d[flagged] <= 3 * eps).mean() >= 0.95
    assert flagged[d <= eps].mean() >= 0.8
    assert not flagged[d > 4 * eps].any()


def test_smooth_shapes_have_no_sharp_edges():
    cloud = datasets.sphere(n=3000)
    assert not sharp_edges(pcshape.laplacian(cloud.points, method="robust")).any()


@pytest.mark.parametrize("far", [100.0, 1e4])
def test_a_far_stray_point_changes_nothing(far):
    # one point far off a sphere made 25 (refined normals: the stray's long flat neighbourhood
    # tilted a patch's normals) to 123 (spacing: its huge gap in the mean) sharp-edge points,
    # and cut fused spheres into 10 curvature segments instead of 16
    from pcshape.segmentation.curvature import curvature_segmentation

    def with_stray_point(points):
        # the operator says the stray is isolated; nothing downstream should notice it
        with pytest.warns(pcshape.PcshapeWarning, match="no neighbour within the kernel"):
            return pcshape.laplacian(
                pcshape.PointCloud(np.vstack([points, [[far, 0.0, 0.0]]])).normalized())

    sphere = datasets.sphere(1500, seed=0).points
    assert not sharp_edges(with_stray_point(sphere)).any()
    spheres = datasets.fused_spheres(4000, seed=0).points
    alone = curvature_segmentation(pcshape.laplacian(pcshape.PointCloud(spheres).normalized()))
    with_stray = curvature_segmentation(with_stray_point(spheres))
    assert with_stray.n_segments == alone.n_segments
    assert np.array_equal(with_stray.labels[:-1], alone.labels)


def test_refined_normals_keep_a_smooth_surface_s_own_normals():
    """Taking a shifted neighbourhood's normal wherever it was more planar at all tilted the
    normals of a smooth coarse surface by the curvature (800-point sphere: median 9.2° off,
    against 1.8° for the PCA normals; PSB human 1: 16.2° against 3.4°). It is now taken
    only at a crease (8 times more planar); the segmentation keeps ratio 1."""
    from pcshape.segmentation.curvature import refined_normals

    cloud = datasets.sphere(800, seed=0)
    op = pcshape.spcl(cloud)
    radial = cloud.points / np.linalg.norm(cloud.points, axis=1, keepdims=True)

    def median_error(normals):
        return np.median(np.degrees(np.arccos(np.clip(np.abs((normals * radial).sum(1)), 0, 1))))

    assert median_error(refined_normals(op)) < 2.5
    assert median_error(refined_normals(op, ratio=1.0)) > 6.0
    assert not sharp_edges(op).any()
    def replaced(op):  # share of points given a neighbour's normal (> 1° from their own)
        own = refined_normals(op, ratio=np.inf)
        cos = np.abs((refined_normals(op) * own).sum(1))
        return (np.degrees(np.arccos(np.clip(cos, 0, 1))) > 1.0).mean()

    # none on the sphere; at a crease they still jump: a quarter of the cube's points (those
    # near its edges; 24.7 % measured, 27.3 % at ratio 1)
    assert replaced(op) == 0.0
    cube = pcshape.spcl(datasets.cube(3000, seed=0))
    assert 0.15 < replaced(cube) < 0.35
    with pytest.raises(ValueError, match="ratio >= 1"):
        sharp_edges(op, refine=0.5)
    # the segmentation's steps keep ratio 1 (at 8: fandisk Rand index 0.902 against 0.928)
    from pcshape.segmentation.curvature import curvature, curvature_segmentation

    np.testing.assert_array_equal(curvature(cube), curvature(cube, refine=1.0))
    assert not np.array_equal(curvature(cube), curvature(cube, refine=8.0))
    np.testing.assert_array_equal(curvature_segmentation(cube).labels,
                                  curvature_segmentation(cube, refine=1.0).labels)


def test_orientation_of_normals_does_not_matter():
    cloud = datasets.cube(n=3000)
    op = pcshape.laplacian(cloud.points, method="robust")
    flip = np.where(np.arange(len(op.normals))[:, None] % 2 == 0, -op.normals, op.normals)
    from dataclasses import replace
    a = sharp_edges(op, refine=False)
    b = sharp_edges(replace(op, normals=flip), refine=False)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("kwargs", [{"angle": 0}, {"angle": 95}, {"radius": 0},
                                    {"rule": "nearest"}, {"radius": "2"}, {"angle": None},
                                    {"angle": "30"}, {"radius": float("inf")},
                                    {"radius": None}, {"refine": "no"}, {"refine": 0.5}])
def test_bad_arguments(kwargs):
    # radius="2" died with "ufunc 'isfinite' not supported", angle=None with "'<' not
    # supported": neither named the argument
    op = pcshape.laplacian(datasets.sphere(n=500).points, method="robust")
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        sharp_edges(op, **kwargs)


def test_numpy_scalars_are_numbers():
    op = pcshape.laplacian(datasets.cube(n=1500).points, method="spcl")
    want = sharp_edges(op)
    assert want.any()
    assert np.array_equal(sharp_edges(op, np.float32(30), radius=np.int64(2),
                                      refine=np.float64(8)), want)


@pytest.mark.slow
def test_fandisk_precision_and_recall():
    path = DATA / "models" / "fandisk.off"
    if not path.exists():
        pytest.skip(f"{path} not available")
    mesh = pcshape.read_mesh(path)
    pts = pcshape.sample_mesh(mesh, 20000, method="area", seed=0).cloud.points
    # ε: mean distance to the nearest other sample; step of the edge sampling ε/8
    eps = cKDTree(pts).query(pts, k=2)[0][:, 1].mean()
    dist = distance_to_sharp_edges(mesh.vertices, mesh.faces, pts, 30.0, step=eps / 8)
    flagged = sharp_edges(pcshape.laplacian(pts, method="spcl"), angle=30.0)
    # the check, one tolerance for both: flagged points within 2ε of a sharp edge,
    # and points within 2ε of one that are flagged (measured 0.901 / 0.887; 0.894 / 0.886
    # with the refinement at ratio 1; the pair rule, the default before, 0.837 / 0.761)
    precision = (dist[flagged] <= 2 * eps).mean()
    recall = flagged[dist <= 2 * eps].mean()
    print(f"fandisk sharp edges: precision {precision:.3f}, recall {recall:.3f}")
    assert precision >= 0.8 and recall >= 0.8


def test_edges_command_writes_a_ply(tmp_path):
    from pcshape.cli import main

    src = tmp_path / "cube.ply"
    datasets.cube(n=3000).write(src)
    out = tmp_path / "sub" / "edges.ply"
    assert main(["edges", str(src), "--angle", "40", "-o", str(out), "-q"]) == 0
    back = pcshape.read(out)
    assert len(back) == 3000
    sharp = back.fields["sharp"].astype(bool)
    assert 0 < sharp.sum() < 3000
    assert (back.colors[sharp] == [220, 40, 40]).all()
    d = _cube_edge_distance(back.points)
    assert d[sharp].mean() < d[~sharp].mean() / 4
    # --rule / --no-refine reach sharp_edges (the docs' advice for noisy scans had no option)
    other = tmp_path / "pairs.ply"
    assert main(["edges", str(src), "--angle", "40", "--rule", "pairs", "--no-refine",
                 "-o", str(other), "-q"]) == 0
    op = pcshape.laplacian(pcshape.read(src).normalized())
    np.testing.assert_array_equal(pcshape.read(other).fields["sharp"].astype(bool),
                                  sharp_edges(op, 40.0, rule="pairs", refine=False))


def test_edges_pcdl_flags_the_spcl_s_points_without_building_the_pcdl(tmp_path, monkeypatch):
    """--method pcdl built the PCD Laplacian (13x the SPCL's time on a 6000-point cube) to read
    normals, neighbours and ε it takes from the SPCL's local geometry unchanged."""
    import pcshape.operator
    from pcshape.cli import main

    src = tmp_path / "cube.ply"
    datasets.cube(n=1200).write(src)
    built = []
    real = pcshape.operator.laplacian
    monkeypatch.setattr(pcshape.operator, "laplacian",
                        lambda cloud, method="spcl", **kw: built.append(method) or real(
                            cloud, method=method, **kw))
    for method in ("spcl", "pcdl"):
        assert main(["edges", str(src), "--method", method, "-o",
                     str(tmp_path / f"{method}.ply"), "-q"]) == 0
    assert built == ["spcl", "spcl"]
    small = pcshape.read(src).normalized()
    np.testing.assert_array_equal(sharp_edges(real(small), 30.0),
                                  sharp_edges(pcshape.pcdl(small), 30.0))
    np.testing.assert_array_equal(pcshape.read(tmp_path / "pcdl.ply").fields["sharp"],
                                  pcshape.read(tmp_path / "spcl.ply").fields["sharp"])


def test_edges_command_bad_input(tmp_path, capsys):
    from pcshape.cli import main

    assert main(["edges", str(tmp_path / "none.ply"), "-o", str(tmp_path / "o.ply")]) == 2
    assert "no such file" in capsys.readouterr().err
    src = tmp_path / "c.ply"
    datasets.cube(n=500).write(src)
    assert main(["edges", str(src), "--angle", "120", "-o", str(tmp_path / "o.ply")]) == 2
    assert main(["edges", str(src), "-o", str(tmp_path / "o.txt")]) == 2


def test_edges_command_notes_a_cloud_that_is_mostly_flagged(tmp_path, capsys):
    from pcshape.cli import main

    rng = np.random.default_rng(0)
    noisy = datasets.sphere(n=1500).points + rng.normal(scale=0.1, size=(1500, 3))
    src = tmp_path / "noisy.ply"
    pcshape.PointCloud(noisy).write(src)
    assert main(["edges", str(src), "-o", str(tmp_path / "e.ply")]) == 0
    out = capsys.readouterr().out
    sharp = pcshape.read(tmp_path / "e.ply").fields["sharp"].astype(bool)
    assert sharp.mean() > 0.3 and "of the points are flagged" in out
    pcshape.PointCloud(datasets.cube(n=3000).points).write(tmp_path / "cube.ply")
    assert main(["edges", str(tmp_path / "cube.ply"), "-o", str(tmp_path / "c.ply")]) == 0
    assert "of the points are flagged" not in capsys.readouterr().out
