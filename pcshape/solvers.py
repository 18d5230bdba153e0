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

from ._args import user_stacklevel

Progress = Callable[[int, "int | None"], Any]


def _problem(L: Any, mass: Any, caller: str) -> int:
    """``n`` once ``L`` is a square (n, n) matrix and ``mass`` (n,) finite and > 0 (a mass of
    the wrong length died in SciPy, a negative one gave NaN eigenpairs)."""
    shape = getattr(L, "shape", None)
    if shape is None or len(shape) != 2 or shape[0] != shape[1] or shape[0] == 0:
        raise ValueError(f"{caller}: L must be a non-empty square (n, n) matrix, got "
                         f"{type(L).__name__} of shape {shape}")
    n = int(shape[0])
    m = np.asarray(mass)
    if m.shape != (n,) or m.dtype.kind not in "iuf":
        raise ValueError(f"{caller}: mass must be a numeric (n,) = ({n},) vector, got "
                         f"{m.dtype} of shape {m.shape}")
    if not (np.isfinite(m).all() and (m > 0).all()):
        raise ValueError(f"{caller}: mass must be finite and > 0; "
                         f"{int((~(np.isfinite(m) & (m > 0))).sum())} of {n} entries are not")
    return n


def _options(caller: str, **given: Any) -> None:
    """The solvers' shared options, each checked by name before any work."""
    from ._args import choice, count, real

    for name, value in given.items():
        if name in ("ncv", "block", "maxiter", "converge", "max_basis") and value is not None:
            count(value, name)
        elif name == "seed" and (isinstance(value, (bool, np.bool_))
                                 or not isinstance(value, (int, np.integer)) or value < 0):
            raise ValueError(f"seed must be an integer >= 0, got {value!r}")
        elif name == "tol":
            real(value, "tol", 0.0, 1.0, hi_open=True)
        elif name == "backend":
            choice(value, "factorisation backend", ("auto", "cholmod", "superlu"))
        elif name == "progress" and value is not None and not callable(value):
            raise TypeError(f"{caller}: progress must be a callable progress(done, total) or "
                            f"None, got {value!r}")


def have_cholmod() -> bool:
    """True if scikit-sparse's CHOLMOD wrapper can be imported."""
    return _cholmod_module() is not None


_CHOLMOD: dict[str, Any] = {}


def _blas_pools() -> list[dict]:
    try:
        from threadpoolctl import threadpool_info

        return [p for p in threadpool_info() if p.get("user_api") == "blas"]
    except Exception:  # threadpoolctl absent or confused: no pools known
        return []


def _cholmod_module() -> Any:
    """Import scikit-sparse's CHOLMOD once and note which BLAS came with it.

    The BLAS thread pools that appear with the import are CHOLMOD's own (Debian's
    libcholmod links the system ``libblas.so.3``, not NumPy's bundled OpenBLAS)."""
    if "module" not in _CHOLMOD:
        before = {p["filepath"] for p in _blas_pools()}
        try:
            from sksparse import cholmod
        except Exception:
            cholmod = None
        _CHOLMOD["module"] = cholmod
        _CHOLMOD["own_pools"] = [p for p in _blas_pools() if p["filepath"] not in before]
    return _CHOLMOD["module"]


def cholmod_blas() -> str:
    """The BLAS behind CHOLMOD: ``"openblas"``, ``"mkl"``, ``"blis"``, ... (as threadpoolctl
    names it), ``"reference"`` for an unoptimised ``libblas`` (such as Debian's default
    netlib one), ``"unknown"`` where it cannot be told, ``"none"`` without CHOLMOD.

    It decides how the factor is used: with an optimised BLAS, CHOLMOD's supernodal solves
    of a block of right-hand sides run at BLAS-3 speed (18 ms per column at 150k points,
    1.2 ms at 15k); with the reference BLAS they cost 90 ms and 6 ms whatever the block,
    and the compiled triangular solves (60 ms, 3.9 ms) are used instead
    (docs/performance.md)."""
    if _cholmod_module() is None:
        return "none"
    if _CHOLMOD["own_pools"]:
        return str(_CHOLMOD["own_pools"][0].get("internal_api", "unknown"))
    if "kind" not in _CHOLMOD:
        _CHOLMOD["kind"] = _loaded_blas_kind()
    return _CHOLMOD["kind"]


def _loaded_blas_kind() -> str:
    """For a CHOLMOD whose BLAS threadpoolctl does not list: a ``libblas.so`` mapped into
    the process that is no known pool is an unoptimised one; NumPy's own pool otherwise."""
    import os

    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "/libblas.so" in line}
    except OSError:
        return "unknown"
    known = {os.path.realpath(p["filepath"]): p.get("internal_api", "unknown")
             for p in _blas_pools()}
    kinds = {known.get(os.path.realpath(p), "reference") for p in paths}
    if not kinds:
        return "unknown"
    return "reference" if "reference" in kinds else sorted(kinds)[0]


def _cholmod_threads(backend: str = "auto"):
    """Run CHOLMOD's own BLAS pool on one thread (in the iterations; the factorisation,
    with NumPy idle, keeps its threads).

    Two OpenBLAS pools in one process (NumPy's and CHOLMOD's) take turns many times a
    second in the Krylov loop, and each one's idle workers spin-wait on the cores the other
    needs: 1008 solves at 15k took 5.4 s with both pools on two threads and 1.5 s with
    CHOLMOD's on one (docs/performance.md). NumPy's pool keeps its threads for the
    Gram–Schmidt products."""
    import contextlib

    if backend == "superlu" or _cholmod_module() is None:
        return contextlib.nullcontext()
    pools = _CHOLMOD["own_pools"]
    if not pools:
        return contextlib.nullcontext()
    from ._concurrency import blas_one_thread

    # not threadpoolctl's limit(): its save-and-restore, overlapping another thread's,
    # left the pool on one thread for good; blas_one_thread counts its users per pool
    return blas_one_thread(p["filepath"] for p in pools)


def dense_eigh(L: sp.spmatrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest eigenpairs by LAPACK (``scipy.linalg.eigh``), ascending, M-orthonormal.

    Solves ``L φ = λ M φ`` as the symmetric ``M^-½ L M^-½`` (densified: for small n only).

    Parameters
    ----------
    L : (n, n) sparse matrix
        The stiffness matrix (the SPCL's Ŵ, paper eq. W-hat), symmetric.
    mass : (n,) array
        The lumped mass M = diag(mass) (A/3 per point), > 0.
    k : int
        Number of eigenpairs (at most n).

    Returns
    -------
    values : (k,) array
    vectors : (n, k) array
        ``Φᵀ M Φ = I``.
    """
    import scipy.linalg as sla

    from ._args import count

    n = _problem(L, mass, "dense_eigh")
    k = count(k, "k")
    if k > n:
        raise ValueError(f"dense_eigh: k={k} eigenpairs asked of an {n}×{n} problem (at most n)")
    s = 1.0 / np.sqrt(mass)
    C = L.toarray() if sp.issparse(L) else np.array(L, dtype=np.float64)
    C *= s[:, None]
    C *= s[None, :]
    C = 0.5 * (C + C.T)
    with _single_threaded_blas():
        vals, vecs = sla.eigh(C, subset_by_index=[0, min(k, n) - 1], driver="evr")
    return vals, vecs * s[:, None]


class Factor:
    """A factorisation of the SPD matrix ``A`` with ``solve(b)`` for one or many right sides.

    ``own_solves`` (CHOLMOD only): solve wide blocks by the compiled triangular solves
    instead of CHOLMOD's; by default only when CHOLMOD's BLAS is the unoptimised
    reference one (:func:`cholmod_blas`).

    Parameters
    ----------
    A : (n, n) sparse matrix
        Symmetric positive definite (e.g. ``L − σM``); an indefinite one raises
        ``IndefiniteMatrix`` (a ``ValueError``).
    backend : {"auto", "cholmod", "superlu"}
        ``"auto"``: CHOLMOD (scikit-sparse) when installed, else SuperLU.
    own_solves : bool, optional
        CHOLMOD only, see above; default: when its BLAS is the reference one.
    """

    def __init__(self, A: sp.spmatrix, backend: str = "auto", *, own_solves: bool | None = None):
        from ._args import choice, flag

        backend = choice(backend, "factorisation backend", ("auto", "cholmod", "superlu"))
        if own_solves is not None:
            own_solves = flag(own_solves, "own_solves")
        A = sp.csc_matrix(A)
        if A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise ValueError(f"Factor: A must be a non-empty square matrix, got shape {A.shape}")
        if backend == "auto":
            backend = "cholmod" if have_cholmod() else "superlu"
        self.backend = backend
        self.blas: str | None = None
        self.ordering = "MMD_AT_PLUS_A"
        self._nnz: int | None = None
        if backend == "cholmod":
            cholmod = _cholmod_module()
            if cholmod is None:
                from .errors import MissingDependency

                raise MissingDependency(
                    "backend 'cholmod' needs scikit-sparse, which is not installed: "
                    "apt-get install libsuitesparse-dev && pip install 'scikit-sparse<0.5' "
                    "(docs/performance.md), or backend='auto'")

            # Nested dissection suits surfaces (separators grow like √n). CHOLMOD's default
            # orders by AMD first and tries METIS only when AMD fills too much; asking for
            # METIS directly skips that pass. Plain METIS factorised 5-14 % faster than
            # CHOLMOD's "nesdis" (its own nested dissection with constrained minimum degree)
            # from 15k to 150k points, at 1-4 % more factor non-zeros and the same solve time
            # (docs/performance.md). A CHOLMOD built without METIS raises, and its default
            # ordering is used.
            # supernodal: an LLᵀ, which refuses an indefinite A (shift_invert then moves the
            # shift); the simplicial LDLᵀ that CHOLMOD picks for very sparse matrices would
            # factorise it with negative pivots
            try:
                try:
                    self._f = cholmod.cholesky(A, ordering_method="metis", mode="supernodal")
                    self.ordering = "metis"
                except Exception as exc:
                    if _cholmod_indefinite(exc):
                        raise
                    self._f = cholmod.cholesky(A, mode="supernodal")
                    self.ordering = "default"
            except Exception as exc:
                if _cholmod_indefinite(exc):  # one exception type for both backends
                    raise IndefiniteMatrix(str(exc)) from exc
                raise
            self.solve = self._f
            self.blas = cholmod_blas()
            if own_solves is None:
                own_solves = self.blas == "reference"
            if own_solves:
                try:
                    self._use_own_triangular_solves()
                except Exception:  # pragma: no cover - keep CHOLMOD's own solve
                    self.solve = self._f
        elif backend == "superlu":
            import scipy.sparse.linalg as spla

            # SuperLU in symmetric mode (diagonal pivots, an ordering of A + Aᵀ) is 3-10x
            # faster on these SPD matrices than its default COLAMD with partial pivoting.
            self._f = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options={"SymmetricMode": True})
            # diagonal pivots and one symmetric permutation: U's diagonal holds the pivots of
            # an LDLᵀ, whose signs are A's inertia (Sylvester) -- a negative one means A is
            # indefinite, which CHOLMOD reports by raising
            U = self._f.U  # a copy each time it is read (94 MB at 20k points): read once
            if (U.diagonal() <= 0).any():
                raise IndefiniteMatrix("matrix not positive definite (a pivot <= 0)")
            self.solve = self._f.solve
            self._nnz = int(self._f.L.nnz + U.nnz)
            del U
        else:
            raise ValueError(f"unknown factorisation backend {backend!r}; "
                             "choose 'auto', 'cholmod' or 'superlu'")

    @property
    def nnz_factor(self) -> int | None:
        """Non-zeros of the factor. For CHOLMOD's own solves it is counted on first use:
        scikit-sparse only counts by extracting L (0.8 s and 600 MB at 150k points), which
        the solve does not need."""
        if self._nnz is None and self.backend == "cholmod":
            try:
                self._nnz = int(self._f.L().nnz)
            except Exception:  # pragma: no cover - only for the report
                return None
        return self._nnz

    def _use_own_triangular_solves(self, min_block: int = 12) -> None:
        """Solve blocks of ``min_block`` or more right-hand sides with the factor's L by the
        compiled row-major kernels instead of CHOLMOD: 60 ms against 92 ms per column at
        150k points, 3.9 against 6.0 ms at 15k, for blocks of 18. Each non-zero of L costs
        the kernels about one cache miss whatever the block, so narrow blocks stay with
        CHOLMOD (one column: 852 ms against 126 ms at 150k; docs/performance.md)."""
        from .solver_kernels import cholesky_solve

        L = sp.csc_matrix(self._f.L())
        L.sort_indices()
        n = L.shape[0]
        if not np.array_equal(L.indices[L.indptr[:-1]], np.arange(n)):
            return  # not a diagonal-first lower factor: keep CHOLMOD's solve
        perm = np.asarray(self._f.P(), dtype=np.int64)
        self._nnz = int(L.nnz)
        self._L, self._perm = L, perm
        cholmod_solve = self._f

        def solve(b: np.ndarray) -> np.ndarray:
            b = np.asarray(b, dtype=np.float64)
            if b.ndim == 1 or b.shape[1] < min_block:
                return cholmod_solve(b)
            x = np.ascontiguousarray(b[perm])
            cholesky_solve(L, x)
            out = np.empty_like(x)
            out[perm] = x
            return out

        self.solve = solve


def default_shift(L: sp.spmatrix, mass: np.ndarray) -> float:
    """A negative shift small against the spectrum's scale (median of ``L_ii / m_i``).

    ``L - σM`` is then SPD even with several zero eigenvalues (one per component),
    and the low end of the spectrum is well separated after inversion.

    Parameters
    ----------
    L : (n, n) sparse matrix
        The stiffness matrix (the SPCL's Ŵ, paper eq. W-hat), symmetric.
    mass : (n,) array
        The lumped mass M = diag(mass) (A/3 per point), > 0.

    Returns
    -------
    float
        ``σ = −10⁻³ · median(L_ii / m_i)`` (``−10⁻³`` when that median is not positive).
    """
    _problem(L, mass, "default_shift")
    scale = float(np.median(L.diagonal() / mass))
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    return -1e-3 * scale


class IndefiniteMatrix(ValueError):
    """``L - σM`` is not positive definite (SuperLU's pivots, or CHOLMOD's own error)."""


def _cholmod_indefinite(exc: BaseException) -> bool:
    # scikit-sparse's CholmodNotPositiveDefiniteError, without importing it where it is absent
    return type(exc).__name__ == "CholmodNotPositiveDefiniteError"


def _gershgorin_floor(L: sp.spmatrix, mass: np.ndarray, sigma: float) -> float:
    """A shift below every eigenvalue of ``L φ = λ M φ`` (Gershgorin's discs of
    ``M^-½ L M^-½``), a margin below, and never above ``sigma``."""
    L = sp.csr_matrix(L)
    root = 1.0 / np.sqrt(np.asarray(mass, dtype=np.float64))
    B = sp.diags(root) @ L @ sp.diags(root)
    diagonal = B.diagonal()
    radius = np.asarray(abs(B).sum(axis=1)).ravel() - np.abs(diagonal)
    floor = float((diagonal - radius).min())
    scale = max(float(np.abs(diagonal).max()), 1e-300)
    return min(sigma, floor - 1e-3 * scale)


def shift_invert(L: sp.spmatrix, mass: np.ndarray, k: int, *, sigma: float, tol: float = 1e-9,
                 ncv: int | None = None, backend: str = "auto", solver: str = "krylov",
                 block: int | None = None, seed: int = 0, maxiter: int | None = None,
                 converge: int | None = None, progress: Progress | None = None
                 ) -> tuple[np.ndarray, np.ndarray, dict]:
    """k eigenpairs nearest σ of ``L φ = λ M φ`` by shift-invert; returns ``(values, vectors, info)``.

    ``L - σM`` is factorised once; ``solver="krylov"`` runs :func:`block_krylov` (default,
    chosen by measurement) and falls back to ARPACK if it does not converge within its
    basis limit; ``solver="arpack"`` runs ``scipy.sparse.linalg.eigsh`` (Lanczos, ncv=2k+1).
    ``converge``: at least the pairs nearest σ up to this count meet ``tol`` (default all k;
    see :func:`block_krylov`; ARPACK converges all k).

    Parameters
    ----------
    L : (n, n) sparse matrix
        The stiffness matrix (the SPCL's Ŵ, paper eq. W-hat), symmetric.
    mass : (n,) array
        The lumped mass M = diag(mass) (A/3 per point), > 0.
    k : int
        Number of eigenpairs.
    sigma : float
        The shift σ < 0, finite and within 1e6 × the largest ``L_ii / m_i`` (e.g.
        :func:`default_shift`). If ``L − σM`` is indefinite it is moved down by factors of 4
        (after 8 moves straight to a Gershgorin bound, never below it); ``info["sigma"]``
        then says where to.
    tol : float
        Relative residual tolerance of the Ritz pairs, in [0, 1) (default 1e-9).
    ncv : int, optional
        ARPACK's Lanczos basis size; default ``max(2k + 1, 20)`` (at most n).
    backend : {"auto", "cholmod", "superlu"}
        Factorisation of ``L − σM`` (:class:`Factor`).
    solver : {"krylov", "arpack"}
        :func:`block_krylov` (default) or ARPACK's ``eigsh``.
    block : int, optional
        Block size of :func:`block_krylov`.
    seed : int
        Seed of the random start vectors (default 0).
    maxiter : int, optional
        ARPACK's iteration limit.
    converge : int, optional
        See above.
    progress : callable, optional
        ``progress(done, total)``, called as the solve advances (drives a progress bar).

    Returns
    -------
    values : (k,) array
    vectors : (n, k) array
    info : dict
        Backend, ordering, timings (``factor_s``, ``eigen_s``), solver and solve counts.
    """
    import scipy.sparse.linalg as spla

    from ._args import choice, count, real

    # every argument by name, before any work: sigma = 0, 1, True, 1e300 or inf hung in the
    # shift-moving loop below (0 stayed 0, a positive one grew), -inf gave NaN eigenvalues
    n = _problem(L, mass, "shift_invert")
    k = count(k, "k")
    if k >= n:
        raise ValueError(f"shift_invert: k={k} must be < n = {n} (dense_eigh solves all n)")
    solver = choice(solver, "solver", ("krylov", "arpack"))
    sigma = real(sigma, "sigma", hi=0.0, hi_open=True)
    _options("shift_invert", tol=tol, ncv=ncv, backend=backend, block=block, seed=seed,
             maxiter=maxiter, converge=converge, progress=progress)
    rate = np.asarray(L.diagonal(), dtype=np.float64) / np.asarray(mass, dtype=np.float64)
    top = float(np.max(np.abs(rate)))
    if top > 0 and -sigma > 1e6 * top:
        raise ValueError(f"sigma = {sigma:g} is more than 1e6 × the operator's largest rate "
                         f"L_ii/m_i ({top:.3g}): the shifted spectrum drowns in round-off; use "
                         "default_shift(L, mass)")
    M = sp.diags(mass)
    t0 = time.perf_counter()
    # L - σM indefinite: the operator has eigenvalues below σ (the PCDL's symmetrised rows are
    # not positive semi-definite: 800-point sphere, λ_min = -0.159; a raw CHOLMOD error
    # before). The shift moves down by factors of 4 (a failed factorisation stops early, and a
    # shift near the spectrum converges fastest: at Gershgorin's bound at once, 20k PCDL
    # points × 300 pairs took 23 s instead of 10 s), at most to that bound of M^-½ L M^-½,
    # below which L - σM is positive definite for sure
    moved_from = floor = None
    while True:
        A = (sp.csr_matrix(L) - sigma * M).tocsc()
        try:
            factor = Factor(A, backend)
            break
        except IndefiniteMatrix:
            if floor is not None and sigma <= floor:
                raise
            if floor is None:
                moved_from, floor, moves = sigma, _gershgorin_floor(L, mass, sigma), 0
            # after 8 moves (4^8 = 65,536 x) straight to the floor: a tiny sigma = -1e-300
            # would otherwise be factorised ~500 times on its way down
            moves += 1
            sigma = max(4.0 * sigma, floor) if moves <= 8 else floor
    del A
    t_factor = time.perf_counter() - t0
    info: dict[str, Any] = {"backend": factor.backend, "ordering": factor.ordering,
                            "factor_s": t_factor}
    if moved_from is not None:
        info.update(sigma_moved_from=float(moved_from), sigma=float(sigma))
    if factor._nnz is not None:  # known without extracting CHOLMOD's L (Factor.nnz_factor)
        info["nnz_factor"] = factor._nnz
    if factor.backend == "cholmod":
        info["blas"] = factor.blas
        info["triangular_solves"] = "compiled" if hasattr(factor, "_L") else "cholmod"
    if solver == "krylov":
        with _cholmod_threads(factor.backend):
            out = block_krylov(factor.solve, mass, k, sigma=sigma, tol=max(tol, 1e-13),
                               block=block, seed=seed, converge=converge, progress=progress)
        if out is not None:
            vals, vecs, extra = out
            info.update(extra)
            info["eigen_s"] = time.perf_counter() - t0 - t_factor
            return vals, vecs, info
        info["krylov"] = "no convergence within the basis limit; ARPACK used"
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
    with _cholmod_threads(factor.backend):
        vals, vecs = spla.eigsh(L, k=k, M=M, sigma=sigma, which="LM", OPinv=OPinv, tol=tol,
                                ncv=ncv, v0=v0, maxiter=maxiter)
    if progress is not None:
        progress(total, total)
    info.update({"solver": "arpack", "solves": count[0], "ncv": ncv,
                 "eigen_s": time.perf_counter() - t0 - t_factor})
    return vals, vecs, info


def _single_threaded_blas():
    """LAPACK's symmetric eigensolver on the small (≤ a few thousand) projected matrix gains
    little from threads and, on a loaded machine, OpenBLAS threads spin-wait: measured 24 s
    instead of 0.5 s for a 1000×1000 ``eigh`` (docs/performance.md). Limit it to one thread.

    Not threadpoolctl's ``threadpool_limits``: it saves and restores the process's pool
    sizes, so two overlapping calls in threads left OpenBLAS on one thread for good (2 -> 1);
    :func:`~pcshape._concurrency.blas_one_thread` counts its users, and the last restores."""
    from ._concurrency import blas_one_thread

    return blas_one_thread()


def _m_orthonormalise(R: np.ndarray, mass: np.ndarray, drop: float = 1e-12,
                      floor: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``R = Q B`` with ``Qᵀ M Q = I`` (eigen-decomposition of the Gram matrix, so a
    rank-deficient block loses its null directions instead of failing). Directions whose
    squared M-norm is below ``drop`` times the largest, or below ``floor``, are dropped."""
    Q, B, _ = _m_orthonormalise_inv(R, mass, drop, floor)
    return Q, B


def _gram_root(G: np.ndarray, drop: float = 1e-12, floor: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(root, V)`` with ``G ≈ V diag(root²) Vᵀ`` over the kept directions of a Gram matrix:
    eigenvalues below ``drop`` times the largest, or below ``floor``, are dropped."""
    w, V = np.linalg.eigh(G)
    keep = (w > drop * max(float(w.max()), 1e-300)) & (w > floor)
    return np.sqrt(w[keep]), V[:, keep]


def _m_orthonormalise_inv(R: np.ndarray, mass: np.ndarray, drop: float = 1e-12,
                          floor: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_m_orthonormalise` and a right inverse ``B⁺`` of ``B`` (``B B⁺ = I``)."""
    root, V = _gram_root(_gram(R, mass), drop, floor)
    inverse = V / root
    return R @ inverse, root[:, None] * V.T, inverse


def _subtract_product(X: np.ndarray, Q: np.ndarray, C: np.ndarray) -> None:
    """``X -= Q @ C`` for a tall column-major ``Q`` and a few columns ``C``, computed as
    ``(Cᵀ Qᵀ)ᵀ``: the same product, but OpenBLAS runs this orientation at 32 GF/s against
    24 GF/s for ``Q @ C`` (15k × 600 by 24 columns, 2 cores; docs/performance.md)."""
    X -= (C.T @ Q.T).T


def block_krylov(solve: Callable[[np.ndarray], np.ndarray], mass: np.ndarray, k: int, *,
                 sigma: float, tol: float = 1e-9, block: int | None = None,
                 max_basis: int | None = None, converge: int | None = None,
                 seed: int = 0, progress: Progress | None = None
                 ) -> tuple[np.ndarray, np.ndarray, dict] | None:
    """k eigenpairs nearest σ by a block Krylov method on ``S = (L - σM)^{-1} M``.

    The basis grows by blocks of ``block`` vectors ``S Q_j``, M-orthonormalised against the
    whole basis by classical Gram–Schmidt done twice (BLAS-3 matrix products, unlike
    ARPACK's vector-at-a-time Lanczos whose ``n·ncv²`` memory-bound work dominates at
    k = 300). The second pass of each block is delayed and fused with the first pass of
    the next (the "DCGS2" of Świrydowicz et al. 2021, here for blocks and the M inner
    product): one product with the basis gives both the new block's coefficients and the
    lagged block's re-orthogonalisation, one more subtracts both, so each step reads the
    basis twice instead of four times. The projection ``T = Qᵀ M S Q`` follows from those
    coefficients (below); its largest eigenvalues θ give ``λ = σ + 1/θ`` (Rayleigh–Ritz). A
    Ritz pair is converged when its residual ``‖B_{j+1} y_j‖`` is ≤ ``tol·θ`` (ARPACK's
    criterion). Multiple eigenvalues up to the block size are found directly.

    ``converge`` (default k): only the pairs nearest σ up to this count must meet ``tol``;
    the others are returned as the same basis' Ritz pairs, less converged (the fast mode's
    subsample solve asks for k' = 1.2k pairs to span a richer space, but needs only k).

    Returns ``None`` (the caller falls back to ARPACK) if ``max_basis`` is reached first.

    Parameters
    ----------
    solve : callable
        ``solve(B)`` returns ``(L − σM)⁻¹ B`` for an (n,) or (n, p) array (e.g.
        ``Factor(L − σM).solve``).
    mass : (n,) array
        The lumped mass M = diag(mass).
    k : int
        Number of eigenpairs.
    sigma : float
        The shift σ that ``solve`` was factorised at.
    tol : float
        Convergence tolerance (above; default 1e-9).
    block : int, optional
        Vectors per block; default ``max(8, min(32, k // 25))`` (measured).
    max_basis : int, optional
        Largest basis before giving up (default ``8k + 4·block``, at most n − block).
    converge : int, optional
        See above.
    seed : int
        Seed of the random start block (default 0).
    progress : callable, optional
        ``progress(done, total)``, called as the solve advances (drives a progress bar).

    Returns
    -------
    (values, vectors, info) or None
        ``values`` (k,) ascending, ``vectors`` (n, k) M-orthonormal, ``info`` a dict.
    """
    from ._args import count, real

    if not callable(solve):
        raise TypeError(f"block_krylov: solve must be a callable solve(B) -> (L - σM)⁻¹ B, got "
                        f"{solve!r}")
    mass = np.asarray(mass)
    if mass.ndim != 1 or mass.dtype.kind not in "iuf" or not (
            np.isfinite(mass).all() and (mass > 0).all()):
        raise ValueError("block_krylov: mass must be an (n,) vector, finite and > 0")
    n = len(mass)
    k = count(k, "k")
    if k >= n:
        raise ValueError(f"block_krylov: k={k} must be < n = {n}")
    sigma = real(sigma, "sigma")
    _options("block_krylov", tol=tol, block=block, max_basis=max_basis, converge=converge,
             seed=seed, progress=progress)
    converge = k if converge is None else int(min(max(converge, 1), k))
    if block is None:
        # measured (docs/performance.md): smaller blocks need a smaller basis (15k SPCL,
        # k=300: 762 / 824 / 876 / 990 vectors with blocks of 6 / 8 / 12 / 18) but make
        # narrower, slower solves and products; k/25 was fastest at 15k and 150k points
        # (k=300: 12; k=150: 8)
        block = max(8, min(32, k // 25))
    p = int(min(block, max(1, n // 4)))
    if max_basis is None:
        # np.empty below only reserves address space: pages are used as the basis grows
        max_basis = 8 * k + 4 * p
    max_basis = int(min(max_basis, n - p))
    if max_basis < k + 2 * p:
        return None
    rng = np.random.default_rng(seed)
    # column-major, so that the growing basis Q[:, :m] is one contiguous block that BLAS
    # reads in place (a C-ordered slice would be copied at every step: n·m·8 bytes)
    Q = np.empty((n, max_basis + p), order="F")
    T = np.zeros((max_basis + p, max_basis + p))
    # the lagged block: orthogonalised once against Q[:, :m], to be finished next step
    lagged, _ = _m_orthonormalise(rng.standard_normal((n, p)), mass)
    fresh = True  # exactly orthogonal to the basis (no second pass owed)
    m = solves = checks = 0
    # measured: converging k pairs needs a basis of 2.8k-3.4k vectors at k=150-300 (more at
    # small k: 6.3k at k=60; docs/performance.md), so the first O(m³) Rayleigh–Ritz check
    # waits for 2.7k; a looser tolerance needs less (30k points, k=390: 2.69k at 1e-6,
    # 2.42k at 1e-3, about 0.07k less per decade), and checks that much earlier
    decades_looser = max(0.0, float(np.log10(max(tol, 1e-10) / 1e-10)))
    check_at = min(int((2.7 - 0.07 * decades_looser) * converge), max_basis)
    last_check: tuple[int, int] | None = None
    history: list[tuple[int, int]] = []  # (basis size, converged pairs) at each check
    theta_exhausted: np.ndarray | None = None
    restarted = False
    t_solve = 0.0
    while True:
        r = lagged.shape[1]
        t = time.perf_counter()
        W = solve(mass[:, None] * lagged)  # S Q̃_j, with the lagged block Q̃_j
        t_solve += time.perf_counter() - t
        solves += r
        # what is left of S Q̃_j after the projections and is below 1e-14 of it is round-off:
        # an exhausted (invariant) Krylov space, not a new direction
        floor = 1e-28 * float(np.max(np.einsum("ij,i,ij->j", W, mass, W)))
        if progress is not None:
            progress(min(m + r, check_at), check_at + p)
        if m == 0 or fresh:
            Qj, Rinv = lagged, np.eye(r)
            s = np.zeros((m, r))
            c = Q[:, :m].T @ (mass[:, None] * W) if m else np.zeros((0, r))
            if m:
                _subtract_product(W, Q[:, :m], c)
            d = (mass[:, None] * Qj).T @ W
        else:
            # the lagged block goes in as the basis' provisional last block, so that one
            # product also gives its own Gram matrix and Q̃_jᵀ M W (the block-Lanczos
            # diagonal block) besides the coefficients against Qo
            Q[:, m:m + r] = lagged
            both = np.empty((n, 2 * r), order="F")
            both[:, :r] = lagged
            both[:, r:] = W
            coef = Q[:, :m + r].T @ (mass[:, None] * both)
            s, c = coef[:m, :r], coef[:m, r:]
            _subtract_product(both, Q[:, :m], coef[:m])
            # Q̃_j = Q_j R + Qo s: the lagged block's second pass. Its Gram matrix is
            # Q̃_jᵀ M Q̃_j - sᵀ s (Qo is M-orthonormal; s is ~1e-8, so nothing cancels)
            root, V = _gram_root(coef[m:, :r] - s.T @ s)
            Rinv = V / root
            Qj = both[:, :r] @ Rinv  # (Q̃_j - Qo s) R⁺, as _m_orthonormalise_inv
            # Q_jᵀ M W = R⁺ᵀ (Q̃_j - Qo s)ᵀ M W, taken before W's first pass (the two
            # differ by Q_jᵀ M Qo c, at round-off)
            d = Rinv.T @ (coef[m:, r:] - s.T @ c)
            W = both[:, r:]
            del both
        # S Q_j R = W - S Qo s, so Qoᵀ M S Q_j = (c - T_old s) R⁺ and, as M S is symmetric,
        # Q_jᵀ M S Q_j = (Q_jᵀ M W - (Qoᵀ M S Q_j)ᵀ s) R⁺
        T_oj = (c - T[:m, :m] @ s) @ Rinv
        T_jj = (d - T_oj.T @ s) @ Rinv
        _subtract_product(W, Qj, d)
        rj = Qj.shape[1]
        cur = slice(m, m + rj)
        Q[:, cur] = Qj
        T[:m, cur] = T_oj
        T[cur, :m] = T_oj.T
        T[cur, cur] = 0.5 * (T_jj + T_jj.T)
        m += rj
        # W is S Q_j's part outside the basis, orthogonalised once: the next lagged block
        lagged, B = _m_orthonormalise(W, mass, floor=floor)
        fresh = False
        coupling = B @ Rinv  # S Q_j = ... + Q̃_{j+1} B R⁺
        del W
        if m < k and m + p > max_basis:
            return None
        if m >= k and (m >= check_at or m + lagged.shape[1] > max_basis
                       or lagged.shape[1] == 0):
            import scipy.linalg as sla

            checks += 1
            Tm = T[:m, :m]
            # all pairs by divide and conquer, then the top k: 0.20 s against 0.24 s for
            # the k-subset driver at m = 876 (docs/performance.md)
            with _single_threaded_blas():
                theta, Y = sla.eigh(0.5 * (Tm + Tm.T), driver="evd", overwrite_a=True,
                                    check_finite=False)
            theta, Y = theta[m - k:][::-1], Y[:, m - k:][:, ::-1]
            res = (np.linalg.norm(coupling @ Y[cur, :], axis=0) if lagged.shape[1]
                   else np.zeros(k))
            conv = (res <= tol * np.abs(theta))[:converge]
            # an exhausted (invariant) space holds each eigenvalue it reaches at most `p`
            # times, so one of higher multiplicity may hide more copies below the k-th: once
            # that has happened, accept only when a whole fresh restart, explored to its own
            # exhaustion, leaves the k wanted values as they were
            exhausted = lagged.shape[1] == 0
            if not (restarted or exhausted):
                settled = True
            else:
                settled = exhausted and theta_exhausted is not None and np.allclose(
                    theta[:converge], theta_exhausted[:converge], rtol=100 * max(tol, 1e-13),
                    atol=0.0)
            if exhausted:
                theta_exhausted = theta
            if conv.all() and settled:
                history.append((m, converge))
                break
            if m + p > max_basis:
                return None
            # pairs converge about linearly in the basis size (docs/performance.md): from the
            # second check on, aim at where the last two checks' rate reaches all k pairs.
            # After the first, use the lowest rate measured near the end of convergence, 1.9
            # to 2.9 basis vectors per pair (15k and 50k points, k = 150 and 300), so as not
            # to overshoot; with no progress since the last check, grow by 5 %
            n_conv = int(conv.sum())
            history.append((m, n_conv))
            if last_check is None:
                need = 2.0 * (converge - n_conv)
            elif n_conv > last_check[1]:
                need = (m - last_check[0]) / (n_conv - last_check[1]) * (converge - n_conv)
            else:
                need = 0.05 * m
            last_check = (m, n_conv)
            check_at = m + max(p, -(-int(need) // p) * p)
        if lagged.shape[1] == 0:  # exhausted invariant subspace without convergence: restart fresh
            lagged, _ = _m_orthonormalise(rng.standard_normal((n, p)), mass)
            for _ in range(2):
                _subtract_product(lagged, Q[:, :m], Q[:, :m].T @ (mass[:, None] * lagged))
            lagged, _ = _m_orthonormalise(lagged, mass)
            fresh = restarted = True
    if progress is not None:
        progress(check_at + p, check_at + p)
    vecs = Q[:, :m] @ Y
    del Q
    vals = sigma + 1.0 / theta
    info = {"solver": "block-krylov", "block": p, "basis": m, "solves": solves,
            "rr_checks": checks, "solve_s": t_solve, "checks_at": history}
    return vals, vecs, info


# parameters of an operator that are measured from the data (its point spacing and what
# follows from it) and must be re-measured on a subsample rather than copied
_DATA_DEPENDENT = {"epsilon", "epsilon_given", "t", "radius", "h", "method", "area_scale"}


def voxel_subsample(points: np.ndarray, n_target: int, *, iterations: int = 24) -> np.ndarray:
    """Indices of about ``n_target`` points, one per occupied cell of a cubic grid.

    The cell size is found by a few secant steps on the number of occupied cells (which
    grows like 1/h² on a surface); the result is a near-uniform subsample of the surface.

    Parameters
    ----------
    points : (n, 3) array
    n_target : int
        Wanted number of points (all n when ``n_target ≥ n``); met within 5 % when the
        secant steps allow.
    iterations : int
        Most secant steps (default 24); the closest count found is kept.

    Returns
    -------
    (m,) int64 array
        Sorted indices into ``points``.
    """
    from ._args import count

    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3 or points.dtype.kind not in "iuf":
        raise ValueError(f"voxel_subsample: points must be a numeric (n, 3) array, got "
                         f"{points.dtype} of shape {points.shape}")
    n_target = count(n_target, "n_target")  # 0 divided by zero; 2.5 and True were taken
    iterations = count(iterations, "iterations")
    n = len(points)
    if n_target >= n:
        return np.arange(n)
    if not np.isfinite(points).all():
        # all-NaN points gave [0]: the grid has no cells
        raise ValueError(f"voxel_subsample: {int((~np.isfinite(points).all(axis=1)).sum())} of "
                         f"{n} points have NaN or inf coordinates (PointCloud drops them)")
    lo = points.min(axis=0)
    extent = float((points.max(axis=0) - lo).max()) or 1.0
    h = extent / np.sqrt(n_target)
    best = None
    for _ in range(iterations):
        key = np.floor((points - lo) / h).astype(np.int64)
        key = (key[:, 0] << 42) + (key[:, 1] << 21) + key[:, 2]
        _, idx = np.unique(key, return_index=True)
        if best is None or abs(len(idx) - n_target) < abs(len(best) - n_target):
            best = idx
        if abs(len(idx) - n_target) <= 0.05 * n_target:
            break
        h *= np.sqrt(len(idx) / n_target)
    return np.sort(best)


def _sub_operator(op: Any, idx: np.ndarray) -> Any:
    import inspect

    from .operator import METHODS, builder, laplacian

    method = getattr(op, "method", None)
    points = getattr(op, "points", None)
    if method is None or points is None:
        raise ValueError("method='fast' needs a LaplaceOperator (it rebuilds the operator on a "
                         "subsample of op.points); use method='exact' for bare matrices")
    if method not in METHODS:
        raise ValueError(f"method='fast' cannot rebuild a {method!r} operator")
    accepted = inspect.signature(builder(method)).parameters
    kwargs = {k: v for k, v in dict(op.params).items()
              if k in accepted and k not in _DATA_DEPENDENT}
    from ._concurrency import quiet_notes

    # the subsample's own notes (e.g. its components) repeat what the full operator said;
    # only those are hidden, and only in this thread (warnings of other kinds still show)
    with quiet_notes():
        return laplacian(points[idx], method=method, **kwargs)


def _gram(X: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """``Xᵀ diag(mass) X`` by a symmetric rank-k update (half the flops of a product)."""
    from scipy.linalg.blas import dsyrk

    Y = np.sqrt(mass)[:, None] * X
    # hand BLAS the layout Y already has: a column-major Y as is (trans=1 gives Yᵀ Y), a
    # row-major one as its column-major transpose (trans=0); the other way round costs a
    # copy (1.55 ms against 0.46 ms for 15k × 12)
    if Y.flags.f_contiguous:
        U = dsyrk(1.0, Y, trans=1, lower=0)
    else:
        U = dsyrk(1.0, Y.T, trans=0, lower=0)
    return np.triu(U) + np.triu(U, 1).T


def _permute_symmetric(A: sp.csr_matrix, order: np.ndarray, inverse: np.ndarray) -> sp.csr_matrix:
    """``A[order][:, order]`` for a square CSR matrix: rows gathered, column indices renamed."""
    B = A[order]
    B.indices = inverse[B.indices].astype(B.indices.dtype, copy=False)
    B.has_sorted_indices = False
    return B


def interpolation_matrix(source: np.ndarray, target: np.ndarray, *, neighbors: int = 4
                         ) -> sp.csr_matrix:
    """Sparse ``(len(target), len(source))`` matrix of inverse-squared-distance weights of
    each target point's ``neighbors`` nearest source points (rows sum to 1; a target that
    coincides with a source point takes its value).

    Parameters
    ----------
    source : (m, 3) array
        Points the values are known at.
    target : (n, 3) array
        Points to interpolate to.
    neighbors : int
        Source points per target (default 4; at most m).
    """
    from scipy.spatial import cKDTree

    from ._args import count

    neighbors = count(neighbors, "neighbors")
    source, target = np.asarray(source), np.asarray(target)
    for name, arr in (("source", source), ("target", target)):
        if arr.ndim != 2 or arr.dtype.kind not in "iuf" or not np.isfinite(arr).all():
            raise ValueError(f"interpolation_matrix: {name} must be a finite numeric (m, d) "
                             f"array, got {arr.dtype} of shape {arr.shape}")
    if len(source) == 0 or source.shape[1] != target.shape[1]:
        raise ValueError(f"interpolation_matrix: source {source.shape} and target "
                         f"{target.shape} must be non-empty point sets of one dimension")
    kk = int(min(neighbors, len(source)))
    dist, nb = cKDTree(source).query(target, k=kk, workers=-1)
    if dist.ndim == 1:
        dist, nb = dist[:, None], nb[:, None]
    w = 1.0 / np.maximum(dist, 1e-12 * (float(dist.max()) or 1.0)) ** 2
    w /= w.sum(axis=1, keepdims=True)
    nt = len(target)
    return sp.csr_matrix((w.ravel(), nb.ravel(), np.arange(0, nt * kk + 1, kk)),
                         shape=(nt, len(source)))


# The fast mode's acceptance test: every returned pair's residual ‖L x − θ M x‖ (M⁻¹ norm,
# M-normalised x) below this share of max(θ, θ_{k/10}). Measured with n/6 subsamples: at
# most 0.03–0.12 on the built-in torus, fused spheres and ball-and-cube (20k points, 100
# pairs), 0.15 / 0.30 on the armadillo (50k / 150k points, 300 pairs), and 1.08 on the
# mechanical part (20k, 100 pairs), whose fins the 3.3k-point subsample did not resolve:
# one pair missing, eigenvalues off by up to 27 %, HKS correlation 0.79 with the exact
# one. With n/4 and n/3 there: 0.20 and 0.05 (HKS 0.998 and 0.9997).
FAST_MAX_RESIDUAL = 0.5


def jacobi_radius(L: sp.spmatrix, *, steps: int = 24) -> float:
    """Largest eigenvalue of ``D⁻¹ L`` (D = diag L), which bounds a damped Jacobi step.

    ``steps`` Lanczos steps on ``D^-½ L D^-½`` (its symmetric part, for the PCDL) from a
    fixed start; their largest Ritz value is a lower bound within ~2 % of the true one
    (measured), raised by 5 % and capped by Gershgorin's bound ``max_i Σ_j |L_ij| / L_ii``
    (what a zero or negative diagonal also gives). Measured radii: 1.36–1.38 for the SPCL
    (15k–150k points), 1.43 for the PCDL, 1.98 for robust_laplacian.

    Parameters
    ----------
    L : (n, n) sparse matrix
        The stiffness matrix (symmetric or, for the PCDL, not).
    steps : int
        Lanczos steps (default 24).

    Returns
    -------
    float
        The estimate of ρ(D⁻¹L); 2 when n < 3 or a diagonal entry is ≤ 0.
    """
    from ._args import count

    steps = count(steps, "steps")
    L = sp.csr_matrix(L, dtype=np.float64)
    n = L.shape[0]
    if L.shape[1] != n:
        raise ValueError(f"jacobi_radius: L must be square, got shape {L.shape}")
    d = L.diagonal()
    if n < 3 or np.any(d <= 0):
        return 2.0
    gershgorin = float((abs(L).sum(axis=1).A1 / d).max())
    root = 1.0 / np.sqrt(d)
    probe = np.cos(np.arange(n) * 78.233)
    Lp, LTp = L @ probe, L.T @ probe
    symmetric = np.linalg.norm(Lp - LTp) <= 1e-12 * np.linalg.norm(Lp)
    LT = L.T  # a view: products with it need no transposed copy

    def matvec(x: np.ndarray) -> np.ndarray:
        y = root * x
        return root * (L @ y if symmetric else 0.5 * (L @ y + LT @ y))

    q = 1.0 + np.sin(np.arange(n) * 12.9898) * 0.5  # fixed, reproducible, not smooth
    q /= np.linalg.norm(q)
    q_prev = np.zeros(n)
    alpha, beta = [], [0.0]
    for _ in range(int(min(steps, n))):
        w = matvec(q) - beta[-1] * q_prev
        a = float(q @ w)
        w -= a * q
        alpha.append(a)
        b = float(np.linalg.norm(w))
        if b <= 1e-12 * max(abs(a), 1.0):
            break
        beta.append(b)
        q_prev, q = q, w / b
    from scipy.linalg import eigvalsh_tridiagonal

    top = float(eigvalsh_tridiagonal(np.array(alpha), np.array(beta[1:len(alpha)]))[-1])
    return float(min(1.05 * top, gershgorin))


def check_fast_options(n_sub: int | None = None, extra: float = 1.2, smoothing_steps: int = 1,
                       sweeps: int = 10, omega: float | None = None, sub_tol: float = 1e-2
                       ) -> tuple[int | None, float, int, int, float | None, float]:
    """:func:`fast_subspace`'s tuning options, checked by name (``n_sub=-1`` was taken and
    ``sweeps='a'`` died in int()); returns them as ints and floats."""
    from ._args import count, positive, real

    return (None if n_sub is None else count(n_sub, "n_sub"), positive(extra, "extra"),
            count(smoothing_steps, "smoothing_steps"), count(sweeps, "sweeps", 0),
            None if omega is None else positive(omega, "omega"),
            real(sub_tol, "sub_tol", 0.0, 1.0, hi_open=True))


def fast_subspace(op: Any, L: sp.csr_matrix, mass: np.ndarray, k: int, *,
                  n_sub: int | None = None, extra: float = 1.2, smoothing_steps: int = 1,
                  sweeps: int = 10, omega: float | None = None, sub_tol: float = 1e-2,
                  seed: int = 0, progress: Progress | None = None
                  ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Approximate k smallest eigenpairs: solve on a subsample, extend, smooth, Rayleigh–Ritz.

    1. A near-uniform voxel subsample of ``n_sub`` points (default ``max(20·k', n/6)``
       with ``k' = extra·k``) gets its own operator, built by the same method and
       parameters as ``op``; its k' lowest eigenpairs are solved to ``sub_tol``.
    2. They are extended to all points by inverse-squared-distance weights of the 4
       nearest subsample points, giving a basis ``X`` (n × k').
    3. ``smoothing_steps`` times: ``sweeps`` damped Jacobi steps on each Ritz vector's
       residual, ``x ← x − ω D⁻¹ (L x − θ M x)`` (D = diag L), which remove the
       interpolation's rough high-frequency error (sparse products only), then one
       Rayleigh–Ritz of ``(L, M)`` on span(X) (the dense, O(n·k'²) part). The default
       ``ω = 1.5 / ρ(D⁻¹L)`` (:func:`jacobi_radius`, measured on the subsample's operator)
       damps the top of the spectrum by at least a factor 2 per sweep and the middle as
       fast as that allows: 1.1 for the SPCL, 0.76 for robust_laplacian.

    4. Each pair's residual ``‖L x − θ M x‖`` (M⁻¹ norm) is checked: if one exceeds
       ``FAST_MAX_RESIDUAL`` (1/2) of ``max(θ, θ_{k/10}, θ_nz)`` (θ_nz the smallest θ above
       the operator's zero tolerance, :func:`pcshape.spectrum.zero_tolerance`, or when all k
       are zero modes the subsample's smallest such eigenvalue), the subsample did not
       resolve the shape (thin walls or fins narrower than its spacing) and the solve is
       repeated with a
       subsample twice as large, up to n/2; past that the exact solve is used, with a
       :class:`~pcshape.errors.PcshapeWarning` — and at once when a larger subsample
       leaves no smaller a residual, stops growing or loses pairs. ``info["attempts"]``
       says how many were
       needed.

    The eigenvalues are Rayleigh quotients of the full operator (upper bounds, by the
    min–max principle). Accuracy and speed against the exact solve, and how the defaults
    were measured: docs/performance.md.

    Parameters
    ----------
    op : LaplaceOperator
        The operator of ``L`` (its ``points``, ``method`` and ``params`` rebuild it on the
        subsample).
    L : (n, n) sparse matrix
        The stiffness matrix (the SPCL's Ŵ, paper eq. W-hat), symmetric.
    mass : (n,) array
        The lumped mass M = diag(mass) (A/3 per point), > 0.
    k : int
        Number of eigenpairs.
    n_sub : int, optional
        Subsample size (step 1).
    extra : float
        k' = extra·k pairs are solved on the subsample (default 1.2, at least k + 8).
    smoothing_steps : int
        Smoothing-and-Rayleigh–Ritz rounds (step 3), ≥ 1 (default 1).
    sweeps : int
        Damped Jacobi sweeps per round, ≥ 0 (default 10).
    omega : float, optional
        Jacobi damping ω > 0 (default above).
    sub_tol : float
        Tolerance of the subsample's solve (default 1e-2).
    seed : int
        Seed of the solves' start vectors (default 0).
    progress : callable, optional
        ``progress(done, total)``, called as the solve advances (drives a progress bar).

    Returns
    -------
    values : (k,) array
    vectors : (n, k) array
        M-orthonormal, in the input's point order.
    info : dict
        Subsample size, attempts, residuals and timings (after a fallback to the exact
        solve, that solve's info with ``fast_fallback="exact"``).
    """
    import warnings

    from scipy.spatial import cKDTree

    from ._concurrency import quiet_notes
    from .errors import PcshapeWarning
    from .spectrum import eigensystem, zero_tolerance

    if getattr(op, "points", None) is None or getattr(op, "method", None) is None:
        raise ValueError("method='fast' needs a LaplaceOperator (it rebuilds the operator on a "
                         "subsample of op.points); use method='exact' for bare matrices")
    from ._args import count

    n = _problem(L, mass, "fast_subspace")
    k = count(k, "k")
    if k > n - 2:
        raise ValueError(f"fast_subspace: k={k} must be at most n - 2 = {n - 2}")
    n_sub, extra, smoothing_steps, sweeps, omega, sub_tol = check_fast_options(
        n_sub, extra, smoothing_steps, sweeps, omega, sub_tol)
    _options("fast_subspace", seed=seed, progress=progress)
    t0 = time.perf_counter()
    kx = int(min(max(k + 8, round(extra * k)), n - 2))
    if n_sub is None:
        # measured at 150k×300 (docs/performance.md): n/10 gave HKS(t=0.001) correlation 0.976
        # with the exact mode, n/5 0.993 (6 sweeps); with 10 sweeps n/6 gives 0.994 in less
        # time than n/5 with 8, and n/7.5 (12 sweeps) drops to 0.987
        n_sub = max(20 * kx, n // 6)
    points = np.asarray(op.points, dtype=np.float64)
    L_input, mass_input = L, mass
    # The sweeps' sparse products L @ X (n × k') dominate the refinement; in input order
    # (often random) each row gathers neighbour rows of X from all over memory. In KD-tree
    # leaf order neighbours are close in memory: measured 2.6x faster products
    # at 150k × 390 (docs/performance.md). The result is returned in input order.
    order = cKDTree(points, leafsize=16).indices
    inverse = np.empty_like(order)
    inverse[order] = np.arange(n)
    L = _permute_symmetric(sp.csr_matrix(L), order, inverse)
    mass = np.asarray(mass, dtype=np.float64)[order]
    # the sweeps only smooth a basis whose own error is ~1 % (the subsample's): they run in
    # float32, twice as fast as in float64 (memory traffic), and the Rayleigh–Ritz that
    # follows is in float64 with a float64 product, so the values are still the full
    # operator's Rayleigh quotients and the vectors M-orthonormal to round-off
    L32 = sp.csr_matrix((L.data.astype(np.float32), L.indices, L.indptr), shape=L.shape)
    root_mass = np.sqrt(mass)
    # an isolated point (no neighbour within the kernel's cut-off) has a zero row: 1/0 made
    # the sweeps NaN and the fast mode lost every pair (milk_cartoon, the table scene). Its
    # row needs no smoothing: the point is its own component, exactly a zero mode
    diagonal = L.diagonal()
    step_base = np.divide(1.0, diagonal, out=np.zeros_like(diagonal), where=diagonal > 0)
    from .solver_kernels import csr_times_dense, jacobi_update

    def rayleigh_ritz(X: np.ndarray, LX: np.ndarray, n_keep: int, last: bool
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        # in the basis Y = M^½ X (scaled in place: no n × k' temporaries), G = YᵀY and
        # H = Yᵀ M^-½ L X; the Ritz vectors are M^-½ Y C. After the last step also each
        # pair's residual ‖L x − θ M x‖ in the M⁻¹ norm, = ‖M^-½ L X C − θ Y C‖
        X *= root_mass[:, None]
        LX /= root_mass[:, None]
        G = X.T @ X
        g, V = np.linalg.eigh(0.5 * (G + G.T))
        keep = g > 1e-10 * g.max()
        V = V[:, keep] / np.sqrt(g[keep])
        H = V.T @ (X.T @ LX) @ V
        with _single_threaded_blas():
            theta, Y = np.linalg.eigh(0.5 * (H + H.T))
        C = V @ Y[:, :n_keep]
        theta = theta[:n_keep]
        ritz = X @ C
        residual = None
        if last:
            # ‖r_j‖² = ‖(M^-½ L X C)_j‖² − θ_j², as the columns of Y C are orthonormal with
            # Rayleigh quotients θ; by row blocks, so no n × k temporary
            squares = np.zeros(len(theta))
            for start in range(0, X.shape[0], 16384):
                block = LX[start:start + 16384] @ C
                squares += np.einsum("ij,ij->j", block, block)
            residual = np.sqrt(np.maximum(squares - theta ** 2, 0.0))
        ritz /= root_mass[:, None]
        return theta, ritz, residual

    zero_tol = zero_tolerance(L, mass)  # the operator's own (docs/spectrum.md)

    def subsample(size: int) -> np.ndarray:
        idx = voxel_subsample(points, int(min(n, size)))
        return np.arange(n) if len(idx) < kx + 2 else idx

    def attempt(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict, float]:
        t_start = time.perf_counter()
        sub = _sub_operator(op, idx)
        t_op = time.perf_counter() - t_start
        if progress is not None:
            progress(1, smoothing_steps + 3)
        # the k' - k extra pairs only enrich the space the full problem is solved in: only
        # the lowest k must converge (150k × 300: subsample basis 686 instead of 812, fast
        # mode 15.3 s instead of 17.0 s, HKS t = 0.001 0.9943 against 0.9944)
        with quiet_notes():
            # the subsample's notes (its components, a clamped k) are not the user's cloud's:
            # a 3,300-point cloud of 13 parts warned of "2 components (sizes 669, 85)"
            es = eigensystem(sub, kx, method="exact", tol=sub_tol, seed=seed, cache=False,
                             converge=min(k, kx))
        sub_values, sub_vectors = es.values, es.vectors
        sub_values = np.asarray(sub_values, dtype=np.float64)
        del es
        w = 1.5 / jacobi_radius(sub.stiffness) if omega is None else float(omega)
        t_sub = time.perf_counter() - t_start - t_op
        if progress is not None:
            progress(2, smoothing_steps + 3)
        U = interpolation_matrix(sub.points, points[order], neighbors=4)
        X = csr_times_dense(U, sub_vectors.astype(np.float32))
        theta = np.asarray(sub_values, dtype=np.float64).copy()
        del sub_vectors, U
        # the subsample's eigenvalues stand in for the Ritz values of the first sweeps: a
        # Rayleigh–Ritz costs ~3 sparse products' worth of dense work, so it is spent only
        # after each group of sweeps
        step_size = w * step_base
        residual = None
        for step in range(smoothing_steps):
            last = step == smoothing_steps - 1
            X32 = X if X.dtype == np.float32 else X.astype(np.float32)
            del X
            LX32 = csr_times_dense(L32, X32)
            for sweep in range(sweeps):
                jacobi_update(X32, LX32, theta, mass, step_size)  # x <- x - ω D⁻¹ (L x - θ M x)
                if sweep < sweeps - 1:
                    csr_times_dense(L32, X32, out=LX32)
            del LX32
            X = X32.astype(np.float64)
            del X32
            theta, X, residual = rayleigh_ritz(X, csr_times_dense(L, X), k if last else kx, last)
            if progress is not None:
                progress(3 + step, smoothing_steps + 3)
        # a pair whose residual is a large part of its value may lie far from any
        # eigenpair (|λ − θ| ≤ ‖r‖ only brackets it). The lowest pairs are measured against
        # the scale of the low spectrum, θ at k/10 (and zero modes against the smallest
        # clearly non-zero value), not their own small values: on a large cloud their
        # leftover high-frequency residue is a large share of θ yet harmless (docs)
        part = {"n_sub": int(len(idx)), "omega": w, "sub_operator_s": t_op, "sub_eigen_s": t_sub,
                "extend_refine_s": time.perf_counter() - t_start - t_op - t_sub}
        if len(theta) < k or not np.isfinite(theta).all():
            # the subsample's space lost pairs (a small component of the cloud with no or too
            # few samples makes the interpolated basis rank-deficient): not an approximation
            part["relative_residual_max"] = float("inf")
            part["lost_pairs"] = int(k - len(theta))
            return theta, X, part, float("inf")
        # zero modes by the operator's own tolerance, and the low spectrum's scale from the
        # subsample's k' > k values when all k computed ones are zero modes: a relative test on
        # theta kept k = 1's lone zero mode (1e-16) as the floor, so its round-off residual
        # read 9.7e6 and every k = 1 solve warned and was redone exactly
        nonzero = theta[theta > zero_tol]
        if not len(nonzero):
            nonzero = sub_values[sub_values > zero_tol]
        floor = max(float(nonzero.min()) if len(nonzero) else 1.0,
                    float(theta[min(len(theta) - 1, max(1, len(theta) // 10))]))
        worst = float(np.max(residual / np.maximum(theta, floor)))
        part["relative_residual_max"] = worst
        return theta, X, part, worst

    tried: list[tuple[int, float]] = []
    idx = subsample(int(n_sub))
    while True:
        theta, X, part, worst = attempt(idx)
        tried.append((part["n_sub"], round(worst, 4)))
        if worst <= FAST_MAX_RESIDUAL:
            break
        # Give up on subsamples when they are half the cloud, lost pairs, stop growing (the
        # voxel grid may give fewer points than asked: rops_cloud looped for 10 minutes) or
        # stop helping (a larger subsample that leaves a larger residual will not converge:
        # each futile try costs more than the last, and --fast ended up slower than exact)
        if "lost_pairs" not in part and part["n_sub"] < n // 2 and not (
                len(tried) > 1 and worst >= tried[-2][1]):
            idx = subsample(min(2 * part["n_sub"], n // 2))
            if len(idx) > part["n_sub"]:
                continue
        why = (f"lost {part['lost_pairs']} of the {k} pairs (small separate parts of the "
               "cloud)" if "lost_pairs" in part else
               f"did not resolve this shape (relative residual up to {worst:.2f} > "
               f"{FAST_MAX_RESIDUAL})")
        warnings.warn(
            "method='fast': subsamples of " + ", ".join(f"{m}" for m, _ in tried)
            + f" of {n} points {why}; solved exactly instead", PcshapeWarning,
            stacklevel=user_stacklevel())
        mass_in = np.asarray(mass_input, dtype=np.float64)
        L_in = sp.csr_matrix(L_input)
        vals, vecs, exact_info = shift_invert(L_in, mass_in, k, sigma=default_shift(L_in, mass_in),
                                              seed=seed, progress=progress)
        exact_info.update({"fast_fallback": "exact", "fast_attempts": tried})
        return vals, vecs, exact_info
    X = X[inverse]
    info = {"solver": "fast-subspace", "k_sub": kx, "smoothing_steps": smoothing_steps,
            "sweeps": sweeps, **part, "attempts": len(tried),
            "seconds_all": time.perf_counter() - t0}
    if len(tried) > 1:
        info["n_sub_tried"] = ",".join(str(m) for m, _ in tried)
    if progress is not None:
        progress(smoothing_steps + 3, smoothing_steps + 3)
    return theta[:k], X, info


__all__ = ["dense_eigh", "shift_invert", "block_krylov", "fast_subspace", "jacobi_radius", "voxel_subsample", "interpolation_matrix", "default_shift", "Factor", "have_cholmod", "cholmod_blas"]
