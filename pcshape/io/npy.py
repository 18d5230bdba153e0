"""NumPy ``.npy`` arrays: ``(n, 3)``, ``(n, k >= 3)`` or a structured array with x, y, z.

A plain ``(n, k)`` array is read like an unnamed text table (columns 3-5 become normals
when they are unit vectors, colours when they are integers in 0..255; the rest become
``col<i>`` fields). A structured array (what :func:`pcshape.io.write_cloud` writes when
there are extra fields) keeps its field names. Pickled object arrays are refused. The
header's shape is checked against the file size before any data is read.
"""
from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ._raw import RawCloud, split_columns
from .text import MAX_COLUMNS, _unnamed, too_many_columns


def _header(path: str) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    fmt = np.lib.format
    with open(path, "rb") as fh:
        try:
            version = fmt.read_magic(fh)
        except ValueError:
            raise InputError("not a NumPy .npy file (bad magic string)", path) from None
        try:
            if version == (1, 0):
                shape, fortran, dtype = fmt.read_array_header_1_0(fh)
            else:
                shape, fortran, dtype = fmt.read_array_header_2_0(fh)
        except ValueError as exc:
            raise InputError(f"corrupt .npy header ({' '.join(str(exc).split())[:120]})",
                             path) from None
        offset = fh.tell()
    return shape, fortran, dtype, offset


def read_npy(path: str) -> RawCloud:
    shape, _, dtype, offset = _header(path)
    if dtype.hasobject:
        raise InputError("the .npy array holds Python objects; only numeric arrays are read",
                         path)
    if not dtype.names and len(shape) == 2 and shape[1] > MAX_COLUMNS:
        raise InputError(f"the .npy array has shape {shape}: " + too_many_columns(shape[1], "row"),
                         path)
    count = int(np.prod(shape, dtype=object)) if shape else 1
    need = count * dtype.itemsize
    have = os.path.getsize(path) - offset
    if need > have:
        raise InputError(f"truncated: the header promises shape {shape} ({need} bytes) but "
                         f"only {have} bytes of data follow", path)
    arr = np.load(path, allow_pickle=False)
    if dtype.names:
        if arr.ndim != 1:
            raise InputError(f"a structured .npy array must be 1-D, got shape {arr.shape}", path)
        columns = {}
        for name in dtype.names:
            values = arr[name]
            if values.ndim == 1:
                columns[name] = np.ascontiguousarray(values)
            else:
                for j in range(values.reshape(len(values), -1).shape[1]):
                    columns[f"{name}_{j}"] = np.ascontiguousarray(
                        values.reshape(len(values), -1)[:, j])
        return split_columns(columns, path)
    if arr.dtype.kind not in "fiub":
        raise InputError(f"the .npy array has dtype {arr.dtype}; a numeric array is needed", path)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"the .npy array must have shape (n, 3) or (n, k>=3), got {arr.shape}",
                         path)
    raw = _unnamed(arr.astype(np.float64), path)
    raw.coord_dtype = arr.dtype  # float32 arrays are quantised like float32 PLY files
    return raw
