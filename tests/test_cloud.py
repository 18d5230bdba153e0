"""PointCloud and check_points."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import pcshape
from pcshape import InputError, PcshapeWarning, PointCloud, check_points, datasets


def test_check_points_validates_at_the_door():
    pts, kept = check_points([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert pts.dtype == np.float64 and pts.flags.c_contiguous and kept.all()
    with pytest.raises(InputError, match=r"shape \(n, 3\), got \(4, 2\)"):
        check_points(np.zeros((4, 2)))
    with pytest.raises(InputError, match="numeric"):
        check_points([["a", "b", "c"]] * 4)
    with pytest.raises(InputError, match="3 valid point"):
        check_points(np.eye(3))
    bad = np.eye(3, 3)[[0, 1, 2, 0, 1, 2]].astype(float)
    bad[1, 0] = np.nan
    with pytest.raises(InputError, match="1 row"):
        check_points(bad)
    with pytest.warns(PcshapeWarning, match="dropped 1 of 6"):
        pts, kept = check_points(bad, drop_nonfinite=True)
    assert len(pts) == 5 and not kept[1] and kept.sum() == 5


def test_input_array_not_modified():
    arr = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan], [1, 1, 1]], float)
    copy = arr.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        check_points(arr, drop_nonfinite=True)
    np.testing.assert_array_equal(arr, copy)


def test_pointcloud_validates_and_converts():
    pts = np.random.default_rng(0).normal(size=(10, 3))
    c = PointCloud(pts.astype(np.float32), normals=pts.tolist(),
                   colors=np.full((10, 3), 0.5), fields={"a": list(range(10))})
    assert c.points.dtype == np.float64 and c.normals.dtype == np.float64
    assert c.colors.dtype == np.uint8 and (c.colors == 128).all()  # [0, 1] floats scaled
    assert isinstance(c.fields["a"], np.ndarray)
    with pytest.raises(InputError, match="normals must have shape"):
        PointCloud(pts, normals=np.zeros((10, 2)))
    with pytest.raises(InputError, match="colors must have shape"):
        PointCloud(pts, colors=np.zeros((9, 3)))
    with pytest.raises(InputError, match="field 'b' has 3 rows"):
        PointCloud(pts, fields={"b": np.zeros(3)})
    with pytest.raises(InputError, match="valid_mask"):
        PointCloud(pts, valid_mask=np.ones(12, bool))
    with pytest.raises(InputError, match="NaN"):
        PointCloud.from_points(np.full((5, 3), np.nan))


def test_spacing_on_a_grid_and_with_duplicates():
    grid = datasets.square_grid(20)
    assert grid.spacing() == pytest.approx(1 / 20)
    doubled = PointCloud(np.concatenate([grid.points, grid.points]))
    assert doubled.spacing() == pytest.approx(1 / 20)  # exact duplicates are skipped
    with pytest.raises(InputError, match="identical"):
        PointCloud(np.ones((5, 3))).spacing()


def test_normalized_keeps_aspect_ratio():
    pts = np.random.default_rng(1).random((100, 3)) * [4.0, 2.0, 1.0] + [10, -5, 3]
    n = PointCloud(pts).normalized()
    lo, hi = n.bounds()
    np.testing.assert_allclose(lo, 0, atol=1e-15)
    assert (hi - lo).max() == pytest.approx(1.0)
    extent = pts.max(axis=0) - pts.min(axis=0)
    np.testing.assert_allclose(hi - lo, extent / extent.max())
    with pytest.raises(InputError, match="zero size"):
        PointCloud(np.ones((4, 3))).normalized()
    huge = np.array([[-1.7e308, 0, 0], [1.7e308, 0, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(InputError, match="overflows float64"):  # was called "zero size"
        PointCloud(huge).normalized()


def test_with_noise_sigma_is_p_times_epsilon():
    c = datasets.fibonacci_sphere(4000)
    eps = c.spacing()
    noisy = c.with_noise(0.5, seed=3)
    delta = noisy.points - c.points
    assert delta.std() == pytest.approx(0.5 * eps, rel=0.03)
    np.testing.assert_array_equal(noisy.points, c.with_noise(0.5, seed=3).points)
    np.testing.assert_array_equal(c.with_noise(0.0).points, c.points)
    for bad in (-1, np.nan, np.inf):
        with pytest.raises(ValueError, match="noise level"):
            c.with_noise(bad)


def test_huge_and_tiny_scales_behave_alike():
    base = datasets.sphere(500, seed=0)
    for scale in (1e12, 1e-12):
        c = PointCloud(base.points * scale)
        assert c.spacing() / scale == pytest.approx(base.spacing(), rel=1e-9)
        np.testing.assert_allclose(c.normalized().points, base.normalized().points, atol=1e-9)


def test_subset_and_input_order():
    pts = np.arange(18, dtype=float).reshape(6, 3)
    mask = np.array([True, False, True, True, False, True])
    c = PointCloud(pts[mask], fields={"i": np.arange(4)}, valid_mask=mask)
    assert c.n_input == 6 and c.n_points == 4
    np.testing.assert_array_equal(c.to_input_order(np.array([7, 8, 9, 10])), [7, -1, 8, 9, -1, 10])
    out = c.to_input_order(np.ones((4, 2)), fill=np.nan)
    assert out.shape == (6, 2) and np.isnan(out[1]).all()
    with pytest.raises(ValueError):
        c.to_input_order(np.zeros(3))
    s = c.subset(np.array([0, 2]))
    np.testing.assert_array_equal(s.fields["i"], [0, 2])
    assert s.valid_mask is None and s.n_input == 2


def test_write_delegates_to_write_cloud(tmp_path):
    c = datasets.cube(200, seed=0)
    c.write(tmp_path / "c.ply", hks=np.arange(200.0))
    back = pcshape.read(tmp_path / "c.ply")
    np.testing.assert_array_equal(back.fields["face"], c.fields["face"])
    np.testing.assert_array_equal(back.fields["hks"], np.arange(200.0))


@pytest.mark.parametrize("bad, match", [
    (np.array([[1, 2, 3], [4, 5, "x"]], dtype=object), "numeric"),
    ("some/path.ply", "read it with pcshape.read"),
    (np.ones((10, 3)) * (1 + 1j), "real numbers, got a complex array"),
])
def test_point_cloud_refuses_what_is_not_real_coordinates(bad, match):
    # the first two were plain ValueErrors from NumPy; complex numbers lost their imaginary
    # part with only NumPy's ComplexWarning
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(pcshape.InputError, match=match):
            pcshape.PointCloud(bad)
        with pytest.raises(pcshape.InputError, match=match):
            pcshape.spcl(bad)


# ------------------------------------------------------------------- subsample
def _dressed_cloud(n=3000, seed=0):
    base = datasets.fused_spheres(n, seed=seed)
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    colors = rng.integers(0, 256, size=(n, 3)).astype(np.uint8)
    return PointCloud(base.points, normals=normals, colors=colors,
                      fields={"i": np.arange(n), "w": rng.random(n)}, source="c.ply")


@pytest.mark.parametrize("method", ["voxel", "farthest", "random"])
def test_subsample_keeps_fields_colours_normals_and_the_mapping(method):
    c = _dressed_cloud()
    sub = c.subsample(500, method=method)
    idx = sub.index
    assert idx.dtype == np.int64 and len(np.unique(idx)) == len(idx) == len(sub.cloud)
    np.testing.assert_array_equal(sub.cloud.points, c.points[idx])
    np.testing.assert_array_equal(sub.cloud.normals, c.normals[idx])
    np.testing.assert_array_equal(sub.cloud.colors, c.colors[idx])
    np.testing.assert_array_equal(sub.cloud.fields["i"], idx)
    np.testing.assert_array_equal(sub.cloud.fields["w"], c.fields["w"][idx])
    assert sub.cloud.source == "c.ply"
    assert (sub.voxel is not None) == (method == "voxel")
    if method != "voxel":
        assert len(idx) == 500
    if method != "farthest":
        assert (np.diff(idx) > 0).all()


def test_voxel_subsample_is_near_uniform_deterministic_and_keeps_real_samples():
    # a unit square sampled 10x more densely on its left half: a random subsample keeps the
    # imbalance, a voxel one evens it out
    rng = np.random.default_rng(1)
    dense = rng.random((20000, 2)) * [0.5, 1.0]
    sparse = rng.random((2000, 2)) * [0.5, 1.0] + [0.5, 0.0]
    pts = np.c_[np.r_[dense, sparse], np.zeros(22000)]
    c = PointCloud(pts)
    sub = c.subsample(800)
    left = int((sub.cloud.points[:, 0] < 0.5).sum())
    assert 0.8 < left / (len(sub.cloud) - left) < 1.25
    rnd = c.subsample(800, method="random")
    assert (rnd.cloud.points[:, 0] < 0.5).mean() > 0.85
    again = c.subsample(800)
    np.testing.assert_array_equal(sub.index, again.index)
    assert sub.voxel == again.voxel
    # one point per occupied cell, the one nearest the centroid of the cell's points
    cell = np.floor((pts - pts.min(axis=0)) / sub.voxel).astype(np.int64)
    keys, inverse = np.unique(cell, axis=0, return_inverse=True)
    inverse = np.ravel(inverse)
    assert len(sub.index) == len(keys)
    assert len(np.unique(inverse[sub.index])) == len(keys)
    for j in rng.choice(len(sub.index), 20, replace=False):
        members = np.nonzero(inverse == inverse[sub.index[j]])[0]
        d = np.linalg.norm(pts[members] - pts[members].mean(axis=0), axis=1)
        assert members[np.argmin(d)] == sub.index[j]
    # an explicit cell size gives the same grid
    np.testing.assert_array_equal(c.subsample(voxel=sub.voxel).index, sub.index)


@pytest.mark.parametrize("shape, n", [("sphere", 300), ("sphere", 2000), ("fused_spheres", 1000),
                                      ("ball", 700)])
def test_voxel_subsample_honours_n(shape, n):
    if shape == "ball":  # a volume: cells fall like size^-3, not ^-2
        rng = np.random.default_rng(2)
        pts = rng.normal(size=(20000, 3))
        pts = pts / np.linalg.norm(pts, axis=1, keepdims=True) * rng.random((20000, 1)) ** (1 / 3)
        c = PointCloud(pts)
    else:
        c = getattr(datasets, shape)(12000, seed=3)
    m = len(c.subsample(n).index)
    assert 0.97 * n <= m <= n, m   # never more: a run sized to a memory budget asks for n


@pytest.mark.parametrize("shape", ["mechanical_part", "torus"])
def test_voxel_subsample_keeps_the_same_points_in_any_row_order(shape):
    # by index, the two points of a cell (an exact tie about their midpoint) went to the
    # first row, and the centroids' sums followed the rows: 28 of 983 kept points changed
    c = datasets.load(shape, n=6000)
    perm = np.random.default_rng(1).permutation(len(c.points))
    sub = c.subsample(1000)
    moved = PointCloud(c.points[perm]).subsample(voxel=sub.voxel)
    np.testing.assert_array_equal(np.sort(perm[moved.index]), sub.index)


def test_subsample_small_requests_and_seeds():
    c = datasets.sphere(500, seed=0)
    whole = c.subsample(500)
    np.testing.assert_array_equal(whole.index, np.arange(500))
    assert whole.voxel is None and len(c.subsample(10**6, method="farthest").index) == 500
    a, b = c.subsample(50, method="random", seed=1), c.subsample(50, method="random", seed=1)
    np.testing.assert_array_equal(a.index, b.index)
    assert not np.array_equal(a.index, c.subsample(50, method="random", seed=2).index)
    # farthest-point samples cover the sphere: none is far from every sample
    f = c.subsample(50, method="farthest")
    from scipy.spatial import cKDTree

    gap = cKDTree(f.cloud.points).query(c.points)[0].max()
    assert gap < 2 * cKDTree(a.cloud.points).query(c.points)[0].max()


@pytest.mark.parametrize("kwargs, match", [
    ({}, "needs n"),
    ({"n": 0}, "n must be >= 1"),
    ({"n": 2.5}, "n must be an integer"),
    ({"n": True}, "n must be an integer"),
    ({"n": "100"}, "n must be an integer"),
    ({"n": 100, "voxel": 0.1}, "n or voxel, not both"),
    ({"voxel": 0.1, "method": "random"}, "method 'random' takes n"),
    ({"voxel": -1.0}, "voxel must be finite and > 0"),
    ({"voxel": float("nan")}, "voxel must be finite and > 0"),
    ({"voxel": 1e-300}, "voxel 1e-300 is too small for the cloud's extent"),
    ({"n": 10, "method": "grid"}, "one of voxel, farthest, random"),
    # the one seed rule (_args.seed), as every other seed of pcshape
    ({"n": 10, "method": "random", "seed": -1}, "seed must be a non-negative integer or None"),
    ({"n": 10, "method": "random", "seed": "x"}, "seed must be a non-negative integer or None"),
    ({"n": 10, "method": "random", "seed": True}, "seed must be a non-negative integer or None"),
])
def test_subsample_refuses_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        datasets.sphere(200, seed=0).subsample(**kwargs)


def test_cloud_arguments_get_one_clear_error():
    cloud = datasets.sphere(100, seed=0)
    with pytest.raises(ValueError, match="out of range for a cloud of 100"):
        cloud.subset([0, 1, 105])
    with pytest.raises(ValueError, match="one entry per point"):
        cloud.subset(np.ones(50, dtype=bool))
    with pytest.raises(ValueError, match="point indices"):
        cloud.subset([0.5, 1.5])
    assert len(cloud.subset([])) == 0 and len(cloud.subset(np.int64(3) == np.arange(100))) == 1
    assert np.array_equal(cloud.subset([-1]).points, cloud.points[-1:])
    with pytest.raises(TypeError, match="fields must be a mapping"):
        pcshape.PointCloud(cloud.points, fields=[1])
    with pytest.raises(ValueError, match="fill must be a number"):
        cloud.to_input_order(np.arange(100), fill="x")
    with pytest.raises(ValueError, match="min_points must be an integer"):
        pcshape.check_points(cloud.points, min_points="4")
    for p in ("0.5", True, float("nan"), -1.0):
        with pytest.raises(ValueError, match="noise level"):
            cloud.with_noise(p)
    # numpy scalars are numbers
    noisy = cloud.with_noise(np.float32(0.5), seed=1)
    assert np.allclose(noisy.points, cloud.with_noise(0.5, seed=1).points)
    assert noisy.normals is cloud.normals or np.array_equal(noisy.normals, cloud.normals)
