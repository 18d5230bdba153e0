"""Belkin, Sun and Wang's (2009) Point Cloud Data Laplacian: the asymmetric baseline.

Paper, equation (Ltp)::

    L f(p) = 1/(4π t²) · Σ_{σ ∈ K_p} A_σ/3 · Σ_{q ∈ V(σ)} exp(-|p - Φ(q)|²/4t) · (f(p) - f(q))

where Φ projects onto p's own PCA tangent plane and K_p is the 2D Delaunay triangulation
of p's projected neighbourhood. Every row has its own triangulation, its own areas and its
own tangent-plane distances, so the matrix is not symmetric; the SPCL (:func:`pcshape.spcl`)
is its symmetrisation. Meant for comparison on small and medium clouds (one 2D Delaunay
triangulation of all rows' neighbourhoods at once, ~n·60 points).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay

from ..cloud import lexicographic_order
from . import LaplaceOperator
from .spcl import (CUTOFF, KERNEL_WIDTH, N_NEIGHBORS, _as_points, _check_kernel_arguments,
                   _check_kernel_range, _geometry, kernel_pairs, truncation_factor)


def row_triangulation_weights(uv: np.ndarray, rows: np.ndarray, n_rows: int) -> np.ndarray:
    """Σ_{σ ∋ q} A_σ / 3 for every (row, q) pair, in each row's own 2D Delaunay triangulation.

    ``uv`` (m, 2) are the pairs' tangent-plane coordinates relative to their row's point
    and ``rows`` (m,) the row of each pair, sorted. The rows' neighbourhoods (plus each row's
    centre at the origin) are laid out on a grid of tiles far apart and triangulated in one
    call: a triangle with all three corners in one tile is a triangle of that row's own
    Delaunay triangulation unless its circumcircle reaches another tile, which only hull
    slivers of negligible area can do at this tile spacing.
    """
    m = len(uv)
    if m == 0:
        return np.zeros(0)
    extent = float(np.abs(uv).max()) or 1.0
    gap = 1e3 * extent
    ncol = int(math.ceil(math.sqrt(n_rows)))
    tile = np.concatenate([rows, np.arange(n_rows)])
    local = np.concatenate([uv, np.zeros((n_rows, 2))])
    offset = np.stack([tile % ncol, tile // ncol], axis=1) * gap
    tri = Delaunay(local + offset).simplices
    own = tile[tri]
    inside = (own[:, 0] == own[:, 1]) & (own[:, 1] == own[:, 2])
    tri = tri[inside]
    p = local[tri]
    area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                        - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    corners = tri.ravel()
    share = np.repeat(area / 3.0, 3)
    is_pair = corners < m  # the centres (index >= m) multiply f(p) - f(p) = 0
    return np.bincount(corners[is_pair], weights=share[is_pair], minlength=m)[:m]


#: spacings (ε) triangulated beyond the kernel's cut-off, so that every point the kernel
#: reaches has its whole star in the row's triangulation
TRI_MARGIN = 2.0


def pcdl(cloud: Any, *, n_neighbors: int = N_NEIGHBORS, kernel_width: float = KERNEL_WIDTH,
         cutoff: float = CUTOFF, epsilon: float | None = None,
         truncation_correction: bool = True) -> LaplaceOperator:
    """The PCD Laplacian of Belkin, Sun and Wang 2009 (paper eq. Ltp), asymmetric.

    Parameters are those of :func:`pcshape.spcl` (same meaning, same defaults): the
    neighbourhood of row p is every point within ``cutoff·√t`` of p, projected onto p's
    PCA plane (fitted to its ``n_neighbors`` nearest) and triangulated there.

    Parameters
    ----------
    cloud : PointCloud or (n, 3) array
    n_neighbors : int
        k of the k-nearest neighbourhood that fits each point's PCA tangent plane and
        gives its local-Delaunay area A_p (the mass A_p/3). Default 12, as the SPCL.
    kernel_width : float
        √t in units of ε: the heat-kernel time of eq. (Ltp) is t = (kernel_width · ε)².
        Default 1 (the paper's t = ε²). Unlike :func:`pcshape.spcl`, no floor from the
        sampling's coarse spacing is applied.
    cutoff : float
        Radius of the kernel's support in units of √t (default 4.5): q enters row p's
        sum when ``|p − q| ≤ cutoff·√t``.
    epsilon : float, optional
        ε, the sampling scale. Default: √(mean local area per point), as for the SPCL.
    truncation_correction : bool
        Divide the 1/(4π t²) factor by the share of the kernel's second moment kept inside
        the cut-off (:func:`pcshape.operator.spcl.truncation_factor`). Default True.

    Returns
    -------
    LaplaceOperator
        ``symmetric=False``. ``stiffness`` = diag(m)·L with ``mass`` m = A/3 (the point's
        own local-Delaunay area, as in the SPCL), so that ``stiffness / mass`` row by row is
        the PCDL of eq. (Ltp) and the matrix is directly comparable with the SPCL's W:
        off-diagonal ``-S·m_p·w_pq·exp(-d_T(p,q)²/4t)`` with ``w_pq`` q's share of the
        area in p's own triangulation and ``d_T`` the distance in p's tangent plane.
        Rows sum to zero; the matrix is not symmetric.
    """
    pts, source = _as_points(cloud)
    n = len(pts)
    n_neighbors, kernel_width, cutoff, epsilon = _check_kernel_arguments(
        n_neighbors, kernel_width, cutoff, epsilon)
    from .._args import flag

    truncation_correction = flag(truncation_correction, "truncation_correction")
    geo = _geometry(pts, n_neighbors, source)  # the SPCL's geometry, its star cap included
    mass = geo.mass
    epsilon_given = epsilon is not None
    if epsilon is None:
        epsilon = geo.epsilon
        _check_kernel_range(kernel_width, cutoff, epsilon, False)
    t = (kernel_width * epsilon) ** 2
    radius = cutoff * math.sqrt(t)
    scale = 1.0 / (4.0 * math.pi * t * t)
    if truncation_correction:
        scale /= truncation_factor(cutoff)
    # each row triangulates TRI_MARGIN spacings beyond the kernel's cut-off: a point on the
    # hull of its row's triangulation has only the inner half of its star, and the outermost
    # ring still carries ~15 % of the kernel's second moment at the default cut-off, which
    # made the operator ~13 % low on the sphere (1.71-1.77 for l(l+1) = 2 at 2,000-8,000 points)
    reach = radius + TRI_MARGIN * float(epsilon)
    expected = math.pi * reach ** 2 / max(float(np.median(mass)), 1e-300)
    rows, cols, _ = kernel_pairs(pts, reach, expected=expected)
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    uv = np.einsum("md,mcd->mc", pts[cols] - pts[rows], geo.tangents[rows])
    # one Qhull call over all the rows' tiles: its input in an order of the points, not of
    # the rows (each row's tile by its point's lexicographic rank, a tile's points by their
    # tangent-plane coordinates), so that a permuted cloud triangulates the same input.
    # Tiled by row index, 1,100 of a 3,000-point fused_spheres' rows changed under a
    # permutation, by up to 3.2 % of the largest entry
    rank = np.empty(n, dtype=np.int64)
    rank[lexicographic_order(pts)] = np.arange(n)
    tile = rank[rows]
    canon = np.lexsort((uv[:, 1], uv[:, 0], tile))
    w_area = np.empty(len(rows))
    w_area[canon] = row_triangulation_weights(uv[canon], tile[canon], n)
    inside = np.einsum("md,md->m", pts[cols] - pts[rows], pts[cols] - pts[rows]) <= radius ** 2
    rows, cols, uv, w_area = rows[inside], cols[inside], uv[inside], w_area[inside]
    d2 = np.einsum("mc,mc->m", uv, uv)
    w = scale * mass[rows] * w_area * np.exp(-d2 / (4.0 * t))
    W = sp.csr_matrix((w, (rows, cols)), shape=(n, n))
    deg = np.asarray(W.sum(axis=1)).ravel()
    L = (sp.diags(deg) - W).tocsr()
    L.sort_indices()
    params = {"method": "pcdl", "n_neighbors": int(n_neighbors), "kernel_width": float(kernel_width),
              "cutoff": float(cutoff), "epsilon": float(epsilon), "epsilon_given": epsilon_given,
              "t": t, "truncation_correction": bool(truncation_correction)}
    return LaplaceOperator(points=pts, stiffness=L, mass=mass, areas=geo.areas,
                           normals=geo.normals, epsilon=float(epsilon), neighbors=geo.neighbors,
                           method="pcdl", params=params, symmetric=False)
