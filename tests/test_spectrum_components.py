"""Eigensystems of operators whose graph has several connected components.

The zero eigenvalue of c components is exactly c-fold, and identical components share every
eigenvalue; a Krylov space holds one vector per exactly repeated eigenvalue, so a solve of
the whole operator found the copies only through round-off (ten 600-point scan lines, k = 12:
3 of the 10 zeros). The operators here are disconnected by construction (block-diagonal
copies of one component, or copies far apart), whatever the operator's kernel does.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import pcshape
from pcshape.errors import PcshapeWarning
from pcshape.spectrum import eigensystem


def _lines(per: int, lines: int = 2, ratio: float = 10.0) -> np.ndarray:
    """``lines`` parallel scan lines of ``per`` points on [0, 1], ``ratio`` spacings apart."""
    across = np.linspace(0.0, 1.0, lines) * ratio / (per - 1) * (lines - 1)
    return np.c_[np.tile(np.linspace(0.0, 1.0, per), lines), np.repeat(across, per),
                 np.zeros(lines * per)]


@pytest.fixture(scope="module")
def patch() -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """One 700-point two-line patch (above the dense solver's 600 points): L, mass and its
    whole spectrum by LAPACK."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        op = pcshape.spcl(_lines(350))
    L, mass = sp.csr_matrix(op.stiffness), np.asarray(op.mass)
    from scipy.sparse.csgraph import connected_components

    assert connected_components(L, directed=False)[0] == 1
    return L, mass, sla.eigh(L.toarray(), np.diag(mass), eigvals_only=True)


def _check(eig: pcshape.Eigensystem, L: sp.spmatrix, mass: np.ndarray, truth: np.ndarray) -> None:
    k = len(eig.values)
    scale = float(np.max(np.abs(truth[:k])))
    np.testing.assert_allclose(eig.values, truth[:k], rtol=0, atol=1e-8 * scale)
    V = eig.vectors
    np.testing.assert_allclose(V.T @ (mass[:, None] * V), np.eye(k), atol=1e-10)
    residual = L @ V - (mass[:, None] * V) * eig.values
    assert np.abs(residual).max() <= 1e-6 * scale * np.abs(mass[:, None] * V).max()


@pytest.mark.parametrize("options", [{}, {"solver": "krylov"}, {"converge": 12}])
def test_every_zero_of_identical_components(patch, options):
    """Six copies of the patch: six zeros, then its λ_1 six times (before: ARPACK and the
    block Krylov method gave 2 zeros at k = 12 on ten copies of a 600-point patch)."""
    L1, m1, spectrum = patch
    L, mass = sp.block_diag([L1] * 6, format="csr"), np.tile(m1, 6)
    with pytest.warns(PcshapeWarning, match="6 connected components"):
        eig = eigensystem((L, mass), 12, **options)
    truth = np.sort(np.repeat(spectrum, 6))
    assert np.all(np.abs(eig.values[:6]) <= 1e-8 * eig.values[6])
    _check(eig, L, mass, truth)
    # each zero mode is constant on each component
    comp = np.repeat(np.arange(6), len(m1))
    for j in range(6):
        for c in range(6):
            block = eig.vectors[comp == c, j]
            assert np.ptp(block) <= 1e-6 * max(np.abs(eig.vectors[:, j]).max(), 1e-300)
    assert eig.params["components"] == 6
    assert eig.params["info"]["components"]["count"] == 6


def test_a_small_component_with_many_low_eigenvalues(patch):
    """A component with 1 % of the mass but eigenvalues 100 times lower: its share of k,
    guessed from the mass, is too small and is doubled until the k smallest are in."""
    L1, m1, spectrum = patch
    L = sp.block_diag([L1, L1, L1 * 1e-4, L1 * 1e-4], format="csr")
    mass = np.concatenate([m1, m1, m1 * 1e-2, m1 * 1e-2])
    with pytest.warns(PcshapeWarning, match="4 connected components"):
        eig = eigensystem((L, mass), 24)
    truth = np.sort(np.concatenate([spectrum, spectrum, spectrum / 100, spectrum / 100]))
    _check(eig, L, mass, truth)
    assert eig.params["info"]["components"]["rounds"] >= 2


def test_dense_path_on_identical_components():
    """Below 600 points LAPACK solves the whole operator: five copies, five zeros."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        op = pcshape.spcl(_lines(50))
    L1, m1 = sp.csr_matrix(op.stiffness), np.asarray(op.mass)
    spectrum = sla.eigh(L1.toarray(), np.diag(m1), eigvals_only=True)
    L, mass = sp.block_diag([L1] * 5, format="csr"), np.tile(m1, 5)
    with pytest.warns(PcshapeWarning, match="5 connected components"):
        eig = eigensystem((L, mass), 12)
    assert eig.params["solver"] == "dense"
    _check(eig, L, mass, np.sort(np.repeat(spectrum, 5)))


@pytest.mark.parametrize("fast_from", [0, None])
def test_fast_mode_on_identical_components(fast_from, monkeypatch):
    """Four copies of a 700-point patch, far apart: the fast mode solves each on its own
    (before: its Rayleigh–Ritz basis from the whole cloud's subsample missed copies, 8
    copies of a 300-point patch gave λ_1 = 4.03 twice of 8 times, then 15.88). Components
    under FAST_MIN_POINTS are solved exactly (``fast_from=None``, the default: 40 spheres of
    700 points, k = 100, took 10.7 s in the fast mode, the exact one 1.8 s); 0 keeps the fast
    solve of each component under test."""
    import pcshape.spectrum as spectrum

    if fast_from is not None:
        monkeypatch.setattr(spectrum, "FAST_MIN_POINTS", fast_from)
    base = _lines(350)
    pts = np.vstack([base + [0.0, 10.0 * j, 0.0] for j in range(4)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        op = pcshape.spcl(pts)
    L, mass = sp.csr_matrix(op.stiffness), np.asarray(op.mass)
    from scipy.sparse.csgraph import connected_components

    n_comp, labels = connected_components(L, directed=False)
    assert n_comp == 4
    truth = np.sort(np.concatenate([
        sla.eigh(L[labels == c][:, labels == c].toarray(), np.diag(mass[labels == c]),
                 eigvals_only=True)[:12] for c in range(4)]))
    with pytest.warns(PcshapeWarning, match="4 connected components"):
        fast = eigensystem(op, 12, method="fast")
        exact = eigensystem(op, 12)
    _check(exact, L, mass, truth)
    assert np.all(np.abs(fast.values[:4]) <= 1e-8 * truth[4])
    np.testing.assert_allclose(fast.values[4:], truth[4:12], rtol=1e-3)
    if fast_from is None:
        np.testing.assert_allclose(fast.values, exact.values, rtol=1e-9, atol=1e-12)
