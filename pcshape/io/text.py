"""Plain-text point lists: ``.xyz``, ``.txt``, ``.csv``, ``.pts``, ``.asc``.

One point per line, values separated by whitespace, commas or semicolons. Lines starting
with ``#``, ``//``, ``%`` or ``;`` are comments, blank lines are skipped, and non-numeric
lines *before* the first data line are a header: when the last of them (or the last
comment line) has one word per column, those words name the columns (``x y z nx ny nz red
green blue intensity``...; pcshape's own ``.xyz`` writer emits such a comment). A
non-numeric line after the data has begun is an error (a stray token), as is a line with a
different number of values.

Unnamed columns: the first three are x, y, z. With six or more, columns 3-5 become normals
when they are unit vectors (median |n| within 5% of 1), or colours when they are integers in
0..255; every other column is kept as a field ``col<i>`` (0-based).
A single-line ``.pts`` header holding just the point count is treated as a header.
A data line of more than :data:`MAX_COLUMNS` values is refused at once (one long row of
numbers, e.g. ``np.savetxt`` of a flattened array, is not a list of points).
"""
from __future__ import annotations

import re

import numpy as np

from ..errors import InputError
from ._raw import POINT_NAMES, RawCloud, _find_triple, split_columns, to_uint8_colors

_SPLIT = re.compile(r"[,;\s]+")
_COMMENT = ("#", "//", "%", ";")
_COMMENT_LINE = re.compile(r"^[ \t]*(#|//|%|;)", re.MULTILINE)
_TO_SPACE = str.maketrans({",": " ", ";": " "})
# x y z plus fields: real clouds carry tens of columns (normals, colours, descriptors); a
# row of 2 million numbers made one field per column and took 39 s and 1 GB to be refused
MAX_COLUMNS = 1000
# a byte -> "is a separator" table: one bool per byte of the line (np.isin sorted int copies)
_IS_SEPARATOR = np.zeros(256, dtype=bool)
_IS_SEPARATOR[np.frombuffer(b" \t\v\f\r,;", dtype=np.uint8)] = True


def _count_values(line: str) -> int:
    """How many values ``line`` holds (runs of non-separators), without splitting it."""
    b = np.frombuffer(line.encode("utf-8", "replace"), dtype=np.uint8)
    word = ~_IS_SEPARATOR[b]
    return int(word[0]) + int(np.count_nonzero(word[1:] & ~word[:-1])) if len(b) else 0


def _words(line: str, limit: int) -> list[str]:
    """The values of ``line``, split at most ``limit`` times (a longer line keeps its tail
    whole), so that a line of millions of values costs one copy, not millions of strings."""
    return [w for w in _SPLIT.split(line, maxsplit=limit) if w]


def too_many_columns(n: int, row: str = "line") -> str:
    """Why a ``row`` of ``n`` > :data:`MAX_COLUMNS` values is refused (text and .npy alike)."""
    return (f"{n} values in one {row}; a point cloud has one point per {row}: x y z and at most "
            f"{MAX_COLUMNS - 3} more fields ({MAX_COLUMNS} columns), so this is not a point "
            "list (a flattened array written as one row?)")


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


# the parse's peak (tracemalloc, 200k-300k points): about 10 bytes per byte of file plus 100
# per line (each line's str and list entry): 12.3x for "%.6f" xyz, 24x for "1 2 3" lines
_PEAK_PER_BYTE, _PEAK_PER_LINE = 10.0, 100.0


def read_text(path: str) -> RawCloud:
    from . import read_whole, text_head_check

    # the first bytes show NULs (binary data, a sparse file) and the line length: a huge or
    # binary file is refused before it is read whole
    blob = read_whole(path, "text", text_head_check(
        _PEAK_PER_BYTE, _PEAK_PER_LINE, "not a text file (it contains NUL bytes)"))
    if b"\x00" in blob:
        raise InputError("not a text file (it contains NUL bytes)", path)
    try:
        text = blob.decode("utf-8-sig")  # -sig: a byte-order mark must not hide the first line
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text file (byte {exc.start} is not UTF-8 text)", path) from None
    lines = text.splitlines()
    names: list[str] | None = None
    candidates: list[list[str]] = []
    first = None
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if len(s.translate(_TO_SPACE).split(None, MAX_COLUMNS)) > MAX_COLUMNS:
            # too long to be a point, or to name the columns of one: never split it whole
            if not s.startswith(_COMMENT) and _is_number(s.translate(_TO_SPACE).split(None, 1)[0]):
                raise InputError(f"line {i + 1}: " + too_many_columns(_count_values(s)), path)
            continue
        if s.startswith(_COMMENT):
            words = [w for w in _SPLIT.split(s.lstrip("#/%; \t")) if w]
            if words and not any(_is_number(w) for w in words):
                candidates.append(words)
            continue
        words = [w for w in _SPLIT.split(s) if w]
        if all(_is_number(w) for w in words):
            first = i
            break
        candidates.append(words)
    if first is None:
        raise InputError("no numeric data lines (only a header or comments)", path)

    table, ncol = _fast_table(lines[first:])
    if table is None:
        table, ncol = _slow_table(lines, first, path)

    for words in reversed(candidates):
        if len(words) == ncol:
            names = words
            break
    if names is not None:
        columns = {}
        for k, name in enumerate(names):
            key = name
            while key in columns:
                key += "_"
            columns[key] = table[:, k]
        lower = {n.lower() for n in names}
        if {"x", "y", "z"} <= lower:
            raw = split_columns(columns, path)
            _integer_fields(raw)
            keys = list(columns)
            raw.coord_step = _written_step(lines, first, ncol,
                                           [keys.index(c) for c in _find_triple(columns, POINT_NAMES)])
            return raw
    raw = _unnamed(table, path)
    raw.coord_step = _written_step(lines, first, ncol, [0, 1, 2])
    return raw


#: data lines :func:`_written_step` reads the digits of
STEP_SAMPLE_LINES = 2000
_NUMBER = re.compile(r"^[+-]?(\d*)(?:\.(\d*))?(?:[eE]([+-]?\d+))?$")


def _written_step(lines: list[str], first: int, ncol: int, xyz: list[int]) -> np.ndarray:
    """Per axis, the place of the last digit written, at the largest |coordinate| of the
    first :data:`STEP_SAMPLE_LINES` data lines (``4.2e+06`` -> 1e5, ``4200001.35`` -> 0.01):
    the resolution of decimal text, for :func:`pcshape.io._precision.check_resolution`.

    The smallest place among the largest-magnitude values counts (a value whose last digits
    happen to be zeros is written shorter, so the longest one tells the digits kept). Zeros
    and an axis whose values are all equal (a plane z = 5.0) say nothing about rounding: the
    writer's "0.0" or "5.0" is exact, and a constant axis (or one with no number read) has
    nothing to resolve: step 0.

    A writer that kept S significant digits somewhere (``%g``: 6) kept them on every value:
    an axis written shorter at its magnitude holds values that end there, and its step is
    the place S digits give (a depth camera's z in whole millimetres, ``0.891``, next to
    ``0.140083``: 1e-6, not 1e-3), but never finer than the finest place written anywhere:
    fixed decimals (``%.2f``) keep 0.01 on every axis, however many digits 4200000.50 has.
    An axis with a value whose decimals end in 0 (``0.80``) was padded to its place by its
    writer, which ``%g`` never does: its place is kept (``fmt=["%.6f", "%.6f", "%.2f"]``),
    and its digits do not count towards S: ``fmt=["%.3f", "%.3f", "%d"]`` kept 5 digits on
    ``52.123`` by its place, not by a count, so z's ``13`` keeps its 1 (it had read 0.001).
    """
    step = np.full(3, np.nan)       # as 10 ** place, place an integer
    top = np.zeros(3)
    top_lead = np.zeros(3, dtype=np.int64)  # the place of the leading digit of ``top``
    # per axis, the most significant digits a value was written with: S is taken from the
    # unpadded axes only, a fixed-decimal column's count comes from its place
    sig_max = np.zeros(3, dtype=np.int64)
    finest = None                   # the finest place any value was written to (exponent)
    seen = np.full(3, np.nan)       # the first value of each axis
    varies = np.zeros(3, dtype=bool)
    padded = np.zeros(3, dtype=bool)  # a value's decimals end in 0: written to a fixed place
    taken = 0
    for j in range(first, len(lines)):
        if taken >= STEP_SAMPLE_LINES:
            break
        s = lines[j].strip()
        if not s or s.startswith(_COMMENT):
            continue
        words = _words(s, ncol + 1)
        if len(words) != ncol:
            continue  # the .pts count line, or an irregular line the reader already judged
        taken += 1
        for axis, col in enumerate(xyz):
            m = _NUMBER.match(words[col])
            if m is None or not (m.group(1) or m.group(2)):
                continue  # nan, inf
            decimals = len(m.group(2) or "")
            place_exp = int(m.group(3) or 0) - decimals
            place = 10.0 ** place_exp
            value = float(words[col])
            if np.isnan(seen[axis]):
                seen[axis] = value
            elif value != seen[axis]:
                varies[axis] = True
            value = abs(value)
            if value == 0.0:
                continue
            sig = len(((m.group(1) or "") + (m.group(2) or "")).lstrip("0"))
            sig_max[axis] = max(sig_max[axis], sig)
            finest = place_exp if finest is None else min(finest, place_exp)
            padded[axis] |= (m.group(2) or "").endswith("0")
            lead = place_exp + sig - 1
            if value > 2.0 * top[axis]:  # a new magnitude: its places are what count now
                top[axis], step[axis], top_lead[axis] = value, place, lead
            elif value >= 0.5 * top[axis]:
                step[axis] = min(step[axis], place) if np.isfinite(step[axis]) else place
                top_lead[axis] = max(top_lead[axis], lead)
    # the place S digits give at each axis's magnitude (an exact power of ten)
    if finest is not None and not padded.all():  # some value was not zero
        sig = int(sig_max[~padded].max())
        # a place past 1e308 (a value near the float maximum, read with few digits) is no
        # bound: inf, not Python's OverflowError, which refused 1.7e+308 written by write_cloud
        with np.errstate(over="ignore"):
            kept = np.power(10.0, np.array([max(e - sig + 1, finest) for e in top_lead], float))
        step = np.where(padded, step, np.fmin(step, kept))
    step[~varies] = 0.0  # a varying axis has a non-zero value, hence a place: no NaN is left
    return step


def _fast_table(rest: list[str]) -> tuple[np.ndarray | None, int]:
    """NumPy's C tokenizer on the data lines; None when anything is irregular."""
    import io

    joined = "\n".join(rest)
    if _COMMENT_LINE.search(joined):  # blank lines NumPy skips itself; comments it must not see
        joined = "\n".join(ln for ln in rest if not ln.lstrip().startswith(_COMMENT))
    joined = joined.translate(_TO_SPACE).strip()
    head, _, tail = joined.partition("\n")
    # bounded splits: a line of millions of values is counted to the limit, never split whole
    ncol = len(head.split(None, MAX_COLUMNS))
    if ncol == 1 and tail:  # a count line (.pts style)
        joined = tail
        ncol = len(tail.partition("\n")[0].split(None, MAX_COLUMNS))
    if ncol < 3 or ncol > MAX_COLUMNS:  # the line-by-line reader says what is wrong
        return None, ncol
    try:
        # no warnings.catch_warnings: it changes the whole process's filters, and loadtxt's
        # only warning for float64 ("input contained no data") cannot come from the
        # non-empty text that ncol >= 3 leaves here
        table = np.loadtxt(io.StringIO(joined), dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        return None, ncol
    if table.shape[1] != ncol:
        return None, ncol
    return table, ncol


def _slow_table(lines: list[str], first: int, path: str) -> tuple[np.ndarray, int]:
    """Line by line: slower, but says which line is wrong and how."""
    data_lines = []
    for j in range(first, len(lines)):
        s = lines[j].strip()
        if s and not s.startswith(_COMMENT):
            data_lines.append((j, s))
    ncol = len(_words(data_lines[0][1], MAX_COLUMNS + 1))
    # a one-number first line followed by wider lines is a count header (.pts style)
    if ncol == 1 and len(data_lines) > 1:
        data_lines = data_lines[1:]
        ncol = len(_words(data_lines[0][1], MAX_COLUMNS + 1))
    if ncol < 3:
        raise InputError(f"line {data_lines[0][0] + 1} has {ncol} value(s); at least 3 "
                         "(x y z) are needed per point", path)
    if ncol > MAX_COLUMNS:
        raise InputError(f"line {data_lines[0][0] + 1}: "
                         + too_many_columns(_count_values(data_lines[0][1])), path)
    tokens: list[str] = []
    for j, s in data_lines:
        words = _words(s, ncol + 1)
        if len(words) != ncol:
            found = len(words) if len(words) < ncol else _count_values(s)
            raise InputError(f"line {j + 1} has {found} values, expected {ncol} like the "
                             "first data line", path)
        tokens.extend(words)
    try:
        table = np.array(tokens, dtype=np.float64).reshape(-1, ncol)
    except ValueError:
        bad_row = next(k for k, (_, s) in enumerate(data_lines)
                       if not all(_is_number(w) for w in _SPLIT.split(s) if w))
        j, s = data_lines[bad_row]
        word = next(w for w in _SPLIT.split(s) if w and not _is_number(w))
        raise InputError(f"line {j + 1}: non-numeric value {word[:40]!r}", path) from None
    return table, ncol


def _integer_fields(raw: RawCloud) -> None:
    # text loses the type: integral columns (labels, counts) come back as int64
    for key, values in list(raw.fields.items()):
        if values.dtype.kind == "f" and np.isfinite(values).all() and len(values) \
                and np.all(values == np.rint(values)) and np.abs(values).max() < 2**53:
            raw.fields[key] = values.astype(np.int64)


def _unnamed(table: np.ndarray, path: str) -> RawCloud:
    points = table[:, :3]
    normals = colors = None
    used = 3
    if table.shape[1] >= 6:
        extra = table[:, 3:6]
        finite = np.isfinite(extra).all(axis=1)
        if finite.any():
            norms = np.linalg.norm(extra[finite], axis=1)
            if np.median(np.abs(norms - 1.0)) < 0.05:
                normals, used = extra, 6
            elif (np.all(extra[finite] == np.rint(extra[finite]))
                  and extra[finite].min() >= 0 and extra[finite].max() <= 255):
                colors, used = to_uint8_colors(extra.astype(np.int64)), 6
    fields = {f"col{k}": table[:, k] for k in range(used, table.shape[1])}
    raw = RawCloud(points, normals, colors, fields)
    _integer_fields(raw)
    return raw
