"""Segmentation of point clouds: persistence, heat walks, curvature; segment types.

Every method returns a :class:`Segmentation`; :func:`segment` is the whole pipeline in one call.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# sharp-edge defaults of segmentation.curvature, kept in this light module so that
# `pcshape edges --help` shows them without importing numba (1.3-1.6 s against 0.1-0.2 s)
EDGE_ANGLE = 30.0      # degrees: normals that differ by more meet at a sharp edge
EDGE_RADIUS = 2.0      # × spacing: half-width of the flagged band about the crease


@dataclass(frozen=True, eq=False)
class PersistenceDiagram:
    """0-dimensional persistence of a superlevel-set filtration.

    ``births[i]`` and ``deaths[i]`` are the function values at which cluster i appeared
    (its peak) and merged into an older cluster (``-inf`` for clusters that never die);
    ``peaks[i]`` is the index of the point where it was born.
    """

    births: np.ndarray
    deaths: np.ndarray
    peaks: np.ndarray

    @property
    def lifespans(self) -> np.ndarray:
        return self.births - self.deaths


@dataclass(frozen=True, eq=False)
class Segmentation:
    """A segmentation of n points into ``n_segments`` parts.

    Attributes
    ----------
    labels : (n,) int64
        Segment of each point, 0..n_segments-1 (-1: unassigned, e.g. removed outliers).
    n_segments : int
    peak : (n_segments,) int64
        Index of each segment's representative point (its signature maximum, or its
        heat-walk exemplar).
    peak_value : (n_segments,) float64
        The signature value at ``peak`` (what :func:`group_segments` groups by).
    diagram : PersistenceDiagram or None
        The persistence diagram (persistence segmentation).
    method : str
    params : dict
        Parameters that produced it (τ actually used, t, ν, ...).
    leaves : (n_segments,) int64 or None
        Persistence segmentation: how many local maxima (leaf clusters) merged into each
        segment; 1 means the segment never merged (what :func:`remove_small_segments` reads).
    """

    labels: np.ndarray
    n_segments: int
    peak: np.ndarray
    peak_value: np.ndarray
    diagram: PersistenceDiagram | None = None
    method: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    leaves: np.ndarray | None = None

    @property
    def sizes(self) -> np.ndarray:
        """Number of points in each segment."""
        lab = self.labels[self.labels >= 0]
        return np.bincount(lab, minlength=self.n_segments)


@dataclass(frozen=True, eq=False)
class SegmentTypes:
    """Segments grouped into types ("clustering the clusters").

    Attributes
    ----------
    segment_types : (n_segments,) int64
        Type of each segment.
    point_types : (n,) int64
        Type of each point (-1 where the point has no segment).
    n_types : int
        The number of types.
    balance : (n_segments,) float64
        Clustering balance for 1..n_segments types (Jung et al. 2003); ``nan`` where undefined.
    values : (n_segments,) float64 or None
        The value each segment was grouped by (its peak signature value, or the values
        given to :func:`pcshape.group_segments`).
    """

    segment_types: np.ndarray
    point_types: np.ndarray
    n_types: int
    balance: np.ndarray
    values: np.ndarray | None = None


__all__ = ["PersistenceDiagram", "Segmentation", "SegmentTypes"]
