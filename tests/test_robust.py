"""The robust_laplacian adapter: same LaplaceOperator contract, bad input refused as InputError."""
from __future__ import annotations

import numpy as np
import pytest

import pcshape

pytest.importorskip("robust_laplacian")


def test_contract_symmetric_psd_rows_sum_to_zero():
    op = pcshape.laplacian(pcshape.datasets.sphere(1500).points, method="robust")
    L = op.stiffness
    assert op.method == "robust" and L.shape == (1500, 1500)
    assert abs(L - L.T).max() == 0
    assert np.abs(np.asarray(L.sum(axis=1))).max() < 1e-10 * abs(L).max()
    assert (op.mass > 0).all() and np.allclose(op.areas, 3 * op.mass)
    eig = pcshape.eigensystem(op, k=10)
    assert eig.values[0] > -1e-8 * eig.values[-1]
    # l = 1 of the unit sphere: three eigenvalues near 2
    np.testing.assert_allclose(eig.values[1:4], 2.0, rtol=0.1)


@pytest.mark.parametrize("points, message", [
    (np.c_[np.linspace(0, 1, 40), np.zeros(40), np.zeros(40)], "collinear"),
    (np.ones((12, 3)), "distinct point"),
    (np.r_[np.zeros((10, 3)), np.eye(3)[:2]], "distinct point"),
])
def test_degenerate_clouds_are_input_errors(points, message):
    with pytest.raises(pcshape.InputError, match=message):
        pcshape.laplacian(points, method="robust")


def test_smallest_surface_works():
    op = pcshape.laplacian(np.random.default_rng(0).normal(size=(4, 3)), method="robust")
    assert op.n_points == 4 and (op.mass > 0).all()


@pytest.mark.parametrize("value", ["1", None, [1e-5], 1j, True, np.inf, np.nan, -1.0])
def test_mollify_factor_is_checked_by_name(value):
    with pytest.raises(ValueError, match="mollify_factor"):
        pcshape.robust_laplacian(pcshape.datasets.sphere(200, seed=0), mollify_factor=value)


def test_overflowing_mollify_factor_is_refused():
    # 1e300 gave mass = inf and a NaN stiffness, refused only later by eigensystem
    with pytest.raises(ValueError, match="mollify_factor=1e\\+300 is too large"):
        pcshape.robust_laplacian(pcshape.datasets.sphere(200, seed=0), mollify_factor=1e300)


def test_whole_float_and_numpy_neighbour_counts_work():
    c = pcshape.datasets.sphere(200, seed=0)
    ref = pcshape.robust_laplacian(c)
    for kwargs in ({"n_neighbors": 30.0}, {"n_neighbors": np.int64(30),
                                           "mollify_factor": np.float64(1e-5)}):
        op = pcshape.robust_laplacian(c, **kwargs)  # 30.0 died inside robust_laplacian before
        assert (op.stiffness != ref.stiffness).nnz == 0 and op.params["n_neighbors"] == 30


def test_far_from_the_origin_gives_the_same_operator():
    """A georeferenced scan (x ~ 5e5 m, y ~ 4.2e6 m): robust_laplacian's own local Delaunay
    lost its precision there (masses 48 % off, eigenvalues up to 8.5 %); the adapter centres
    the points first, and keeps the caller's coordinates on the operator."""
    cloud = pcshape.datasets.fused_spheres(3000, seed=0)
    offset = np.array([6e4, 4.2e6, 300.0])
    near = pcshape.laplacian(cloud, method="robust")
    far = pcshape.laplacian(pcshape.PointCloud(cloud.points + offset), method="robust")
    np.testing.assert_array_equal(far.points, cloud.points + offset)
    scale = abs(near.stiffness).max()
    assert abs(far.stiffness - near.stiffness).max() <= 1e-6 * scale
    np.testing.assert_allclose(far.mass, near.mass, rtol=1e-7)
    values = [pcshape.eigensystem(op, k=20).values[1:] for op in (near, far)]
    np.testing.assert_allclose(values[1], values[0], rtol=1e-8)


def test_row_order_gives_the_same_operator():
    # robust_laplacian's own result depends on the row order (masses up to 4 % apart on
    # 2,000 fused-sphere points under a permutation); the adapter feeds it a fixed order
    pts = pcshape.datasets.fused_spheres(2000, seed=0).points
    perm = np.random.default_rng(5).permutation(len(pts))
    a = pcshape.laplacian(pts, method="robust")
    b = pcshape.laplacian(pts[perm], method="robust")
    np.testing.assert_allclose(b.mass, a.mass[perm], rtol=1e-12)
    diff = b.stiffness - a.stiffness[perm][:, perm]
    assert abs(diff).max() <= 1e-12 * abs(a.stiffness).max()
