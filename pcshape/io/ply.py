"""PLY (ascii and binary), via plyfile: point clouds, or meshes (their vertices and faces).

The header is checked against the file's size before plyfile allocates anything, so a
header promising 10^12 vertices fails at once instead of asking for terabytes.
"""
from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ._raw import RawCloud, check_faces, split_columns, triangulate

_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2,
          "ushort": 2, "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4,
          "float": 4, "float32": 4, "double": 8, "float64": 8}
_MAX_HEADER = 1 << 20


def _check_header(path: str) -> None:
    """Cheap sanity checks: magic, end_header, and element counts the body can hold."""
    with open(path, "rb") as fh:
        head = fh.read(_MAX_HEADER)
    if not head.startswith(b"ply"):
        raise InputError("not a PLY file (it does not start with 'ply')", path)
    end = head.find(b"end_header")
    if end < 0:
        raise InputError("PLY header has no 'end_header' line (truncated or not PLY)", path)
    body_start = head.find(b"\n", end)
    body_start = len(head) if body_start < 0 else body_start + 1
    body = os.path.getsize(path) - body_start
    fmt = None
    elements: list[tuple[str, int, int]] = []  # (name, count, minimal bytes per row)
    for raw_line in head[:end].split(b"\n"):
        words = raw_line.decode("ascii", errors="replace").split()
        if not words:
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3:
                raise InputError(f"bad PLY header line {' '.join(words)!r}", path)
            try:
                count = int(words[2])
            except ValueError:
                raise InputError(f"PLY element {words[1]!r} has a non-integer count "
                                 f"{words[2]!r}", path) from None
            if count < 0:
                raise InputError(f"PLY element {words[1]!r} has a negative count {count}", path)
            elements.append((words[1], count, 0))
        elif words[0] == "property" and elements:
            name, count, size = elements[-1]
            if len(words) >= 5 and words[1] == "list":
                per = _SIZES.get(words[2], 1) if fmt != "ascii" else 2
            elif len(words) >= 3:
                per = _SIZES.get(words[1], 1) if fmt != "ascii" else 2
            else:
                raise InputError(f"bad PLY header line {' '.join(words)!r}", path)
            elements[-1] = (name, count, size + per)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unknown PLY format {fmt!r}", path)
    need = sum(count * size for _, count, size in elements)
    if fmt == "ascii":
        need = max(0, need - 1)  # the last value needs no separator
    if need > body:
        desc = ", ".join(f"{count} {name!r} elements" for name, count, _ in elements)
        raise InputError(f"truncated: the header promises {desc}, which needs at least "
                         f"{need} bytes, but only {max(body, 0)} follow the header", path)
    if not any(name == "vertex" for name, _, _ in elements):
        raise InputError("PLY file has no 'vertex' element", path)


def read_ply(path: str) -> RawCloud:
    """Read a PLY file's vertices (x, y, z; normals nx..; colours red..; other properties)."""
    from plyfile import PlyData

    _check_header(path)
    ply = PlyData.read(path)
    vertex = ply["vertex"]
    data = vertex.data
    columns: dict[str, np.ndarray] = {}
    for prop in vertex.properties:
        values = data[prop.name]
        if values.dtype == object:  # list properties per vertex (rare): not per-point scalars
            continue
        columns[prop.name] = np.asarray(values)
    faces = None
    if "face" in ply and ply["face"].count:
        faces = _faces(ply["face"], len(data), path)
    return split_columns(columns, path, faces=faces)


def _faces(element, n_vertices: int, path: str) -> np.ndarray:
    names = [p.name for p in element.properties]
    key = next((k for k in ("vertex_indices", "vertex_index") if k in names), None)
    if key is None:
        raise InputError("PLY 'face' element has no vertex_indices list", path)
    lists = element.data[key]
    if len(lists) == 0:
        return np.empty((0, 3), np.int64)
    lengths = np.fromiter((len(f) for f in lists), dtype=np.int64, count=len(lists))
    if (lengths == lengths[0]).all():
        faces = triangulate(np.stack(lists).astype(np.int64))
    else:
        faces = triangulate([list(f) for f in lists])
    return check_faces(faces, n_vertices, path)
