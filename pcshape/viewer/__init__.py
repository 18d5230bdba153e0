"""The interactive viewer: one self-contained HTML file per cloud.

:func:`write_viewer` embeds the points (float32, base64), every per-point field and a small
WebGL renderer (``viewer.js``, with a 2D-canvas fallback where WebGL is unavailable) into a
single HTML file that needs no network: open it on an air-gapped machine and orbit, zoom,
switch fields and pick points.

Data format (the JSON element ``#pcshape-data``)::

    {"title", "note", "up", "n_total", "offset": [x, y, z], "scale", "spacing" (in units of
     scale), "points": b64 float32 (m, 3), (position − offset) / scale,
     "index": b64 uint32 (m,) original indices, or null when nothing was subsampled,
     "fields": [{"name", "kind": "scalar"|"categorical"|"rgb", "min", "max", "lo", "hi" (the
                 clipped colour range, true values),
                 scalar: "data": b64 float32 (m,) (value − offset) / scale, "offset", "scale"
                 (a power of two; value to 1.2e-7 of the half-range, whole numbers spanning
                 ≤ 2^24 exactly);
                 categorical: "data": b64 "codes" (int16 or int32) (m,): the rank k ≥ 0 of the
                 label "labels"[k] (its palette colour), or −1 − j for "unassigned"[j]
                 (negative labels, "NaN", "inf"; grey). Labels past 2^53 are strings;
                 rgb: "data": b64 uint8 (m, 3)}],
     "palette": [[r, g, b], ...], "colormap": [[r, g, b] x 256], "initial": name, "clip"}
"""
from __future__ import annotations

import base64
import html
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import InputError

#: the vertical axes the page can show upright
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")

#: Clouds larger than this are shown as a seeded random subsample of this many points (the page
#: says so). Measured in headless Chromium with software WebGL (docs/tutorial.md, "Viewer
#: limits"): 250k points with 3 fields make an 8 MB page, ready in ~1 s, a field switch redraws
#: in ~1 s; at 500k both double. A GPU draws millions; raise it with ``max_points``.
DEFAULT_MAX_POINTS = 250_000

#: Scalar fields are coloured from this percentile to 100 minus it unless "full range" is ticked.
CLIP_PERCENT = 1.0

_HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class ViewerInfo:
    """What :func:`write_viewer` wrote."""

    path: str
    n_points: int
    n_shown: int
    fields: tuple[str, ...]
    bytes: int
    notes: tuple[str, ...] = ()  # files of a result folder that were left out, and why


def _displayable(text: str) -> str:
    """``text`` with bytes that are not UTF-8 (a file name's, kept by ``os.fsdecode`` as
    surrogates) shown as U+FFFD: the page is UTF-8, and encoding a surrogate crashed it."""
    try:
        raw = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # lone surrogates that are no escaped bytes
        raw = text.encode("utf-8", "replace")
    return raw.decode("utf-8", "replace")


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


#: labels beyond this cannot be exact JavaScript numbers: the page gets them as strings
_JS_EXACT_INT = 2 ** 53


def _label_json(value: Any) -> int | float | str:
    """A label as JSON the page reads back exactly: an int where JavaScript's doubles hold it,
    its digits as a string where not (int64 ids past 2^53), the float itself otherwise."""
    if isinstance(value, (np.integer, int)):
        value = int(value)
        return value if abs(value) <= _JS_EXACT_INT else str(value)
    # a float32's shortest text read as a double: the page shows 0.3, not 0.30000001192092896
    value = float(str(value)) if isinstance(value, np.floating) else float(value)
    if not np.isfinite(value):
        return "NaN" if np.isnan(value) else ("inf" if value > 0 else "-inf")
    return int(value) if value == round(value) and abs(value) <= _JS_EXACT_INT else value


def _scalar_encoding(finite: np.ndarray) -> tuple[float, float]:
    """``(offset, scale)`` so that float32 ``(v − offset) / scale`` keeps ``v`` to float32's
    relative precision of the field's own range, as the coordinates are kept.

    A bare float32 kept ~7 digits of the value itself: GPS times 1.7e9 + 0..100 s fell on 2
    values, 2^40 + k ids on one, |v| past 3.4e38 became inf and 1e-50 became 0. The offset is
    the range's centre; the scale a power of two near its half-width (it divides exactly), so
    a value is off by at most 2^-24 · 1.41 · scale ≤ 1.2e-7 of the half-width. Whole numbers
    spanning at most 2^24 are kept exactly (scale 1, a whole offset).
    """
    if not len(finite):
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    offset = lo / 2 + hi / 2  # halves first: lo + hi overflows for |v| near 1.8e308
    half = hi / 2 - lo / 2
    if np.all(finite == np.round(finite)) and hi - lo <= 2 ** 24:
        # every v − offset is then a whole number below 2^24 in magnitude: exact in float32
        return float(np.floor(offset)), 1.0
    if half <= 0:
        return offset, 1.0
    from ..cloud import power_of_two_near

    return offset, power_of_two_near(half)


def _field_entry(name: str, values: np.ndarray, keep: Any) -> dict[str, Any]:
    """One field of the page (see the module docstring for the keys).

    A scalar field is float32 ``(v − offset) / scale``; labels are int16/int32 codes into the
    true label values (``labels``, coloured by rank, as :func:`pcshape.plot.label_colors`
    does) and ``unassigned`` (negative, NaN and inf labels, codes −1, −2, ...; grey).
    """
    from ..plot import is_categorical, label_ranks

    values = np.asarray(values)
    if values.ndim == 2 and values.shape[1] == 3 and values.dtype == np.uint8:
        return {"name": name, "kind": "rgb", "data": _b64(values[keep]), "min": 0, "max": 255}
    vals = values.astype(np.float64)
    is_finite = np.isfinite(vals)
    finite = vals[is_finite]
    entry: dict[str, Any] = {
        "name": name,
        "min": float(finite.min()) if len(finite) else 0.0,
        "max": float(finite.max()) if len(finite) else 1.0,
    }
    # the colour range shown by default: signatures have a few extreme peaks that would
    # otherwise flatten every other value into one colour ("full range" in the page undoes it)
    lo, hi = np.percentile(finite, [CLIP_PERCENT, 100 - CLIP_PERCENT]) if len(finite) else (0.0, 1.0)
    entry["lo"], entry["hi"] = float(lo), float(hi)
    if is_categorical(values, name=name):
        # the labels of the whole cloud, in their own dtype (a float64 copy merges labels past
        # 2^53), so colours match plot_cloud's even after subsampling. Codes: the rank among
        # the labels >= 0 (plot's colour), or -1, -2, ... into the distinct unassigned values
        source = values.astype(np.int64) if values.dtype.kind == "b" else values
        codes, present = label_ranks(source)
        unassigned, which = np.unique(source[codes < 0], return_inverse=True)
        codes[codes < 0] = -1 - which.reshape(-1)
        dtype = np.int16 if len(present) + len(unassigned) < 2 ** 15 else np.int32
        entry["kind"] = "categorical"
        entry["codes"] = np.dtype(dtype).name
        entry["data"] = _b64(codes[keep].astype(dtype))
        entry["labels"] = [_label_json(v) for v in present]
        entry["unassigned"] = [_label_json(v) for v in unassigned]
    else:
        offset, scale = _scalar_encoding(finite)
        with np.errstate(over="ignore", invalid="ignore"):
            stored = ((vals[keep] - offset) / scale).astype(np.float32)
        entry["kind"] = "scalar"
        entry["offset"], entry["scale"] = offset, scale
        entry["data"] = _b64(stored)
    return entry


def _read_numeric_table(path: Path) -> np.ndarray | None:
    try:
        if path.suffix == ".npy":
            table = np.load(path, allow_pickle=False)
        elif re.search(rb"^\s*[^#\s]", path.read_bytes(), re.M) is None:
            # no data line: what loadtxt returns, without its "input contained no data"
            # warning (no warnings.catch_warnings: it changes the whole process's filters)
            table = np.zeros(0)
        else:
            table = np.loadtxt(path, ndmin=1, comments="#", delimiter=None)
    except Exception:  # not a numeric table: not a per-point field file
        return None
    if table.dtype.kind not in "biuf" or table.ndim not in (1, 2):
        return None
    return table


#: a result table with more columns than this is no set of per-point fields (a descriptor
#: matrix, a dense signature): left out of the page, with a note
MAX_TABLE_COLUMNS = 64


def _fields_of_table(stem: str, table: np.ndarray) -> dict[str, np.ndarray]:
    if table.ndim == 1:
        return {stem: table}
    if table.shape[1] == 1:
        return {stem: table[:, 0]}
    if table.shape[1] > MAX_TABLE_COLUMNS:
        return {}
    return {f"{stem}[{j}]": table[:, j] for j in range(table.shape[1])}


def _input_rows(folder: Path) -> int | None:
    """``n_input_points`` of the folder's ``segments.json`` (pcshape segment's), if any."""
    try:
        with open(folder / "segments.json", encoding="utf-8") as fh:
            value = json.load(fh).get("n_input_points")
    except (OSError, ValueError, AttributeError):
        return None
    return value if isinstance(value, int) else None


def load_folder(folder: str | os.PathLike) -> tuple[Any, dict[str, np.ndarray], list[str]]:
    """A result folder as ``(cloud, extra_fields, notes)``.

    The cloud is the folder's PLY with the most per-point fields; the per-point fields of its
    other PLYs with the same number of points are added, and so is every ``.txt``/``.csv``/
    ``.npy`` table with one row per point (``labels.txt`` becomes the field ``labels``; a table
    with several columns gives ``name[0]``, ``name[1]``...). Files that do not fit are listed
    in ``notes``.
    """
    from ..io import read

    folder = Path(folder)
    plys = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".ply" and p.is_file())
    if not plys:
        raise InputError("no .ply point cloud in this folder", folder)
    clouds = [(p, read(p, min_points=1)) for p in plys]  # drawing needs no operator
    clouds.sort(key=lambda pc: (-len(pc[1].fields), -len(pc[1]), pc[0].name))
    main_path, cloud = clouds[0]
    n = len(cloud)
    extra: dict[str, np.ndarray] = {}
    notes: list[str] = []

    def add(name: str, values: np.ndarray, origin: str) -> None:
        if name in cloud.fields or name in extra:
            name = f"{name} ({origin})"
        extra[name] = values

    for p, other in clouds[1:]:
        if len(other) != n:
            notes.append(f"{p.name}: {len(other)} points, not {n}; left out")
            continue
        for name, values in other.fields.items():
            add(name, values, p.name)
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() not in (".txt", ".csv", ".npy") or not p.is_file():
            continue
        table = _read_numeric_table(p)
        if table is None:
            notes.append(f"{p.name}: not a numeric table; left out")
            continue
        if len(table) != n:
            # e.g. pcshape segment's labels.txt, one row per point of the input file, dropped
            # NaN points included, beside a PLY of the valid points (which has the labels)
            if len(table) == _input_rows(folder) and any(
                    name.startswith("segment") for name in list(cloud.fields) + list(extra)):
                notes.append(f"{p.name}: one row per input point ({len(table)}, dropped "
                             f"points included) for the {n} shown; its labels are the "
                             "'segment' field")
            else:
                notes.append(f"{p.name}: {len(table)} rows for {n} points; left out")
            continue
        if table.ndim == 2 and table.shape[1] > MAX_TABLE_COLUMNS:
            notes.append(f"{p.name}: {table.shape[1]} columns, more than the "
                         f"{MAX_TABLE_COLUMNS} shown as fields; left out")
            continue
        for name, values in _fields_of_table(p.stem, table).items():
            add(name, values, p.name)
    return cloud, extra, notes


#: per-point fields a scanner or a mesh file brings along; a result is a better first view
_INPUT_CHANNELS = {"red", "green", "blue", "alpha", "r", "g", "b", "a", "rgb", "rgba",
                   "nx", "ny", "nz", "normal_x", "normal_y", "normal_z"}


def _first_field(entries: list[dict[str, Any]], preferred: Sequence[str]) -> str | None:
    """The field to show first: the caller's own fields, then the file's results, then colour.

    A constant field (an alpha channel of 255 everywhere) or a colour / normal channel is
    never the first view while something else varies.
    """
    varying = [e["name"] for e in entries if e.get("kind") == "rgb" or e["max"] > e["min"]]
    for name in list(preferred) + varying:
        if name in varying and name.split("[")[0].lower() not in _INPUT_CHANNELS \
                and name != "colour (file)":
            return name
    if "colour (file)" in varying:
        return "colour (file)"
    return varying[0] if varying else (entries[0]["name"] if entries else None)


def write_viewer(source: Any, path: str | os.PathLike, *, fields: Mapping[str, Any] | None = None,
                 initial: str | None = None, max_points: int = DEFAULT_MAX_POINTS,
                 title: str | None = None, up: str = "y", seed: int = 0) -> ViewerInfo:
    """Write a self-contained HTML viewer of a cloud and its per-point fields.

    Parameters
    ----------
    source : PointCloud, (n, 3) array, or path
        A cloud, a cloud file (every PLY scalar property becomes a field), or a result folder
        (see :func:`load_folder`).
    path : path
        The HTML file to write (atomically).
    fields : mapping name -> (n,) array, optional
        More per-point fields (a signature, labels, types, an edge indicator).
    initial : str, optional
        The field shown first (``#field=NAME`` in the URL overrides). Default: the first of
        ``fields`` that varies, else the first varying field that is not a colour or normal
        channel of the file (``segment`` of a result PLY), else the file's colours.
    max_points : int
        Above this, a seeded random subsample is shown and the page says so.
    title : str, optional
        The page's title (default: the file or folder name, else "point cloud").
    up : {"x", "y", "z", "-x", "-y", "-z"}
        The data's vertical axis; ``"-y"`` for a depth camera's frame (y down), which the
        page then first shows as the camera saw it.
    seed : int
        Seed of the random subsample above ``max_points``.

    Returns
    -------
    ViewerInfo
    """
    from .. import __version__
    from ..cloud import PointCloud, check_points
    from ..io.atomic import atomic_write
    from ..plot import _display_spacing, palette

    from .._args import count
    from .._args import seed as checked_seed

    # max_points=nan, '10', None died in a comparison or in NumPy, fields=[f] in
    # "'list' object has no attribute 'items'"
    max_points = count(max_points, "max_points")
    if not isinstance(up, str) or up not in UP_AXES:
        raise ValueError(f"up must be one of {', '.join(UP_AXES)}, got {up!r}")
    if fields is not None and not isinstance(fields, Mapping):
        raise TypeError(f"fields must be a mapping name -> (n,) array, e.g. "
                        f"{{'hks': h}}, got {type(fields).__name__}")
    checked_seed(seed)
    for name, value in (("initial", initial), ("title", title)):
        if value is not None and not isinstance(value, str):
            raise TypeError(f"{name} must be a str or None, got {type(value).__name__}")
    notes: list[str] = []
    extra: dict[str, Any] = {}
    if isinstance(source, PointCloud):
        cloud = source
    elif isinstance(source, (str, os.PathLike)):
        if os.path.isdir(source):
            cloud, extra, notes = load_folder(source)
        else:
            from ..io import read

            # drawing needs no operator: a file of 1-3 points is shown too (read's default
            # of 4 refused it, though a PointCloud of 1 point was drawn)
            cloud = read(source, min_points=1)
        title = title or os.path.basename(os.path.normpath(os.fspath(source)))
    else:
        cloud = PointCloud(check_points(source, min_points=1)[0])
    n = len(cloud)
    all_fields: dict[str, np.ndarray] = {}
    # the file's normals are per-point properties like any other (they were never shown)
    normals = [] if cloud.normals is None else [
        (axis, cloud.normals[:, j]) for j, axis in enumerate(("nx", "ny", "nz"))
        if axis not in cloud.fields]
    for name, values in (list(cloud.fields.items()) + normals + list(extra.items())
                         + list((fields or {}).items())):
        values = np.asarray(values)
        if values.dtype.kind not in "biuf":  # complex values were cast, strings died in NumPy
            raise InputError(f"field {name!r} must hold numbers, got {values.dtype} values",
                             cloud.source)
        if values.shape[:1] != (n,) or values.ndim > 2:
            raise InputError(f"field {name!r} has shape {values.shape}, expected ({n},)",
                             cloud.source)
        if values.ndim == 2:
            for j in range(values.shape[1]):
                all_fields[f"{name}[{j}]"] = values[:, j]
        else:
            all_fields[str(name)] = values
    if cloud.colors is not None:
        all_fields["colour (file)"] = np.asarray(cloud.colors, dtype=np.uint8)

    page_note = ""
    if n > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(n, size=max_points, replace=False))
        index = _b64(keep.astype(np.uint32))
        page_note = (f"showing a random {max_points:,} of {n:,} points "
                     f"(pcshape view --max-points to change)")
    else:
        keep, index = slice(None), None
    pts = cloud.points[keep]
    lo, hi = cloud.points.min(axis=0), cloud.points.max(axis=0)
    # float32 keeps ~7 digits: store coordinates relative to the centre (halves first: lo + hi
    # overflows near ±1.8e308) and in units of a power of two near the extent: float32
    # overflows past 3e38, so a cloud at 1e300 (which every other command reads) failed with
    # a JSON error; a power of two divides exactly, and the page re-scales to the unit ball
    offset = lo / 2 + hi / 2
    with np.errstate(over="ignore"):
        extent = float((hi - lo).max())
    if not np.isfinite(extent):
        raise InputError("the points' bounding box overflows (coordinates near ±1.8e308); "
                         "nothing could be drawn", cloud.source)
    from ..cloud import power_of_two_near

    scale = power_of_two_near(extent) if extent > 0 else 1.0
    shown = (pts - offset) / scale

    entries = [_field_entry(name, values, keep) for name, values in all_fields.items()]
    names = tuple(e["name"] for e in entries)
    if initial is not None and initial not in names:
        raise InputError(f"no field {initial!r} to show first (fields: {', '.join(names) or 'none'})",
                         cloud.source)
    import matplotlib

    lut = (matplotlib.colormaps["viridis"](np.linspace(0, 1, 256))[:, :3] * 255).round()
    n_labels = max([len(e.get("labels", [])) for e in entries] + [20])
    data = {
        "title": _displayable(title or (os.path.basename(cloud.source) if cloud.source
                                        else "point cloud")),
        "note": page_note,
        "up": up,
        "n_total": n,
        "offset": offset.tolist(),
        "scale": scale,
        # of the points shown: a subsample is sparser, and its points are drawn larger
        "spacing": _display_spacing(shown),
        "points": _b64(shown.astype(np.float32)),
        "index": index,
        "fields": entries,
        "palette": (palette(n_labels) * 255).round().astype(int).tolist(),
        "colormap": lut.astype(int).tolist(),
        "initial": initial or _first_field(entries, [str(k) for k in (fields or {})]),
        "clip": CLIP_PERCENT,
    }
    library = (_HERE / "viewer.js").read_text(encoding="utf-8")
    if any(s in library.lower() for s in ("</script", "<!--", "<script")):
        raise RuntimeError("viewer.js must not contain '</script', '<!--' or '<script'")
    # every "<" escaped: "</script" would end the element early, and "<!--<script>" (a title or
    # field name) puts the HTML tokenizer in its double-escaped state, which swallowed the
    # library's own <script> (the page never loaded); JSON reads \u003c back as "<"
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    values = {"TITLE": html.escape(data["title"]), "VERSION": __version__, "DATA": payload,
              "LIBRARY": library}
    template = (_HERE / "template.html").read_text(encoding="utf-8")
    page = re.sub(r"__(TITLE|VERSION|DATA|LIBRARY)__", lambda m: values[m.group(1)], template)
    encoded = page.encode("utf-8")
    with atomic_write(path, "wb") as fh:
        fh.write(encoded)
    return ViewerInfo(path=os.fspath(path), n_points=n, n_shown=len(pts), fields=names,
                      bytes=len(encoded), notes=tuple(notes))


__all__ = ["write_viewer", "load_folder", "ViewerInfo", "DEFAULT_MAX_POINTS"]
