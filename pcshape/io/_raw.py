"""What a reader hands back, and the naming rules shared by all readers."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError

# per-point column names recognised as normals / colours, in x, y, z (r, g, b) order
NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"),
                ("normalx", "normaly", "normalz"), ("n_x", "n_y", "n_z"))
COLOR_NAMES = (("red", "green", "blue"), ("r", "g", "b"),
               ("diffuse_red", "diffuse_green", "diffuse_blue"))
POINT_NAMES = (("x", "y", "z"),)


def text_path(path: Any) -> str:
    """``path`` (str, bytes or path-like) as ``str``: what every reader and writer keys its
    extension on. A bytes path (``b"pc.ply"``, what ``os.listdir(b".")`` gives) was read as
    "unknown file extension b'.ply'", its ``.ply`` compared with the str keys."""
    return os.fsdecode(os.fspath(path))


@dataclass
class RawCloud:
    """Plain arrays from a reader, before the shared checks.

    ``points`` may still hold NaN/inf rows; every other array has one row per point.
    ``faces`` is an ``(m, 3)`` int64 triangle array for mesh formats, else None.

    Attributes
    ----------
    points : (n, 3) float array
    normals : (n, 3) float array or None
    colors : (n, 3) array or None
    fields : dict of str to (n,) arrays
        Other per-point properties of the file, by name.
    faces : (m, 3) int64 array or None
    coord_dtype : numpy dtype or None
        The type the file stores the coordinates in (float32 for most scanners' PLY and
        PCD files, and binary STL), for the storage-resolution check of
        :func:`pcshape.read`; float64 or None where the file holds decimal text.
    coord_step : (3,) array or None
        Decimal text only: per axis, the place of the last digit written at the largest
        |coordinate| (the text's resolution), for the same check.
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    faces: np.ndarray | None = None
    coord_dtype: np.dtype | None = None
    coord_step: np.ndarray | None = None


def _find_triple(columns: dict[str, np.ndarray], options) -> tuple[str, str, str] | None:
    lower = {name.lower(): name for name in columns}
    for triple in options:
        if all(t in lower for t in triple):
            return tuple(lower[t] for t in triple)  # type: ignore[return-value]
    return None


def to_uint8_colors(values: np.ndarray) -> np.ndarray:
    """Colour channels as uint8: integers 0..255 kept, floats in [0, 1] scaled by 255."""
    arr = np.asarray(values)
    if arr.dtype == np.uint8:
        return arr
    arr = arr.astype(np.float64)
    finite = arr[np.isfinite(arr)]
    if finite.size and finite.max() <= 1.0 and not np.issubdtype(np.asarray(values).dtype,
                                                                  np.integer):
        arr = arr * 255.0
    return np.clip(np.nan_to_num(np.rint(arr)), 0, 255).astype(np.uint8)


def split_columns(columns: dict[str, np.ndarray], path: str, *, faces=None) -> RawCloud:
    """Sort named per-point columns into points, normals, colours and other fields.

    Matching of ``x``/``nx``/``red``... is case-insensitive; every column not used for
    points, normals or colours is kept as a field under its own name.
    """
    xyz = _find_triple(columns, POINT_NAMES)
    if xyz is None:
        names = " ".join(columns) or "none"
        raise InputError(f"no x, y, z coordinates among the per-point properties ({names})", path)
    points = np.column_stack([np.asarray(columns[c], dtype=np.float64) for c in xyz])
    used = set(xyz)
    normals = None
    nxyz = _find_triple(columns, NORMAL_NAMES)
    if nxyz is not None:
        normals = np.column_stack([np.asarray(columns[c], dtype=np.float64) for c in nxyz])
        used |= set(nxyz)
    colors = None
    rgb = _find_triple(columns, COLOR_NAMES)
    if rgb is not None:
        colors = to_uint8_colors(np.column_stack([columns[c] for c in rgb]))
        used |= set(rgb)
    fields = {name: np.asarray(v) for name, v in columns.items() if name not in used}
    stored = np.result_type(*(np.asarray(columns[c]).dtype for c in xyz))
    return RawCloud(points, normals, colors, fields, faces, coord_dtype=stored)


def unpack_rgb(packed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PCL's packed colour (a float32 or uint32 holding 0xAARRGGBB) -> ((n, 3) uint8, alpha)."""
    arr = np.ascontiguousarray(packed)
    if arr.dtype.kind == "f":
        bits = arr.astype(np.float32).view(np.uint32)
    else:
        bits = arr.astype(np.uint64).astype(np.uint32)
    rgb = np.column_stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255]).astype(np.uint8)
    return rgb, ((bits >> 24) & 255).astype(np.uint8)


def triangulate(polygons: list[list[int]] | np.ndarray) -> np.ndarray:
    """Split polygons (index lists) into triangles by fans about their first vertex."""
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2:
        if polygons.shape[1] == 3:
            return polygons.astype(np.int64, copy=False)
        k = polygons.shape[1]
        if k < 3:
            return np.empty((0, 3), np.int64)
        # keep each polygon's triangles together, in the file's polygon order
        tris = np.stack([polygons[:, [0, j, j + 1]] for j in range(1, k - 1)], axis=1)
        return tris.reshape(-1, 3).astype(np.int64)
    out = []
    for poly in polygons:
        for j in range(1, len(poly) - 1):
            out.append((poly[0], poly[j], poly[j + 1]))
    return np.asarray(out, dtype=np.int64).reshape(-1, 3)


def check_faces(faces: np.ndarray, n_vertices: int, path: str) -> np.ndarray:
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= n_vertices):
        bad = faces[(faces < 0) | (faces >= n_vertices)][0]
        raise InputError(f"face refers to vertex {int(bad)}, but there are only {n_vertices} "
                         "vertices", path)
    return faces
