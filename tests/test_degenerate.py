"""Degenerate geometry (issue 8): each test states the behaviour expected of the operator,
the eigensystem, the signatures and the segmentation on clouds that real scans produce.

Cases where the operator does not (yet) behave are marked ``xfail(strict=True)`` with the
measured symptom: the expectation stays written down, and the marker must be removed (the
test then fails as XPASS) the day the operator is fixed.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from pcshape import PcshapeWarning, eigensystem, hks, spcl

K = 16


def sphere(n: int, seed: int, center=(0.0, 0.0, 0.0), radius: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    return np.asarray(center) + radius * x / np.linalg.norm(x, axis=1, keepdims=True)


def assert_valid_operator(op) -> None:
    """The invariants every operator must keep, whatever the cloud."""
    L = op.stiffness
    assert np.all(np.isfinite(L.data)) and np.all(np.isfinite(op.mass))
    assert np.all(op.mass > 0), f"{int((op.mass <= 0).sum())} points have no mass"
    assert abs(L - L.T).max() <= 1e-12 * abs(L).max()
    assert np.abs(np.asarray(L.sum(axis=1))).max() <= 1e-10 * abs(L.diagonal()).max()
    assert np.all(L.diagonal() >= 0)


def spectrum(points: np.ndarray, k: int = K):
    op = spcl(points)
    assert_valid_operator(op)
    eig = eigensystem(op, k=k)
    assert np.all(eig.values >= -1e-8 * eig.values.max())
    return op, eig


@pytest.fixture(scope="module")
def clean():
    pts = sphere(1500, 0)
    op, eig = spectrum(pts)
    return pts, op, eig


def rel_change(values: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return np.abs(values[1:] / reference[1:] - 1.0)


# ------------------------------------------------------------------------- duplicates
def test_exact_duplicates_share_the_signature_and_keep_the_spectrum(clean):
    """300 exact duplicates among 1,500 points: valid operator; each duplicate gets exactly
    its original's HKS. A duplicate carries no geometry (the operator merges duplicates and
    splits their area), so the spectrum and the HKS of the original points are those of the
    clean cloud up to round-off (measured 2e-14 on the eigenvalues; before the operator
    merged duplicates: 1.5% mean, 2.9% max)."""
    pts, _, eig0 = clean
    dup = np.vstack([pts, pts[:300]])
    _, eig = spectrum(dup)
    h = hks(eig, [0.01, 0.1])
    assert np.all(np.isfinite(h)) and np.all(h > 0)
    np.testing.assert_allclose(h[1500:], h[:300], rtol=1e-9)
    assert rel_change(eig.values, eig0.values).max() <= 1e-8
    np.testing.assert_allclose(h[:1500], hks(eig0, [0.01, 0.1]), rtol=1e-6)


@pytest.mark.slow
def test_every_point_doubled_keeps_the_spectrum(clean):
    """A duplicate carries no geometry: doubling every point must not change the spectrum
    beyond round-off-level sampling effects (≤ 2%)."""
    pts, _, eig0 = clean
    _, eig = spectrum(np.vstack([pts, pts]))
    assert rel_change(eig.values, eig0.values).max() <= 0.02


def test_near_duplicates_behave_like_exact_duplicates(clean):
    """Points within 1e-9·ε of another are duplicates up to round-off: same expectations as
    exact duplicates (same HKS as their twin, spectrum within 3%)."""
    pts, op0, eig0 = clean
    rng = np.random.default_rng(7)
    near = np.vstack([pts, pts[:300] + rng.normal(size=(300, 3)) * 1e-9 * op0.epsilon])
    _, eig = spectrum(near)
    h = hks(eig, 0.1)
    np.testing.assert_allclose(h[1500:], h[:300], rtol=1e-6)
    assert rel_change(eig.values, eig0.values).max() <= 0.03


# ------------------------------------------------------------------------------ plane
def test_flat_plane_is_a_valid_surface():
    """A flat random sample of the unit square is an ordinary (open) surface: valid
    operator, normals along ±z, Neumann eigenvalues π², π², 2π² within 10%."""
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(size=(2000, 2)), np.zeros(2000)]
    op, eig = spectrum(pts, k=8)
    assert np.all(np.abs(op.normals[:, 2]) > 0.999)
    np.testing.assert_allclose(eig.values[1:4] / np.pi ** 2, [1.0, 1.0, 2.0], rtol=0.10)


# ------------------------------------------------------------------------- components
def test_components_one_zero_eigenvalue_each_and_a_warning():
    """Three separate spheres: exactly three zero eigenvalues, a PcshapeWarning that names
    the three components, positive HKS, and a segmentation whose segments never span two
    components."""
    from scipy.sparse.csgraph import connected_components

    from pcshape import persistence_segmentation

    pts = np.vstack([sphere(500, 1), sphere(500, 2, (5, 0, 0)), sphere(400, 3, (0, 6, 0), 0.8)])
    truth = np.repeat([0, 1, 2], [500, 500, 400])
    op = spcl(pts)
    assert_valid_operator(op)
    n_comp, comp = connected_components(op.stiffness, directed=False)
    assert n_comp == 3 and np.array_equal(comp[truth == 0], np.full(500, comp[0]))
    with pytest.warns(PcshapeWarning, match="3 connected components"):
        eig = eigensystem(op, k=K)
    lam = eig.values
    assert np.sum(lam <= 1e-8 * lam.max()) == 3
    assert lam[3] > 0.5  # the first non-zero mode of a sphere of radius ≤ 1 is ≥ 2
    h = hks(eig, 0.1)
    assert np.all(np.isfinite(h)) and np.all(h > 0)
    seg = persistence_segmentation(op, h)
    assert np.all(seg.labels >= 0)
    for s in range(seg.n_segments):
        assert len(np.unique(truth[seg.labels == s])) == 1, "a segment spans two components"


def test_fewer_eigenpairs_than_components_is_said():
    pts = np.vstack([sphere(300, 4, (3 * i, 0, 0)) for i in range(4)])
    with pytest.warns(PcshapeWarning, match="every one is zero"):
        eig = eigensystem(spcl(pts), k=3)
    assert np.all(np.abs(eig.values) <= 1e-8)


# --------------------------------------------------------------------------- outliers
def test_far_outliers_are_isolated_with_a_warning():
    """Five points 100 radii away: valid operator; they are reported (no neighbour within
    the kernel's reach) and each is its own component."""
    rng = np.random.default_rng(5)
    pts = np.vstack([sphere(1500, 0), 200.0 + 100.0 * rng.normal(size=(5, 3))])
    with pytest.warns(PcshapeWarning, match="5 point"):
        op = spcl(pts)
    assert_valid_operator(op)
    from scipy.sparse.csgraph import connected_components

    coupling = op.stiffness.copy()
    coupling.setdiag(0)
    coupling.eliminate_zeros()
    n_comp, comp = connected_components(coupling != 0, directed=False)
    size = np.bincount(comp)
    # the sphere is one component, and each outlier a component of its own
    assert n_comp == 6
    assert np.all(size[comp[-5:]] == 1) and len(set(comp[-5:].tolist())) == 5
    assert size[comp[0]] == 1500


@pytest.mark.slow
def test_far_outliers_leave_the_main_spectrum_alone(clean):
    """The sphere's own non-zero eigenvalues must not move (≤ 2%) when 5 far outliers are
    added (0.3% of the points)."""
    pts, _, eig0 = clean
    rng = np.random.default_rng(5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        _, eig = spectrum(np.vstack([pts, 200.0 + 100.0 * rng.normal(size=(5, 3))]), k=K + 5)
    nonzero = eig.values[eig.values > 1e-8 * eig.values.max()]
    assert np.abs(nonzero[:K - 1] / eig0.values[1:] - 1).max() <= 0.02


# ---------------------------------------------------------------------- anisotropy
@pytest.mark.slow
def test_anisotropic_grid_ten_times_denser_in_one_direction():
    """Scan-line-like sampling (200 x 20 grid on the unit square: 10x denser along x) is
    still a surface sample: valid operator and π², π², 2π² within 12% (the grid's own
    resolution across lines is coarse). Measured: 0.922, 0.951, 1.805 × π² (7.8%, 4.9%,
    9.8% low); an operator 12% or more off the true values fails."""
    gx, gy = np.meshgrid(np.linspace(0, 1, 200), np.linspace(0, 1, 20))
    pts = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    with pytest.warns(PcshapeWarning, match="anisotropic sampling: .* widening sqrt"):
        _, eig = spectrum(pts, k=6)
    np.testing.assert_allclose(eig.values[1:4] / np.pi ** 2, [1.0, 1.0, 2.0], rtol=0.12)


@pytest.mark.slow
def test_random_scan_lines():
    """3,000 points on 20 lines across the unit square (random along each line): every point
    must get a positive mass (its line neighbours plus the adjacent lines)."""
    rng = np.random.default_rng(2)
    pts = np.c_[rng.uniform(size=3000), rng.integers(0, 20, 3000) / 19.0, np.zeros(3000)]
    with pytest.warns(PcshapeWarning, match="anisotropic sampling"):   # lines 0.053 apart
        op = spcl(pts)
    assert_valid_operator(op)


# ------------------------------------------------------------------ degenerate PCA
def test_wire_attached_to_a_sphere_degenerate_local_pca(clean):
    """A line of 50 points sticking out of a sphere: their neighbourhoods are collinear
    (PCA has no tangent plane). The operator must still be valid (positive mass) and the
    sphere's spectrum must survive where the wire cannot touch it: the wire sits on the
    x axis, where the l=1 modes φ=y and φ=z vanish, so two eigenvalues stay within 5% of
    the clean sphere's λ_1 (the φ=x mode couples to the wire and may move)."""
    pts, _, eig0 = clean
    wire = np.c_[np.linspace(1.02, 2.0, 50), np.zeros(50), np.zeros(50)]
    _, eig = spectrum(np.vstack([pts, wire]), k=10)
    sphere_like = np.abs(eig.values / eig0.values[1] - 1) < 0.05
    assert sphere_like.sum() >= 2


def test_all_identical_and_collinear_clouds_are_refused_clearly():
    from pcshape import InputError

    with pytest.raises(InputError, match="identical"):
        spcl(np.ones((20, 3)))
    t = np.linspace(0, 1, 30)
    with pytest.raises(InputError, match="collinear"):
        spcl(np.c_[t, 2 * t, -t])


@pytest.fixture(scope="module")
def sphere_2000():
    from pcshape import datasets

    sphere = datasets.sphere(2000, seed=0).points
    return sphere, {k: eigensystem(spcl(sphere), k=k).values for k in (20, 160)}


@pytest.mark.parametrize("scale, k", [(1e70, 20), (1e-70, 20), (1e-10, 20), (1e-60, 160),
                                      (1e-3, 160)])
def test_any_scale_the_operator_can_represent_gives_the_same_spectrum(sphere_2000, scale, k):
    # 2,000 points: the iterative solvers (ARPACK below k = 150, block Krylov above). Their
    # convergence test has an absolute floor: at 1e-10 the top eigenvalues came out 2 % off,
    # at 1e-55 "ARPACK error -9: starting vector is zero"; the mass is rescaled now
    sphere, ref = sphere_2000
    values = eigensystem(spcl(sphere * scale), k=k).values * scale**2
    assert np.allclose(values, ref[k], rtol=1e-9, atol=1e-9 * ref[k][1])


@pytest.mark.parametrize("make", [lambda s: s * 1e100, lambda s: s * 1e-100,
                                  lambda s: np.vstack([s, [[1e160, 0.0, 0.0]]])],
                         ids=["1e100", "1e-100", "stray at 1e160"])
@pytest.mark.parametrize("method", ["spcl", "pcdl", "robust"])
def test_scales_beyond_the_operator_are_refused_clearly(make, method):
    # a sphere at 1e100 had no finite mass (a ValueError at the eigen-solve), at 1e-100 "zero
    # area", and a stray point at 1e160 raised a SystemError from the compiled kernel
    from pcshape import InputError, datasets, laplacian

    if method == "robust":
        pytest.importorskip("robust_laplacian")
    with pytest.raises(InputError, match=r"beyond 1e±75 the operator"):
        laplacian(make(datasets.sphere(400, seed=0).points), method=method)


def test_a_bulk_shrunk_by_a_stray_is_told_to_drop_it():
    # after normalisation (as every command does) the stray at 1e160 shrinks the bulk to
    # 2e-160 of the box: "scale the cloud" was the advice, which normalising had just done
    from pcshape import InputError, PointCloud, datasets

    cloud = PointCloud(np.vstack([datasets.sphere(400, seed=0).points, [[1e160, 0.0, 0.0]]]))
    with pytest.raises(InputError, match="drop the far stray points"):
        spcl(cloud.normalized())
    with pytest.raises(InputError, match=r"scale the cloud \(PointCloud.normalized\(\)\)"):
        spcl(datasets.sphere(400, seed=0).points * 1e-100)


def test_the_rescaled_solve_is_in_the_cache_key(sphere_2000, tmp_path):
    # eigensystems cached before the rescaling hold the old, wrong pairs: a rescaled solve
    # must not find them (its parameters, which the key hashes, say mass_scale)
    sphere, _ = sphere_2000
    tiny = eigensystem(spcl(sphere * 1e-10), k=20, cache=tmp_path)
    plain = eigensystem(spcl(sphere), k=20, cache=tmp_path)
    assert tiny.params["mass_scale"] != 1 and "mass_scale" not in plain.params
