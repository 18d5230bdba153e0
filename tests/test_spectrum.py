"""Tests of pcshape.spectrum: the generalised eigenproblem, its solvers and its cache."""
from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import pcshape
from pcshape.errors import InputError, PcshapeWarning
from pcshape.spectrum import Eigensystem, eigensystem, operator_key


def sphere(n: int, seed: int = 0, center=(0.0, 0.0, 0.0), radius: float = 1.0) -> np.ndarray:
    x = np.random.default_rng(seed).standard_normal((n, 3))
    return radius * x / np.linalg.norm(x, axis=1, keepdims=True) + np.asarray(center)


def path_operator(n: int, seed: int = 0):
    """Neumann path-graph Laplacian with a random positive mass: eigenpairs known via dense LAPACK,
    and for unit mass in closed form 2 - 2cos(pi j / n)."""
    main = np.full(n, 2.0)
    main[[0, -1]] = 1.0
    L = sp.diags([main, -np.ones(n - 1), -np.ones(n - 1)], [0, 1, -1], format="csr")
    return L


@pytest.fixture(scope="module")
def sphere_op():
    pytest.importorskip("robust_laplacian")
    return pcshape.laplacian(sphere(1800), method="robust")


def test_path_graph_closed_form():
    n = 3000
    L = path_operator(n)
    eig = eigensystem((L, np.ones(n)), k=40)
    expected = 2 - 2 * np.cos(np.pi * np.arange(40) / n)
    assert eig.params["solver"] == "shift-invert"
    np.testing.assert_allclose(eig.values, expected, rtol=1e-7, atol=1e-12)


def test_shift_invert_matches_dense_and_is_mass_orthonormal(sphere_op):
    k = 40
    eig = eigensystem(sphere_op, k=k)
    assert eig.params["solver"] == "shift-invert"
    assert eig.params["info"]["solver"] == "arpack"  # auto: small k
    assert eig.vectors.shape == (sphere_op.n_points, k)
    assert np.all(np.diff(eig.values) >= 0), "eigenvalues must be ascending"
    gram = eig.vectors.T @ (eig.mass[:, None] * eig.vectors)
    np.testing.assert_allclose(gram, np.eye(k), atol=1e-9)
    # residual of the generalised problem
    L = sphere_op.stiffness
    res = L @ eig.vectors - (eig.mass[:, None] * eig.vectors) * eig.values[None, :]
    assert np.abs(res).max() < 1e-6 * max(1.0, eig.values.max())
    from pcshape.solvers import dense_eigh

    vals, _ = dense_eigh(L, sphere_op.mass, k)
    np.testing.assert_allclose(eig.values, vals, rtol=1e-8, atol=1e-8)
    # sanity of the spectrum itself: one zero, then the l=1 triplet near 2
    assert abs(eig.values[0]) < 1e-8 * eig.values[-1]
    assert np.all(np.abs(eig.values[1:4] / 2 - 1) < 0.1)


def test_reproducible_and_sign_canonical(sphere_op):
    a = eigensystem(sphere_op, k=12)
    b = eigensystem(sphere_op, k=12)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_allclose(a.vectors, b.vectors, atol=1e-8)
    idx = np.abs(a.vectors).argmax(axis=0)
    assert np.all(a.vectors[idx, np.arange(12)] > 0)


def test_one_zero_per_component():
    pytest.importorskip("robust_laplacian")
    x = np.vstack([sphere(1200, seed=1), sphere(1200, seed=2, center=(5, 0, 0), radius=0.7)])
    op = pcshape.laplacian(x, method="robust")
    with pytest.warns(pcshape.PcshapeWarning, match="2 connected components"):
        eig = eigensystem(op, k=10)
    lmax = eig.values.max()
    assert np.all(eig.values >= -1e-8 * lmax)
    zeros = np.sum(eig.values < 1e-6 * lmax)
    assert zeros == 2
    assert eig.values[2] > 0.5  # first non-zero mode (l=1 on the unit sphere is ~2)
    # each zero mode is constant on each component (a combination of the two indicators)
    for j in range(2):
        v = eig.vectors[:, j]
        assert np.ptp(v[:1200]) < 1e-6 and np.ptp(v[1200:]) < 1e-6


@pytest.mark.parametrize("n,k", [(30, 300), (40, 40), (41, 40), (50, 49)])
def test_k_clamped_and_tiny_clouds(n, k):
    L = path_operator(n)
    mass = np.linspace(1, 2, n)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        eig = eigensystem((L, mass), k=k)
    clamped = k > n
    assert any(issubclass(w.category, PcshapeWarning) for w in rec) == clamped
    assert eig.k == min(k, n)
    assert eig.params["solver"] == "dense"
    gram = eig.vectors.T @ (mass[:, None] * eig.vectors)
    np.testing.assert_allclose(gram, np.eye(eig.k), atol=1e-10)
    res = L @ eig.vectors - (mass[:, None] * eig.vectors) * eig.values
    assert np.abs(res).max() < 1e-10


def test_k_equal_n_minus_one_on_large_cloud_uses_dense_not_arpack(monkeypatch):
    import pcshape.spectrum as spectrum

    monkeypatch.setattr(spectrum, "DENSE_MAX_POINTS", 100)
    n = 300  # above the (lowered) dense threshold, but ARPACK cannot give n-1 pairs
    eig = eigensystem((path_operator(n), np.ones(n)), k=n - 1)
    assert eig.params["solver"] == "dense" and eig.k == n - 1


def test_bad_arguments():
    L = path_operator(10)
    with pytest.raises(ValueError, match="k must be"):
        eigensystem((L, np.ones(10)), k=0)
    for bad in (2.5, True):
        with pytest.raises(ValueError, match="k must be an integer"):
            eigensystem((L, np.ones(10)), k=bad)
    assert eigensystem((L, np.ones(10)), k=np.int64(3)).k == 3
    with pytest.raises(ValueError, match="mass must be positive"):
        eigensystem((L, np.r_[np.ones(9), 0.0]), k=3)
    with pytest.raises(ValueError, match="method"):
        eigensystem((L, np.ones(10)), k=3, method="magic")
    with pytest.raises(ValueError, match="square"):
        eigensystem((L, np.ones(9)), k=3)


def test_save_load_roundtrip(tmp_path, sphere_op):
    eig = eigensystem(sphere_op, k=8)
    path = tmp_path / "e.npz"
    eig.save(path)
    back = Eigensystem.load(path)
    np.testing.assert_array_equal(back.values, eig.values)
    np.testing.assert_array_equal(back.vectors, eig.vectors)
    np.testing.assert_array_equal(back.mass, eig.mass)
    assert back.params["k"] == 8
    assert [p.name for p in tmp_path.iterdir()] == ["e.npz"]  # no temporary left behind


@pytest.mark.parametrize("content", [b"", b"garbage", b"PK\x03\x04 truncated zip"])
def test_load_garbage_is_input_error(tmp_path, content):
    path = tmp_path / "bad.npz"
    path.write_bytes(content)
    with pytest.raises(InputError, match="bad.npz"):
        Eigensystem.load(path)


def test_load_foreign_npz_is_input_error(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, values=np.ones(3))
    with pytest.raises(InputError, match="not a pcshape eigensystem"):
        Eigensystem.load(path)


def _counting_solver(monkeypatch):
    import pcshape.solvers as solvers

    calls = []
    real = solvers.shift_invert

    def spy(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(solvers, "shift_invert", spy)
    return calls


def test_cache_hit_miss_and_corruption(tmp_path, monkeypatch):
    n = 2000
    op = (path_operator(n), np.linspace(1, 2, n))
    calls = _counting_solver(monkeypatch)
    a = eigensystem(op, k=10, cache=tmp_path)
    files = list(tmp_path.glob("eig-*.npz"))
    assert len(files) == 1 and len(calls) == 1
    b = eigensystem(op, k=10, cache=tmp_path)
    assert len(calls) == 1, "second call must come from the cache"
    np.testing.assert_array_equal(a.vectors, b.vectors)
    # another k or another operator is another key
    eigensystem(op, k=11, cache=tmp_path)
    assert len(calls) == 2
    op2 = (path_operator(n), np.linspace(1, 2.5, n))
    assert operator_key(op[0], op[1], {}) != operator_key(op2[0], op2[1], {})
    # a corrupt cache file: warning, recomputed, replaced
    files[0].write_bytes(b"not a zip")
    with pytest.warns(PcshapeWarning, match="bad cache file"):
        c = eigensystem(op, k=10, cache=tmp_path)
    assert len(calls) == 3
    np.testing.assert_allclose(c.values, a.values)
    Eigensystem.load(files[0])  # rewritten intact
    # a foreign (other key) file under this name: warning, recomputed
    other = sorted(tmp_path.glob("eig-*.npz"))
    other = [p for p in other if p != files[0]][0]
    shutil.copy(other, files[0])
    with pytest.warns(PcshapeWarning, match="another operator"):
        eigensystem(op, k=10, cache=tmp_path)
    assert len(calls) == 4


def test_cache_key_covers_every_solver_setting_and_the_operator_params(tmp_path, monkeypatch):
    """Each setting that changes the result is its own cache entry: none is served another's.

    700 points, above the dense cut-off, so the iterative solver's settings are in play.
    ``method="fast"`` runs a stand-in (a dense solve): only its cache key is under test.
    """
    import types

    import scipy.linalg

    import pcshape.solvers as solvers

    n = 700
    L, mass = path_operator(n), np.linspace(1, 2, n)

    def op(**params):
        return types.SimpleNamespace(stiffness=L, mass=mass, params=params)

    def dense_stand_in(op_, L_, mass_, k, **kw):
        vals, vecs = scipy.linalg.eigh(L_.toarray(), np.diag(mass_), subset_by_index=[0, k - 1])
        return vals, vecs, {}

    monkeypatch.setattr(solvers, "fast_subspace", dense_stand_in)
    calls = _counting_solver(monkeypatch)
    base = dict(k=4, cache=tmp_path)
    eigensystem(op(width=1.0), **base)
    eigensystem(op(width=1.0), **base)
    assert len(calls) == 1 and len(list(tmp_path.glob("eig-*.npz"))) == 1   # a hit
    # (what changes, operator, keyword arguments, (params entry recording it, its value))
    variants = [
        ("operator params", op(width=2.0), {}, ("operator", {"width": 2.0})),
        ("tol", op(width=1.0), {"tol": 1e-6}, ("tol", 1e-6)),
        ("sigma", op(width=1.0), {"sigma": -0.01}, ("sigma", -0.01)),
        ("solver", op(width=1.0), {"solver": "krylov"}, ("eig_solver", "krylov")),
        ("ncv", op(width=1.0), {"ncv": 20}, ("ncv", 20)),
        ("seed", op(width=1.0), {"seed": 1}, ("seed", 1)),
        ("converge", op(width=1.0), {"converge": 2}, ("converge", 2)),
        ("method", op(width=1.0), {"method": "fast"}, ("method", "fast")),
        ("fast_options", op(width=1.0), {"method": "fast", "fast_options": {"extra": 1.4}},
         ("fast_options", {"extra": 1.4})),
    ]
    for i, (what, operator, kwargs, (entry, value)) in enumerate(variants, start=2):
        eig = eigensystem(operator, **base, **kwargs)
        assert len(list(tmp_path.glob("eig-*.npz"))) == i, f"changing {what} hit the cache"
        assert eig.params[entry] == value, f"changing {what} returned another's eigensystem"
    assert len(calls) == 1 + sum(kw.get("method") != "fast" for _, _, kw, _ in variants)


def test_cache_from_environment(tmp_path, monkeypatch):
    n = 1800
    op = (path_operator(n), np.ones(n))
    monkeypatch.setenv("PCSHAPE_CACHE", str(tmp_path / "c"))
    eigensystem(op, k=5)
    assert len(list((tmp_path / "c").glob("eig-*.npz"))) == 1
    eigensystem(op, k=6, cache=False)
    assert len(list((tmp_path / "c").glob("eig-*.npz"))) == 1


def test_unwritable_cache_warns_not_fails(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    n = 1700
    with pytest.warns(PcshapeWarning, match="could not write"):
        eig = eigensystem((path_operator(n), np.ones(n)), k=4, cache=blocker / "sub")
    assert eig.k == 4


def test_progress_callback_is_called():
    n = 3000
    seen = []
    eigensystem((path_operator(n), np.ones(n)), k=30, progress=lambda d, t: seen.append((d, t)))
    assert seen and seen[-1][0] == seen[-1][1]
    assert all(d <= t for d, t in seen)


@pytest.mark.parametrize("solver", ["krylov", "arpack"])
def test_solvers_agree_with_closed_form(solver):
    n = 4000
    L = path_operator(n)
    eig = eigensystem((L, np.ones(n)), k=25, solver=solver)
    np.testing.assert_allclose(eig.values, 2 - 2 * np.cos(np.pi * np.arange(25) / n),
                               rtol=1e-7, atol=1e-12)


def test_block_krylov_on_surface_operator(sphere_op):
    eig = eigensystem(sphere_op, k=60, solver="krylov")
    info = eig.params["info"]
    assert info["solver"] == "block-krylov" and info["block"] == 8
    ref = eigensystem(sphere_op, k=60, solver="arpack")
    np.testing.assert_allclose(eig.values, ref.values, rtol=1e-9, atol=1e-9)
    # same invariant subspaces (eigenvectors up to rotations within multiplets)
    overlap = eig.vectors.T @ (eig.mass[:, None] * ref.vectors)
    sv = np.linalg.svd(overlap[:50, :], compute_uv=False)
    assert sv.min() > 1 - 1e-6


def test_converge_stops_once_the_lowest_pairs_meet_the_tolerance():
    # a 3000-point SPCL sphere: 180 pairs asked, only the lowest 150 must converge (the
    # fast mode's subsample solve); those match the full solve, the rest are looser
    op = pcshape.laplacian(sphere(3000, seed=3), method="spcl")
    full = eigensystem(op, k=180, solver="krylov", tol=1e-9)
    part = eigensystem(op, k=180, solver="krylov", tol=1e-9, converge=150)
    assert part.k == 180 and part.params["converge"] == 150
    assert part.params["info"]["basis"] < full.params["info"]["basis"]
    np.testing.assert_allclose(part.values[:150], full.values[:150], rtol=1e-10, atol=1e-10)
    L, m = op.stiffness, op.mass
    residual = np.linalg.norm(L @ part.vectors - (m[:, None] * part.vectors) * part.values,
                              axis=0) / np.maximum(part.values, 1.0)
    assert residual[:150].max() < 1e-6
    assert residual[150:].max() > 10 * residual[:150].max()
    for bad, match in ((0, "converge must be >= 1"), (1.5, "converge must be an integer")):
        with pytest.raises(ValueError, match=match):
            eigensystem(op, k=180, converge=bad)
    with pytest.raises(ValueError, match="method='exact' only"):
        eigensystem(op, k=30, method="fast", converge=20)


def test_superlu_and_cholmod_agree(sphere_op):
    from pcshape.solvers import have_cholmod

    a = eigensystem(sphere_op, k=20, backend="superlu")
    assert a.params["info"]["backend"] == "superlu"
    if not have_cholmod():
        pytest.skip("scikit-sparse (CHOLMOD) not installed")
    b = eigensystem(sphere_op, k=20, backend="cholmod")
    # the second solve really factorised with CHOLMOD (not a silent SuperLU fallback)
    assert b.params["info"]["backend"] == "cholmod"
    np.testing.assert_allclose(a.values, b.values, rtol=1e-8, atol=1e-9)


def test_fast_mode_close_to_exact():
    pytest.importorskip("robust_laplacian")
    # an ellipsoid: its HKS varies with curvature (on a sphere it is constant and any
    # correlation would measure noise)
    op = pcshape.laplacian(sphere(4000, seed=5) * [1.0, 0.6, 0.35], method="robust")
    exact = eigensystem(op, k=40)
    fast = eigensystem(op, k=40, method="fast")
    info = fast.params["info"]
    assert info["solver"] == "fast-subspace" and info["n_sub"] < 4000
    assert fast.k == 40
    gram = fast.vectors.T @ (fast.mass[:, None] * fast.vectors)
    np.testing.assert_allclose(gram, np.eye(40), atol=1e-8)
    # Rayleigh quotients of the full operator: upper bounds, and close
    assert np.all(fast.values[1:] >= exact.values[1:] * (1 - 1e-8))
    rel = (fast.values[1:] - exact.values[1:]) / exact.values[1:]
    assert rel.mean() < 0.01 and rel.max() < 0.03
    from pcshape.signatures import hks

    # (the t = 0.001 check on 150k armadillo points is in benchmarks/runtime.py)
    r = np.corrcoef(hks(fast, 0.1), hks(exact, 0.1))[0, 1]
    assert r > 0.99, r


def test_fast_options_reach_the_fast_solver_and_are_checked():
    op = pcshape.laplacian(sphere(3000, seed=5) * [1.0, 0.6, 0.35], method="spcl")
    default = eigensystem(op, k=30, method="fast")
    wider = eigensystem(op, k=30, method="fast", fast_options={"extra": 1.6, "sweeps": 4})
    info = wider.params["info"]
    assert (info["k_sub"], info["sweeps"]) == (48, 4)
    assert default.params["info"]["k_sub"] == 38  # k + 8 beats 1.2 k at k = 30
    assert wider.params["fast_options"] == {"extra": 1.6, "sweeps": 4}
    with pytest.raises(ValueError, match="unknown fast_options"):
        eigensystem(op, k=30, method="fast", fast_options={"extras": 1.6})
    with pytest.raises(ValueError, match="method='fast' only"):
        eigensystem(op, k=30, fast_options={"extra": 1.6})
    for bad, match in (({"smoothing_steps": 0}, "smoothing_steps"), ({"sweeps": -1}, "sweeps"),
                       ({"omega": 0.0}, "omega")):
        with pytest.raises(ValueError, match=match):
            eigensystem(op, k=30, method="fast", fast_options=bad)


def test_fast_mode_falls_back_to_exact_where_subsamples_lose_the_shape():
    """The mechanical part's fins (0.06 thick in the unit box) are not resolved by
    subsamples of 1.3k-4.1k of 8000 points: eigenvalues off by 22 %, HKS correlation 0.79
    (docs/performance.md). The residual test catches it, and the exact solve answers."""
    from pcshape import datasets

    op = pcshape.spcl(datasets.mechanical_part(8000, seed=1).normalized())
    exact = eigensystem(op, k=40)
    with pytest.warns(PcshapeWarning, match="did not resolve this shape"):
        fast = eigensystem(op, k=40, method="fast")
    info = fast.params["info"]
    assert info["fast_fallback"] == "exact"
    assert len(info["fast_attempts"]) == 3 and all(r > 0.5 for _, r in info["fast_attempts"])
    np.testing.assert_allclose(fast.values, exact.values, rtol=1e-8, atol=1e-9)


def test_fast_mode_with_isolated_points(monkeypatch):
    """A point with no neighbour in reach has a zero row; its 1/0 Jacobi step made every
    sweep NaN and the fast mode 'lost 30 of the 30 pairs' (milk_cartoon: all 300, then an
    exact solve). Now the fast solve answers, with the isolated points' zero modes. (The
    sphere is under FAST_MIN_POINTS, which would solve it exactly: lowered to keep the fast
    solve under test.)"""
    import pcshape.spectrum as spectrum
    from pcshape import datasets

    monkeypatch.setattr(spectrum, "FAST_MIN_POINTS", 0)

    pts = np.vstack([datasets.sphere(6000, seed=0).points * [1.0, 0.7, 0.4],
                     [[5.0, 5.0, 5.0], [-5.0, 5.0, 5.0]]])
    with pytest.warns(PcshapeWarning, match="2 point.s. have no neighbour"):
        op = pcshape.spcl(pts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)  # the components note
        warnings.simplefilter("error", RuntimeWarning)   # no 1/0
        fast = eigensystem(op, k=30, method="fast")
        exact = eigensystem(op, k=30)
    assert fast.params["info"]["solver"] == "fast-subspace"
    assert np.all(np.abs(fast.values[:3]) < 1e-9) and fast.values[3] > 1.0
    np.testing.assert_allclose(fast.values[3:], exact.values[3:], rtol=0.01)
    from pcshape.signatures import hks

    np.testing.assert_allclose(hks(fast, 0.05)[-2:], hks(exact, 0.05)[-2:], rtol=1e-9)


def test_fast_mode_stops_retrying_when_a_larger_subsample_does_not_help():
    """A sphere and 12 small distant discs: subsamples cannot resolve the discs, and the
    residual grows with the subsample (2362 at 754 points, 16453 at 1435). A third try would
    only cost more; the user is warned once, about their own cloud (the subsamples' own
    component notes stay inside). Since the eighteenth session ``eigensystem`` solves each
    component on its own (the discs by LAPACK, the sphere fast: no retry), so the retry rule
    is tested on ``fast_subspace`` itself, given the whole cloud."""
    from pcshape import datasets

    rng = np.random.default_rng(0)
    parts = [datasets.sphere(3000, seed=0).points]
    for j in range(12):
        angle, r = rng.uniform(0, 2 * np.pi, 25), np.sqrt(rng.uniform(0, 1, 25)) * 0.15
        disc = np.c_[r * np.cos(angle), r * np.sin(angle), 0.01 * rng.normal(size=25)]
        parts.append(disc + [3 + 0.6 * j, 0, 0])
    with pytest.warns(PcshapeWarning, match="13 connected components"):
        op = pcshape.spcl(np.vstack(parts))
        exact = eigensystem(op, k=30)
    from pcshape.solvers import fast_subspace

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vals, _, info = fast_subspace(op, op.stiffness, op.mass, 30)
    notes = [str(w.message) for w in caught if issubclass(w.category, PcshapeWarning)]
    fallback = [m for m in notes if "solved exactly instead" in m]
    assert len(fallback) == 1 and "did not resolve this shape" in fallback[0]
    assert all("13 connected components" in m for m in notes if m not in fallback), notes
    attempts = info["fast_attempts"]
    assert len(attempts) == 2 and attempts[1][1] >= attempts[0][1] > 0.5
    np.testing.assert_allclose(np.sort(vals), exact.values, rtol=1e-8, atol=1e-9)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fast = eigensystem(op, k=30, method="fast")
    assert not [w for w in caught if "solved exactly instead" in str(w.message)]
    assert fast.params["info"]["components"]["count"] == 13
    assert np.all(np.abs(fast.values[:13]) < 1e-9) and fast.values[13] > 1.0
    np.testing.assert_allclose(fast.values, exact.values, rtol=1e-3, atol=1e-9)


@pytest.mark.slow
def test_fast_mode_retries_with_a_larger_subsample():
    from pcshape import datasets
    from pcshape.segmentation.pipeline import default_t
    from pcshape.signatures import hks

    op = pcshape.spcl(datasets.mechanical_part(20000, seed=1).normalized())
    exact = eigensystem(op, k=60)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PcshapeWarning)
        fast = eigensystem(op, k=60, method="fast")
    info = fast.params["info"]
    assert info["solver"] == "fast-subspace" and info["attempts"] == 2
    assert info["relative_residual_max"] <= 0.5
    t = default_t(exact)
    assert np.corrcoef(hks(fast, t).ravel(), hks(exact, t).ravel())[0, 1] > 0.99
    assert np.all(np.abs(fast.values[1:] / exact.values[1:] - 1) < 0.01)


def test_fast_mode_needs_an_operator():
    n = 3000
    with pytest.raises(ValueError, match="fast"):
        eigensystem((path_operator(n), np.ones(n)), k=10, method="fast")


def test_voxel_subsample_is_near_uniform():
    from pcshape.solvers import voxel_subsample

    x = sphere(20000, seed=9)
    idx = voxel_subsample(x, 2000)
    assert abs(len(idx) - 2000) <= 100 and len(np.unique(idx)) == len(idx)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(x[idx]).query(x[idx], k=2)
    # nearest-neighbour spacing much more regular than a random subset's
    dr, _ = cKDTree(x[:2000]).query(x[:2000], k=2)
    assert d[:, 1].std() / d[:, 1].mean() < 0.8 * dr[:, 1].std() / dr[:, 1].mean()


def test_solver_kernels_match_numpy():
    from pcshape.solver_kernels import csr_times_dense, jacobi_update
    from pcshape.solvers import _gram

    rng = np.random.default_rng(3)
    A = sp.random(300, 300, density=0.05, random_state=4, format="csr")
    X = rng.standard_normal((300, 7))
    np.testing.assert_allclose(csr_times_dense(A, X), A @ X, rtol=1e-12, atol=1e-12)
    LX = A @ X
    theta, mass, step = rng.random(7), rng.random(300) + 0.5, rng.random(300)
    expected = X - step[:, None] * (LX - theta[None, :] * mass[:, None] * X)
    jacobi_update(X, LX, theta, mass, step)
    np.testing.assert_allclose(X, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(_gram(X, mass), X.T @ (mass[:, None] * X), rtol=1e-12, atol=1e-12)
    # float32 blocks stay float32 (the fast mode's sweeps), at float32's precision
    X32 = X.astype(np.float32)
    AX32 = csr_times_dense(A, X32)
    assert AX32.dtype == np.float32
    np.testing.assert_allclose(AX32, A @ X, rtol=1e-5, atol=1e-5)
    expected32 = X - step[:, None] * (AX32 - theta[None, :] * mass[:, None] * X)
    jacobi_update(X32, AX32, theta, mass, step)
    assert X32.dtype == np.float32
    np.testing.assert_allclose(X32, expected32, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("method", ["spcl", "pcdl", "robust"])
def test_jacobi_radius_bounds_the_spectrum_of_the_jacobi_step(method):
    """ρ(D⁻¹L) from a few Lanczos steps: never below the true radius (an underestimate
    would let the fast mode's sweeps amplify the top of the spectrum), never above
    Gershgorin's bound, and within 10 % of the truth."""
    if method == "robust":
        pytest.importorskip("robust_laplacian")
    import scipy.linalg as sla

    from pcshape.solvers import jacobi_radius

    cloud = sphere(1500, seed=2) * [1.0, 0.6, 0.35]
    L = pcshape.laplacian(cloud, method=method).stiffness.toarray()
    d = np.diag(L)
    if np.array_equal(L, L.T):
        # D⁻¹L is similar to the symmetric D^-½ L D^-½: its exact spectrum at a twentieth of
        # the dense non-symmetric solve's time (35 s of the suite's quick loop for 3 cases)
        s = 1 / np.sqrt(d)
        true = float(sla.eigvalsh(L * s[:, None] * s[None, :])[-1])
    else:  # the PCDL
        true = float(np.max(np.real(sla.eigvals(L / d[:, None]))))
    gershgorin = float((np.abs(L).sum(axis=1) / d).max())
    r = jacobi_radius(sp.csr_matrix(L))
    assert true * (1 - 1e-9) <= r <= gershgorin * (1 + 1e-12)
    assert r <= 1.1 * true


def test_own_triangular_solves_match_cholmod():
    from pcshape.solvers import Factor, have_cholmod

    if not have_cholmod():
        pytest.skip("scikit-sparse (CHOLMOD) not installed")
    from sksparse import cholmod

    op = pcshape.laplacian(sphere(2000, seed=6), method="robust")
    A = sp.csc_matrix(op.stiffness + 1e-2 * sp.diags(op.mass))
    f = Factor(A, "cholmod", own_solves=True)
    assert hasattr(f, "_L")  # the compiled solves are in use
    reference = cholmod.cholesky(A)
    b = np.random.default_rng(1).standard_normal((2000, 20))  # wide: the compiled solves
    np.testing.assert_allclose(f.solve(b), reference(b), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(f.solve(b[:, :3]), reference(b[:, :3]), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(f.solve(b[:, 0]), reference(b[:, 0]), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(A @ f.solve(b), b, rtol=1e-8, atol=1e-10)


def test_cholmod_blas_is_named():
    from pcshape.solvers import Factor, cholmod_blas, have_cholmod

    kind = cholmod_blas()
    if not have_cholmod():
        assert kind == "none"
        return
    assert isinstance(kind, str) and kind not in ("", "none")
    A = sp.csc_matrix(sp.diags(np.arange(1.0, 301.0)))
    f = Factor(A, "cholmod")
    assert f.blas == kind
    # the compiled solves by default only behind the reference BLAS
    assert hasattr(f, "_L") == (kind == "reference")
    np.testing.assert_allclose(f.solve(np.ones((300, 16))), 1.0 / np.arange(1.0, 301.0)[:, None]
                               * np.ones((1, 16)), rtol=1e-12)


def test_block_krylov_restarts_on_an_exhausted_krylov_space():
    # L = diag of 4 distinct values, each 50 times: a block of 8 spans an invariant subspace
    # after 4 blocks holding 8 copies of each value, so the method must restart with fresh
    # blocks (orthogonalised in full, no lagged second pass owed) until the 24 smallest
    # (all λ = 1) are in, and not stop at the first 24 converged pairs (8 each of 1, 2, 3)
    from pcshape.solvers import block_krylov

    n = 200
    diag = np.repeat([1.0, 2.0, 3.0, 4.0], 50)
    mass = np.random.default_rng(2).uniform(0.5, 2.0, n)
    L = sp.diags(diag * mass)  # L φ = λ M φ has the eigenvalues of diag
    sigma = -0.5
    A = sp.csc_matrix(L - sigma * sp.diags(mass))

    def solve(b):
        return sp.linalg.spsolve(A, b).reshape(b.shape)

    vals, vecs, info = block_krylov(solve, mass, 24, sigma=sigma, block=8, tol=1e-10)
    np.testing.assert_allclose(vals, 1.0, rtol=1e-9)
    gram = vecs.T @ (mass[:, None] * vecs)
    np.testing.assert_allclose(gram, np.eye(24), atol=1e-9)
    residual = L @ vecs - (mass[:, None] * vecs) * vals[None, :]
    assert np.abs(residual).max() < 1e-8


def test_load_names_what_is_wrong(tmp_path):
    with pytest.raises(InputError, match="no such eigensystem file"):
        Eigensystem.load(tmp_path / "missing.npz")
    garbage, plain = tmp_path / "garbage.npz", tmp_path / "plain.npy"
    garbage.write_bytes(b"not a zip archive at all")
    np.save(plain, np.zeros(3))
    for path in (garbage, plain):
        with pytest.raises(InputError, match=r"not a pcshape eigensystem file \(an .npz"):
            Eigensystem.load(path)


def test_a_lone_zero_mode_is_recognised_as_zero():
    # k = 1 on a connected cloud: the one eigenvalue is round-off (~1e-13), and a threshold
    # relative to the largest computed eigenvalue would call it non-zero (t = 0.1/λ_1 ~ 1e11)
    import pcshape
    from pcshape.signatures import nonzero_modes

    op = pcshape.spcl(pcshape.datasets.fused_spheres(600, seed=4))
    one = eigensystem(op, k=1)
    assert one.params["zero_tol"] > 0 and abs(one.values[0]) < one.params["zero_tol"]
    assert len(nonzero_modes(one)) == 0
    with pytest.raises(InputError, match="eigenvalue.s. of the eigensystem are zero"):
        pcshape.hks_times(one, 3)
    ten = eigensystem(op, k=10)
    assert nonzero_modes(ten).tolist() == list(range(1, 10))


def test_cached_eigensystems_of_older_versions_get_the_zero_tolerance(tmp_path):
    import pcshape

    op = pcshape.spcl(pcshape.datasets.fused_spheres(600, seed=4))
    first = eigensystem(op, k=1, cache=tmp_path)
    (path,) = tmp_path.glob("eig-*.npz")
    # rewrite the cache file as an older version wrote it: no zero_tol in its parameters
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    params = json.loads(str(arrays["params"]))
    params.pop("zero_tol")
    arrays["params"] = np.array(json.dumps(params))
    np.savez(path, **arrays)
    again = eigensystem(op, k=1, cache=tmp_path)
    assert again.params["zero_tol"] == pytest.approx(first.params["zero_tol"])
    with pytest.raises(InputError, match="are zero"):
        pcshape.hks_times(again, 3)


# --- arguments (session 11's hostile-argument battery) ---------------------------------

_BAD_OPTIONS = [
    ({"backend": "cholmd"}, "backend"), ({"backend": None}, "backend"), ({"backend": 3}, "backend"),
    ({"solver": "x"}, "solver"), ({"method": None}, "method"),
    ({"sigma": True}, "sigma"), ({"sigma": 1e300}, "sigma"), ({"sigma": 0.0}, "sigma"),
    ({"sigma": "a"}, "sigma"), ({"tol": True}, "tol"), ({"tol": 1e300}, "tol"),
    ({"tol": -1.0}, "tol"), ({"ncv": "abc"}, "ncv"), ({"ncv": -5}, "ncv"), ({"ncv": True}, "ncv"),
    ({"ncv": 2.5}, "ncv"), ({"converge": True}, "converge"), ({"converge": [1]}, "converge"),
    ({"converge": np.nan}, "converge"), ({"converge": np.inf}, "converge"),
    ({"progress": 5}, "progress"), ({"fast_options": [1]}, "fast_options"),
    ({"seed": -1}, "seed"),
    ({"method": "fast", "fast_options": {"n_sub": -1}}, "n_sub"),
    ({"method": "fast", "fast_options": {"sweeps": "a"}}, "sweeps"),
    ({"method": "fast", "fast_options": {"extra": np.inf}}, "extra"),
    ({"method": "fast", "fast_options": {"omega": 0.0}}, "omega"),
    ({"method": "fast", "fast_options": {"sub_tol": 2.0}}, "sub_tol"),
    ({"method": "fast", "fast_options": {"smoothing_steps": 0}}, "smoothing_steps"),
]


@pytest.mark.parametrize("n", [10, 1000])  # the dense path (n <= 600) and the iterative one
@pytest.mark.parametrize("kwargs, name", _BAD_OPTIONS)
def test_every_option_is_checked_whatever_the_path(n, kwargs, name):
    # the dense path ignored backend='cholmd', sigma=True, ncv=-5 that n=3000 refused (or took)
    with pytest.raises((ValueError, TypeError), match=name):
        eigensystem((path_operator(n), np.ones(n)), **{"k": 5, **kwargs})


def test_numpy_scalar_options_give_the_same_eigensystem():
    op = (path_operator(1000), np.ones(1000))
    ref = eigensystem(op, k=8, sigma=-0.01, ncv=40, converge=6, tol=1e-9)
    same = eigensystem(op, k=np.int64(8), sigma=np.float64(-0.01), ncv=np.int64(40),
                       converge=np.int32(6), tol=np.float64(1e-9), seed=np.int64(0))
    np.testing.assert_array_equal(ref.values, same.values)
    np.testing.assert_array_equal(ref.vectors, same.vectors)
    assert eigensystem(op, k=8, sigma=np.float32(-0.01)).k == 8


@pytest.mark.parametrize("k", [None, [1], {}, np.nan, np.inf, 1j, True, 2.5, 0, 21])
def test_truncated_k_is_checked(k):
    e = eigensystem((path_operator(30), np.ones(30)), k=20)
    with pytest.raises(ValueError, match="k must be an integer in 1..20"):
        e.truncated(k)  # None, NaN, inf, a list died in int() with their own messages
    assert e.truncated(np.int64(3)).k == 3 and e.truncated(3.0).k == 3


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sigma", [0.0, 1.0, True, 1e300, np.inf, -np.inf, np.nan, "a", None, 1j,
                                   -1e300])
def test_shift_invert_refuses_a_bad_shift_at_once(sigma):
    # 0, 1, True, 1e300 and inf hung in the shift-moving loop (0 stayed 0, a positive one
    # grew; one run survived SIGTERM for 7 minutes); -inf gave NaN eigenvalues, -1e300 drowns
    # every eigenvalue in round-off
    from pcshape.solvers import shift_invert

    with pytest.raises(ValueError, match="sigma"):
        shift_invert(path_operator(50), np.ones(50), 5, sigma=sigma)


def test_a_tiny_shift_reaches_the_floor_in_few_factorisations(monkeypatch):
    # sigma = -1e-300 moved down by factors of 4: ~500 factorisations on its way
    from pcshape import solvers

    built = []
    real = solvers.Factor

    def counting(*args, **kwargs):
        built.append(1)
        return real(*args, **kwargs)

    op = pcshape.spcl(pcshape.datasets.sphere(600, seed=0))
    ref = np.sort(solvers.shift_invert(op.stiffness, op.mass, 6, sigma=-0.01)[0])
    monkeypatch.setattr(solvers, "Factor", counting)
    vals, _, info = solvers.shift_invert(op.stiffness, op.mass, 6, sigma=-1e-300)
    assert info["sigma_moved_from"] == -1e-300 and len(built) <= 10
    np.testing.assert_allclose(np.sort(vals)[1:], ref[1:], rtol=1e-9)


def _solver_calls():
    from pcshape import solvers as S

    L, m = path_operator(50), np.ones(50)
    pts = sphere(60)
    return [
        ("shift_invert mass length", lambda: S.shift_invert(L, m[:-1], 5, sigma=-0.1), "mass"),
        ("shift_invert k >= n", lambda: S.shift_invert(L, m, 50, sigma=-0.1), "k=50 must be < n"),
        *[(f"shift_invert {kw}", lambda kw=kw: S.shift_invert(L, m, **{"k": 5, "sigma": -0.1, **kw}),
           next(iter(kw)))
          for kw in ({"k": 2.5}, {"tol": 1e300}, {"tol": True}, {"ncv": -5}, {"ncv": "a"},
                     {"backend": "cholmd"}, {"block": 2.5}, {"seed": -1}, {"maxiter": 0},
                     {"converge": True}, {"progress": 5}, {"solver": "x"})],
        *[(f"dense_eigh k={k!r}", lambda k=k: S.dense_eigh(L, m, k), "k")
          for k in ("a", None, [1], np.nan, 0, 1j, True, 2.5, np.inf, 10**9)],
        ("dense_eigh mass length", lambda: S.dense_eigh(L, m[:-1], 3), "mass"),
        ("dense_eigh mass < 0", lambda: S.dense_eigh(L, -m, 3), "mass"),
        ("dense_eigh non-square", lambda: S.dense_eigh(L[:, :-1], m, 3), "square"),
        *[(f"interpolation_matrix neighbors={v!r}",
           lambda v=v: S.interpolation_matrix(pts, pts, neighbors=v), "neighbors")
          for v in ("a", None, [1], np.nan, 0, 1j, True, 2.5, np.inf)],
        ("interpolation_matrix (n, 2)", lambda: S.interpolation_matrix(pts, pts[:, :2]), "target"),
        *[(f"jacobi_radius steps={v!r}", lambda v=v: S.jacobi_radius(L, steps=v), "steps")
          for v in ("a", None, [1], np.nan, 0, 1j, True, 2.5, np.inf)],
        *[(f"voxel_subsample n_target={v!r}", lambda v=v: S.voxel_subsample(pts, v), "n_target")
          for v in ("a", None, [1], 0, 1j, True, 2.5, np.nan, np.inf, -1)],
        ("voxel_subsample NaN points", lambda: S.voxel_subsample(np.full((50, 3), np.nan), 10),
         "NaN"),
        ("voxel_subsample (n, 2)", lambda: S.voxel_subsample(pts[:, :2], 10), r"\(n, 3\)"),
        ("default_shift mass length", lambda: S.default_shift(L, m[:-1]), "mass"),
        ("Factor non-square", lambda: S.Factor(L[:, :-1]), "square"),
        ("Factor backend", lambda: S.Factor(L + sp.eye(50), "cholmd"), "backend"),
        ("block_krylov solve", lambda: S.block_krylov(5, m, 5, sigma=-0.1), "solve must be"),
        ("block_krylov k", lambda: S.block_krylov(lambda b: b, m, 2.5, sigma=-0.1), "k must be"),
    ]


@pytest.mark.parametrize("label, call, match", _solver_calls(), ids=lambda x: x
                         if isinstance(x, str) else "")
def test_solver_arguments_are_checked_by_name(label, call, match):
    with pytest.raises((ValueError, TypeError), match=match):
        call()


def test_solvers_take_numpy_scalars():
    from pcshape import solvers as S

    L, m = path_operator(300), np.ones(300)
    ref = S.shift_invert(L, m, 4, sigma=-0.01)[0]
    np.testing.assert_array_equal(S.shift_invert(L, m, np.int64(4), sigma=np.float64(-0.01),
                                                 tol=np.float64(1e-9), seed=np.int64(0))[0], ref)
    pts = sphere(500)
    assert np.array_equal(S.voxel_subsample(pts, np.int64(100)), S.voxel_subsample(pts, 100))
    assert S.interpolation_matrix(pts, pts, neighbors=np.int32(3)).nnz == 3 * 500
    assert S.jacobi_radius(L, steps=np.int64(10)) == S.jacobi_radius(L, steps=10)
    np.testing.assert_array_equal(S.dense_eigh(L, m, np.int64(3))[0], S.dense_eigh(L, m, 3)[0])


def test_cholmod_without_scikit_sparse_says_how_to_install_it(monkeypatch):
    # a bare ValueError before, naming no package to install
    import scipy.sparse as sp

    import pcshape.solvers as solvers
    from pcshape.errors import MissingDependency

    monkeypatch.setattr(solvers, "_cholmod_module", lambda: None)
    with pytest.raises(MissingDependency, match=r"pip install 'scikit-sparse<0\.5'"):
        solvers.Factor(sp.identity(4, format="csc"), backend="cholmod")


# ------------------------------------------------ FIFOs and non-files where a file should be
def _run_with_timeout(code: str, cwd) -> "subprocess.CompletedProcess[str]":
    """Run ``code`` in a fresh interpreter: a FIFO that blocks must fail the test, not hang it."""
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True,
                          text=True, timeout=60)


def test_load_refuses_a_fifo(tmp_path):
    import os

    os.mkfifo(tmp_path / "f.npz")
    done = _run_with_timeout(
        "import pcshape\ntry:\n    pcshape.Eigensystem.load('f.npz')\n"
        "except pcshape.InputError as e:\n    print('REFUSED', e)\n", tmp_path)
    assert "REFUSED f.npz: not a regular file" in done.stdout, done.stderr


def test_a_fifo_in_the_cache_is_a_bad_entry_recomputed(tmp_path):
    import os

    n = 300
    op = (path_operator(n), np.linspace(1, 2, n))
    eigensystem(op, k=6, cache=tmp_path / "c")
    (entry,) = (tmp_path / "c").glob("eig-*.npz")
    entry.unlink()
    os.mkfifo(entry)
    code = ("import warnings, numpy as np, scipy.sparse as sp\n"
            "from pcshape.spectrum import eigensystem\n"
            f"n = {n}\nmain = np.full(n, 2.0); main[[0, -1]] = 1.0\n"
            "L = sp.diags([main, -np.ones(n - 1), -np.ones(n - 1)], [0, 1, -1], format='csr')\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    e = eigensystem((L, np.linspace(1, 2, n)), k=6, cache='c')\n"
            "print(len(e.values), [str(x.message) for x in w])\n")
    done = _run_with_timeout(code, tmp_path)
    assert done.stdout.startswith("6 ") and "bad cache file" in done.stdout, done.stderr
    assert "not a regular file" in done.stdout
    Eigensystem.load(entry)  # replaced by a good file


def test_cache_option_naming_a_file_is_refused_up_front(tmp_path, capsys, monkeypatch):
    from pcshape import datasets
    from pcshape.cli import main

    cloud = tmp_path / "s.xyz"
    np.savetxt(cloud, datasets.sphere(200).points)
    (tmp_path / "cf").write_text("")
    assert main(["hks", str(cloud), "-k", "5", "-o", str(tmp_path / "a.ply"),
                 "--cache", str(tmp_path / "cf"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"pcshape: error: --cache: {tmp_path / 'cf'} exists and is not a folder; "
                   "the eigensystem cache is a folder: name another one, or move the file away")
    assert not (tmp_path / "a.ply").exists()
    monkeypatch.setenv("PCSHAPE_CACHE", str(tmp_path / "cf"))
    assert main(["hks", str(cloud), "-k", "5", "-o", str(tmp_path / "a.ply"), "-q"]) == 2
    assert "PCSHAPE_CACHE=" in capsys.readouterr().err


# ---- session 15 (sigaudit, docsrun): params round trip, ~ in the cache, truncated, fast k=1 ----

def test_save_load_gives_back_equal_params(tmp_path):
    # before: json.dumps(default=str) made tuples lists (info["checks_at"] from k = 150 on)
    # and NumPy scalars and arrays strings ('3', '[0 1 2]', '0.5')
    params = {"n": np.int64(3), "f": np.float32(0.5), "b": np.bool_(True), "t": (424, 159),
              "nested": {"t": ((1, 2), [3, (4,)]), "x": 1.5, "s": "a", "none": None},
              "a": np.arange(3), "m": np.eye(2, dtype=np.float32)}
    e = Eigensystem(np.array([0.0, 1.0]), np.eye(3)[:, :2], np.ones(3), params)
    e.save(tmp_path / "p.npz")
    back = Eigensystem.load(tmp_path / "p.npz").params
    assert type(back["n"]) is int and back["n"] == 3
    assert type(back["f"]) is float and back["f"] == 0.5
    assert back["b"] is True
    assert back["t"] == (424, 159) and back["nested"] == params["nested"]
    assert back["a"].dtype == params["a"].dtype
    np.testing.assert_array_equal(back["a"], params["a"])
    assert back["m"].dtype == np.float32 and back["m"].shape == (2, 2)
    np.testing.assert_array_equal(back["m"], params["m"])


def test_cached_block_krylov_params_equal_the_fresh_ones(tmp_path):
    # k >= 150 (block Krylov): info["checks_at"] is a tuple; the cache handed back a list
    n = 1800
    op = (path_operator(n), np.ones(n))
    fresh = eigensystem(op, k=150, cache=tmp_path)
    cached = eigensystem(op, k=150, cache=tmp_path)
    assert isinstance(fresh.params["info"]["checks_at"][0], tuple)  # [(400, 150)]
    assert cached.params == fresh.params


def test_cache_folder_expands_the_home_directory(tmp_path, monkeypatch):
    # docs/spectrum.md's cache="~/.cache/pcshape" made a literal ./~ folder
    home, cwd = tmp_path / "home", tmp_path / "cwd"
    home.mkdir()
    cwd.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(cwd)
    n = 700
    op = (path_operator(n), np.ones(n))
    eigensystem(op, k=5, cache="~/.cache/pcshape")
    monkeypatch.setenv("PCSHAPE_CACHE", "~/envcache")
    eigensystem(op, k=6)
    assert list(cwd.iterdir()) == []
    assert len(list((home / ".cache" / "pcshape").glob("eig-*.npz"))) == 1
    assert len(list((home / "envcache").glob("eig-*.npz"))) == 1


def test_truncated_updates_k():
    e = Eigensystem(np.arange(4.0), np.eye(5)[:, :4], np.ones(5), {"k": 4, "tol": 1e-9})
    t = e.truncated(2)
    assert t.params["k"] == 2 and t.params["tol"] == 1e-9 and e.params["k"] == 4


def test_fast_mode_with_k_1_neither_warns_nor_falls_back():
    # before: the lone zero mode (θ = 1e-16) was the residual's floor: "relative residual up
    # to 9681397.69 > 0.5", solved exactly instead, on every k = 1 solve
    op = pcshape.spcl(sphere(1500, seed=2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        e = eigensystem(op, k=1, method="fast")
    info = e.params["info"]
    assert info["solver"] == "fast-subspace" and "fast_fallback" not in info
    assert info["relative_residual_max"] < 0.5 and abs(e.values[0]) < e.params["zero_tol"]


def test_a_huge_ncv_is_named_in_the_refusal():
    """The memory guard's hint said "ask for fewer eigenpairs (k)" where the Lanczos basis
    asked for (ncv) was what did not fit."""
    from pcshape import datasets
    from pcshape.errors import MemoryBudgetError

    op = pcshape.spcl(datasets.sphere(1000, seed=0))
    with pytest.raises(MemoryBudgetError, match=r"smaller Lanczos basis \(ncv=1000000000000\)"):
        eigensystem(op, 10, ncv=10 ** 12)
