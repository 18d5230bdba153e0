"""Adapter: Sharp & Crane's robust point-cloud Laplacian as a :class:`LaplaceOperator`."""
from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ..cloud import lexicographic_order
from . import LaplaceOperator
from .spcl import _as_points  # one check of the points (and of their scale) for every operator


def _check_surface(pts: np.ndarray, source: str | None) -> None:
    """Refuse, as bad input, clouds the library cannot triangulate (it fails with a bare
    RuntimeError or a segmentation of its own on them): under 4 distinct points, or all
    points on one line."""
    from ..errors import InputError
    from .local import duplicate_groups

    distinct = pts[duplicate_groups(pts)[1]]
    if len(distinct) < 4:
        raise InputError(f"{len(distinct)} distinct point(s): at least 4 are needed for a surface",
                         source)
    sv = np.linalg.svd(distinct - distinct.mean(axis=0), compute_uv=False)
    if sv[1] <= 1e-9 * sv[0]:
        raise InputError("the points are collinear: they span no surface", source)


def robust_laplacian(cloud: Any, *, n_neighbors: int = 30, mollify_factor: float = 1e-5,
                     normal_neighbors: int = 16) -> LaplaceOperator:
    """Robust Laplacian of a point cloud (Sharp & Crane 2020) via ``robust_laplacian``.

    Parameters
    ----------
    cloud : PointCloud or (n, 3) array
        At least 4 distinct points, not all on one line (else :class:`~pcshape.InputError`).
    n_neighbors : int
        Neighbours of the tufted cover (the package's default, 30; at most n − 1 are used).
    mollify_factor : float
        Intrinsic mollification (the package's default), finite and ≥ 0.
    normal_neighbors : int
        Neighbourhood size for the PCA normals reported with the operator.

    Returns
    -------
    LaplaceOperator
        ``method="robust"``, symmetric: ``stiffness`` the library's L (symmetrised),
        ``mass`` the diagonal of its lumped mass matrix (``areas`` = 3·mass), ``normals``
        from PCA over ``normal_neighbors``, ``epsilon`` the mean nearest-neighbour distance.
        Used in ``L φ = λ M φ`` like the SPCL's Ŵ and A/3 (paper eq. W-hat).
    """
    try:
        import robust_laplacian as rl
    except ImportError:  # pragma: no cover - depends on the environment
        from ..errors import MissingDependency

        raise MissingDependency("method='robust' needs the optional dependency robust-laplacian: "
                          "pip install 'pcshape[robust]'") from None
    from .local import knn, pca_frames

    from ..errors import InputError

    from .._args import count, real

    n_neighbors = count(n_neighbors, "n_neighbors", 3)
    normal_neighbors = count(normal_neighbors, "normal_neighbors", 3)
    mollify_factor = real(mollify_factor, "mollify_factor", 0.0)
    pts, source = _as_points(cloud)
    _check_surface(pts, source)
    try:
        # centred: far from the origin (a georeferenced scan at x ~ 5e5 m, y ~ 4e6 m) the
        # library's local Delaunay loses its precision (measured: masses 48 % off, the first
        # 30 eigenvalues up to 8.5 %); a translation does not change the Laplacian. And in
        # the coordinates' lexicographic order, mapped back after: the library's result
        # depends on the row order (masses up to 4 % apart under a permutation)
        order = lexicographic_order(pts)
        L, M = rl.point_cloud_laplacian(pts[order] - pts.mean(axis=0),
                                        mollify_factor=mollify_factor,
                                        n_neighbors=min(n_neighbors, len(pts) - 1))
    except RuntimeError as exc:  # the library's own refusal of a degenerate cloud
        raise InputError(f"robust_laplacian could not build a Laplacian: {exc}", source) from None
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))   # row i of the caller is row rank[i] of the library's
    L = sp.csr_matrix(L, dtype=np.float64)[rank][:, rank]
    L = (L + L.T) * 0.5
    mass = np.asarray(M.diagonal(), dtype=np.float64)[rank]
    if not (np.isfinite(mass).all() and np.isfinite(L.data).all()):
        # mollify_factor=1e300 gave mass = inf and a NaN stiffness, refused only later
        raise ValueError(f"mollify_factor={mollify_factor:g} is too large: robust_laplacian's "
                         "mass or stiffness overflowed to inf/NaN (the package's default is 1e-5; "
                         "the mollification is mollify_factor × the mean edge length)")
    neighbors, dist = knn(pts, normal_neighbors)
    normals = pca_frames(pts, neighbors)[2]
    eps = float(dist[:, 0].mean())
    return LaplaceOperator(points=pts, stiffness=L.tocsr(), mass=mass, areas=3.0 * mass,
                           normals=normals, epsilon=eps, neighbors=neighbors, method="robust",
                           params={"method": "robust", "n_neighbors": n_neighbors,
                                   "mollify_factor": mollify_factor})
