"""Argument checks shared by the public functions (one message style everywhere)."""
from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np

#: pcshape's own folder: frames whose file lies under it are the package's, not the user's
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


def user_stacklevel() -> int:
    """The ``stacklevel`` that makes ``warnings.warn``, called in the function that calls
    this, point at the first frame outside pcshape: the user's line, however many pcshape
    functions lie between (``check_points`` called directly warned at ``sys:1`` with a fixed
    ``stacklevel=3``, which suited ``pcshape.read`` only). When every frame is pcshape's (the
    command line), the outermost one."""
    frame = sys._getframe(1)  # the function that warns: stacklevel 1
    level = 1
    while frame.f_back is not None and frame.f_code.co_filename.startswith(_PACKAGE_DIR):
        frame = frame.f_back
        level += 1
    return level


def is_real(value: Any) -> bool:
    """A real number: an int or a float (NumPy's too, and a 0-d array of one), not a bool, a
    string or None."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    return not isinstance(value, (bool, np.bool_)) and isinstance(
        value, (int, np.integer, float, np.floating))


def count(value: Any, name: str, minimum: int = 1) -> int:
    """``value`` as an int ≥ ``minimum``; a float only when it is whole (5.0, not 5.5), never
    a bool or a string — those were silently truncated or coerced before."""
    if not is_real(value):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    # a Python int past int64 (10**30) is whole and finite, but np.isfinite refuses it
    # ("ufunc 'isfinite' not supported for the input types")
    if not isinstance(value, (int, np.integer)) and (not np.isfinite(value)
                                                     or int(value) != value):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return int(value)


def positive(value: Any, name: str) -> float:
    """``value`` as a finite float > 0."""
    if not is_real(value):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def real(value: Any, name: str, lo: float | None = None, hi: float | None = None, *,
         lo_open: bool = False, hi_open: bool = False) -> float:
    """``value`` as a finite float in ``[lo, hi]`` (``(lo`` / ``hi)`` with ``lo_open`` /
    ``hi_open``; no bound where None); never a bool, a string or None."""
    left, right = ("(" if lo_open else "[") if lo is not None else "(", \
        (")" if hi_open else "]") if hi is not None else ")"
    span = f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{right}"
    if not is_real(value) or not np.isfinite(value) or (
            lo is not None and (value <= lo if lo_open else value < lo)) or (
            hi is not None and (value >= hi if hi_open else value > hi)):
        raise ValueError(f"{name} must be a finite number in {span}, got {value!r}")
    return float(value)


def flag(value: Any, name: str) -> bool:
    """``value`` as a bool: True or False (NumPy's too), not 'yes', None or 2."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def choice(value: Any, name: str, options: tuple[str, ...]) -> str:
    """``value`` if it is one of the strings ``options``."""
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"unknown {name} {value!r}; choose " +
                         ", ".join(repr(o) for o in options[:-1]) + f" or {options[-1]!r}")
    return value


def seed(value: Any, name: str = "seed") -> int | None:
    """A random seed: None, or an integer >= 0 (a NumPy integer, a whole float too). Anything
    else was passed to NumPy, whose SeedSequence error did not say which argument it was."""
    if value is None:
        return None
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        # any size: NumPy takes seeds wider than int64 (a SeedSequence's 128-bit entropy),
        # where np.isfinite of such an int was a TypeError
        if value < 0:
            raise ValueError(f"{name} must be a non-negative integer or None, got {value!r}")
        return int(value)
    if not is_real(value) or not np.isfinite(value) or int(value) != value or value < 0:
        raise ValueError(f"{name} must be a non-negative integer or None, got {value!r}")
    return int(value)


def per_point(values: Any, name: str) -> np.ndarray:
    """``values`` as a 1-D float64 array (one value per point), or a ValueError naming it
    ("could not convert string to float: 'abc'" said neither which argument nor why)."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be real numbers, one per point, got "
                         f"{type(values).__name__}") from None
    if arr.ndim != 1 and not (arr.ndim == 2 and 1 in arr.shape):
        raise ValueError(f"{name} must be one value per point, got shape {arr.shape}")
    return arr.ravel()


def segment_labels(seg: Any, caller: str) -> np.ndarray:
    """``seg.labels`` as int64, or a ValueError saying what makes ``seg`` inconsistent: labels
    must be -1 (unassigned) or 0..n_segments-1. A hand-edited Segmentation (``dataclasses.replace(seg, labels=...)``) with a label 99 of 28
    segments died in group_segments' "index 99 is out of bounds" and in
    remove_small_segments' "operands could not be broadcast together"."""
    labels = np.asarray(seg.labels)
    if labels.ndim != 1 or (labels.size and labels.dtype.kind not in "iu"):
        raise ValueError(f"{caller}: seg.labels must be one integer label per point, got "
                         f"shape {labels.shape} of {labels.dtype}")
    m = seg.n_segments
    if not is_real(m) or int(m) != m or m < 0:
        raise ValueError(f"{caller}: seg.n_segments must be a count, got {m!r}")
    m = int(m)
    if labels.size and (labels.min() < -1 or labels.max() >= m):
        bad = int(labels.max()) if labels.max() >= m else int(labels.min())
        raise ValueError(f"{caller}: seg has label {bad} but n_segments = {m}: labels must be "
                         f"-1 (unassigned) or 0..{m - 1}")
    return labels.astype(np.int64, copy=False)


class IndexOutOfRange(IndexError, ValueError):
    """A point index outside ``0..n-1``: an ``IndexError`` (what it always was) that is also a
    ``ValueError``, the type of every other bad-argument error, so either ``except`` works."""


def point_indices(values: Any, n: int, name: str = "rows") -> np.ndarray:
    """``values`` (an int, a sequence of ints, a boolean mask of length n, or empty) as int64
    point indices in ``0..n-1``, in the order given.

    A negative index is refused (:class:`IndexOutOfRange`): ``rows=[-1]`` used to mean the
    last point here while ``ring_neighborhoods(op, -1)`` refused it, and an index past the
    end gave "row index out of range" without the bound. An empty sequence is no indices
    (``np.asarray([])`` is float64, which was refused as "got float64").
    """
    arr = np.atleast_1d(np.asarray(values)).ravel()
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise ValueError(f"a boolean {name} mask must have length {n}, got {arr.shape}")
        return np.nonzero(arr)[0].astype(np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must be integer indices or a boolean mask, got {arr.dtype}")
    if arr.min() < 0:
        raise IndexOutOfRange(f"{name} index {int(arr.min())} is negative: point indices are "
                              f"0..{n - 1} (no counting from the end)")
    if arr.max() >= n:
        raise IndexOutOfRange(f"{name} index {int(arr.max())} out of range: point indices are "
                              f"0..{n - 1} for {n} points")
    return arr.astype(np.int64)


def same_points(a: Any, b: Any, tol: float = 1e-9) -> bool:
    """Whether two (n, 3) point arrays are one cloud, up to translation and uniform scale
    (an operator built on ``cloud.normalized()`` still belongs to ``cloud``). Another cloud
    with as many points is not: its pieces used to be accepted point for point."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or len(a) == 0:
        return False

    def unit_box(p: np.ndarray) -> np.ndarray:
        lo = p.min(axis=0)
        extent = float((p.max(axis=0) - lo).max())
        return (p - lo) / (extent if extent > 0 else 1.0)

    return bool(np.abs(unit_box(a) - unit_box(b)).max() <= tol)


def same_mass(a: Any, b: Any, rtol: float = 1e-6) -> bool:
    """Whether two mass vectors are one operator's, up to a uniform factor (an eigensystem
    carries the mass of the operator it was solved for). The SPCL's mass scales exactly with
    the cloud; robust_laplacian's does not (its mollification is absolute), so its operator on
    the raw cloud and on ``cloud.normalized()`` are two operators."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or len(a) == 0 or not (b > 0).all():
        return False
    ratio = a / b
    return bool(np.abs(ratio - np.median(ratio)).max() <= rtol * abs(np.median(ratio)))


def point_count(obj: Any) -> int | None:
    """How many points an eigensystem or operator describes: the length of its ``points``,
    ``mass`` or the rows of its ``vectors`` (the first it has), None when it has none."""
    for attr in ("points", "mass", "vectors"):
        value = getattr(obj, attr, None)
        if value is not None and np.ndim(value) >= 1:
            return int(np.shape(value)[0])
    return None


def check_same_operator(eig: Any, op: Any) -> None:
    """ValueError when ``eig`` and ``op`` describe clouds of different sizes, or ``eig``
    carries a mass that is not ``op``'s (see :func:`same_mass`); NaN is left to the checks
    that name it. ``op=None`` passes. The size check is here so that no (eig, op) function
    can skip it: ``shapedna(eig, op=...)`` had none, and gave an IndexError or, with an op
    of one component, the unfiltered spectrum."""
    if op is None:
        return
    n_eig, n_op = point_count(eig), point_count(op)
    if n_eig is not None and n_op is not None and n_eig != n_op:
        raise ValueError(f"eig has {n_eig} points but op {n_op}: they must describe the same "
                         "cloud")
    mass, op_mass = getattr(eig, "mass", None), getattr(op, "mass", None)
    if mass is None or op_mass is None or np.shape(mass) != np.shape(op_mass) or \
            not np.isfinite(np.asarray(mass, dtype=np.float64)).all():
        return
    if not same_mass(mass, op_mass):
        raise ValueError("eig was solved for another operator than op (their masses differ "
                         "beyond a uniform scale): they must describe the same cloud; build "
                         "op on the points eig was solved for (the command line solves on "
                         "cloud.normalized())")


# what each kind of argument must carry, and how a user gets one
_KINDS = {
    "eigensystem": (("values", "vectors"), "an Eigensystem (pcshape.eigensystem(op))"),
    "eigenvalues": (("values",), "an Eigensystem (pcshape.eigensystem(op))"),
    "operator": (("stiffness", "points"), "a LaplaceOperator (pcshape.laplacian(cloud))"),
    "segmentation": (("labels", "n_segments", "peak_value"),
                     "a Segmentation (pcshape.segment(cloud))"),
}


def expect(obj: Any, kind: str, caller: str, name: str) -> None:
    """TypeError saying what ``caller`` needs, where ``obj`` lacks what a ``kind`` carries
    (duck-typed: any object with those attributes passes). Without it a wrong object died
    deep inside with "'LaplaceOperator' object has no attribute 'values'"."""
    attrs, what = _KINDS[kind]
    if not all(hasattr(obj, a) for a in attrs):
        raise TypeError(f"{caller}: {name} must be {what}, got {type(obj).__name__}")
