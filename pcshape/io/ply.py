"""PLY (ascii and binary), via plyfile: point clouds, or meshes (their vertices and faces).

The header is checked against the file's size before plyfile allocates anything, so a
header promising 10^12 vertices fails at once instead of asking for terabytes.

plyfile reads list properties (faces) row by row in Python: 5 s (binary) and 19 s (ascii)
for the 86,482 faces of armadillo. Two fast paths avoid that for the common layouts:
binary files whose faces are all triangles are memory-mapped (plyfile's ``known_list_len``,
which verifies every length), and ascii files holding just ``vertex`` (scalar properties)
and ``face`` (one list of a fixed length) are tokenised with NumPy. Anything else, and any
file the fast path cannot parse, goes through plyfile's general reader, whose errors are
the ones reported.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ._raw import RawCloud, check_faces, split_columns, triangulate

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
          "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
          "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
          "float64": "f8"}
_MAX_HEADER = 1 << 20
_FACE_LISTS = ("vertex_indices", "vertex_index")


@dataclass
class _Element:
    name: str
    count: int
    # (name, numpy type) for scalars; (name, (count type, value type)) for lists
    props: list[tuple[str, object]] = field(default_factory=list)


@dataclass
class _Header:
    fmt: str
    elements: list[_Element]
    body_start: int


def _parse_header(path: str) -> _Header:
    """Magic, end_header, and element counts the body can hold: cheap checks before reading."""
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
    elements: list[_Element] = []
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
            elements.append(_Element(words[1], count))
        elif words[0] == "property" and elements:
            if len(words) >= 5 and words[1] == "list":
                types, name = words[2:4], words[4]
            elif len(words) >= 3:
                types, name = words[1:2], words[2]
            else:
                raise InputError(f"bad PLY header line {' '.join(words)!r}", path)
            unknown = [t for t in types if t not in _TYPES]
            if unknown:
                # it was reported as a truncated body, from the byte count of a type unknown
                raise InputError(f"PLY property {name!r} has an unknown type {unknown[0]!r} "
                                 f"(known: {', '.join(sorted(set(_TYPES)))})", path)
            found = tuple(_TYPES[t] for t in types)
            elements[-1].props.append((name, found if len(found) == 2 else found[0]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unknown PLY format {fmt!r}", path)
    need = 0
    for el in elements:
        if fmt == "ascii":
            per = 2 * len(el.props)  # a digit and a separator per value, at least
        else:
            per = sum(np.dtype((t[0] if isinstance(t, tuple) else t) or "u1").itemsize
                      for _, t in el.props)
        need += el.count * per
    if fmt == "ascii":
        need = max(0, need - 1)  # the last value needs no separator
    if need > body:
        desc = ", ".join(f"{el.count} {el.name!r} elements" for el in elements)
        raise InputError(f"truncated: the header promises {desc}, which needs at least "
                         f"{need} bytes, but only {max(body, 0)} follow the header", path)
    if not any(el.name == "vertex" for el in elements):
        raise InputError("PLY file has no 'vertex' element", path)
    return _Header(fmt, elements, body_start)


def read_ply(path: str) -> RawCloud:
    """Read a PLY file's vertices (x, y, z; normals nx..; colours red..; other properties)."""
    header = _parse_header(path)
    fast = _fast_ascii(path, header) if header.fmt == "ascii" else None
    if fast is not None:
        columns, faces = fast
        n = len(next(iter(columns.values()))) if columns else 0
    else:
        columns, faces, n = _plyfile(path, header)
    if faces is not None:
        faces = check_faces(faces, n, path)
    return split_columns(columns, path, faces=faces)


def _plyfile(path: str, header: _Header):
    from plyfile import PlyData, PlyElementParseError

    known = {}
    face_el = next((el for el in header.elements if el.name == "face"), None)
    if header.fmt != "ascii" and face_el is not None:
        lists = [name for name, t in face_el.props if isinstance(t, tuple)]
        if lists and all(name in _FACE_LISTS for name in lists):
            known = {"face": {name: 3 for name in lists}}
    try:
        ply = PlyData.read(path, known_list_len=known)
    except PlyElementParseError as exc:
        if not known or "unexpected list length" not in str(exc):
            raise
        ply = PlyData.read(path)  # polygons other than triangles: the general reader
    vertex = ply["vertex"]
    data = vertex.data
    columns: dict[str, np.ndarray] = {}
    for prop in vertex.properties:
        values = data[prop.name]
        if values.dtype == object or values.ndim != 1:  # per-vertex lists: not scalars
            continue
        columns[prop.name] = np.array(values)  # a copy: detach from the memory map
    faces = None
    if "face" in ply and ply["face"].count:
        faces = _faces(ply["face"], path)
    return columns, faces, len(data)


def _faces(element, path: str) -> np.ndarray:
    names = [p.name for p in element.properties]
    key = next((k for k in _FACE_LISTS if k in names), None)
    if key is None:
        raise InputError("PLY 'face' element has no vertex_indices list", path)
    lists = element.data[key]
    if len(lists) == 0:
        return np.empty((0, 3), np.int64)
    if lists.dtype != object:  # memory-mapped triangles: already an (m, 3) array
        return np.array(lists, dtype=np.int64).reshape(len(lists), -1)
    lengths = np.fromiter((len(f) for f in lists), dtype=np.int64, count=len(lists))
    if (lengths == lengths[0]).all():
        return triangulate(np.stack(lists).astype(np.int64))
    return triangulate([list(f) for f in lists])


def _fast_ascii(path: str, header: _Header):
    """Vertex (scalars) + optional face (one fixed-length list), tokenised with NumPy.

    Returns None whenever the layout is anything else or the data do not parse cleanly:
    the general reader then handles the file and reports what is wrong.
    """
    els = header.elements
    if not els or els[0].name != "vertex" or len(els) > 2:
        return None
    vertex = els[0]
    if any(isinstance(t, tuple) or t is None for _, t in vertex.props):
        return None
    face = els[1] if len(els) == 2 else None
    if face is not None and (face.name != "face" or len(face.props) != 1
                             or not isinstance(face.props[0][1], tuple)):
        return None
    with open(path, "rb") as fh:
        fh.seek(header.body_start)
        lines = [ln for ln in fh.read().split(b"\n") if ln.strip()]
    nv, nprop = vertex.count, len(vertex.props)
    nf = face.count if face is not None else 0
    if len(lines) < nv + nf:
        return None
    if len(lines) > nv + nf:  # the header's counts are wrong: the file cannot be trusted
        desc = f"{nv} vertices" + (f" and {nf} faces" if face is not None else "")
        raise InputError(f"the header promises {desc} ({nv + nf} lines) but {len(lines)} "
                         f"non-empty lines follow it", path)
    try:
        tokens = b" ".join(lines[:nv]).split()
        if len(tokens) != nv * nprop:
            return None
        table = np.array(tokens, dtype=np.float64).reshape(nv, nprop)
        faces = None
        if face is not None and nf:
            rows = lines[nv:nv + nf]
            k = int(rows[0].split()[0])
            tokens = b" ".join(rows).split()
            if k < 3 or len(tokens) != nf * (k + 1):
                return None
            arr = np.array(tokens, dtype=np.int64).reshape(nf, k + 1)
            if not (arr[:, 0] == k).all():
                return None
            faces = triangulate(arr[:, 1:])
    except (ValueError, IndexError, OverflowError):
        return None
    columns = {}
    for j, (name, t) in enumerate(vertex.props):
        values = table[:, j]
        if np.dtype(t).kind in "iu":
            if not np.all(np.isfinite(values)) or not np.all(values == np.rint(values)):
                return None
            info = np.iinfo(np.dtype(t))
            if values.size and (values.min() < info.min or values.max() > info.max):
                return None
        columns[name] = values.astype(t)
    return columns, faces
