"""Is a file's coordinate type fine enough for its point spacing?

A float32 coordinate has 24 significant bits: at |y| = 4.2e6 consecutive values are 0.5
apart, so a scan with 1 cm spacing stored that way in georeferenced coordinates is snapped
onto planes 0.5 apart and every operator then sees a different shape (eigenvalues ~100 %
off). :func:`check_resolution` compares the storage resolution at the cloud's largest
|coordinate| with the median nearest-neighbour distance of the distinct positions and warns
when it exceeds :data:`LIMIT` of it (decimal text: :data:`LIMIT_TEXT` of the last digit's
place), unless the positions are a lattice of their own at that step (an integer grid).
"""
from __future__ import annotations

import os
import warnings

import numpy as np

from .._args import user_stacklevel
from ..cloud import nearest_distinct_distances
from ..errors import PcshapeWarning

# warn when the storage resolution exceeds this fraction of the median nearest-neighbour
# distance h. Measured on a 5000-point torus (h = 0.0246) with every axis rounded to a grid
# of step r, first 19 non-zero SPCL eigenvalues, largest relative change: r = 0.001 h 0.06 %
# (the operator's own floor), 0.01 h 0.14 %, 0.1 h 0.47 %, 0.3 h 0.86 %, h 5.4 %, 3 h 23 %
LIMIT = 0.1
# Decimal text: its digits say where the text stops, not whether the values were rounded
# there, so it warns when the last digit written exceeds LIMIT_TEXT of the median spacing of
# the distinct positions (and the positions are not a lattice of their own, below). A
# 5000-point torus (spacing 0.0074) written with %.1f / %.2f / %.3f: a digit at 1 / 1 /
# 0.14 spacings; "%g" at |y| = 4.2e6: 1. Under TEXT_MIN_POINTS points nothing is judged.
LIMIT_TEXT = 0.5
# "exceeds" by more than float noise: %.2f of the torus * 0.7 has a median spacing of
# exactly two digits, computed 0.01999999999999999 (ratio 0.5000000000000002); exactly
# half does not warn, as the documented "more than half" says
_ABOVE = 1 + 1e-9
TEXT_MIN_POINTS = 100
# A lattice of the data's own (a grid written as integers "3 7 0", voxel indices, a depth
# image's pixels, an int16 .npy, a checkerboard of a grid): at least LATTICE_SHARE of the
# distinct positions have their nearest other position the same distance away, that distance
# at least a step, at most MERGED of the points are copies of others (the same point recorded
# twice is half the points at most) and at most MULTIPLE of the positions hold 3 or more
# points (rows recorded twice: pairs). Storage represents such a cloud exactly, whatever the
# ratio: the copies are the data's own. It is the share that tells, not the length: every
# position of text or integers lies on the step's lattice, so any nearest distance is
# sqrt(a^2 + b^2 + c^2) steps, and the checkerboard's sqrt 2 is as much its own as a grid's 1.
# Rounding a sampling of spacing h to a step s >= h / 2 leaves holes next to its merges:
# measured on the torus written as integers (spacing 0.0246 * scale), the share of positions
# at the median distance (1 step; sqrt 2 at scale 60) is 0.25 / 0.51 / 0.71 / 0.93 / 0.989
# at scale 60 / 40 / 30 / 20 / 15 (4.4 / 10 / 17 / 31 / 47 % copies), 0.999 at scale 10
# (71 % copies); a 60 x 60 grid, its checkerboard, the voxel indices of a torus (step 1/20 ..
# 1/80 of its radius) and either with 10 % of its rows repeated: 1.00.
LATTICE_SHARE = 0.99
MERGED = 0.5
# A sampling denser than the step fills every cell, so its positions are a lattice by share;
# its copies come 3, 4, 5 to a position, which rows recorded twice never give: 4000 random
# points on a plane at 1.3 / 1.5 / 2 per unit cell rounded to integers (share 0.990 / 0.995 /
# 0.997, 43 / 48 / 56 % copies) have 18 / 24 / 36 % of their positions holding 3 or more;
# random points in a cube at 1.5 per cell (share 0.993) 19 %, the torus * 10 62 %; a 60 x 60
# grid with 10 % / 30 % / 50 % more rows drawn at random (with replacement) 0 / 3.9 / 9.2 %
MULTIPLE = 0.05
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


def _own_lattice(nearest: np.ndarray, inverse: np.ndarray, step: float) -> bool:
    """Whether the distinct positions, whose nearest-other distances are ``nearest`` and
    whose points ``inverse`` (:func:`pcshape.cloud.nearest_distinct_distances`), form a
    lattice of their own at ``step``: at least :data:`LATTICE_SHARE` of them the same
    distance (``step`` or more) from their nearest, at most :data:`MERGED` of the points
    copies of others and at most :data:`MULTIPLE` of the positions holding 3 or more points."""
    n = len(inverse)
    if n - len(nearest) > MERGED * n:
        return False  # more than one copy per point on average: storage merged them
    if np.mean(np.bincount(inverse) >= 3) > MULTIPLE:
        return False  # copies by threes and fours: a denser sampling merged by storage
    mode = float(np.median(nearest))  # the value LATTICE_SHARE > 1/2 of them have, if any
    # 1e-3 of a step: float64 differences of text values at 4.2e6 are ~1e-7 steps off, and
    # distinct lattice lengths (1, sqrt 2, sqrt 3, 2 steps) are 0.2+ steps apart; a mode under
    # a step is a finer axis's (float32 x at 5e5 beside y at 4.2e6), not this one's lattice
    if not mode >= (1 - 1e-3) * step:
        return False
    return bool(np.mean(np.abs(nearest - mode) <= 1e-3 * step) >= LATTICE_SHARE)


def _place_of(values: np.ndarray, step: float) -> float:
    """The power of ten, ``step`` or below, on whose non-zero multiples at least half of the
    non-zero ``values`` lie (of a random :data:`_SAMPLE` of them): ``step`` where the text was
    rounded there; 0 where none is above 1e-12 of their median magnitude (float64 values are
    all "multiples" of a place that fine). A value rounded to 0 was written "0": no evidence."""
    if len(values) > _SAMPLE:
        values = values[np.random.default_rng(1).integers(0, len(values), _SAMPLE)]
    values = np.abs(values[values != 0])
    if len(values) == 0:
        return 0.0
    floor = 1e-12 * float(np.median(values))
    place = int(np.round(np.log10(step)))
    while 10.0 ** place > floor:
        q = values / 10.0 ** place
        # 1e-3 of a place: q below 1e12 carries errors under 2e-4
        whole = np.round(q)
        if np.mean((whole >= 1) & (np.abs(q - whole) <= 1e-3)) >= 0.5:
            return 10.0 ** place
        place -= 1
    return 0.0


def check_resolution(points: np.ndarray, dtype: np.dtype | None,
                     path: str | os.PathLike | None, *,
                     step: np.ndarray | None = None) -> float | None:
    """Warn (:class:`PcshapeWarning`) when ``dtype`` quantises ``points`` at their spacing.

    ``step``: for decimal text, the per-axis place of the last digit written (the reader's
    ``coord_step``), judged against :data:`LIMIT_TEXT` instead of the type's resolution
    against :data:`LIMIT`. Either way a cloud whose distinct positions form a lattice of
    their own at the step (:func:`_own_lattice`: an integer grid, voxel indices) does not
    warn: the storage represents it exactly, and its copies are its own.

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
    nearest, inverse = nearest_distinct_distances(points)
    copies = n - len(nearest)
    h = _median_spacing(nearest)
    if h is None:
        return None
    ratio = step / h
    if text and (ratio > limit * _ABOVE).any():
        # the place written at the largest |coordinate| (an outlier's "1.7e+308" beside a
        # sphere written to 19 digits) must be the one the points sit on to have rounded them
        coarse = ratio > limit * _ABOVE
        step = step.copy()
        step[coarse] = [_place_of(points[:, k], float(step[k])) for k in np.flatnonzero(coarse)]
        ratio = step / h
    axis = int(np.argmax(ratio))
    if ratio[axis] <= limit * _ABOVE or _own_lattice(nearest, inverse, float(step[axis])):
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
        PcshapeWarning, stacklevel=user_stacklevel())
    return float(ratio[axis])
