"""The eigensystem of a Laplace operator: the generalised problem ``L φ = λ M φ``.

Paper: the SPCL's eigenproblem ``Ŵ φ = λ · diag(A/3) · φ``; the heat kernel and every
signature in :mod:`pcshape.signatures` are built from its k smallest eigenpairs.
How the solver was chosen, with figures: ``docs/spectrum.md`` and ``docs/performance.md``.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
import scipy.sparse as sp

from ._args import count, user_stacklevel
from .errors import PcshapeWarning

FORMAT = "pcshape.eigensystem/1"
CACHE_ENV = "PCSHAPE_CACHE"
# LAPACK on the dense matrix costs ~n³: 3.7 s CPU at n = 3000 (k = 20) against 0.23 s for
# shift-invert ARPACK, so ~0.03 s at 600, where it matches ARPACK's fixed overheads
# (docs/spectrum.md). It is always used when k >= n - 1, where ARPACK cannot run.
DENSE_MAX_POINTS = 600
#: in ``method="fast"``, the components of a disconnected operator smaller than this are
#: solved exactly (the fast mode gains 1.4x at 15,000 points, 3x from 50,000)
FAST_MIN_POINTS = 15_000
# From this many eigenpairs on, the block Krylov solver beats ARPACK (ARPACK's n·ncv²
# vector-at-a-time orthogonalisation grows with k²; measured: docs/performance.md).
KRYLOV_MIN_K = 150


@dataclass(frozen=True, eq=False)
class Eigensystem:
    """The k smallest eigenpairs of ``L φ = λ M φ`` (paper: Ŵφ = λ·diag(A/3)·φ).

    Attributes
    ----------
    values : (k,) float64
        Eigenvalues λ, ascending, λ_0 ≈ 0 (one zero per connected component).
    vectors : (n, k) float64
        Eigenvectors φ, mass-orthonormal: ``Φᵀ M Φ = I``.
    mass : (n,) float64
        The mass vector M used: the eigensystem's own copy of the operator's (normalising
        it in place changed ``op.mass``, and every later solve of ``op``).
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
        """The first ``k`` eigenpairs (1 ≤ k ≤ ``self.k``), in arrays of their own (copies: a
        view of this one's would change with it)."""
        from ._args import is_real

        # None, NaN, inf and a list died in int() with their own messages
        if not is_real(k) or not np.isfinite(k) or int(k) != k or not 1 <= k <= len(self.values):
            raise ValueError(f"k must be an integer in 1..{len(self.values)}, got {k!r}")
        k = int(k)
        # params["k"] said the old count (truncated(5) of 20 pairs: 20)
        params = {**self.params, "k": k} if "k" in self.params else dict(self.params)
        return Eigensystem(self.values[:k].copy(), np.ascontiguousarray(self.vectors[:, :k]),
                           self.mass.copy(), params)

    def save(self, path: str | os.PathLike, *, key: str = "") -> None:
        """Save to ``.npz`` (atomically: a crash leaves the old file or the new one).

        ``params`` is stored as JSON so that :meth:`load` gives back an equal dict: tuples
        and NumPy arrays are tagged and restored as such, NumPy scalars become the Python
        int, float or bool of the same value. Anything else JSON cannot hold (a Path, an
        object) is stored as its ``str()``, as are non-string dict keys (JSON's rule).
        """
        from .io.atomic import atomic_write

        with atomic_write(path, mode="wb") as fh:
            np.savez(fh, values=self.values, vectors=self.vectors, mass=self.mass,
                     params=np.array(json.dumps(_json_safe(self.params), default=str)),
                     format=np.array(FORMAT), key=np.array(key))

    @classmethod
    def load(cls, path: str | os.PathLike, *, key: str | None = None) -> "Eigensystem":
        """Load an eigensystem written by :meth:`save`.

        Raises :class:`~pcshape.errors.InputError` naming the file for anything that is not
        a complete, consistent pcshape eigensystem (or, with ``key``, not the one asked for).
        """
        from .errors import InputError

        if isinstance(path, bytes):
            path = os.fsdecode(path)
        if not isinstance(path, (str, os.PathLike)):
            # None, a dict: os.stat's "path should be string, bytes, os.PathLike or integer"
            raise TypeError(f"Eigensystem.load: path must be a file path, got "
                            f"{type(path).__name__}")
        if not os.path.exists(path):
            raise InputError("no such eigensystem file", path)
        if not os.path.isfile(path):  # a FIFO would block open() forever, a device never end
            raise InputError("not a regular file (an eigensystem is an .npz file)", path)
        try:
            with open(path, "rb") as fh:
                magic = fh.read(4)
        except OSError as exc:
            raise InputError(f"cannot read eigensystem ({exc.strerror or exc})", path) from None
        if magic != b"PK\x03\x04":  # an .npz is a zip archive; anything else is not ours
            raise InputError("not a pcshape eigensystem file (an .npz written by "
                             "Eigensystem.save or pcshape hks --save-eig)", path)
        try:
            # our own handle: NumPy leaks its own when a torn archive fails to open
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
                if "format" not in data.files or str(data["format"]) != FORMAT:
                    raise InputError("not a pcshape eigensystem file", path)
                if key is not None and ("key" not in data.files or str(data["key"]) != key):
                    raise InputError("eigensystem file is for another operator or parameters",
                                     path)
                values = np.asarray(data["values"], dtype=np.float64)
                vectors = np.asarray(data["vectors"], dtype=np.float64)
                mass = np.asarray(data["mass"], dtype=np.float64)
                params = json.loads(str(data["params"]), object_hook=_json_restore)
        except InputError:
            raise
        except Exception as exc:  # zip errors, truncation, missing keys, bad JSON...
            raise InputError(f"cannot read eigensystem ({type(exc).__name__}: {exc})",
                             path) from None
        if (values.ndim != 1 or vectors.ndim != 2 or mass.ndim != 1
                or vectors.shape != (len(mass), len(values))):
            raise InputError(f"inconsistent eigensystem arrays (values {values.shape}, "
                             f"vectors {vectors.shape}, mass {mass.shape})", path)
        if not (np.isfinite(values).all() and np.isfinite(mass).all()):
            raise InputError("eigensystem holds non-finite numbers", path)
        return cls(values=values, vectors=vectors, mass=mass, params=params)


# JSON has lists only: tuples (info["checks_at"] from k = 150 on) and arrays came back as lists
# and strings ('[0 1 2]'), so a cached eigensystem's params differed from the fresh solve's
_TUPLE, _ARRAY = "__pcshape_tuple__", "__pcshape_ndarray__"


def _json_safe(obj: Any) -> Any:
    """``obj`` with tuples and NumPy arrays tagged and NumPy scalars as Python ones."""
    if isinstance(obj, dict):
        return {key: _json_safe(value) for key, value in obj.items()}
    if isinstance(obj, tuple):
        return {_TUPLE: [_json_safe(v) for v in obj]}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "biuf":
            return {_ARRAY: obj.tolist(), "dtype": obj.dtype.str, "shape": list(obj.shape)}
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item() if obj.dtype.kind in "biuf" else str(obj)
    return obj


def _json_restore(obj: dict) -> Any:
    """The inverse of :func:`_json_safe` (a ``json.loads`` object hook)."""
    if len(obj) == 1 and _TUPLE in obj:
        return tuple(obj[_TUPLE])
    if _ARRAY in obj and set(obj) == {_ARRAY, "dtype", "shape"}:
        return np.asarray(obj[_ARRAY], dtype=np.dtype(obj["dtype"])).reshape(obj["shape"])
    return obj


def operator_key(L: sp.spmatrix, mass: np.ndarray, params: dict[str, Any]) -> str:
    """A hash of the operator's matrices and the solver parameters (the cache key)."""
    L = sp.csr_matrix(L)
    L.sum_duplicates()
    L.sort_indices()
    h = hashlib.blake2b(digest_size=20)
    h.update(FORMAT.encode())
    h.update(np.asarray(L.shape, dtype=np.int64).tobytes())
    for arr, dtype in ((L.indptr, np.int64), (L.indices, np.int64), (L.data, np.float64),
                       (mass, np.float64)):
        h.update(np.ascontiguousarray(arr, dtype=dtype).tobytes())
    h.update(json.dumps(params, sort_keys=True, default=str).encode())
    return h.hexdigest()


def _cache_folder(cache: Any) -> Path | None:
    if cache is False:
        return None
    if cache is None or cache is True:
        env = os.environ.get(CACHE_ENV, "").strip()
        # "~/.cache/pcshape" (docs/spectrum.md) made a literal ./~ folder
        return Path(env).expanduser() if env else None
    return Path(cache).expanduser()


def _is_pair(op: Any) -> bool:
    """A ``(stiffness, mass)`` pair, as a tuple or a list."""
    return isinstance(op, (tuple, list)) and len(op) == 2


def _mass_vector(mass: Any, n: int) -> np.ndarray:
    """The mass as an ``(n,)`` float64 array of its own: a vector, or the diagonal of a dense
    or sparse diagonal ``(n, n)`` matrix (``np.diag(m)`` was "mass (360000,)", and a sparse
    non-diagonal matrix silently lost its off-diagonal entries)."""
    given = mass
    if sp.issparse(mass) or (np.ndim(mass) == 2 and np.shape(mass)[0] == np.shape(mass)[1] > 1):
        if np.shape(mass) != (n, n):
            raise ValueError(f"the mass matrix is {np.shape(mass)} for a stiffness of {n} "
                             "points: it must be an (n,) vector or a diagonal (n, n) matrix")
        if sp.issparse(mass):
            coo = sp.coo_matrix(mass)
            off = int(np.count_nonzero(coo.data[coo.row != coo.col]))
            diagonal = coo.diagonal()
        else:
            diagonal = np.diagonal(np.asarray(mass))
            off = int(np.count_nonzero(np.asarray(mass))) - int(np.count_nonzero(diagonal))
        if off:
            raise ValueError(f"the mass matrix has {off} non-zero off-diagonal entries: "
                             "eigensystem solves L φ = λ M φ with a lumped (diagonal) M; pass "
                             "its diagonal, or lump it (row sums)")
        mass = diagonal
    from .cloud import _unshared

    # the Eigensystem keeps it: not a view of op.mass
    return _unshared(np.asarray(mass, dtype=np.float64).ravel(), given)


def _matrices(op: Any) -> tuple[sp.csr_matrix, np.ndarray]:
    if _is_pair(op):
        L, mass = op
    else:
        L, mass = op.stiffness, op.mass
    L = sp.csr_matrix(L, dtype=np.float64)
    n = L.shape[0]
    mass = _mass_vector(mass, n)
    if L.shape != (n, n) or mass.shape != (n,):
        raise ValueError(f"stiffness {L.shape} and mass {mass.shape} do not describe one "
                         "square problem")
    if n == 0:
        raise ValueError("the operator has no points")
    if not np.isfinite(mass).all() or (mass <= 0).any():
        bad = int((~np.isfinite(mass) | (mass <= 0)).sum())
        raise ValueError(f"the mass must be positive and finite; {bad} of {n} entries are not "
                         "(the operator is broken: check its areas)")
    if not np.isfinite(L.data).all():
        raise ValueError("the stiffness matrix holds non-finite entries")
    asymmetry = abs(L - L.T).max() if L.nnz else 0.0
    if asymmetry > 1e-12 * max(abs(L).max(), 1e-300):
        # the symmetric solvers read one triangle of L (CHOLMOD) or assume L = Lᵀ (Lanczos):
        # an asymmetric stiffness gave the eigenpairs of neither it nor anything stated. Its
        # symmetric part is the paper's own symmetrisation step, Ŵ = (W + Wᵀ)/2
        warnings.warn(f"the stiffness is not symmetric (max |L - Lᵀ| = {asymmetry:.3g}, e.g. the "
                      "PCDL, whose rows use their own tangent planes): the eigenpairs are those "
                      "of its symmetric part (L + Lᵀ)/2", PcshapeWarning,
                      stacklevel=user_stacklevel())
        L = ((L + L.T) * 0.5).tocsr()
    return L, mass


# the tuning knobs of pcshape.solvers.fast_subspace that eigensystem passes through
_FAST_OPTIONS = frozenset({"n_sub", "extra", "sweeps", "omega", "sub_tol", "smoothing_steps"})


def eigensystem(op: Any, k: int = 300, *, method: Literal["exact", "fast"] = "exact",
                cache: str | os.PathLike | bool | None = None, sigma: float | None = None,
                tol: float = 1e-9, backend: str = "auto", solver: str = "auto",
                ncv: int | None = None, fast_options: dict[str, Any] | None = None,
                converge: int | None = None, seed: int = 0,
                progress: Callable[[int, int | None], Any] | None = None) -> Eigensystem:
    """The ``k`` smallest eigenpairs of ``op.stiffness φ = λ diag(op.mass) φ``.

    Solves the paper's generalised problem ``Ŵ φ = λ · diag(A/3) · φ`` for the
    eigenvalues ``0 ≈ λ_0 ≤ λ_1 ≤ … ≤ λ_{k-1}`` (one zero per connected component),
    with eigenvectors mass-orthonormal: ``Φᵀ M Φ = I``. An operator whose graph has several
    components is solved per component (LAPACK for those of up to 600 points) and the k
    smallest merged: its zero and any value identical components share are exactly
    repeated, which a Krylov solve of the whole operator finds only in part
    (docs/spectrum.md, *Connected components*).

    Parameters
    ----------
    op : LaplaceOperator or (stiffness, mass)
        Any object with a symmetric PSD ``stiffness`` and a positive ``mass`` vector, or the
        pair as a tuple or a list; the mass may also be a diagonal (n, n) matrix, dense or
        sparse (its diagonal is used; a non-diagonal one is refused). An
        asymmetric stiffness (the PCDL) is solved through its symmetric part (L + Lᵀ)/2, and
        one that is not positive semi-definite gets a shift below its spectrum — both with
        a :class:`PcshapeWarning`.
    k : int
        Number of eigenpairs; clamped to n with a :class:`PcshapeWarning`.
    method : {"exact", "fast"}
        ``"exact"``: shift-invert Lanczos (dense LAPACK for tiny clouds), converged to
        ``tol``. ``"fast"``: an approximate solve on a reduced basis (docs/performance.md).
    cache : folder, True, False or None
        Opt-in on-disk cache. A folder caches there; ``None``/``True`` use the folder named
        by the environment variable ``PCSHAPE_CACHE`` if set; ``False`` never caches. The
        key is a hash of the stiffness and mass arrays and every solver parameter; an
        unreadable or foreign cache file is recomputed (with a warning) and replaced.
    sigma : float, optional
        Shift for shift-invert; finite and negative so that ``L - σM`` is positive definite
        (checked on every path, like every option here, though the dense one ignores it). Default
        ``-1e-3 · median(L_ii / m_i)``; where ``L - σM`` is indefinite even so, σ moves down
        by factors of 4 (at most to Gershgorin's bound) and ``params["info"]`` records it.
    tol : float
        ARPACK's relative tolerance on the Ritz residuals, in [0, 1) (0 = machine precision). At the
        default 1e-9 the eigenvalues agree with a 1e-12 solve to machine precision and the
        HKS to 4e-11 (15k armadillo points, k = 300; docs/performance.md).
    backend : {"auto", "cholmod", "superlu"}
        Sparse factorisation; ``"auto"`` takes CHOLMOD (scikit-sparse) when installed.
    solver : {"auto", "krylov", "arpack"}
        ``"krylov"``: block Krylov with BLAS-3 Gram–Schmidt; ``"arpack"``: SciPy's ``eigsh``
        (implicitly restarted Lanczos). ``"auto"``: Krylov from k = 150 on, ARPACK below
        (measured: docs/performance.md).
    ncv : int, optional
        ARPACK's Lanczos basis size (default ``2k + 1``).
    fast_options : dict, optional
        For ``method="fast"``: keyword arguments of :func:`pcshape.solvers.fast_subspace`
        (``n_sub``, ``extra``, ``sweeps``, ``omega``, ``sub_tol``, ``smoothing_steps``), e.g.
        ``{"extra": 1.4}`` for more subsample pairs (better accuracy at the top of the
        spectrum, slower; measured in docs/performance.md). Part of the cache key.
    converge : int, optional
        For ``method="exact"``: at least the lowest ``converge`` pairs meet ``tol`` (default
        all k). The block Krylov solver then stops as soon as those have; the pairs above
        are the same basis' Ritz pairs, less converged. The fast mode's subsample solve uses
        it (k' = 1.2k pairs span the space, k are needed). ARPACK and the dense solver
        converge all k.
    seed : int
        Seed of the Lanczos starting vector, an integer >= 0 (a whole float too); results are
        reproducible, and the seed is part of the cache key. None, which means fresh entropy
        for the seeds of ``datasets``, ``subsample`` and ``with_noise``, is refused: a solve
        that differs from run to run could not be cached or reproduced.
    progress : callable ``progress(done, total)``, optional
        Called during the solve; silent by default.

    Returns
    -------
    Eigensystem
    """
    if not _is_pair(op) and not (hasattr(op, "stiffness") and hasattr(op, "mass")):
        raise TypeError(f"eigensystem needs a LaplaceOperator (pcshape.laplacian(cloud)) or a "
                        f"(stiffness, mass) pair, got a {type(op).__name__}")
    L, mass = _matrices(op)
    n = L.shape[0]
    k = count(k, "k")
    # every option checked here, whatever the path: the dense path (n <= 600) ignored a
    # backend='cholmd', ncv=-5 or sigma=True that the iterative one refused or took
    from ._args import choice, real
    from ._args import seed as check_seed

    tol = real(tol, "tol", 0.0, 1.0, hi_open=True)  # a relative tolerance: 1e300 converged nothing
    if sigma is not None:
        sigma = real(sigma, "sigma", hi=0.0, hi_open=True)
    # the rule of every seed in pcshape (_args.seed), but for None: see the docstring
    if seed is None:
        raise ValueError("seed must be an integer >= 0, got None: eigensystem's results are "
                         "reproducible and cached by seed, so None (fresh entropy elsewhere) "
                         "has no meaning here; pass an integer (default 0)")
    try:
        seed = check_seed(seed)
    except ValueError:  # its message offers None, which is refused here
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}") from None
    if cache is not None and not isinstance(cache, (str, os.PathLike, bool)):
        raise TypeError(f"cache must be a folder path, True or None, got {cache!r}")
    method = choice(method, "eigensystem method", ("exact", "fast"))
    solver = choice(solver, "solver", ("auto", "krylov", "arpack"))
    backend = choice(backend, "backend", ("auto", "cholmod", "superlu"))
    if ncv is not None:
        ncv = count(ncv, "ncv")
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be a callable progress(done, total) or None, got "
                        f"{progress!r}")
    if fast_options is not None and not isinstance(fast_options, dict):
        raise TypeError(f"fast_options must be a dict of pcshape.solvers.fast_subspace's "
                        f"options, got {fast_options!r}")
    if k > n:
        warnings.warn(f"k={k} eigenpairs asked of a {n}-point cloud; using k={n}",
                      PcshapeWarning, stacklevel=user_stacklevel())
        k = n
    solver_auto = solver == "auto"  # then chosen again per component, by its own count
    if solver == "auto":
        solver = "krylov" if k >= KRYLOV_MIN_K else "arpack"
    fast_options = dict(fast_options or {})
    if fast_options and method != "fast":
        raise ValueError("fast_options apply to method='fast' only")
    unknown = sorted(set(fast_options) - _FAST_OPTIONS)
    if unknown:
        raise ValueError(f"unknown fast_options {unknown}; choose from {sorted(_FAST_OPTIONS)}")
    if fast_options:
        from .solvers import check_fast_options

        check_fast_options(**fast_options)
    if converge is not None:
        if method != "exact":
            raise ValueError("converge applies to method='exact' only")
        converge = int(min(count(converge, "converge"), k))
    n_comp, labels = _warn_components(L, k)
    dense = k >= n - 1 or n <= DENSE_MAX_POINTS
    from .memory import check_budget  # issue 8: refuse up front, never meet the OOM killer

    basis = n if dense else k + (ncv or 2 * k + 1)  # dense: the n×n matrix; else Ritz + Lanczos
    check_budget(8.0 * n * basis + 8.0 * n * k, f"the eigensystem of {k} eigenpairs on {n} points",
                 hint="ask for fewer eigenpairs (k)" if ncv is None or ncv <= 2 * k + 1 or dense
                 else f"ask for a smaller Lanczos basis (ncv={ncv}) or fewer eigenpairs (k)")
    op_params = dict(getattr(op, "params", {}) or {})
    kind = "dense" if dense else ("shift-invert" if method == "exact" else "fast")
    params: dict[str, Any] = {"operator": op_params, "k": k, "method": method, "solver": kind}
    if not dense:
        params.update({"sigma": sigma, "tol": tol, "seed": seed})
        if n_comp > 1:
            # solved per component since the eighteenth session (in the cache key: files
            # cached before hold too few zero modes)
            params["components"] = int(n_comp)
        if method == "exact":
            params.update({"eig_solver": solver, "ncv": ncv})
            if converge is not None:
                params["converge"] = int(converge)
            c = _solver_scale(L, mass)
            if c != 1.0:
                # in the cache key: files cached before the rescaling hold the old, wrong pairs
                params["mass_scale"] = c
        elif fast_options:
            params["fast_options"] = {key: fast_options[key] for key in sorted(fast_options)}

    folder = _cache_folder(cache)
    path = key = None
    if folder is not None:
        key = operator_key(L, mass, params)
        path = folder / f"eig-{key}.npz"
        if path.exists() or path.is_symlink():  # a non-file entry is a bad one: load says so
            from .errors import InputError
            try:
                cached = Eigensystem.load(path, key=key)
                # files cached before the zero tolerance was recorded get it now
                cached.params.setdefault("zero_tol", zero_tolerance(L, mass))
                return cached
            except InputError as exc:
                warnings.warn(f"ignoring a bad cache file ({exc}); recomputing",
                              PcshapeWarning, stacklevel=user_stacklevel())

    t0 = time.perf_counter()
    info: dict[str, Any] = {}
    if dense:
        vals, vecs = dense_solve(L, mass, k)
    elif method == "exact":
        from .solvers import default_shift

        s = default_shift(L, mass) if sigma is None else float(sigma)
        if s >= 0:
            raise ValueError(f"sigma must be negative (got {s}): L - σM must be positive definite")
        # solved as L ψ = (λ/c) (cM) ψ where the operator's scale (its rate L_ii/m_i ~ 1/t)
        # is extreme: ARPACK's convergence test has an absolute floor (eps^(2/3) on the
        # shift-inverted eigenvalues ~ 1/rate), so a sphere scaled by 1e-10 got its top
        # eigenvalues 2 % off and by 1e-55 "starting vector is zero"; c a power of two, so
        # clouds of ordinary scale are solved exactly as before (c: above, with the params)
        def exact(Lc: sp.csr_matrix, mc: np.ndarray, kc: int, idx: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray, dict]:
            # a component's default shift from its own rates: one far below the others'
            # would otherwise meet shift_invert's "sigma > 1e6 × the largest rate" refusal
            sc = s if sigma is not None or idx is None else default_shift(Lc, mc)
            out = _shift_invert(Lc, mc, kc, sc, c, tol=tol, ncv=ncv, backend=backend,
                                solver=("krylov" if kc >= KRYLOV_MIN_K else "arpack")
                                if solver_auto else solver, seed=seed,
                                converge=None if converge is None else min(converge, kc),
                                progress=progress if idx is None else None)
            out[2].setdefault("sigma", sc)
            return out

        if n_comp > 1:
            # a Krylov space holds one vector per exactly repeated eigenvalue (block-size
            # many for the block method): the c-fold zero of c components, and the values
            # that identical components share, were found only through round-off (ten
            # 600-point scan lines, k = 12: 3 zeros of 10). Apart, each is simple.
            vals, vecs, info = _by_component(L, mass, labels, n_comp, k, exact, progress)
        else:
            vals, vecs, info = exact(L, mass, k, None)
        info["sigma"] = info.get("sigma", s)
        if "sigma_moved_from" in info:
            warnings.warn(f"the operator is not positive semi-definite (L - σM is indefinite at "
                          f"σ = {s:.3g}; lowest eigenvalue {float(np.min(vals)):.3g}): solved "
                          f"with σ = {info['sigma']:.3g} below its spectrum", PcshapeWarning,
                          stacklevel=user_stacklevel())
    else:
        from .solvers import fast_subspace

        points = getattr(op, "points", None)
        if n_comp > 1 and points is not None and getattr(op, "method", None) is not None:
            # as for the exact mode, and more so: a subsample's pieces (a scan line split in
            # two) left the Rayleigh–Ritz basis without copies of shared values (8 copies of
            # a 2-line patch, k = 12: 4.029 twice of 8 times, then 15.88), and its residual
            # test cannot see pairs that are missing
            from types import SimpleNamespace

            points = np.asarray(points)

            def fast(Lc: sp.csr_matrix, mc: np.ndarray, kc: int, idx: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, dict]:
                if len(idx) < FAST_MIN_POINTS:
                    # the fast mode gains 1.4x at 15,000 points and its subsample rebuild
                    # costs ~0.25 s a call: 40 spheres of 700 points, k = 100, took 10.7 s
                    # against the exact solve's 1.8 s
                    from .solvers import default_shift

                    out = _shift_invert(Lc, mc, kc, default_shift(Lc, mc), _solver_scale(Lc, mc),
                                        tol=tol, ncv=None, backend=backend,
                                        solver="krylov" if kc >= KRYLOV_MIN_K else "arpack",
                                        seed=seed, converge=None, progress=None)
                    out[2]["exact"] = True
                    return out
                part = SimpleNamespace(points=points[idx], method=op.method, params=op.params)
                options = dict(fast_options)
                if options.get("n_sub") is not None:  # the component's share of it
                    options["n_sub"] = max(1, round(options["n_sub"] * len(idx) / n))
                return fast_subspace(part, Lc, mc, kc, seed=seed, **options)

            vals, vecs, info = _by_component(L, mass, labels, n_comp, k, fast, progress)
        else:
            vals, vecs, info = fast_subspace(op, L, mass, k, seed=seed, progress=progress,
                                             **fast_options)
    order = np.argsort(vals, kind="stable")
    vals = np.asarray(vals[order], dtype=np.float64)
    # in place where possible: at 150k × 300 each pass over the vectors is 360 MB
    if not (np.array_equal(order, np.arange(len(order))) and vecs.flags.c_contiguous
            and vecs.dtype == np.float64 and vecs.flags.writeable):
        vecs = np.ascontiguousarray(vecs[:, order], dtype=np.float64)
    # re-normalise in the M-norm (ARPACK's vectors are M-orthonormal only to round-off) and
    # flip each vector so that its first entry of largest magnitude is positive
    # (reproducible output), in one pass
    from .solver_kernels import mass_norms_and_signs

    norm2, signs = mass_norms_and_signs(vecs, mass)
    vecs *= signs / np.sqrt(norm2)
    info["seconds"] = time.perf_counter() - t0
    result = Eigensystem(values=vals, vectors=vecs, mass=mass,
                         params={**params, "zero_tol": zero_tolerance(L, mass), "info": info})
    if path is not None:
        try:
            result.save(path, key=key)
        except OSError as exc:
            warnings.warn(f"could not write the eigensystem cache {path}: {exc}",
                          PcshapeWarning, stacklevel=user_stacklevel())
    return result


#: eigenvalues below this share of the operator's median rate L_ii/m_i are zero modes
ZERO_RTOL = 1e-10


#: the operator scales (median L_ii/m_i) the iterative solvers are used at as they are;
#: outside, the mass is rescaled by a power of two to bring the scale to about 1e4
SOLVER_RATES = (1e-12, 1e12)


def _median_rate(L: sp.spmatrix, mass: np.ndarray) -> float:
    """The operator's own scale, the median of ``L_ii / m_i`` over the points where it is
    positive and finite (NaN when there is none)."""
    rate = np.asarray(L.diagonal(), dtype=np.float64) / np.asarray(mass, dtype=np.float64)
    rate = rate[np.isfinite(rate) & (rate > 0)]
    return float(np.median(rate)) if len(rate) else float("nan")


def _solver_scale(L: sp.spmatrix, mass: np.ndarray) -> float:
    """The power of two c with which ``(L, cM)`` has an ordinary scale (1 for most clouds)."""
    g = _median_rate(L, mass)
    if not np.isfinite(g) or SOLVER_RATES[0] <= g <= SOLVER_RATES[1]:
        return 1.0
    return float(2.0 ** round(np.log2(g / 1e4)))


def zero_tolerance(L: sp.spmatrix, mass: np.ndarray) -> float:
    """The eigenvalue below which a mode counts as a zero (constant-per-component) mode.

    ``ZERO_RTOL`` × the median of ``L_ii / m_i``, the operator's own scale (about 1/t for a
    kernel Laplacian). Zero modes come out of the solvers at about 1e-16–1e-12 of that scale
    (measured: 5e-13 against a scale of 1,364, dense solver), while the first non-zero
    eigenvalue of an n-point surface sampling is of the order of 1/n of it, so the margin holds
    on both sides up to far more points than fit in memory. Stored as
    ``Eigensystem.params["zero_tol"]``; unlike a threshold relative to the largest computed
    eigenvalue, it also holds when every computed eigenvalue is a zero mode.
    """
    rate = _median_rate(L, mass)
    return float(ZERO_RTOL * rate) if np.isfinite(rate) else 0.0


def _warn_components(L: sp.csr_matrix, k: int) -> tuple[int, np.ndarray | None]:
    """Say how many connected components the operator's graph has, when more than one.

    (Issue 8: each component contributes one zero eigenvalue, its constant vector; the
    signatures stay defined per component, but the user should know the cloud is in pieces.)
    Returns the count and each point's component (None for one component).
    """
    from scipy.sparse.csgraph import connected_components

    # strongly connected components need no transposed copy (3x faster at 150k points); they
    # can only be finer than the undirected ones, so one of them means one of those too
    n_comp, labels = connected_components(L, directed=True, connection="strong")
    if n_comp > 1:
        n_comp, labels = connected_components(L, directed=False)
    if n_comp > 1:
        sizes = np.sort(np.bincount(labels))[::-1]
        shown = ", ".join(map(str, sizes[:6])) + (", ..." if n_comp > 6 else "")
        more = (f"; only {k} eigenpairs were asked for, so every one is zero: ask for more "
                "than the number of components" if k <= n_comp else "")
        warnings.warn(f"the operator's graph has {n_comp} connected components (sizes {shown}): "
                      f"the spectrum has one zero eigenvalue per component{more}",
                      PcshapeWarning, stacklevel=user_stacklevel())
        return int(n_comp), labels
    return 1, None


def _shift_invert(L: sp.csr_matrix, mass: np.ndarray, k: int, s: float, c: float, **options: Any
                  ) -> tuple[np.ndarray, np.ndarray, dict]:
    """:func:`pcshape.solvers.shift_invert` at shift ``s`` on ``L ψ = (λ/c)(cM) ψ``; the
    values, shifts and info in the operator's own scale."""
    from .solvers import shift_invert

    vals, vecs, info = shift_invert(L, mass * c, k, sigma=s / c, **options)
    vals = np.asarray(vals) * c
    for name in ("sigma", "sigma_moved_from"):
        if name in info:
            info[name] = float(info[name]) * c
    if c != 1.0:
        info["mass_scale"] = c
    return vals, vecs, info


def _by_component(L: sp.spmatrix, mass: np.ndarray, labels: np.ndarray, n_comp: int, k: int,
                  solve: Callable[..., tuple[np.ndarray, np.ndarray, dict]],
                  progress: Callable[[int, int], None] | None
                  ) -> tuple[np.ndarray, np.ndarray, dict]:
    """The k smallest eigenpairs of a block-diagonal ``(L, M)``, each component on its own.

    Components of up to ``DENSE_MAX_POINTS`` points are solved by LAPACK, several at once
    (exact with any multiplicity), each larger one by ``solve(L_c, m_c, k_c, points_c)``
    with ``k_c`` first from its share of the mass (Weyl: the count below λ grows with the
    area), then doubled while all its k_c values lie below the merged k-th one (more of
    its values might), so the merged k are the k smallest of the union.
    """
    from .solvers import dense_eigh

    n = L.shape[0]
    sizes = np.bincount(labels, minlength=n_comp)
    small = sizes <= DENSE_MAX_POINTS
    # large components first, then the small ones, contiguous in a permuted order
    ranked = np.lexsort((np.arange(n_comp), small))
    rank = np.empty(n_comp, dtype=np.int64)
    rank[ranked] = np.arange(n_comp)
    order = np.argsort(rank[labels], kind="stable")
    L = sp.csr_matrix(L)[order][:, order].tocsr()
    m = np.asarray(mass, dtype=np.float64)[order]
    ends = np.cumsum(sizes[ranked])
    starts = ends - sizes[ranked]
    n_large = int((~small).sum())
    # the small ones in groups of about DENSE_MAX_POINTS points (at most twice that), cut at
    # component boundaries: a dense solve per group, not a Python loop over isolated points
    first_small = int(starts[n_large]) if n_large < n_comp else n
    group = (starts[n_large:] - first_small) // DENSE_MAX_POINTS
    cuts = np.r_[starts[n_large:][np.r_[True, np.diff(group) > 0]], n] if n_large < n_comp \
        else np.array([n])
    pieces = [(int(starts[j]), int(ends[j])) for j in range(n_large)]
    pieces += [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]
    total = len(pieces)
    found: list[tuple[np.ndarray, np.ndarray]] = [None] * total  # type: ignore[list-item]
    info: dict[str, Any] = {}
    done = 0
    for p in range(n_large, total):
        a, b = pieces[p]
        found[p] = dense_eigh(L[a:b, a:b], m[a:b], min(k, b - a))
        done += 1
        if progress is not None:
            progress(done, total)
    share = np.array([m[a:b].sum() for a, b in pieces[:n_large]]) / m.sum()
    want = np.minimum(np.minimum(k, sizes[ranked[:n_large]]),
                      np.ceil(1.5 * k * share).astype(np.int64) + 8)
    todo = list(range(n_large))
    rounds = solves = 0
    moved: list[dict] = []
    while todo:
        rounds += 1
        for p in todo:
            a, b = pieces[p]
            kc = int(want[p])
            if kc >= b - a - 1:  # where the iterative solvers cannot run
                found[p] = dense_eigh(L[a:b, a:b], m[a:b], kc)
            else:
                vals, vecs, part = solve(L[a:b, a:b], m[a:b], kc, order[a:b])
                found[p] = (np.asarray(vals), vecs)
                solves += 1
                if "sigma_moved_from" in part:
                    moved.append(part)
                if not info or b - a > info["_size"]:  # the largest component's solve
                    info = {**part, "_size": b - a}
            if rounds == 1:  # the redone ones are not counted again
                done += 1
            if progress is not None:
                progress(min(done, total - 1), total)
        values = np.concatenate([v for v, _ in found])
        tau = np.partition(values, k - 1)[k - 1] if len(values) >= k else np.inf
        todo = [p for p in range(n_large)
                if len(found[p][0]) < min(k, pieces[p][1] - pieces[p][0])
                and np.max(found[p][0]) < tau]
        for p in todo:
            want[p] = min(k, pieces[p][1] - pieces[p][0], 2 * len(found[p][0]))
    if progress is not None:
        progress(total, total)
    values = np.concatenate([v for v, _ in found])
    owner = np.repeat(np.arange(total), [len(v) for v, _ in found])
    column = np.concatenate([np.arange(len(v)) for v, _ in found])
    pick = np.argsort(values, kind="stable")[:k]
    vecs = np.zeros((n, k))
    for p in np.unique(owner[pick]):  # a loop over components, each a block of rows
        a, b = pieces[p]
        mine = np.nonzero(owner[pick] == p)[0]
        vecs[order[a:b][:, None], mine[None, :]] = found[p][1][:, column[pick[mine]]]
    info.pop("_size", None)
    if moved:
        info["sigma_moved_from"] = max(x["sigma_moved_from"] for x in moved)
        info["sigma"] = min(x["sigma"] for x in moved)
    info["components"] = {"count": int(n_comp), "iterative": n_large, "dense_groups":
                          total - n_large, "solves": solves, "rounds": rounds}
    return values[pick], vecs, info


def dense_solve(L: sp.csr_matrix, mass: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    from .solvers import dense_eigh

    return dense_eigh(L, mass, k)


__all__ = ["Eigensystem", "eigensystem", "operator_key"]
