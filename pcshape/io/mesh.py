"""Triangle meshes, and point clouds sampled from them.

A :class:`Mesh` is what benchmark code needs (vertices and triangles, in the file's order);
:func:`sample_mesh` turns one into a cloud, remembering the face each sample came from so a
segmentation of the cloud can be scored per face.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..cloud import PointCloud
from ..errors import InputError


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices : (nv, 3) float64
    faces : (nf, 3) int64
        Vertex indices of each triangle (polygons in the file are split into fans, in order).
    source : str or None
        The file it was read from.
    normals : (nv, 3) float64 or None
        Vertex normals stored in the file, if any.
    """

    vertices: np.ndarray
    faces: np.ndarray
    source: str | None = None
    normals: np.ndarray | None = None

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(np.asarray(self.vertices, dtype=np.float64))
        f = np.asarray(self.faces)
        if f.dtype.kind not in "iub" and f.size:
            # float faces were truncated (1.7 -> vertex 1); whole floats (from a text file)
            # are vertex indices all the same
            with np.errstate(invalid="ignore"):
                whole = f.dtype.kind == "f" and bool(np.all(np.isfinite(f) & (f == np.round(f))))
            if not whole:
                what = f"{f.dtype} values"
                if f.dtype.kind == "f":
                    flat = f.ravel()
                    what += f" such as {flat[~(np.isfinite(flat) & (flat == np.round(flat)))][0]}"
                raise InputError(f"mesh faces must be integer vertex indices, got {what}",
                                 self.source)
        f = np.ascontiguousarray(f.astype(np.int64, copy=False))
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"mesh vertices must have shape (n, 3), got {v.shape}", self.source)
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"mesh faces must have shape (m, 3), got {f.shape}", self.source)
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise InputError("mesh faces refer to vertices that do not exist", self.source)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def face_areas(self) -> np.ndarray:
        """(nf,) triangle areas."""
        return 0.5 * np.linalg.norm(self._cross(), axis=1)

    def face_normals(self) -> np.ndarray:
        """(nf,) unit normals by the right-hand rule (zero for degenerate triangles)."""
        c = self._cross()
        norm = np.linalg.norm(c, axis=1, keepdims=True)
        return np.divide(c, norm, out=np.zeros_like(c), where=norm > 0)

    def _cross(self) -> np.ndarray:
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        return np.cross(b - a, c - a)

    def to_cloud(self) -> PointCloud:
        """The vertices as a point cloud."""
        return PointCloud(self.vertices, normals=self.normals, source=self.source)


class MeshSample(NamedTuple):
    """A cloud sampled from a mesh, and for area sampling the face of each point.

    Attributes
    ----------
    cloud : PointCloud
        The sampled points.
    face_index : (n,) int64 array or None
        The face each point was drawn from (area sampling), else None.
    """

    cloud: PointCloud
    face_index: np.ndarray | None


def _as_mesh(mesh_or_path: Any) -> Mesh:
    if isinstance(mesh_or_path, Mesh):
        return mesh_or_path
    if isinstance(mesh_or_path, (str, bytes, os.PathLike)):  # read_mesh decodes bytes
        from . import read_mesh

        return read_mesh(mesh_or_path)
    if hasattr(mesh_or_path, "vertices") and hasattr(mesh_or_path, "faces"):  # e.g. trimesh
        return Mesh(np.asarray(mesh_or_path.vertices), np.asarray(mesh_or_path.faces))
    raise TypeError(f"expected a Mesh, a path or an object with vertices and faces, "
                    f"got {type(mesh_or_path).__name__}")


def sample_mesh(mesh_or_path: Any, n: int | None = None, method: str = "area",
                seed: int | None = 0) -> MeshSample:
    """Sample a point cloud from a triangle mesh.

    Parameters
    ----------
    mesh_or_path : Mesh, path, or any object with ``vertices`` and ``faces``
    n : int or None
        Number of points (an integer ≥ 1, or a whole float). For ``"area"``, ``None``
        (the default) draws as many points as the mesh has vertices. For ``"vertices"``,
        ``None`` (or ``n >= n_vertices``) gives all vertices in file order; a smaller ``n``
        picks a seeded random subset (kept in file order), whose vertex ids are in
        ``cloud.fields["vertex"]``.
    method : {"area", "vertices"}
        ``"area"``: points uniform over the surface — a face is drawn with probability
        proportional to its area, then a point uniformly inside it (barycentric
        coordinates ``(1-√u, √u(1-v), √u·v)``). ``"vertices"``: the mesh's vertices.
    seed : int or None
        Seed for NumPy's ``default_rng`` (an integer ≥ 0, or None); the same seed gives the
        same points.

    Returns
    -------
    MeshSample
        ``(cloud, face_index)``: ``face_index`` (n,) int64 is the face each point lies in
        (``None`` for vertices). Area samples carry the face normals as ``cloud.normals``.
    """
    from .._args import is_real
    from .._args import seed as checked_seed

    if n is not None:
        # '300' was coerced, a list or a dict died in float(); bools are no counts
        if not is_real(n) or not np.isfinite(n) or int(n) != n:
            raise ValueError(f"n must be an integer number of points or None, got {n!r}")
        n = int(n)
    seed = checked_seed(seed)
    if not isinstance(method, str) or method not in ("area", "vertices"):
        raise ValueError(f"method must be 'area' or 'vertices', got {method!r}")
    mesh = _as_mesh(mesh_or_path)
    rng = np.random.default_rng(seed)
    if method == "vertices":
        nv = mesh.n_vertices
        if n is None or n >= nv:
            return MeshSample(PointCloud(mesh.vertices, normals=mesh.normals, source=mesh.source,
                                         fields={"vertex": np.arange(nv)}), None)
        if n < 1:
            raise ValueError(f"n must be positive, got {n}")
        pick = np.sort(rng.choice(nv, size=n, replace=False))
        normals = None if mesh.normals is None else mesh.normals[pick]
        return MeshSample(PointCloud(mesh.vertices[pick], normals=normals, source=mesh.source,
                                     fields={"vertex": pick}), None)
    if n is None:  # the default: as many samples as the mesh has vertices
        n = mesh.n_vertices
    if n < 1:
        raise ValueError(f"area sampling needs a positive number of points n, got {n}")
    from ..memory import check_budget

    # points, normals, the draws and the face index: about ten doubles per sample
    check_budget(80.0 * n, f"{n} area samples", hint="ask for fewer points")
    areas = mesh.face_areas()
    total = float(areas.sum())
    if not np.isfinite(total) or total <= 0:
        raise InputError("the mesh has zero surface area; cannot sample it", mesh.source)
    cdf = np.cumsum(areas)
    face = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
    face = np.minimum(face, len(areas) - 1)
    # searchsorted can land on a zero-area face only at its exact boundary; step past them
    zero = areas[face] <= 0
    if zero.any():
        nonzero = np.flatnonzero(areas > 0)
        face[zero] = nonzero[np.searchsorted(nonzero, face[zero]).clip(max=len(nonzero) - 1)]
    u, v = rng.random(n), rng.random(n)
    su = np.sqrt(u)
    tri = mesh.vertices[mesh.faces[face]]
    points = ((1 - su)[:, None] * tri[:, 0] + (su * (1 - v))[:, None] * tri[:, 1]
              + (su * v)[:, None] * tri[:, 2])
    normals = mesh.face_normals()[face]
    return MeshSample(PointCloud(points, normals=normals, source=mesh.source), face)
