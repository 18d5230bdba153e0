"""Eigen-solvers for ``L φ = λ diag(m) φ`` behind :func:`pcshape.eigensystem`.

Three back ends, chosen by :func:`pcshape.eigensystem` (measurements: ``docs/performance.md``):

* :func:`dense_eigh` — LAPACK on the dense symmetric matrix ``D^{-1/2} L D^{-1/2}``; for
  tiny clouds (and whenever k is close to n, where ARPACK cannot be used).
* :func:`shift_invert` — implicitly restarted Lanczos (ARPACK) on ``(L - σM)^{-1} M`` with
  σ < 0, so ``L - σM`` is symmetric positive definite and is factorised once by a
  sparse Cholesky (CHOLMOD through scikit-sparse when installed) or, as fall-back,
  SuperLU in symmetric mode with a minimum-degree ordering of ``A + Aᵀ``.

SciPy's sparse linear-algebra modules are imported inside the functions: they cost a
noticeable part of a cold start and most commands never need them.
"""
from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

Progress = Callable[[int, "int | None"], Any]


def have_cholmod() -> bool:
    """True if scikit-sparse's CHOLMOD wrapper can be imported."""
    try:
        from sksparse import cholmod  # noqa: F401
    except Exception:
        return False
    return True


def dense_eigh(L: sp.spmatrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest eigenpairs by LAPACK (``scipy.linalg.eigh``), ascending, M-orthonormal."""
    import scipy.linalg as sla

    n = L.shape[0]
    s = 1.0 / np.sqrt(mass)
    C = L.toarray() if sp.issparse(L) else np.array(L, dtype=np.float64)
    C *= s[:, None]
    C *= s[None, :]
    C = 0.5 * (C + C.T)
    vals, vecs = sla.eigh(C, subset_by_index=[0, min(k, n) - 1], driver="evr")
    return vals, vecs * s[:, None]


class Factor:
    """A factorisation of the SPD matrix ``A`` with ``solve(b)`` for one or many right sides."""

    def __init__(self, A: sp.spmatrix, backend: str = "auto"):
        A = sp.csc_matrix(A)
        if backend == "auto":
            backend = "cholmod" if have_cholmod() else "superlu"
        self.backend = backend
        self.nnz_factor: int | None = None
        if backend == "cholmod":
            from sksparse import cholmod

            self._f = cholmod.cholesky(A)
            self.solve = self._f
            try:
                self.nnz_factor = int(self._f.L().nnz)
            except Exception:  # pragma: no cover - only for the report
                self.nnz_factor = None
        elif backend == "superlu":
            import scipy.sparse.linalg as spla

            # SuperLU in symmetric mode (diagonal pivots, an ordering of A + Aᵀ) is 3-10x
            # faster on these SPD matrices than its default COLAMD with partial pivoting.
            self._f = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options={"SymmetricMode": True})
            self.solve = self._f.solve
            self.nnz_factor = int(self._f.L.nnz + self._f.U.nnz)
        else:
            raise ValueError(f"unknown factorisation backend {backend!r}; "
                             "choose 'auto', 'cholmod' or 'superlu'")


def default_shift(L: sp.spmatrix, mass: np.ndarray) -> float:
    """A negative shift small against the spectrum's scale (median of ``L_ii / m_i``).

    ``L - σM`` is then SPD even with several zero eigenvalues (one per component),
    and the low end of the spectrum is well separated after inversion.
    """
    scale = float(np.median(L.diagonal() / mass))
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    return -1e-3 * scale


def shift_invert(L: sp.spmatrix, mass: np.ndarray, k: int, *, sigma: float, tol: float = 0.0,
                 ncv: int | None = None, backend: str = "auto", seed: int = 0,
                 maxiter: int | None = None, progress: Progress | None = None
                 ) -> tuple[np.ndarray, np.ndarray, dict]:
    """k eigenpairs nearest σ by shift-invert Lanczos; returns ``(values, vectors, info)``."""
    import scipy.sparse.linalg as spla

    n = L.shape[0]
    M = sp.diags(mass)
    t0 = time.perf_counter()
    A = (sp.csr_matrix(L) - sigma * M).tocsc()
    factor = Factor(A, backend)
    t_factor = time.perf_counter() - t0
    if ncv is None:
        ncv = min(n, max(2 * k + 1, 20))
    ncv = int(min(max(ncv, k + 2), n))
    count = [0]
    # a Lanczos run of ncv vectors plus ~one restart is typical; the estimate only drives a bar
    total = int(1.5 * ncv)

    def matvec(b: np.ndarray) -> np.ndarray:
        count[0] += 1
        if progress is not None and count[0] % 10 == 0:
            progress(min(count[0], total - 1), total)
        return factor.solve(b)

    OPinv = spla.LinearOperator((n, n), matvec=matvec, dtype=np.float64)
    v0 = np.random.default_rng(seed).standard_normal(n)
    vals, vecs = spla.eigsh(L, k=k, M=M, sigma=sigma, which="LM", OPinv=OPinv, tol=tol,
                            ncv=ncv, v0=v0, maxiter=maxiter)
    if progress is not None:
        progress(total, total)
    info = {"backend": factor.backend, "factor_s": t_factor, "solves": count[0],
            "nnz_factor": factor.nnz_factor, "ncv": ncv,
            "eigsh_s": time.perf_counter() - t0 - t_factor}
    return vals, vecs, info


__all__ = ["dense_eigh", "shift_invert", "default_shift", "Factor", "have_cholmod"]
