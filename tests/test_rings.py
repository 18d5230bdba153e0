"""Mesh-like ring neighbourhoods and local maxima (pcshape.graph)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import pcshape
from pcshape import datasets
from pcshape.graph import local_maxima, ring_neighborhoods

from _meshgt import DATA


def mesh_rings(faces: np.ndarray, n: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    a = ((a + a.T) > 0).astype(np.float64).tocsr()
    a2 = ((a @ a + a) > 0).astype(np.float64).tocsr()
    a2.setdiag(0)
    a2.eliminate_zeros()
    return a, a2


def jaccard(a, b) -> float:
    a, b = set(np.asarray(a).tolist()), set(np.asarray(b).tolist())
    return len(a & b) / max(1, len(a | b))


def mean_jaccards(name: str, method: str, m: int = 300) -> tuple[float, float]:
    path = DATA / "models" / name
    if not path.exists():
        pytest.skip(f"{path} not available")
    mesh = pcshape.read_mesh(path)
    n = len(mesh.vertices)
    a1, a2 = mesh_rings(np.asarray(mesh.faces), n)
    op = pcshape.laplacian(mesh.vertices, method="spcl")
    pick = np.random.default_rng(0).choice(n, m, replace=False)
    j1, j2 = [], []
    for i in pick:
        r = ring_neighborhoods(op, int(i), method=method)
        j1.append(jaccard(r.one, a1.indices[a1.indptr[i]:a1.indptr[i + 1]]))
        j2.append(jaccard(r.two, a2.indices[a2.indptr[i]:a2.indptr[i + 1]]))
    return float(np.mean(j1)), float(np.mean(j2))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bunny.off", "fertility.off"])
def test_rings_match_mesh_rings(name):
    one, two = mean_jaccards(name, "delaunay")
    k_one, k_two = mean_jaccards(name, "kmeans")
    print(f"{name}: mean Jaccard 1-ring {one:.3f}, 2-ring {two:.3f} (delaunay); "
          f"{k_one:.3f}, {k_two:.3f} (paper's k-means)")
    assert one >= 0.5 and two >= 0.5
    assert one > k_one  # the reason for the default


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    "bunny.off",
    pytest.param("fertility.off", marks=pytest.mark.xfail(
        strict=True, reason="not met by the paper's rule: k-means on the SPCL row's values "
        "gives a 1-ring Jaccard of 0.474 on fertility (0.505 on bunny); the exact 1-D k-means "
        "optimum gives 0.442, k-means on log values 0.293 (docs/heatwalk.md, 'Rings'); the "
        "default Delaunay rings give 0.775")),
])
def test_paper_kmeans_rings_reach_half_the_one_ring(name):
    """The issue's check read for the paper's own rule, ``method="kmeans"``."""
    k_one, _ = mean_jaccards(name, "kmeans")
    assert k_one >= 0.5


@pytest.fixture(scope="module")
def sphere_op():
    return pcshape.laplacian(datasets.fibonacci_sphere(n=1500).points, method="spcl")


@pytest.mark.parametrize("method", ["delaunay", "kmeans"])
def test_rings_are_nested_and_local(sphere_op, method):
    op = sphere_op
    for i in (0, 100, 1000):
        r = ring_neighborhoods(op, i, method=method)
        assert set(r.one) <= set(r.two) <= set(r.six) and i not in set(r.six)
        assert 3 <= len(r.one) <= 12 and len(r.two) > len(r.one)
        d = np.linalg.norm(op.points - op.points[i], axis=1)
        assert d[r.one].max() < d[r.two].max() + 1e-12
        assert d[r.two].max() <= d[r.six].max() + 1e-12


def test_six_is_the_row_support_joined_with_two():
    # the docstring said "six is the support of the operator's row"; with the Delaunay rings
    # it is that and the 2-ring (point 7 of fused_spheres(2000): 69 points, its row 65)
    op = pcshape.laplacian(datasets.load("fused_spheres", n=2000), method="spcl")
    w = sp.csr_matrix(op.stiffness)
    for i in (0, 7, 100):
        row = w.indices[w.indptr[i]:w.indptr[i + 1]]
        row = row[row != i]
        r = ring_neighborhoods(op, i)
        assert np.array_equal(r.six, np.union1d(row, r.two))
        assert np.array_equal(ring_neighborhoods(op, i, method="kmeans").six, np.sort(row))
    assert len(ring_neighborhoods(op, 7).six) > len(w.indices[w.indptr[7]:w.indptr[8]]) - 1


def test_fibonacci_sphere_rings_are_hexagonal(sphere_op):
    sizes = [len(ring_neighborhoods(sphere_op, i).one) for i in range(0, 1500, 50)]
    assert 5.5 <= np.mean(sizes) <= 6.5


def test_local_maxima_of_height():
    op = pcshape.laplacian(datasets.fibonacci_sphere(n=600).points, method="spcl")
    top = local_maxima(op, op.points[:, 2])
    # the height on a sphere has one maximum: the north pole
    assert len(top) == 1 and op.points[top[0], 2] == op.points[:, 2].max()
    # two bumps -> two maxima, listed by decreasing value
    f = np.exp(-8 * np.linalg.norm(op.points - [0, 0, 1], axis=1) ** 2) + \
        0.5 * np.exp(-8 * np.linalg.norm(op.points - [0, 0, -1], axis=1) ** 2)
    m = local_maxima(op, f)
    assert len(m) == 2 and f[m[0]] > f[m[1]]


@pytest.mark.parametrize("name", ["torus", "grid"])
def test_local_maxima_screen_changes_nothing(name):
    # the compiled screen only skips points that lose to a certain Delaunay neighbour: the
    # maxima are those of the ring test run on every point (a grid: cocircular neighbours)
    cloud = datasets.torus(1200, seed=1) if name == "torus" else datasets.square_grid(30)
    op = pcshape.laplacian(cloud.points, method="spcl")
    rng = np.random.default_rng(2)
    all_rings = [ring_neighborhoods(op, i) for i in range(len(cloud))]
    for f in (rng.random(len(cloud)), np.round(4 * op.points[:, 0]), op.points[:, 1] ** 2):
        for rings, pick in ((1, "one"), (2, "two"), (6, "six")):
            every = [i for i, r in enumerate(all_rings)
                     if all(f[i] > f[j] or (f[i] == f[j] and i < j) for j in getattr(r, pick))]
            got = local_maxima(op, f, rings=rings)
            assert sorted(got.tolist()) == every


def test_local_maxima_arguments(sphere_op):
    with pytest.raises(ValueError, match="rings"):
        local_maxima(sphere_op, np.zeros(1500), rings=3)
    with pytest.raises(ValueError, match="values"):
        local_maxima(sphere_op, np.zeros(3))
    with pytest.raises(ValueError, match="method"):
        ring_neighborhoods(sphere_op, 0, method="nope")
    with pytest.raises(IndexError):
        ring_neighborhoods(sphere_op, 1500)
    for not_an_index in (2.5, True, "3", float("nan")):   # 2.5 and True were truncated
        with pytest.raises(ValueError, match="integer point index"):
            ring_neighborhoods(sphere_op, not_an_index)
    assert ring_neighborhoods(sphere_op, np.int64(3)).one.size > 0
    assert ring_neighborhoods(sphere_op, 3.0).one.size > 0


@pytest.mark.parametrize("case", ["near_duplicate", "near_cocircular"])
def test_local_maxima_screen_is_exact_near_degenerate_neighbourhoods(case):
    # Qhull merges points closer than its precision and may triangulate an almost cocircular
    # quadruple either way: the screen must then leave the point to the exact test
    # (counterexamples of the first screen, found in review)
    rng = np.random.default_rng(0)
    for trial in range(4):
        xy = rng.uniform(-1, 1, (300, 2))
        o = np.array([0.01, 0.02])
        if case == "near_duplicate":
            xy[0], xy[1] = o, o + [1e-4, 0]
            xy[2] = xy[1] + [10 ** rng.uniform(-14, -12), 0]
        else:
            r, d = 10 ** rng.uniform(-5, -3.5), 10 ** rng.uniform(-13, -11.5)
            th = rng.uniform(0, 2 * np.pi)
            c = np.array([np.cos(th), np.sin(th)]) * r
            perp = np.array([-c[1], c[0]]) / r
            xy[:4] = [o, o + 2 * c, o + c + perp * (r + d), o + c - perp * (r + d)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            op = pcshape.laplacian(np.column_stack([xy, np.zeros(300)]), method="spcl")
        f = np.zeros(300)
        f[0], f[1] = 1.0, 2.0
        all_rings = [ring_neighborhoods(op, i) for i in range(300)]
        for rings, pick in ((1, "one"), (2, "two")):
            every = [i for i, r_ in enumerate(all_rings)
                     if all(f[i] > f[j] or (f[i] == f[j] and i < j) for j in getattr(r_, pick))]
            assert sorted(local_maxima(op, f, rings=rings).tolist()) == every


def _reference_kmeans_rings(op):
    """The rings of ``method="kmeans"`` as local_maxima computed them before the compiled
    k-means (one SciPy kmeans2 per point: 230 s on a 50,000-point torus), kept as the
    reference: (one, two, six) per point."""
    from scipy.cluster.vq import kmeans2

    w = sp.csr_matrix(op.stiffness)
    out = []
    for i in range(w.shape[0]):
        lo, hi = w.indptr[i], w.indptr[i + 1]
        cols, vals = w.indices[lo:hi], w.data[lo:hi]
        keep = (cols != i) & (vals < 0)
        cols, vals = cols[keep], -vals[keep]
        if len(cols) < 3:
            out.append((cols, cols, cols))
            continue
        init = np.quantile(vals, [1 / 6, 1 / 2, 5 / 6]).reshape(-1, 1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, lab = kmeans2(vals.reshape(-1, 1), init, minit="matrix", iter=50)
        cent = np.array([vals[lab == c].mean() if (lab == c).any() else -np.inf
                         for c in range(3)])
        order = np.argsort(-cent)
        two = cols[(lab == order[0]) | (lab == order[1])]
        out.append((cols[lab == order[0]], two, np.union1d(cols, two)))
    return out


def _reference_maxima(all_rings, f, rings):
    pick = {1: 0, 2: 1, 6: 2}[rings]
    out = []
    for i, r in enumerate(all_rings):
        ring = r[pick]
        if ring.size == 0 or ((f[i] > f[ring]) | ((f[i] == f[ring]) & (i < ring))).all():
            out.append(i)
    out = np.asarray(out, dtype=np.int64)
    return out[np.argsort(-f[out], kind="stable")]


@pytest.fixture(scope="module")
def kmeans_clouds():
    clouds = {"torus": datasets.torus(400, seed=1).points, "grid": datasets.square_grid(15).points,
              "noisy sphere": datasets.sphere(n=250).with_noise(0.05).points}
    ops = {k: pcshape.laplacian(p, method="spcl") for k, p in clouds.items()}
    return {k: (op, _reference_kmeans_rings(op)) for k, op in ops.items()}


def test_kmeans_local_maxima_match_the_per_point_scipy_rule(kmeans_clouds):
    # the compiled k-means decides each point as SciPy's kmeans2 did
    for op, all_rings in kmeans_clouds.values():
        n = len(all_rings)
        for i in range(0, n, 20):   # the rings themselves: the k-means shared with curvature
            r = ring_neighborhoods(op, i, method="kmeans")
            want = all_rings[i]
            assert all(np.array_equal(a, np.sort(b)) for a, b in zip((r.one, r.two, r.six), want))
        rng = np.random.default_rng(2)
        for f in (rng.random(n), np.round(4 * op.points[:, 0]), op.points[:, 1] ** 2):
            for rings in (1, 2, 6):
                got = local_maxima(op, f, rings=rings, method="kmeans")
                assert np.array_equal(got, _reference_maxima(all_rings, f, rings))


def test_kmeans_local_maxima_mix_the_scipy_path_in(kmeans_clouds, monkeypatch):
    # a wide tie margin sends part of the points to the SciPy path, as near-ties are
    import pcshape.graph as graph

    monkeypatch.setattr(graph, "KMEANS_TIE", 1e-4)
    op, all_rings = kmeans_clouds["torus"]
    w = sp.csr_matrix(op.stiffness)
    f = np.round(4 * op.points[:, 0])   # ties of f: the order of equal values is checked too
    for rings in (1, 2):
        status = graph._kmeans_screen(w.indptr.astype(np.int64), w.indices.astype(np.int64),
                                      w.data, f, rings, 1e-4)
        assert 0 < (status == 2).sum() < 0.6 * len(f)
        got = local_maxima(op, f, rings=rings, method="kmeans")
        assert np.array_equal(got, _reference_maxima(all_rings, f, rings))


def test_kmeans_local_maxima_run_scipy_on_near_ties_only(kmeans_clouds, monkeypatch):
    import pcshape.graph as graph

    calls = []
    real = graph._kmeans_rings
    monkeypatch.setattr(graph, "_kmeans_rings", lambda c, v: calls.append(1) or real(c, v))
    op, _ = kmeans_clouds["torus"]
    f = np.random.default_rng(0).random(len(op.points))
    for rings in (1, 2, 6):
        local_maxima(op, f, rings=rings, method="kmeans")
    assert len(calls) <= 0.01 * 3 * len(op.points)   # was one kmeans2 per point and ring


def test_compiled_kmeans_row_is_scipy_s_or_says_it_is_unsure():
    # rows built to sit near ties: values an ulp apart, repeated tenths, a clump 1e-12 wide
    from scipy.cluster.vq import kmeans2

    from pcshape.graph import _kmeans_row

    rng = np.random.default_rng(0)
    unsure = 0
    for t in range(600):
        m = int(rng.integers(3, 50))
        v = [rng.random(m), 1 + rng.integers(0, 3, m) * 2.0 ** -52,
             0.1 * rng.integers(1, 4, m),
             np.concatenate([rng.random(m // 2), 0.5 + 1e-12 * rng.random(m - m // 2)])][t % 4]
        init = np.quantile(v, [1 / 6, 1 / 2, 5 / 6]).reshape(-1, 1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, lab = kmeans2(v.reshape(-1, 1), init, minit="matrix", iter=50)
        cent = np.array([v[lab == c].mean() if (lab == c).any() else -np.inf for c in range(3)])
        order = np.argsort(-cent)
        for pick, want in ((1, lab == order[0]), (2, (lab == order[0]) | (lab == order[1]))):
            sure, member = _kmeans_row(v, pick, 1e-9 * v.max())
            unsure += not sure
            assert not sure or np.array_equal(member, want)
    assert 0 < unsure < 600   # both ways taken
