"""PCD (the Point Cloud Library's format): ``DATA ascii``, ``binary`` and ``binary_compressed``.

Header lines (VERSION, FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA)
are checked for consistency, and every size the header implies is checked against the
bytes actually present *before* anything is allocated. Organised clouds (HEIGHT > 1) are read
in row-major pixel order; their NaN pixels are dropped later by :func:`pcshape.read`.

Fields: ``x y z`` -> points; ``normal_x normal_y normal_z`` -> normals; ``rgb``/``rgba``
(packed 0xAARRGGBB, as float or uint) -> colours; padding fields ``_`` are skipped; every
other field (intensity, curvature, label, ...) is kept under its name, a field with
COUNT k > 1 as ``name_0 .. name_{k-1}``.

``binary_compressed`` is PCL's layout: two little-endian uint32 (compressed size,
uncompressed size), then an LZF stream that decompresses to the fields stored one after
another (all points' x, then all y, ...).
"""
from __future__ import annotations

import struct

import numpy as np

from ..errors import InputError
from ._raw import RawCloud, split_columns, unpack_rgb

_KEYWORDS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
             "POINTS", "DATA")
_VALID_SIZES = {"F": (2, 4, 8), "U": (1, 2, 4, 8), "I": (1, 2, 4, 8)}
_KIND = {"F": "f", "U": "u", "I": "i"}
_MAX_HEADER_LINES = 200
# LZF emits at least one byte per 264 output bytes (its longest back-reference is a 3-byte
# token for 264 bytes), so a payload cannot honestly decompress to more than this factor
_LZF_MAX_RATIO = 264 // 3 + 1


def _ints(words: list[str], what: str, path: str) -> list[int]:
    try:
        values = [int(w) for w in words]
    except ValueError:
        raise InputError(f"PCD {what} must be integers, got {' '.join(words)!r}", path) from None
    return values


def _parse_header(blob: bytes, path: str) -> tuple[dict[str, list[str]], int]:
    header: dict[str, list[str]] = {}
    pos = 0
    for _ in range(_MAX_HEADER_LINES):
        end = blob.find(b"\n", pos)
        if end < 0:
            end = len(blob)
        line = blob[pos:end].decode("latin-1").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            if pos > len(blob):
                break
            continue
        words = line.split()
        key = words[0].upper()
        if key not in _KEYWORDS:
            if not line.isascii() or not line.isprintable():
                raise InputError("not a PCD file (binary data where the header should be)", path)
            raise InputError(f"unexpected PCD header line {line[:60]!r}", path)
        header[key] = words[1:]
        if key == "DATA":
            return header, min(pos, len(blob))
        if pos > len(blob):
            break
    raise InputError("PCD header has no DATA line (not a PCD file, or truncated header)", path)


# bytes per value the parse holds besides the file (tracemalloc, 200k-300k points): the
# float64 table, its columns and the points' copy (binary: 16x the file for uint8 fields,
# 6x for float32), plus one bytes object per token for ascii (8.6x for "%.6f" values)
_PEAK_PER_VALUE = {"binary": 24, "binary_compressed": 24, "ascii": 80}


def _layout(header: dict[str, list[str]], path: str) -> tuple:
    """Check the header's fields and counts; return (names, types, counts, n, dtype, data_kind)."""
    names = header.get("FIELDS")
    if not names:
        raise InputError("PCD header has no FIELDS line", path)
    nf = len(names)
    sizes = _ints(header.get("SIZE", []), "SIZE values", path)
    types = [t.upper() for t in header.get("TYPE", [])]
    counts = _ints(header["COUNT"], "COUNT values", path) if "COUNT" in header else [1] * nf
    for key, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != nf:
            raise InputError(f"PCD header has {nf} FIELDS but {len(values)} {key} values", path)
    for name, t, s, c in zip(names, types, sizes, counts):
        if t not in _VALID_SIZES:
            raise InputError(f"unknown PCD field type {t!r} for field {name!r} "
                             "(expected F, U or I)", path)
        if s not in _VALID_SIZES[t]:
            raise InputError(f"PCD field {name!r} has type {t} with unsupported size {s}", path)
        if c < 1:
            raise InputError(f"PCD field {name!r} has COUNT {c}; it must be at least 1", path)
    width = _ints(header["WIDTH"], "WIDTH", path)[0] if header.get("WIDTH") else None
    height = _ints(header["HEIGHT"], "HEIGHT", path)[0] if header.get("HEIGHT") else 1
    if header.get("POINTS"):
        n = _ints(header["POINTS"][:1], "POINTS", path)[0]
    elif width is not None:
        n = width * height
    else:
        raise InputError("PCD header has neither POINTS nor WIDTH", path)
    if n < 0 or (width is not None and width < 0) or height < 0:
        raise InputError("PCD header has a negative point count", path)
    if width is not None and width * height != n:
        raise InputError(f"PCD header: WIDTH x HEIGHT = {width} x {height} = {width * height}"
                         f" but POINTS = {n}", path)
    data_kind = header["DATA"][0].lower() if header["DATA"] else ""

    dtype = np.dtype([(f"f{i}", f"<{_KIND[t]}{s}", (c,) if c > 1 else ())
                      for i, (t, s, c) in enumerate(zip(types, sizes, counts))])
    return names, types, counts, n, dtype, data_kind


def _header_from(head: bytes, size: int, path: str) -> tuple[dict[str, list[str]], int]:
    """The header, from the first bytes (a line cut at the end of ``head`` is left out)."""
    if b"\x00" in head[:64] and not head.lstrip().startswith((b"#", b"VERSION", b"FIELDS")):
        raise InputError("not a PCD file (binary data where the header should be)", path)
    if len(head) < size:
        head = head[:head.rfind(b"\n") + 1]
    return _parse_header(head, path)


def read_pcd(path: str) -> RawCloud:
    from . import HEAD_BYTES, read_whole

    parsed: list = []  # the header and its end, when the head held them

    def head_check(head: bytes, size: int) -> float:
        # the header is in the first bytes: a file that is not PCD, or whose parse is over
        # the memory budget, is refused before the rest is read
        try:
            header, start = _header_from(head, size, path)
        except InputError as exc:
            if len(head) < HEAD_BYTES or "no DATA line" not in exc.reason:
                raise
            return 20.0 * size  # a header longer than the head: judged after the read
        parsed.extend([header, start])
        _, _, counts, n, dtype, kind = _layout(header, path)
        values, body = sum(counts), size - start
        if kind == "binary_compressed":
            body *= _LZF_MAX_RATIO
        per_point = dtype.itemsize if kind != "ascii" else 2 * values  # "0 " per value
        points = min(n, body // max(per_point, 1))
        extra = points * dtype.itemsize if kind == "binary_compressed" else 0
        return size + extra + points * values * _PEAK_PER_VALUE.get(kind, 80)

    blob = read_whole(path, "PCD", head_check, hint="subsample or split it")
    header, start = parsed if parsed else _header_from(blob, len(blob), path)
    names, types, counts, n, dtype, data_kind = _layout(header, path)
    body = memoryview(blob)[start:]
    if data_kind == "ascii":
        table = _read_ascii(bytes(body), n, dtype, path)
    elif data_kind == "binary":
        need = n * dtype.itemsize
        if need > len(body):
            raise InputError(f"truncated: the header promises {n} points ({need} bytes of binary"
                             f" data) but only {len(body)} bytes follow the header", path)
        table = np.frombuffer(body, dtype=dtype, count=n)
    elif data_kind == "binary_compressed":
        table = _read_compressed(body, n, dtype, path)
    else:
        raise InputError(f"unknown PCD DATA encoding {' '.join(header['DATA'])!r} "
                         "(expected ascii, binary or binary_compressed)", path)
    return _columns(table, names, types, counts, path)


def _read_ascii(text: bytes, n: int, dtype: np.dtype, path: str) -> np.ndarray:
    per_point = sum(int(np.prod(dtype[i].shape)) if dtype[i].shape else 1
                    for i in range(len(dtype.names)))
    tokens = text.split()
    if len(tokens) != n * per_point:
        have = len(tokens) / per_point
        if len(tokens) < n * per_point:
            raise InputError(f"truncated: the header promises {n} points but the data holds "
                             f"{have:g} points' worth of values", path)
        raise InputError(f"wrong count: the header promises {n} points but the data holds "
                         f"{have:g} points' worth of values", path)
    try:
        flat = np.array(tokens, dtype=np.float64) if n else np.empty(0)
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise InputError(f"non-numeric value {bad[:40].decode('latin-1')!r} in the PCD data",
                         path) from None
    flat = flat.reshape(n, per_point)
    table = np.zeros(n, dtype=dtype)
    col = 0
    for i, name in enumerate(dtype.names):
        width = int(np.prod(dtype[i].shape)) if dtype[i].shape else 1
        values = flat[:, col:col + width]
        target = dtype[i].base
        if target.kind == "f":
            table[name] = values.reshape(table[name].shape)
        else:
            # integer fields written as text: go through int64 so packed rgb survives exactly
            finite = np.where(np.isfinite(values), values, 0)
            table[name] = finite.astype(np.int64).astype(target).reshape(table[name].shape)
        col += width
    return table


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _read_compressed(body: memoryview, n: int, dtype: np.dtype, path: str) -> np.ndarray:
    import lzf

    if len(body) < 8:
        raise InputError("truncated: binary_compressed data is missing its 8-byte size header",
                         path)
    compressed, uncompressed = struct.unpack("<II", body[:8])
    need = n * dtype.itemsize
    if uncompressed != need:
        raise InputError(f"wrong count: the header promises {n} points ({need} bytes) but the "
                         f"compressed block holds {uncompressed} bytes", path)
    if compressed > len(body) - 8:
        raise InputError(f"truncated: the compressed block should be {compressed} bytes but "
                         f"only {len(body) - 8} are present", path)
    if need == 0:
        return np.zeros(0, dtype=dtype)
    if uncompressed > compressed * _LZF_MAX_RATIO + 16:
        raise InputError(f"corrupt compressed data: {compressed} bytes cannot decompress to "
                         f"{uncompressed}", path)
    try:
        raw = lzf.decompress(bytes(body[8:8 + compressed]), uncompressed + 1)
    except Exception as exc:  # noqa: BLE001 - the C decoder reports corruption as ValueError
        raise InputError(f"corrupt LZF-compressed data ({' '.join(str(exc).split())})",
                         path) from None
    if raw is None or len(raw) != uncompressed:
        got = "more" if raw is None else len(raw)
        raise InputError(f"corrupt LZF-compressed data: decompressed to {got} bytes, expected "
                         f"{uncompressed}", path)
    # fields are stored one after another (structure of arrays)
    table = np.zeros(n, dtype=dtype)
    offset = 0
    for i, name in enumerate(dtype.names):
        field = dtype[i]
        nbytes = n * field.itemsize
        table[name] = np.frombuffer(raw, dtype=field.base, count=n * (field.itemsize
                                    // field.base.itemsize), offset=offset
                                    ).reshape(table[name].shape)
        offset += nbytes
    return table


def _columns(table: np.ndarray, names: list[str], types: list[str], counts: list[int],
             path: str) -> RawCloud:
    columns: dict[str, np.ndarray] = {}
    colors = None
    alpha = None
    for i, (name, t, c) in enumerate(zip(names, types, counts)):
        values = table[f"f{i}"]
        if name == "_":
            continue
        if name.lower() in ("rgb", "rgba") and c == 1 and values.dtype.itemsize == 4:
            colors, a = unpack_rgb(values)
            if name.lower() == "rgba":
                alpha = a
            continue
        if c == 1:
            key = name
            while key in columns:
                key += "_"
            columns[key] = np.ascontiguousarray(values)
        else:
            for j in range(c):
                columns[f"{name}_{j}"] = np.ascontiguousarray(values[:, j])
    raw = split_columns(columns, path)
    if colors is not None and raw.colors is None:
        raw.colors = colors
    if alpha is not None:
        raw.fields.setdefault("alpha", alpha)
    return raw
