"""The fast paths of the operator's per-point kernels (pcshape/operator/local.py, issue 6)
against the plain algorithms they replace: same answers, to the bit where the code says so."""
from __future__ import annotations

import heapq

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import cKDTree

from pcshape import datasets
from pcshape.operator.local import knn, orient_normals, radius_kernel_matrix


def _grid(m: int) -> np.ndarray:
    g = np.linspace(0.0, 1.0, m)
    gx, gy = np.meshgrid(g, g)
    return np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]


def _clouds():
    sphere = datasets.sphere(6000, seed=3).points
    rng = np.random.default_rng(1)
    yield "sphere", sphere
    yield "grid (ties everywhere)", _grid(60)
    yield "duplicates", np.r_[sphere, sphere[:400]]
    yield "dense blob + sparse shell", np.r_[0.01 * rng.normal(size=(3000, 3)), sphere[:1000]]
    yield "far outlier", np.r_[sphere, [[1e6, 0.0, 0.0]]]


@pytest.mark.parametrize("name,x", list(_clouds()), ids=lambda v: v if isinstance(v, str) else "")
def test_knn_is_the_kd_tree_answer_to_the_bit(name, x, monkeypatch):
    """The cell-grid kNN must give cKDTree's rows exactly: the same distances, and the same
    neighbours but that points at equal distance come in the lexicographic order of their
    coordinates, also where a tie straddles the k-th place (which of them the tree keeps
    follows the row order)."""
    from pcshape.operator import local

    k = 24
    # these clouds are below the size the grid starts at: lower it, and check it served
    monkeypatch.setattr(local, "GRID_KNN_MIN_POINTS", 2048)
    calls = []
    grid = local._knn_grid
    monkeypatch.setattr(local, "_knn_grid", lambda *a: calls.append(1) or grid(*a))
    idx, dist = knn(x, k)
    assert calls
    np.testing.assert_array_equal((idx, dist), _reference_knn(x, k))


def _reference_knn(x: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """cKDTree's k nearest, self excluded, sorted by (distance, lexicographic rank), from a
    query wide enough to hold every tie at the k-th distance."""
    rank = {j: r for r, j in enumerate(sorted(range(len(x)), key=lambda j: tuple(x[j])))}
    wide = 3 * k
    d, i = cKDTree(x).query(x, k=wide)
    ref_i, ref_d = [], []
    for r in range(len(x)):
        row = sorted((dd, rank[j], j) for dd, j in zip(d[r], i[r]) if j != r)
        assert row[-1][0] > row[k - 1][0], "widen the reference query"
        ref_i.append([j for _, _, j in row[:k]])
        ref_d.append([dd for dd, _, _ in row[:k]])
    return np.array(ref_i), np.array(ref_d)


def _prim_heapq(normals, neighbors, kk=8):
    """The orientation as first written: heapq of (1 - |n_u·n_x|, x, u) tuples."""
    n = len(normals)
    adj = [[] for _ in range(n)]
    for i in range(n):
        for j in neighbors[i, :kk]:
            adj[i].append(int(j))
    for i in range(n):
        for j in neighbors[i, :kk]:
            adj[int(j)].append(i)
    out = normals.copy()
    visited = np.zeros(n, bool)
    comp = np.full(n, -1)
    nc = 0
    for root in range(n):
        if visited[root]:
            continue
        heap = [(0.0, root, -1)]
        while heap:
            _, u, p = heapq.heappop(heap)
            if visited[u]:
                continue
            visited[u] = True
            comp[u] = nc
            if p >= 0 and out[u] @ out[p] < 0:
                out[u] = -out[u]
            for x in adj[u]:
                if not visited[x]:
                    heapq.heappush(heap, (1.0 - abs(out[u] @ out[x]), x, u))
        nc += 1
    return out, comp, nc


def test_knn_drops_the_point_itself_when_a_copy_comes_first():
    # every point twice and some three times: the KD-tree often lists a copy before the point
    pts = datasets.sphere(1500, seed=3).points
    cloud = np.concatenate([pts, pts, pts[:200]])
    idx, dist = knn(cloud, 12)
    assert not (idx == np.arange(len(cloud))[:, None]).any()
    np.testing.assert_array_equal((idx, dist), _reference_knn(cloud, 12))


@pytest.mark.parametrize("which", ["sphere", "two blobs", "grid"])
def test_orientation_heap_matches_the_tuple_heap(which):
    rng = np.random.default_rng(5)
    if which == "sphere":
        x = datasets.sphere(1500, seed=2).points
    elif which == "two blobs":
        x = np.r_[datasets.sphere(700, seed=2).points, datasets.sphere(500, seed=4).points + 5.0]
    else:
        x = _grid(30)
    nrm = rng.normal(size=(len(x), 3))
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    if which == "grid":  # equal weights everywhere: the tie order decides the tree
        nrm = np.where(rng.random((len(x), 1)) < 0.5, 1.0, -1.0) * np.array([0.0, 0.0, 1.0])
    nb, _ = knn(x, 12)
    ref, comp, nc = _prim_heapq(nrm, nb)
    centre = np.array([x[comp == c].mean(axis=0) for c in range(nc)])
    score = np.bincount(comp, weights=np.einsum("ij,ij->i", ref, x - centre[comp]), minlength=nc)
    ref[score[comp] < 0] *= -1.0
    np.testing.assert_array_equal(orient_normals(x, nrm, nb), ref)


def test_radius_kernel_matrix_is_the_brute_force_matrix():
    """All pairs closer than R, none farther; the slope cut as documented; rows sorted,
    summing to zero; exactly symmetric."""
    x = datasets.sphere(4000, seed=7).points
    rng = np.random.default_rng(0)
    mass = rng.uniform(0.5, 1.5, len(x)) * 1e-3
    nrm = x / np.linalg.norm(x, axis=1)[:, None]
    R, t, keep = 0.12, 0.0008, 0.05
    L, deg = radius_kernel_matrix(x, mass, scale=2.0, t=t, radius=R, normals=nrm,
                                  max_slope=0.6, keep_radius=keep)
    pairs = cKDTree(x).query_pairs(R * 1.001, output_type="ndarray")
    i, j = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    e = x[j] - x[i]
    d2 = (e * e).sum(axis=1)
    slope = np.maximum(np.abs((e * nrm[i]).sum(1)), np.abs((e * nrm[j]).sum(1)))
    ok = (d2 < R * R) & ((d2 <= keep * keep) | (slope <= 0.6 * np.sqrt(d2)))
    i, j, d2 = i[ok], j[ok], d2[ok]
    W = sp.csr_matrix((2.0 * mass[i] * mass[j] * np.exp(-d2 / (4 * t)), (i, j)), shape=L.shape)
    ref = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    assert L.has_sorted_indices and L.nnz == ref.nnz
    assert np.all(np.diff(L.indices[L.indptr[0]:L.indptr[1]]) > 0)
    assert abs(L - ref).max() <= 1e-14 * abs(ref).max()
    assert (L != L.T).nnz == 0
    np.testing.assert_allclose(deg, np.asarray(W.sum(axis=1)).ravel(), rtol=1e-13)


def test_radius_kernel_matrix_with_local_bandwidth_is_the_brute_force_matrix():
    """Per-point factors ρ: each pair has t·ρ_iρ_j, the constant of that t, and the radii
    times √(ρ_iρ_j); the cell grid and the KD-tree fallback build the same matrix."""
    from pcshape.operator.local import kernel_matrix

    x = datasets.sphere(4000, seed=7).points
    rng = np.random.default_rng(1)
    mass = rng.uniform(0.5, 1.5, len(x)) * 1e-3
    rho = np.exp(0.4 * x[:, 2]) * rng.uniform(0.9, 1.1, len(x))  # 0.6 ... 1.6
    nrm = x / np.linalg.norm(x, axis=1)[:, None]
    R, t, keep = 0.12, 0.0008, 0.05
    L, deg = radius_kernel_matrix(x, mass, scale=2.0, t=t, radius=R, normals=nrm,
                                  max_slope=0.6, keep_radius=keep, rho=rho)
    pairs = cKDTree(x).query_pairs(R * rho.max() * 1.001, output_type="ndarray")
    i, j = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    e = x[j] - x[i]
    d2 = (e * e).sum(axis=1)
    f = rho[i] * rho[j]
    slope = np.maximum(np.abs((e * nrm[i]).sum(1)), np.abs((e * nrm[j]).sum(1)))
    ok = (d2 < R * R * f) & ((d2 <= keep * keep * f) | (slope <= 0.6 * np.sqrt(d2)))
    assert ok.sum() < len(ok)  # the radii do cut: pairs within R·max(ρ) are left out
    i, j, d2, f = i[ok], j[ok], d2[ok], f[ok]
    W = sp.csr_matrix((2.0 / f ** 2 * mass[i] * mass[j] * np.exp(-d2 / (4 * t * f)), (i, j)),
                      shape=L.shape)
    ref = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    assert L.nnz == ref.nnz and abs(L - ref).max() <= 1e-14 * abs(ref).max()
    assert (L != L.T).nnz == 0
    np.testing.assert_allclose(deg, np.asarray(W.sum(axis=1)).ravel(), rtol=1e-13)
    # the fallback (no slope cut): every candidate within R·max(ρ), cut per pair
    idx, dist = knn(x, 200)
    cnt = (dist < R * rho.max()).sum(axis=1)
    assert (cnt < 200).all()
    K, _ = kernel_matrix(x, mass, idx, cnt, scale=2.0, t=t, radius=R, rho=rho)
    G, _ = radius_kernel_matrix(x, mass, scale=2.0, t=t, radius=R, rho=rho)
    assert K.nnz == G.nnz and abs(K - G).max() <= 1e-14 * abs(G).max()
    # ρ ≡ 1 is the global kernel to the bit
    one, _ = radius_kernel_matrix(x, mass, scale=2.0, t=t, radius=R, normals=nrm,
                                  max_slope=0.6, keep_radius=keep, rho=np.ones(len(x)))
    plain, _ = radius_kernel_matrix(x, mass, scale=2.0, t=t, radius=R, normals=nrm,
                                    max_slope=0.6, keep_radius=keep)
    assert (one != plain).nnz == 0
