"""Per-point local geometry: nearest neighbours, PCA tangent frames, local triangulations.

Heavy per-point kernels of the operator stage live here, so that speeding them up
touches one file.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _query_in_tree_order(tree: cKDTree, points: np.ndarray, k: int, workers: int = -1
                         ) -> tuple[np.ndarray, np.ndarray]:
    """``tree.query(points, k)`` for the tree's own points, asked in the tree's leaf order:
    consecutive queries then walk the same nodes (a quarter faster at 150k points than
    in a random order); each row's answer does not depend on the order it was asked in."""
    perm = tree.indices
    d, i = tree.query(points[perm], k=k, workers=workers)
    dist = np.empty_like(d)
    idx = np.empty(i.shape, dtype=np.int64)
    dist[perm] = d
    idx[perm] = i
    return dist, idx


#: the cloud size from which :func:`knn` queries a cell grid rather than the KD-tree. One
#: thread, random sphere, k = 24 / 48: grid 28 / 39 ms against the tree's 21 / 34 at 3,000
#: points, 55 / 92 against 57 / 101 at 10,000, 132 / 190 against 161 / 296 at 30,000,
#: 353 / 519 against 487 / 879 at 100,000. Below it the grid saves nothing, and compiling
#: its three kernels took 24 s of the 66 s a first `pcshape example` (3,000 points) spent
#: in numba (2,048 until the eighteenth session)
GRID_KNN_MIN_POINTS = 20_000


def knn(points: np.ndarray, k: int, *, workers: int = -1, tree: cKDTree | None = None
        ) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest neighbours of every point, self excluded, nearest first.

    Returns ``(indices (n, k) int64, distances (n, k) float64)``. ``k`` is clamped to n - 1.
    ``tree``: a :class:`~scipy.spatial.cKDTree` of ``points``, if the caller has one. The
    answer is the KD-tree's, to the bit, but for neighbours at equal distance, which come in
    the lexicographic order of their coordinates, also where a tie straddles the k-th place
    (:func:`_cut_ties`: the tree's own order follows the row order); from
    ``GRID_KNN_MIN_POINTS`` points it comes from a cell grid (:func:`_knn_grid`), faster.
    """
    n = len(points)
    k = int(min(k, n - 1))
    tree = cKDTree(points) if tree is None else tree
    # one column more than asked: a tie across the k-th place shows in it
    idx, dist = _knn_in_tree_order(points, min(k + 1, n - 1), workers, tree)
    return _cut_ties(points, np.arange(n), idx, dist, k, tree)


def _knn_in_tree_order(points: np.ndarray, k: int, workers: int, tree: cKDTree
                       ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`knn` with the tree's own order of ties (``k`` ≤ n - 1)."""
    n = len(points)
    got = _knn_grid(points, k + 1, tree) if n >= GRID_KNN_MIN_POINTS and k < 64 else None
    dist, idx = got if got is not None else _query_in_tree_order(tree, points, k + 1, workers)
    # the point itself is usually first, but not always when duplicates exist: drop it by index
    self_first = idx[:, 0] == np.arange(n)
    if self_first.all():  # the usual case: no duplicates
        return np.ascontiguousarray(idx[:, 1:]), np.ascontiguousarray(dist[:, 1:])
    out_idx = np.where(self_first[:, None], idx[:, 1:], idx[:, :-1])
    out_dist = np.where(self_first[:, None], dist[:, 1:], dist[:, :-1])
    swap = ~self_first
    if swap.any():  # a duplicate came first: remove self wherever it is in the row
        rows = np.nonzero(swap)[0]
        # the other entries first, in their distance order (a stable sort of "is self")
        order = np.argsort(idx[rows] == rows[:, None], axis=1, kind="stable")[:, :k]
        out_idx[rows] = np.take_along_axis(idx[rows], order, axis=1)
        out_dist[rows] = np.take_along_axis(dist[rows], order, axis=1)
    return out_idx.astype(np.int64), out_dist


def _lexicographic_rank(points: np.ndarray) -> np.ndarray:
    rank = np.empty(len(points), dtype=np.int64)
    rank[np.lexsort(np.asarray(points).T[::-1])] = np.arange(len(points))
    return rank


def _cut_ties(points: np.ndarray, which: np.ndarray, idx: np.ndarray, dist: np.ndarray,
              k: int, tree: cKDTree) -> tuple[np.ndarray, np.ndarray]:
    """The first ``k`` of the neighbour rows ``idx`` / ``dist`` of the points ``which`` (in the
    tree's order, with at least one column more than ``k`` unless they hold every point),
    ties in the lexicographic order of the coordinates.

    Where the k-th and the next neighbour lie at the same distance, which of the tied points
    make the first k is the tree's choice, and it follows the row order: such rows are
    queried again, wider until the tie group ends, and cut by rank (ten scan lines 60 : 1,
    permuted: 113 of 6,000 rows of 96 neighbours held other points, a mass moved 67 %)."""
    n = len(points)
    rank = None
    if idx.shape[1] > k:
        cross = np.flatnonzero(dist[:, k] == dist[:, k - 1]) if k > 0 else np.zeros(0, int)
        idx = np.ascontiguousarray(idx[:, :k])
        dist = np.ascontiguousarray(dist[:, :k])
        if len(cross):
            rank = _lexicographic_rank(points)
            rows, width = cross, 2 * k + 1
            while len(rows):
                width = min(width, n - 1)
                i2, d2 = _query_rows(points, which[rows], width, tree)
                more = (d2[:, -1] == dist[rows, k - 1]) & (width < n - 1)
                done = ~more
                if done.any():
                    sub_i, sub_d = i2[done], d2[done]
                    order = np.lexsort((rank[sub_i], sub_d), axis=-1)[:, :k]
                    idx[rows[done]] = np.take_along_axis(sub_i, order, axis=1)
                    dist[rows[done]] = np.take_along_axis(sub_d, order, axis=1)
                rows, width = rows[more], 2 * width
    return _order_ties(points, idx, dist, rank)


def _order_ties(points: np.ndarray, idx: np.ndarray, dist: np.ndarray,
                rank: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbours at equal distance in the lexicographic order of their coordinates.

    The KD-tree breaks ties by its own traversal, which follows the row order; on a lattice
    (scan lines, grids) a frame or a star over the first m neighbours then split a tie
    differently under a permutation of the cloud (ten scan lines: 3 masses 67 % apart).
    Rows without ties are left as they are. ``rank``: :func:`_lexicographic_rank` of
    ``points``, if the caller has it."""
    if idx.shape[1] < 2:
        return idx, dist
    rows = np.flatnonzero((dist[:, 1:] == dist[:, :-1]).any(axis=1))
    if not len(rows):
        return idx, dist
    rank = _lexicographic_rank(points) if rank is None else rank
    sub = idx[rows]
    order = np.lexsort((rank[sub], dist[rows]), axis=-1)
    idx[rows] = np.take_along_axis(sub, order, axis=1)
    return idx, dist


def pca_frames(points: np.ndarray, neighbors: np.ndarray, *, include_self: bool = True,
               centers: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """PCA of each neighbourhood about its centroid.

    Returns ``(centroids (n, 3), tangents (n, 2, 3), normals (n, 3), eigenvalues (n, 3))``:
    the two largest principal axes span the tangent plane, the least one is the normal;
    eigenvalues ascending. ``centers`` (default: all points) names the point of each
    row of ``neighbors``.
    """
    nbr_pts = points[neighbors]
    if include_self:
        own = points if centers is None else points[centers]
        nbr_pts = np.concatenate([own[:, None, :], nbr_pts], axis=1)
    centroids = nbr_pts.mean(axis=1)
    centred = nbr_pts - centroids[:, None, :]
    cov = np.einsum("nki,nkj->nij", centred, centred) / nbr_pts.shape[1]
    evals, evecs = np.linalg.eigh(cov)
    normals = evecs[:, :, 0]
    tangents = np.stack([evecs[:, :, 2], evecs[:, :, 1]], axis=1)
    return centroids, tangents, normals, evals


# ----------------------------------------------------------------------------------------
# local 2D Delaunay star of each centre point (numba)
# ----------------------------------------------------------------------------------------
from .._numba import njit
from .._numba import numba as _nb

_MAXV = 256  # vertex capacity of a clipped Voronoi polygon (k half-planes add <= k vertices)


@njit(cache=True, parallel=True)
def _grid_knn(ps, order, ukeys, ustart, cellc, cstart, dims, lo, h, K1, nchunk):
    """The K1 nearest of every point (self included) from the 5 x 5 x 5 block of grid cells
    around its own.

    ``ps``: the points in cell order, ``order``: their original indices; ``ukeys``,
    ``ustart``, ``cellc``: the occupied cells, their runs in that order and coordinates;
    ``cstart[c]:cstart[c + 1]``: the run of any cell c (dense over ``dims``). A cell's block
    is gathered once for all its points. A row is exact when its K1-th squared distance
    is below the squared distance to the block's edge; distances are summed as scipy's
    KD-tree sums them, so they agree to the bit. Returns, in cell order, ``(indices,
    squared distances, ok)``; ``ok`` is False for rows the block does not settle and for
    rows with equal distances among the first K1 + 1 (whose order only the KD-tree can
    say), for the caller to redo.
    """
    n = ps.shape[0]
    ncell = ukeys.shape[0]
    K2 = K1 + 1
    R = 2
    idx = np.empty((n, K1), dtype=np.int64)
    d2o = np.empty((n, K1))
    ok = np.zeros(n, dtype=np.bool_)
    nchunk = max(1, min(ncell, nchunk))
    d1 = dims[1]
    d2 = dims[2]
    for ch in _nb.prange(nchunk):
        cap = 4096  # a fuller block (a dense spot) is left to the KD-tree
        gx_ = np.empty(cap); gy_ = np.empty(cap); gz_ = np.empty(cap)
        gi = np.empty(cap, dtype=np.int64)
        dd = np.empty(cap)
        bd = np.empty(K2)
        bi = np.empty(K2, dtype=np.int64)
        for c in range(ch * ncell // nchunk, (ch + 1) * ncell // nchunk):
            cx = cellc[c, 0]; cy = cellc[c, 1]; cz = cellc[c, 2]
            m = 0
            full = False
            # columns nearest first, so the nearest candidates fill the list early and the
            # farther ones mostly fail its bound without shifting it
            for ox in range(2 * R + 1):
                gx = cx + ((ox + 1) // 2 if ox % 2 else -(ox // 2))
                if gx < 0 or gx >= dims[0]:
                    continue
                for oy in range(2 * R + 1):
                    gy = cy + ((oy + 1) // 2 if oy % 2 else -(oy // 2))
                    if gy < 0 or gy >= d1:
                        continue
                    base = (gx * d1 + gy) * d2
                    z0 = max(cz - R, 0)
                    z1 = min(cz + R + 1, d2)
                    # cells (gx, gy, z0..z1) are consecutive: one run
                    for s2 in range(cstart[base + z0], cstart[base + z1]):
                        if m == cap:
                            full = True
                            break
                        gx_[m] = ps[s2, 0]; gy_[m] = ps[s2, 1]; gz_[m] = ps[s2, 2]
                        gi[m] = order[s2]
                        m += 1
            if full:
                for s in range(ustart[c], ustart[c + 1]):
                    ok[s] = False
                    for j in range(K1):
                        idx[s, j] = -1
                        d2o[s, j] = np.inf
                continue
            for s in range(ustart[c], ustart[c + 1]):
                px = ps[s, 0]; py = ps[s, 1]; pz = ps[s, 2]
                for j in range(m):
                    ex = gx_[j] - px
                    ey = gy_[j] - py
                    ez = gz_[j] - pz
                    e = ex * ex
                    e = e + ey * ey
                    e = e + ez * ez
                    dd[j] = e
                cnt = 0
                for j in range(m):
                    e = dd[j]
                    if cnt == K2 and e >= bd[K2 - 1]:
                        continue
                    t = cnt if cnt < K2 else K2 - 1
                    while t > 0 and bd[t - 1] > e:
                        bd[t] = bd[t - 1]
                        bi[t] = bi[t - 1]
                        t -= 1
                    bd[t] = e
                    bi[t] = gi[j]
                    if cnt < K2:
                        cnt += 1
                # distance to the outside of the block (none beyond the grid's edge), less
                # a margin for the rounding of the cell bounds
                reach = np.inf
                if cx - R > 0:
                    reach = min(reach, px - (lo[0] + (cx - R) * h))
                if cx + R < dims[0] - 1:
                    reach = min(reach, lo[0] + (cx + R + 1) * h - px)
                if cy - R > 0:
                    reach = min(reach, py - (lo[1] + (cy - R) * h))
                if cy + R < d1 - 1:
                    reach = min(reach, lo[1] + (cy + R + 1) * h - py)
                if cz - R > 0:
                    reach = min(reach, pz - (lo[2] + (cz - R) * h))
                if cz + R < d2 - 1:
                    reach = min(reach, lo[2] + (cz + R + 1) * h - pz)
                reach -= 1e-9 * h
                good = cnt >= K1 and (reach == np.inf or (reach > 0.0 and bd[K1 - 1] < reach * reach))
                if good:
                    for j in range(min(cnt, K2) - 1):
                        if bd[j] == bd[j + 1]:
                            good = False
                            break
                ok[s] = good
                for j in range(K1):
                    idx[s, j] = bi[j] if j < cnt else -1
                    d2o[s, j] = bd[j] if j < cnt else np.inf
    return idx, d2o, ok


def _knn_grid(points: np.ndarray, k1: int, tree: cKDTree) -> tuple[np.ndarray, np.ndarray] | None:
    """``tree.query(points, k1)``, the same to the bit, from a numba cell grid (half the
    KD-tree's time at 150k points, asked in its leaf order); rows the grid cannot settle
    (ties, sparse outskirts) are asked of the tree. ``None`` when the cloud does not grid
    well (far outliers)."""
    n = len(points)
    rng = np.random.default_rng(0)
    sample = rng.choice(n, size=min(n, 256), replace=False)
    rho = float(np.median(tree.query(points[sample], k=k1)[0][:, -1]))
    lo = points.min(axis=0)
    ext = np.ptp(points, axis=0)
    if not (rho > 0 and np.isfinite(rho)):
        return None
    # cells of 0.6 x the typical k1-th distance: the 5-cell block (3 k1-th distances wide)
    # settles almost every row; coarser where a dense table of that many cells would be
    # too large (surfaces fill few of a box's cells)
    h = 0.6 * rho
    cap = 16 * n + (1 << 20)
    dims = np.floor(ext / h).astype(np.int64) + 1
    while float(np.prod(dims.astype(np.float64))) > cap:
        h *= 1.25
        dims = np.floor(ext / h).astype(np.int64) + 1
    if h > 4.0 * rho:
        return None  # far outliers: cells that coarse would hold too many points
    cell = np.minimum(np.floor((points - lo) / h).astype(np.int64), dims - 1)
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(key, kind="stable")
    ncell = int(np.prod(dims))
    itype = np.int32 if n < 2 ** 31 else np.int64
    cstart = np.zeros(ncell + 1, dtype=itype)
    np.cumsum(np.bincount(key, minlength=ncell), out=cstart[1:])
    sk = key[order]
    first = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    ustart = np.append(first, n).astype(np.int64)
    idx_s, d2_s, ok = _grid_knn(np.ascontiguousarray(points[order]), order.astype(np.int64),
                                sk[first], ustart, np.ascontiguousarray(cell[order[first]]),
                                cstart, dims, lo.astype(np.float64), float(h), int(k1),
                                _chunks())
    idx = np.empty((n, k1), dtype=np.int64)
    dist = np.empty((n, k1))
    idx[order] = idx_s
    dist[order] = np.sqrt(d2_s)
    bad = order[~ok]
    if len(bad):
        d, i = tree.query(points[bad], k=k1, workers=-1)
        dist[bad] = d.reshape(len(bad), k1)
        idx[bad] = i.reshape(len(bad), k1)
    return dist, idx


@njit(cache=True, nogil=True)
def _clip(vx, vy, lab, m, ax, ay, c, gen, ox, oy, olab):
    """Clip the convex polygon (vx, vy)[:m] by the half-plane ``ax*x + ay*y <= c``.

    ``lab[e]`` names the generator of the edge that starts at vertex e (-1: bounding box);
    the new edge along the clip line gets label ``gen``. Returns the new vertex count.
    """
    k = 0
    for e in range(m):
        f = e + 1 if e + 1 < m else 0
        sa = ax * vx[e] + ay * vy[e] - c
        sb = ax * vx[f] + ay * vy[f] - c
        ina = sa <= 0.0
        inb = sb <= 0.0
        if ina:
            ox[k] = vx[e]
            oy[k] = vy[e]
            olab[k] = lab[e]
            k += 1
            if not inb:
                s = sa / (sa - sb)
                ox[k] = vx[e] + s * (vx[f] - vx[e])
                oy[k] = vy[e] + s * (vy[f] - vy[e])
                olab[k] = gen
                k += 1
        elif inb:
            s = sa / (sa - sb)
            ox[k] = vx[e] + s * (vx[f] - vx[e])
            oy[k] = vy[e] + s * (vy[f] - vy[e])
            olab[k] = lab[e]
            k += 1
    return k


@njit(cache=True, nogil=True)
def _star_one(u, v, r3, tri_a, tri_b, vx, vy, lab, ox, oy, olab, cx, cy, ang, idx, ordbuf):
    """Delaunay star of the origin among the 2D points (u, v) (sorted nearest first).

    The origin's Voronoi cell is built by clipping a large box with the bisector of every
    point; consecutive cell edges generated by points a and b meet at the circumcentre of
    the Delaunay triangle (0, a, b). Edges of the box mean the origin lies on the hull of
    its neighbourhood there (an open star: a boundary point). Returns
    ``(n_triangles, area, open)`` and fills ``tri_a``, ``tri_b`` with the triangles' other
    two vertices (indices into u, v). ``reach`` is the diameter of the largest circumcircle
    of those triangles, all of which pass through the origin: a point farther than that
    cannot change the star, so it is exact when every unseen point is farther.
    """
    k = u.shape[0]
    rmax = 0.0
    for j in range(k):
        r = u[j] * u[j] + v[j] * v[j]
        if r > rmax:
            rmax = r
    rmax = np.sqrt(rmax)
    if rmax <= 0.0:
        return 0, 0.0, 0.0, True, np.inf
    tiny = 1e-12 * rmax
    big = 1e3 * rmax
    vx[0] = -big; vy[0] = -big
    vx[1] = big; vy[1] = -big
    vx[2] = big; vy[2] = big
    vx[3] = -big; vy[3] = big
    for e in range(4):
        lab[e] = -1
    m = 4
    maxr2 = 2.0 * big * big
    for j in range(k):
        q2 = u[j] * u[j] + v[j] * v[j]
        if q2 <= tiny * tiny:
            continue  # a (near-)duplicate of the centre has no bisector
        # the bisector cannot cut a cell lying inside the ball of radius |q|/2
        if 0.25 * q2 >= maxr2:
            continue
        m = _clip(vx, vy, lab, m, u[j], v[j], 0.5 * q2, j, ox, oy, olab)
        if m == 0:
            return 0, 0.0, 0.0, True, np.inf
        maxr2 = 0.0
        for e in range(m):
            vx[e] = ox[e]
            vy[e] = oy[e]
            lab[e] = olab[e]
            r = vx[e] * vx[e] + vy[e] * vy[e]
            if r > maxr2:
                maxr2 = r
    # Each cell vertex V is the circumcentre of the Delaunay triangles there. When more
    # than three points lie on that circle (a grid, say), any triangulation of their
    # cocircular polygon is Delaunay; the centre's share, averaged over the choices, is
    # 3/(#vertices) of the polygon's area (for a plain triangle: the triangle).
    tol = 1e-8 * rmax
    nt = 0
    area = 0.0
    is_open = False
    reach2 = 0.0
    area3 = 0.0
    for e in range(m):
        f = e + 1 if e + 1 < m else 0
        dx = vx[f] - vx[e]
        dy = vy[f] - vy[e]
        if dx * dx + dy * dy <= tol * tol:
            continue  # vertex f duplicates vertex e: handled once, at e... or at the run's end
        # vertex f closes a long edge; find the long edge leaving it
        g = f
        b = lab[g]
        steps = 0
        while steps < m:
            h = g + 1 if g + 1 < m else 0
            ex = vx[h] - vx[g]
            ey = vy[h] - vy[g]
            if ex * ex + ey * ey > tol * tol:
                break
            g = h
            steps += 1
        b = lab[g]
        a = lab[e]
        if a < 0 or b < 0:
            is_open = True
            continue
        wx = vx[f]
        wy = vy[f]
        r2 = wx * wx + wy * wy
        if r2 > reach2:
            reach2 = r2
        rtol = 1e-8 * (r2 + rmax * rmax)
        nc = 0
        cx[nc] = 0.0; cy[nc] = 0.0; idx[nc] = -1
        nc += 1
        for j in range(k):
            d2 = (u[j] - wx) ** 2 + (v[j] - wy) ** 2
            if abs(d2 - r2) <= rtol:
                if u[j] * u[j] + v[j] * v[j] <= tiny * tiny:
                    continue  # a duplicate of the centre
                dup = False
                for t in range(1, nc):
                    if abs(cx[t] - u[j]) <= tiny and abs(cy[t] - v[j]) <= tiny:
                        dup = True
                if dup:
                    continue  # duplicates are one vertex of the cocircular polygon
                cx[nc] = u[j]; cy[nc] = v[j]
                idx[nc] = j
                nc += 1
        if nc < 3:
            continue
        if nc == 3:
            # a plain triangle (0, a, b): its area and the fan need no angular sort (the
            # shoelace terms through the origin vanish, a cross product's length ignores
            # the order), only the triangle's orientation for the order of (a, b)
            tcr = cx[1] * cy[2] - cx[2] * cy[1]
            area += 1.5 * abs(tcr) / 3
            p0 = idx[1] if tcr >= 0.0 else idx[2]
            p1 = idx[2] if tcr >= 0.0 else idx[1]
            c0 = r3[p0, 1] * r3[p1, 2] - r3[p0, 2] * r3[p1, 1]
            c1 = r3[p0, 2] * r3[p1, 0] - r3[p0, 0] * r3[p1, 2]
            c2 = r3[p0, 0] * r3[p1, 1] - r3[p0, 1] * r3[p1, 0]
            fan3 = 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            if nt < tri_a.shape[0]:
                tri_a[nt] = p0
                tri_b[nt] = p1
                nt += 1
            area3 += 3.0 * fan3 / 3
            continue
        ang[0] = np.arctan2(-wy, -wx)
        for t in range(1, nc):
            ang[t] = np.arctan2(cy[t] - wy, cx[t] - wx)
        order = ordbuf[:nc]
        for t in range(nc):  # insertion sort: nc is 3 but for cocircular points
            order[t] = t
            q = t
            while q > 0 and ang[order[q - 1]] > ang[order[q]]:
                tmp = order[q - 1]
                order[q - 1] = order[q]
                order[q] = tmp
                q -= 1
        poly = 0.0
        for t in range(nc):
            p0 = order[t]
            p1 = order[t + 1 if t + 1 < nc else 0]
            poly += cx[p0] * cy[p1] - cx[p1] * cy[p0]
        area += 1.5 * abs(poly) / nc
        # the centre's fan through the cocircular points, in angular order
        z = 0
        for t in range(nc):
            if idx[order[t]] < 0:
                z = t
        fan3 = 0.0
        for t in range(1, nc - 1):
            p0 = idx[order[(z + t) % nc]]
            p1 = idx[order[(z + t + 1) % nc]]
            c0 = r3[p0, 1] * r3[p1, 2] - r3[p0, 2] * r3[p1, 1]
            c1 = r3[p0, 2] * r3[p1, 0] - r3[p0, 0] * r3[p1, 2]
            c2 = r3[p0, 0] * r3[p1, 1] - r3[p0, 1] * r3[p1, 0]
            fan3 += 0.5 * np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            if nt < tri_a.shape[0]:
                tri_a[nt] = p0
                tri_b[nt] = p1
                nt += 1
        area3 += 3.0 * fan3 / nc
    return nt, area, area3, is_open, 2.0 * np.sqrt(reach2)


# ----------------------------------------------------------------------------------------
# the local geometry the operators share
# ----------------------------------------------------------------------------------------
from dataclasses import dataclass as _dataclass


@_dataclass(frozen=True, eq=False)
class LocalGeometry:
    """Per-point neighbourhood, tangent frame, local Delaunay star and normal.

    Attributes
    ----------
    neighbors : (n, k) int64, nearest first, self excluded
    distances : (n, k) float64
    tangents : (n, 2, 3) the PCA tangent-plane axes
    normals : (n, 3) unit normals (least PCA axis), oriented consistently where possible
    areas : (n,) A_i, the total area of the local Delaunay triangles at the point, measured
        in the tangent plane (the triangles' projections)
    areas3d : (n,) the same triangles measured in 3D (between the points themselves)
    star_size : (n,) how many nearest neighbours the star needed to be certified exact
    is_open : (n,) the point lies on the hull of its projected neighbourhood (a boundary)
    """

    neighbors: np.ndarray
    distances: np.ndarray
    tangents: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    areas3d: np.ndarray
    star_size: np.ndarray
    is_open: np.ndarray


def _chunks() -> int:
    """Work chunks for the parallel kernels (each allocates its scratch buffers once);
    passed in, as numba cannot cache a function that reads the thread count itself.
    Many per thread, so that a thread the OS holds up (a busy machine) delays the end of a
    parallel loop by a small chunk only."""
    return 32 * int(_nb.get_num_threads())


@njit(cache=True, nogil=True)
def _frame(points, i, idx_row, m):
    """PCA of point i and its first m neighbours about their centroid: (t1, t2, normal, evals)."""
    c = points[i].copy()
    for j in range(m):
        c += points[idx_row[j]]
    c /= m + 1
    cov = np.zeros((3, 3))
    for j in range(-1, m):
        q = points[i] if j < 0 else points[idx_row[j]]
        d0 = q[0] - c[0]; d1 = q[1] - c[1]; d2 = q[2] - c[2]
        cov[0, 0] += d0 * d0; cov[0, 1] += d0 * d1; cov[0, 2] += d0 * d2
        cov[1, 1] += d1 * d1; cov[1, 2] += d1 * d2; cov[2, 2] += d2 * d2
    cov[1, 0] = cov[0, 1]; cov[2, 0] = cov[0, 2]; cov[2, 1] = cov[1, 2]
    cov /= m + 1
    w, v = np.linalg.eigh(cov)
    return v[:, 2].copy(), v[:, 1].copy(), v[:, 0].copy(), w


@njit(cache=True, parallel=True)
def _geometry_kernel(points, centers, idx, dist, k, kmax, kstar, flat_tol, nchunk):
    """Per row r (point ``centers[r]``, neighbours ``idx[r]`` nearest first): PCA frame
    (widened while degenerate, up to ``kmax`` neighbours), projection, and the local Delaunay
    star, widened until certified exact (no unseen point can enter a circumcircle) or
    ``kstar`` (≤ ``kmax``) is reached, or as many as the frame took if more. ``flat``: the
    frame is still degenerate (collinear) at the widest it could take."""
    n, K = idx.shape
    kmax = min(kmax, K)
    kstar = min(kstar, kmax)  # local_geometry gives k <= kstar <= kmax before the table's K
    normals = np.empty((n, 3))
    tangents = np.empty((n, 2, 3))
    a2 = np.zeros(n)
    a3 = np.zeros(n)
    opn = np.zeros(n, dtype=np.bool_)
    certified = np.zeros(n, dtype=np.bool_)
    flat = np.zeros(n, dtype=np.bool_)
    size = np.zeros(n, dtype=np.int64)
    nchunk = max(1, min(n, nchunk))
    cap = kmax + 8
    for c in _nb.prange(nchunk):
        # scratch buffers once per chunk: allocation per point dominated the kernel
        u = np.empty(kmax); v = np.empty(kmax); r3 = np.empty((kmax, 3))
        vx = np.empty(cap); vy = np.empty(cap); lab = np.empty(cap, dtype=np.int64)
        ox = np.empty(cap); oy = np.empty(cap); olab = np.empty(cap, dtype=np.int64)
        ta = np.empty(cap, dtype=np.int64); tb = np.empty(cap, dtype=np.int64)
        cx = np.empty(cap); cy = np.empty(cap); ang = np.empty(cap)
        ib = np.empty(cap, dtype=np.int64); ordbuf = np.empty(cap, dtype=np.int64)
        for r in range(c * n // nchunk, (c + 1) * n // nchunk):
            i = centers[r]
            row = idx[r]
            m = min(k, K)
            t1, t2, nr, w = _frame(points, i, row, m)
            while w[1] <= flat_tol * w[2] and m < kmax:
                m = min(2 * m, kmax)
                t1, t2, nr, w = _frame(points, i, row, m)
            normals[r] = nr
            # a star may take as many neighbours as its frame needed to see two dimensions
            # (scan lines 30 x denser along than across: the next line is ~60 points away);
            # a frame that never saw them (a wire) needed none: stars of 384 there cost a
            # 100,000-point helix twice the time
            flat[r] = w[1] <= flat_tol * w[2]
            widest = kstar if flat[r] else max(kstar, m)
            tangents[r, 0] = t1
            tangents[r, 1] = t2
            done = 0
            ks = min(k, K)
            while True:
                for j in range(done, ks):
                    q = points[row[j]]
                    d0 = q[0] - points[i, 0]; d1 = q[1] - points[i, 1]; d2 = q[2] - points[i, 2]
                    r3[j, 0] = d0; r3[j, 1] = d1; r3[j, 2] = d2
                    u[j] = d0 * t1[0] + d1 * t1[1] + d2 * t1[2]
                    v[j] = d0 * t2[0] + d1 * t2[1] + d2 * t2[2]
                done = ks
                nt, ar, ar3, op, reach = _star_one(u[:ks], v[:ks], r3[:ks], ta, tb, vx, vy, lab,
                                                   ox, oy, olab, cx, cy, ang, ib, ordbuf)
                ok = reach <= dist[r, ks - 1] and not op
                if ok or ks >= widest:
                    break
                ks = min(2 * ks, widest)
            a2[r] = ar
            a3[r] = ar3
            opn[r] = op
            certified[r] = ok and not flat[r]
            size[r] = ks
    return normals, tangents, a2, a3, opn, size, certified, flat


@njit(cache=True, nogil=True)
def _heap_less(heap, a, b, bw, bp):
    """Heap slot a sorts before slot b: (weight, point, parent) compared in turn, as the
    tuples of Python's heapq did (so the spanning tree, ties included, is unchanged)."""
    x = heap[a]
    y = heap[b]
    if bw[x] != bw[y]:
        return bw[x] < bw[y]
    if x != y:
        return x < y
    return bp[x] < bp[y]


@njit(cache=True, nogil=True)
def _heap_swap(heap, pos, a, b):
    """Swap heap slots a and b and keep each point's slot index current."""
    heap[a], heap[b] = heap[b], heap[a]
    pos[heap[a]] = a
    pos[heap[b]] = b


@njit(cache=True, nogil=True)
def _sift_up(heap, pos, i, bw, bp):
    while i > 0:
        parent = (i - 1) >> 1
        if not _heap_less(heap, i, parent, bw, bp):
            break
        _heap_swap(heap, pos, i, parent)
        i = parent


@njit(cache=True, nogil=True)
def _sift_down(heap, pos, i, size, bw, bp):
    while True:
        a = 2 * i + 1
        if a >= size:
            break
        b = a + 1
        c = b if b < size and _heap_less(heap, b, a, bw, bp) else a
        if not _heap_less(heap, c, i, bw, bp):
            break
        _heap_swap(heap, pos, i, c)
        i = c


@njit(cache=True)
def _prim_orient(normals, indptr, adj):
    """Hoppe's orientation: grow a minimum spanning tree (weights 1 - |n_i·n_j|) from each
    unvisited point and flip every normal to agree with its tree parent.

    Each frontier point sits in the heap once, keyed by its best (weight, parent) so far
    (decrease-key): the same pops as a heap of every pushed (weight, point, parent) tuple,
    whose stale entries only get skipped, but the heap stays the size of the frontier."""
    n = normals.shape[0]
    out = normals.copy()
    visited = np.zeros(n, dtype=np.bool_)
    comp = np.full(n, -1, dtype=np.int64)
    heap = np.empty(n, dtype=np.int64)
    pos = np.full(n, -1, dtype=np.int64)
    bw = np.empty(n)
    bp = np.empty(n, dtype=np.int64)
    nc = 0
    for root in range(n):
        if visited[root]:
            continue
        bw[root] = 0.0
        bp[root] = -1
        heap[0] = root
        pos[root] = 0
        size = 1
        while size > 0:
            u = heap[0]
            size -= 1
            pos[u] = -1
            if size > 0:
                heap[0] = heap[size]
                pos[heap[0]] = 0
                _sift_down(heap, pos, 0, size, bw, bp)
            visited[u] = True
            comp[u] = nc
            p = bp[u]
            if p >= 0:
                d = out[u, 0] * out[p, 0] + out[u, 1] * out[p, 1] + out[u, 2] * out[p, 2]
                if d < 0:
                    out[u, 0] = -out[u, 0]; out[u, 1] = -out[u, 1]; out[u, 2] = -out[u, 2]
            for e in range(indptr[u], indptr[u + 1]):
                x = adj[e]
                if visited[x]:
                    continue
                d = abs(out[u, 0] * out[x, 0] + out[u, 1] * out[x, 1] + out[u, 2] * out[x, 2])
                w = 1.0 - d
                if pos[x] < 0:
                    bw[x] = w
                    bp[x] = u
                    heap[size] = x
                    pos[x] = size
                    size += 1
                    _sift_up(heap, pos, size - 1, bw, bp)
                elif w < bw[x] or (w == bw[x] and u < bp[x]):
                    bw[x] = w
                    bp[x] = u
                    _sift_up(heap, pos, pos[x], bw, bp)
        nc += 1
    return out, comp, nc


@njit(cache=True)
def _graph_csr(neighbors, kk):
    """The kNN graph (first ``kk`` columns) and its reverse as adjacency lists: for each
    point, its edges in the order (i→j over i, then j→i over i), i.e. the stable sort by
    source of the concatenated edge lists."""
    n = neighbors.shape[0]
    indptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        indptr[i + 1] += kk
        for t in range(kk):
            indptr[neighbors[i, t] + 1] += 1
    for i in range(n):
        indptr[i + 1] += indptr[i]
    pos = indptr[:-1].copy()
    adj = np.empty(indptr[n], dtype=np.int64)
    for i in range(n):
        for t in range(kk):
            adj[pos[i]] = neighbors[i, t]
            pos[i] += 1
    for i in range(n):
        for t in range(kk):
            j = neighbors[i, t]
            adj[pos[j]] = i
            pos[j] += 1
    return indptr, adj


def orient_normals(points: np.ndarray, normals: np.ndarray, neighbors: np.ndarray,
                   *, n_graph: int = 8) -> np.ndarray:
    """Orient normals consistently (Hoppe et al. 1992).

    Signs are propagated along a minimum spanning tree of the (symmetrised) kNN graph
    weighted by 1 - |n_i·n_j|, so orientation flows across flat parts first, where it is
    unambiguous; then each tree (a connected part) is flipped so that its normals point
    away from its centroid on average (outward, for a closed surface).
    """
    n, k = neighbors.shape
    kk = min(k, n_graph)
    indptr, adj = _graph_csr(np.ascontiguousarray(neighbors, dtype=np.int64), kk)
    out, comp, nc = _prim_orient(np.ascontiguousarray(normals, dtype=np.float64), indptr, adj)
    centre = np.zeros((nc, 3))
    np.add.at(centre, comp, points)
    centre /= np.bincount(comp, minlength=nc)[:, None]
    score = np.bincount(comp, weights=np.einsum("ij,ij->i", out, points - centre[comp]),
                        minlength=nc)
    out[score[comp] < 0] *= -1.0
    return out


def knn_of(points: np.ndarray, which: np.ndarray, k: int, *, tree: cKDTree | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest neighbours (self excluded) of the points ``which``, nearest first,
    ties as :func:`knn` orders them."""
    tree = cKDTree(points) if tree is None else tree
    k = int(min(k, len(points) - 1))
    idx, dist = _query_rows(points, which, min(k + 1, len(points) - 1), tree)
    return _cut_ties(points, which, idx, dist, k, tree)


def _query_rows(points: np.ndarray, which: np.ndarray, k: int, tree: cKDTree
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`knn_of` with the tree's own order of ties (``k`` ≤ n - 1)."""
    dist, idx = tree.query(points[which], k=k + 1, workers=-1)
    self_hit = idx == which[:, None]
    # drop self (normally column 0), else the last column
    drop = np.where(self_hit.any(axis=1), np.argmax(self_hit, axis=1), k)
    keep = np.ones_like(idx, dtype=bool)
    keep[np.arange(len(which)), drop] = False
    return (idx[keep].reshape(len(which), k).astype(np.int64),
            np.ascontiguousarray(dist[keep].reshape(len(which), k)))


#: the neighbours a star or frame the kernel table left open is queried again with first
FRAME_REACH = 96
#: neighbour entries per block of those queries
REQUERY_ENTRIES = 2_000_000


def requery_blocks(rows: np.ndarray, width: int):
    """``rows`` in blocks of about ``REQUERY_ENTRIES`` neighbour entries at ``width``
    neighbours a row: on a wire every row is queried again, and 100,000 rows of 384
    neighbours held 0.6 GB at once."""
    step = max(1, REQUERY_ENTRIES // width)
    return (rows[lo:lo + step] for lo in range(0, len(rows), step))
#: the most neighbours a degenerate (collinear) PCA frame is widened to: scan lines up to
#: about 190 x denser along than across get a frame that sees the next line
FRAME_NEIGHBORS = 384


def local_geometry(points: np.ndarray, k: int, *, source: str | None = None,
                   orient: bool = True, max_star_neighbors: int = 96,
                   max_frame_neighbors: int = FRAME_NEIGHBORS,
                   table: tuple[np.ndarray, np.ndarray] | None = None,
                   tree: cKDTree | None = None) -> LocalGeometry:
    """Neighbourhoods, PCA tangent planes, projections and certified local Delaunay stars.

    ``table`` = ``(idx, dist)`` (n, K ≥ k), nearest first, self excluded, when the caller
    already queried more neighbours (the SPCL does, for its kernel): the star and the
    widening of degenerate neighbourhoods then use those columns instead of querying again;
    ``tree``, a KD-tree of ``points``, spares building another. A star is widened up to
    ``max_star_neighbors`` while uncertified (or as far as its PCA frame reached, if
    further), the frame of a degenerate (collinear, e.g. scan-line) neighbourhood up to
    ``max_frame_neighbors``.

    Raises :class:`~pcshape.errors.InputError` when the points span no surface (all
    identical, collinear) — there is then no tangent plane and no area.
    """
    from ..errors import InputError

    n = len(points)
    if n < 4:
        raise InputError(f"{n} points: at least 4 are needed for a surface", source)
    extent = float(np.ptp(points, axis=0).max())
    if not extent > 0:
        raise InputError("all points are identical: they span no surface", source)
    # the bulk of the points decides: one far outlier must not make a scan "collinear"
    lo, hi = bulk_box(points)
    bulk = points[((points >= lo) & (points <= hi)).all(axis=1)]
    if len(bulk) < 3:
        bulk = points
    centred = bulk - bulk.mean(axis=0)
    sv = np.linalg.svd(centred[:: max(1, len(bulk) // 20000)], compute_uv=False)
    if sv[1] <= 1e-9 * sv[0]:
        raise InputError("the points are collinear: they span no surface", source)
    k = int(min(k, n - 1))
    # the PCA frame of a flat (scan-line) neighbourhood widens further than a star may: with
    # both capped at 48, 10 scan lines 30 x denser along than across lost 94 % of their area
    kstar = int(min(n - 1, max(k, max_star_neighbors)))
    kmax = int(min(n - 1, max(kstar, max_frame_neighbors)))
    if table is None:
        idx, dist = knn(points, int(min(n - 1, max(2 * k, 24))), tree=tree)
    else:
        idx, dist = table
    pts = np.ascontiguousarray(points, dtype=np.float64)
    normals, tangents, a2, a3, is_open, size, ok, flat = _geometry_kernel(
        pts, np.arange(n, dtype=np.int64), np.ascontiguousarray(idx, dtype=np.int64),
        np.ascontiguousarray(dist), k, kmax, kstar, 1e-6, _chunks())
    # the few stars the table did not certify: queried again with the neighbours a star may
    # take, or FRAME_REACH if more; then the frames still collinear there (scan lines more
    # than ~50 x denser along than across) with all kmax. Only those pay for the widest
    # query: at 60 : 1 a frame capped at 96 saw one line, and 85 % of the normals and 95 %
    # of the area were wrong, silently when the lines had noise
    redo = np.nonzero(~ok)[0]
    width = idx.shape[1]
    for tier in (min(kmax, max(kstar, FRAME_REACH)), kmax):
        if len(redo) and width < tier:
            width = tier
            for rows in requery_blocks(redo, width):
                nb2, d2 = knn_of(points, rows, width, tree=tree)
                out = _geometry_kernel(pts, rows.astype(np.int64), nb2, d2, k, kmax, kstar,
                                       1e-6, _chunks())
                for full, part in zip((normals, tangents, a2, a3, is_open, size, ok, flat),
                                      out):
                    full[rows] = part
        redo = redo[flat[redo]]
    neighbors = np.ascontiguousarray(idx[:, :k])
    if orient:
        normals = orient_normals(points, normals, neighbors)
    return LocalGeometry(neighbors=neighbors, distances=np.ascontiguousarray(dist[:, :k]),
                         tangents=tangents, normals=normals, areas=a2, areas3d=a3,
                         star_size=size, is_open=is_open)


def bulk_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners of the box holding the bulk of the points: the 1st and 99th percentiles per
    axis (100 points or more), else the bounding box.

    Tolerances relative to the cloud's size use it, so that one far outlier (a stray return
    at 1e9 beside a 0.2 m scan) does not make the whole scan one "duplicate" or "collinear".
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) >= 100:
        lo, hi = np.percentile(pts, [1.0, 99.0], axis=0)
        return lo, hi
    return pts.min(axis=0), pts.max(axis=0)


def core_extent(points: np.ndarray) -> np.ndarray:
    """The size (per axis) of :func:`bulk_box`, or of the whole bounding box when the bulk
    box is a single point."""
    lo, hi = bulk_box(points)
    core = hi - lo
    if np.linalg.norm(core) > 0:
        return core
    return np.ptp(np.asarray(points, dtype=np.float64), axis=0)


def duplicate_groups(points: np.ndarray, *, rel_tol: float = 1e-8,
                     exact: tuple[np.ndarray, np.ndarray] | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group points closer than ``rel_tol`` × the diagonal of the cloud's bulk (duplicates;
    :func:`core_extent`).

    Returns ``(group (n,), first (g,), counts (g,))``: the group of every point, the first
    point of every group and the group sizes. Points that close carry no geometry of their
    own (a float32 scanner cannot tell them apart), so the operators give a group one
    point's local geometry and split its area between the members. ``exact``: the points'
    ``np.unique(points, axis=0, return_inverse=True)``, where the caller has it (a sort of
    all the points, the costliest step).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(points)
    diag = float(np.linalg.norm(core_extent(points)))
    # exact copies first (O(n log n)): c copies of one point are c²/2 pairs for query_pairs
    # (8,000 zeros beside a 20k scan: 1.9 GB), one row here
    if exact is None:
        exact = np.unique(np.asarray(points, dtype=np.float64), axis=0, return_inverse=True)
    rows, exact = exact[0], np.ravel(exact[1])
    pairs = cKDTree(rows).query_pairs(rel_tol * diag, output_type="ndarray")
    if len(pairs) == 0 and len(rows) == n:
        idx = np.arange(n)
        return idx, idx, np.ones(n, dtype=np.int64)
    m = len(rows)
    G = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, row_labels = connected_components(G, directed=False)
    labels = row_labels[exact]
    # number the groups in order of their first point, so a cloud without duplicates is unchanged
    _, first, inverse, counts = np.unique(labels, return_index=True, return_inverse=True,
                                          return_counts=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse].ravel(), first[order], counts[order]


@njit(cache=True, parallel=True)
def coarse_spacings(points, centers, tangents, idx, dist, m, nchunk):
    """Per row, the spacing across the sampling's sparse direction at point ``centers[r]``
    (see :func:`pcshape.operator.spcl._coarse_spacing`): the minor axis of the second
    moment of its first ``m`` neighbours in its tangent plane ``tangents[r]``, and the
    distance to the nearest of its ``idx`` neighbours within 45° of that axis (NaN if none
    is: the table does not reach across)."""
    n, K = idx.shape
    out = np.empty(n)
    nchunk = max(1, min(n, nchunk))
    half = np.sqrt(0.5)
    for ch in _nb.prange(nchunk):
        u = np.empty(K)
        v = np.empty(K)
        for i in range(ch * n // nchunk, (ch + 1) * n // nchunk):
            c0 = centers[i]
            px = points[c0, 0]; py = points[c0, 1]; pz = points[c0, 2]
            for j in range(K):
                q = idx[i, j]
                ex = points[q, 0] - px; ey = points[q, 1] - py; ez = points[q, 2] - pz
                u[j] = ex * tangents[i, 0, 0] + ey * tangents[i, 0, 1] + ez * tangents[i, 0, 2]
                v[j] = ex * tangents[i, 1, 0] + ey * tangents[i, 1, 1] + ez * tangents[i, 1, 2]
            a = 0.0; b = 0.0; c = 0.0
            for j in range(m):
                a += u[j] * u[j]; b += u[j] * v[j]; c += v[j] * v[j]
            # least eigenvector of [[a, b], [b, c]]; of the two equivalent forms the longer
            # is the better conditioned
            lam = 0.5 * (a + c) - np.sqrt(0.25 * (a - c) * (a - c) + b * b)
            x1 = b; y1 = lam - a
            x2 = lam - c; y2 = b
            if x1 * x1 + y1 * y1 >= x2 * x2 + y2 * y2:
                mx = x1; my = y1
            else:
                mx = x2; my = y2
            nm = np.sqrt(mx * mx + my * my)
            if nm > 0.0:
                mx /= nm; my /= nm
            else:  # isotropic: every axis is minor
                mx = 1.0; my = 0.0
            best = np.inf
            for j in range(K):
                along = abs(u[j] * mx + v[j] * my)
                if along >= half * np.sqrt(u[j] * u[j] + v[j] * v[j]) and dist[i, j] < best:
                    best = dist[i, j]
            out[i] = best if np.isfinite(best) else np.nan
    return out


# ----------------------------------------------------------------------------------------
# kernel matrix assembly (numba)
# ----------------------------------------------------------------------------------------
@njit(cache=True, parallel=True)
def _assemble(points, mass, rho, idx, cnt, scale, inv4t, r2):
    n = idx.shape[0]
    counts = np.zeros(n, dtype=np.int64)
    # each candidate's verdict is taken once and read by the fill: a row whose fill kept
    # fewer pairs than its count left unwritten slots of np.empty in the CSR arrays (seen
    # once in CI: a column index 7885630733924069222, the bytes of "fore_com")
    keep = np.zeros(idx.shape, dtype=np.bool_)
    for i in _nb.prange(n):
        c = 0
        for j in range(cnt[i]):
            q = idx[i, j]
            d = ((points[i, 0] - points[q, 0]) ** 2 + (points[i, 1] - points[q, 1]) ** 2
                 + (points[i, 2] - points[q, 2]) ** 2)
            if d < r2 * (rho[i] * rho[q]) and q != i:
                keep[i, j] = True
                c += 1
        counts[i] = c + 1
    indptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        indptr[i + 1] = indptr[i] + counts[i]
    indices = np.empty(indptr[n], dtype=np.int64)
    data = np.empty(indptr[n])
    deg = np.zeros(n)
    found = np.zeros(n, dtype=np.int64)
    for i in _nb.prange(n):
        s = indptr[i]
        cols = np.empty(counts[i], dtype=np.int64)
        vals = np.empty(counts[i])
        c = 0
        tot = 0.0
        for j in range(cnt[i]):
            if not keep[i, j]:
                continue
            q = idx[i, j]
            # the same expression in row i and row q: W is symmetric to the last bit
            d = ((points[i, 0] - points[q, 0]) ** 2 + (points[i, 1] - points[q, 1]) ** 2
                 + (points[i, 2] - points[q, 2]) ** 2)
            f = rho[i] * rho[q]
            w = scale / (f * f) * (mass[i] * mass[q]) * np.exp(-d * inv4t / f)
            cols[c] = q
            vals[c] = -w
            tot += w
            c += 1
        cols[c] = i
        vals[c] = tot
        deg[i] = tot
        found[i] = c + 1
        order = np.argsort(cols)
        for t in range(counts[i]):
            indices[s + t] = cols[order[t]]
            data[s + t] = vals[order[t]]
    return indptr, indices, data, deg, found, counts


def check_rows(found: np.ndarray, counted: np.ndarray, indices: np.ndarray, n: int) -> None:
    """Refuse an assembled Ŵ whose fill pass found other entries than its count pass had
    sized the row for, or with a column index outside 0..n−1. The two passes test the same
    pairs, so they agree by construction; once, in CI, a row came back with an unwritten
    slot (a column index 7885630733924069222, the bytes of a test's name left in the heap)
    that SciPy took without a word (a product with such a matrix can crash the process) and
    that was never reproduced (docs/operator.md). Such a matrix is an error naming the row,
    not a wrong operator."""
    bad = np.flatnonzero(found != counted)
    if len(bad):
        i = int(bad[0])
        raise RuntimeError(f"the kernel matrix's assembly is inconsistent: row {i} has "
                           f"{int(found[i])} entries where its count pass found "
                           f"{int(counted[i])} ({len(bad)} such row(s)): a fault of the compiled "
                           "kernels or of the memory; please report it with the input")
    if len(indices) and (int(indices.min()) < 0 or int(indices.max()) >= n):
        at = int(np.flatnonzero((indices < 0) | (indices >= n))[0])
        raise RuntimeError(f"the kernel matrix's assembly is inconsistent: entry {at} has the "
                           f"column index {int(indices[at])} for {n} points: a fault of the "
                           "compiled kernels or of the memory; please report it with the input")


def kernel_matrix(points: np.ndarray, mass: np.ndarray, idx: np.ndarray, cnt: np.ndarray,
                  *, scale: float, t: float, radius: float, rho: np.ndarray | None = None):
    """The SPCL's Ŵ from candidate neighbours: ``idx[i, :cnt[i]]`` must hold every point
    within ``radius·max(rho)`` of point i (more are dropped). ``rho``: per-point bandwidth
    factors (see :func:`radius_kernel_matrix`). Returns ``(csr, degree)``."""
    import scipy.sparse as sp

    n = len(points)
    rho = np.ones(n) if rho is None else np.ascontiguousarray(rho, dtype=np.float64)
    indptr, indices, data, deg, found, counts = _assemble(
                                           np.ascontiguousarray(points, dtype=np.float64),
                                           np.ascontiguousarray(mass, dtype=np.float64), rho,
                                           np.ascontiguousarray(idx, dtype=np.int64),
                                           np.ascontiguousarray(cnt, dtype=np.int64),
                                           float(scale), 1.0 / (4.0 * t), float(radius) ** 2)
    check_rows(found, counts, indices, n)
    L = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    L.has_sorted_indices = True
    return L, deg


# ----------------------------------------------------------------------------------------
# fixed-radius neighbours on a cell grid (numba): the kernel's support
# ----------------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _near_cells(h, ukeys, cellc, dims, near):
    """Occupied neighbour cells (indices into ``ukeys``) of occupied cell h, 27 at most."""
    nc = 0
    for dx in range(-1, 2):
        cx = cellc[h, 0] + dx
        if cx < 0 or cx >= dims[0]:
            continue
        for dy in range(-1, 2):
            cy = cellc[h, 1] + dy
            if cy < 0 or cy >= dims[1]:
                continue
            for dz in range(-1, 2):
                cz = cellc[h, 2] + dz
                if cz < 0 or cz >= dims[2]:
                    continue
                key = (cx * dims[1] + cy) * dims[2] + cz
                g = np.searchsorted(ukeys, key)
                if g < ukeys.shape[0] and ukeys[g] == key:
                    near[nc] = g
                    nc += 1
    return nc


@njit(cache=True, nogil=True, inline="always")
def _cell_out_of_reach(g, px, py, pz, cellc, lo, side, lim):  # pragma: no cover - compiled
    """True if the box of grid cell ``g`` lies farther than ``√lim`` from the point."""
    b0 = lo[0] + cellc[g, 0] * side
    b1 = lo[1] + cellc[g, 1] * side
    b2 = lo[2] + cellc[g, 2] * side
    gx = max(b0 - px, px - (b0 + side), 0.0)
    gy = max(b1 - py, py - (b1 + side), 0.0)
    gz = max(b2 - pz, pz - (b2 + side), 0.0)
    return gx * gx + gy * gy + gz * gz > lim


@njit(cache=True, nogil=True, inline="always")
def _pair_weighted(s, s2, ex, ey, ez, d, ns, qs, f, r2, max_slope, keep_d2):  # pragma: no cover
    """True if the pair (s, s2) at offset (ex, ey, ez), d = its squared length, gets a
    kernel weight; ``f`` = ρ_s·ρ_s2 scales the squared radii. The counting pass and the
    filling pass both call this one test, which is symmetric in (s, s2) to the bit, so
    their counts agree exactly."""
    if d >= r2 * f:
        return False
    # qs: each point's squared distance to its nearest neighbour (0: none kept), so that
    # no point loses its nearest pair to the cut when its local keep radius is short
    if max_slope < 1.0 and d > keep_d2 * f and d > qs[s] and d > qs[s2]:
        # a chord steeper than max_slope against either tangent plane leaves the surface
        # (across a thin part, over a tip): no weight
        si = abs(ex * ns[s, 0] + ey * ns[s, 1] + ez * ns[s, 2])
        sq = abs(ex * ns[s2, 0] + ey * ns[s2, 1] + ez * ns[s2, 2])
        if max(si, sq) > max_slope * np.sqrt(d):
            return False
    return True


@njit(cache=True, nogil=True)
def _row_scan(s, ps, ms, ns, qs, rs, rmax, order, starts, ends, cellc, near, nnear, lo, side, scale,
              inv4t, r2, fill, cols, vals, runs, max_slope, keep_d2):
    """The neighbours closer than √r2 of the point at sorted position s among the cells
    ``near[:nnear]``: their count and (when ``fill``) their columns (original indices, in
    scan order) and weights -scale·m_i·m_q·exp(-d²/4t). Returns the count, the weights'
    sum and the number of runs: a cell's points are in ascending original order, so each
    cell's columns, starting at ``runs[r]``, are sorted. ``ps``, ``ms``, ``ns`` are in cell
    order, so the scan reads memory in sequence."""
    c = 0
    nr = 0
    tot = 0.0
    px = ps[s, 0]; py = ps[s, 1]; pz = ps[s, 2]
    # a cell whose box lies farther than the row's widest reach holds no neighbour (the
    # margin keeps the test conservative against rounding in the cell assignment)
    lim = r2 * (rs[s] * rmax) * (1.0 + 1e-9) + 1e-12 * side * side
    for a in range(nnear):
        g = near[a]
        if _cell_out_of_reach(g, px, py, pz, cellc, lo, side, lim):
            continue
        c0 = c
        for s2 in range(starts[g], ends[g]):
            if s2 == s:
                continue
            ex = ps[s2, 0] - px
            ey = ps[s2, 1] - py
            ez = ps[s2, 2] - pz
            # the same expression in rows i and q: W is symmetric to the last bit
            d = ex * ex + ey * ey + ez * ez
            f = rs[s] * rs[s2]
            if not _pair_weighted(s, s2, ex, ey, ez, d, ns, qs, f, r2, max_slope, keep_d2):
                continue
            if fill:
                # t_ij = t·ρ_iρ_j with the kernel's constant 1/(4π t_ij²) of that same t:
                # the per-pair normalisation that keeps a variable bandwidth drift-free
                w = scale / (f * f) * (ms[s] * ms[s2]) * np.exp(-d * inv4t / f)
                cols[c] = order[s2]
                vals[c] = -w
                tot += w
            c += 1
        if fill and c > c0:
            runs[nr] = c0
            nr += 1
    return c, tot, nr


@njit(cache=True, nogil=True)
def _merge_runs(cols, vals, m, runs, nr, tc, tv):
    """Sort cols[:m] ascending, carrying vals along, given that it is made of the sorted
    runs starting at ``runs[:nr]`` (columns distinct): bottom-up pairwise merges, without
    allocating (a row has ~70 entries in ~15 runs)."""
    runs[nr] = m
    flip = False  # where the current runs live: False: (cols, vals); True: (tc, tv)
    while nr > 1:
        sc = tc if flip else cols
        sv = tv if flip else vals
        dc = cols if flip else tc
        dv = vals if flip else tv
        k = 0
        for r in range(0, nr, 2):
            a = runs[r]
            a1 = runs[r + 1]
            b1 = runs[r + 2] if r + 2 <= nr else a1
            b = a1
            o = a
            while a < a1 and b < b1:
                if sc[a] < sc[b]:
                    dc[o] = sc[a]; dv[o] = sv[a]; a += 1
                else:
                    dc[o] = sc[b]; dv[o] = sv[b]; b += 1
                o += 1
            while a < a1:
                dc[o] = sc[a]; dv[o] = sv[a]; a += 1; o += 1
            while b < b1:
                dc[o] = sc[b]; dv[o] = sv[b]; b += 1; o += 1
            runs[k] = runs[r]
            k += 1
        runs[k] = m
        nr = k
        flip = not flip
    if flip:
        for a in range(m):
            cols[a] = tc[a]
            vals[a] = tv[a]


@njit(cache=True, nogil=True)
def _count_after(s, ps, ns, qs, rs, rmax, starts, ends, cellc, near, nnear, lo, side, r2, max_slope,
                 keep_d2, cnt):
    """The pairs (s, s2), s2 > s (cell order), that get a weight (the tests of
    :func:`_row_scan`, which are symmetric to the bit): adds one to ``cnt[s2]`` for each
    and returns how many."""
    c = 0
    px = ps[s, 0]; py = ps[s, 1]; pz = ps[s, 2]
    lim = r2 * (rs[s] * rmax) * (1.0 + 1e-9) + 1e-12 * side * side
    for a in range(nnear):
        g = near[a]
        if ends[g] <= s + 1:
            continue
        if _cell_out_of_reach(g, px, py, pz, cellc, lo, side, lim):
            continue
        for s2 in range(max(starts[g], s + 1), ends[g]):
            ex = ps[s2, 0] - px
            ey = ps[s2, 1] - py
            ez = ps[s2, 2] - pz
            d = ex * ex + ey * ey + ez * ez
            if not _pair_weighted(s, s2, ex, ey, ez, d, ns, qs, rs[s] * rs[s2], r2, max_slope,
                                  keep_d2):
                continue
            cnt[s2] += 1
            c += 1
    return c


@njit(cache=True, parallel=True)
def _grid_counts(ps, ms, ns, qs, rs, rmax, order, ukeys, starts, ends, cellc, dims, lo, side, r2,
                 max_slope, keep_d2, nchunk, nthreads):
    """Entries of each row of Ŵ (original numbering), diagonal included: the first of two
    passes, so the CSR arrays are allocated once at their final size. Each pair is tested
    once (from its lower cell-order end) and counted for both rows, in per-thread tallies."""
    n = ps.shape[0]
    ncell = ukeys.shape[0]
    tally = np.zeros((nthreads, n), dtype=np.int64)
    nchunk = max(1, min(ncell, nchunk))
    for ch in _nb.prange(nchunk):
        cnt = tally[_nb.get_thread_id()]
        near = np.empty(27, dtype=np.int64)
        for h in range(ch * ncell // nchunk, (ch + 1) * ncell // nchunk):
            nn = _near_cells(h, ukeys, cellc, dims, near)
            for s in range(starts[h], ends[h]):
                cnt[s] += _count_after(s, ps, ns, qs, rs, rmax, starts, ends, cellc, near, nn, lo,
                                       side, r2, max_slope, keep_d2, cnt)
    counts = np.empty(n, dtype=np.int64)
    for s in _nb.prange(n):
        c = 1
        for k in range(nthreads):
            c += tally[k, s]
        counts[order[s]] = c
    return counts


@njit(cache=True, parallel=True)
def _grid_fill(ps, ms, ns, qs, rs, rmax, order, ukeys, starts, ends, cellc, dims, lo, side, scale,
               inv4t, r2, max_slope, keep_d2, nchunk, indptr, indices, data, deg, found):
    """Rows of Ŵ, cell by cell: a cell's 27 neighbour cells are looked up once and shared
    by its points; each row (original numbering) gets its columns sorted. ``found[i]``: the
    entries row i's scan found, to be checked against the count pass's."""
    n = ps.shape[0]
    ncell = ukeys.shape[0]
    width = 0
    for i in range(n):
        width = max(width, indptr[i + 1] - indptr[i])
    nchunk = max(1, min(ncell, nchunk))
    for ch in _nb.prange(nchunk):
        near = np.empty(27, dtype=np.int64)
        cols = np.empty(width + 1, dtype=np.int64)
        vals = np.empty(width + 1)
        tc = np.empty(width + 1, dtype=np.int64)
        tv = np.empty(width + 1)
        runs = np.empty(30, dtype=np.int64)
        for h in range(ch * ncell // nchunk, (ch + 1) * ncell // nchunk):
            nn = _near_cells(h, ukeys, cellc, dims, near)
            for s in range(starts[h], ends[h]):
                i = order[s]
                c, tot, nr = _row_scan(s, ps, ms, ns, qs, rs, rmax, order, starts, ends, cellc, near,
                                       nn, lo, side, scale, inv4t, r2, True, cols, vals, runs,
                                       max_slope, keep_d2)
                cols[c] = i  # the diagonal: a run of its own, merged into place
                vals[c] = tot
                runs[nr] = c
                _merge_runs(cols, vals, c + 1, runs, nr + 1, tc, tv)
                deg[i] = tot
                b = indptr[i]
                found[i] = c + 1
                # never past the row's slots: a scan that disagreed with its count is
                # reported by the caller instead of writing into the next row
                for u in range(min(c + 1, indptr[i + 1] - b)):
                    indices[b + u] = cols[u]
                    data[b + u] = vals[u]


def reach_factor(points: np.ndarray, rho: np.ndarray, radius: float,
                 nearest: np.ndarray | None = None) -> float:
    """The largest ρ among the points that can be in a pair at all: the factor the widest
    reach, ``radius``·max ρ, needs. A point whose nearest neighbour lies beyond
    ``radius``·√(ρ_j·max ρ) pairs with nothing, whatever its ρ: a far stray point, whose
    huge area gives it the largest ρ, set the cell grid's side (and the KD-tree fallback's
    search radius) for every other point (one point at 1e7 beside a 10,000-point sphere: a
    25.5 s, 1.1 GB fallback against 1.7 s and 244 MB for the global kernel). ``nearest``:
    each point's distance to its nearest other point, if known."""
    rho = np.asarray(rho, dtype=np.float64)
    if len(points) < 2:
        return float(rho.max()) if len(rho) else 1.0
    if nearest is None:
        nearest = nearest_distances(points)
    can = nearest < radius * np.sqrt(rho * rho.max())
    return float(rho[can].max()) if can.any() else float(rho.min())


def nearest_distances(points: np.ndarray) -> np.ndarray:
    """Each point's distance to its nearest other point (0 for a copy; inf when alone)."""
    if len(points) < 2:
        return np.full(len(points), np.inf)
    return cKDTree(points).query(points, k=2, workers=-1)[0][:, 1]


def radius_kernel_matrix(points: np.ndarray, mass: np.ndarray, *, scale: float, t: float,
                         radius: float, normals: np.ndarray | None = None,
                         max_slope: float = 1.0, keep_radius: float = 0.0,
                         rho: np.ndarray | None = None, nearest: np.ndarray | None = None):
    """Ŵ (paper eq. Weq, positive semi-definite form) over every pair closer than ``radius``:
    off-diagonal ``-scale·m_i·m_j·exp(-|p_i - p_j|²/4t)``, diagonal the negated row sum.

    ``rho`` (optional, > 0): per-point bandwidth factors. A pair then has the time
    t_ij = t·ρ_iρ_j, the constant ``scale``/(ρ_iρ_j)² (that of t_ij), and the radii
    ``radius`` and ``keep_radius`` times √(ρ_iρ_j); ``None`` is ρ ≡ 1, to the bit. With ρ,
    the slope cut spares each point's nearest pair: ``nearest`` gives each point's distance
    to its nearest *distinct* neighbour (copies of a point have it at 0, which spared
    nothing); by default the nearest other point's.

    Pairs are found on a grid of cells of side ``radius``·:func:`reach_factor` (27 cells per point),
    rows are built in parallel with sorted columns. Returns ``(csr, degree)`` or ``None``
    when the grid would need too many cells to index (a cloud with far outliers), for the
    caller to fall back on a KD-tree.
    """
    import scipy.sparse as sp

    n = len(points)
    if rho is None:
        rho, rmax, near2 = np.ones(n), 1.0, np.zeros(n)
    else:
        rho = np.asarray(rho, dtype=np.float64)
        nearest = np.asarray(nearest_distances(points) if nearest is None else nearest,
                             dtype=np.float64)
        rmax = reach_factor(points, rho, float(radius), nearest)
        # the slope cut spares each point's nearest pair: a point sparser than the
        # neighbourhood its ρ averages over (scan car6: nearest neighbours at 2.4-2.7 ε,
        # ρ ≈ 0.6, so a keep radius of 1.7 ε) lost every pair and became its own component
        near2 = nearest * nearest * (1.0 + 1e-12)
    side = float(radius) * rmax
    lo = points.min(axis=0)
    cell = np.floor((points - lo) / side).astype(np.int64)
    dims = cell.max(axis=0) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) > 2.0 ** 62:
        return None
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(key, kind="stable")
    ukeys, starts = np.unique(key[order], return_index=True)
    ends = np.append(starts[1:], n)
    cellc = cell[order[starts]]
    order = order.astype(np.int64)
    # cell-ordered copies: the scan then reads points, normals and masses in sequence
    ps = np.ascontiguousarray(points[order], dtype=np.float64)
    ms = np.ascontiguousarray(mass[order], dtype=np.float64)
    ns = (np.zeros((n, 3)) if normals is None
          else np.ascontiguousarray(normals[order], dtype=np.float64))
    rs = np.ascontiguousarray(rho[order], dtype=np.float64)
    qs = np.ascontiguousarray(near2[order], dtype=np.float64)
    grid = (ps, ms, ns, qs, rs, rmax, order, ukeys, starts.astype(np.int64), ends.astype(np.int64),
            np.ascontiguousarray(cellc), dims.astype(np.int64), lo.astype(np.float64), side)
    r2 = float(radius) ** 2
    slope = float(max_slope) if normals is not None else 1.0
    keep_d2 = float(keep_radius) ** 2
    counts = _grid_counts(*grid, r2, slope, keep_d2, _chunks(), int(_nb.get_num_threads()))
    nnz = int(counts.sum())
    # the index dtype scipy itself would pick (int32 unless too large), so no copy follows
    itype = np.int32 if max(nnz, n) < 2 ** 31 else np.int64
    from ..memory import check_budget

    # a kernel wider than the cloud (cutoff or kernel_width of 1e6) pairs every point with
    # every other: n² entries, which asked NumPy for the memory unannounced
    check_budget(nnz * (8.0 + np.dtype(itype).itemsize) * 2.5,
                 f"the kernel matrix ({nnz:,} entries, {nnz / max(n, 1):.0f} per point)",
                 hint="a narrower kernel (kernel_width, cutoff or epsilon) or fewer points")
    indptr = np.zeros(n + 1, dtype=itype)
    np.cumsum(counts, out=indptr[1:])
    indices = np.empty(nnz, dtype=itype)
    data = np.empty(nnz)
    deg = np.zeros(n)
    found = np.zeros(n, dtype=np.int64)
    _grid_fill(*grid, float(scale), 1.0 / (4.0 * t), r2, slope, keep_d2, _chunks(),
               indptr, indices, data, deg, found)
    check_rows(found, counts, indices, n)
    L = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    L.has_sorted_indices = True
    return L, deg
