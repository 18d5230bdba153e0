"""Mesh formats read by hand: OFF, OBJ (v/f lines) and STL (binary and ascii).

Own parsers rather than trimesh's so that vertex order is exactly the file's (per-face and
per-vertex ground-truth labels index into it) and every malformation gets a precise message.
Counts in a header are compared with the lines actually present before anything is
allocated. STL stores each triangle's corners separately; identical corners are merged so
that the cloud has each vertex once.
"""
from __future__ import annotations

import os
import re
import struct

import numpy as np

from ..errors import InputError
from ._raw import RawCloud, check_faces, triangulate


def _lines(path: str, fmt: str) -> list[str]:
    with open(path, "rb") as fh:
        blob = fh.read()
    if b"\x00" in blob:
        raise InputError(f"not a text {fmt} file (it contains NUL bytes)", path)
    try:
        text = blob.decode("utf-8")
    except UnicodeDecodeError:
        text = blob.decode("latin-1")
    return text.splitlines()


def _floats(words: list[str], path: str, where: str) -> np.ndarray:
    try:
        return np.array(words, dtype=np.float64)
    except ValueError:
        bad = next(w for w in words if not _isfloat(w))
        raise InputError(f"{where}: non-numeric value {bad[:40]!r}", path) from None


def _isfloat(w: str) -> bool:
    try:
        float(w)
    except ValueError:
        return False
    return True


# ------------------------------------------------------------------------------------ OFF
def read_off(path: str) -> RawCloud:
    """OFF / COFF / NOFF / CNOFF: counts line, vertex lines (x y z [...]), face lines."""
    raw_lines = _lines(path, "OFF")
    lines = []
    for line in raw_lines:
        s = line.split("#", 1)[0].strip()
        if s:
            lines.append(s)
    if not lines:
        raise InputError("OFF file has no content", path)
    first = lines[0]
    match = re.match(r"^([A-Za-z]*?)OFF(?=\s|$)(.*)$", first, re.IGNORECASE)
    if match is None or first[:1].isdigit():
        raise InputError(f"not an OFF file (first line is {first[:40]!r}, expected 'OFF')", path)
    keyword, rest = match.group(1), match.group(2).strip()
    has_normals = "N" in keyword.upper()
    pos = 1
    if rest:
        counts_words = rest.split()
    else:
        if len(lines) < 2:
            raise InputError("truncated: OFF file ends before its counts line", path)
        counts_words = lines[1].split()
        pos = 2
    try:
        counts = [int(w) for w in counts_words[:3]]
    except ValueError:
        raise InputError(f"OFF counts line {' '.join(counts_words)[:60]!r} is not integers",
                         path) from None
    if len(counts) < 2:
        raise InputError("OFF counts line needs the numbers of vertices and faces", path)
    nv, nf = counts[0], counts[1]
    if nv < 0 or nf < 0:
        raise InputError(f"OFF counts are negative ({nv} vertices, {nf} faces)", path)
    have = len(lines) - pos
    if have < nv + nf:
        raise InputError(f"truncated: the header promises {nv} vertices and {nf} faces but "
                         f"only {have} data lines follow", path)
    vlines = lines[pos:pos + nv]
    flines = lines[pos + nv:pos + nv + nf]
    # fast path: all vertex lines the same width
    rows = [ln.split() for ln in vlines]
    widths = {len(r) for r in rows}
    if widths and min(widths) < 3:
        k = next(i for i, r in enumerate(rows) if len(r) < 3)
        raise InputError(f"OFF vertex {k} has {len(rows[k])} values; x y z are needed", path)
    if len(widths) == 1:
        table = _floats([w for r in rows for w in r], path, "OFF vertices").reshape(nv, -1)
    else:
        table = _floats([w for r in rows for w in r[:3]], path, "OFF vertices").reshape(nv, 3)
    points = table[:, :3]
    normals = table[:, 3:6] if has_normals and table.shape[1] >= 6 else None
    faces = _off_faces(flines, nv, path)
    return RawCloud(np.ascontiguousarray(points), normals, None, {}, faces)


def _off_faces(flines: list[str], nv: int, path: str) -> np.ndarray:
    if not flines:
        return np.empty((0, 3), np.int64)
    rows = [ln.split() for ln in flines]
    try:
        if all(len(r) >= 4 and r[0] == "3" for r in rows):
            faces = np.array([r[1:4] for r in rows], dtype=np.int64)
        else:
            polys = []
            for k, r in enumerate(rows):
                m = int(r[0])
                if m < 3 or len(r) < m + 1:
                    raise InputError(f"OFF face {k} is malformed ({' '.join(r)[:60]!r})", path)
                polys.append([int(w) for w in r[1:m + 1]])
            faces = triangulate(polys)
    except ValueError:
        raise InputError("OFF face lines hold non-integer vertex indices", path) from None
    return check_faces(faces, nv, path)


# ------------------------------------------------------------------------------------ OBJ
def read_obj(path: str) -> RawCloud:
    """Wavefront OBJ: ``v x y z [r g b]``, ``vn`` (ignored unless one per vertex) and ``f``."""
    verts: list[list[str]] = []
    normals: list[list[str]] = []
    polys: list[list[str]] = []
    for k, line in enumerate(_lines(path, "OBJ")):
        s = line.strip()
        if not s or s[0] == "#":
            continue
        words = s.split()
        tag = words[0]
        if tag == "v":
            if len(words) < 4:
                raise InputError(f"line {k + 1}: a vertex needs x y z", path)
            verts.append(words[1:4])
        elif tag == "vn":
            normals.append(words[1:4])
        elif tag == "f":
            if len(words) < 4:
                raise InputError(f"line {k + 1}: a face needs at least 3 vertices", path)
            polys.append([w.split("/")[0] for w in words[1:]])
    if not verts:
        raise InputError("OBJ file has no vertices ('v' lines)", path)
    nv = len(verts)
    points = _floats([w for v in verts for w in v], path, "OBJ vertices").reshape(nv, 3)
    faces = None
    if polys:
        try:
            idx = [[int(w) for w in p] for p in polys]
        except ValueError:
            raise InputError("OBJ face lines hold non-integer vertex indices", path) from None
        # OBJ indices are 1-based; negative ones count back from the last vertex so far
        if all(len(p) == 3 for p in idx):
            arr = np.array(idx, dtype=np.int64)
            arr = np.where(arr < 0, nv + arr, arr - 1)
            faces = arr
        else:
            faces = triangulate([[i - 1 if i > 0 else nv + i for i in p] for p in idx])
        faces = check_faces(faces, nv, path)
    vn = None
    if len(normals) == nv and not polys:
        vn = _floats([w for v in normals for w in v], path, "OBJ normals").reshape(nv, 3)
    return RawCloud(points, vn, None, {}, faces)


# ------------------------------------------------------------------------------------ STL
def read_stl(path: str) -> RawCloud:
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        head = fh.read(84)
    if len(head) >= 84:
        (count,) = struct.unpack("<I", head[80:84])
        if 84 + 50 * count == size:
            return _stl_binary(path, count)
    if head.lstrip().lower().startswith(b"solid"):
        return _stl_ascii(path)
    if len(head) < 84:
        raise InputError("truncated: an STL file needs at least 84 bytes", path)
    raise InputError(f"binary STL header promises {count} triangles ({84 + 50 * count} bytes) "
                     f"but the file has {size} bytes", path)


def _merge(corners: np.ndarray, path: str) -> RawCloud:
    if len(corners) == 0:
        raise InputError("STL file has no triangles", path)
    uniq, inverse = np.unique(corners, axis=0, return_inverse=True)
    # np.unique sorts; renumber vertices by first appearance to keep the file's order
    first = np.full(len(uniq), len(corners), dtype=np.int64)
    np.minimum.at(first, inverse.ravel(), np.arange(len(corners)))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    faces = rank[inverse.ravel()].reshape(-1, 3)
    return RawCloud(np.ascontiguousarray(uniq[order]), None, None, {}, faces)


def _stl_binary(path: str, count: int) -> RawCloud:
    dtype = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
    data = np.fromfile(path, dtype=dtype, count=count, offset=84)
    return _merge(data["corners"].reshape(-1, 3).astype(np.float64), path)


def _stl_ascii(path: str) -> RawCloud:
    words = []
    for line in _lines(path, "STL"):
        s = line.strip()
        if s.startswith("vertex"):
            parts = s.split()
            if len(parts) != 4:
                raise InputError(f"malformed STL vertex line {s[:60]!r}", path)
            words.extend(parts[1:])
    if len(words) % 9:
        raise InputError("STL file has a triangle with fewer than 3 vertices (truncated?)", path)
    corners = _floats(words, path, "STL vertices").reshape(-1, 3)
    return _merge(corners, path)
