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
