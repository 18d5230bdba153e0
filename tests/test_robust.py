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
