"""Neighbour graphs on point clouds, read off the Laplace operator.

The paper (section "From Mesh Clustering to Point Cloud Clustering") treats the SPCL as a
weighted adjacency graph: the ν largest affinities ``-Ŵ_ij`` of a row play the part of a
mesh vertex's one-ring (ν = 10 "seems to give good results"). :func:`neighbor_graph`
exposes that graph on its own, so that other tools (ToMATo, connected components,
ring neighbourhoods) can run on the very same graph as the segmentation.
"""
from __future__ import annotations

from typing import Any, Literal

import numpy as np
import scipy.sparse as sp

GraphKind = Literal["spcl", "knn"]


def _top_per_row(w: sp.csr_matrix, nu: int) -> sp.csr_matrix:
    """Keep the ``nu`` largest positive entries of every row of ``w`` (ties: lower column first)."""
    w = sp.csr_matrix(w)
    w.sum_duplicates()
    n = w.shape[0]
    rows = np.repeat(np.arange(n), np.diff(w.indptr))
    cols, vals = w.indices, w.data
    positive = vals > 0
    rows, cols, vals = rows[positive], cols[positive], vals[positive]
    # sort each row by decreasing weight, then rank within the row
    order = np.lexsort((cols, -vals, rows))
    rows, cols, vals = rows[order], cols[order], vals[order]
    starts = np.searchsorted(rows, np.arange(n))
    rank = np.arange(len(rows)) - starts[rows]
    keep = rank < nu
    return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, n))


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
    nu = int(nu)
    if nu < 1:
        raise ValueError(f"nu must be >= 1, got {nu}")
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


def neighbor_lists(graph: sp.csr_matrix) -> list[np.ndarray]:
    """Each row's neighbours as a list of index arrays (the form GUDHI's ToMATo takes)."""
    g = sp.csr_matrix(graph)
    return [g.indices[g.indptr[i]:g.indptr[i + 1]] for i in range(g.shape[0])]


# Ring neighbourhoods and local maxima (heat-walk / curvature work) live below.
