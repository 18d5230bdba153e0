"""Outlier removal by segment size (paper, section on the CERTH range scans).

"We remove the outlier points ... by discarding the points belonging to non-merged segments of
a given model that contain fewer than 1% of the total model points": a true disjoint part is
kept when it is large or when it grew by merging, while small unconnected patches (background,
turntable, alignment errors) go.
"""
from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from .._args import expect, user_stacklevel
from . import Segmentation


def remove_small_segments(seg: Segmentation, min_fraction: float = 0.01
                          ) -> tuple[np.ndarray, Segmentation]:
    """Drop the points of never-merged segments holding under ``min_fraction`` of the points.

    A segment "never merged" when a single local maximum makes it up
    (``seg.leaves == 1``); for segmentations without that record (heat walk, curvature)
    every segment counts as never merged, i.e. small segments are dropped by size alone.

    Parameters
    ----------
    seg : Segmentation
        Any segmentation (persistence, heat walk, curvature).
    min_fraction : float
        Size threshold as a share of all n points, in [0, 1); default 0.01, the paper's 1 %.
        A never-merged segment with fewer than ``min_fraction · n`` points is dropped.

    Returns
    -------
    keep : (n,) bool
        The points that stay (points already unassigned, label −1, stay unassigned and are
        not kept).
    cleaned : Segmentation
        Same points; dropped points get label −1, the remaining segments are renumbered
        0..K'−1 in their old order, with their peaks, values and leaf counts. The fields of
        ``params`` that name or count segments follow the new numbering:

        - ``"dissipator"`` (heat walk): the dissipator's new id, or None when it was dropped,
          and then ``"dissipator_removed": True`` (None alone still means none formed);
        - ``"n_accumulators"`` (heat walk): the accumulator regions kept;
        - ``"types"`` (from ``segment(..., types=...)``): regrouped on the kept segments with
          the same request, ``params["types_requested"]`` (``"auto"`` chooses the count anew
          on the kept segments' balance; a count above K' is clamped with a
          :class:`PcshapeWarning`), so dropped points get type −1. Types that record no request
          (set by hand), or no segment left, cannot be regrouped: the entry is removed and
          ``params["types_dropped"]`` says why.

        ``params`` also gets ``outliers_removed`` (points dropped) and
        ``outlier_min_fraction``; records of the method's own run (``n_walk_regions``,
        ``n_maxima``, the persistence ``diagram``) describe it before the removal. ``cleaned``
        shares no array with ``seg`` (its ``diagram`` and ``params`` are copies).
    """
    from .._args import is_real, segment_labels

    expect(seg, "segmentation", "remove_small_segments", "seg")
    labels = segment_labels(seg, "remove_small_segments")
    for name in ("peak", "peak_value") + (("leaves",) if seg.leaves is not None else ()):
        if np.size(getattr(seg, name)) != seg.n_segments:  # they are indexed per segment
            raise ValueError(f"remove_small_segments: seg has {np.size(getattr(seg, name))} "
                             f"{name} entries for {seg.n_segments} segments")
    # min_fraction='0.01' or None died in "'<=' not supported between 'int' and 'str'"
    if not is_real(min_fraction) or not 0 <= min_fraction < 1:  # NaN fails too
        raise ValueError(f"min_fraction must be a share of the points in [0, 1), got "
                         f"{min_fraction!r}")
    min_fraction = float(min_fraction)
    n = len(labels)
    sizes = seg.sizes
    never_merged = (np.ones(seg.n_segments, dtype=bool) if seg.leaves is None
                    else np.asarray(seg.leaves) <= 1)
    drop = never_merged & (sizes < min_fraction * n)
    keep_seg = ~drop
    if seg.n_segments and drop.all():
        import warnings

        from ..errors import PcshapeWarning

        # the result is what was asked, but it is easily taken for a segmentation
        warnings.warn(f"min_fraction={min_fraction:g} drops every segment: each of the "
                      f"{seg.n_segments} never merged and holds under {min_fraction * n:g} of "
                      f"the {n} points, so no point keeps a label", PcshapeWarning,
                      stacklevel=user_stacklevel())
    new_id = np.full(seg.n_segments, -1, dtype=np.int64)
    new_id[keep_seg] = np.arange(int(keep_seg.sum()))
    new_labels = np.where(labels >= 0, new_id[np.maximum(labels, 0)], -1)
    # a copy all the way down: dict(seg.params) left cleaned sharing seg's arrays (its
    # SegmentTypes), as replace() did seg.diagram's births, deaths and peaks
    params = copy.deepcopy(seg.params)
    params.update(outliers_removed=int((new_labels < 0).sum() - (labels < 0).sum()),
                  outlier_min_fraction=min_fraction)
    _renumber_dissipator(params, new_id)
    cleaned = replace(seg, labels=new_labels, n_segments=int(keep_seg.sum()),
                      peak=np.asarray(seg.peak)[keep_seg],
                      peak_value=np.asarray(seg.peak_value)[keep_seg],
                      leaves=None if seg.leaves is None else np.asarray(seg.leaves)[keep_seg],
                      diagram=copy.deepcopy(seg.diagram), params=params)
    if "types" in params:  # set in place: they are grouped on cleaned itself
        _regroup_types(cleaned)
    return new_labels >= 0, cleaned


def _renumber_dissipator(params: dict, new_id: np.ndarray) -> None:
    """The heat walk's ``dissipator`` and ``n_accumulators`` in the new numbering (torus(2000),
    k = 60: 17 segments became 11 and ``dissipator`` still said 16, its points now label 10)."""
    old = params.get("dissipator")
    known = old is not None and 0 <= int(old) < len(new_id)
    if known:
        new = int(new_id[int(old)])
        params["dissipator"] = new if new >= 0 else None
        if new < 0:  # None alone reads as "no dissipator formed"
            params["dissipator_removed"] = True
    if "n_accumulators" in params:
        kept = new_id >= 0
        if known:
            kept[int(old)] = False
        params["n_accumulators"] = int(kept.sum())


def _regroup_types(cleaned: Segmentation) -> None:
    """``params["types"]`` grouped anew on ``cleaned``'s segments (its old one had an entry for
    every old segment and gave dropped points their old type), or removed with the reason."""
    params = cleaned.params
    requested = params.get("types_requested")
    if cleaned.n_segments == 0:
        why = "no segment is left to group"
    elif requested is None:
        why = ("params['types'] records no request (segment(..., types=...) stores one in "
               "params['types_requested']); call group_segments(cleaned) again")
    else:
        from .pipeline import group_types

        # stacklevel: the warning points at remove_small_segments' caller
        params["types"] = group_types(cleaned, requested, stacklevel=3)
        params.pop("types_dropped", None)
        return
    del params["types"]
    params["types_dropped"] = f"remove_small_segments: {why}"


__all__ = ["remove_small_segments"]
