"""pcshape: shape analysis of 3D point clouds, directly, without meshing.

The pipeline (see ``docs/design.md``)::

    read -> PointCloud -> spcl / pcdl / laplacian -> LaplaceOperator
         -> eigensystem -> Eigensystem -> hks / wks / gps / heat_kernel
         -> persistence_segmentation / heat_walk / curvature_segmentation -> Segmentation
         -> group_segments -> SegmentTypes;  feature_vector -> ShapeIndex

Public names are imported lazily so that ``import pcshape`` and the command line
start fast; ``from pcshape import spcl`` works as usual.
"""
from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it (relative to this package)
_EXPORTS: dict[str, str] = {
    # errors
    "InputError": ".errors",
    "MissingDependency": ".errors",
    "PcshapeWarning": ".errors",
    "MemoryBudgetError": ".errors",
    # clouds and input/output
    "PointCloud": ".cloud",
    "check_points": ".cloud",
    "Subsample": ".cloud",
    "read": ".io",
    "read_mesh": ".io",
    "sample_mesh": ".io.mesh",
    "MeshSample": ".io.mesh",
    "datasets": ".datasets",
    # operators
    "LaplaceOperator": ".operator",
    "laplacian": ".operator",
    "spcl": ".operator.spcl",
    "pcdl": ".operator.pcdl",
    "robust_laplacian": ".operator.robust",
    # spectrum and signatures
    "Eigensystem": ".spectrum",
    "eigensystem": ".spectrum",
    "hks": ".signatures",
    "hks_times": ".signatures",
    "heat_kernel": ".signatures",
    "heat_kernel_rows": ".signatures",
    "wks": ".signatures",
    "gps": ".signatures",
    # graphs
    "neighbor_graph": ".graph",
    "ring_neighborhoods": ".graph",
    "local_maxima": ".graph",
    # segmentation
    "Segmentation": ".segmentation",
    "SegmentTypes": ".segmentation",
    "segment": ".segmentation.pipeline",
    "persistence_segmentation": ".segmentation.persistence",
    "group_segments": ".segmentation.types",
    "remove_small_segments": ".segmentation.outliers",
    "heat_walk": ".segmentation.heatwalk",
    "curvature_segmentation": ".segmentation.curvature",
    "sharp_edges": ".segmentation.curvature",
    # similarity
    "FeatureVector": ".similarity",
    "feature_vector": ".similarity",
    "shape_distance": ".similarity",
    "ShapeIndex": ".similarity",
    "shapedna": ".similarity",
    "hks_histogram": ".similarity",
    "d2_distribution": ".similarity",
    # evaluation and pictures (modules)
    "evaluate": ".evaluate",
    "plot": ".plot",
    "write_viewer": ".viewer",
}

# names exported as the module itself rather than an attribute of it
_MODULE_EXPORTS = {"datasets", "evaluate", "plot"}

__all__ = sorted(_EXPORTS) + ["__version__"]


# the subpackages and modules, so that ``pcshape.solvers.cholmod_blas()`` works after a plain
# ``import pcshape`` as it would after ``import pcshape.solvers``
_SUBMODULES = {"batch", "cli", "cloud", "errors", "graph", "io", "memory", "operator",
               "segmentation", "signatures", "similarity", "solver_kernels", "solvers",
               "spectrum", "viewer"}


def __getattr__(name: str) -> Any:
    module_name = _EXPORTS.get(name)
    if module_name is None and name in _SUBMODULES:
        return importlib.import_module("." + name, __name__)
    if module_name is None:
        raise AttributeError(f"module 'pcshape' has no attribute {name!r}")
    module = importlib.import_module(module_name, __name__)
    value = module if name in _MODULE_EXPORTS else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
