"""Outlier removal by segment size (paper, section on the CERTH range scans).

"We remove the outlier points ... by discarding the points belonging to non-merged segments of
a given model that contain fewer than 1% of the total model points": a true disjoint part is
kept when it is large or when it grew by merging, while small unconnected patches (background,
turntable, alignment errors) go.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .._args import expect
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
        0..K'−1 in their old order, with their peaks, values and leaf counts.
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
                      f"the {n} points, so no point keeps a label", PcshapeWarning, stacklevel=2)
    new_id = np.full(seg.n_segments, -1, dtype=np.int64)
    new_id[keep_seg] = np.arange(int(keep_seg.sum()))
    new_labels = np.where(labels >= 0, new_id[np.maximum(labels, 0)], -1)
    params = dict(seg.params)
    params.update(outliers_removed=int((new_labels < 0).sum() - (labels < 0).sum()),
                  outlier_min_fraction=min_fraction)
    cleaned = replace(seg, labels=new_labels, n_segments=int(keep_seg.sum()),
                      peak=np.asarray(seg.peak)[keep_seg],
                      peak_value=np.asarray(seg.peak_value)[keep_seg],
                      leaves=None if seg.leaves is None else np.asarray(seg.leaves)[keep_seg],
                      params=params)
    return new_labels >= 0, cleaned


__all__ = ["remove_small_segments"]
