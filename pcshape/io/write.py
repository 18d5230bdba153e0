"""Writing clouds: binary PLY, ``.xyz`` text and ``.npy``, always atomically.

Per-point values come from the cloud (normals, colours, fields) and from keyword
arguments (``hks_0=array, labels=array, colors=(n, 3) uint8``); keyword arguments win on
a name clash. A value of shape ``(n, k)`` is written as ``name_0 .. name_{k-1}``, except
``colors``/``colours`` of shape ``(n, 3)``, which become the colour channels.
"""
from __future__ import annotations

import os
import re
from typing import Any

import numpy as np

from ..cloud import PointCloud
from ..errors import InputError
from ._raw import text_path
from .atomic import atomic_write

_COLOR_KEYS = ("colors", "colours", "color", "colour", "rgb")
_NAME_OK = re.compile(r"[^A-Za-z0-9_.+-]")  # PLY names: no whitespace; keep hks_t0.1, hks_t1e-05


def _columns(cloud: PointCloud, extra: dict[str, Any]) -> tuple[dict[str, np.ndarray],
                                                               np.ndarray | None]:
    n = len(cloud.points)
    colors = cloud.colors
    merged: dict[str, Any] = dict(cloud.fields)
    merged.update(extra)
    out: dict[str, np.ndarray] = {}
    for key, value in merged.items():
        arr = np.asarray(value)
        if arr.ndim == 0 or len(arr) != n:
            raise ValueError(f"per-point field {key!r} has {arr.shape[0] if arr.ndim else 0} "
                             f"rows for {n} points")
        if key.lower() in _COLOR_KEYS and arr.ndim == 2 and arr.shape[1] in (3, 4):
            colors = arr[:, :3]
            continue
        name = _NAME_OK.sub("_", key) or "field"
        if arr.dtype == bool:
            arr = arr.astype(np.uint8)
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"per-point field {key!r} has non-numeric dtype {arr.dtype}")
        if arr.ndim == 1:
            out[name] = arr
        else:
            flat = arr.reshape(n, -1)
            for j in range(flat.shape[1]):
                out[f"{name}_{j}"] = flat[:, j]
    if colors is not None:
        c = np.asarray(colors)
        if c.dtype != np.uint8:
            from ._raw import to_uint8_colors

            c = to_uint8_colors(c)
        colors = c
    return out, colors


def _ply_type(arr: np.ndarray) -> str:
    if arr.dtype.kind == "f":
        return "f8" if arr.dtype.itemsize > 4 else "f4"
    lo, hi = (int(arr.min()), int(arr.max())) if len(arr) else (0, 0)
    if arr.dtype.kind == "u" and hi <= 255:
        return "u1"
    if lo >= -(2**31) and hi < 2**31:
        return "i4"
    if lo >= 0 and hi < 2**32:
        return "u4"
    return "f8"  # PLY has no 64-bit integers


def write_cloud(path: str | bytes | os.PathLike, cloud: Any, **per_point_fields: Any) -> None:
    """Write ``cloud`` and extra per-point fields to ``path`` (format by extension).

    Parameters
    ----------
    path : str, bytes or path-like
        ``.ply`` (binary little-endian: x y z as double, normals nx ny nz, colours as
        red green blue uchar, every field as a scalar property typed by its values),
        ``.xyz``/``.txt`` (a ``# x y z ...`` header comment naming the columns, one point per
        line, floats in their shortest exact form), or ``.npy`` (an ``(n, 3)`` float64 array
        when there is nothing but points, else a structured array with named fields).
    cloud : PointCloud or (n, 3) array
    **per_point_fields : (n,) or (n, k) arrays
        E.g. ``hks=values``, ``labels=labels``, ``colors=(n, 3) uint8``.

    The file is written to a temporary file in the same folder and renamed into place.
    """
    path = text_path(path)
    if not isinstance(cloud, PointCloud):
        cloud = PointCloud(np.asarray(cloud, dtype=np.float64))
    fields, colors = _columns(cloud, per_point_fields)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".ply":
        _write_ply(path, cloud, fields, colors)
    elif ext in (".xyz", ".txt"):
        _write_xyz(path, cloud, fields, colors)
    elif ext == ".npy":
        _write_npy(path, cloud, fields, colors)
    else:
        raise InputError(f"cannot write {ext or 'files without an extension'!r}: "
                         "output formats are .ply, .xyz, .txt, .npy", path)


def _table(cloud: PointCloud, fields: dict[str, np.ndarray], colors, ply: bool):
    n = len(cloud.points)
    cols: list[tuple[str, str, np.ndarray]] = []
    for i, c in enumerate("xyz"):
        cols.append((c, "f8", cloud.points[:, i]))
    if cloud.normals is not None:
        for i, c in enumerate(("nx", "ny", "nz")):
            cols.append((c, "f8", np.asarray(cloud.normals, dtype=np.float64)[:, i]))
    if colors is not None:
        for i, c in enumerate(("red", "green", "blue")):
            cols.append((c, "u1", colors[:, i]))
    taken = {name for name, _, _ in cols}
    for name, arr in fields.items():
        while name in taken:
            name += "_"
        taken.add(name)
        cols.append((name, _ply_type(arr) if ply else arr.dtype.str.lstrip("<>|="), arr))
    table = np.empty(n, dtype=[(name, "<" + t) for name, t, _ in cols])
    for name, _, arr in cols:
        table[name] = arr
    return table


def _write_ply(path: str, cloud: PointCloud, fields, colors) -> None:
    from plyfile import PlyData, PlyElement

    table = _table(cloud, fields, colors, ply=True)
    element = PlyElement.describe(table, "vertex")
    ply = PlyData([element], text=False, byte_order="<", comments=["written by pcshape"])
    with atomic_write(path, "wb") as fh:
        ply.write(fh)


def _write_xyz(path: str, cloud: PointCloud, fields, colors) -> None:
    table = _table(cloud, fields, colors, ply=False)
    names = table.dtype.names
    # %r of a Python float is the shortest text that reads back to the same double;
    # formatting Python lists row by row is ~5x faster than np.savetxt on a structured array
    columns = []
    for name in names:
        col = table[name]
        columns.append(col.tolist() if col.dtype.kind in "iu" else col.astype(np.float64).tolist())
    fmt = " ".join("%d" if table.dtype[name].kind in "iu" else "%r" for name in names) + "\n"
    with atomic_write(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write("# " + " ".join(names) + "\n")
        chunk = 65536
        for start in range(0, len(table), chunk):
            rows = zip(*(c[start:start + chunk] for c in columns))
            fh.write("".join(map(fmt.__mod__, rows)))


def _write_npy(path: str, cloud: PointCloud, fields, colors) -> None:
    if cloud.normals is None and colors is None and not fields:
        data = cloud.points
    else:
        data = _table(cloud, fields, colors, ply=False)
    with atomic_write(path, "wb") as fh:
        np.save(fh, data, allow_pickle=False)
