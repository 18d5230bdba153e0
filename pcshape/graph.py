"""Neighbour graphs on point clouds, read off the Laplace operator.

The paper (section "From Mesh Clustering to Point Cloud Clustering") treats the SPCL as a
weighted adjacency graph: the ν largest affinities ``-Ŵ_ij`` of a row play the part of a
mesh vertex's one-ring (ν = 10 "seems to give good results"). :func:`neighbor_graph`
exposes that graph on its own, so that other tools (ToMATo, connected components,
ring neighbourhoods) can run on the very same graph as the segmentation.
"""
from __future__ import annotations

import contextlib
import warnings
import weakref
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from ._numba import njit

from ._args import expect, is_real, per_point

GraphKind = Literal["spcl", "knn"]


@dataclass(frozen=True, eq=False)
class DistinctPoints:
    """An operator's coinciding points grouped into one (see :func:`distinct_points`).

    ``op`` is the operator on the distinct points, ``group`` (n,) the distinct point each
    original point is, ``first`` (g,) the first original point of each group.
    """

    op: Any
    group: np.ndarray
    first: np.ndarray

    def top(self, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each group's highest value of ``f`` and the member holding it (lowest index on ties)."""
        n, g = len(self.group), len(self.first)
        top = np.full(g, -np.inf)
        np.maximum.at(top, self.group, f)
        holder = np.full(g, n, dtype=np.int64)
        np.minimum.at(holder, self.group, np.where(f == top[self.group], np.arange(n), n))
        return top, holder


# one view per operator object: graphs, edges and curvature all ask for it
_VIEWS: "weakref.WeakKeyDictionary[Any, Any]" = weakref.WeakKeyDictionary()
_NO_DUPLICATES = object()


def distinct_points(op: Any) -> DistinctPoints | None:
    """The operator on its distinct points when some of its points coincide, else None.

    The SPCL and the PCDL give coinciding points (:func:`~pcshape.operator.local.duplicate_groups`)
    one shared local geometry, split its area between them and keep them out of each other's
    neighbour lists; other operators may list a copy as a neighbour. What reads the rows or
    the neighbour lists (graphs, rings, normal comparisons) would see a copy as a separate
    point, so it works on this reduced operator instead: stiffness Pᵀ Ŵ P and mass Pᵀ m over
    the groups (P the 0/1 membership matrix), which for exact duplicates is the operator of
    the cloud without them (rows still sum to zero), and k-nearest lists of the distinct
    points. Computed once per operator object.
    """
    params = getattr(op, "params", None) or {}
    if params.get("distinct_view"):
        return None
    if getattr(op, "method", None) == "spcl" and not params.get("duplicates_merged"):
        return None  # the SPCL records the duplicates it merged
    try:
        cached = _VIEWS.get(op)
    except TypeError:  # an operator-like object that cannot be weakly referenced
        cached = None
    if cached is not None:
        return None if cached is _NO_DUPLICATES else cached
    view = _distinct_view(op, params)
    with contextlib.suppress(TypeError):
        _VIEWS[op] = _NO_DUPLICATES if view is None else view
    return view


def _distinct_view(op: Any, params: dict) -> DistinctPoints | None:
    from dataclasses import replace

    from .operator.local import duplicate_groups, knn

    pts = np.asarray(op.points, dtype=np.float64)
    group, first, _ = duplicate_groups(pts)
    if len(first) == len(group):
        return None
    n, g = len(group), len(first)
    member = sp.csr_matrix((np.ones(n), (np.arange(n), group)), shape=(n, g))
    stiffness = sp.csr_matrix(member.T @ sp.csr_matrix(op.stiffness) @ member)
    stiffness.sort_indices()
    nbr = np.asarray(op.neighbors, dtype=np.int64)
    if getattr(op, "method", None) in ("spcl", "pcdl"):
        neighbors = group[nbr[first]]  # built on the distinct points already
    else:  # lists that may hold copies: the distinct points' own k nearest
        neighbors = knn(pts[first], int(min(nbr.shape[1], g - 1)))[0]
    view = replace(op, points=pts[first], stiffness=stiffness,
                   mass=np.bincount(group, weights=op.mass, minlength=g),
                   areas=np.bincount(group, weights=op.areas, minlength=g),
                   normals=np.asarray(op.normals)[first], neighbors=neighbors,
                   params={**params, "distinct_view": True})
    return DistinctPoints(op=view, group=group, first=first)


@njit(cache=True)
def _top_kernel(indptr, indices, data, nu):
    n = len(indptr) - 1
    keep = np.zeros(len(data), dtype=np.bool_)
    for i in range(n):
        lo, hi = indptr[i], indptr[i + 1]
        if hi - lo == 0:
            continue
        # stable sort by decreasing weight: ties keep the lower column (indices are sorted)
        order = np.argsort(-data[lo:hi], kind="mergesort")
        taken = 0
        for o in order:
            if taken >= nu:
                break
            if data[lo + o] > 0:
                keep[lo + o] = True
                taken += 1
    return keep


def _top_per_row(w: sp.csr_matrix, nu: int) -> sp.csr_matrix:
    """Keep the ``nu`` largest positive entries of every row of ``w`` (ties: lower column first)."""
    w = sp.csr_matrix(w)
    w.sum_duplicates()
    w.sort_indices()
    n = w.shape[0]
    keep = _top_kernel(w.indptr.astype(np.int64), w.indices.astype(np.int64),
                       w.data.astype(np.float64), int(nu))
    rows = np.repeat(np.arange(n), np.diff(w.indptr))
    return sp.csr_matrix((w.data[keep], (rows[keep], w.indices[keep])), shape=(n, n))


def neighbor_graph(op: Any, nu: int = 10, kind: GraphKind = "spcl", *,
                   weighted: bool = False) -> sp.csr_matrix:
    """The symmetric neighbour graph of Algorithm 1 as a sparse adjacency matrix.

    Parameters
    ----------
    op : LaplaceOperator
        The operator; ``kind="spcl"`` reads its affinities ``-Ŵ_ij`` (any operator with
        non-negative off-diagonal affinities works, e.g. ``method="robust"``);
        ``kind="knn"`` reads ``op.points`` (and ``op.neighbors`` when wide enough).
    nu : int
        ν: neighbours kept per point (the paper's ν = 10, "approximately the one-ring").
    kind : {"spcl", "knn"}
        ``"spcl"``: the ν largest affinities of each row of the operator;
        ``"knn"``: the ν nearest neighbours in space.
    weighted : bool
        If true, an edge carries its affinity (``"spcl"``, the larger of ``-Ŵ_ij`` and
        ``-Ŵ_ji``) or its Euclidean length (``"knn"``); otherwise every edge is 1.

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        Symmetric (an edge exists when either endpoint chose the other), zero diagonal,
        sorted indices.
    """
    expect(op, "operator", "neighbor_graph", "op")
    from ._args import count

    nu = count(nu, "nu")
    twins = distinct_points(op)
    if twins is not None:
        # the graph of the distinct points on their first members, and every other member
        # tied to its first (coinciding points are each other's nearest neighbours)
        g = neighbor_graph(twins.op, nu, kind, weighted=weighted).tocoo()
        n, first, group = len(twins.group), twins.first, twins.group
        member = np.nonzero(first[group] != np.arange(n))[0]
        tie = 1.0 if not weighted else (float(g.data.max()) if kind == "spcl" and g.nnz
                                        else 1e-300)
        rows = np.concatenate([first[g.row], member, first[group[member]]])
        cols = np.concatenate([first[g.col], first[group[member]], member])
        data = np.concatenate([g.data, np.full(2 * len(member), tie)])
        a = sp.csr_matrix((data, (rows, cols)), shape=(n, n))
        a.sort_indices()
        return a
    pts = np.asarray(op.points, dtype=np.float64)
    n = len(pts)
    if kind == "spcl":
        w = -sp.csr_matrix(op.stiffness, dtype=np.float64)
        w.setdiag(0)
        w.eliminate_zeros()
        a = _top_per_row(w, nu)
    elif kind == "knn":
        nbrs = getattr(op, "neighbors", None)
        k = min(nu, n - 1)
        if nbrs is not None and np.ndim(nbrs) == 2 and nbrs.shape[1] >= k:
            idx = np.asarray(nbrs[:, :k], dtype=np.int64)
            dist = np.linalg.norm(pts[idx] - pts[:, None, :], axis=2)
        else:
            from .operator.local import knn

            idx, dist = knn(pts, k)
        rows = np.repeat(np.arange(n), idx.shape[1])
        # tiny floor so that duplicate points (distance 0) still make an edge
        a = sp.csr_matrix((np.maximum(dist.ravel(), 1e-300), (rows, idx.ravel())), shape=(n, n))
        a.setdiag(0)
        a.eliminate_zeros()
    else:
        raise ValueError(f"unknown neighbour graph kind {kind!r}; choose 'spcl' or 'knn'")
    a = a.maximum(a.T).tocsr()
    a.sort_indices()
    if not weighted:
        a.data[:] = 1.0
    return a


def _knn_length_graph(nbr: np.ndarray, pts: np.ndarray, keep: np.ndarray | None = None,
                      edge_ok: np.ndarray | None = None) -> sp.csr_matrix:
    """The symmetric kNN graph with Euclidean edge lengths.

    ``keep`` restricts it to those points; ``edge_ok`` (one flag per entry of ``nbr``,
    row-major) drops the other graph edges.
    """
    n, k = nbr.shape
    rows = np.repeat(np.arange(n), k)
    cols = nbr.ravel()
    ok = np.ones(len(rows), dtype=bool) if edge_ok is None else np.asarray(edge_ok).ravel()
    if keep is not None:
        ok = ok & keep[rows] & keep[cols]
    rows, cols = rows[ok], cols[ok]
    w = np.maximum(np.linalg.norm(pts[rows] - pts[cols], axis=1), 1e-300)
    g = sp.csr_matrix((w, (rows, cols)), shape=(n, n))
    return g.maximum(g.T).tocsr()


def _nearest_seed(graph: sp.csr_matrix, seeds: np.ndarray, n: int) -> np.ndarray:
    """For each point, the position in ``seeds`` of its graph-nearest seed (-1 when none is
    reachable): one multi-source Dijkstra."""
    from scipy.sparse.csgraph import dijkstra

    nearest = np.full(n, -1, dtype=np.int64)
    if len(seeds) == 0:
        return nearest
    _, _, src = dijkstra(graph, directed=False, indices=seeds, min_only=True,
                         return_predecessors=True)
    index_of = np.full(n, -1, dtype=np.int64)
    index_of[seeds] = np.arange(len(seeds))
    ok = src >= 0
    nearest[ok] = index_of[src[ok]]
    return nearest


def _nearest_seed_labels(graph: sp.csr_matrix, seeds: np.ndarray, seed_labels: np.ndarray,
                         n: int) -> np.ndarray:
    """Each point takes the label of its graph-nearest seed (-1 when none is reachable)."""
    nearest = _nearest_seed(graph, seeds, n)
    return np.where(nearest >= 0, np.asarray(seed_labels)[np.maximum(nearest, 0)],
                    -1).astype(np.int64)


def propagate_labels(op: Any, samples: np.ndarray, sample_labels: np.ndarray) -> np.ndarray:
    """Carry labels from ``samples`` to every point through the operator's neighbour graph.

    Each point takes the label of the sample nearest to it along the k-nearest-neighbour graph
    (multi-source Dijkstra with Euclidean edge lengths), so labels do not jump across thin gaps
    the way a plain nearest-sample rule would. Points in a graph component without a sample
    fall back to the Euclidean nearest sample.

    Parameters
    ----------
    op : LaplaceOperator
        Its ``points`` and ``neighbors`` (the kNN lists) give the graph.
    samples : (m,) int
        Indices of the labelled points.
    sample_labels : (m,) int
        Their labels.

    Returns
    -------
    (n,) int64 array
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(op.points, dtype=np.float64)
    samples = np.asarray(samples, dtype=np.int64)
    sample_labels = np.asarray(sample_labels, dtype=np.int64)
    graph = _knn_length_graph(np.asarray(op.neighbors, dtype=np.int64), pts)
    # reached-ness from the search itself: a sample may carry the label -1 (a dropped
    # segment), and its points must keep it, not take a label across a gap
    nearest = _nearest_seed(graph, samples, len(pts))
    unreached = nearest < 0
    if unreached.any() and len(samples):
        _, nearest[unreached] = cKDTree(pts[samples]).query(pts[unreached])
    labels = np.full(len(pts), -1, dtype=np.int64)
    found = nearest >= 0
    labels[found] = sample_labels[nearest[found]]
    return labels


def knn_component_sizes(points: np.ndarray, k: int) -> np.ndarray:
    """Sizes of the connected components of the symmetrised k-nearest-neighbour graph.

    Computed on the distinct points (copies join their position's component), as the
    operator and the spacing are: 25 copies of each of a cube's 8 corners filled every
    corner's k nearest with its own copies, 8 "components" for one cube. ``pcshape info``
    reports these; the operator's own components come from its kernel's reach.

    Parameters
    ----------
    points : (n, 3) array
    k : int
        Neighbours per point (clamped to the distinct points available).

    Returns
    -------
    (n_components,) int64 array
        Points per component (copies counted), in component order.
    """
    group, idx, _ = distinct_knn(points, k)
    return component_sizes(group, idx, idx < len(idx))


def distinct_knn(points: np.ndarray, k: int, *,
                 exact: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The k-nearest-neighbour table of the distinct points: ``(group, idx, dist)``, each
    point's duplicate group (:func:`~pcshape.operator.local.duplicate_groups`, which takes
    ``exact``) and the groups' neighbour indices and distances (k clamped to the distinct
    points available; the KD-tree's "no neighbour" is index ``len(idx)`` at distance inf)."""
    from .operator.local import duplicate_groups, knn

    points = np.asarray(points, dtype=np.float64)
    group, first, _ = duplicate_groups(points, exact=exact)
    distinct = points[first]
    n = len(distinct)
    if n > 1 and k >= 1:
        idx, dist = knn(distinct, min(int(k), n - 1))
    else:
        idx, dist = np.zeros((n, 0), dtype=np.int64), np.zeros((n, 0))
    return group, idx, dist


def component_sizes(group: np.ndarray, idx: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Points per connected component (copies counted, in component order) of the graph
    with the edges ``idx[keep]`` of :func:`distinct_knn`'s table, symmetrised."""
    from scipy.sparse.csgraph import connected_components

    n = len(idx)
    rows = np.broadcast_to(np.arange(n)[:, None], idx.shape)[keep]
    graph = sp.csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, idx[keep])), shape=(n, n))
    n_comp, labels = connected_components(graph, directed=True, connection="weak")
    return np.bincount(labels[group], minlength=n_comp).astype(np.int64)


def neighbor_lists(graph: sp.csr_matrix) -> list[np.ndarray]:
    """Each row's neighbours as a list of index arrays (the form GUDHI's ToMATo takes)."""
    g = sp.csr_matrix(graph)
    return [g.indices[g.indptr[i]:g.indptr[i + 1]] for i in range(g.shape[0])]


# Ring neighbourhoods and local maxima (heat-walk / curvature work) live below.


@dataclass(frozen=True, eq=False)
class Rings:
    """Estimated mesh-like ring neighbourhoods of one point (indices, ascending, self excluded).

    ``one`` ⊂ ``two`` ⊂ ``six`` approximate the 1-, 2- and 6-ring of the point in a good mesh
    through the cloud (paper, Section "Feature Points and Feature Vectors" and "From Mesh
    Clustering to Point Cloud Clustering").
    """

    one: np.ndarray
    two: np.ndarray
    six: np.ndarray


RingMethod = Literal["delaunay", "kmeans"]
# points triangulated around a point for its rings: a hexagonal 3-ring (6 + 12 + 18), i.e. the
# estimated 2-ring and the ring that closes it (measurements: docs/heatwalk.md, "Rings")
LOCAL_POINTS = 36
KMEANS_ITER = 50  # Lloyd iterations of the 1-D k-means (rings and curvature classes)


def _row(w: sp.csr_matrix, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Off-diagonal entries of row i of the stiffness with a negative value (an affinity)."""
    lo, hi = w.indptr[i], w.indptr[i + 1]
    cols, vals = w.indices[lo:hi], w.data[lo:hi]
    keep = (cols != i) & (vals < 0)
    return cols[keep], vals[keep]


def _kmeans_1d(values: np.ndarray, k: int) -> np.ndarray:
    """Labels of a 1-D k-means: SciPy's kmeans2, 50 Lloyd iterations from centres at the
    quantiles ``(j + ½) / k`` (deterministic: no random restarts, same answer every time).
    An empty class keeps its centre and labels nothing; SciPy's warning about it is dropped,
    as it says nothing a caller could act on. Used for the rings' 3 classes (sextiles) and
    the curvature classes; :func:`_kmeans_row` is the rings' compiled copy."""
    from scipy.cluster.vq import kmeans2

    v = np.asarray(values).reshape(-1, 1)
    init = np.quantile(values, (np.arange(k) + 0.5) / k).reshape(-1, 1)
    from ._concurrency import filters_lock

    # catch_warnings saves and restores the process's filters: under pcshape's one lock, so
    # that two threads' blocks never overlap and leave each other's "ignore" behind
    with filters_lock(), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="One of the clusters is empty")
        _, lab = kmeans2(v, init, minit="matrix", iter=KMEANS_ITER)
    return lab.astype(np.int64)


def _kmeans_rings(cols: np.ndarray, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's rule: k-means (3 clusters) on a row's values; largest values = 1-ring."""
    if len(cols) < 3:
        return cols, cols
    lab = _kmeans_1d(vals, 3)
    cent = np.array([vals[lab == c].mean() if (lab == c).any() else -np.inf for c in range(3)])
    order = np.argsort(-cent)
    one = cols[lab == order[0]]
    two = cols[(lab == order[0]) | (lab == order[1])]
    return one, two


def _tangent_coords(points: np.ndarray, center: np.ndarray, normal: np.ndarray) -> np.ndarray:
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    d = points - center
    return np.column_stack([d @ u, d @ v])


def _delaunay_rings(op: Any, i: int, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """1- and 2-ring of i in the Delaunay triangulation of its neighbourhood's projection.

    The same local triangulation the SPCL builds its areas from (paper, Section "Construction
    of the PCDL/Matrix"): the neighbourhood projected into i's tangent plane and triangulated;
    i's neighbours in it are the estimated 1-ring, those within two triangle edges the 2-ring.
    """
    from scipy.spatial import Delaunay, QhullError

    pts = op.points
    nbr = np.asarray(op.neighbors)
    cand = np.unique(np.concatenate([cols, nbr[i], nbr[nbr[i]].ravel()]))
    cand = cand[cand != i]
    # the nearest LOCAL_POINTS only: enough for rings up to 2 and their boundary, while farther
    # points, projected onto a tangent plane they no longer lie near, distort the triangulation
    cand = cand[np.argsort(np.linalg.norm(pts[cand] - pts[i], axis=1), kind="stable")[:LOCAL_POINTS]]
    local = np.concatenate([[i], cand])
    normal = np.asarray(op.normals[i], dtype=np.float64)
    xy = _tangent_coords(pts[local], pts[i], normal / max(np.linalg.norm(normal), 1e-300))
    try:
        tri = Delaunay(xy)
    except (QhullError, ValueError):  # degenerate (collinear) neighbourhood
        return np.sort(nbr[i][:6]), np.sort(cand)
    ptr, ind = tri.vertex_neighbor_vertices
    first = ind[ptr[0]:ptr[1]]
    second = np.concatenate([first] + [ind[ptr[j]:ptr[j + 1]] for j in first])
    second = second[second != 0]
    return np.sort(local[first]), np.sort(local[np.unique(second)])


def ring_neighborhoods(op: Any, i: int, *, method: RingMethod = "delaunay") -> Rings:
    """Estimated 1-, 2- and 6-ring of point ``i`` from the Laplace operator.

    Parameters
    ----------
    op : LaplaceOperator
    i : int
        The point.
    method : {"delaunay", "kmeans"}
        ``"kmeans"``: the paper's rule, k-means with 3 clusters on the values of the SPCL row
        of ``i`` (largest values the 1-ring, the two largest clusters the 2-ring).
        ``"delaunay"`` (default): the rings of ``i`` in the Delaunay triangulation of its
        neighbourhood projected into its tangent plane. Measured against the true rings of
        mesh vertices (``docs/heatwalk.md``, section "Rings"), the k-means rule reaches a mean
        1-ring Jaccard index of about 0.5 and the triangulation about 0.75.

    Returns
    -------
    Rings
        ``six`` is the support of the operator's row (the paper: the SPCL's ε-ball holds
        the 6-ring) joined with ``two``, so that ``one`` ⊂ ``two`` ⊂ ``six``; ``one`` and
        ``two`` as above. With ``"kmeans"`` the 2-ring lies in the row and ``six`` is the
        row's support; with ``"delaunay"`` the 2-ring can reach neighbours outside the row,
        and ``six`` is then larger (fused_spheres(2000), SPCL: 274 of the 2000 points, by
        up to 5 points; point 7: 69 points, its row 65).
    """
    expect(op, "operator", "ring_neighborhoods", "op")
    w = sp.csr_matrix(op.stiffness)
    n = w.shape[0]
    if not is_real(i) or not np.isfinite(i) or int(i) != i:
        # 2.5 and True were truncated to a point index
        raise ValueError(f"i must be an integer point index, got {i!r}")
    i = int(i)
    if not 0 <= i < n:
        raise IndexError(f"point {i} out of range for {n} points")
    twins = distinct_points(op)
    if twins is not None:
        # the rings of i's group among the distinct points, as their first members; the
        # points coinciding with i are in none of its rings
        r = ring_neighborhoods(twins.op, int(twins.group[i]), method=method)
        return Rings(*(np.sort(twins.first[x]) for x in (r.one, r.two, r.six)))
    return _rings(op, w, i, method)


def _rings(op: Any, w: sp.csr_matrix, i: int, method: str) -> Rings:
    cols, vals = _row(w, i)
    vals = -vals  # affinities -Ŵ_ij > 0
    if method == "kmeans":
        one, two = _kmeans_rings(cols, vals)
    elif method == "delaunay":
        one, two = _delaunay_rings(op, i, cols)
    else:
        raise ValueError(f"unknown ring method {method!r}; choose 'delaunay' or 'kmeans'")
    six = np.union1d(cols, two)
    return Rings(one=np.asarray(np.sort(one), np.int64), two=np.asarray(np.sort(two), np.int64),
                 six=np.asarray(six, np.int64))


@njit(cache=True)
def _delaunay_screen(indptr, indices, data, nbr, pts, normals, f, local_points):
    """False for the points that certainly are no maximum of their Delaunay ring.

    Builds each point's neighbourhood exactly as :func:`_delaunay_rings` does (the
    ``local_points`` nearest of the row, the k nearest neighbours and theirs) and projects it
    into the tangent plane. An edge i–j whose closed diametral disc holds no other point
    (a Gabriel edge, with a relative margin of 1e-9 against round-off) is an edge of every
    Delaunay triangulation of those points, so j is in i's 1-ring and in every larger ring:
    if j beats i (larger value, or equal value and lower index) i is no maximum. Points with
    too few or collinear neighbours, or a neighbour on top of them in the projection (where
    SciPy falls back or drops points), stay candidates.
    """
    n = len(indptr) - 1
    k = nbr.shape[1]
    out = np.ones(n, dtype=np.bool_)
    for i in range(n):
        lo, hi = indptr[i], indptr[i + 1]
        buf = np.empty(hi - lo + k + k * k, dtype=np.int64)
        m = 0
        for e in range(lo, hi):
            if indices[e] != i and data[e] < 0:
                buf[m] = indices[e]
                m += 1
        for a in range(k):
            buf[m] = nbr[i, a]
            m += 1
            for b in range(k):
                buf[m] = nbr[nbr[i, a], b]
                m += 1
        srt = np.sort(buf[:m])
        cand = np.empty(m, dtype=np.int64)
        nc = 0
        for c in range(m):
            if srt[c] != i and (c == 0 or srt[c] != srt[c - 1]):
                cand[nc] = srt[c]
                nc += 1
        cand = cand[:nc]
        if nc < 2:
            continue
        d2 = np.empty(nc)
        for c in range(nc):
            # the same distances as the exact path sorts by, so that ties fall alike
            dx = pts[cand[c], 0] - pts[i, 0]
            dy = pts[cand[c], 1] - pts[i, 1]
            dz = pts[cand[c], 2] - pts[i, 2]
            d2[c] = np.sqrt(dx * dx + dy * dy + dz * dz)
        order = np.argsort(d2, kind="mergesort")[:local_points]
        local = cand[order]
        m = len(local)
        nn = max(np.sqrt(normals[i, 0] ** 2 + normals[i, 1] ** 2 + normals[i, 2] ** 2), 1e-300)
        nrm = np.empty(3)
        for a in range(3):
            nrm[a] = normals[i, a] / nn
        # any orthonormal basis of the plane: the test below is invariant under rotations
        u = np.empty(3)
        if abs(nrm[0]) < 0.9:  # n × (1, 0, 0)
            u[0], u[1], u[2] = 0.0, nrm[2], -nrm[1]
        else:  # n × (0, 1, 0)
            u[0], u[1], u[2] = -nrm[2], 0.0, nrm[0]
        un = np.sqrt(u[0] ** 2 + u[1] ** 2 + u[2] ** 2)
        for a in range(3):
            u[a] /= un
        v = np.empty(3)
        v[0] = nrm[1] * u[2] - nrm[2] * u[1]
        v[1] = nrm[2] * u[0] - nrm[0] * u[2]
        v[2] = nrm[0] * u[1] - nrm[1] * u[0]
        xy = np.empty((m, 2))
        scale = 0.0
        for c in range(m):
            dx = pts[local[c], 0] - pts[i, 0]
            dy = pts[local[c], 1] - pts[i, 1]
            dz = pts[local[c], 2] - pts[i, 2]
            xy[c, 0] = dx * u[0] + dy * u[1] + dz * u[2]
            xy[c, 1] = dx * v[0] + dy * v[1] + dz * v[2]
            scale = max(scale, xy[c, 0] ** 2 + xy[c, 1] ** 2)
        if scale == 0.0:
            continue
        # collinear (SciPy's fallback) or a point on top of i: leave to the exact path
        sxx, syy, sxy = 0.0, 0.0, 0.0
        for c in range(m):
            sxx += xy[c, 0] * xy[c, 0]
            syy += xy[c, 1] * xy[c, 1]
            sxy += xy[c, 0] * xy[c, 1]
        tr, det = sxx + syy, sxx * syy - sxy * sxy
        if det <= 1e-10 * tr * tr:
            continue
        # two points (i included) closer than 1e-6 of the neighbourhood's radius: Qhull may
        # merge them, and then drops one from the triangulation; leave to the exact path
        near = False
        tiny = 1e-12 * scale
        for c in range(m):
            if xy[c, 0] ** 2 + xy[c, 1] ** 2 <= tiny:
                near = True
                break
            for q in range(c):
                if (xy[c, 0] - xy[q, 0]) ** 2 + (xy[c, 1] - xy[q, 1]) ** 2 <= tiny:
                    near = True
                    break
            if near:
                break
        if near:
            continue
        for c in range(m):
            j = local[c]
            if not (f[j] > f[i] or (f[j] == f[i] and j < i)):
                continue
            mx, my = 0.5 * xy[c, 0], 0.5 * xy[c, 1]
            r2 = mx * mx + my * my
            empty = True
            for q in range(m):
                if q == c:
                    continue
                dq = (xy[q, 0] - mx) ** 2 + (xy[q, 1] - my) ** 2
                # the absolute term is Qhull's precision: a circle through i, j and two more
                # points that far from cocircular may be triangulated either way
                if dq <= r2 * (1.0 + 1e-9) + 1e-12 * scale:
                    empty = False
                    break
            if empty:
                out[i] = False
                break
    return out


# a k-means decision closer than this (× the row's largest affinity) to a tie is left to SciPy
KMEANS_TIE = 1e-9


@njit(cache=True)
def _kmeans_row(vals, pick, tol):  # pragma: no cover - compiled
    """:func:`_kmeans_rings` on one row without SciPy: (certain, member of the ring).

    The same Lloyd iterations as ``kmeans2(v, sextiles, minit="matrix", iter=50)``: squared
    distances with the first nearest centre, centres as sequential sums over the row's order,
    an empty cluster's centre left in place; it stops at a fixed point, where the labels of
    every later iteration are the same. Its decisions are those of SciPy's run unless one is
    within ``tol`` of a tie (a value about as near two centres, two cluster means that the
    ring's choice depends on about equal: rounding may then decide), which returns
    ``certain=False``. ``pick``: 1 the top cluster, 2 the top two.
    """
    m = len(vals)
    s = np.sort(vals)
    codes = np.empty(3)
    for c in range(3):
        h = (1.0 / 6.0, 0.5, 5.0 / 6.0)[c] * (m - 1)
        lo = int(np.floor(h))
        hi = min(lo + 1, m - 1)
        codes[c] = s[lo] + (s[hi] - s[lo]) * (h - lo)
    lab = np.empty(m, dtype=np.int64)
    prev = np.full(m, -1, dtype=np.int64)
    member = np.zeros(m, dtype=np.bool_)
    for it in range(KMEANS_ITER):
        same = True
        for a in range(m):
            x = vals[a]
            best, bd = 0, np.inf
            for c in range(3):
                d = x - codes[c]
                d = d * d
                if d < bd:
                    best, bd = c, d
            ab = abs(x - codes[best])
            for c in range(3):
                if c != best and abs(abs(x - codes[c]) - ab) <= tol:
                    return False, member
            lab[a] = best
            same = same and best == prev[a]
        if same or it == KMEANS_ITER - 1:
            break
        sums = np.zeros(3)
        cnt = np.zeros(3)
        for a in range(m):
            sums[lab[a]] += vals[a]
            cnt[lab[a]] += 1.0
        for c in range(3):
            if cnt[c] > 0:
                codes[c] = sums[c] / cnt[c]
        prev[:] = lab
    sums = np.zeros(3)
    cnt = np.zeros(3)
    for a in range(m):
        sums[lab[a]] += vals[a]
        cnt[lab[a]] += 1.0
    # the rings' order of the clusters: by mean value, empty clusters last
    if pick == 1:
        top = -1
        for c in range(3):
            if cnt[c] > 0 and (top < 0 or sums[c] / cnt[c] > sums[top] / cnt[top]):
                top = c
        for c in range(3):
            if c != top and cnt[c] > 0 and sums[c] / cnt[c] >= sums[top] / cnt[top] - tol:
                return False, member
        for a in range(m):
            member[a] = lab[a] == top
        return True, member
    bottom = -1
    nonempty = 0
    for c in range(3):
        if cnt[c] > 0:
            nonempty += 1
            if bottom < 0 or sums[c] / cnt[c] < sums[bottom] / cnt[bottom]:
                bottom = c
    if nonempty < 3:  # the top two hold every value
        member[:] = True
        return True, member
    for c in range(3):
        if c != bottom and sums[c] / cnt[c] <= sums[bottom] / cnt[bottom] + tol:
            return False, member
    for a in range(m):
        member[a] = lab[a] != bottom
    return True, member


@njit(cache=True)
def _kmeans_screen(indptr, indices, data, f, pick, rel_tol):  # pragma: no cover - compiled
    """Per point of ``local_maxima(method="kmeans")``: 0 no maximum, 1 a maximum, 2 left to
    the SciPy path (a k-means decision within ``rel_tol`` of a tie, see :func:`_kmeans_row`).

    A row of fewer than 3 affinities is its own 1- and 2-ring, and the 6-ring is the row
    whatever the clusters (the 2-ring is part of it), so neither needs the k-means.
    """
    n = len(indptr) - 1
    out = np.full(n, 2, dtype=np.int8)
    for i in range(n):
        lo, hi = indptr[i], indptr[i + 1]
        m = 0
        for e in range(lo, hi):
            if indices[e] != i and data[e] < 0:
                m += 1
        cols = np.empty(m, dtype=np.int64)
        vals = np.empty(m)
        m = 0
        for e in range(lo, hi):
            if indices[e] != i and data[e] < 0:
                cols[m] = indices[e]
                vals[m] = -data[e]
                m += 1
        if m >= 3 and pick != 6:
            certain, member = _kmeans_row(vals, pick, rel_tol * vals.max())
            if not certain:
                continue
        else:
            member = np.ones(m, dtype=np.bool_)
        top = 1
        for a in range(m):
            j = cols[a]
            if member[a] and not (f[i] > f[j] or (f[i] == f[j] and i < j)):
                top = 0
                break
        out[i] = top
    return out


def local_maxima(op: Any, f: Any, rings: int = 2, *, method: RingMethod = "delaunay"
                 ) -> np.ndarray:
    """Feature points of a signature: points maximal within their estimated ring.

    Parameters
    ----------
    op : LaplaceOperator
    f : (n,) array
        The signature (e.g. one HKS column).
    rings : {1, 2, 6}
        Which estimated ring a point must dominate (the HKS paper: the 2-ring).
    method : {"delaunay", "kmeans"}
        See :func:`ring_neighborhoods`.

    Returns
    -------
    (m,) int64
        Indices of the points with ``f[i] > f[j]`` for every j of their ring (ties go to
        the lower index), in decreasing order of ``f``.
    """
    expect(op, "operator", "local_maxima", "op")
    f = per_point(f, "f")
    n = op.stiffness.shape[0]
    if len(f) != n:
        raise ValueError(f"f has {len(f)} values for {n} points")
    if rings not in (1, 2, 6):
        raise ValueError(f"rings must be 1, 2 or 6, got {rings}")
    if method not in ("delaunay", "kmeans"):
        raise ValueError(f"unknown ring method {method!r}; choose 'delaunay' or 'kmeans'")
    pick = {1: "one", 2: "two", 6: "six"}[rings]
    bad = np.isnan(f) | (f == np.inf)  # -inf is a usable mask: such points are never maxima
    if bad.any():
        raise ValueError(f"f has {int(bad.sum())} NaN or +inf value(s)")
    twins = distinct_points(op)
    if twins is not None:
        # a group of coinciding points is one point, with its highest value; the member
        # holding that value stands for it
        top, holder = twins.top(f)
        return holder[local_maxima(twins.op, top, rings, method=method)]
    w = sp.csr_matrix(op.stiffness)
    if method == "delaunay":
        # a point that loses to a certain Delaunay neighbour loses to its ring: only the rest
        # (a few per cent of a smooth signature's points) need the SciPy triangulation
        candidates = np.nonzero(_delaunay_screen(
            w.indptr.astype(np.int64), w.indices.astype(np.int64), w.data,
            np.ascontiguousarray(op.neighbors, dtype=np.int64),
            np.ascontiguousarray(op.points, dtype=np.float64),
            np.ascontiguousarray(op.normals, dtype=np.float64), f, LOCAL_POINTS))[0]
        out = []
    elif w.dtype != np.float64:  # SciPy's k-means would run in that precision: all exact
        candidates, out = np.arange(n), []
    else:
        # the 1-D k-means of every row compiled, the same decisions as SciPy's; the rows
        # where one is within rounding of a tie take the SciPy path
        status = _kmeans_screen(w.indptr.astype(np.int64), w.indices.astype(np.int64), w.data,
                                f, int(rings), KMEANS_TIE)
        candidates = np.nonzero(status == 2)[0]
        out = np.nonzero(status == 1)[0].tolist()
    for i in candidates.tolist():
        ring = getattr(_rings(op, w, i, method), pick)
        if ring.size == 0:
            out.append(i)
            continue
        fr = f[ring]
        if ((f[i] > fr) | ((f[i] == fr) & (i < ring))).all():
            out.append(i)
    out = np.sort(np.asarray(out, dtype=np.int64))  # ties of f: the lower index first
    return out[np.argsort(-f[out], kind="stable")]
