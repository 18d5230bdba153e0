r"""Spectral point signatures built from an :class:`~pcshape.spectrum.Eigensystem`.

With the eigenpairs ``L φ_i = λ_i M φ_i`` (``Φᵀ M Φ = I``, λ ascending):

* heat kernel (paper eq. ``HK``):  :math:`k_t(x, y) = \sum_i e^{-λ_i t} φ_i(x) φ_i(y)`
* heat kernel signature (paper eq. ``hks:def``, Sun, Ovsjanikov & Guibas 2009):
  :math:`k_t(x, x) = \sum_i e^{-λ_i t} φ_i(x)^2`
* wave kernel signature (Aubry, Schlickewei & Cremers 2011)
* global point signature (Rustamov 2007): :math:`(φ_1/\sqrt{λ_1}, φ_2/\sqrt{λ_2}, …)`

Sums run over the k computed eigenpairs (the truncation the paper uses). Because the
eigenvectors are M-orthonormal, ``k_t`` is the kernel with respect to the area measure:
heat ``u_0`` diffuses to ``u_t(x) = Σ_y k_t(x, y) m_y u_0(y)``.

A dense n×n heat kernel is only built when asked for explicitly, and is refused up
front when over the memory budget (:func:`pcshape.memory.check_budget`); use
:func:`heat_kernel` with ``rows=`` or stream it with :func:`heat_kernel_rows`.
"""
from __future__ import annotations

from typing import Any, Iterator, Literal, Sequence

import numpy as np

from ._args import user_stacklevel

# Rows per block when contracting (n, k) eigenvectors: bounds temporaries to ~block·k·8 bytes.
_BLOCK = 16384


def _eig_floats(eig: Any, caller: str, kind: str = "eigenvalues") -> np.ndarray:
    """``eig.values`` as float64, or the TypeError saying what ``caller`` needs: every public
    function that takes ``eig`` checks it here (or in :func:`_eig_values` /
    :func:`_eig_arrays`). Finiteness is the caller's to check."""
    from ._args import expect

    expect(eig, kind, caller, "eig")
    try:
        return np.asarray(eig.values, dtype=np.float64)
    except (TypeError, ValueError):
        # a dict and np.load's NpzFile have .values too (a method): "float() argument must
        # be a string or a real number, not 'method'" named neither the function nor eig
        raise TypeError(f"{caller}: eig must be an Eigensystem (pcshape.eigensystem(op)), got "
                        f"{type(eig).__name__}") from None


def _eig_values(eig: Any, caller: str, kind: str = "eigenvalues") -> np.ndarray:
    values = _eig_floats(eig, caller, kind)
    if not np.isfinite(values).all():  # k numbers: free to check
        raise ValueError(f"{caller}: the eigensystem has NaN or inf eigenvalues "
                         f"({int((~np.isfinite(values)).sum())} of {values.size})")
    return values


def _eig_arrays(eig: Any, caller: str) -> tuple[np.ndarray, np.ndarray]:
    values = _eig_values(eig, caller, "eigensystem")
    try:
        vectors = np.asarray(eig.vectors, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{caller}: eig must be an Eigensystem (pcshape.eigensystem(op)), got "
                        f"{type(eig).__name__} with vectors of {type(eig.vectors).__name__}"
                        ) from None
    if vectors.ndim != 2 or vectors.shape[1] != len(values):
        raise ValueError(f"eigenvectors {vectors.shape} do not match {len(values)} eigenvalues")
    return values, vectors


def _finite_result(out: np.ndarray, vectors: np.ndarray, caller: str, what: str) -> np.ndarray:
    """``out`` if it is finite, else the reason as a ValueError: a NaN or inf eigenvector entry
    (NaN·0 is NaN, so one the result uses reaches it: checking the result, ~1 % of the work,
    finds it, where an isfinite pass over 150k × 300 vectors costs a third of the HKS
    itself), or an overflow (``what`` says of what). By row blocks: no n × n mask for the
    dense kernel."""
    step = max(1, (1 << 22) // max(1, out.size // max(1, len(out))))
    if all(np.isfinite(out[s:s + step]).all() for s in range(0, len(out), step)):
        return out
    bad = int(vectors.size - np.count_nonzero(np.isfinite(vectors)))
    if bad:
        raise ValueError(f"{caller}: the eigensystem has {bad} NaN or inf eigenvector entries "
                         "(a solve by pcshape.eigensystem has none): recompute it")
    raise ValueError(f"{caller}: {what} overflows to inf/NaN")


def _times(t: Any) -> tuple[np.ndarray, bool]:
    # numbers only: '0.1' was coerced, True taken for 1, a dict died in NumPy's float()
    kind = np.asarray(t).dtype.kind if not isinstance(t, (str, bytes, bool, np.bool_)) else "S"
    if kind not in "iuf":
        raise ValueError(f"diffusion times t must be numbers >= 0 (a float or a sequence of "
                         f"floats), got {t!r}")
    arr = np.asarray(t, dtype=np.float64)
    if arr.ndim > 1:  # [[.1, .2], [.3, .4]] was flattened into 4 columns without a word
        raise ValueError(f"diffusion times t must be a number or a 1-D sequence, got an array "
                         f"of shape {arr.shape}")
    scalar = arr.ndim == 0
    arr = np.atleast_1d(arr).ravel()
    if arr.size == 0:
        raise ValueError("no diffusion time t given")
    if not np.isfinite(arr).all() or (arr < 0).any():
        raise ValueError(f"diffusion times must be finite and >= 0, got {arr}")
    return arr, scalar


def _one_time(t: Any, name: str) -> float:
    """A single diffusion time (the kernels take one t, the signatures many)."""
    times, scalar = _times(t)
    if not scalar or len(times) != 1:
        raise ValueError(f"{name} takes one diffusion time t")
    return float(times[0])


#: gps: consecutive eigenvalues this close (relative) are one repeated eigenvalue
GPS_CLUSTER_RTOL = 1e-8
#: the relative rule's zero modes must lie this many times below the next eigenvalue
ZERO_GAP = 1e3


def zero_threshold(values: np.ndarray, zero_tol: float | None = None) -> float:
    """Eigenvalues at or below this count as zero (one per connected component).

    The larger of two rules:

    * the operator's own tolerance, ``Eigensystem.params["zero_tol"]``
      (:func:`pcshape.spectrum.zero_tolerance`: 1e-10 of its median rate ``L_ii / m_i``),
      which every eigensystem of :func:`pcshape.eigensystem` carries. Zero modes come out at
      ≤ 1e-4 of it (dense, shift-invert and fast solves of 2–4 separated spheres) and the
      first non-zero eigenvalue ≥ 1e8 times it; unlike a rule relative to the largest
      computed eigenvalue it does not depend on k and holds when every computed eigenvalue
      is a zero mode (k = 1, or k no larger than the number of components);
    * ``1e-6 · max|λ|``, but only for values that lie at least ``ZERO_GAP`` (1e3) times
      below the next larger ``|λ|``: solver round-off on a zero mode is ~1e-10 of the
      spectrum's scale, far below the genuine eigenvalues. The gap test keeps a genuine λ_1
      of a curve-like spectrum (λ_k grows like k², not like k as on a surface) out: a
      2000-node path graph solved in full has λ_1 = 2.47e-6 under 1e-6 · λ_max = 4e-6, but
      λ_2 = 9.87e-6 is only 4 times larger, so λ_1 stays non-zero (the plain relative rule
      took it for a zero mode).
    """
    values = np.asarray(values, dtype=np.float64)
    tol = float(zero_tol or 0.0)
    if not len(values):
        return tol
    mags = np.sort(np.abs(values))
    rel = 1e-6 * float(mags[-1])
    below = np.nonzero(mags <= rel)[0]
    if len(below):
        # the largest |λ| under the relative rule that the next |λ| exceeds ZERO_GAP times
        # (the last value has none above it: it is below rel only when all are zero)
        nxt = np.append(mags[1:], np.inf)[below]
        gapped = below[mags[below] * ZERO_GAP < nxt]
        if len(gapped):
            tol = max(tol, float(mags[gapped[-1]]))
    return tol


def _zero_tol(eig: Any) -> float | None:
    params = getattr(eig, "params", None) or {}
    return params.get("zero_tol") if isinstance(params, dict) else None


def no_nonzero_eigenvalue(values: Any) -> Exception:
    """The error (an ``InputError``) for an eigensystem without a positive non-zero
    eigenvalue: ``values`` is the eigensystem (its ``params["zero_tol"]`` then sets the zero
    threshold) or its eigenvalues.

    All zero: one per connected component, so more eigenpairs (k) help. Some negative
    beyond the zero threshold (PCDL on a 1000:1 needle: all 20 below 0, the lowest -2.6e4):
    the operator is not positive semi-definite on this cloud and more k will not help; the
    error says so and names the SPCL, which is positive semi-definite by construction.
    """
    from .errors import InputError

    zero_tol = _zero_tol(values) if hasattr(values, "values") else None
    values = np.asarray(getattr(values, "values", values), dtype=np.float64)
    negative = values < -zero_threshold(values, zero_tol)
    if negative.any():
        return InputError(f"{int(negative.sum())} of the {len(values)} eigenvalue(s) of the "
                          f"eigensystem are negative (lowest {values.min():.3g}) and none is "
                          "positive: the operator is not positive semi-definite on this cloud, "
                          "so more eigenpairs will not help; use the SPCL operator "
                          "(method='spcl', --operator spcl)")
    return InputError(f"all {len(values)} eigenvalue(s) of the eigensystem are zero (one per "
                      "connected component): compute more eigenpairs (k)")


def nonzero_modes(eig: Any) -> np.ndarray:
    """Indices of the eigenpairs with a positive eigenvalue above the zero threshold (see
    :func:`zero_threshold`). Negative ones (an operator that is not positive semi-definite,
    as PCDL can be) are left out with the zero modes: ``e^{-λt}`` of them grows with t."""
    values = _eig_values(eig, "nonzero_modes")
    return _nonzero(values, eig)


def _nonzero(values: np.ndarray, eig: Any) -> np.ndarray:
    """:func:`nonzero_modes` of ``eig``'s eigenvalues ``values``, checked by the caller."""
    return np.nonzero(values > zero_threshold(values, _zero_tol(eig)))[0]


def hks(eig: Any, t: float | Sequence[float] | np.ndarray, *,
        scale: Literal["max", "trace"] | None = None, check: bool = True) -> np.ndarray:
    r"""Heat kernel signature, paper eq. ``hks:def``: :math:`k_t(x,x) = \sum_i e^{-λ_i t} φ_i(x)^2`.

    Parameters
    ----------
    eig : Eigensystem
    t : float or sequence of floats
        Diffusion time(s), ≥ 0.
    scale : {None, "max", "trace"}
        ``None``: the raw signature. ``"max"``: each time's signature divided by its maximum
        over the points (the paper scales HKS values to a maximum of 1). ``"trace"``: divided
        by the heat trace :math:`\sum_i e^{-λ_i t}` (Sun et al. 2009's scale normalisation).
    check : bool
        Warn when a t is outside what the eigensystem resolves, by :func:`check_times`'
        rules (t·λ_1 > 50: constant on each component; e^{-t λ_k} > 0.1: truncated): one
        :class:`~pcshape.PcshapeWarning` per call, naming up to 3 of the times. Default
        True; the times of :func:`hks_times` always pass. ``False``: no check. pcshape's
        own stages are not checked here: ``segment`` and ``pcshape hks`` pick their times
        or check them with :func:`check_times` first, and the descriptors fix theirs.

    Returns
    -------
    (n,) array for a scalar ``t``, else (n, len(t)). Positive: every term is ≥ 0 and the
    constant mode makes the sum > 0.

    Warns
    -----
    PcshapeWarning
        With ``check`` (above).
    """
    if not isinstance(check, (bool, np.bool_)):
        raise TypeError(f"hks: check must be True or False, got {check!r}")
    values, vectors = _eig_arrays(eig, "hks")
    times, scalar = _times(t)
    out = _hks(values, vectors, times, scalar, scale, _zero_tol(eig))
    # after the computation: a refusal (memory budget, NaN) comes without a warning first
    if check:
        # the Python API checked less than the command line: hks(eig30, 1e-6) returned a
        # truncated signature in silence where `pcshape hks -t 1e-6` warned
        messages, flagged = _time_messages(eig, values, np.unique(times), limit=3)
        if messages:
            import warnings

            from .errors import PcshapeWarning

            more = f" (and {flagged - 3} more times)" if flagged > 3 else ""
            warnings.warn("hks: " + "; ".join(messages[:3]) + more, PcshapeWarning,
                          stacklevel=user_stacklevel())
    return out


def _hks(values: np.ndarray, vectors: np.ndarray, times: np.ndarray, scalar: bool,
         scale: str | None, zero_tol: float | None) -> np.ndarray:
    """:func:`hks` of checked arrays and times (its check of the times is the caller's)."""
    from .memory import check_budget

    check_budget(8.0 * vectors.shape[0] * len(times), f"the HKS of {vectors.shape[0]} points at "
                 f"{len(times)} times", hint="ask for fewer times at once")
    # round-off below zero (a zero mode at -5e-16) is zero: at t = 1e300 its e^{-λt} would
    # overflow. Subtracting λ_min keeps any larger negative value from overflowing the sum;
    # it is restored exactly below
    values = np.where((values < 0) & (values >= -zero_threshold(values, zero_tol)), 0.0,
                      values)
    lam0 = min(float(values.min()), 0.0)
    decay = np.exp(-np.outer(values - lam0, times))  # (k, T)
    out = np.empty((vectors.shape[0], len(times)))
    with np.errstate(over="ignore", invalid="ignore"):  # an inf or NaN is named below
        for s in range(0, vectors.shape[0], _BLOCK):
            block = vectors[s:s + _BLOCK]
            out[s:s + _BLOCK] = (block * block) @ decay
        out *= np.exp(-lam0 * times)[None, :]
    if scale == "max":
        out /= out.max(axis=0, keepdims=True)
    elif scale == "trace":
        out /= (decay.sum(axis=0) * np.exp(-lam0 * times))[None, :]
    elif scale is not None:
        raise ValueError(f"unknown HKS scale {scale!r}; choose None, 'max' or 'trace'")
    _finite_result(out, vectors, "hks", f"e^(-λ t) for λ_min = {lam0:.3g} at t up to "
                   f"{float(times.max()):.3g}")
    return out[:, 0] if scalar else out


def check_times(eig: Any, t: float | Sequence[float] | np.ndarray, *,
                stacklevel: int = 2) -> list[str]:
    """Warn (and return the messages) for diffusion times the eigensystem cannot show.

    * ``t · λ_1 > 50`` (λ_1 the first non-zero eigenvalue): even the slowest non-constant
      mode has decayed to e^-50, so the HKS is constant on every connected component — the t
      is beyond the shape's scale (often a far outlier that shrank the normalised cloud).
    * ``e^{-t λ_k} > 0.1`` (λ_k the largest computed): the modes left out would still
      contribute, so the HKS is truncated — more eigenpairs are needed.

    The useful range is :func:`hks_times`' ``[4 ln 10 / λ_k, 4 ln 10 / λ_1]``.
    """
    import warnings

    from .errors import PcshapeWarning

    values = _eig_values(eig, "check_times")
    times = np.atleast_1d(np.asarray(t, dtype=np.float64)).ravel()
    messages, _ = _time_messages(eig, values, times)
    for m in messages:
        warnings.warn(m, PcshapeWarning, stacklevel=stacklevel)
    return messages


def _time_messages(eig: Any, values: np.ndarray, times: np.ndarray,
                   limit: int | None = None) -> tuple[list[str], int]:
    """What :func:`check_times` says of ``times`` (``values``: ``eig``'s, checked), for the
    first ``limit`` of those it flags (None: all), and how many it flags. The tests are
    vectorised: ``hks(eig, np.zeros(10**6))`` formats 3 messages, not a million."""
    nonzero = _nonzero(values, eig)
    if len(nonzero) == 0:
        return [], 0
    lam1, lamk = float(values[nonzero[0]]), float(values[-1])
    with np.errstate(over="ignore"):
        beyond = times * lam1 > 50
        truncated = ~beyond & (np.exp(-times * lamk) > 0.1)
    flagged = np.nonzero(beyond | truncated)[0]
    messages = []
    for ti, far in zip(times[flagged[:limit]], beyond[flagged[:limit]]):
        if far:
            messages.append(f"t = {ti:.3g} is beyond the shape's scale: t·λ_1 = {ti * lam1:.3g}, "
                            f"so the HKS is constant on each connected component (the largest "
                            f"useful t is about {4 * np.log(10) / lam1:.3g})")
        else:
            n = int(np.shape(eig.vectors)[0])
            more = ("ask for more eigenpairs, or " if len(values) < n - 1
                    else "the cloud has no more eigenpairs: ")
            messages.append(f"t = {ti:.3g} is finer than {len(values)} eigenpairs resolve: "
                            f"e^(-t·λ_k) = {np.exp(-ti * lamk):.2f} for the last one, so the "
                            f"HKS is truncated ({more}t >= {np.log(10) / lamk:.3g})")
    return messages, len(flagged)


def hks_times(eig: Any, n: int = 15) -> np.ndarray:
    r"""``n`` diffusion times log-spaced from :math:`4\ln 10/λ_{max}` to :math:`4\ln 10/λ_1`.

    λ_1 is the first non-zero eigenvalue and λ_max the largest computed one (Sun et al.
    2009's choice, used by the paper). ``e^{-λ t} = 10^{-4}`` at each end: the shortest
    time still feels the last mode, the longest one only the first few.

    Parameters
    ----------
    eig : Eigensystem
        Needs at least one non-zero eigenvalue (else :class:`~pcshape.InputError`).
    n : int
        Number of times (default 15, the paper's fifteen scales).

    Returns
    -------
    (n,) array
        Ascending times, for :func:`hks` (paper eq. ``hks:def``). When the non-zero
        eigenvalues are all one value (k = 2 on a connected cloud), the range is a single
        time: a (1,) array, with a :class:`~pcshape.PcshapeWarning`, instead of ``n`` copies.
    """
    from ._args import count

    n = count(n, "n")
    from .memory import check_budget

    check_budget(8.0 * n, f"{n} diffusion times", hint="ask for fewer times (n)")
    values = _eig_values(eig, "hks_times")
    nz = values[nonzero_modes(eig)]
    if len(nz) == 0:
        raise no_nonzero_eigenvalue(eig)
    c = 4.0 * np.log(10.0)
    lo, hi = float(nz.min()), float(nz.max())
    if n > 1 and hi - lo <= 1e-9 * hi:
        # one distinct non-zero eigenvalue (k = 2, one component): the range is one point and
        # geomspace gave n copies of it, which the command line wrote as n equal columns
        import warnings

        from .errors import PcshapeWarning

        warnings.warn(f"hks_times: the eigensystem has {len(nz)} non-zero eigenvalue(s), all "
                      f"{lo:.6g}, so its range of diffusion times is the single t = "
                      f"{c / lo:.6g}: returning 1 time instead of {n} (compute more "
                      "eigenpairs, k, for a range)", PcshapeWarning, stacklevel=user_stacklevel())
        return np.array([c / lo])
    return np.geomspace(c / hi, c / lo, n)


def _kernel_rows(values: np.ndarray, vectors: np.ndarray, t: float,
                 rows: np.ndarray) -> np.ndarray:
    weighted = vectors[rows] * np.exp(-values * t)[None, :]
    return weighted @ vectors.T


def _rows_index(rows: Any, n: int) -> tuple[np.ndarray, bool]:
    """Row indices (:func:`pcshape._args.point_indices`) and whether one int was given."""
    from ._args import point_indices

    return point_indices(rows, n, "rows"), np.ndim(rows) == 0


def heat_kernel(eig: Any, t: float, rows: Any) -> np.ndarray:
    r"""Rows of the heat kernel, paper eq. ``HK``: :math:`k_t(x, y) = \sum_i e^{-λ_i t} φ_i(x) φ_i(y)`.

    Parameters
    ----------
    eig : Eigensystem
    t : float
        One diffusion time.
    rows : int, sequence of ints, boolean mask, "all" or None
        The points x whose rows are wanted (required: the dense kernel is never built
        unasked). An int gives an (n,) row, a sequence or mask a (len(rows), n) array
        (an empty sequence a (0, n) one). Indices are 0..n-1: a negative one or one past the
        end is an ``IndexError`` that is also a ``ValueError``, naming the bound.
        ``"all"`` (or an explicit None) builds the dense (n, n) kernel — refused with
        :class:`~pcshape.errors.MemoryBudgetError` before allocating if over the budget
        (``PCSHAPE_MEMORY_BUDGET``); stream it with :func:`heat_kernel_rows` instead.
    """
    values, vectors = _eig_arrays(eig, "heat_kernel")
    t = _one_time(t, "heat_kernel")
    n = vectors.shape[0]
    if rows is None or (isinstance(rows, str) and rows == "all"):
        from .memory import check_budget

        check_budget(8.0 * n * n, f"the dense {n}×{n} heat kernel",
                     hint="ask for the rows you need with heat_kernel(eig, t, rows=...) or "
                          "stream blocks with heat_kernel_rows(eig, t)")
        return _finite_result(_kernel_rows(values, vectors, t, np.arange(n)), vectors,
                              "heat_kernel", f"e^(-λ t) at t = {t:.3g}")
    if isinstance(rows, str):
        raise ValueError(f"rows must be indices, a mask, None or 'all'; got {rows!r}")
    idx, scalar_row = _rows_index(rows, n)
    from .memory import check_budget

    check_budget(8.0 * len(idx) * n, f"{len(idx)} heat-kernel rows of {n} points",
                 hint="ask for fewer rows at a time, or stream with heat_kernel_rows()")
    out = _finite_result(_kernel_rows(values, vectors, t, idx), vectors, "heat_kernel",
                         f"e^(-λ t) at t = {t:.3g}")
    return out[0] if scalar_row else out


def heat_kernel_rows(eig: Any, t: float, *, block: int = 1024, rows: Any = None
                     ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    r"""Stream the heat kernel in row blocks: yields ``(row_indices, K_block)``.

    ``K_block[j, y] = k_t(row_indices[j], y)`` is a ``(len(row_indices), n)`` array; each
    block is computed when requested and can be dropped after use, so a reduction over
    the whole kernel (row maxima, the heat walk's per-row top neighbours, sums) needs
    only ``block · n · 8`` bytes at a time::

        best = np.empty(n, int)
        for idx, K in heat_kernel_rows(eig, t, block=2048):
            K[np.arange(len(idx)), idx] = -np.inf   # ignore the diagonal
            best[idx] = K.argmax(axis=1)

    Parameters
    ----------
    eig : Eigensystem
    t : float
    block : int
        Rows per block (memory ``block · n · 8`` bytes, checked against the budget).
    rows : indices or mask, optional
        Only these rows (default all), in the order given, ``block`` at a time.
    """
    values, vectors = _eig_arrays(eig, "heat_kernel_rows")
    t = _one_time(t, "heat_kernel_rows")
    n = vectors.shape[0]
    from ._args import count

    block = count(block, "block")  # 2.5 and True were truncated, None died in int()
    idx = np.arange(n) if rows is None else _rows_index(rows, n)[0]
    from .memory import check_budget

    check_budget(8.0 * min(block, len(idx)) * n, f"a heat-kernel block of {block}×{n}",
                 hint="use a smaller block=")
    weights = np.exp(-values * t)
    for s in range(0, len(idx), block):
        r = idx[s:s + block]
        # vectors.T is a transposed view: BLAS reads it in place, no n×k copy
        yield r, _finite_result((vectors[r] * weights[None, :]) @ vectors.T, vectors,
                                "heat_kernel_rows", f"e^(-λ t) at t = {t:.3g}")


def wks(eig: Any, energies: Sequence[float] | np.ndarray | None = None, *, n: int = 100,
        sigma: float | None = None, variance: float = 6.0) -> np.ndarray:
    r"""Wave kernel signature (Aubry, Schlickewei & Cremers 2011).

    .. math::
        \mathrm{WKS}(x, e) = \frac{\sum_i φ_i(x)^2 \exp\left(-\frac{(e - \log λ_i)^2}{2σ^2}\right)}
                                  {\sum_i \exp\left(-\frac{(e - \log λ_i)^2}{2σ^2}\right)}

    over the non-zero modes, at log-energies ``e``.

    Parameters
    ----------
    eig : Eigensystem
        Its non-zero modes are used (zero modes, one per connected component, are skipped;
        an eigensystem with none raises :class:`~pcshape.InputError`).
    energies : sequence of floats, optional
        Log-energies ``e`` (in units of ``log λ``). Default: ``n`` values evenly spaced in
        ``[log λ_1 + 2σ, log λ_max − 2σ]`` (pyFM's band, which keeps every energy's Gaussian
        inside the computed spectrum; Aubry et al.'s code spans ``[log λ_1, log λ_max/1.02]``).
    n : int
        Number of default energies; with ``energies`` given, only the grid size of the
        default σ.
    sigma : float, optional
        Width of the log-normal filters; default ``variance × (log λ_max − log λ_1) / n``:
        Aubry et al.'s ``wks_variance = 6`` times the spectrum's log span over ``n`` (their
        code multiplies its own grid's step; the default energies here are spaced more
        finely, 1/7.8 of σ at ``n = 100``). The same with ``energies`` given: σ depends on
        the spectrum, not on the energies (as in pyFM and Aubry et al., who derive it from
        the eigenvalues and the grid size), so an energy's WKS is the same whichever other
        energies are asked for. (Until the fifteenth session σ was ``variance`` × the
        energies' own span over their number: one energy got 6 × the whole log spectrum, a
        nearly flat filter, and ``[1, 1 + 1e-9]`` got σ = 3e-9.)
    variance : float
        The factor of that default σ (default 6, Aubry et al.'s ``wks_variance``). Unused
        when ``sigma`` is given.

    Returns
    -------
    (n_points, len(energies)) array
        Each column is a weighted mean of the φ_i² with weights summing to 1, so
        ``Σ_x m_x WKS(x, e) = 1`` for every energy, however far ``e`` lies from the spectrum
        or however narrow σ is: the filters are evaluated relative to each energy's nearest
        ``log λ_i`` (log-sum-exp), so in the narrow-filter limit the column is that mode's φ²
        (equally split between equally near ones), never 0/0.
    """
    from ._args import positive

    values, vectors = _eig_arrays(eig, "wks")
    # each checked under its own name (variance=-1 was reported as "sigma must be positive")
    variance = positive(variance, "variance")
    if sigma is not None:
        sigma = positive(sigma, "sigma")
    if energies is not None:
        kind = (np.asarray(energies).dtype.kind
                if not isinstance(energies, (str, bytes, bool, np.bool_)) else "S")
        if kind not in "iuf":
            raise ValueError(f"energies must be finite log-energies (a sequence of floats), got "
                             f"{energies!r}")
    nz = nonzero_modes(eig)
    if len(nz) == 0:
        raise no_nonzero_eigenvalue(eig)
    log_l = np.log(values[nz])
    lo, hi = float(log_l.min()), float(log_l.max())
    if energies is None:
        from ._args import count

        n = count(n, "n")
        from .memory import check_budget

        check_budget(8.0 * vectors.shape[0] * n, f"the WKS of {vectors.shape[0]} points at {n} "
                     "energies", hint="ask for fewer energies (n)")
        if sigma is None:
            sigma = variance * max(hi - lo, 1e-12) / n
        if hi - lo > 4 * sigma:
            e = np.linspace(lo + 2 * sigma, hi - 2 * sigma, n)
        else:
            e = np.linspace(lo, hi, n)
    else:
        e = np.atleast_1d(np.asarray(energies, dtype=np.float64)).ravel()
        if len(e) == 0 or not np.isfinite(e).all():
            raise ValueError("energies must be finite log-energies, at least one")
        from .memory import check_budget

        check_budget(8.0 * vectors.shape[0] * len(e), f"the WKS of {vectors.shape[0]} points at "
                     f"{len(e)} energies", hint="ask for fewer energies")
        if sigma is None:
            # from the spectrum, as the default grid's: pyFM's auto_WKS and Aubry et al.'s
            # code derive σ from the eigenvalues' log span and the grid size alone, never from
            # the energies. Their own span over their number gave one energy 6 × the whole
            # log spectrum (a nearly flat filter) and [1, 1 + 1e-9] σ = 3e-9
            from ._args import count

            sigma = variance * max(hi - lo, 1e-12) / count(n, "n")
    sigma = float(sigma)
    if not np.isfinite(sigma) or sigma <= 0:  # the default from a huge or tiny variance
        raise ValueError(f"variance={variance:g} gives the filter width sigma = {sigma:g}: "
                         "it must be finite and > 0")
    try:
        width = 2 * sigma ** 2
    except OverflowError:  # sigma=1e300: every filter is flat, as its limit says
        width = np.inf
    if width == 0:
        raise ValueError(f"sigma = {sigma:g} is too small: 2σ² underflows to 0")
    # log-sum-exp: each energy's exponents are shifted by its largest one (the nearest log λ)
    # before exp. The WKS is a ratio, so the shift cancels; without it every factor of an
    # energy far from the spectrum, or of a narrow σ, underflowed to 0 and 0/0 was returned
    # as 0 (500-point sphere, k = 40, σ = 0.01: 9 of 100 columns all zero, Σ m·WKS = 0
    # instead of 1). Now the nearest band has factor 1 and the narrow-filter limit is its φ².
    with np.errstate(over="ignore", invalid="ignore"):
        dist = (e[None, :] - log_l[:, None]) ** 2  # (k', E)
        exponent = (dist - dist.min(axis=0, keepdims=True)) / width  # >= 0; inf: factor 0
    exponent[np.isnan(exponent)] = 0.0  # inf - inf (|e| ~ 1e155): all as far, equal factors
    filters = np.exp(-exponent)
    norm = filters.sum(axis=0)  # >= 1: the nearest band's factor is 1
    out = np.empty((vectors.shape[0], len(e)))
    for s in range(0, vectors.shape[0], _BLOCK):
        block = vectors[s:s + _BLOCK][:, nz]
        out[s:s + _BLOCK] = (block * block) @ filters
    return _finite_result(out / norm[None, :], vectors, "wks", "the WKS")


def gps(eig: Any, k: int | None = None) -> np.ndarray:
    r"""Global point signature (Rustamov 2007): :math:`(φ_1/\sqrt{λ_1}, …, φ_k/\sqrt{λ_k})`.

    Zero modes (constants on each connected component) are skipped. ``k`` limits the
    number of non-zero modes used (default: all computed). Returns (n, k), or fewer
    columns, with a :class:`~pcshape.PcshapeWarning`, when fewer non-zero modes were computed.

    The coordinates are defined only up to the sign of each eigenvector and a rotation
    inside each eigenspace of a repeated eigenvalue: the sign fix of
    :func:`pcshape.eigensystem` makes them reproducible for the same input, not for a
    permuted one or another seed. Only distances between points are meaningful, and only
    when the modes used contain whole clusters of equal eigenvalues. Measured on a
    1000-node cycle graph (every eigenvalue double), seeds 0 and 5: coordinates (about 7 in
    size) differ by up to 13.96, and permuting the points moves them by 7.0 (5.9 at n = 200),
    while HKS and WKS agree to 2e-15; the pairwise GPS distances agree exactly with
    ``k = 10`` (five whole pairs) but differ by up to 5.48 with ``k = 1`` and 1.21 with
    ``k = 3``. A ``k`` that cuts through such a cluster (``λ_k`` and ``λ_{k+1}`` equal to
    1e-8 relative) therefore gives a :class:`~pcshape.PcshapeWarning`; with the default
    ``k`` the cut is the eigensystem's own k, whose next eigenvalue is unknown — choose
    k for the eigensystem so that it ends between clusters.

    Parameters
    ----------
    eig : Eigensystem
    k : int, optional
        Use the first ``k`` (≥ 1) non-zero modes; default all computed ones.

    Returns
    -------
    (n_points, k) array
        Column j is φ_j / √λ_j (fewer columns when fewer non-zero modes were computed).
    """
    values, vectors = _eig_arrays(eig, "gps")
    nz = nonzero_modes(eig)
    if k is not None:
        from ._args import count

        k = count(k, "k")  # 10.5, True and '10' were truncated or coerced
        if k > len(nz):
            # gps(eig, 21) of 20 pairs (19 non-zero) gave 19 columns without a word
            import warnings

            from .errors import PcshapeWarning

            warnings.warn(f"gps: k={k} non-zero modes asked of an eigensystem with {len(nz)}; "
                          f"using {len(nz)} (compute more eigenpairs for more)", PcshapeWarning,
                          stacklevel=user_stacklevel())
        if k < len(nz):
            a, b = float(values[nz[k - 1]]), float(values[nz[k]])
            if b - a <= GPS_CLUSTER_RTOL * b:
                # inside a repeated eigenvalue the solver's basis is arbitrary (seed, point
                # order): with part of the eigenspace even the GPS distances are arbitrary
                import warnings

                from .errors import PcshapeWarning

                warnings.warn(f"gps: k={k} cuts through a repeated eigenvalue (non-zero "
                              f"eigenvalues {k} and {k + 1}, {a:.6g} and {b:.6g}, are equal to "
                              f"{GPS_CLUSTER_RTOL:g} relative): the GPS then depends on the solver's arbitrary basis "
                              "of that eigenspace, distances too; use a k that includes or "
                              "leaves out the whole cluster", PcshapeWarning,
                              stacklevel=user_stacklevel())
        nz = nz[:k]
    return _finite_result(vectors[:, nz] / np.sqrt(values[nz])[None, :], vectors, "gps",
                          "the GPS")


__all__ = ["hks", "hks_times", "check_times", "heat_kernel", "heat_kernel_rows", "wks", "gps",
           "nonzero_modes", "zero_threshold"]
