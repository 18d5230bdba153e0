"""Point-cloud Laplace–Beltrami operators.

All operators return the same :class:`LaplaceOperator`: a symmetric positive
semi-definite ``stiffness`` matrix L (rows summing to zero; the *positive* Laplacian,
so that ``L φ = λ M φ`` has λ ≥ 0) and a lumped ``mass`` vector M. The paper's SPCL
(:func:`pcshape.spcl`) is the default; :func:`pcshape.pcdl` is the asymmetric
baseline it fixes; ``"robust"`` adapts Sharp & Crane's robust Laplacian.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True, eq=False)
class LaplaceOperator:
    """A discrete Laplace–Beltrami operator on a point cloud.

    Attributes
    ----------
    points : (n, 3) float64
        The points the operator was built on (after validation): the operator's own copy,
        never a view of the caller's array or of the cloud's points (``check_points``).
    stiffness : (n, n) scipy.sparse.csr_matrix
        Ŵ, symmetric positive semi-definite, each row summing to zero.
        (For the asymmetric PCDL: W itself, and ``symmetric`` is False.)
    mass : (n,) float64
        The lumped mass diag(M); for the SPCL ``A_i / 3``.
    areas : (n,) float64
        ``A_i``: total area of the local-Delaunay triangles at point i.
    normals : (n, 3) float64
        Unit normals (least PCA axis of each neighbourhood), oriented consistently
        where possible.
    epsilon : float
        ε, the sampling scale that sets the kernel's width: for the SPCL and the PCDL the
        spacing of an even sampling of the same density, √(Σ A_i/3 / n) (docs/operator.md,
        "the reading of ε"), about twice :meth:`PointCloud.spacing` (the mean
        nearest-neighbour distance) on random samples; for the robust adapter, which has no
        kernel, that mean nearest-neighbour distance itself.
    neighbors : (n, k) int64
        Indices of each point's k nearest neighbours (the neighbourhood used for the
        tangent plane and the local triangulation), nearest first, self excluded.
    method : str
        ``"spcl"``, ``"pcdl"`` or ``"robust"``.
    params : dict
        Every parameter that determined the operator (used by caches and indexes).
    symmetric : bool
        Whether ``stiffness`` is symmetric (False only for the PCDL, whose eigen-solve uses
        its symmetric part, with a warning).
    """

    points: np.ndarray
    stiffness: sp.csr_matrix
    mass: np.ndarray
    areas: np.ndarray
    normals: np.ndarray
    epsilon: float
    neighbors: np.ndarray
    method: str = "spcl"
    params: dict[str, Any] = field(default_factory=dict)
    symmetric: bool = True

    @property
    def n_points(self) -> int:
        return self.stiffness.shape[0]

    def weights(self) -> sp.csr_matrix:
        """The off-diagonal affinities ``-Ŵ_ij ≥ 0`` as a sparse matrix (zero diagonal)."""
        w = -self.stiffness.tocsr(copy=True)
        w.setdiag(0)
        w.eliminate_zeros()
        return w

    def mass_matrix(self) -> sp.dia_matrix:
        """diag(M) as a sparse matrix."""
        return sp.diags(self.mass)


Method = Literal["spcl", "pcdl", "robust"]
#: the names :func:`laplacian` takes
METHODS: tuple[str, ...] = get_args(Method)


def laplacian(cloud: Any, method: Method = "spcl", **kwargs: Any) -> LaplaceOperator:
    """Build a Laplace–Beltrami operator on ``cloud`` by the named method.

    Parameters
    ----------
    cloud : PointCloud or (n, 3) array
    method : {"spcl", "pcdl", "robust"}
        ``"spcl"``: the paper's Symmetric Point Cloud Laplacian (:func:`pcshape.spcl`);
        ``"pcdl"``: Belkin–Sun–Wang's asymmetric PCD Laplacian (:func:`pcshape.pcdl`);
        ``"robust"``: Sharp & Crane's robust point-cloud Laplacian (optional dependency
        ``robust-laplacian``), any convergent estimate being admissible in the framework.
    **kwargs
        Passed to the chosen builder.
    """
    return builder(method)(cloud, **kwargs)


def builder(method: str) -> Any:
    """The function that builds operators of ``method`` (:data:`METHODS`): ``spcl``, ``pcdl``
    or ``robust_laplacian``; ``ValueError`` for another name."""
    if method == "spcl":
        from .spcl import spcl
        return spcl
    if method == "pcdl":
        from .pcdl import pcdl
        return pcdl
    if method == "robust":
        from .robust import robust_laplacian
        return robust_laplacian
    raise ValueError(f"unknown Laplacian method {method!r}; choose {_choices()}")


def non_default_settings(record: Any) -> dict[str, Any]:
    """The settings of an operator's ``params`` record that differ from its builder's
    defaults (:func:`pcshape.spcl`, :func:`pcshape.pcdl`, :func:`pcshape.robust_laplacian`
    keyword arguments; ``epsilon`` only where it was given): what rebuilds an operator of
    the same kind, ``builder(method)(points, **settings)``. Measured values (the ε found,
    the kernel's t) are left out: they follow from the cloud. ``{}`` for defaults, for no
    record and for operators of another builder."""
    if not isinstance(record, dict):
        return {}
    defaults = _builder_defaults(record.get("method"))
    out = {}
    for name, default in defaults.items():
        if name == "epsilon":
            if record.get("epsilon_given"):
                out[name] = record.get("epsilon")
        elif name in record and record[name] != default:
            out[name] = record[name]
    return out


_BUILDER_DEFAULTS: dict[str, dict[str, Any]] = {}


def _builder_defaults(method: Any) -> dict[str, Any]:
    """The keyword defaults of the builder of operators of ``method`` ({} if unknown)."""
    if method not in METHODS:
        return {}
    if method not in _BUILDER_DEFAULTS:
        import inspect

        fn = builder(method)
        _BUILDER_DEFAULTS[method] = {
            name: p.default for name, p in inspect.signature(fn).parameters.items()
            if p.kind is inspect.Parameter.KEYWORD_ONLY}
    return _BUILDER_DEFAULTS[method]


def _choices() -> str:
    return ", ".join(repr(m) for m in METHODS[:-1]) + f" or {METHODS[-1]!r}"


__all__ = ["LaplaceOperator", "laplacian"]
