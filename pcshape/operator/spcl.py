"""The Symmetric Point Cloud Laplacian (SPCL) of the paper.

Paper, section "Symmetrizing the Point Cloud Data Laplacian", equations (Weq) and
(W-hat)::

    W_ij = -S · A_i A_j / 9 · exp(-|p_i - p_j|² / 4t)      (j ≠ i),   W_ii = -Σ_j W_ij
    Ŵ = (W + Wᵀ) / 2,        Ŵ φ = λ · diag(A / 3) · φ

with S = 1 / (4π t²) (the paper writes t = ε², S = 4 / (π (2ε)⁴)) and A_i the total area
of the triangles at p_i in the 2D Delaunay triangulation of its neighbourhood projected
onto the neighbourhood's PCA tangent plane. See ``docs/operator.md`` for the conventions,
the measured defaults and the cause of (and cure for) spurious localised modes.
"""
from __future__ import annotations

import math
import warnings
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .._args import user_stacklevel
from ..errors import InputError, PcshapeWarning
from . import LaplaceOperator
from .local import (FRAME_NEIGHBORS, _chunks, coarse_spacings, core_extent, duplicate_groups,
                    kernel_matrix, knn, knn_of, local_geometry, nearest_distances,
                    radius_kernel_matrix, reach_factor, requery_blocks)

# Defaults (chosen by measurement: docs/operator.md, benchmarks/operator_accuracy.py)
N_NEIGHBORS = 12
KERNEL_WIDTH = 1.0
CUTOFF = 4.5
MAX_SLOPE = 0.6
SLOPE_KEEP = 2.5
# no point's kernel rate Σ_j W_ij / m_i below this share of the median: a straight
# boundary's (a half disc) — see floor_rates
MIN_RATE = 0.5
# the local Delaunay stars are widened 12, 24, 48 neighbours until certified, no further: the
# stars still open there lie at tips and folds (docs/operator.md, "How far a star may reach")
STAR_NEIGHBORS = 48
#: "local" bandwidth: each point's ε_i² is the mean of A/3 over it and its nearest
#: BANDWIDTH_NEIGHBORS - 1 (the global ε's reading, made local), kept within a factor
#: BANDWIDTH_RANGE of ε either way (the cell grid's side follows the widest kernel)
BANDWIDTH_NEIGHBORS = 32
BANDWIDTH_RANGE = 4.0
#: "auto" bandwidth: local when the 99th / 1st percentile of ρ exceeds this (a density
#: more than 4 : 1 apart). Even random samplings give 1.41-1.54 (a 32-point mean's noise:
#: spheres of 500-10,000 points, the armadillo's, cow's, bunny's and fandisk's area samples,
#: noisy copies, the built-in shapes); the 4 : 1 sphere 2.76, a sphere beside a sparse shell
#: holding 3.2 % of the points 7.07 (the 95th / 5th percentile missed it: 1.34, and the
#: global kernel broke the shell into 82 components)
AUTO_SPREAD = 2.0
# √t ≥ COARSE_REACH × the coarse spacing (see _coarse_spacing, docs/operator.md): the
# Gaussian's second-moment sum over lines of spacing b then errs by ≈ 2e^{-u}(2u-1) with
# u = 4π²t/b² = 8, i.e. 1% (at today's √t = 0.3 b it is 35%).
COARSE_REACH = math.sqrt(8.0) / (2.0 * math.pi)
#: most neighbours :func:`_coarse_spacing` queries to find the next scan line: as far as a
#: collinear PCA frame may widen (lines up to about 190 : 1 denser along than across)
COARSE_NEIGHBORS = FRAME_NEIGHBORS


#: the coordinate range the operators compute in: areas go as the spacing², the kernel's
#: constant S(ε) as ε⁻⁴, so beyond 1e±75 they overflow (a sphere at 1e100 had no finite mass,
#: a stray point at 1e160 raised a SystemError from the compiled kernel)
MAX_COORDINATE = 1e75
MIN_EXTENT = 1e-75


def _as_points(cloud: Any) -> tuple[np.ndarray, str | None]:
    from ..cloud import PointCloud, check_points

    if isinstance(cloud, PointCloud):
        pts, source = check_points(cloud.points, path=cloud.source)[0], cloud.source
    else:
        pts, source = check_points(cloud)[0], None
    from .local import bulk_box

    reach = float(np.abs(pts).max())
    lo, hi = bulk_box(pts)  # a stray point far off shrinks the bulk's spacing, not this
    extent = float((hi - lo).max())
    whole = float(np.ptp(pts, axis=0).max())
    why = "beyond 1e±75 the operator's areas and kernel constants overflow"
    if reach > MAX_COORDINATE:
        raise InputError(f"coordinates reach {reach:.1e}: {why}; scale the cloud "
                         "(PointCloud.normalized())", source)
    if 0 < extent < MIN_EXTENT:
        # normalising does not help when far stray points are what shrinks the bulk
        how = ("drop the far stray points" if whole > 1e6 * extent
               else "scale the cloud (PointCloud.normalized())")
        raise InputError(f"the bulk of the points spans only {extent:.1e} of a {whole:.1e} box: "
                         f"{why}; {how}", source)
    return pts, source


def truncation_factor(cutoff_over_sqrt_t: float) -> float:
    """Share of the Gaussian's second moment inside the cut-off radius R.

    In 2D, ∫_{r<R} r² e^{-r²/4t} dA / ∫ r² e^{-r²/4t} dA = 1 - e^{-u}(1 + u) with
    u = R²/4t. The first-order (odd) terms of the Taylor expansion cancel for any radial
    cut-off, so the truncated estimator converges to this factor times Δ; dividing by it
    removes the bias of the cut-off without fitting anything.
    """
    try:
        u = cutoff_over_sqrt_t ** 2 / 4.0
    except OverflowError:  # a cut-off beyond 1e154 √t keeps all of it (e^{-u}(1+u) < 1e-300)
        return 1.0
    return 1.0 - math.exp(-u) * (1.0 + u)


def kernel_pairs(points: np.ndarray, radius: float, *, expected: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs (i, j), i ≠ j, with |p_i - p_j| < radius, both orders, and their distances.

    Uses a k-nearest query bounded by ``radius`` (fixed-size arrays, all cores); rows that
    fill the bound are re-queried with a larger k, so no pair within ``radius`` is lost.
    """
    n = len(points)
    tree = cKDTree(points)
    k = int(min(n, max(16, 2.0 * (expected or 32) + 8)))
    rows_all, cols_all, d_all = [], [], []
    todo = np.arange(n)
    while len(todo):
        dist, idx = tree.query(points[todo], k=k, distance_upper_bound=radius, workers=-1)
        if dist.ndim == 1:
            dist, idx = dist[:, None], idx[:, None]
        full = np.isfinite(dist[:, -1]) & (k < n)
        done = ~full
        d, j = dist[done], idx[done]
        r = np.broadcast_to(todo[done][:, None], d.shape)
        ok = np.isfinite(d) & (j != r)
        rows_all.append(r[ok]); cols_all.append(j[ok]); d_all.append(d[ok])
        todo = todo[full]
        k = min(n, 2 * k)
    return (np.concatenate(rows_all).astype(np.int64), np.concatenate(cols_all).astype(np.int64),
            np.concatenate(d_all))


def _query_size(n_neighbors: int, kernel_width: float, cutoff: float, epsilon: float | None) -> int:
    """Neighbours to query for the local geometry: twice the neighbourhood covers almost
    every star (random samplings have far Delaunay neighbours); stars that these do not
    certify are redone with up to ``star_neighbors`` (see :func:`local_geometry`)."""
    return int(max(24, 2 * n_neighbors))


def floor_rates(stiffness: Any, mass: np.ndarray, min_rate: float = MIN_RATE,
                group: np.ndarray | None = None, rho: np.ndarray | None = None):
    """Raise the points whose kernel rate falls below ``min_rate`` × the median rate.

    A point's rate Σ_j W_ij / m_i = S Σ_j m_j e^{-d_ij²/4t} is the kernel's quadrature of the
    surface around it: on a resolved surface it is the same everywhere (times the truncation
    share), half of that on a straight boundary, and less only where the surface within the
    kernel's reach is missing: at the end of a part thinner than the kernel, such as a claw
    tip. Such a point holds heat for too long and, at small t, its HKS spikes far above its
    neighbours' and jumps with the noise (docs/operator.md, "Under-resolved tips"). Its
    weights are scaled up until its rate reaches the floor. Each weight W_ij is multiplied by
    f_i f_j, with f_i = floor / rate_i for a raised point and 1 otherwise, which keeps Ŵ
    exactly symmetric and lifts every raised point to at least the floor (exactly, when
    none of its neighbours is raised); the diagonal is set again so that rows sum to zero.

    ``stiffness`` is Ŵ as assembled (CSR, each diagonal the minus sum of its row, so that the
    diagonal over the mass is the rate). ``group``: each point's duplicate group (None: all
    distinct). Copies of one point share its area, so the weight between two copies is the
    kernel's value at distance 0, which the single point does not have: the rates leave those
    weights out and the median counts each distinct point once, so a doubled cloud is raised
    exactly where the cloud is (its spectrum is the cloud's; counting the copies' weights,
    their rates came out 0-59 % high and other points were raised, moving the eigenvalues of
    a doubled mechanical part by 1e-3). ``rho``: the per-point bandwidth factors of a local
    bandwidth, under which a resolved point's rate is 1/(t ρ_i²) rather than 1/t; the rates
    are compared as ρ_i² × rate. Returns ``(stiffness, degree, raised)``; the matrix is
    returned unchanged when no point is below the floor.
    """
    deg = stiffness.diagonal()
    n = len(deg)
    rows = np.repeat(np.arange(n), np.diff(stiffness.indptr))
    cols = stiffness.indices
    kernel_deg = deg
    if group is not None:
        twins = (group[rows] == group[cols]) & (rows != cols)
        # off-diagonal weights are negative: adding them takes the copies' share out
        kernel_deg = deg + np.bincount(rows[twins], weights=stiffness.data[twins], minlength=n)
    rate = np.divide(kernel_deg, mass, out=np.zeros(n), where=mass > 0)
    if rho is not None:
        rate *= rho * rho
    connected = rate > 0
    if min_rate <= 0.0 or not connected.any():
        return stiffness, deg, 0
    if group is None:
        floor = min_rate * float(np.median(rate[connected]))
    else:
        _, one_each = np.unique(group[connected], return_index=True)
        floor = min_rate * float(np.median(rate[connected][one_each]))
    low = connected & (rate < floor)
    raised = int(low.sum())
    if not raised:
        return stiffness, deg, 0
    f = np.ones(n)
    f[low] = floor / rate[low]
    touched = low[rows] | low[cols]
    data = stiffness.data.copy()
    off = touched & (rows != cols)
    data[off] *= f[rows[off]] * f[cols[off]]
    on = rows == cols
    data[on] = 0.0
    new_deg = -np.bincount(rows, weights=data, minlength=n)
    stored = np.count_nonzero(on) == n  # the assembly stores every diagonal
    if stored:
        data[on] = new_deg[rows[on]]
    out = sp.csr_matrix((data, cols.copy(), stiffness.indptr.copy()), shape=stiffness.shape)
    out.has_sorted_indices = stiffness.has_sorted_indices
    if not stored:
        out = (out + sp.diags(new_deg)).tocsr()
    return out, new_deg, raised


def _kernel(pts: np.ndarray, mass: np.ndarray, table: tuple[np.ndarray, np.ndarray] | None,
            *, scale: float, t: float, radius: float, normals: np.ndarray | None = None,
            max_slope: float = 1.0, keep_radius: float = 0.0, rho: np.ndarray | None = None,
            nearest: np.ndarray | None = None):
    """Ŵ over all pairs closer than ``radius`` (times √(ρ_iρ_j) with per-point bandwidth
    factors ``rho``): on a cell grid (with the slope cut), or, for a cloud too spread out to
    grid (far outliers), from KD-tree queries (without it)."""
    n = len(pts)
    out = radius_kernel_matrix(pts, mass, scale=scale, t=t, radius=radius, normals=normals,
                               max_slope=max_slope, keep_radius=keep_radius, rho=rho,
                               nearest=nearest)
    if out is not None:
        return out
    reach = radius * (1.0 if rho is None else reach_factor(pts, rho, radius, nearest))
    slack = reach * (1.0 + 1e-9)  # candidates; the exact cut is made on recomputed distances
    if table is None:
        rows, cols, _ = kernel_pairs(pts, slack)
        order = np.argsort(rows, kind="stable")
        cnt = np.bincount(rows, minlength=n)
        width = int(cnt.max()) if n else 0
        idx = np.zeros((n, max(width, 1)), dtype=np.int64)
        start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        pos = np.arange(len(rows)) - np.repeat(start, cnt)
        idx[rows[order], pos] = cols[order]
        return kernel_matrix(pts, mass, idx, cnt, scale=scale, t=t, radius=radius, rho=rho)
    idx, dist = table
    cnt = (dist < slack).sum(axis=1)
    full = np.nonzero((cnt == idx.shape[1]) & (idx.shape[1] < n - 1))[0]
    if len(full):  # denser than expected somewhere: fetch those rows' whole discs
        tree = cKDTree(pts)
        k = idx.shape[1]
        while len(full):
            k = min(n - 1, 2 * k)
            d2, i2 = tree.query(pts[full], k=k + 1, distance_upper_bound=slack, workers=-1)
            ok = np.isfinite(d2) & (i2 != full[:, None])
            c2 = ok.sum(axis=1)
            grow = np.zeros((n, max(k, idx.shape[1])), dtype=np.int64)
            grow[:, :idx.shape[1]] = idx
            idx = grow
            # each row's neighbours within the slack, left-aligned in distance order (k + 1
            # when the point itself was crowded out of its query by copies: k kept, and the
            # row is fetched again below)
            order = np.argsort(~ok, axis=1, kind="stable")[:, :k]
            found = np.take_along_axis(ok, order, axis=1)
            idx[full, :k] = np.where(found, np.take_along_axis(i2, order, axis=1), idx[full, :k])
            cnt[full] = np.minimum(c2, k)
            full = full[(c2 >= k) & (k < n - 1)]
    return kernel_matrix(pts, mass, idx, cnt, scale=scale, t=t, radius=radius, rho=rho)


def _coarse_spacing(pts: np.ndarray, tangents: np.ndarray, idx: np.ndarray, dist: np.ndarray,
                    n_neighbors: int) -> float:
    """Median over points of the spacing across the sampling's sparse direction.

    Per point: the minor axis of the second moment of its ``n_neighbors`` nearest in the
    tangent plane (on scan lines: across the lines), and the distance to the nearest of
    its ``idx`` neighbours within 45° of that axis. Isotropic samplings give ≈ ε to √2 ε;
    lines of spacing b give b. Where no neighbour of the table lies in that cone (lines
    more than about K/2 times denser along than across), the point's neighbours are
    queried again, 4× as many each time up to ``COARSE_NEIGHBORS``; past that the last
    distance of the first table stands in, a lower bound (on a wire, a 1-D cloud, the
    384th neighbour's had widened the kernel 4× and the operator's entries 16×).
    """
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    tangents = np.ascontiguousarray(tangents, dtype=np.float64)
    m = min(n_neighbors, idx.shape[1])
    out = coarse_spacings(pts, np.arange(len(pts), dtype=np.int64), tangents,
                          np.ascontiguousarray(idx, dtype=np.int64),
                          np.ascontiguousarray(dist, dtype=np.float64), m, _chunks())
    # the table reached only along the line for these: at 30 : 1 a 24-neighbour table spans
    # 12 spacings, so the median was the lower bound 0.020 where the lines lie 0.050 apart,
    # the kernel's floor too low to join them, and ten lines made ten components
    open_rows = np.flatnonzero(np.isnan(out))
    width = idx.shape[1]
    tree = None
    while len(open_rows) and width < min(COARSE_NEIGHBORS, len(pts) - 1):
        width = min(4 * width, COARSE_NEIGHBORS, len(pts) - 1)
        tree = cKDTree(pts) if tree is None else tree
        for rows in requery_blocks(open_rows, width):
            i2, d2 = knn_of(pts, rows, width, tree=tree)
            out[rows] = coarse_spacings(pts, rows.astype(np.int64), tangents[rows], i2, d2, m,
                                        _chunks())
        open_rows = open_rows[np.isnan(out[open_rows])]
    out[open_rows] = dist[open_rows, -1]
    return float(np.median(out))


class _Geometry(NamedTuple):
    areas: np.ndarray
    mass: np.ndarray
    normals: np.ndarray
    neighbors: np.ndarray
    tangents: np.ndarray
    epsilon: float
    n_duplicates: int
    table: tuple[np.ndarray, np.ndarray] | None  # (idx, dist) of the distinct points, if no duplicates
    group: np.ndarray | None = None  # each point's duplicate group (its distinct point), if any


def _check_kernel_arguments(n_neighbors: int, kernel_width: float, cutoff: float,
                            epsilon: float | None = None) -> tuple[int, float, float, float | None]:
    """The argument checks the SPCL and the PCDL share (all before any work); returns them
    as an int and floats. Each is named in its own error ("'<' not supported between 'float'
    and 'str'" and OverflowError (34, 'Numerical result out of range') before)."""
    from .._args import count, positive

    n_neighbors = count(n_neighbors, "n_neighbors", 3)
    kernel_width = positive(kernel_width, "kernel_width")
    cutoff = positive(cutoff, "cutoff")
    if epsilon is not None:
        epsilon = positive(epsilon, "epsilon")
        _check_kernel_range(kernel_width, cutoff, epsilon, True)
    return n_neighbors, kernel_width, cutoff, epsilon


def _check_kernel_range(kernel_width: float, cutoff: float, epsilon: float,
                        epsilon_given: bool) -> None:
    """ValueError unless the kernel's time t = (kernel_width·ε)², its constant 1/(4π t²) and
    its reach cutoff·√t (and that squared) are finite and > 0 in floating point: beyond, the
    weights overflowed to inf/NaN or vanished (kernel_width=1e300 raised a bare
    OverflowError)."""
    try:
        t = (kernel_width * epsilon) ** 2
        scale = 1.0 / (4.0 * math.pi * t * t)
        reach = cutoff * math.sqrt(t)
        ok = 0.0 < t < math.inf and 0.0 < scale < math.inf and 0.0 < reach * reach < math.inf
    except (OverflowError, ZeroDivisionError):
        ok = False
    if not ok:
        what = "kernel_width × epsilon" if epsilon_given else "kernel_width × the cloud's ε"
        raise ValueError(f"{what} = {kernel_width:g} × {epsilon:g} with cutoff {cutoff:g} puts the "
                         "kernel (t = (kernel_width·ε)², 1/(4π t²), its reach cutoff·√t) out of "
                         "floating-point range; use values of the cloud's own scale (defaults: "
                         f"kernel_width {KERNEL_WIDTH}, cutoff {CUTOFF}, ε measured)")


def _trim_mean(a: np.ndarray, cut: float) -> float:
    """scipy.stats.trim_mean, same algorithm and bits, without importing scipy.stats (0.65 s
    of CPU at every cold start of the command line)."""
    lo = int(cut * len(a))
    hi = len(a) - lo
    return float(np.mean(np.partition(a, (lo, hi - 1))[lo:hi]))


#: a local area above this many times the median is a gap, not the sampling: the "star" of a
#: far stray spans the distance to the cloud (10-20 diameters away: 1e5-1e7 x the median).
#: The largest ratio on real data is 94 (the 95 PSB vertex clouds; the 8 scans, 3.5-68; the
#: classic meshes' and built-in shapes' samples under 20)
GAP_AREA = 1e3
#: ... as long as such areas are strays, a few: when they hold this share of the points or
#: more they are a sparse part of the sampling (a sphere of radius 40 beside the unit one,
#: 29 % of the points: left out, its 600 points became 550 components) and stay in
GAP_SHARE = 0.1
#: share trimmed at each end of the areas' mean
AREA_TRIM = 0.02


def sampling_area(area: np.ndarray) -> float:
    """The mean local area per point that ε is read from (ε² for the masses A_i/3): the
    2 %-trimmed mean, after leaving out the areas over :data:`GAP_AREA` × the median while
    they hold under :data:`GAP_SHARE` of the points (strays; more is a sparse part).

    The trimmed mean alone holds only while the far strays are under 2 % of the points: 90
    strays 10-20 diameters from a 3,000-point fused_spheres (3 %) made ε 36 x the cloud's,
    λ_1 12 x too small and 2 segments of 4. Without such areas it is the trimmed mean, to
    the bit."""
    a = np.asarray(area, dtype=np.float64)
    gap = a > GAP_AREA * float(np.median(a))
    n_gap = int(np.count_nonzero(gap))
    if n_gap == 0 or n_gap >= GAP_SHARE * len(a):
        return _trim_mean(a, AREA_TRIM)
    return _trim_mean(a[~gap], AREA_TRIM)


def local_bandwidth(points: np.ndarray, mass: np.ndarray, group: np.ndarray | None = None, *,
                    k: int = BANDWIDTH_NEIGHBORS, limit: float = BANDWIDTH_RANGE) -> np.ndarray:
    """Per-point bandwidth factors ρ_i = ε_i / ε for the SPCL's ``bandwidth="local"``, ε the
    cloud's measured one (a given ``epsilon=`` scales every kernel alike; ρ stays relative).

    ε_i² is the mean mass A/3 over point i and its ``k`` - 1 nearest (distinct) points: the
    reading of the global ε (√ of the trimmed mean of A/3), made local, so ρ ≈ 1 wherever
    the sampling is as dense as on average and follows the spacing where it is not. Mean
    rather than median: the mass of a random sampling is skewed, and a median shrinks every
    kernel (sphere: 2.8 % mean eigenvalue error against 2.0 %). ρ is kept within
    [1/``limit``, ``limit``]. Copies of a point (``group``) count once, with their summed mass.
    """
    if group is None:
        upts, umass = points, mass
    else:
        upts = points[_first_of_groups(group)]
        umass = np.bincount(group, weights=mass)
    n = len(upts)
    kk = int(min(k, n))
    # knn's order of ties (the tree's own follows the row order: a permuted 70 x 70 grid's
    # local kernel moved a stiffness entry by 1.1 %); self first, as the tree gives it
    nb, _ = knn(upts, kk - 1)
    local = umass[np.c_[np.arange(n), nb]].mean(axis=1)
    rho = np.sqrt(local / sampling_area(umass))
    rho = np.clip(rho, 1.0 / limit, limit)
    return rho if group is None else rho[group]


def _first_of_groups(group: np.ndarray) -> np.ndarray:
    """The first point of each duplicate group. Groups are numbered 0 … g − 1 in order of
    their first point (:func:`~pcshape.operator.local.duplicate_groups`), so a value computed
    on ``points[_first_of_groups(group)]`` comes back to every point as ``value[group]``."""
    return np.unique(group, return_index=True)[1]


def _distinct_nearest(pts: np.ndarray, geo: "_Geometry") -> np.ndarray:
    """Each point's distance to its nearest distinct neighbour: a copy's own copies do not
    count (a doubled car6.pcd had each point's nearest at 0, so the local kernel's slope cut
    spared no pair and a point fell off as its own component again)."""
    if geo.group is None:
        return geo.table[1][:, 0].copy() if geo.table is not None else nearest_distances(pts)
    return nearest_distances(pts[_first_of_groups(geo.group)])[geo.group]


def _geometry(pts: np.ndarray, n_neighbors: int, source: str | None, area: str = "3d",
              n_query: int = 96, star_neighbors: int = STAR_NEIGHBORS) -> _Geometry:
    """Local geometry shared by the SPCL and the PCDL, duplicate-safe.

    Duplicates (see :func:`~pcshape.operator.local.duplicate_groups`) share one local
    geometry and split its area, so doubling points changes neither Σ A nor the spectrum.
    A point whose neighbourhood has no area even after widening (a degenerate spot) gets
    1e-3 × the median area, with a warning, so the mass matrix stays positive definite.
    ε = √(trimmed mean of A/3 over distinct points): 2% trimmed at each end, and areas over
    GAP_AREA × the median left out first, so far outliers (whose local "triangles" span the
    whole cloud) cannot inflate it (:func:`sampling_area`).
    """
    k_table = max(n_neighbors, n_query)
    distinct = False
    if len(pts) >= 4:
        tree = cKDTree(pts)
        table = knn(pts, min(len(pts) - 1, k_table), tree=tree)
        # duplicates lie within 1e-8 x the diagonal of another point (duplicate_groups'
        # rel_tol): when no nearest neighbour is within twice that, there are none and
        # this table stands; else duplicate_groups decides, as it always did
        tol = 1e-8 * float(np.linalg.norm(core_extent(pts)))
        distinct = float(table[1][:, 0].min()) > 2.0 * tol
    if distinct:
        group = first = np.arange(len(pts))
        counts = np.ones(len(pts), dtype=np.int64)
        upts = pts
    else:
        group, first, counts = duplicate_groups(pts)
        upts = pts[first]
        if len(upts) == 1:
            raise InputError("all points are identical: they span no surface", source)
        if len(upts) < 4:
            raise InputError(f"{len(upts)} distinct point(s): at least 4 are needed for a surface",
                             source)
        tree = cKDTree(upts)
        table = knn(upts, min(len(upts) - 1, k_table), tree=tree)
    geo = local_geometry(upts, n_neighbors, source=source, table=table, tree=tree,
                         max_star_neighbors=star_neighbors)
    a = (geo.areas3d if area == "3d" else geo.areas).copy()
    positive = a > 0
    if not positive.any():
        raise InputError("the points span no surface: every local triangulation has zero area", source)
    bad = int((~positive).sum())
    if bad:
        a[~positive] = 1e-3 * float(np.median(a[positive]))
        warnings.warn(f"{bad} point(s) have degenerate neighbourhoods with no local area; "
                      f"they get 1e-3 x the median area", PcshapeWarning,
                      stacklevel=user_stacklevel())
    epsilon = math.sqrt(sampling_area(a / 3.0))
    if distinct:
        return _Geometry(areas=a, mass=a / 3.0, normals=geo.normals, neighbors=geo.neighbors,
                         tangents=geo.tangents, epsilon=epsilon, n_duplicates=0, table=table)
    areas = a[group] / counts[group]
    return _Geometry(areas=areas, mass=areas / 3.0, normals=geo.normals[group],
                     neighbors=first[geo.neighbors][group], tangents=geo.tangents[group],
                     epsilon=epsilon, n_duplicates=int(len(pts) - len(upts)),
                     table=table if len(upts) == len(pts) else None,
                     group=group if len(upts) < len(pts) else None)


def spcl(cloud: Any, *, n_neighbors: int = N_NEIGHBORS, kernel_width: float = KERNEL_WIDTH,
         cutoff: float = CUTOFF, epsilon: float | None = None,
         truncation_correction: bool = True, area: str = "3d",
         max_slope: float = MAX_SLOPE, slope_keep: float = SLOPE_KEEP,
         min_rate: float = MIN_RATE, bandwidth: str = "global",
         star_neighbors: int = STAR_NEIGHBORS) -> LaplaceOperator:
    """The Symmetric Point Cloud Laplacian (paper eqs. Weq and W-hat).

    Parameters
    ----------
    cloud : PointCloud or (n, 3) array
    n_neighbors : int
        k of the k-nearest neighbourhood used for the PCA tangent plane and the local
        Delaunay triangulation (areas A_i and normals).
    kernel_width : float
        √t in units of ε: the heat-kernel time is t = (kernel_width · ε)².
        The paper's literal reading is 1 (t = ε²).
        Unless ``epsilon`` is given, √t is at least 0.45 × the sampling's coarse spacing
        (:func:`_coarse_spacing`; scan lines), with a warning when that widens it.
    cutoff : float
        Radius of the kernel's support in units of √t (pairs farther apart get no weight).
        Sets the non-zeros per row (≈ π·cutoff²·kernel_width² on an even sampling).
    epsilon : float, optional
        ε, the sampling scale. Default: √(mean local area per point) = √(Σ(A_i/3)/n)
        (2%-trimmed, over distinct points, without the gap areas of far strays:
        :func:`sampling_area`), the spacing of an even sampling of the same
        density: unlike the mean nearest-neighbour distance it does not shrink by half
        when the sampling is random rather than even.
    truncation_correction : bool
        Divide by the share of the kernel's second moment kept inside the cut-off
        (:func:`truncation_factor`), a derived constant, so that a short cut-off does not
        scale the eigenvalues.
    area : {"3d", "plane"}
        How A_i measures the local Delaunay triangles at p_i: ``"3d"`` (default) takes
        the triangles between the points themselves; ``"plane"`` their projections onto
        the PCA plane, which foreshortens them wherever the surface curves or is thin at
        the sampling scale and causes spurious localised modes (docs/operator.md).

    max_slope : float
        A pair whose chord rises above either point's tangent plane by more than this
        (the sine of the angle) gets no weight, unless the points are closer than
        ``slope_keep·ε``: such chords leave the surface (across a thin part, around a tip
        smaller than the kernel) and short-circuit it. 1 disables the test.
    slope_keep : float
        Radius, in units of ε, within which pairs are never cut (no point loses its
        immediate neighbours, which would isolate it and create a localised mode).
    min_rate : float
        Floor on each point's kernel rate Σ_j W_ij / m_i, as a share of the median rate
        (:func:`floor_rates`): ½, a straight boundary's. Points below it lie at the ends of
        parts thinner than the kernel; their weights are scaled up to the floor. 0 disables.
    bandwidth : {"global", "local", "auto"}
        ``"global"`` (the paper's): one t for every pair. ``"local"``: the kernel follows
        the local spacing, t_ij = t·ρ_iρ_j with ρ_i = ε_i/ε from :func:`local_bandwidth`,
        each pair with the constant 1/(4π t_ij²) of its own t, which keeps the estimate
        free of the drift term a variable bandwidth otherwise adds; the cut-off and
        ``slope_keep`` radii scale alike. For unevenly sampled clouds (depth scans): on a
        sphere 4 : 1 denser on one half, mean eigenvalue error 8.6 % → 2.5 %; on real
        shapes sampled 16 : 1 the HKS stays close to the surface's (bunny 0.937 against
        0.749) but the low eigenvalues do not improve (docs/operator.md, "Uneven
        sampling"). ``"auto"``: local where the density varies, i.e. the 99th / 1st
        percentile of ρ (``params["density_spread"]``) exceeds ``AUTO_SPREAD`` (2; even
        random samplings give 1.4-1.55), else global. ``params["bandwidth_used"]`` says
        which.
    star_neighbors : int
        Most neighbours a local Delaunay star may take while it is widened until certified
        exact (no unseen point can enter a circumcircle). A star still uncertified there keeps
        the triangles found among them; a boundary point's star never certifies (it is open).
        The stars that need many neighbours are those of tips and folds, where the tangent
        plane does not stand for the surface over that reach (docs/operator.md). A star
        starts from ``n_neighbors``, so a smaller value acts as ``n_neighbors``.

    Returns
    -------
    LaplaceOperator
        ``stiffness`` = Ŵ (symmetric positive semi-definite, rows summing to zero),
        ``mass`` = A/3.
    """
    from .._args import count, flag, real

    pts, source = _as_points(cloud)
    n_neighbors, kernel_width, cutoff, epsilon = _check_kernel_arguments(
        n_neighbors, kernel_width, cutoff, epsilon)
    truncation_correction = flag(truncation_correction, "truncation_correction")
    max_slope = real(max_slope, "max_slope", 0.0, 1.0, lo_open=True)
    slope_keep = real(slope_keep, "slope_keep", 0.0)
    min_rate = real(min_rate, "min_rate", 0.0, 1.0)
    # a star starts from n_neighbors, so a smaller cap means n_neighbors (and is recorded
    # so); refusing it refused spcl(n_neighbors=64) with the default 48
    star_neighbors = max(count(star_neighbors, "star_neighbors", 3), n_neighbors)
    if not isinstance(area, str) or area not in ("3d", "plane"):
        raise ValueError(f"area must be '3d' or 'plane', got {area!r}")
    if not isinstance(bandwidth, str) or bandwidth not in ("global", "local", "auto"):
        raise ValueError(f"bandwidth must be 'global', 'local' or 'auto', got {bandwidth!r}")
    geo = _geometry(pts, n_neighbors, source, area,
                    n_query=_query_size(n_neighbors, kernel_width, cutoff, epsilon),
                    star_neighbors=star_neighbors)
    areas, mass = geo.areas, geo.mass
    epsilon_given = epsilon is not None
    if epsilon is None:
        epsilon = geo.epsilon
        _check_kernel_range(kernel_width, cutoff, epsilon, False)
    t = (kernel_width * epsilon) ** 2
    rho = spread = None
    if bandwidth != "global":
        rho = local_bandwidth(pts, mass, geo.group)
        lo, hi = np.percentile(rho, [1.0, 99.0])
        spread = float(hi / lo)
        if bandwidth == "auto" and spread <= AUTO_SPREAD:
            rho = None
    coarse = None
    widened = 0
    if not epsilon_given:
        if geo.table is not None:
            coarse = _coarse_spacing(pts, geo.tangents, *geo.table, n_neighbors)
        else:  # duplicates: measure on the distinct points (their table was not kept)
            first = _first_of_groups(geo.group)
            upts = pts[first]
            coarse = _coarse_spacing(upts, geo.tangents[first],
                                     *knn(upts, min(len(upts) - 1, 2 * n_neighbors)), n_neighbors)
        floor = COARSE_REACH * coarse
        if rho is not None:
            # a local kernel no narrower than the global one's floor: where ρ < 1 the pairs'
            # widths fell below it again (scan lines 1/40 apart, 4 : 1 along them: 40 % of
            # the points, mean eigenvalue error 10.2 % against the global kernel's 8.6 %)
            low = rho * math.sqrt(t) < floor
            widened = int(low.sum())
            if widened:
                rho = np.where(low, floor / math.sqrt(t), rho)
                warnings.warn(f"anisotropic sampling: the spacing across its sparse direction "
                              f"({coarse:.3g}) is too wide for the Gaussian quadrature at "
                              f"{widened} point(s) of the local kernel; widening their sqrt(t) "
                              f"to {floor:.3g}", PcshapeWarning, stacklevel=user_stacklevel())
        elif floor > math.sqrt(t):
            warnings.warn(f"anisotropic sampling: the spacing across its sparse direction "
                          f"({coarse:.3g}) is {coarse / epsilon:.2g} x epsilon, too wide for the "
                          f"Gaussian quadrature at sqrt(t) = {math.sqrt(t):.3g}; widening sqrt(t) "
                          f"to {floor:.3g} (kernel_width {floor / epsilon:.3g})",
                          PcshapeWarning, stacklevel=user_stacklevel())
            t = floor ** 2
    radius = cutoff * math.sqrt(t)
    scale = 1.0 / (4.0 * math.pi * t * t)
    if truncation_correction:
        scale /= truncation_factor(cutoff)
    L, deg = _kernel(pts, mass, geo.table, scale=scale, t=t, radius=radius, normals=geo.normals,
                     max_slope=max_slope,
                     # pairs beyond the reach get no weight anyway: the same operator, and
                     # slope_keep=1e300 no longer overflows when squared
                     keep_radius=min(slope_keep * epsilon, radius), rho=rho,
                     nearest=None if rho is None else _distinct_nearest(pts, geo))
    L, deg, raised = floor_rates(L, mass, min_rate, group=geo.group, rho=rho)
    isolated = int((deg == 0).sum())
    if isolated:
        reach = (f"({radius:.3g})" if rho is None else
                 f"({radius:.3g} x sqrt(rho_i rho_j), the local kernel's)")
        warnings.warn(f"{isolated} point(s) have no neighbour within the kernel's cut-off "
                      f"{reach}; each is its own connected component",
                      PcshapeWarning, stacklevel=user_stacklevel())
    params = {"method": "spcl", "n_neighbors": int(n_neighbors), "kernel_width": float(kernel_width),
              "cutoff": float(cutoff), "epsilon": float(epsilon),
              "epsilon_given": epsilon_given, "t": t,
              "truncation_correction": bool(truncation_correction), "area": area,
              "max_slope": float(max_slope), "slope_keep": float(slope_keep),
              "min_rate": float(min_rate), "rates_raised": raised, "bandwidth": bandwidth,
              "star_neighbors": star_neighbors,
              "bandwidth_used": "global" if rho is None else "local"}
    if spread is not None:
        params["density_spread"] = spread
    if rho is not None:
        params["bandwidth_range"] = [float(rho.min()), float(rho.max())]
        if widened:
            params["bandwidth_widened"] = widened
    if coarse is not None:
        params["coarse_spacing"] = coarse
    if geo.n_duplicates:
        params["duplicates_merged"] = geo.n_duplicates
    return LaplaceOperator(points=pts, stiffness=L, mass=mass, areas=areas, normals=geo.normals,
                           epsilon=float(epsilon), neighbors=geo.neighbors, method="spcl",
                           params=params)
