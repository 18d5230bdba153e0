"""Clustering the clusters: group segments into types (paper, "Clustering Segments by Type").

Each segment is represented by one value — by default its peak signature value, which carries
the local and global geometry of the part — and the segments are grouped by the
0-dimensional Vietoris–Rips filtration of those values. On a line, single linkage with K
groups simply cuts the K − 1 widest gaps between consecutive sorted values.

The number of types
-------------------
``n_types="auto"`` takes the minimum of Jung et al.'s (2003) clustering balance

    ε(K) = α Λ(K) + (1 − α) Γ(K),   α = 1/2,

with Λ the intra-type error Σ_s (v_s − c_{type(s)})² over segments and Γ the inter-type error
Σ_k (c_k − c̄)² over type centroids c_k (c̄ the mean of all segment values). Every segment
counts once, whatever its size (a segment is one sample of a "kind of part"), and Γ is not
weighted by type size — with size weights Λ + Γ would be constant and have no minimum. With
α = 1/2 (Jung et al.'s balanced choice) ε(1) = ε(n_segments) = Λ(1)/2; ties go to fewer types,
and the minimum of ε is the maximum of Jung et al.'s clustering gain Σ_k (n_k − 1)(c_k − c̄)².
The price of this weighting: splitting a type costs Γ about the squared distance of its
centroid from c̄, so the type holding most segments (near c̄) is split as soon as its values
show an inner gap — why the eight corners of ``datasets.ball_and_cube`` are not reliably one
type; no α or size weighting fixes that (measured: docs/segmentation.md).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .._args import expect
from . import Segmentation, SegmentTypes
from .persistence import LEAF_RTOL


def _gap_order(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values sorted decreasingly (their order) and the gaps between them, widest first.

    Equal gaps: the one between higher values first (deterministic)."""
    order = np.argsort(-values, kind="stable")
    sorted_v = values[order]
    gaps = sorted_v[:-1] - sorted_v[1:]
    return order, np.argsort(-gaps, kind="stable")


def _single_linkage_1d(values: np.ndarray, k: int) -> np.ndarray:
    """Types of ``values`` after cutting the ``k - 1`` widest gaps; type 0 holds the largest."""
    m = len(values)
    order, cuts = _gap_order(values)
    step = np.zeros(m, dtype=np.int64)
    step[cuts[: k - 1] + 1] = 1
    types = np.empty(m, dtype=np.int64)
    types[order] = np.cumsum(step)
    return types


def clustering_balance(values: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """ε(K) for K = 1..m single-linkage groupings of ``values`` (see the module notes).

    The cuts are added widest gap first; each splits one type in two, so Λ and Γ are
    updated from prefix sums of the sorted values: O(m log m) for all K together.
    """
    import bisect

    v = np.asarray(values, dtype=np.float64)
    m = len(v)
    out = np.full(m, np.nan)
    if m == 0:
        return out
    order, cuts = _gap_order(v)
    x = v[order] - v.mean()  # centred: sums of squares without cancellation
    s1 = np.concatenate([[0.0], np.cumsum(x)])
    s2 = np.concatenate([[0.0], np.cumsum(x * x)])

    def sse(lo: int, hi: int) -> float:  # within-type squared error of sorted[lo:hi]
        return float(s2[hi] - s2[lo] - (s1[hi] - s1[lo]) ** 2 / (hi - lo))

    def offset(lo: int, hi: int) -> float:  # (c_k - c̄)² of that type
        return float(((s1[hi] - s1[lo]) / (hi - lo)) ** 2)

    intra, inter = sse(0, m), offset(0, m)
    out[0] = alpha * intra + (1.0 - alpha) * inter
    bounds = [0, m]  # sorted type boundaries in the sorted values
    for k, c in enumerate(cuts.tolist(), start=2):
        at = bisect.bisect_right(bounds, c + 1)
        lo, hi = bounds[at - 1], bounds[at]
        intra += sse(lo, c + 1) + sse(c + 1, hi) - sse(lo, hi)
        inter += offset(lo, c + 1) + offset(c + 1, hi) - offset(lo, hi)
        bounds.insert(at, c + 1)
        out[k - 1] = alpha * max(intra, 0.0) + (1.0 - alpha) * inter
    return out


def group_segments(seg: Segmentation, values: Any = None, n_types: int | str | None = None,
                   *, alpha: float = 0.5) -> SegmentTypes:
    """Group the segments of ``seg`` into types by single linkage on one value per segment.

    Parameters
    ----------
    seg : Segmentation
    values : (n_segments,) float, optional
        One value per segment; default ``seg.peak_value`` (the peak signature value).
    n_types : int, "auto" or None
        Number of types; ``"auto"`` or None: the minimum of the clustering balance.
    alpha : float
        α of the clustering balance (Jung et al.'s balanced 1/2).

    Returns
    -------
    SegmentTypes
        Type 0 holds the segments of highest value; ``balance[K-1]`` is ε(K).
    """
    from .._args import is_real, segment_labels

    expect(seg, "segmentation", "group_segments", "seg")
    labels = segment_labels(seg, "group_segments")
    # alpha='0.5' died in "'<=' not supported between 'float' and 'str'", values='abc' in
    # NumPy's "could not convert", complex values lost their imaginary part
    if not is_real(alpha) or not 0.0 <= alpha <= 1.0:  # NaN fails too
        raise ValueError(f"alpha must be a number between 0 and 1, got {alpha!r}")
    alpha = float(alpha)  # a float32 alpha made the whole balance float32 (NumPy 2)
    raw = np.asarray(seg.peak_value if values is None else values)
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"values must be one real number per segment, got {raw.dtype} values")
    v = raw.astype(np.float64).ravel()
    m = int(seg.n_segments)
    if len(v) != m:
        raise ValueError(f"values has {len(v)} entries for {m} segments")
    if m == 0:
        raise ValueError("the segmentation has no segments")
    if not np.isfinite(v).all():
        raise ValueError("values has NaN or inf entries")
    balance = clustering_balance(v, alpha)
    if n_types is None or (isinstance(n_types, str) and n_types == "auto"):
        k = _auto_count(v, balance)
    elif isinstance(n_types, str):
        raise ValueError(f"n_types must be an integer or 'auto', got {n_types!r}")
    else:
        from .._args import count

        k = count(n_types, "n_types")
        if not 1 <= k <= m:
            raise ValueError(f"n_types must be in 1..{m} (the number of segments), got {n_types}")
    segment_types = _single_linkage_1d(v, k)
    point_types = np.where(labels >= 0, segment_types[np.maximum(labels, 0)], -1)
    return SegmentTypes(segment_types=segment_types, point_types=point_types.astype(np.int64),
                        n_types=k, balance=balance, values=v)


#: balances within this fraction of ε(1) of the minimum tie: the segmentation's own
#: round-off rule for maxima
BALANCE_RTOL = LEAF_RTOL

#: segment values that all agree to this fraction of their size are one type: round-off
#: (the HKS of one cloud in another row order agrees to 1e-13). A spread measured against
#: the size is not offset invariant, so it must stay far below any real spread: at 1e-9,
#: values [0, 1, 0, 1] + 1.7e9 were one type
VALUES_RTOL = 1e-12


def _auto_count(values: np.ndarray, balance: np.ndarray) -> int:
    """The number of types at the balance's minimum, round-off counted as a tie (which goes
    to fewer types). Exact ties alone went to fewer types, so 1e-15 decided: the four
    symmetric corners of a 50 × 50 grid (equal to 2e-15) gave 2 types, the same grid with its
    rows permuted 3, and peak values [1, 1 + 1e-15, 1 + 2e-15, 1 + 3e-15] gave 2 where
    [1, 1, 1, 1] gave 1. Values equal to round-off (:data:`VALUES_RTOL`) are one type."""
    if np.ptp(values) <= VALUES_RTOL * float(np.abs(values).max()):
        return 1
    best = float(balance.min())
    # ε(1) = Λ(1)/2, half the values' total scatter: the scale every ε(K) is measured on
    near = balance <= best + BALANCE_RTOL * float(balance[0])
    return int(np.flatnonzero(near)[0]) + 1


__all__ = ["group_segments", "clustering_balance"]
