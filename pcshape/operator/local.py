"""Per-point local geometry: nearest neighbours, PCA tangent frames, local triangulations.

Heavy per-point kernels of the operator stage live here, so that speeding them up
touches one file.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def knn(points: np.ndarray, k: int, *, workers: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest neighbours of every point, self excluded, nearest first.

    Returns ``(indices (n, k) int64, distances (n, k) float64)``. ``k`` is clamped to n - 1.
    """
    n = len(points)
    k = int(min(k, n - 1))
    tree = cKDTree(points)
    dist, idx = tree.query(points, k=k + 1, workers=workers)
    # the point itself is usually first, but not always when duplicates exist: drop it by index
    self_first = idx[:, 0] == np.arange(n)
    out_idx = np.where(self_first[:, None], idx[:, 1:], idx[:, :-1])
    out_dist = np.where(self_first[:, None], dist[:, 1:], dist[:, :-1])
    swap = ~self_first
    if swap.any():  # a duplicate came first: remove self wherever it is in the row
        rows = np.nonzero(swap)[0]
        for r in rows:  # rare (exact duplicates only)
            keep = idx[r] != r
            out_idx[r] = idx[r][keep][:k]
            out_dist[r] = dist[r][keep][:k]
    return out_idx.astype(np.int64), out_dist


def pca_frames(points: np.ndarray, neighbors: np.ndarray, *, include_self: bool = True
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """PCA of each neighbourhood about its centroid.

    Returns ``(centroids (n, 3), tangents (n, 2, 3), normals (n, 3), eigenvalues (n, 3))``:
    the two largest principal axes span the tangent plane, the least one is the normal;
    eigenvalues ascending.
    """
    nbr_pts = points[neighbors]
    if include_self:
        nbr_pts = np.concatenate([points[:, None, :], nbr_pts], axis=1)
    centroids = nbr_pts.mean(axis=1)
    centred = nbr_pts - centroids[:, None, :]
    cov = np.einsum("nki,nkj->nij", centred, centred) / nbr_pts.shape[1]
    evals, evecs = np.linalg.eigh(cov)
    normals = evecs[:, :, 0]
    tangents = np.stack([evecs[:, :, 2], evecs[:, :, 1]], axis=1)
    return centroids, tangents, normals, evals
