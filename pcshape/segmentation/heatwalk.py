"""Heat Walks (Benjamin, Polk, Vishwanathan, Ramani 2011), the paper's point-cloud version.

The paper's steps (Section "Heat Walks"):

1-3. from the operator's eigensystem, the heat potential ``s¹(x) = k_t(x, x)`` (the HKS);
4.   each point's exemplar ``e^{m+1}(x) = argmax_{y ∈ E^m} min(k_t(x, y), s^m(y))``;
5.   ``s^{m+1}(x) = max_{y ∈ E^m} min(k_t(x, y), s^m(y))``;
6.   repeat until the exemplar set ``E`` stops changing: the accumulator regions;
7-8. split off the dissipator: ``p_x(y) = k_t(x, y) / Σ_y k_t(x, y)``, ``p_U = 1/n``,
     ``p_i`` the mean distribution of region i; x goes to the dissipator when
     ``KLD(p_x ‖ p_U) < KLD(p_x ‖ p_{i(x)})``, tested only in regions whose p_i is told
     apart from uniform heat by more than the sampling does (:func:`_dissipators`).

Coinciding points are one point (:func:`pcshape.graph.distinct_points`), as for persistence
and curvature: the walk runs on the distinct points with each eigenvector's mean over the
copies (:func:`_copy_means`), and the copies share their point's label.

The n×n heat kernel is never held: rows ``k_t(x, ·) = Σ_i e^{-λ_i t} φ_i(x) φ_i(·)`` are made
from the eigenvectors a block at a time and reduced at once (a max-min over the columns of the
current exemplars, or a dot product with a region's log-density). Memory is O(n·k + b·n) for
k eigenpairs and blocks of b rows, plus the plateau merge's table of the heat flow between
every two of the r walk regions: 8·r² bytes, checked against the memory budget (r is tens with
the default ``tol``; ``tol = 0`` leaves thousands: 3,740 regions, 112 MB, on ball_and_cube's
8,000 points). The merge sorts and sweeps only the region pairs that can ever merge. The
measurements that set the block size are in ``docs/heatwalk.md``.
"""
from __future__ import annotations

import functools
import time
from typing import Any, Callable, Iterator

import numpy as np

from .._args import user_stacklevel
from ..cloud import lexicographic_order
from ..graph import propagate_labels  # noqa: F401  (public here too, where it began)
from . import Segmentation

# Target size of one block of kernel rows. 32 MB keeps the block in a few cache-friendly GEMMs
# and the peak memory low; larger blocks were not faster (docs/heatwalk.md).
BLOCK_BYTES = 32 * 2**20
# p_i is floored at this fraction of the uniform density 1/n before its logarithm is taken:
# truncating the spectrum makes far kernel values slightly negative, where the exact kernel is
# positive but negligible.
DENSITY_FLOOR = 1e-6
# Least sampling level ε of the dissipator test (see _dissipators): a KLD of 1e-12 is a relative
# difference of ~1e-6 between distributions, far above the kernel's round-off (~1e-13)
UNIFORM_FLOOR = 1e-12
# Slack on a point's own heat capacity in the vote (see heat_walk's ``tol``; docs/heatwalk.md)
TOL = 0.02
# Regions merge when the heat between them drops below the higher exemplar by less than
# PLATEAU (relative), or by less than MERGE HKS noise levels where noise is the larger: every
# test shape is right for a plateau of 0.10-0.14 (docs/heatwalk.md)
MERGE = 2.0
PLATEAU = 0.12
# Larger walks are refused up front: time grows as n²·k (docs/heatwalk.md has the figures)
MAX_POINTS = 50_000


def _auto_block(n_cols: int, block_size: int | None) -> int:
    if block_size is not None:
        from .._args import count

        return count(block_size, "block_size")
    return max(1, int(BLOCK_BYTES // (8 * max(n_cols, 1))))


def _row_blocks(n: int, block: int, report: Any = None) -> Iterator[slice]:
    """Slices of ``block`` rows; ``report(done, n)`` after each (a progress display)."""
    for start in range(0, n, block):
        stop = min(n, start + block)
        yield slice(start, stop)
        if report is not None:
            report(stop, n)


def _check_eig(eig: Any) -> tuple[np.ndarray, np.ndarray]:
    from ..signatures import _eig_arrays

    # the check hks and gps make: a wrong kind of object is a TypeError naming heat_walk (a
    # dict or np.load's NpzFile died in float() on the dict's .values method; a str or an
    # int was a ValueError where every other function raises a TypeError)
    values, vectors = _eig_arrays(eig, "heat_walk")
    if vectors.ndim != 2 or values.ndim != 1 or vectors.shape[1] != len(values):
        raise ValueError("eig must be an Eigensystem with values (k,) and vectors (n, k)")
    if not (np.isfinite(values).all() and np.isfinite(vectors).all()):
        raise ValueError("eig has NaN or inf eigenvalues or eigenvectors")
    return values, vectors


@functools.lru_cache(maxsize=None)
def _fps_kernel():
    from .._numba import njit

    @njit(cache=True, nogil=True)
    def fps(pts, first, m):  # pragma: no cover - compiled
        n = pts.shape[0]
        chosen = np.empty(m, dtype=np.int64)
        dist = np.empty(n)
        chosen[0] = first
        for i in range(n):
            d = 0.0
            for c in range(3):
                e = pts[i, c] - pts[first, c]
                d += e * e
            dist[i] = d
        for j in range(1, m):
            best = 0
            for i in range(n):
                if dist[i] > dist[best]:
                    best = i
                elif dist[i] == dist[best]:
                    # a tie goes to the lexicographically smallest position, never the lower
                    # index: the samples must not depend on the order of the rows (a grid
                    # ties). Inline: a compiled helper in the closure defeats numba's cache
                    for c in range(3):
                        if pts[i, c] != pts[best, c]:
                            if pts[i, c] < pts[best, c]:
                                best = i
                            break
            if dist[best] == 0.0:  # every distinct position is taken: the rest are copies
                return chosen[:j]
            chosen[j] = best
            for i in range(n):
                d = 0.0
                for c in range(3):
                    e = pts[i, c] - pts[best, c]
                    d += e * e
                if d < dist[i]:
                    dist[i] = d
        return chosen

    return fps


def farthest_point_sample(points: np.ndarray, m: int) -> np.ndarray:
    """Indices of ``m`` farthest-point samples of ``points`` (deterministic).

    Starts from the point farthest from the centroid, then repeatedly adds the point farthest
    from the samples chosen so far (Gonzalez's 2-approximation of the k-centre cover); fewer
    than ``m`` when the cloud has fewer distinct positions (copies are never sampled twice). The
    O(n·m) loop is compiled with numba: in NumPy each of the m steps allocates n-vectors, 117 s
    for 10,000 of 100,000 points on the loaded development machine (docs/heatwalk.md).

    The samples do not depend on the order of the rows: the centroid is summed over sorted
    coordinates (the same bits for any order), and equal distances go to the
    lexicographically smallest position (a 30 × 30 grid's 50 samples differed under a row
    permutation while ties went to the lower index). Only copies of one position, which are
    interchangeable, are told apart by their index.
    """
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64)[:, :3])
    n = len(pts)
    m = int(min(max(m, 1), n))
    centre = np.sort(pts, axis=0).mean(axis=0)
    d2 = ((pts - centre) ** 2).sum(axis=1)
    far = np.flatnonzero(d2 == d2.max())
    first = int(far[lexicographic_order(pts[far])[0]])
    return _fps_kernel()(pts, first, m)


def _roots(link: np.ndarray) -> np.ndarray:
    """Roots of the functional graph ``y -> link[y]`` on ``0..m-1``: the smallest member of
    the cycle each path ends in (a fixed point, or a cycle of mutual votes). The walk numbers
    its points in :func:`_walk_order`, so the smallest member is the one with the highest
    HKS, not the one that came first in the input.

    Pointer jumping, vectorised: after K doublings with 2^K ≥ m, ``jump[y] = link^(2^K)(y)``
    lies on y's cycle (a path has fewer than m nodes before it) and ``low[z]`` is the smallest
    of the 2^K nodes from z, which for a cycle node is the whole cycle. O(m log m); the
    Python walk it replaces tested ``z not in path`` on a list (a 10,000-chain: 0.85 s).
    """
    link = np.asarray(link, dtype=np.int64)
    jump = link.copy()
    low = np.arange(len(link))
    span = 1
    while span < len(link):
        np.minimum(low, low[jump], out=low)
        jump = jump[jump]
        span *= 2
    return low[jump]


def _walk_order(s1: np.ndarray, points: np.ndarray | None) -> np.ndarray:
    """The order in which the walk numbers its points: decreasing HKS ``s¹``, equal values
    by position (x, then y, then z; when the points are known), then the input order.

    Everything in the walk that an index decides -- a cycle of mutual votes collapsing to
    its first member, ``argmax`` ties, the regions' numbers and so the merge's order among
    equal flows, the order of the sums over a region -- then follows the heat and the
    geometry, not the order of the input rows: a row permutation of the cloud gives the
    same segmentation, permuted. (Before, a cycle went to its smallest input index:
    mechanical_part, 4,000 points, 60 eigenpairs: 32 segments, 36 after a permutation.)
    """
    keys: list[np.ndarray] = [-s1]
    if points is not None:
        p = np.asarray(points, dtype=np.float64)
        keys = [p[:, 2], p[:, 1], p[:, 0], -s1]
    return np.lexsort(keys)   # the last key first; stable, so the input order decides last


def _vote(scaled: np.ndarray, vectors: np.ndarray, s: np.ndarray, exemplars: np.ndarray,
          tol: float, block: int | None, report: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Steps 4-5 for every point: ``argmax_{y∈E} min(k_t(x, y), s(y))`` and its value.

    A point's own entry (when it is an exemplar) is discounted by ``1 - tol``.
    """
    n = len(s)
    cols = vectors[exemplars]               # (|E|, k)
    s_cols = s[exemplars]
    b = _auto_block(len(exemplars), block)
    choice = np.empty(n, dtype=np.int64)
    value = np.empty(n)
    for rows in _row_blocks(n, b, report):
        kb = scaled[rows] @ cols.T          # k_t(x, y) for x in the block, y in E
        np.minimum(kb, s_cols, out=kb)
        if tol > 0:
            xs = np.arange(rows.start, rows.stop)
            pos = np.minimum(np.searchsorted(exemplars, xs), len(exemplars) - 1)
            own = exemplars[pos] == xs
            kb[np.nonzero(own)[0], pos[own]] *= 1.0 - tol
        j = np.argmax(kb, axis=1)
        choice[rows] = exemplars[j]
        value[rows] = kb[np.arange(len(j)), j]
        if tol > 0:
            # the slack only decides the vote; an exemplar that stays keeps its potential
            # (step 5's value min(k_t(x,x), s(x)) = s(x)). Storing the discounted value
            # instead would shrink every staying exemplar by (1 - tol) per round, so far
            # kernel values would win after enough rounds and the result would depend on
            # how long the walk runs.
            stay = np.zeros(len(j), dtype=bool)
            stay[own] = j[own] == pos[own]
            value[rows.start + np.nonzero(stay)[0]] = s_cols[j[stay]]
    return choice, value


def _accumulate(scaled: np.ndarray, vectors: np.ndarray, s1: np.ndarray, max_iter: int,
                block: int | None, tol: float, report: Any = None
                ) -> tuple[np.ndarray, int, bool]:
    """Steps 4-6: iterate the exemplar vote to a fixed exemplar set.

    Every point votes among the current exemplars E (step 4) and takes the vote's value as
    its new heat potential (step 5). The next exemplar set is what the exemplars themselves
    chose, with each cycle of mutual choices (equal capacities, e.g. two points on a flat
    top) collapsed to one member; the walk stops when that set no longer changes (step 6).
    Returns ``(root exemplar of each point, iterations, converged)``.
    """
    n = len(s1)
    exemplars = np.arange(n)
    s = s1.copy()
    converged = False
    it = 0
    keys = root_of = exemplars
    choice = exemplars
    for it in range(1, max_iter + 1):
        choice, s = _vote(scaled, vectors, s, exemplars, tol, block, report)
        # the exemplars' own votes, as positions among the (sorted) exemplars
        keys = exemplars
        root_of = exemplars[_roots(np.searchsorted(exemplars, choice[exemplars]))]
        new_exemplars = np.unique(root_of)
        if np.array_equal(new_exemplars, exemplars):
            converged = True
            break
        exemplars = new_exemplars
    # every choice is one of the round's exemplars, i.e. one of keys
    return root_of[np.searchsorted(keys, choice)], it, converged


def _dissipators(scaled: np.ndarray, vectors: np.ndarray, labels: np.ndarray, n_regions: int,
                 block: int | None, report: Any = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Steps 7-8: which points are closer to uniform heat than to their region's mean.

    ``KLD(p_x‖p_U) - KLD(p_x‖p_i) = Σ_y p_x(y) log(n p_i(y))``, so a point is a dissipator
    exactly when that sum is negative; log p_x cancels and never has to be formed. Truncation
    can make kernel values non-positive: ``p_x`` uses ``max(k_t, 0)`` (renormalised), and
    ``p_i`` is floored at ``DENSITY_FLOOR / n``.

    The test means something only for a region whose mean distribution p_i is told apart from
    uniform heat by more than the sampling does: the whole cloud's mean ``p_all`` (heat that
    has spread everywhere) differs from ``p_U = 1/n`` by the point density alone, by
    ``ε = max(KLD(p_all‖p_U), UNIFORM_FLOOR)``. A region with ``KLD(p_i‖p_all) ≤ ε`` — one
    region covering the cloud, or one that holds nearly all of it — has ``p_i ≈ p_U`` up to
    that level, and the sign of each point's sum is then decided by the slowest mode's tilt
    or by round-off (fused_spheres(2000), one accumulator: 1011 of 2000 points at t·λ₁ = 5,
    1999 at t·λ₁ = 20); such a region gives no dissipator.
    Returns ``(is_dissipator, skipped regions, ε)``.
    """
    n = len(labels)
    is_dissipator = np.zeros(n, dtype=bool)
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(n_regions + 1))
    b = _auto_block(n, block)
    # Σ_{x∈i} k_t(x, ·) without the rows: the region's summed spectral coefficients
    coef = np.stack([scaled[order[bounds[i]:bounds[i + 1]]].sum(axis=0)
                     for i in range(n_regions)])
    cloud_sum = coef.sum(axis=0) @ vectors.T
    p_all = np.maximum(cloud_sum / cloud_sum.sum(), DENSITY_FLOOR / n) \
        if cloud_sum.sum() > 0 else np.full(n, 1.0 / n)
    p_all /= p_all.sum()
    level = max(float(np.sum(p_all * np.log(n * p_all))), UNIFORM_FLOOR)
    skipped = np.zeros(n_regions, dtype=bool)
    done = 0
    for i in range(n_regions):
        members = order[bounds[i]:bounds[i + 1]]
        if len(members) == 0:
            continue
        region_sum = coef[i] @ vectors.T
        total = region_sum.sum()
        if total <= 0:
            continue
        q = np.maximum(region_sum / total, DENSITY_FLOOR / n)
        # one region is the whole cloud: p_i is p_all itself, however it rounds
        contrast = 0.0 if n_regions == 1 else float(np.sum(q * np.log(q / p_all)))
        if contrast <= level:
            skipped[i] = True
            done += len(members)
            if report is not None:
                report(done, n)
            continue
        log_q = np.log(n * q)
        for rows in _row_blocks(len(members), b):
            x = members[rows]
            kb = scaled[x] @ vectors.T
            np.maximum(kb, 0.0, out=kb)
            # Σ_y max(k_t, 0) log(n p_i): the sign of the KLD difference (p_x's normaliser > 0)
            score = kb @ log_q
            is_dissipator[x] = (score < 0) | (kb.sum(axis=1) <= 0)
            done += len(x)
            if report is not None:
                report(done, n)
    return is_dissipator, skipped, level


def _copy_means(vectors: np.ndarray, mass: np.ndarray, group: np.ndarray, g: int
                ) -> np.ndarray:
    """Each eigenvector's mass-weighted mean over every group of coinciding points, (g, k).

    ``Σ_i e^{-λ_i t} ψ_i(a) ψ_i(b)`` with these means ψ is the heat that reaches the copies of
    b from unit heat spread over the copies of a, per unit mass: the kernel of the distinct
    points. A mode in which copies carry opposite values (the doubled cloud's operator has n
    of them, whose eigenvalues are set by the kernel's diagonal, not by the shape:
    15.55-15.88 for sphere(200) twice) has mean 0 and drops out; a mode constant on the
    copies is the distinct cloud's own. No threshold decides which mode is which, so a mode
    that mixes the two in a near-degenerate pair keeps just its symmetric part.
    """
    import scipy.sparse as sp

    n = len(group)
    total = np.bincount(group, weights=mass, minlength=g)
    if not (total > 0).all():  # masses are positive; guard anyway: plain means
        mass, total = np.ones(n), np.bincount(group, minlength=g).astype(np.float64)
    member = sp.csr_matrix((mass, (group, np.arange(n))), shape=(g, n))
    return np.ascontiguousarray((member @ vectors) / total[:, None])


def _warn_one_region(eig: Any, t: float, dissipator: bool) -> None:
    """The walk ended with one accumulator: say so, with t·λ₁ (heat_walk's own warning)."""
    import warnings

    from ..errors import PcshapeWarning
    from ..signatures import nonzero_modes

    nz = nonzero_modes(eig)
    scale = (f", t·λ₁ = {t * float(np.asarray(eig.values)[nz[0]]):.3g}" if len(nz) else "")
    tail = ("; no dissipator is split off (one region's mean heat is the whole cloud's, which "
            "the KLD test cannot tell from uniform)" if dissipator else "")
    warnings.warn(f"heat walk: one accumulator region formed at t = {t:.3g}{scale}: t is too "
                  f"large for this shape's features (or the walk has too few points){tail}",
                  PcshapeWarning, stacklevel=user_stacklevel())


def _flows_and_noise(scaled: np.ndarray, vectors: np.ndarray, s1: np.ndarray,
                     labels: np.ndarray, n_regions: int,
                     block: int | None, report: Any = None) -> tuple[np.ndarray, float]:
    """Region-to-region heat flow and the HKS noise level, in one pass over kernel rows.

    ``flow[a, b] = max_{x∈a, y∈b} k_t(x, y)``: the most heat that crosses between two
    accumulator regions (attained across their common boundary). The noise level is a robust
    standard deviation of the relative HKS difference between each point and its nearest
    point in diffusion distance, ``argmin_{y≠x} k_t(x,x) + k_t(y,y) − 2 k_t(x,y)`` (the
    distance between the points' heat distributions at t/2): ``median|Δ| / (0.6745·√2)``, the
    √2 because both values are noisy. Not the kernel-nearest ``argmax_y k_t(x, y)``: the kernel
    leans towards hotter points, so at large t that point lies far uphill (armadillo, t = 0.1:
    37 spacings away, "noise" 0.385 against 0.0024, and every region merged into one). Also
    returned: the median relative decay of the normalised kernel to that point,
    ``1 - k_t(x, y)/sqrt(k_t(x,x) k_t(y,y))``, the drop that even a perfectly flat plateau
    shows between neighbouring samples.
    Returns ``(flow, noise, decay)``.
    """
    from ..memory import check_budget

    n = len(s1)
    # the one r × r array of the walk: 8 r² bytes (tol = 0 leaves thousands of regions)
    check_budget(8.0 * n_regions * n_regions,
                 f"the {n_regions}×{n_regions} region flow table of the heat walk's merge",
                 hint="raise tol (fewer walk regions), walk on decimate= samples, or merge=0")
    flow = np.full((n_regions, n_regions), -np.inf)
    order = np.argsort(labels, kind="stable")
    nearest = np.empty(n, dtype=np.int64)
    k_near = np.empty(n)
    b = _auto_block(n, block)
    v_sorted = np.ascontiguousarray(vectors[order])
    pos = np.empty(n, dtype=np.int64)
    pos[order] = np.arange(n)
    half_potential = 0.5 * s1[order]
    col_labels = np.ascontiguousarray(labels[order], dtype=np.int64)
    region_max = _region_max_kernel()
    for rows in _row_blocks(n, b, report):
        kb = scaled[rows] @ v_sorted.T                    # columns in label order
        r = np.arange(rows.stop - rows.start)
        kb[r, pos[rows]] = -np.inf                         # exclude k_t(x, x)
        region_max(kb, labels[rows], col_labels, flow)
        # the diffusion distance to y, less the row's constant k_t(x, x): -2 (k - s¹(y)/2)
        jn = np.argmax(kb - half_potential, axis=1)
        nearest[rows] = order[jn]
        k_near[rows] = kb[r, jn]
    rel = np.abs(s1 - s1[nearest]) / np.maximum(np.maximum(s1, s1[nearest]), 1e-300)
    noise = float(np.median(rel) / (0.6745 * np.sqrt(2.0)))
    hx, hy = np.maximum(s1, 1e-300), np.maximum(s1[nearest], 1e-300)
    decay = float(np.median(1.0 - k_near / np.sqrt(hx * hy)))
    # flow = max(flow, flow.T), a block of rows at a time (no second r × r array): a block's
    # rows and columns are final once written, so later blocks read symmetric values there
    for rows in _row_blocks(n_regions, _auto_block(n_regions, None)):
        sym = np.maximum(flow[rows], flow[:, rows].T)
        flow[rows] = sym
        flow[:, rows] = sym.T
    return flow, noise, max(decay, 0.0)


@functools.lru_cache(maxsize=None)
def _region_max_kernel():
    from .._numba import njit

    @njit(cache=True, nogil=True)
    def region_max(kb, row_labels, col_labels, flow):  # pragma: no cover - compiled
        # flow[a, b] = max(flow[a, b], kb[i, j]) for the rows i of region a and the columns j
        # of region b, NaN kept as np.maximum keeps it. np.maximum.reduceat over the columns
        # and np.maximum.at over the rows took 3.8 s of the 7 s pass at 3,740 regions
        for i in range(kb.shape[0]):
            a = row_labels[i]
            for j in range(kb.shape[1]):
                v = kb[i, j]
                b = col_labels[j]
                f = flow[a, b]
                if f == f and (v > f or v != v):
                    flow[a, b] = v

    return region_max


@functools.lru_cache(maxsize=None)
def _merge_kernel():
    from .._numba import njit

    from . import persistence   # its union-find; a module, not the function, in the closure:
    # numba keys its cache on the closure's pickled values, which differ per process for a
    # compiled function (the kernel was compiled anew in every process)

    @njit(cache=True, nogil=True)
    def merge(r, iu, ju, f, order, potential, factor):  # pragma: no cover - compiled
        parent = np.arange(r)
        best = potential.copy()                    # the highest exemplar of each group
        for p in order:
            a = persistence._find(parent, iu[p])
            b = persistence._find(parent, ju[p])
            if a == b:
                continue
            high = best[b] if best[b] > best[a] else best[a]   # Python's max(best[a], best[b])
            if f[p] >= factor * high:
                if best[a] >= best[b]:
                    parent[b] = a
                else:
                    parent[a] = b
        group = np.empty(r, dtype=np.int64)
        for a in range(r):
            group[a] = persistence._find(parent, a)
        return group

    return merge


def _merge_candidates(flow: np.ndarray, potential: np.ndarray, factor: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs ``i < j`` (row-major order) that the merge can ever join, and their flows.

    A group's best potential only grows as groups merge and never exceeds the largest
    potential P, so the threshold ``factor · max(best)`` a pair meets is at least
    ``factor · max(pot_i, pot_j)`` (``factor ≥ 0``) or ``factor · P`` (``factor < 0``): a
    pair whose flow is below that, or not finite, is skipped by the sweep whatever happens
    before it. The table is scanned a block of rows at a time: the extra memory is the
    candidates (checked against the memory budget), never a second r × r array.
    """
    from ..memory import check_budget

    r = len(potential)
    pot = np.asarray(potential, dtype=np.float64)
    cols = np.arange(r)
    b = _auto_block(r, None)
    survivors = []
    total = 0
    for rows in _row_blocks(r, b):
        block = flow[rows]                                      # (b, r)
        if factor >= 0:
            bound = factor * np.maximum(pot[rows, None], pot[None, :])
        else:
            bound = factor * pot.max()
        with np.errstate(invalid="ignore"):
            keep = np.isfinite(block) & (block >= bound)
        keep &= cols[None, :] > np.arange(rows.start, rows.stop)[:, None]
        i, j = np.nonzero(keep)
        total += len(i)
        # two int32 indices, the flow and the sort's int64 order a candidate, with the
        # sort's temporaries
        check_budget(32.0 * total, f"{total} candidate region pairs of the heat walk's merge",
                     hint="raise tol (fewer walk regions) or walk on decimate= samples")
        survivors.append((i.astype(np.int32) + rows.start, j.astype(np.int32),
                          block[i, j].astype(np.float64)))
    if not survivors:
        empty = np.empty(0, dtype=np.int32)
        return empty, empty, np.empty(0)
    return tuple(np.concatenate(parts) for parts in zip(*survivors))  # type: ignore[return-value]


def _merge_plateaus(flow: np.ndarray, potential: np.ndarray, delta: float) -> np.ndarray:
    """Merge accumulator regions that one heat plateau connects; returns each region's group.

    Pairs are visited by decreasing flow (as a persistence sweep would); two groups merge when
    the flow between them is within ``delta`` (relative) of the *higher* of their best
    exemplars' potentials: heat then passes between the two exemplars with no drop that the
    noise does not explain, so neither exemplar's potential is dominated by a region of its
    own. A region below a real drop (a neck, or a lower sphere next to a higher one) keeps
    its exemplar. ``delta = max(plateau, merge·σ) + d``: σ the HKS noise level and d the
    median kernel decay to the diffusion-nearest point (both from :func:`_flows_and_noise`).

    ``flow[a, b]`` is read for ``a < b`` only (:func:`_flows_and_noise` symmetrises it). Only
    the pairs that can ever merge are sorted and swept (:func:`_merge_candidates`), by a
    compiled union-find; ties in the flow go in row-major pair order. On ball_and_cube (8,000 points, ``tol = 0``: 3,740
    walk regions) this took 71 s as a Python loop over all r(r-1)/2 pairs
    (docs/heatwalk.md).
    """
    r = len(potential)
    factor = 1.0 - float(delta)
    iu, ju, f = _merge_candidates(flow, potential, factor)
    order = np.argsort(-f, kind="stable")
    return _merge_kernel()(r, iu, ju, f, order,
                           np.ascontiguousarray(potential, dtype=np.float64), factor)


def check_walk_arguments(*, tol: float = TOL, max_iter: int = 100, merge: float = MERGE,
                         plateau: float = PLATEAU, **_: Any) -> None:
    """The walk's scalar arguments, checked: :func:`pcshape.segment` calls it before the
    operator and the eigensystem (a bad ``plateau`` was refused only after the solve)."""
    from .._args import count, is_real

    count(max_iter, "max_iter")
    for name, value in (("tol", tol), ("merge", merge), ("plateau", plateau)):
        if not is_real(value):
            raise ValueError(f"{name} must be a number, got {value!r}")
    if not 0.0 <= tol < 1.0:
        raise ValueError(f"tol must be in [0, 1), got {tol}")
    if not merge >= 0:
        raise ValueError(f"merge must be >= 0 (HKS noise levels), got {merge}")
    if not 0.0 <= plateau < 1.0:
        raise ValueError(f"plateau must be in [0, 1) (a relative drop), got {plateau}")


def check_walk_size(n_walk: int, k: int, max_points: int = MAX_POINTS, *,
                    advice: str | None = None) -> None:
    """Refuse a walk on more than ``max_points`` points, before anything is computed.

    :func:`pcshape.segment` and the command line call it before the operator and the
    eigensystem (a 100,000-point eigensystem took 31 s at k = 10 before the walk refused);
    ``advice`` is the way out in the caller's own terms (``--decimate 10000`` on the
    command line, a smaller ``--subsample`` there when one is given); None: a ``decimate=``
    that ``max_points`` allows, ``min(10000, max_points)``."""
    from .._args import count
    from ..errors import InputError

    if n_walk > count(max_points, "max_points"):
        if advice is None:
            # a fixed decimate=10000 under max_points=1000 was refused in turn when followed
            advice = (f"run it on farthest-point samples, e.g. decimate="
                      f"{min(10_000, int(max_points))} (or raise max_points)")
        raise InputError(f"heat walk on {n_walk} points would take O(n²·k) = "
                         f"{n_walk**2 * k:.1e} operations; {advice}")


def heat_walk(eig: Any, t: float | None, *, max_iter: int = 100, dissipator: bool = True,
              tol: float = TOL, block_size: int | None = None, decimate: int | None = None,
              op: Any = None, max_points: int = MAX_POINTS,
              merge: float = MERGE, plateau: float = PLATEAU, k: int = 100,
              progress: Callable[[int, int | None], None] | None = None) -> Segmentation:
    """Heat Walk segmentation of a point cloud from its Laplacian eigensystem.

    Parameters
    ----------
    eig : Eigensystem or None
        Eigenpairs of the cloud's Laplacian (``k`` of them: the heat kernel is truncated to
        ``k_t(x, y) = Σ_{i<k} e^{-λ_i t} φ_i(x) φ_i(y)``, the paper's Equation (HK)). None:
        solve ``k`` eigenpairs of an operator of ``op``'s kind (``op.method``) on the walked
        points -- the ``decimate`` samples, or all of ``op``'s points.
    t : float or None
        Diffusion time; None: :func:`pcshape.segmentation.pipeline.default_t` of the
        eigensystem used.
    max_iter : int
        Most exemplar votes (steps 4-6); ``params["converged"]`` says whether the exemplar
        set reached a fixed point before that.
    dissipator : bool
        Split off the dissipator region (steps 7-8). It gets the last label. Regions whose
        mean heat distribution is within the sampling level ``params["uniform_level"]`` of
        uniform heat are not tested: with one accumulator no dissipator forms (a
        :class:`~pcshape.errors.PcshapeWarning` says that one region formed; docs/heatwalk.md).
    tol : float
        Slack on a point's vote for itself: its own capacity ``k_t(x, x)`` counts as
        ``(1 - tol) k_t(x, x)``. With ``tol = 0`` (the paper's rule read literally) a point
        stays its own exemplar whenever no other kernel value in its row exceeds its
        diagonal, which on a sampled surface is decided by the percent-level noise of the
        discrete HKS and leaves hundreds of tiny regions; the default was measured on the
        fused spheres (``docs/heatwalk.md``).
    block_size : int, optional
        Kernel rows per block; default: as many as fit in 32 MB. The result does not depend
        on it (up to round-off in ties).
    decimate : int, optional
        Run on this many farthest-point samples and carry the labels back to every point
        through the neighbour graph of ``op`` (needed then). With ``eig`` of the full cloud,
        the walk uses its eigenvectors restricted to the samples (the full kernel among
        them); with ``eig=None`` it builds the operator and ``k`` eigenpairs on the samples
        only, which is what makes 100,000 points practical (docs/heatwalk.md).
    op : LaplaceOperator, optional
        The operator the eigensystem came from (its points and neighbours); needed for
        ``decimate``, and for coinciding points to be walked as one point (without it each
        copy is a point of its own).
    max_points : int
        Walks on more points than this are refused up front with an
        :class:`~pcshape.errors.InputError` that suggests ``decimate=``: the time grows as
        n²·k. Memory does not: O(n·k + block) for the kernel, plus 8·r² bytes for the
        merge's flow table of r walk regions (checked against the memory budget, a
        :class:`~pcshape.errors.MemoryBudgetError` up front when over it).
    merge, plateau : float
        After the walk, merge accumulator regions joined by a heat plateau: when the largest
        kernel value between two regions is below the higher exemplar's potential by less
        than ``max(plateau, merge·σ) + d`` (relative), σ the HKS noise level and d the
        kernel's own decay between neighbours, both estimated from the data in the same pass
        (``params["noise"]``, ``params["decay"]``). ``merge=0`` switches the merge off (the
        walk's own steps, with ``tol``). See docs/heatwalk.md.
    k : int
        Eigenpairs to solve when ``eig`` is None.
    progress : callable, optional
        Called as ``progress(done, total)`` after each block of kernel rows, in every pass
        over them (each vote round, the merge's flow pass, the dissipator): ``pcshape segment
        --method heatwalk`` shows it on a terminal. Not called while a decimated walk solves
        its samples' eigensystem.

    Returns
    -------
    Segmentation
        ``labels`` in 0..n_segments-1 (accumulator regions first, in decreasing order of their
        exemplar's HKS, then the dissipator). They follow the heat and the positions, not the
        order of the rows: permuting the cloud's rows (and the eigenvectors') permutes
        ``labels`` and ``peak`` alike (:func:`_walk_order`);
        ``peak`` the exemplar of each accumulator region (for the dissipator, its point whose
        HKS is closest to the region's mean HKS); ``peak_value`` the heat potential s¹ = HKS
        at the exemplar (for the dissipator: the mean HKS of its points);
        ``params`` holds ``t``, ``iterations``, ``converged``, ``dissipator`` (its label or
        None), ``n_accumulators``, ``decimate``, ``noise``, ``decay``, ``n_walk_regions``
        (accumulators before the merge), ``uniform_level`` (the dissipator test's sampling
        level ε, None without the test), ``duplicates`` (extra copies of coinciding points,
        only when there are some), ``seconds``. Warns (:class:`~pcshape.errors.PcshapeWarning`)
        when the walk ends with one accumulator: t is then too large for the shape's features.
    """
    from .._args import count, positive

    start = time.perf_counter()
    if eig is not None:
        values, vectors = _check_eig(eig)
        n = vectors.shape[0]
    if t is not None:
        t = positive(t, "t")
    check_walk_arguments(tol=tol, max_iter=max_iter, merge=merge, plateau=plateau)
    if block_size is not None:
        block_size = count(block_size, "block_size")
    k = count(k, "k")
    max_points = count(max_points, "max_points")
    if progress is not None and not callable(progress):
        raise TypeError(f"progress must be a callable progress(done, total), got {progress!r}")
    if not isinstance(dissipator, (bool, np.bool_)):
        # a truthy string ("no") ran the dissipator step
        raise ValueError(f"dissipator must be True or False, got {dissipator!r}")
    samples = None
    stages: dict[str, float] = {}
    if op is not None:
        from .._args import expect

        expect(op, "operator", "heat_walk", "op")  # an Eigensystem here died on .points
    if eig is not None and op is not None and len(op.points) != n:
        raise ValueError(f"op has {len(op.points)} points but the eigensystem {n}: "
                         "they must describe the same cloud")
    if eig is not None and op is not None:
        from .._args import check_same_operator

        check_same_operator(eig, op)
    if decimate is not None:
        if op is None:
            raise ValueError("decimate= needs op= (the operator, for its points and neighbour "
                             "graph)")
        # the samples get an operator of their own, which needs 4 points (2.7 ran as 2)
        m = count(decimate, "decimate", minimum=4)
        if m < len(op.points):
            samples = farthest_point_sample(op.points, m)
            stages["sample"] = time.perf_counter() - start
    elif eig is None and op is None:
        raise ValueError("heat_walk needs eig=, or op= to solve an eigensystem itself")
    twins = None
    if op is not None:
        from ..graph import distinct_points

        # coinciding points are one point, as for persistence and curvature: the walk runs
        # on the distinct points (or on samples, which never repeat a position)
        twins = distinct_points(op)
    if samples is not None:
        n_walk = len(samples)
    elif twins is not None:
        n_walk = len(twins.first)
    else:
        n_walk = len(op.points) if eig is None else n
    check_walk_size(n_walk, k if eig is None else len(values), max_points)
    if eig is None:
        # solve on the samples: an operator of the same kind on m points and its eigenpairs,
        # instead of the full cloud's eigensystem (the 100,000-point solve alone took 700 s)
        from ..operator import laplacian
        from ..spectrum import eigensystem

        pts = np.asarray(op.points, dtype=np.float64)
        if samples is not None:
            sub = pts[samples]
        else:
            sub = pts if twins is None else pts[twins.first]
        from ..operator import non_default_settings

        # the same kind of operator with the same settings (a local bandwidth, a kernel
        # width: the sample operator was the method's defaults before), less a given ε: that
        # is the full cloud's spacing, and the samples are sparser
        record = getattr(op, "params", None)
        settings = non_default_settings(record)
        settings.pop("epsilon", None)
        if settings.get("bandwidth") == "auto":
            # what auto chose on the whole cloud: the even samples would choose again, and
            # differently (car6.pcd: local on the cloud, global on its samples), while the
            # segmentation records the cloud's choice
            settings["bandwidth"] = record.get("bandwidth_used", "global")
        mark = time.perf_counter()
        sub_eig = eigensystem(laplacian(sub, method=getattr(op, "method", "spcl"), **settings),
                              min(k, len(sub) - 1))
        values, vec = _check_eig(sub_eig)
        stages["eigensystem"] = time.perf_counter() - mark
        n = len(pts)
    elif twins is not None:
        # the heat between distinct points: each eigenvector's mass-weighted mean over a
        # point's copies (_copy_means), which drops the modes whose copies cancel
        means = _copy_means(vectors, np.asarray(op.mass, dtype=np.float64), twins.group,
                            len(twins.first))
        vec = means if samples is None else np.ascontiguousarray(means[twins.group[samples]])
    else:
        vec = vectors if samples is None else np.ascontiguousarray(vectors[samples])
    if t is None:
        from .pipeline import default_t

        # the eigensystem itself, not its values alone: default_t skips the zero modes by
        # its params["zero_tol"] (dropped, the default t was 0.051 where default_t gave 0.017)
        t = positive(default_t(eig if eig is not None else sub_eig), "the default t")

    coef = np.exp(-values * float(t))
    scaled = vec * coef                      # rows A_x with k_t(x, y) = A_x · φ(y)
    s1 = np.einsum("ij,ij->i", scaled, vec)  # step 3: s¹(x) = k_t(x, x), the HKS
    # walk in the order of decreasing heat (then position), so that no tie or cycle is
    # decided by the order of the input rows; labels and peaks are mapped back below
    walk_points = None
    if op is not None:
        walk_points = np.asarray(op.points, dtype=np.float64)
        if samples is not None:
            walk_points = walk_points[samples]
        elif twins is not None:
            walk_points = walk_points[twins.first]
    walk_order = _walk_order(s1, walk_points)
    scaled = np.ascontiguousarray(scaled[walk_order])
    vec = np.ascontiguousarray(vec[walk_order])
    s1 = s1[walk_order]

    mark = time.perf_counter()
    root, iterations, converged = _accumulate(scaled, vec, s1, max_iter, block_size, tol,
                                              progress)
    exemplars, labels = np.unique(root, return_inverse=True)
    labels = labels.astype(np.int64)
    noise = decay = None
    n_before = len(exemplars)
    stages["walk"] = time.perf_counter() - mark
    mark = time.perf_counter()
    if merge > 0 and len(exemplars) > 1:
        flow, noise, decay = _flows_and_noise(scaled, vec, s1, labels, len(exemplars),
                                              block_size, progress)
        group = _merge_plateaus(flow, s1[exemplars], max(plateau, merge * noise) + decay)
        # each group is represented by its highest exemplar (the merge keeps that root)
        kept, group_label = np.unique(group, return_inverse=True)
        exemplars = exemplars[kept]
        labels = group_label[labels].astype(np.int64)
    n_acc = len(exemplars)
    peak = exemplars.astype(np.int64)
    peak_value = s1[exemplars]
    if n_acc == 1 and len(s1) > 1:
        _warn_one_region(eig if eig is not None else sub_eig, float(t), dissipator)

    stages["merge"] = time.perf_counter() - mark
    mark = time.perf_counter()
    diss_label = None
    uniform_level = None
    if dissipator and n_acc >= 1:
        is_diss, skipped, uniform_level = _dissipators(scaled, vec, labels, n_acc, block_size,
                                                       progress)
        if skipped.any() and n_acc > 1:
            import warnings

            from ..errors import PcshapeWarning

            held = int(np.isin(labels, np.nonzero(skipped)[0]).sum())
            warnings.warn(f"heat walk: {int(skipped.sum())} of {n_acc} accumulator regions "
                          f"({held} of {len(labels)} points) have a mean heat distribution "
                          f"within the sampling level {uniform_level:.2g} of uniform heat at "
                          f"t = {float(t):.3g}, so they give no dissipator (t is too large "
                          "for them)", PcshapeWarning, stacklevel=user_stacklevel())
        is_diss[exemplars] = False  # an exemplar represents its region by definition
        if is_diss.any():
            # drop regions the dissipator emptied; renumber the rest in exemplar order
            # (the walk's order: decreasing HKS)
            labels = np.where(is_diss, -1, labels)
            kept = np.unique(labels[labels >= 0])
            remap = np.full(n_acc, -1, dtype=np.int64)
            remap[kept] = np.arange(len(kept))
            labels = np.where(labels >= 0, remap[np.maximum(labels, 0)], len(kept))
            peak, peak_value = peak[kept], peak_value[kept]
            n_acc = len(kept)
            diss_label = n_acc
            d_members = np.nonzero(is_diss)[0]
            mean_hks = float(s1[d_members].mean())
            d_peak = d_members[int(np.argmin(np.abs(s1[d_members] - mean_hks)))]
            peak = np.append(peak, d_peak)
            peak_value = np.append(peak_value, mean_hks)

    stages["dissipator"] = time.perf_counter() - mark
    # back from the walk's order to the input's
    in_walk_order = np.empty(len(walk_order), dtype=np.int64)
    in_walk_order[walk_order] = np.arange(len(walk_order))
    labels = labels[in_walk_order]
    peak = walk_order[np.asarray(peak, dtype=np.int64)]
    if samples is not None:
        peak = samples[peak]
        mark = time.perf_counter()
        if twins is None:
            labels = propagate_labels(op, samples, labels)
        else:
            # on the distinct points: a copy of a sample is not in the sample's neighbour
            # list, and must take its label, not the next sample's
            labels = propagate_labels(twins.op, twins.group[samples], labels)[twins.group]
        stages["propagate"] = time.perf_counter() - mark
    elif twins is not None:
        peak = twins.first[peak]       # a copy's first member, as persistence's holder
        labels = labels[twins.group]

    n_segments = n_acc + (1 if diss_label is not None else 0)
    params = {"t": float(t), "tol": float(tol), "k": int(len(values)), "iterations": int(iterations),
              "converged": bool(converged), "dissipator": diss_label,
              "n_accumulators": int(n_acc), "decimate": None if samples is None else int(n_walk),
              "block_size": block_size, "merge": float(merge),
              "plateau": float(plateau), "stage_seconds": stages,
              "noise": noise, "decay": decay, "n_walk_regions": int(n_before),
              "uniform_level": uniform_level, "seconds": time.perf_counter() - start}
    if twins is not None:
        params["duplicates"] = int(len(twins.group) - len(twins.first))
    return Segmentation(labels=labels, n_segments=int(n_segments), peak=np.asarray(peak, np.int64),
                        peak_value=np.asarray(peak_value, np.float64), diagram=None,
                        method="heatwalk", params=params)


__all__ = ["heat_walk", "farthest_point_sample", "propagate_labels"]
