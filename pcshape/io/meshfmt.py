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


# the parse's peak per byte of file and per line (tracemalloc, 200k-300k lines): OFF 17x for
# "%.6f" vertices, 48x for "1 2 3" lines; OBJ 17x, 42x for short face lines
_PEAK_PER_BYTE, _PEAK_PER_LINE = 10.0, 340.0


def _lines(path: str, fmt: str) -> list[str]:
    from . import read_whole, text_head_check

    # NULs in the first bytes (binary data, a sparse file) and a parse over the memory budget
    # are refused before the file is read whole
    blob = read_whole(path, fmt, text_head_check(
        _PEAK_PER_BYTE, _PEAK_PER_LINE, f"not a text {fmt} file (it contains NUL bytes)"))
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
_OBJ_V = re.compile(r"^[ \t]*v[ \t]+([^\n#]*)", re.MULTILINE)
_OBJ_VN = re.compile(r"^[ \t]*vn[ \t]+([^\n#]*)", re.MULTILINE)
_OBJ_F = re.compile(r"^[ \t]*f[ \t]+([^\n#]*)", re.MULTILINE)
_OBJ_SLASH = re.compile(r"/\S*")


def read_obj(path: str) -> RawCloud:
    """Wavefront OBJ: ``v x y z [r g b]``, ``f a b c ...`` (``a/t/n`` forms, negative indices).

    ``vn`` normals are used only for a cloud without faces that has one per vertex.
    Negative face indices count back from the last vertex of the file.
    """
    text = "\n".join(_lines(path, "OBJ"))
    vstr = _OBJ_V.findall(text)
    if not vstr:
        raise InputError("OBJ file has no vertices ('v' lines)", path)
    nv = len(vstr)
    words = " ".join(vstr).split()
    if len(words) != 3 * nv:  # some lines carry colours (or too few values): go line by line
        rows = [v.split() for v in vstr]
        short = next((k for k, r in enumerate(rows) if len(r) < 3), None)
        if short is not None:
            raise InputError(f"OBJ vertex {short + 1} has {len(rows[short])} values; x y z are "
                             "needed", path)
        words = [w for r in rows for w in r[:3]]
    points = _floats(words, path, "OBJ vertices").reshape(nv, 3)
    faces = None
    fstr = _OBJ_F.findall(text)
    if fstr:
        fstr = [_OBJ_SLASH.sub("", f) for f in fstr] if "/" in text else fstr
        rows = [f.split() for f in fstr]
        lengths = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
        if lengths.min() < 3:
            k = int(np.argmin(lengths))
            raise InputError(f"OBJ face {k + 1} has {int(lengths[k])} vertices; at least 3 are "
                             "needed", path)
        try:
            if (lengths == 3).all():
                idx = np.array([w for r in rows for w in r], dtype=np.int64).reshape(-1, 3)
            else:
                idx = [np.array(r, dtype=np.int64) for r in rows]
        except ValueError:
            raise InputError("OBJ face lines hold non-integer vertex indices", path) from None
        # OBJ indices are 1-based; negative ones count back from the last vertex
        if isinstance(idx, np.ndarray):
            faces = np.where(idx < 0, nv + idx, idx - 1)
        else:
            faces = triangulate([np.where(r < 0, nv + r, r - 1).tolist() for r in idx])
        faces = check_faces(faces, nv, path)
    vn = None
    if faces is None:
        nstr = _OBJ_VN.findall(text)
        if len(nstr) == nv:
            vn = _floats(" ".join(nstr).split(), path, "OBJ normals")
            vn = vn.reshape(nv, 3) if vn.size == 3 * nv else None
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
    raw = _merge(data["corners"].reshape(-1, 3).astype(np.float64), path)
    raw.coord_dtype = np.dtype(np.float32)  # binary STL is float32 only
    return raw


def _stl_ascii(path: str) -> RawCloud:
    words = []
    ended = False
    for line in _lines(path, "STL"):
        s = line.strip()
        if s.startswith("endsolid"):
            ended = True
        if s.startswith("vertex"):
            parts = s.split()
            if len(parts) != 4:
                raise InputError(f"malformed STL vertex line {s[:60]!r}", path)
            words.extend(parts[1:])
    if len(words) % 9:
        raise InputError("STL file has a triangle with fewer than 3 vertices (truncated?)", path)
    if not ended:  # an ascii STL closes with endsolid: without it the file was cut short
        raise InputError("truncated: the ascii STL has no 'endsolid' line", path)
    corners = _floats(words, path, "STL vertices").reshape(-1, 3)
    return _merge(corners, path)
