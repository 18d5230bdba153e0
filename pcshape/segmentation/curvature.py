"""Curvature-aware segmentation and sharp edges from the operator's normals.

The paper (Section "Curvature-Aware Segmentation") reformulates the seeded segmentation of
Lavoué, Dupont & Baskurt (2005, "A new CAD mesh segmentation method, based on curvature
tensor analysis") on the normals that the SPCL computes as a by-product (the least PCA axis
of each neighbourhood, Section "Normals at no additional computational cost"):

1. curvature of a point = the largest angle between its normal and its neighbours' normals;
2. sharp-edge points = where that angle jumps past ``edge_angle`` (:func:`sharp_edges`);
3. k-means on the curvature; neighbouring points of the same class form seed regions;
4. seeds grow over the neighbour graph without crossing sharp-edge points, which are then
   given to the nearest region;
5. a region adjacency graph (mean curvature of each region and of each shared boundary)
   is merged across the most similar adjacent pair until ``n_segments`` regions remain or
   no pair is closer than ``threshold``.

Angles are orientation-free (``arccos |n_i · n_j|``): PCA normals have no sign. How the
defaults were chosen, with the measurements: ``docs/curvature.md``.
"""
from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from .._numba import njit, prange

from .._args import expect, is_real, positive, user_stacklevel
from ..errors import PcshapeWarning
from ..graph import _kmeans_1d, _knn_length_graph, _nearest_seed_labels, distinct_points
from . import EDGE_ANGLE, EDGE_RADIUS, Segmentation  # noqa: F401  (edge defaults live there)

# Defaults (measured: docs/curvature.md; EDGE_ANGLE 30°, EDGE_RADIUS 2 × spacing)
BARRIER_RADIUS = 3.0   # × spacing: the wider band that region growing may not cross
N_CLASSES = 3          # k-means classes of curvature (flat, curved, crease)
THRESHOLD = 6.0        # degrees: stop merging when the most similar pair differs by more
THRESHOLD_RATIO = 0.6  # ... or by more than this × the smooth points' median curvature, if larger
MIN_SEED = 10          # points: smaller same-class patches do not seed a region
MIN_BOUNDARY = 1.0     # × k crossing graph edges: a shorter contact is a point, not a boundary
REFINE_RATIO = 8.0     # a shifted neighbourhood's normal replaces a point's own only when its
                       # surface variation is this many times lower (a crease, not curvature)
SEGMENT_REFINE_RATIO = 1.0  # the segmentation's steps take it wherever it is more planar:
                            # measured better there (fandisk Rand index 0.928 against 0.902 at 8)


def _points_neighbors(op: Any) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(op.points, dtype=np.float64)
    nbr = np.asarray(op.neighbors, dtype=np.int64)
    if nbr.ndim != 2 or len(nbr) != len(pts):
        raise ValueError("op.neighbors must be an (n, k) array of neighbour indices")
    return pts, nbr


#: a point whose nearest neighbour is this many median spacings away is off the sampled
#: surface (a stray), and takes no part in the spacing
STRAY_SPACINGS = 10.0


def _nearest_distances(pts: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    return np.linalg.norm(pts[nbr[:, 0]] - pts, axis=1)


def _strays(pts: np.ndarray, nbr: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
    """The points whose nearest neighbour is ``STRAY_SPACINGS`` median spacings away
    (``d``: the nearest-neighbour distances, when already computed)."""
    d = _nearest_distances(pts, nbr) if d is None else d
    positive = d[d > 0]
    if not len(positive):
        return np.zeros(len(pts), dtype=bool)
    return d > STRAY_SPACINGS * float(np.median(positive))


def _spacing(pts: np.ndarray, nbr: np.ndarray) -> float:
    d = _nearest_distances(pts, nbr)
    # one point 100 radii off a 1,500-point sphere doubled the mean, and with it every reach
    # measured in spacings (curvature segments of fused spheres: 16 → 10)
    d = d[(d > 0) & ~_strays(pts, nbr, d)]
    return float(d.mean()) if len(d) else 1.0


def _degrees(value: Any, name: str) -> float:
    """``value`` as an angle strictly between 0 and 90 degrees."""
    if not is_real(value) or not 0 < value < 90:
        raise ValueError(f"{name} must be a number of degrees between 0 and 90, got {value!r}")
    return float(value)


def _non_negative(value: Any, name: str) -> float:
    if not is_real(value) or not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _refine_ratio(refine: Any, default_ratio: float) -> float | None:
    """The ratio ``refine`` asks for (None: the operator's own normals); see :func:`_normals`."""
    if isinstance(refine, (bool, np.bool_)) or (is_real(refine) and refine == 0):
        return default_ratio if refine else None  # 0: off, as its truthiness said
    if not (is_real(refine) and refine >= 1.0):  # a string, None, NaN or a ratio below 1
        raise ValueError(f"refine must be True, False or a ratio >= 1, got {refine!r}")
    return float(refine)


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orientation-free angle in degrees between unit vectors (broadcast over rows)."""
    c = np.abs(np.einsum("...i,...i->...", a, b))
    return np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))


def _normals(op: Any, refine: bool | float, default_ratio: float) -> np.ndarray:
    """The normals a step works with: ``refine`` False → the operator's; True → refined at
    ``default_ratio``; a number ≥ 1 → refined at that ratio (1: wherever a shifted
    neighbourhood is more planar at all)."""
    ratio = _refine_ratio(refine, default_ratio)
    if ratio is None:
        return np.asarray(op.normals, dtype=np.float64)
    return refined_normals(op, ratio=ratio)


def refined_normals(op: Any, *, ratio: float = REFINE_RATIO) -> np.ndarray:
    """Normals from each point's most planar neighbourhood that contains it.

    A PCA normal of a point within a neighbourhood radius of a crease averages the two
    sides, so the operator's normals turn smoothly across a band several spacings wide.
    Every point also belongs to its neighbours' neighbourhoods ("shifted" neighbourhoods);
    the one with the least surface variation ``λ0 / (λ0 + λ1 + λ2)`` usually lies on one
    side of the crease, and its normal is that side's. This makes the normal field jump at
    the crease, which is what lets :func:`sharp_edges` flag a thin band. It is taken only
    where the point's own neighbourhood is ``ratio`` (default 8) times less planar: on a
    smooth surface every neighbourhood is about as planar, and a shifted one's normal is
    merely tilted by the curvature (PSB human 1: median error against the mesh's normals
    16.2° when always taken, 3.5° now; fandisk edges precision / recall 0.894 / 0.886 →
    0.901 / 0.887). Cost: one PCA per point (the operator's neighbourhoods) and a sort of
    the n·k memberships.
    """
    expect(op, "operator", "refined_normals", "op")
    from ..operator.local import pca_frames

    twins = distinct_points(op)
    if twins is not None:
        return refined_normals(twins.op, ratio=ratio)[twins.group]
    pts, nbr = _points_neighbors(op)
    n, k = nbr.shape
    _, _, normals, evals = pca_frames(pts, nbr)
    variation = evals[:, 0] / np.maximum(evals.sum(axis=1), 1e-300)
    # a stray's neighbourhood (itself and a patch of the surface far away) is long and flat,
    # so it looked the most planar of all to the patch, whose normals it tilted: one point
    # 100 radii off a 1,500-point sphere made 25 sharp-edge points (0 without it)
    shifted_variation = np.where(_strays(pts, nbr), np.inf, variation)
    # memberships: point x belongs to neighbourhood j when x == j or x in nbr[j]
    owner = np.concatenate([np.arange(n), np.repeat(np.arange(n), k)])
    member = np.concatenate([np.arange(n), nbr.ravel()])
    order = np.lexsort((owner, shifted_variation[owner], member))
    member, owner = member[order], owner[order]
    first = np.ones(len(member), dtype=bool)
    first[1:] = member[1:] != member[:-1]
    best = np.empty(n, dtype=np.int64)
    best[member[first]] = owner[first]
    with np.errstate(invalid="ignore"):  # ratio = inf on a perfectly planar best: inf·0
        crease = variation > ratio * shifted_variation[best]
    return np.where(crease[:, None], normals[best], normals)


def normal_deviation(op: Any, normals: np.ndarray | None = None, *,
                     radius: float | None = None, below: float | None = None) -> np.ndarray:
    """Step 1: the largest angle (degrees) between a point's normal and its neighbours'.

    ``radius`` (absolute) restricts the neighbours to those closer than it; default: the
    operator's whole neighbourhood. ``below`` ignores angles above it (jumps across a sharp
    edge), leaving the smooth part of the deviation. ``normals`` default to the operator's.
    """
    expect(op, "operator", "normal_deviation", "op")
    twins = distinct_points(op)
    if twins is not None:
        given = None if normals is None else np.asarray(normals, dtype=np.float64)[twins.first]
        return normal_deviation(twins.op, given, radius=radius, below=below)[twins.group]
    pts, nbr = _points_neighbors(op)
    nrm = np.asarray(op.normals if normals is None else normals, dtype=np.float64)
    ang = _angles(nrm[:, None, :], nrm[nbr])
    if radius is not None:
        far = np.linalg.norm(pts[nbr] - pts[:, None, :], axis=2) > radius
        ang[far] = 0.0
    if below is not None:
        ang[ang > below] = 0.0
    return ang.max(axis=1)


def curvature(op: Any, *, edge_angle: float = EDGE_ANGLE, refine: bool | float = True
              ) -> np.ndarray:
    """The curvature proxy of step 1, in degrees, per point.

    The largest normal deviation in each neighbourhood, leaving out jumps larger than
    ``edge_angle`` (those are sharp edges, step 2, and would otherwise make a band a
    neighbourhood wide look highly curved), then averaged over the neighbourhood: the
    maximum of a few noisy angles is itself noisy, and k-means on it (step 3) splits a
    uniformly curved face into speckles (docs/curvature.md). ``refine=True`` refines the
    normals at ratio 1 (``SEGMENT_REFINE_RATIO``, as the segmentation does), not at
    :func:`refined_normals`' default 8; a number gives the ratio.
    """
    expect(op, "operator", "curvature", "op")
    edge_angle = _degrees(edge_angle, "edge_angle")
    twins = distinct_points(op)
    if twins is not None:
        return curvature(twins.op, edge_angle=edge_angle, refine=refine)[twins.group]
    return _curvature(op, _normals(op, refine, SEGMENT_REFINE_RATIO), edge_angle)


def _curvature(op: Any, nrm: np.ndarray, edge_angle: float) -> np.ndarray:
    """:func:`curvature` from the normals ``nrm`` (a cloud without coinciding points)."""
    _, nbr = _points_neighbors(op)
    dev = normal_deviation(op, nrm, below=edge_angle)
    return 0.5 * (dev + dev[nbr].mean(axis=1))


def sharp_edges(op: Any, angle: float = EDGE_ANGLE, *, radius: float = EDGE_RADIUS,
                refine: bool | float = True, rule: str = "crease") -> np.ndarray:
    """Points on sharp edges: within ``radius`` spacings of a crease where the normals
    differ by more than ``angle``.

    Parameters
    ----------
    op : LaplaceOperator
        Its points, ``normals`` and ``neighbors`` (for the spacing) are used.
    angle : float
        Degrees; a crease whose faces' normals differ by more is sharp (orientation-free).
    radius : float
        Half-width of the flagged band, in units of the point spacing ε (mean distance to
        the nearest neighbour).
    refine : bool or float
        Use :func:`refined_normals` (default, at its ratio 8; a number: that ratio). With
        ``False`` the operator's PCA normals are compared as they are, which flags a band as
        wide as a neighbourhood.
    rule : {"crease", "pairs"}
        ``"crease"`` (default; one neighbour query within ``(radius + 1)`` spacings, in
        blocks of rows): a point whose neighbours within ``radius + 1`` spacings
        include some with a normal more than ``angle`` away estimates the crease as the line
        where its own tangent plane meets the plane of those "other side" points (their mean
        position and normal), and is flagged when that line is within ``radius`` spacings
        in its plane: ``|n₂·(p − q̄)| / sin θ ≤ radius·ε``. ``"pairs"``: both ends of every
        k-nearest pair within ``radius`` spacings whose normals differ by more than
        ``angle`` (a band whose width follows the sampling: its edge is where a point first
        sees one across the crease), from the operator's own neighbour lists; the default
        before the crease rule was this with ``radius=2.5``. It flags fewer points on smooth
        but coarsely sampled curved surfaces, where the refined normals err by 10-20° (a
        6,000-point torus: 61 points against the crease rule's 170), and misses more of a
        crease's band (docs/curvature.md).

    Returns
    -------
    (n,) bool
    """
    expect(op, "operator", "sharp_edges", "op")
    angle = _degrees(angle, "angle")
    radius = positive(radius, "radius")
    if rule not in ("crease", "pairs"):
        raise ValueError(f"unknown sharp-edge rule {rule!r}; choose 'crease' or 'pairs'")
    _refine_ratio(refine, REFINE_RATIO)  # a bad refine is named before any work
    twins = distinct_points(op)
    if twins is not None:
        return sharp_edges(twins.op, angle, radius=radius, refine=refine,
                           rule=rule)[twins.group]
    return _sharp_edges(op, _normals(op, refine, REFINE_RATIO), angle, radius, rule)


def _sharp_edges(op: Any, nrm: np.ndarray, angle: float, radius: float, rule: str
                 ) -> np.ndarray:
    """:func:`sharp_edges` from the normals ``nrm`` (a cloud without coinciding points)."""
    pts, nbr = _points_neighbors(op)
    spacing = _spacing(pts, nbr)
    n, k = nbr.shape
    if rule == "crease":
        from scipy.spatial import cKDTree

        reach = (radius + 1.0) * spacing
        # the neighbours within reach: ~π(radius+1)² on a surface, with room for denser spots;
        # asked in blocks of rows so that a wide radius costs time, not memory
        kk = int(min(n - 1, max(k, np.ceil(2.0 * np.pi * (radius + 1.0) ** 2))))
        tree = cKDTree(pts)
        cos_max = float(np.cos(np.radians(angle)))
        gap = np.empty(n)
        block = max(1, (1 << 22) // (kk + 1))
        for lo in range(0, n, block):
            hi = min(n, lo + block)
            dist, idx = tree.query(pts[lo:hi], kk + 1, distance_upper_bound=reach)
            gap[lo:hi] = _crease_distance(pts, nrm, np.arange(lo, hi), idx[:, 1:].astype(np.int64),
                                          dist[:, 1:], cos_max, n)
        return gap <= radius * spacing
    rows = np.repeat(np.arange(n), k)
    cols = nbr.ravel()
    close = np.linalg.norm(pts[rows] - pts[cols], axis=1) <= radius * spacing
    jump = close & (_angles(nrm[rows], nrm[cols]) > angle)
    # both ends of a jump: a k-nearest list is not symmetric, and flagging only the point
    # whose list holds the pair leaves gaps in the band that let regions leak (step 4)
    edge = np.zeros(n, dtype=bool)
    edge[rows[jump]] = True
    edge[cols[jump]] = True
    return edge


@njit(cache=True, parallel=True)
def _crease_distance(pts, nrm, rows, idx, dist, cos_max, n):  # pragma: no cover - compiled
    """Per row, the in-plane distance to the estimated crease (inf where none is seen)."""
    out = np.full(len(rows), np.inf)
    for r in prange(len(rows)):
        i = rows[r]
        ref = -1
        acc = np.zeros(3)
        cen = np.zeros(3)
        m = 0
        for a in range(idx.shape[1]):
            j = idx[r, a]
            if j >= n or not np.isfinite(dist[r, a]):
                break  # past the reach (cKDTree pads with n and inf)
            c = nrm[i, 0] * nrm[j, 0] + nrm[i, 1] * nrm[j, 1] + nrm[i, 2] * nrm[j, 2]
            if abs(c) >= cos_max:
                continue  # same side
            if ref < 0:
                ref = j
            sgn = 1.0
            if nrm[ref, 0] * nrm[j, 0] + nrm[ref, 1] * nrm[j, 1] + nrm[ref, 2] * nrm[j, 2] < 0:
                sgn = -1.0  # normals are orientation-free: align with the first one
            for d in range(3):
                acc[d] += sgn * nrm[j, d]
                cen[d] += pts[j, d]
            m += 1
        if m == 0:
            continue
        norm = np.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
        if norm == 0.0:
            continue
        off = 0.0
        dot = 0.0
        for d in range(3):
            n2 = acc[d] / norm
            off += n2 * (pts[i, d] - cen[d] / m)
            dot += n2 * nrm[i, d]
        sin = np.sqrt(max(1.0 - dot * dot, 1e-12))
        out[r] = abs(off) / sin
    return out


def _position_rank(pts: np.ndarray) -> np.ndarray:
    """Each point's rank in the order x, then y, then z (the heat walk's ``_walk_order``
    key): exact comparisons of coordinates, so it follows the geometry, not the row order.
    Equal positions (none here: the segmentation runs on distinct points) keep input order."""
    p = np.asarray(pts, dtype=np.float64)
    order = np.lexsort((p[:, 2], p[:, 1], p[:, 0]))
    rank = np.empty(len(p), dtype=np.int64)
    rank[order] = np.arange(len(p))
    return rank


def _merge(labels: np.ndarray, curv: np.ndarray, jump: np.ndarray, nbr: np.ndarray,
           n_segments: int | None, threshold: float, min_size: int,
           position: np.ndarray | None = None) -> np.ndarray:
    """Step 5: greedy merging on the region adjacency graph.

    A region carries its mean curvature ``curv`` and the mean normal turn ``jump`` (degrees,
    one value per entry of ``nbr``) over its inner graph edges; a shared boundary carries the
    mean turn over the graph edges that cross it. Two regions are alike when their
    curvatures agree and their boundary turns no more than their insides do (no crease).

    The regions left are numbered by size, largest first; regions of equal size by
    ``position`` (each point's :func:`_position_rank`): the one holding the point first in
    x, then y, then z comes first. Without ``position`` equal sizes keep the region ids'
    order, which follows the input rows (ball_and_cube(3000): two 386-point regions swapped
    labels 4 and 5 under a row permutation).
    """
    n, k = nbr.shape
    r = int(labels.max()) + 1
    size = np.bincount(labels, minlength=r).astype(np.float64)
    csum = np.bincount(labels, weights=curv, minlength=r)
    rows = np.repeat(np.arange(n), k)
    cols = nbr.ravel()
    jump = np.asarray(jump, dtype=np.float64).ravel()
    a, b = labels[rows], labels[cols]
    inner = a == b
    isum = np.bincount(a[inner], weights=jump[inner], minlength=r)
    icnt = np.bincount(a[inner], minlength=r).astype(np.float64)
    cross = ~inner
    lo, hi = np.minimum(a[cross], b[cross]), np.maximum(a[cross], b[cross])
    key = lo * r + hi
    ukey, inv = np.unique(key, return_inverse=True)
    bsum = dict(zip(ukey.tolist(), np.bincount(inv, weights=jump[cross]).tolist()))
    bcnt = dict(zip(ukey.tolist(), np.bincount(inv).astype(float).tolist()))
    adj: dict[int, set[int]] = {i: set() for i in range(r)}
    for kk in ukey.tolist():
        i, j = divmod(kk, r)
        adj[i].add(j)
        adj[j].add(i)
    parent = np.arange(r)
    alive = set(range(r))

    def pair(i: int, j: int) -> int:
        return min(i, j) * r + max(i, j)

    def inside(i: int) -> float:
        return isum[i] / icnt[i] if icnt[i] > 0 else 0.0

    def dissimilarity(i: int, j: int) -> float:
        ki, kj = csum[i] / size[i], csum[j] / size[j]
        turn = bsum[pair(i, j)] / bcnt[pair(i, j)]
        return max(abs(ki - kj), turn - 0.5 * (inside(i) + inside(j)))

    while len(alive) > 1:
        best, bi, bj = np.inf, -1, -1
        small = [i for i in alive if size[i] < min_size and adj[i]]
        candidates = small if small else alive
        # regions that touch at a point (a cube's corner: 2-7 crossing edges between a face's
        # half and the next face, whose normals happen to agree) show nothing of a shared
        # boundary; only small regions are absorbed through one, and an asked-for count is
        # reached through them when nothing else is left
        for contacts in ((False, True) if n_segments is not None and not small else
                         ((True,) if small else (False,))):
            for i in candidates:
                for j in adj[i]:
                    if not contacts and bcnt[pair(i, j)] < MIN_BOUNDARY * k:
                        continue
                    d = dissimilarity(i, j)
                    if d < best:
                        best, bi, bj = d, i, j
            if bi >= 0:
                break
        if bi < 0:
            break
        if not small:
            if n_segments is not None and len(alive) <= n_segments:
                break
            if n_segments is None and best > threshold:
                break
        # merge bj into bi; their shared boundary becomes inner edges
        parent[bj] = bi
        alive.discard(bj)
        size[bi] += size[bj]
        csum[bi] += csum[bj]
        pij = pair(bi, bj)
        isum[bi] += isum[bj] + bsum.pop(pij, 0.0)
        icnt[bi] += icnt[bj] + bcnt.pop(pij, 0.0)
        for kk in adj.pop(bj):
            if kk == bi:
                continue
            pj, pi = pair(bj, kk), pair(bi, kk)
            bsum[pi] = bsum.get(pi, 0.0) + bsum.pop(pj)
            bcnt[pi] = bcnt.get(pi, 0.0) + bcnt.pop(pj)
            adj[kk].discard(bj)
            adj[kk].add(bi)
            adj[bi].add(kk)
        adj[bi].discard(bj)
    # resolve merge chains and renumber by size (largest first)
    root = parent.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    _, lab = np.unique(root[labels], return_inverse=True)
    counts = np.bincount(lab)
    if position is None:
        order = np.argsort(-counts, kind="stable")
    else:
        # a tie of sizes goes to the region's first point in position order: exact and
        # independent of the row order (the bincount sums a curvature key would need are not)
        first = np.full(len(counts), len(lab), dtype=np.int64)
        np.minimum.at(first, lab, np.asarray(position, dtype=np.int64))
        order = np.lexsort((first, -counts))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[lab].astype(np.int64)


def curvature_segmentation(op: Any, *, n_segments: int | None = None,
                           edge_angle: float = EDGE_ANGLE, n_classes: int = N_CLASSES,
                           threshold: float = THRESHOLD,
                           threshold_ratio: float = THRESHOLD_RATIO, min_seed: int = MIN_SEED,
                           min_size: int | None = None, refine: bool | float = True,
                           barrier_radius: float = BARRIER_RADIUS) -> Segmentation:
    """Curvature-aware segmentation (after Lavoué, Dupont, Baskurt 2005) of a point cloud.

    Parameters
    ----------
    op : LaplaceOperator
        The operator (its points, normals and neighbourhoods).
    n_segments : int, optional
        Merge regions until this many remain; default: merge while the most similar
        adjacent pair differs by at most ``threshold``.
    edge_angle : float
        Degrees; see :func:`sharp_edges`.
    n_classes : int
        k-means classes of the curvature (step 3).
    threshold : float
        Degrees of curvature difference (step 5) below which adjacent regions merge.
    threshold_ratio : float
        The merge threshold is at least this fraction of the median curvature of the
        smooth (not sharp-edge) points. The curvature proxy is a normal turn per
        neighbourhood, so on a curved surface both its level and its sampling variation grow
        with the spacing: a coarse cylinder (2,000 points, median 14–17°) split its side
        into 9–13 regions at 6°. CAD-like clouds (flat faces, median under 10°) keep
        ``threshold``. 0 turns it off (docs/curvature.md: the scan that chose 0.6).
    min_seed : int
        Smallest same-class patch that seeds a region.
    min_size : int, optional
        Regions smaller than this are always merged into their most similar neighbour;
        default ``max(min_seed, n // 100)`` (1 % of the points, the paper's outlier size).
    refine : bool or float
        Use :func:`refined_normals` for the curvature and the edges (True: wherever a shifted
        neighbourhood is more planar, ratio 1, as measured best for segmenting; a number:
        that ratio).
    barrier_radius : float
        Half-width (in spacings) of the sharp-edge band that growing may not cross; wider
        than :func:`sharp_edges`' default so that the band has no gaps (its points are given
        to the nearest region afterwards, so the width costs no accuracy).

    Returns
    -------
    Segmentation
        Labels ordered by region size (0 the largest; equal sizes by position: the region
        holding the point first in x, then y, then z comes first), so permuting the cloud's
        rows permutes ``labels`` and ``peak`` alike; ``peak`` the flattest point of each
        region (equal curvatures: the first by position), ``peak_value`` its mean curvature
        in degrees; ``params["sharp"]`` the number
        of sharp-edge points, ``params["refine"]`` the ratio the normals were refined at
        (1.0 for ``refine=True``; False when they were not).

    Notes
    -----
    When no same-class patch reaches ``min_seed`` points (small or sparse clouds: a 200-point
    torus or a 100-point sphere), the flattest point off the sharp edges seeds a single
    region, so each connected part of the neighbour graph that it reaches is one region.
    Parts of the graph no seed reaches, and a cloud whose every point is on a sharp edge,
    get one region per connected component. The result is always a partition into at least
    one segment; ``params["n_seeds"]`` is 0 in the last case.
    """
    expect(op, "operator", "curvature_segmentation", "op")
    from .._args import count

    # whole numbers only: 1.5 segments used to run as 1 and stay 1.5 in params
    if n_segments is not None:
        n_segments = count(n_segments, "n_segments")
    n_classes = count(n_classes, "n_classes")
    min_seed = count(min_seed, "min_seed")
    if min_size is not None:
        min_size = count(min_size, "min_size")
    edge_angle = _degrees(edge_angle, "edge_angle")
    threshold = _non_negative(threshold, "threshold")
    threshold_ratio = _non_negative(threshold_ratio, "threshold_ratio")
    barrier_radius = positive(barrier_radius, "barrier_radius")
    _refine_ratio(refine, SEGMENT_REFINE_RATIO)  # a bad refine is named before any work
    settings = dict(n_segments=n_segments, edge_angle=edge_angle, n_classes=n_classes,
                    threshold=threshold, threshold_ratio=threshold_ratio, min_seed=min_seed,
                    min_size=min_size, refine=refine, barrier_radius=barrier_radius)
    twins = distinct_points(op)
    if twins is None:
        return _segment_by_curvature(op, copies=None, **settings)
    # coinciding points are one point: segment the distinct ones, share their labels
    seg = _segment_by_curvature(twins.op, copies=np.bincount(twins.group), **settings)
    return replace(seg, labels=seg.labels[twins.group], peak=twins.first[seg.peak],
                   params={**seg.params, "duplicates": int(len(twins.group) - len(twins.first))})


def _segment_by_curvature(op: Any, *, n_segments: int | None, edge_angle: float,
                          n_classes: int, threshold: float, threshold_ratio: float,
                          min_seed: int,
                          min_size: int | None, refine: bool | float, barrier_radius: float,
                          copies: np.ndarray | None) -> Segmentation:
    """The five steps on a cloud without coinciding points; ``copies`` (per point, or None)
    counts the original points each stands for in ``params["sharp"]``."""
    from scipy.sparse.csgraph import connected_components

    pts, nbr = _points_neighbors(op)
    n = len(pts)
    if min_size is None:
        # 1 %: at n // 200, 41-46-point slivers straddling a cube's crease stayed segments
        # (2 of 12 noisy cubes gave 7-8 faces; docs/curvature.md)
        min_size = max(int(min_seed), n // 100)
    # one set of normals for every step (refined at SEGMENT_REFINE_RATIO when refine is True):
    # each step used to refine them anew, 3 PCAs of all points (3.9 s of 8.2 s at 100,000)
    ratio = _refine_ratio(refine, SEGMENT_REFINE_RATIO)
    nrm = np.asarray(op.normals, dtype=np.float64) if ratio is None else \
        refined_normals(op, ratio=ratio)
    curv = _curvature(op, nrm, edge_angle)                                  # step 1
    # step 2, as a barrier: the pair rule's band has no gaps for growing to leak through
    # (the crease rule's estimate does, where it is noisy: cube 8 regions instead of 6,
    # fandisk Rand index 0.907 instead of 0.930)
    edge = _sharp_edges(op, nrm, edge_angle, barrier_radius, "pairs")
    smooth = ~edge
    cls = np.full(n, -1, dtype=np.int64)
    if smooth.any():
        v = curv[smooth]
        # no more classes than distinct values (one class: all 0)
        k = int(min(n_classes, len(np.unique(v))))
        cls[smooth] = _kmeans_1d(v, k) if k > 1 else 0                     # step 3
    # seeds: connected patches of one class among the smooth points
    rows = np.repeat(np.arange(n), nbr.shape[1])
    cols = nbr.ravel()
    # a graph edge whose ends' normals differ by more than edge_angle crosses a crease: a
    # k-nearest edge can be longer than the flagged band is wide, so such edges are cut too
    turn = _angles(nrm[rows], nrm[cols])
    no_jump = turn <= edge_angle
    same = smooth[rows] & smooth[cols] & (cls[rows] == cls[cols]) & no_jump
    g_same = sp.csr_matrix((np.ones(same.sum()), (rows[same], cols[same])), shape=(n, n))
    _, comp = connected_components(g_same, directed=False)
    comp = np.where(smooth, comp, -1)
    counts = np.bincount(comp[comp >= 0], minlength=comp.max() + 1)
    seed_mask = smooth & (counts[np.maximum(comp, 0)] >= min_seed) if smooth.any() else smooth
    if not seed_mask.any() and smooth.any():
        # nothing seeds: the flattest smooth point seeds one region. It must be smooth: the
        # sharp-edge points' labels are erased before they are handed out, and an edge seed
        # (torus(200): point 3) left no region at all and crashed (IndexError)
        seed_mask = np.zeros(n, dtype=bool)
        seed_mask[np.nonzero(smooth)[0][int(np.argmin(curv[smooth]))]] = True
    seeds = np.nonzero(seed_mask)[0]
    _, seed_lab = np.unique(comp[seeds], return_inverse=True)
    # step 4: grow over smooth points only, then hand edge points to the nearest region
    # no seed at all (every point on a sharp edge): the component rule below gives the regions
    labels = _nearest_seed_labels(_knn_length_graph(nbr, pts, smooth, no_jump), seeds,
                                  seed_lab, n) if len(seeds) else np.full(n, -1, np.int64)
    labels[~smooth] = -1
    done = labels >= 0
    if done.any() and not done.all():
        rest = _nearest_seed_labels(_knn_length_graph(nbr, pts), np.nonzero(done)[0],
                                    labels[done], n)
        labels = np.where(done, labels, rest)
    if (labels < 0).any():  # parts of the graph without a seed become their own regions
        _, comp_all = connected_components(_knn_length_graph(nbr, pts), directed=False)
        free = labels < 0
        _, extra = np.unique(comp_all[free], return_inverse=True)
        labels[free] = labels.max() + 1 + extra
    _, labels = np.unique(labels, return_inverse=True)
    if smooth.any():
        threshold = max(float(threshold), float(threshold_ratio) * float(np.median(curv[smooth])))
    position = _position_rank(pts)
    labels = _merge(labels.astype(np.int64), curv, turn, nbr, n_segments,         # step 5
                    threshold, int(min_size), position)
    r = int(labels.max()) + 1
    if n_segments is not None and r != int(n_segments):
        why = ("regions that are not adjacent are never merged" if r > int(n_segments)
               else "the cloud gives no more regions")
        warnings.warn(f"{n_segments} segment{'s' * (int(n_segments) != 1)} asked; curvature "
                      f"segmentation gives {r} ({why})", PcshapeWarning,
                      stacklevel=user_stacklevel())
    mean_curv = np.bincount(labels, weights=curv, minlength=r) / np.bincount(labels, minlength=r)
    # the flattest point; equal curvatures (flat faces) by position, not by row order
    order = np.lexsort((position, curv, labels))
    first = np.searchsorted(labels[order], np.arange(r))
    peak = order[first]
    params = {"edge_angle": float(edge_angle), "n_classes": int(n_classes),
              "threshold": float(threshold), "threshold_ratio": float(threshold_ratio),
              "min_seed": int(min_seed),
              "min_size": int(min_size), "n_segments": n_segments,
              # the ratio the normals were refined at (refine=True: 1), False when not
              "refine": False if ratio is None else ratio,
              "sharp": int(edge.sum() if copies is None else copies[edge].sum()),
              "n_seeds": int(len(seed_lab) and seed_lab.max() + 1)}
    return Segmentation(labels=labels, n_segments=r, peak=peak.astype(np.int64),
                        peak_value=mean_curv, diagram=None, method="curvature", params=params)


__all__ = ["curvature_segmentation", "sharp_edges", "refined_normals", "normal_deviation",
           "curvature"]
