"""The asymmetric PCD Laplacian of Belkin, Sun and Wang 2009 (pcshape/operator/pcdl.py)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import pcshape
from pcshape import datasets, laplacian, pcdl, spcl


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


@pytest.mark.parametrize("backend", ["superlu", "cholmod"])
def test_eigensystem_of_the_pcdl_is_its_symmetric_part(backend):
    """The symmetric solvers read one triangle (CHOLMOD) or assume L = Lᵀ: the PCDL's
    eigensystem was that of neither it nor anything stated (800-point sphere: a raw CHOLMOD
    "matrix not positive definite"; SuperLU answered, 0.27 off). It is now the eigensystem of
    (L + Lᵀ)/2, with a warning; that matrix need not be semi-definite (lowest eigenvalue
    -0.056 here)."""
    import warnings

    import scipy.linalg

    from pcshape.errors import PcshapeWarning
    from pcshape.solvers import have_cholmod

    if backend == "cholmod" and not have_cholmod():
        pytest.skip("scikit-sparse (CHOLMOD) not installed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        op = pcshape.pcdl(datasets.sphere(800, seed=0))
    with pytest.warns(PcshapeWarning) as caught:
        eig = pcshape.eigensystem(op, k=12, backend=backend)
    assert any("symmetric part" in str(w.message) for w in caught)
    sym = 0.5 * (op.stiffness + op.stiffness.T).toarray()
    dense = scipy.linalg.eigh(sym, np.diag(op.mass), eigvals_only=True)[:12]
    np.testing.assert_allclose(eig.values, dense, atol=1e-8)
    assert eig.values[0] < -0.01


@pytest.mark.parametrize("backend", ["superlu", "cholmod"])
def test_an_indefinite_stiffness_moves_the_shift_below_its_spectrum(backend):
    """L - σM indefinite at the default shift: CHOLMOD raised its own error, SuperLU answered
    wrongly. A path graph's Laplacian less 0.5·I has its lowest eigenvalue at -0.5."""
    import scipy.linalg

    from pcshape.errors import PcshapeWarning
    from pcshape.solvers import have_cholmod

    if backend == "cholmod" and not have_cholmod():
        pytest.skip("scikit-sparse (CHOLMOD) not installed")
    n = 1000  # past DENSE_MAX_POINTS: the shift-invert path
    path = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]).tolil()
    path[0, 0] = path[n - 1, n - 1] = 1.0
    stiffness = (path.tocsr() - 0.5 * sp.identity(n)).tocsr()
    with pytest.warns(PcshapeWarning, match="not positive semi-definite"):
        eig = pcshape.eigensystem((stiffness, np.ones(n)), k=10, backend=backend)
    dense = scipy.linalg.eigh(stiffness.toarray(), eigvals_only=True)[:10]
    np.testing.assert_allclose(eig.values, dense, atol=1e-8)
    assert eig.params["info"]["sigma"] < -0.5


@pytest.mark.parametrize("name, value", [
    *[(name, v) for name in ("kernel_width", "cutoff", "epsilon")
      for v in ("1", [1.0], 1j, True, 1e300)],
    ("kernel_width", None), ("cutoff", None), ("truncation_correction", "yes"),
    ("truncation_correction", None), ("truncation_correction", 2),
])
def test_pcdl_arguments_are_checked_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        pcdl(random_sphere(300), **{name: value})


def test_pcdl_numpy_scalars_give_the_same_operator():
    x = random_sphere(300)
    ref, same = pcdl(x), pcdl(x, kernel_width=np.float64(1.0), cutoff=np.float64(4.5),
                              n_neighbors=np.int32(12), truncation_correction=np.bool_(True))
    assert (ref.stiffness != same.stiffness).nnz == 0 and np.array_equal(ref.mass, same.mass)


def test_the_pcdl_does_not_depend_on_the_row_order():
    """All rows are triangulated in one Qhull call; their tiles were placed by row index, so a
    permuted cloud triangulated another input: 1,100 of a 3,000-point fused_spheres' rows
    changed, by up to 3.2 % of the largest entry (now 0, to 4e-16)."""
    import scipy.sparse as sp

    pts = datasets.load("fused_spheres", 1500).points
    perm = np.random.default_rng(0).permutation(len(pts))
    a = pcdl(pts).stiffness
    b = pcdl(pts[perm]).stiffness
    P = sp.csr_matrix((np.ones(len(pts)), (np.arange(len(pts)), perm)), shape=a.shape)
    assert abs(a - P.T @ b @ P).max() <= 1e-12 * abs(a).max()
