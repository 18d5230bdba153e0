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
#: what a whole ``pcshape hks`` / ``segment`` run peaks at (operator, factorisation, Krylov
#: basis, result): ``EIGENSYSTEM_RUN_BYTES`` per point and eigenpair plus a per-point term,
#: fitted above the measured peaks on real scans of 167k-241k points at k = 300 and k = 50
#: (docs/reliability.md, "Memory guards"); 64 bytes per point and eigenpair alone let a
#: k = 50 run of 3.0 GB through a 1 GB budget. The fast mode's subsample tries on a scan in
#: many fragments take more (``FAST_POINT_BYTES``).
EIGENSYSTEM_RUN_BYTES = 32.0
EIGENSYSTEM_POINT_BYTES = 11_500.0
FAST_POINT_BYTES = 16_500.0


def eigensystem_run_bytes(n: int, k: int, *, fast: bool = False) -> float:
    """Peak memory (bytes) of a command-line run that solves ``k`` eigenpairs on ``n`` points.

    Parameters
    ----------
    n : int
        Points of the cloud.
    k : int
        Eigenpairs solved.
    fast : bool
        Whether the fast mode (``--fast``) solves them.
    """
    per_point = FAST_POINT_BYTES if fast else EIGENSYSTEM_POINT_BYTES
    return EIGENSYSTEM_RUN_BYTES * n * k + per_point * n


def points_within_budget(k: int, budget: float, *, fast: bool = False) -> int:
    """The most points whose run of ``k`` eigenpairs fits ``budget`` bytes (the estimate
    :func:`eigensystem_run_bytes` is linear in n), rounded down to two significant digits."""
    per_point = eigensystem_run_bytes(1, k, fast=fast)
    n = int(budget // per_point)
    if n >= 100:
        scale = 10 ** (len(str(n)) - 2)
        n = n // scale * scale
    return n


def check_run_budget(n: int, k: int, *, fast: bool = False,
                     subsample_option: str | None = "--subsample") -> None:
    """Refuse (:class:`MemoryBudgetError`) a command-line run of ``k`` eigenpairs on ``n``
    points over the budget, before the operator is built (``pcshape hks`` and ``segment``).

    Parameters
    ----------
    n, k, fast :
        As for :func:`eigensystem_run_bytes`.
    subsample_option : str or None
        The command's option that subsamples the cloud (default ``--subsample``): the
        refusal names it with a size that fits the budget; None for a command without one.
    """
    hint = "ask for fewer eigenpairs with -k, or subsample the cloud"
    budget = memory_budget()
    fit = points_within_budget(k, budget, fast=fast) if budget is not None else 0
    if subsample_option is not None and 4 <= fit < n:
        # k pairs need more than k points: a smaller k then comes with the subsample
        hint = (f"subsample the cloud with {subsample_option} {fit} (fits the budget"
                + (f" at -k {k})" if fit > k else f" only with -k under {fit})")
                + ", or ask for fewer eigenpairs with -k")
    check_budget(eigensystem_run_bytes(n, k, fast=fast),
                 f"the eigensystem of {k} eigenpairs on {n} points (operator, solver "
                 "workspace, result)", hint=hint)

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


__all__ = ["check_budget", "memory_budget", "parse_size", "format_size", "ENV_VAR"]
