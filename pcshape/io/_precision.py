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

from ..errors import PcshapeWarning

# warn when the storage resolution exceeds this fraction of the median nearest-neighbour
# distance h. Measured on a 5000-point torus (h = 0.0246) with every axis rounded to a grid
# of step r, first 19 non-zero SPCL eigenvalues, largest relative change: r = 0.001 h 0.06 %
# (the operator's own floor), 0.01 h 0.14 %, 0.1 h 0.47 %, 0.3 h 0.86 %, h 5.4 %, 3 h 23 %
LIMIT = 0.1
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


def _median_spacing(points: np.ndarray) -> float | None:
    """Median distance from a point to its nearest point at a positive distance (None if none)."""
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(points, balanced_tree=False).query(points, k=2)
    d = dist[:, 1]
    d = d[d > 0]  # exact copies of a point say nothing about the sampling
    return float(np.median(d)) if d.size else None


def check_resolution(points: np.ndarray, dtype: np.dtype | None,
                     path: str | os.PathLike | None) -> float | None:
    """Warn (:class:`PcshapeWarning`) when ``dtype`` quantises ``points`` at their spacing.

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
    if dtype is None or len(points) < 2:
        return None
    step = resolution(dtype, points)
    if step is None:
        return None
    n = len(points)
    if n > _SAMPLE:
        rng = np.random.default_rng(0)
        # distinct indices drawn with replacement: choice(replace=False) permutes all n
        sample = points[np.unique(rng.integers(0, n, _SAMPLE))]
        m = len(sample)
        h_s = _median_spacing(sample)
        if h_s is not None and step.max() < LIMIT * h_s * m / n:
            return None
    h = _median_spacing(points)
    if h is None:
        return None
    ratio = step / h
    axis = int(np.argmax(ratio))
    if ratio[axis] <= LIMIT:
        return float(ratio[axis])
    name = "xyz"[axis]
    distinct = len(np.unique(points[:, axis]))
    top = float(np.abs(points[:, axis]).max())
    kind = (f"as {np.dtype(dtype).name}" if np.dtype(dtype).kind == "f"
            else f"as integers ({np.dtype(dtype).name})")
    where = f"{os.fspath(path)}: " if path is not None else ""
    warnings.warn(
        f"{where}coordinates are stored {kind}, whose step at |{name}| = {top:.6g} is "
        f"{step[axis]:.3g}, {ratio[axis]:.3g} times the median nearest-neighbour distance "
        f"{h:.3g} (only {distinct} distinct {name} values among {n} points): the shape is "
        f"quantised and eigenvalues and segments will be off; store the coordinates as "
        f"float64, or relative to an offset near the cloud (e.g. minus its centre)",
        PcshapeWarning, stacklevel=3)
    return float(ratio[axis])
