"""The asymmetric PCD Laplacian of Belkin, Sun and Wang 2009 (pcshape/operator/pcdl.py)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from pcshape import laplacian, pcdl, spcl


def random_sphere(n: int, seed: int = 0) -> np.ndarray:
    x = np.random.default_rng(seed).normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def pair():
    x = random_sphere(2000)
    return pcdl(x), spcl(x)


def asymmetry(W: sp.spmatrix) -> float:
    return spla.norm(W - W.T) / spla.norm(W)


def test_pcdl_is_not_symmetric_while_spcl_is(pair):
    p, s = pair
    a_p, a_s = asymmetry(p.stiffness), asymmetry(s.stiffness)
    print(f"||W - W^T|| / ||W||: pcdl {a_p:.3g}, spcl {a_s:.3g}")
    assert not p.symmetric and s.symmetric
    assert a_p > 1e-3
    assert a_s == 0.0


def test_pcdl_rows_sum_to_zero_and_weights_are_affinities(pair):
    p, _ = pair
    L = p.stiffness
    assert np.abs(np.asarray(L.sum(axis=1))).max() <= 1e-10 * L.diagonal().max()
    off = L - sp.diags(L.diagonal())
    assert off.max() <= 0.0 and np.all(L.diagonal() > 0)
    assert p.method == "pcdl" and p.params["method"] == "pcdl"


def test_pcdl_approximates_the_sphere_spectrum(pair):
    """The row-normalised PCDL M⁻¹L has the sphere's l = 1 triplet near 2.

    Measured on 2,000 random points (seeds 0-3): at most 2.7 / 3.2 / 3.7 / 2.4 % low, as the
    SPCL on the same points (1.945-1.974 for seed 0). Without the truncation correction the
    worst is 6.2-7.4 %; without triangulating past the kernel's cut-off (``TRI_MARGIN = 0``,
    the points at the rim then have half a star) 13-15 %.
    """
    p, _ = pair
    A = (sp.diags(1.0 / p.mass) @ p.stiffness).tocsc()
    vals = np.sort(spla.eigs(A, k=5, sigma=-0.5, which="LM", return_eigenvectors=False).real)
    assert abs(vals[0]) < 1e-6
    np.testing.assert_allclose(vals[1:4], 2.0, rtol=0.045)


def test_laplacian_entry_point_dispatches():
    x = random_sphere(500, 1)
    assert laplacian(x, method="pcdl").method == "pcdl"
    assert laplacian(x, method="spcl").method == "spcl"
