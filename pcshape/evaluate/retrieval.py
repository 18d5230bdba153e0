"""Retrieval metrics from a distance matrix and class labels (Shilane et al. 2004's PSB set).

Every shape is used as a query against all the others (itself excluded); a result is
*relevant* when it has the query's class. With ``C`` the size of the query's class and
``R = C - 1`` the number of relevant shapes:

* nearest neighbour — the closest result is relevant;
* first tier — the fraction of the R relevant shapes among the first R results;
* second tier — the same among the first 2R results (so at most 1, reached when all R are in);
* E-measure — the F1 of precision and recall over the first 32 results (SHREC's convention,
  ``E = 2 / (1/P + 1/R)``; 0 when none of the 32 is relevant);
* DCG — discounted cumulative gain ``G_1 + Σ_{i≥2} G_i / log2(i)`` of the ranked list,
  normalised by the ideal list's (all R relevant first), so 1 is perfect;
* top-5 hit rate — at least one of the five closest results is relevant (the paper's figure,
  after Dey et al. 2010).

Every figure is the mean over queries; queries whose class has no other member (R = 0) are
left out (they have no right answer). Ties in distance are broken by index, i.e. a stable
sort of each row.
"""
from __future__ import annotations

import sys
import types
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

E_MEASURE_RESULTS = 32
HIT_RATE_RESULTS = 5


@dataclass(frozen=True)
class RetrievalScores:
    """Mean retrieval scores over the queries (see the module docstring for definitions).

    Attributes
    ----------
    nearest_neighbor, first_tier, second_tier, e_measure, dcg, top5_hit_rate : float
        Each in [0, 1], the mean over the queries.
    n_queries : int
        Queries whose class has at least one other member.
    """

    nearest_neighbor: float
    first_tier: float
    second_tier: float
    e_measure: float
    dcg: float
    top5_hit_rate: float
    n_queries: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def retrieval(distance_matrix: Any, labels: Sequence[Any]) -> RetrievalScores:
    """Retrieval scores of a square distance matrix (row = query) under the class ``labels``.

    Parameters
    ----------
    distance_matrix : (n, n) array
        ``distance_matrix[i, j]``: distance from query i to shape j (need not be symmetric;
        the diagonal is ignored).
    labels : (n,) sequence
        Class of each shape (any hashable values). ``None`` or ``""`` is an unknown class (an
        unlabelled shape in a :class:`~pcshape.ShapeIndex`): such a shape still competes in
        every ranking, but it is no query and no query's match.

    Returns
    -------
    RetrievalScores
        The mean of each figure over the queries whose class has another member.
    """
    if labels is None or isinstance(labels, (str, bytes)) or not hasattr(labels, "__iter__"):
        # None died in "'NoneType' object is not iterable"
        raise TypeError(f"labels must be a sequence of class labels, one per shape, got "
                        f"{type(labels).__name__}")
    try:
        d = np.asarray(distance_matrix, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("distance_matrix must be a square array of numbers") from None
    labels = list(labels)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"distance_matrix must be square, got shape {d.shape}")
    n = d.shape[0]
    if len(labels) != n:
        raise ValueError(f"labels must have one entry per shape ({n}), got {len(labels)}")
    if n < 2:
        raise ValueError("retrieval needs at least 2 shapes")
    if np.isnan(d).any():
        raise ValueError("distance_matrix contains NaN")
    # classes numbered in order of first appearance (np.unique cannot sort None beside str);
    # unknown classes get their own negative codes, so they match nothing, themselves included
    classes: dict[Any, int] = {}
    codes = np.array([-1 - i if _unknown(lab) else classes.setdefault(lab, len(classes))
                      for i, lab in enumerate(labels)], dtype=np.int64)
    d = d.copy()
    np.fill_diagonal(d, np.inf)
    order = np.argsort(d, axis=1, kind="stable")[:, : n - 1]  # itself (inf) is last
    relevant = codes[order] == codes[:, None]  # (n, n-1), ranked
    known = codes >= 0
    class_size = np.where(known, np.bincount(np.where(known, codes, 0),
                                             weights=known)[np.maximum(codes, 0)], 1)
    r = class_size.astype(np.int64) - 1
    use = r > 0
    if not use.any():
        raise ValueError("no class has two or more members: retrieval is undefined")
    relevant, r = relevant[use], r[use]
    ranks = np.arange(1, n)  # 1-based ranks of the n-1 results
    hits = np.cumsum(relevant, axis=1)
    rows = np.arange(len(r))
    nn = relevant[:, 0].astype(float)
    first = hits[rows, r - 1] / r
    second = hits[rows, np.minimum(2 * r, n - 1) - 1] / r
    m = min(E_MEASURE_RESULTS, n - 1)
    found = hits[:, m - 1].astype(float)
    precision, recall = found / m, found / r
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(found > 0, 2 * precision * recall / (precision + recall), 0.0)
    discount = np.where(ranks == 1, 1.0, 1.0 / np.log2(np.maximum(ranks, 2)))
    dcg = (relevant * discount).sum(axis=1)
    ideal = np.cumsum(discount)[r - 1]
    hit5 = relevant[:, : min(HIT_RATE_RESULTS, n - 1)].any(axis=1).astype(float)
    return RetrievalScores(nearest_neighbor=float(nn.mean()), first_tier=float(first.mean()),
                           second_tier=float(second.mean()), e_measure=float(e.mean()),
                           dcg=float((dcg / ideal).mean()), top5_hit_rate=float(hit5.mean()),
                           n_queries=int(use.sum()))


__all__ = ["RetrievalScores", "retrieval"]


class _CallableModule(types.ModuleType):
    """Lets ``pcshape.evaluate.retrieval(d, labels)`` call :func:`retrieval`.

    Importing a submodule binds it as an attribute of its package, so the name
    ``pcshape.evaluate.retrieval`` is this module whatever the package exports; making the
    module callable keeps both ``pcshape.evaluate.retrieval(...)`` and
    ``from pcshape.evaluate.retrieval import retrieval`` working.
    """

    def __call__(self, distance_matrix: Any, labels: Sequence[Any]) -> RetrievalScores:
        return retrieval(distance_matrix, labels)


sys.modules[__name__].__class__ = _CallableModule


def _unknown(label: Any) -> bool:
    return label is None or (isinstance(label, str) and label == "") or (
        isinstance(label, float) and np.isnan(label))
