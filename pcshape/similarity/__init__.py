"""Shape similarity: descriptors, their distances, and a shape database (:class:`ShapeIndex`).

See ``docs/similarity.md``.
"""
from __future__ import annotations

from .descriptors import (D2, FEATURE_VECTOR, HKS_HISTOGRAM, KINDS, SHAPEDNA, Descriptor,
                          FeatureVector, d2_distance, d2_distribution, descriptor_distance,
                          distance_function, feature_vector, hks_histogram,
                          hks_histogram_distance, shape_distance, shapedna, shapedna_distance)
from .index import QueryResult, ShapeIndex
from .pipeline import DEFAULT_BUILD, build_params, describe, load_shape

__all__ = ["DEFAULT_BUILD", "QueryResult", "ShapeIndex", "build_params", "describe", "load_shape", "D2", "FEATURE_VECTOR", "HKS_HISTOGRAM", "KINDS", "SHAPEDNA", "Descriptor",
           "FeatureVector", "d2_distance", "d2_distribution", "descriptor_distance",
           "distance_function", "feature_vector", "hks_histogram", "hks_histogram_distance",
           "shape_distance", "shapedna", "shapedna_distance"]
