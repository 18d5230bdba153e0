"""Evaluation: the Princeton segmentation benchmark's metrics and retrieval metrics.

``pcshape.evaluate.segmentation`` holds the benchmark metrics (also re-exported here);
``pcshape.evaluate.retrieval`` the retrieval metrics, imported on first use.
"""
from __future__ import annotations

import importlib
from typing import Any

from . import segmentation
from .segmentation import (METRICS, MeshScorer, SegmentationScore, compare, consistency_error, cut_discrepancy,
                           hamming_distance, human_consistency, point_labels_to_faces,
                           rand_index_error, sample_labels_to_faces, score, split_components)


def __getattr__(name: str) -> Any:
    # the retrieval module is optional here: imported lazily, its names re-exported on demand
    if name == "retrieval":
        module = importlib.import_module(".retrieval", __name__)
        globals()["retrieval"] = module
        return module
    try:
        retrieval = importlib.import_module(".retrieval", __name__)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.retrieval":
            raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    if hasattr(retrieval, name):
        return getattr(retrieval, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["segmentation", "retrieval", "METRICS", "MeshScorer", "SegmentationScore", "compare", "score",
           "human_consistency", "cut_discrepancy", "hamming_distance", "rand_index_error",
           "consistency_error", "point_labels_to_faces", "sample_labels_to_faces",
           "split_components"]
