"""Persistence-based segmentation: the paper's Algorithm 1 (section "Clustering for Segmentation").

Points are visited by decreasing signature value f on the neighbour graph of
:func:`pcshape.neighbor_graph`. A point with no higher neighbour is a local maximum and starts
a cluster; any other point joins the cluster of its highest neighbour; when a point touches two
or more clusters, the lower one merges into the higher one if it is not persistent enough. This
is the 0-dimensional persistent homology of the superlevel-set filtration of f on the graph,
computed with a union–find (linear after the sort) — the same computation as ToMATo
(Chazal, Guibas, Oudot, Skraba 2013) with f as the density.

Merge rule and ties
-------------------
``rule="persistence"`` (default): at a point x touching clusters with peaks p_lo < p_hi, the
lower cluster merges when its prominence ``f(p_lo) - f(x) <= τ``; a segment survives exactly
when its lifespan (birth − death in the full filtration) is ``> τ``. This is GUDHI's ToMATo
convention (``merge_threshold``: a cluster survives when ``birth - death > threshold``), so the
partitions agree for the same threshold. ``rule="peaks"`` is the paper's literal test
``f(p_hi) - f(p_lo) <= τ`` (difference of the two maxima); it is not a persistence cut, so only
an explicit τ is accepted with it. Equal f values are ordered by point index (lower index first).
"""
from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from .._numba import njit

from .._args import per_point, user_stacklevel
from ..errors import PcshapeWarning
from . import PersistenceDiagram, Segmentation


@njit(cache=True)
def _find(parent: np.ndarray, i: int) -> int:
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@njit(cache=True)
def _filtration(indptr, indices, f, order, rank, tau, rule):
    """One pass of Algorithm 1. Returns (root per point, is_peak, death value per peak)."""
    n = len(f)
    parent = np.arange(n)
    is_peak = np.zeros(n, dtype=np.bool_)
    death = np.full(n, -np.inf)
    for idx in range(n):
        i = order[idx]
        ri = rank[i]
        best = -1
        best_rank = n
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if rank[j] < ri and rank[j] < best_rank:
                best = j
                best_rank = rank[j]
        if best < 0:
            is_peak[i] = True
            continue
        parent[i] = _find(parent, best)
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if rank[j] >= ri:
                continue
            rj = _find(parent, j)
            root = _find(parent, i)
            if rj == root:
                continue
            if rank[rj] < rank[root]:
                hi, lo = rj, root
            else:
                hi, lo = root, rj
            if rule == 0:
                gap = f[lo] - f[i]
            else:
                gap = f[hi] - f[lo]
            if gap <= tau:
                parent[lo] = hi
                death[lo] = f[i]
    roots = np.empty(n, dtype=np.int64)
    for i in range(n):
        roots[i] = _find(parent, i)
    return roots, is_peak, death


def _order(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(-f, kind="stable")
    rank = np.empty(len(f), dtype=np.int64)
    rank[order] = np.arange(len(f))
    return order.astype(np.int64), rank


def _run(graph: sp.csr_matrix, f: np.ndarray, tau: float, rule: int,
         order: np.ndarray, rank: np.ndarray):
    return _filtration(graph.indptr.astype(np.int64), graph.indices.astype(np.int64), f,
                       order, rank, float(tau), rule)


def _check_tau(tau: Any) -> float:
    """A user's merge threshold: a number >= 0 (``inf`` merges every component into one segment)."""
    try:
        value = float(tau)
    except (TypeError, ValueError):
        raise ValueError(f"tau must be a number >= 0 or 'auto', got {tau!r}") from None
    if not value >= 0:  # negative or NaN
        raise ValueError(f"tau must be a number >= 0 or 'auto', got {tau!r}")
    return value


#: maxima whose lifespan is below this share of their own value are ties, not merges
LEAF_RTOL = 1e-9


def _count_leaves(labels: np.ndarray, diagram: PersistenceDiagram,
                  seg_peaks: np.ndarray) -> np.ndarray:
    """How many maxima make up each segment, the segment's own peak included.

    A maximum counts when it lives longer than ``LEAF_RTOL`` × its value. Where ``f`` is flat
    to within the eigensolver's tolerance (1e-9) a cluster of tied points has several
    "maxima" that differ by round-off (measured on small fragments of a Kinect frame:
    1e-16–1e-15 of their value), and they are one maximum, not a merge.
    """
    life = diagram.lifespans
    # a segment's own peak survived the cut: it counts even when τ sits below the tolerance
    real = (life > LEAF_RTOL * np.abs(diagram.births)) | np.isin(diagram.peaks, seg_peaks)
    return np.bincount(labels[diagram.peaks[real]], minlength=len(seg_peaks)).astype(np.int64)


def persistence_diagram(graph: sp.csr_matrix, f: np.ndarray) -> PersistenceDiagram:
    """The 0-dimensional persistence diagram of the superlevel sets of ``f`` on ``graph``.

    One entry per local maximum, ordered by decreasing birth; ``deaths`` is ``-inf`` for the
    clusters that never merge (one per connected component).
    """
    f = per_point(f, "f")
    graph = _as_graph(graph, len(f))
    order, rank = _order(f)
    _, is_peak, death = _run(graph, f, np.inf, 0, order, rank)
    peaks = order[is_peak[order]]
    return PersistenceDiagram(births=f[peaks], deaths=death[peaks], peaks=peaks)


def _as_graph(graph: Any, n_values: int) -> sp.csr_matrix:
    """A caller's adjacency as a square CSR pattern, symmetrised (with a warning) if it is not.

    The filtration reads each point's neighbour list; a directed graph (a plain kNN list) would
    let a point join a cluster it is not joined from, so the answer would depend on which end of
    an edge was listed.
    """
    try:
        graph = sp.csr_matrix(graph)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"graph must be an (n, n) adjacency matrix (scipy.sparse or array), "
                        f"got {type(graph).__name__}") from exc
    if graph.ndim != 2 or graph.shape[0] != graph.shape[1]:
        raise ValueError(f"graph must be a square (n, n) adjacency matrix, got shape "
                         f"{graph.shape}")
    if graph.shape[0] != n_values:
        raise ValueError(f"f has {n_values} values for a graph of {graph.shape[0]} points")
    # every stored entry is an edge, a stored 0 too (the distance between coinciding points)
    pattern = sp.csr_matrix((np.ones(graph.nnz, dtype=np.int8), graph.indices, graph.indptr),
                            shape=graph.shape)
    pattern.sum_duplicates()
    pattern.data[:] = 1
    if (pattern != pattern.T).nnz:
        warnings.warn("graph is not symmetric: using its symmetrised pattern (an edge where "
                      "either direction has one), as neighbor_graph builds it", PcshapeWarning,
                      stacklevel=user_stacklevel())
        pattern = pattern.maximum(pattern.T).tocsr()
    return pattern


def tau_for_segments(diagram: PersistenceDiagram, n_segments: int) -> tuple[float, int]:
    """The τ that leaves ``n_segments`` clusters: ``(τ, number that actually survive)``.

    The lifespans of the finite diagram points are sorted; τ is the largest lifespan that
    must merge, so the ``n_segments - n_essential`` longer-lived ones survive (``> τ``).
    Fewer survive when lifespans tie at the cut; never fewer than the essential classes.
    When every maximum is kept, τ = 0 (−inf only if some lifespan is exactly 0).
    """
    life = diagram.lifespans
    finite = np.isfinite(diagram.deaths)
    n_ess = int((~finite).sum())
    p = np.sort(life[finite])[::-1]
    m = int(n_segments) - n_ess
    if m <= 0:
        tau = float(p[0]) if len(p) else 0.0
        return tau, n_ess
    if m >= len(p):
        # every maximum survives: τ = 0 does that unless a lifespan is exactly 0 (a tie),
        # which only a negative τ keeps
        return (0.0 if not len(p) or p[-1] > 0 else -np.inf), n_ess + len(p)
    tau = float(p[m])
    return tau, n_ess + int((p > tau).sum())


#: δ of the automatic rule, as a fraction of the largest finite lifespan (chosen on the PSB)
AUTO_FLOOR = 0.01


def auto_segments(diagram: PersistenceDiagram, f: np.ndarray | None = None, *,
                  floor: float = AUTO_FLOOR) -> int:
    """The number of segments at the widest (relative) gap of the sorted lifespans.

    The finite lifespans (birth − death) are sorted decreasingly, ``L_1 >= L_2 >= ... >= L_m``
    with ``L_{m+1} = 0``; the j >= 1 maximising the ratio ``(L_j + δ) / (L_{j+1} + δ)``, with
    ``δ = floor · L_1``, keeps the j clusters that stand out from the rest, plus the never-dying
    ones (one per connected component of the graph): K = n_essential + j. The gap is measured
    on a log scale because lifespans span decades; δ keeps the tiny noise maxima at the bottom
    from making huge ratios among themselves. With no finite lifespan, K = n_essential.
    The never-dying clusters take no part in the gap search: their bars span the whole range of
    f and would always make "one segment" win. Bars shorter than ``LEAF_RTOL`` × max|f| are
    round-off (ties of a flat f) and count as zero: a signature flat to within the
    eigensolver's tolerance, such as the HKS at a t far beyond 1/λ_1, gives one segment per
    component instead of hundreds of round-off maxima. ``f`` is accepted for symmetry and not
    used.
    """
    finite = np.isfinite(diagram.deaths)
    n_ess = int((~finite).sum())
    life = diagram.lifespans[finite]
    # one cut for all bars (not each bar's own birth), so the dropped bars are exactly the
    # shortest ones and the τ that tau_for_segments takes from the full list agrees
    scale = float(np.abs(diagram.births).max()) if len(diagram.births) else 0.0
    life = np.sort(life[life > LEAF_RTOL * scale])[::-1]
    if len(life) == 0:
        return max(n_ess, 1)
    delta = float(floor) * float(life[0])
    if delta <= 0:
        return n_ess + 1
    ratio = (life + delta) / (np.append(life[1:], 0.0) + delta)
    return n_ess + int(np.argmax(ratio)) + 1


def persistence_segmentation(op: Any, f: Any, *, tau: float | str | None = None,
                             n_segments: int | None = None, nu: int = 10,
                             neighbors: Literal["spcl", "knn"] = "spcl",
                             rule: Literal["persistence", "peaks"] = "persistence",
                             graph: sp.spmatrix | None = None) -> Segmentation:
    """Segment a point cloud by the persistence of the maxima of ``f`` (Algorithm 1).

    Parameters
    ----------
    op : LaplaceOperator or None
        The operator whose neighbour graph is used (ignored when ``graph`` is given).
    f : (n,) float
        The signature, e.g. the HKS at one t (paper eq. :eq:`hks:def`).
    tau : float or "auto", optional
        τ: merge threshold (see the module notes for ``<=`` and the rule). ``"auto"``:
        the widest relative gap of the lifespans (:func:`auto_segments`).
    n_segments : int, optional
        K: choose τ from the sorted lifespans so that exactly K segments survive (the
        paper's practice). Give at most one of ``tau`` and ``n_segments``; neither means
        ``tau="auto"``.
    nu : int
        ν, neighbours per point in the graph (paper: 10).
    neighbors : {"spcl", "knn"}
        The ν largest operator affinities of each row, or the ν nearest neighbours.
    rule : {"persistence", "peaks"}
        Merge test: prominence above the saddle (default; persistence/ToMATo) or the
        paper's literal difference of the two maxima.
    graph : (n, n) sparse, optional
        A symmetric adjacency to use instead of building one (only its pattern is read; a
        directed one is symmetrised with a warning).

    Returns
    -------
    Segmentation
        Segments numbered by decreasing peak value; ``diagram`` is the full filtration's
        persistence diagram; ``params["tau"]`` the τ used; ``leaves`` the number of maxima
        merged into each segment (maxima that differ from a neighbour's value only by
        round-off count once).
    """
    if tau is not None and n_segments is not None:
        raise ValueError("give at most one of tau and n_segments")
    if rule not in ("persistence", "peaks"):
        raise ValueError(f"unknown merge rule {rule!r}; choose 'persistence' or 'peaks'")
    f = per_point(f, "f")
    if not np.isfinite(f).all():
        raise ValueError("f has NaN or inf values")
    graph_given = graph is not None
    if graph is None:
        from .._args import expect
        from ..graph import distinct_points, neighbor_graph

        expect(op, "operator", "persistence_segmentation", "op")
        twins = distinct_points(op)
        if twins is not None and len(f) == len(twins.group):
            # coinciding points are one point with its highest value: segment the distinct
            # points and give every member its group's segment
            top, holder = twins.top(f)
            seg = persistence_segmentation(twins.op, top, tau=tau, n_segments=n_segments, nu=nu,
                                           neighbors=neighbors, rule=rule)
            d = seg.diagram
            return replace(seg, labels=seg.labels[twins.group], peak=holder[seg.peak],
                           diagram=PersistenceDiagram(births=d.births, deaths=d.deaths,
                                                      peaks=holder[d.peaks]),
                           params={**seg.params, "duplicates": int(len(twins.group)
                                                                   - len(twins.first))})
        graph = sp.csr_matrix(neighbor_graph(op, nu=nu, kind=neighbors))  # symmetric
        if len(f) != graph.shape[0]:
            raise ValueError(f"f has {len(f)} values for a graph of {graph.shape[0]} points")
    else:
        graph = _as_graph(graph, len(f))
    n = graph.shape[0]
    order, rank = _order(f)
    _, is_peak, death = _run(graph, f, np.inf, 0, order, rank)
    peaks = order[is_peak[order]]
    diagram = PersistenceDiagram(births=f[peaks], deaths=death[peaks], peaks=peaks)

    auto = False
    requested = n_segments
    if rule == "peaks":
        if tau is None or isinstance(tau, str):
            raise ValueError("rule='peaks' needs an explicit numeric tau")
        tau_used = _check_tau(tau)
    else:
        if n_segments is None and (tau is None or (isinstance(tau, str) and tau == "auto")):
            auto = True
            n_segments = auto_segments(diagram, f)
        elif isinstance(tau, str):
            raise ValueError(f"tau must be a number or 'auto', got {tau!r}")
        if n_segments is not None:
            from .._args import count

            n_segments = count(n_segments, "n_segments")
            tau_used, got = tau_for_segments(diagram, int(n_segments))
            if got != int(n_segments) and not auto:
                n_parts = int(np.isinf(diagram.deaths).sum())
                why = (f"the neighbour graph has {n_parts} connected components, each at least "
                       "one segment" if got > n_segments and n_parts > n_segments else
                       f"f has {len(peaks)} local maxima" if got < n_segments and
                       got == len(peaks) else "lifespans tie at the cut")
                warnings.warn(f"{n_segments} segment{'s' * (n_segments != 1)} asked, {got} "
                              f"given: {why}", PcshapeWarning, stacklevel=user_stacklevel())
        else:
            tau_used = _check_tau(tau)
    rule_code = 0 if rule == "persistence" else 1
    roots, _, _ = _run(graph, f, tau_used, rule_code, order, rank)
    seg_peaks = np.unique(roots)
    seg_peaks = seg_peaks[np.argsort(rank[seg_peaks], kind="stable")]
    relabel = np.full(n, -1, dtype=np.int64)
    relabel[seg_peaks] = np.arange(len(seg_peaks))
    labels = relabel[roots]
    leaves = _count_leaves(labels, diagram, seg_peaks)
    params = {"tau": tau_used, "n_segments_requested": requested, "auto": auto, "nu": nu,
              "neighbors": "given" if graph_given else neighbors,
              "rule": rule, "n_maxima": int(len(peaks))}
    return Segmentation(labels=labels, n_segments=int(len(seg_peaks)), peak=seg_peaks.astype(np.int64),
                        peak_value=f[seg_peaks], diagram=diagram, method="persistence",
                        params=params, leaves=leaves)


__all__ = ["persistence_segmentation", "persistence_diagram", "tau_for_segments", "auto_segments",
           "AUTO_FLOOR"]
