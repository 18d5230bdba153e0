"""A memory budget for the few requests that could allocate an unbounded array.

Dense n×n results (the full heat kernel, pairwise distance matrices) grow with the
square of the cloud: 150,000 points would need 180 GB. Such requests are checked up
front against a budget and refused with :class:`~pcshape.errors.MemoryBudgetError`
*before* anything is allocated, with a message that says how to proceed.

The budget defaults to half of the machine's physical memory and can be set with the
environment variable ``PCSHAPE_MEMORY_BUDGET`` (e.g. ``"4GB"``, ``"512MiB"``,
``"2e9"``; ``"0"`` or ``"none"`` disables the check).
"""
from __future__ import annotations

import os
import re

from .errors import MemoryBudgetError

ENV_VAR = "PCSHAPE_MEMORY_BUDGET"
#: what a whole ``pcshape hks`` / ``segment`` run peaks at above the process itself
#: (:data:`RUN_BASE_BYTES`): the operator, the factorisation, the Krylov basis, the result.
#:
#: With SuperLU (the default install; CHOLMOD is an option) the factor's fill grows like
#: n log n: ``pcshape hks -k 10`` on random unit spheres peaked 13.4 / 16.2 / 19.7 / 24.0 /
#: 25.4 / 26.5 kB per point above the process at 5k / 10k / 20k / 60k / 70k / 100k points
#: (fifteenth session, OMP_NUM_THREADS 1 and 2 alike), which 13.4 kB × (1 + 0.33 ln(n / 5000))
#: follows within 3 %; the eigenpairs add 27-46 B per point and pair (60k points, k = 10 /
#: 100 / 300: 1.64 / 1.79 / 2.34 GB) and 65 B at k = 1000 (10k points: 0.36 -> 1.00 GB). The estimate before, 9 kB per point and 120 B per pair
#: with no process term, put the 100k-point run at 1.02 GB against its 2.85 GB peak, so
#: ``--memory-budget 2GB`` let it through; a Kinect scan (the table scene, 209k points in 32
#: pieces) at k = 10 peaked at 7.41 GB, estimated 2.13 GB before and 7.66 GB now: 15.5 kB
#: rather than the spheres' 13.4 kB, as the scan came out 7 % above a 14 kB estimate.
SUPERLU_POINT_BYTES = 15_500.0
SUPERLU_FILL_GROWTH = 0.33
SUPERLU_FILL_FROM = 5_000
SUPERLU_PAIR_BYTES = 75.0
#: with CHOLMOD, and in the fast mode: 120 B per point and pair plus 9 kB per point, fitted
#: on whole-run peaks (the process included) of Kinect scans of 167k-241k points and of voxel
#: subsamples of a 2M-point sphere at k = 300 (1.32 / 2.07 / 4.11 GB at 29.5k / 46.6k /
#: 92.8k points). The fast mode's subsample tries on a scan in many fragments take more
#: (``FAST_POINT_BYTES``: milk_cartoon, 241k points at k = 50, 4.34 GB; the table scene 3.0 GB).
EIGENSYSTEM_RUN_BYTES = 120.0
EIGENSYSTEM_POINT_BYTES = 9_000.0
FAST_POINT_BYTES = 16_500.0
#: what a process holds before its largest stage: the interpreter with NumPy/SciPy, the cloud
#: read (the intercept of the measured peaks below: 179-246 MB; a refusal exits at 120-150 MB)
RUN_BASE_BYTES = 260e6
#: per point of the whole cloud, what ``--subsample``'s stages on every point hold beside the
#: subsample's eigensystem (2M- and 500k-point spheres, --subsample 2000 -k 20, peak RSS):
#: segment spreads the labels along an 8-nearest-neighbour graph of every point (1.78 / 0.58 GB,
#: 803 B per point), hks interpolates the HKS to every point (0.81 / 0.40 GB, 279 B per point)
FULL_CLOUD_POINT_BYTES = {"segment": 850.0, "hks": 300.0}
#: ``pcshape edges``: operator, normals and edge detection on every point (fandisk 250k / 1M:
#: 0.93 / 3.18 GB peak; a 500k-point sphere 1.88 GB: 3.25 kB per point above the base)
EDGES_POINT_BYTES = 3_400.0
#: ``pcshape info``: per point, the K-nearest-neighbour graph (48 B per neighbour: the kNN
#: arrays, the symmetrised CSR and its CSC copy) plus the duplicate and spacing passes (250 B;
#: 2M-point sphere 1.45 GB at K = 10, 1M 0.87 GB at K = 10 and 1.67 GB at K = 30)
INFO_NEIGHBOR_BYTES = 48.0
INFO_POINT_BYTES = 250.0


def _backend() -> str:
    from .solvers import have_cholmod

    return "cholmod" if have_cholmod() else "superlu"


def eigensystem_bytes(n: float, k: int, *, fast: bool = False,
                      backend: str | None = None) -> float:
    """Peak memory (bytes) of solving ``k`` eigenpairs on ``n`` points, above what the
    process holds before (:data:`RUN_BASE_BYTES`).

    Parameters
    ----------
    n : int
        Points of the cloud.
    k : int
        Eigenpairs solved.
    fast : bool
        Whether the fast mode (``--fast``) solves them.
    backend : {"superlu", "cholmod"}, optional
        The factorisation's backend (default: CHOLMOD where scikit-sparse is installed, as
        the solver chooses); SuperLU's fill grows like n log n (:data:`SUPERLU_POINT_BYTES`).
    """
    import math

    if fast:
        return EIGENSYSTEM_RUN_BYTES * n * k + FAST_POINT_BYTES * n
    if (backend or _backend()) == "cholmod":
        return EIGENSYSTEM_RUN_BYTES * n * k + EIGENSYSTEM_POINT_BYTES * n
    fill = 1.0 + SUPERLU_FILL_GROWTH * math.log(max(n, SUPERLU_FILL_FROM) / SUPERLU_FILL_FROM)
    return SUPERLU_POINT_BYTES * fill * n + SUPERLU_PAIR_BYTES * n * k


def eigensystem_run_bytes(n: float, k: int, *, fast: bool = False,
                          backend: str | None = None) -> float:
    """Peak memory (bytes) of a command-line run that solves ``k`` eigenpairs on ``n`` points:
    the process (:data:`RUN_BASE_BYTES`) plus :func:`eigensystem_bytes`."""
    return RUN_BASE_BYTES + eigensystem_bytes(n, k, fast=fast, backend=backend)


def points_within_budget(k: int, budget: float, *, fast: bool = False,
                         beside: float | None = None, backend: str | None = None) -> int:
    """The most points whose solve of ``k`` eigenpairs fits ``budget`` bytes beside ``beside``
    (default :data:`RUN_BASE_BYTES`, the process), rounded down to two significant digits;
    0 when none fits."""
    beside = RUN_BASE_BYTES if beside is None else beside
    room = budget - beside
    if eigensystem_bytes(1, k, fast=fast, backend=backend) > room:
        return 0
    lo, hi = 1, 2
    while eigensystem_bytes(hi, k, fast=fast, backend=backend) <= room:  # monotone in n
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if eigensystem_bytes(mid, k, fast=fast, backend=backend) <= room:
            lo = mid
        else:
            hi = mid
    return _two_digits(lo)


def full_cloud_bytes(n_full: int, command: str) -> float:
    """Peak memory (bytes) of ``command``'s stages that run on all ``n_full`` points of a cloud
    solved on a subsample (``"segment"``: spreading the labels; ``"hks"``: interpolating the
    HKS), with the process itself (:data:`RUN_BASE_BYTES`)."""
    return RUN_BASE_BYTES + FULL_CLOUD_POINT_BYTES[command] * n_full


def subsample_run_bytes(n_full: int, n_sub: int, k: int, command: str, *,
                        fast: bool = False) -> float:
    """Peak memory (bytes) of ``pcshape <command> --subsample n_sub`` on ``n_full`` points.

    The subsample's eigensystem (:func:`eigensystem_bytes`) plus the stages on every point
    with the process (:func:`full_cloud_bytes`): added, not the larger of the two, since the cloud and the
    subsample's results stay held across both (an upper bound: 2M-point sphere, segment
    --subsample 30000 peaked at 1.92 GB, estimate 3.3 GB).

    Parameters
    ----------
    n_full : int
        Points of the whole cloud.
    n_sub : int
        Points of the subsample the eigensystem is solved on.
    k : int
        Eigenpairs solved.
    command : {"segment", "hks"}
        The command, whose stages on every point differ.
    fast : bool
        Whether the fast mode (``--fast``) solves them.
    """
    return eigensystem_bytes(n_sub, k, fast=fast) + full_cloud_bytes(n_full, command)


def check_run_budget(n: int, k: int, *, fast: bool = False,
                     subsample_option: str | None = "--subsample",
                     n_full: int | None = None, command: str | None = None) -> None:
    """Refuse (:class:`MemoryBudgetError`) a command-line run of ``k`` eigenpairs on ``n``
    points over the budget, before the operator is built (``pcshape hks`` and ``segment``).

    Parameters
    ----------
    n, k, fast :
        As for :func:`eigensystem_run_bytes`.
    subsample_option : str or None
        The command's option that subsamples the cloud (default ``--subsample``): the
        refusal names it with a size that fits the budget; None for a command without one.
    n_full : int, optional
        Points of the whole cloud, when ``n`` may be a subsample of it: a run on fewer than
        ``n_full`` points also pays for ``command``'s stages on every point
        (:func:`full_cloud_bytes`), and so does the subsample the refusal suggests.
    command : {"segment", "hks"}, optional
        The command (needed with ``n_full``).
    """
    budget = memory_budget()
    full = 0.0
    if n_full is not None:
        if command not in FULL_CLOUD_POINT_BYTES:
            raise ValueError(f"command must be one of {sorted(FULL_CLOUD_POINT_BYTES)}, "
                             f"got {command!r}")
        full = full_cloud_bytes(n_full, command)
    subsampled = n_full is not None and n < n_full
    need = (subsample_run_bytes(n_full, n, k, command, fast=fast) if subsampled
            else eigensystem_run_bytes(n, k, fast=fast))
    what = (f"the eigensystem of {k} eigenpairs on {n} points (operator, solver "
            "workspace, result)")
    if subsampled:
        what += f" with the {command} stages on all {n_full} points"
    hint = "ask for fewer eigenpairs with -k, or subsample the cloud"
    if budget is not None and need > budget and budget <= RUN_BASE_BYTES and n_full is None:
        hint = (f"the budget is below the {format_size(RUN_BASE_BYTES)} a pcshape run holds "
                "before its largest stage (the interpreter, NumPy, SciPy, the cloud): no -k or "
                "subsample fits in it")
    elif budget is not None and need > budget and subsample_option is not None:
        fit = points_within_budget(k, budget, fast=fast,
                                   beside=full if n_full is not None else None)
        if n_full is not None and fit < 4:
            # no subsample helps: the stages on every point alone fill the budget; say what
            # a budget must hold for a modest subsample to run
            hint = (f"no {subsample_option} fits: {command}'s stages on all {n_full} points "
                    f"alone need {format_size(full)}")
            # only a subsample smaller than the cloud is an example: on a 4,706-point cloud
            # it named "--subsample 4706", the whole cloud, at more than the whole run
            example = min(10_000, n)
            if example < n_full:
                example_need = subsample_run_bytes(n_full, example, k, command, fast=fast)
                hint += (f"; {subsample_option} {example} at -k {k} needs "
                         f"{format_size(example_need)}")
            hint += ", so run on a smaller cloud (a crop or a voxel subsample of the file)"
        elif 4 <= fit < n:
            # k pairs need more than k points: a smaller k then comes with the subsample
            hint = (f"subsample the cloud with {subsample_option} {fit} (fits the budget"
                    + (f" at -k {k})" if fit > k else f" only with -k under {fit})")
                    + ", or ask for fewer eigenpairs with -k")
    check_budget(need, what, hint=hint)


def edges_run_bytes(n: int) -> float:
    """Peak memory (bytes) of ``pcshape edges`` on ``n`` points (:data:`EDGES_POINT_BYTES`)."""
    return RUN_BASE_BYTES + EDGES_POINT_BYTES * n


def info_run_bytes(n: int, neighbors: int) -> float:
    """Peak memory (bytes) of ``pcshape info --neighbors neighbors`` on ``n`` points."""
    return RUN_BASE_BYTES + (INFO_NEIGHBOR_BYTES * neighbors + INFO_POINT_BYTES) * n


def info_neighbors_within_budget(n: int, budget: float) -> int:
    """The largest ``--neighbors`` K with :func:`info_run_bytes` (n, K) within ``budget``
    (below 1 when none fits)."""
    return int(((budget - RUN_BASE_BYTES) / max(n, 1) - INFO_POINT_BYTES) // INFO_NEIGHBOR_BYTES)


def largest_fitting(per_point: float, budget: float, base: float = RUN_BASE_BYTES) -> int:
    """The most points ``n`` with ``base + per_point * n <= budget``, rounded down to two
    significant digits (0 when none fits)."""
    return _two_digits(int(max(budget - base, 0) // per_point))


def _two_digits(n: int) -> int:
    """``n`` rounded down to two significant digits (from 100 up)."""
    if n >= 100:
        scale = 10 ** (len(str(n)) - 2)
        n = n // scale * scale
    return n


_UNITS = {
    "": 1, "b": 1,
    "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9, "gb": 10**9,
    "t": 10**12, "tb": 10**12,
    "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40,
}


def parse_size(text: str) -> int:
    """Parse a human size such as ``"4GB"``, ``"512 MiB"`` or ``"2e9"`` into bytes."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
    if m is None or m.group(2).lower() not in _UNITS:
        raise ValueError(f"cannot read a memory size from {text!r}; write e.g. '4GB' or '512MiB'")
    return int(float(m.group(1)) * _UNITS[m.group(2).lower()])


def format_size(nbytes: float) -> str:
    """``1.5e9`` -> ``"1.5 GB"`` (decimal units, as people read them)."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if abs(nbytes) >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{int(nbytes)} B"


#: budget values that mean "no limit" (the variable and ``--memory-budget`` alike)
UNLIMITED = frozenset({"0", "none", "off", "unlimited"})


def parse_budget(text: str) -> int | None:
    """A budget as written by a user: bytes, or ``None`` for one of the :data:`UNLIMITED` words."""
    if str(text).strip().lower() in UNLIMITED:
        return None
    return parse_size(text)


def memory_budget() -> int | None:
    """The budget in bytes: ``PCSHAPE_MEMORY_BUDGET`` if set, else half the physical memory.

    ``None`` means unlimited (the variable set to ``"0"`` or ``"none"``).
    """
    text = os.environ.get(ENV_VAR, "").strip()
    if text:
        try:
            return parse_budget(text)
        except ValueError as exc:
            raise ValueError(f"{ENV_VAR}={text!r}: {exc}") from None
    try:
        import psutil

        return int(psutil.virtual_memory().total // 2)
    except Exception:  # pragma: no cover - psutil is a dependency; be safe anyway
        try:
            return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2)
        except (ValueError, OSError, AttributeError):
            return None


def check_budget(nbytes: float, what: str, *, hint: str | None = None) -> None:
    """Raise :class:`MemoryBudgetError` if allocating ``nbytes`` for ``what`` exceeds the budget.

    Parameters
    ----------
    nbytes : float
        Size of the planned allocation.
    what : str
        What would be allocated, e.g. ``"the dense 150000×150000 heat kernel"``.
    hint : str, optional
        The way out specific to the caller (e.g. "ask for rows=..."); a generic one
        about ``PCSHAPE_MEMORY_BUDGET`` is always added.
    """
    budget = memory_budget()
    if budget is None or nbytes <= budget:
        return
    way_out = f"{hint}; " if hint else ""
    raise MemoryBudgetError(
        f"{what} would need {format_size(nbytes)}, over the memory budget of "
        f"{format_size(budget)}: {way_out}or raise the budget with {ENV_VAR}=<size> "
        f"(e.g. {ENV_VAR}=64GB)")


__all__ = ["check_budget", "memory_budget", "parse_size", "format_size", "ENV_VAR",
           "subsample_run_bytes", "full_cloud_bytes", "check_run_budget"]
