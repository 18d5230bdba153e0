"""Is a file's coordinate type fine enough for its point spacing?

A float32 coordinate has 24 significant bits: at |y| = 4.2e6 consecutive values are 0.5
apart, so a scan with 1 cm spacing stored that way in georeferenced coordinates is snapped
onto planes 0.5 apart and every operator then sees a different shape (eigenvalues ~100 %
off). :func:`check_resolution` compares the storage resolution at the cloud's largest
|coordinate| with the median nearest-neighbour distance and warns when it exceeds
:data:`LIMIT` of it.
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from ..cloud import nearest_distinct_distances
from ..errors import PcshapeWarning

# warn when the storage resolution exceeds this fraction of the median nearest-neighbour
# distance h. Measured on a 5000-point torus (h = 0.0246) with every axis rounded to a grid
# of step r, first 19 non-zero SPCL eigenvalues, largest relative change: r = 0.001 h 0.06 %
# (the operator's own floor), 0.01 h 0.14 %, 0.1 h 0.47 %, 0.3 h 0.86 %, h 5.4 %, 3 h 23 %
LIMIT = 0.1
# Decimal text. Digits say where the text stops, not whether the values were rounded there:
# a grid written as integers ("3 7 0", spacing 1) ends at its spacing and lost nothing. What
# rounding leaves and a grid does not is points made copies of each other, so text warns
# when at least TEXT_COPIES of the points are exact copies of another AND the last digit
# written is at least LIMIT_TEXT of the distinct points' median spacing (rounding could have
# merged them). A 5000-point torus (spacing 0.0074) written with %.1f / %.2f / %.3f: 96.6 % /
# 16.9 % / 0.28 % copies at a digit 1 / 1 / 0.14 spacings; "%g" at |y| = 4.2e6: 95.8 %.
# Under TEXT_MIN_POINTS points a copy or two is no evidence either way.
LIMIT_TEXT = 0.5
TEXT_COPIES = 0.05
TEXT_MIN_POINTS = 100
# points the cheap first estimate of the spacing looks at
_SAMPLE = 5000


def resolution(dtype: np.dtype, points: np.ndarray) -> np.ndarray | None:
    """Per axis, the step between representable values of ``dtype`` at the largest |coordinate|.

    None for float64 and wider (fine enough for any cloud this package can work with);
    integer types step by 1.
    """
    dtype = np.dtype(dtype)
    if dtype.kind == "f" and dtype.itemsize >= 8:
        return None
    if dtype.kind in "iub":
        return np.ones(3)
    if dtype.kind != "f":
        return None
    top = np.abs(points).max(axis=0).astype(dtype)
    return np.spacing(top).astype(np.float64)


def _median_spacing(nearest: np.ndarray) -> float | None:
    """The median over distinct positions of ``nearest``
    (:func:`pcshape.cloud.nearest_distinct_distances`); None for fewer than 2 positions."""
    return float(np.median(nearest)) if len(nearest) >= 2 else None


def check_resolution(points: np.ndarray, dtype: np.dtype | None,
                     path: str | os.PathLike | None, *,
                     step: np.ndarray | None = None) -> float | None:
    """Warn (:class:`PcshapeWarning`) when ``dtype`` quantises ``points`` at their spacing.

    ``step``: for decimal text, the per-axis place of the last digit written (the reader's
    ``coord_step``), judged as :data:`LIMIT_TEXT` and :data:`TEXT_COPIES` say instead of by
    the type's resolution.

    Costs one KD-tree on at most :data:`_SAMPLE` points for most files: a random sample's
    median nearest-neighbour distance h_s, scaled by ``m / n`` (the thinnest a d-dimensional
    sampling can get when n / m times denser, (m / n)^(1/d) >= m / n), bounds the full
    cloud's from below; only when the resolution is not below :data:`LIMIT` of that bound
    is the whole cloud's median computed (one more tree).

    Returns
    -------
    float or None
        The worst axis's resolution over the median nearest-neighbour distance, where it was
        computed on the whole cloud; None where the type is fine or the sample ruled it out.
    """
    text = step is not None
    if len(points) < 2 or (dtype is None and not text):
        return None
    if text:
        step, limit = np.asarray(step, dtype=np.float64), LIMIT_TEXT
    else:
        step, limit = resolution(dtype, points), LIMIT
    if step is None or not step.max() > 0:
        return None
    n = len(points)
    if text and n < TEXT_MIN_POINTS:
        return None
    if n > _SAMPLE:
        rng = np.random.default_rng(0)
        # distinct indices drawn with replacement: choice(replace=False) permutes all n
        sample = points[np.unique(rng.integers(0, n, _SAMPLE))]
        m = len(sample)
        h_s = _median_spacing(nearest_distinct_distances(sample)[0])
        if h_s is not None and step.max() < limit * h_s * m / n:
            return None
    nearest = nearest_distinct_distances(points)[0]
    copies = n - len(nearest)
    if text and copies < TEXT_COPIES * n:
        return None  # nothing merged: whatever the digits, no information was lost
    h = _median_spacing(nearest)
    if h is None:
        return None
    ratio = step / h
    axis = int(np.argmax(ratio))
    if ratio[axis] <= limit:
        return float(ratio[axis])
    name = "xyz"[axis]
    values = len(np.unique(points[:, axis]))
    top = float(np.abs(points[:, axis]).max())
    if text:
        kind, unit = "as decimal text", "last digit written"
    else:
        kind = (f"as {np.dtype(dtype).name}" if np.dtype(dtype).kind == "f"
                else f"as integers ({np.dtype(dtype).name})")
        unit = "step"
    where = f"{os.fspath(path)}: " if path is not None else ""
    warnings.warn(
        f"{where}coordinates are stored {kind}, whose {unit} at |{name}| = {top:.6g} is "
        f"{step[axis]:.3g}, {ratio[axis]:.3g} times the median nearest-neighbour distance "
        f"{h:.3g} (only {values} distinct {name} values among {n} points"
        + (f", {copies} points exact copies of others" if copies else "") + "): the shape is "
        f"quantised and eigenvalues and segments will be off; store the coordinates "
        + ("with more digits (e.g. %.17g)" if text else "as float64")
        + ", or relative to an offset near the cloud (e.g. minus its centre)",
        PcshapeWarning, stacklevel=3)
    return float(ratio[axis])
