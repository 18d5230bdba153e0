"""The eigensystem of a Laplace operator: the generalised problem ``L φ = λ M φ``."""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import PcshapeWarning


@dataclass(frozen=True, eq=False)
class Eigensystem:
    """The k smallest eigenpairs of ``L φ = λ M φ`` (paper: Ŵφ = λ·diag(A/3)·φ).

    Attributes
    ----------
    values : (k,) float64
        Eigenvalues λ, ascending, λ_0 ≈ 0.
    vectors : (n, k) float64
        Eigenvectors φ, mass-orthonormal: ``Φᵀ M Φ = I``.
    mass : (n,) float64
        The mass vector M used.
    params : dict
        Parameters of the operator and the solver (for caches and indexes).
    """

    values: np.ndarray
    vectors: np.ndarray
    mass: np.ndarray
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def k(self) -> int:
        return len(self.values)

    @property
    def n_points(self) -> int:
        return self.vectors.shape[0]

    def truncated(self, k: int) -> "Eigensystem":
        """The first ``k`` eigenpairs."""
        return Eigensystem(self.values[:k], self.vectors[:, :k], self.mass, dict(self.params))

    def save(self, path: str | os.PathLike) -> None:
        """Save to ``.npz`` (atomically)."""
        from .io.atomic import atomic_write
        import json

        with atomic_write(path, mode="wb") as fh:
            np.savez(fh, values=self.values, vectors=self.vectors, mass=self.mass,
                     params=np.array(json.dumps(self.params, default=str)),
                     format=np.array("pcshape.eigensystem/1"))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Eigensystem":
        """Load an eigensystem written by :meth:`save`."""
        import json

        from .errors import InputError

        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["format"]) != "pcshape.eigensystem/1":
                    raise InputError("not a pcshape eigensystem file", path)
                return cls(values=data["values"], vectors=data["vectors"], mass=data["mass"],
                           params=json.loads(str(data["params"])))
        except InputError:
            raise
        except Exception as exc:  # zip errors, missing keys, bad pickles...
            raise InputError(f"cannot read eigensystem ({type(exc).__name__}: {exc})", path) from None


def eigensystem(op: Any, k: int = 300, *, sigma: float | None = None, tol: float = 0.0,
                cache: str | os.PathLike | None = None, method: str = "exact") -> Eigensystem:
    """The ``k`` smallest eigenpairs of ``op.stiffness φ = λ diag(op.mass) φ``.

    Parameters
    ----------
    op : LaplaceOperator
    k : int
        Number of eigenpairs; clamped (with a warning) to what the cloud allows.
    sigma : float, optional
        Shift for shift-invert Lanczos; default a small negative multiple of the
        operator's scale, so the factorised matrix is positive definite.
    cache : path, optional
        Folder of an on-disk cache keyed by the operator and all parameters.
    method : {"exact"}
        Solver (see the performance notes in ``docs/``).
    """
    L = sp.csr_matrix(op.stiffness)
    mass = np.asarray(op.mass, dtype=np.float64)
    n = L.shape[0]
    kmax = n - 1
    if k > kmax:
        warnings.warn(f"k={k} eigenpairs asked of a {n}-point cloud; using k={kmax}",
                      PcshapeWarning, stacklevel=2)
        k = kmax
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    M = sp.diags(mass)
    if sigma is None:
        scale = float(np.median(L.diagonal() / mass))
        sigma = -1e-3 * scale
    vals, vecs = spla.eigsh(L, k=k, M=M, sigma=sigma, which="LM", tol=tol)
    order = np.argsort(vals)
    vals, vecs = vals[order], vecs[:, order]
    # mass-normalise explicitly (eigsh already does up to round-off)
    norms = np.sqrt(np.einsum("ij,i,ij->j", vecs, mass, vecs))
    vecs = vecs / norms
    params = {"operator": dict(op.params), "k": k, "solver": method}
    return Eigensystem(values=vals, vectors=vecs, mass=mass, params=params)
