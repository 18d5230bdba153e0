"""Static pictures, headless: clouds coloured by a field, diagrams, curves, result sheets.

PNG by default, or PDF, SVG, ... as the file name says.

NumPy and matplotlib are imported inside the functions, so that the commands' argument
parsers (:func:`add_png_argument`) stay as quick to build as the rest of the CLI.

Every function builds a :class:`matplotlib.figure.Figure` on the Agg canvas directly (no
``pyplot``, no global state, no display needed), writes it atomically when ``path`` is given,
and returns the figure.

Clouds are drawn with our own orthographic projection and ``scatter`` in painter's order (far
points first), so the far side of a shape never shows through the near side, which
``mplot3d`` does not guarantee.
"""
from __future__ import annotations

import argparse
import colorsys
import os
from typing import TYPE_CHECKING, Any, Sequence

from .errors import InputError

if TYPE_CHECKING:  # for the annotations only: NumPy is imported where it is used (above)
    import numpy as np

#: Default view: (elevation, azimuth) in degrees, camera on the unit sphere around the shape.
DEFAULT_VIEWS: tuple[tuple[float, float], ...] = ((20.0, 35.0),)
#: Colour of points whose label is -1 (unassigned) or whose value is NaN.
UNASSIGNED_RGB = (0.72, 0.72, 0.72)
#: Colour of a cloud drawn without a field.
PLAIN_RGB = (0.55, 0.66, 0.80)
#: Above this many points a plot draws a seeded random subsample (noted in the title):
#: Agg draws ~1e5 markers per second, and a 15 cm panel cannot show more anyway.
MAX_PLOT_POINTS = 150_000

# Tableau 10 then the light halves of Tableau 20: 20 colours that stay apart. Tableau's two
# greys (ranks 7 and 17: 127 and 199) are replaced, since grey means "unassigned" here: 199 was
# CIELAB ΔE76 5.6 from UNASSIGNED_RGB's 184, so segment 17 looked unlabelled. The two
# replacements are those of a 3-step RGB grid (chroma 35-84, like the rest) farthest from the
# other 18 colours, the unassigned grey, white and the viewer's background (246): ΔE ≥ 38.
_BASE_PALETTE = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (3, 84, 48), (188, 189, 34), (23, 190, 207),
    (174, 199, 232), (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213),
    (196, 156, 148), (247, 182, 210), (0, 255, 219), (219, 219, 141), (158, 218, 229),
)  # 0-255


#: The most colours :func:`palette` gives: the 2**24 colours of 8-bit RGB, more than any
#: plot or screen can tell apart (``palette(10**9)`` was a Python loop of 10⁹ steps).
MAX_COLOURS = 2 ** 24


def palette(k: int) -> np.ndarray:
    """``k`` categorical RGB colours in [0, 1], shape ``(k, 3)``.

    The first 20 are Tableau 20's, with its two greys replaced by a dark green and an
    aquamarine (grey is :data:`UNASSIGNED_RGB`'s); beyond that hues follow the golden angle,
    with lightness alternating, so neighbouring labels stay distinguishable. No colour is grey:
    every one is at least CIELAB ΔE76 18 from the unassigned grey and 24 from white and from
    the viewer's background (246, 246, 246); the generated ones (HLS saturation 0.75) at least
    34 and 39. The HTML viewer uses the same colours.

    Parameters
    ----------
    k : int
        Number of colours, 0 to ``MAX_COLOURS`` (2**24, the colours of 8-bit RGB); more is
        a ``ValueError``.
    """
    import numpy as np

    from ._args import count

    k = count(k, "k (the number of colours)", minimum=0)
    if k > MAX_COLOURS:
        raise ValueError(f"k (the number of colours) must be at most {MAX_COLOURS:,} (the "
                         f"colours of 8-bit RGB), got {k:,}")
    base = np.array(_BASE_PALETTE, dtype=np.float64) / 255.0
    if k <= len(base):
        return base[:k]
    # colorsys.hls_to_rgb(hue, light, 0.75) for every extra colour at once, with the same
    # floating-point operations in the same order (the same bits as the loop it replaced)
    i = np.arange(k - len(_BASE_PALETTE))
    hue = (0.13 + i * 0.618033988749895) % 1.0
    extra = np.empty((len(i), 3))
    for phase, light in enumerate((0.45, 0.62, 0.35)):
        rows = slice(phase, None, 3)
        m2 = light * (1.0 + 0.75) if light <= 0.5 else light + 0.75 - (light * 0.75)
        m1 = 2.0 * light - m2
        for channel, shift in enumerate((colorsys.ONE_THIRD, 0.0, -colorsys.ONE_THIRD)):
            h = (hue[rows] + shift) % 1.0 if shift else hue[rows] % 1.0
            extra[rows, channel] = np.select(
                [h < colorsys.ONE_SIXTH, h < 0.5, h < colorsys.TWO_THIRD],
                [m1 + (m2 - m1) * h * 6.0, np.full_like(h, m2),
                 m1 + (m2 - m1) * (colorsys.TWO_THIRD - h) * 6.0], m1)
    return np.vstack([base, extra])


#: Per-point channels that scanners and mesh files bring along: measurements, never labels,
#: however few distinct values they have (an 8-bit reflectance has at most 256). Matched on
#: the lower-case name without a column suffix (``intensity[0]``, ``intensity_0``).
CONTINUOUS_CHANNELS = frozenset({
    "intensity", "reflectance", "reflectivity", "refl", "amplitude", "alpha", "a",
    "red", "green", "blue", "r", "g", "b", "rgb", "rgba", "nir", "near_infrared",
    "gps_time", "time", "timestamp", "range", "distance", "deviation",
    "scan_angle", "scan_angle_rank", "nx", "ny", "nz", "normal_x", "normal_y", "normal_z",
    "curvature", "x", "y", "z", "height", "elevation",
})
#: Field names that mean labels (pcshape's own ``labels``, ``segment``, ``type``, and the
#: usual dataset names): whole values under these names are labels however many there are.
LABEL_NAMES = frozenset({
    "label", "labels", "segment", "segments", "segment_id", "type", "types", "class",
    "classes", "classification", "cluster", "clusters", "instance", "instance_id", "part",
    "region", "object_id",
})
#: Whole values with at most this many distinct values are labels whatever their dtype.
MAX_ANY_LABELS = 64
#: 32/64-bit integer fields (how NumPy and pcshape's PLYs store labels) up to this many
#: distinct values are labels; more are ids or counts (a ``vertex`` index).
MAX_INT_LABELS = 1024


def _base_name(name: str) -> str:
    import re

    return re.sub(r"(\[\d+\]|_\d+)$", "", name.strip().lower())


def is_categorical(values: np.ndarray, name: str | None = None) -> bool:
    """Whether a field is labels (palette and legend) rather than a scalar (colour map).

    The rule, first match wins:

    1. bool values: labels.
    2. ``name`` (when given) is a scanner or mesh channel of :data:`CONTINUOUS_CHANNELS`
       (intensity, reflectance, alpha, gps_time, red/green/blue, normals, ...): a scalar.
    3. ``name`` is one of :data:`LABEL_NAMES` (label, labels, segment, type, class, ...) and
       the finite values are whole numbers: labels.
    4. Whole values (any integer dtype, or whole floats, as labels read back from text) with
       at most :data:`MAX_ANY_LABELS` (64) distinct values: labels.
    5. 32- or 64-bit integers with at most :data:`MAX_INT_LABELS` (1024) distinct values:
       labels. 8- and 16-bit integers with more than 64 are a scalar: those are the widths
       scanners store channels in (uchar reflectance, ushort intensity), and pcshape writes
       labels as int (a ``-1`` makes them signed).
    6. Anything else (non-whole floats, more distinct values): a scalar.

    A signature never has only a few dozen distinct whole values, so rule 4 does not misread
    one; an unnamed 8-bit channel with at most 64 levels is read as labels (pass
    ``categorical=False``, or name it).

    Parameters
    ----------
    values : array-like
        A per-point field (NaN and inf are ignored when counting).
    name : str, optional
        The field's name, for rules 2 and 3.
    """
    import numpy as np
    values = np.asarray(values)
    kind = values.dtype.kind
    if kind == "b":
        return True
    if kind not in "iuf":
        return False
    base = _base_name(name) if isinstance(name, str) else None
    if base in CONTINUOUS_CHANNELS:
        return False
    if kind == "f":
        finite = values[np.isfinite(values)]
        if len(finite) == 0 or not np.all(finite == np.round(finite)):
            return False
    else:
        finite = values
    if base in LABEL_NAMES:
        return True
    distinct = len(np.unique(finite))
    if distinct <= MAX_ANY_LABELS:
        return True
    return kind in "iu" and values.dtype.itemsize >= 4 and distinct <= MAX_INT_LABELS


def label_rgb8(labels: np.ndarray) -> np.ndarray:
    """:func:`label_colors` as 8-bit RGB per point, for the coloured PLYs the commands write
    (``pcshape segment``'s ``segments.ply``, ``pcshape example``'s ``segmented.ply``), so a
    segment has the same colour there as in the pictures and the HTML viewer."""
    import numpy as np

    return np.round(label_colors(labels)[0] * 255).astype(np.uint8)


def label_colors(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RGB per point for labels, and the distinct labels present (negative or NaN: grey).

    Labels are the exact distinct values, whatever their type: 0.3 and 0.7 are two labels
    (a cast to int64 made them one, '0', and 1e300 overflowed into "unassigned").

    Parameters
    ----------
    labels : (n,) array
        Integer labels, or any numbers (NaN and ±inf count as -1). Colours follow each
        value's rank among the values ≥ 0 present, in :func:`palette` order; negative values
        are unassigned (grey).

    Returns
    -------
    rgb : (n, 3) float array in [0, 1]
    present : array
        The distinct values, in the labels' dtype (-1 for NaN and inf), negative ones
        included when present.
    """
    import numpy as np
    labels = np.asarray(labels)
    if labels.dtype.kind == "b":
        labels = labels.astype(np.int64)
    rank, present = label_ranks(labels)
    assigned = rank >= 0
    rgb = np.empty((len(labels), 3))
    rgb[:] = UNASSIGNED_RGB
    if len(present):
        rgb[assigned] = palette(len(present))[rank[assigned]]
    lab = np.where(np.isfinite(labels), labels, -1.0) if labels.dtype.kind == "f" else labels
    return rgb, np.concatenate([np.unique(lab[~assigned]), present])


def label_ranks(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's label as its rank among the distinct labels ≥ 0 present (−1 where it is
    unassigned: negative, NaN or ±inf), and those labels, sorted, in the labels' own dtype
    (bool as int64). The rank is the label's :func:`palette` colour, so sparse ids (0, 7,
    300) stay distinct; :func:`label_colors` and the HTML viewer both colour by it."""
    import numpy as np

    labels = np.asarray(labels)
    if labels.dtype.kind == "b":
        labels = labels.astype(np.int64)
    assigned = labels >= 0
    if labels.dtype.kind == "f":
        assigned &= np.isfinite(labels)
    present = np.unique(labels[assigned])
    rank = np.full(len(labels), -1, dtype=np.int64)
    rank[assigned] = np.searchsorted(present, labels[assigned])
    return rank, present


def _label_text(value: Any) -> str:
    """A label as the legend shows it: whole numbers without a decimal point, others exactly
    (the shortest text that reads back as the same float)."""
    import numpy as np

    if isinstance(value, (np.integer, int)):
        return str(int(value))
    if float(value).is_integer() and abs(float(value)) < 2 ** 63:
        return str(int(value))
    # NumPy's own shortest text for its type: a float32 0.3 is '0.3', not float64's
    # '0.30000001192092896'
    return str(value) if isinstance(value, np.floating) else repr(float(value))


# ---------------------------------------------------------------------------- geometry
def view_basis(elev: float, azim: float, up: str = "y") -> np.ndarray:
    """Rows: screen-right, screen-up and towards-camera unit vectors for a view.

    ``azim`` turns about the ``up`` axis and ``elev`` lifts the camera above the horizontal
    plane; ``(0, 0)`` looks along the negative third axis after ``up`` (for ``up="y"``: from
    +z, the usual front of a mesh; for ``up="z"``: from +x, like matplotlib's 3D axes).

    Parameters
    ----------
    elev, azim : float
        Elevation and azimuth of the camera, in degrees.
    up : {"x", "y", "z"}
        The shape's vertical axis (default ``"y"``).

    Returns
    -------
    (3, 3) array
    """
    import numpy as np
    axes = {"x": (1, 2, 0), "y": (2, 0, 1), "z": (0, 1, 2)}
    _check_up(up)
    _degrees(elev, "elev")  # NaN gave an all-NaN basis
    _degrees(azim, "azim")
    a, b, c = axes[up]  # horizontal axes a (front), b (side), vertical c
    e, z = np.radians(elev), np.radians(azim)
    toward = np.zeros(3)
    toward[a], toward[b], toward[c] = np.cos(e) * np.cos(z), np.cos(e) * np.sin(z), np.sin(e)
    upv = np.zeros(3)
    upv[c] = 1.0
    right = np.cross(upv, toward)
    if np.linalg.norm(right) < 1e-9:  # looking straight down/up: any horizontal right will do
        right = np.zeros(3)
        right[b] = 1.0
    right /= np.linalg.norm(right)
    screen_up = np.cross(toward, right)
    return np.vstack([right, screen_up, toward])


def project(points: np.ndarray, elev: float, azim: float, up: str = "y"
            ) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic projection: ``(xy (n, 2), depth (n,))``, larger depth = nearer the camera.

    Parameters
    ----------
    points : (n, 3) array
        Centred on their mean before projecting.
    elev, azim : float
        The view, in degrees (see :func:`view_basis`).
    up : {"x", "y", "z"}
        The shape's vertical axis.
    """
    import numpy as np
    basis = view_basis(elev, azim, up)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points must be an (n, 3) array with n >= 1, got shape {points.shape}")
    centred = points - points.mean(axis=0)
    proj = centred @ basis.T
    return proj[:, :2], proj[:, 2]


# ---------------------------------------------------------------------------- helpers
#: The largest ``dpi`` and ``panel`` (inches) a plot accepts, and the most pixels a raster
#: picture may have (400 MB of RGBA): ``dpi=1e300`` asked Agg for an impossible canvas.
MAX_DPI = 1200.0
MAX_PANEL = 50.0
MAX_PIXELS = 10 ** 8


def _length(obj: Any) -> str:
    try:
        return str(len(obj))
    except TypeError:
        return "none"


def _triples(items: Any, name: str, what: str) -> list:
    """``items`` as a list of 3-tuples (``what`` names their parts, e.g. "cloud, field,
    title"), or a ValueError naming the entry ("not enough values to unpack" said nothing)."""
    if isinstance(items, (str, bytes)) or not hasattr(items, "__iter__"):
        raise ValueError(f"{name} must be a sequence of ({what}) triples, got "
                         f"{type(items).__name__}")
    items = list(items)
    for i, entry in enumerate(items):
        if not isinstance(entry, (tuple, list)) or len(entry) != 3:
            raise ValueError(f"{name}[{i}] must be a ({what}) triple, got "
                             f"{type(entry).__name__} of length {_length(entry)}")
    return items


def _check_up(up: Any) -> None:
    if not isinstance(up, str) or up not in ("x", "y", "z"):
        raise ValueError(f"up must be 'x', 'y' or 'z', got {up!r}")


def _text(value: Any, name: str) -> str | None:
    """A title or name as the figure shows it: ``None`` stays None, anything else is converted
    with ``str()`` as matplotlib's own ``set_title`` does (``title=123`` died in "sequence
    item 0: expected str instance"), and text that matplotlib would read as mathtext (an even
    number of unescaped ``$``) is parsed now, so a bad one is a one-line error naming the
    argument rather than a 4-line ValueError when the picture is drawn."""
    if value is None:
        return None
    text = value if isinstance(value, str) else str(value)
    from matplotlib import cbook

    if cbook.is_math_text(text):
        from matplotlib.mathtext import MathTextParser

        try:
            MathTextParser("path").parse(text)
        except ValueError as exc:
            lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
            why = lines[-1] if lines else "cannot be parsed"
            raise ValueError(f"{name} {text!r} is not valid mathtext ({why}); write \\$ for "
                             "a literal dollar sign") from None
    return text


def _degrees(value: Any, name: str) -> float:
    import numpy as np

    from ._args import is_real

    if not is_real(value) or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite angle in degrees, got {value!r}")
    return float(value)


def _check_view(view: Any, name: str = "view") -> tuple[float, float]:
    """An ``(elev, azim)`` pair of finite degrees (``views=[(1,)]`` died in an IndexError)."""
    if isinstance(view, (str, bytes)) or not hasattr(view, "__len__") or len(view) != 2:
        raise ValueError(f"{name} must be an (elev, azim) pair of angles in degrees, "
                         f"got {view!r}")
    return _degrees(view[0], f"{name}[0] (elev)"), _degrees(view[1], f"{name}[1] (azim)")


def _check_figure(*, dpi: Any, panel: Any, shade: Any = 0.0, clip: Any = None) -> None:
    """The options every cloud plot shares, checked by name before anything is drawn."""
    import numpy as np

    from ._args import is_real

    if not is_real(dpi) or not (np.isfinite(dpi) and 0 < dpi <= MAX_DPI):
        raise ValueError(f"dpi must be a number in (0, {MAX_DPI:g}], got {dpi!r}")
    if not is_real(panel) or not (np.isfinite(panel) and 0 < panel <= MAX_PANEL):
        raise ValueError(f"panel must be a size in inches in (0, {MAX_PANEL:g}], got {panel!r}")
    if not is_real(shade) or not 0.0 <= shade <= 1.0:  # NaN fails too
        raise ValueError(f"shade must be a number in [0, 1], got {shade!r}")
    if clip is not None and (not is_real(clip) or not 0 <= clip < 50):
        raise ValueError(f"clip must be a percentage in [0, 50) or None, got {clip!r}")


def _colormap(cmap: Any) -> Any:
    """A matplotlib colour map from its name (or a Colormap); a typo was matplotlib's
    KeyError, which did not say which argument it came from."""
    import matplotlib
    from matplotlib.colors import Colormap

    if isinstance(cmap, Colormap):
        return cmap
    if not isinstance(cmap, str) or cmap not in matplotlib.colormaps:
        import difflib

        close = difflib.get_close_matches(str(cmap), list(matplotlib.colormaps), n=3)
        hint = f"did you mean {', '.join(close)}?" if close else "e.g. viridis, magma, coolwarm"
        raise ValueError(f"cmap must be the name of a matplotlib colour map, got {cmap!r} "
                         f"({hint})")
    return matplotlib.colormaps[cmap]


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)  # headless Agg, whatever backend the user's matplotlib is set to
    return fig


def _save(fig: Any, path: str | os.PathLike | None, dpi: float) -> None:
    if path is None:
        return
    from .io.atomic import atomic_write

    # the format follows the file name (.png, .pdf, .svg, ...; none: PNG), never a PNG under
    # another format's name
    ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
    supported = fig.canvas.get_supported_filetypes()
    if ext and ext not in supported:
        raise ValueError(f"{os.fspath(path)}: cannot write a '.{ext}' picture; "
                         f"formats: {', '.join(sorted(supported))}")
    width, height = fig.get_size_inches() * dpi
    if (ext or "png") not in ("pdf", "ps", "eps", "svg", "svgz", "pgf") and \
            width * height > MAX_PIXELS:
        raise ValueError(f"{os.fspath(path)}: a {width:.0f}×{height:.0f}-pixel picture is over "
                         f"{MAX_PIXELS:.0e} pixels; lower dpi ({dpi:g}) or panel, or write a "
                         ".pdf or .svg")
    with atomic_write(path, "wb") as fh:
        # "tight" keeps titles that an equal-aspect panel pushed past the edge in the picture
        fig.savefig(fh, format=ext or "png", dpi=dpi, bbox_inches="tight", pad_inches=0.05)


def _as_points_and_fields(points_or_cloud: Any) -> tuple[np.ndarray, dict[str, np.ndarray], str | None]:
    from .cloud import PointCloud, check_points

    if isinstance(points_or_cloud, (str, os.PathLike)):
        from .io import read

        points_or_cloud = read(points_or_cloud)
    if isinstance(points_or_cloud, PointCloud):
        return points_or_cloud.points, points_or_cloud.fields, points_or_cloud.source
    pts, _ = check_points(points_or_cloud, min_points=1)
    return pts, {}, None


def _resolve_field(field: Any, fields: dict[str, np.ndarray], n: int, source: str | None
                   ) -> tuple[np.ndarray | None, str | None]:
    import numpy as np
    if field is None:
        return None, None
    if isinstance(field, str):
        if field not in fields:
            have = ", ".join(sorted(fields)) or "none"
            raise InputError(f"no per-point field {field!r} (fields: {have})", source)
        return np.asarray(fields[field]), field
    values = np.asarray(field)
    if values.dtype.kind not in "biuf":
        raise InputError(f"field must be per-point numbers, colours or a field's name; got "
                         f"{values.dtype} values ({type(field).__name__})", source)
    if values.ndim == 0 or len(values) != n or not (values.ndim == 1 or
                                                    (values.ndim == 2 and values.shape[1] == 3)):
        raise InputError(f"field has shape {values.shape}, expected ({n},) for {n} points "
                         f"(or ({n}, 3) colours)", source)
    return values, None


def _rgb_of(values: np.ndarray) -> np.ndarray:
    """An ``(n, 3)`` colour field as floats in [0, 1] (uint8 colours are divided by 255)."""
    import numpy as np
    rgb = values.astype(np.float64)
    return rgb / 255.0 if values.dtype.kind in "ui" or rgb.max() > 1.0 else np.clip(rgb, 0, 1)


def _colour_range(values: np.ndarray, clip: float | None) -> tuple[float, float]:
    import numpy as np
    finite = values[np.isfinite(values)]
    if len(finite) == 0:
        return 0.0, 1.0
    if clip:
        if not 0 < clip < 50:
            raise ValueError(f"clip must be a percentage in (0, 50), got {clip}")
        lo, hi = np.percentile(finite, [clip, 100 - clip])
        return float(lo), float(hi)
    return float(finite.min()), float(finite.max())


def _extend(values: Any, norm: Any) -> str:
    import numpy as np
    vals = np.asarray(values, dtype=np.float64)
    finite = vals[np.isfinite(vals)]
    if len(finite) == 0:
        return "neither"
    below, above = finite.min() < norm.vmin, finite.max() > norm.vmax
    return {(False, False): "neither", (True, False): "min", (False, True): "max"}.get(
        (bool(below), bool(above)), "both")


def default_point_size(n_visible: int, panel_inches: float) -> float:
    """Marker area (pt²) for ``n_visible`` points of unknown spacing in a panel.

    About half the points face the camera and the shape fills ~40 % of the panel, so each
    front point owns ~0.8·W²/n of it; markers 1.3x wider than that overlap into a surface.
    Used where the spacing is not measured (:func:`plot_cloud` measures it).

    Parameters
    ----------
    n_visible : int
        Points drawn in the panel.
    panel_inches : float
        Panel width in inches.

    Returns
    -------
    float
        Marker area in pt², clipped to [0.15, 40].
    """
    import numpy as np
    width_pt = panel_inches * 72.0
    return float(np.clip(1.35 * width_pt ** 2 / max(n_visible, 1), 0.15, 40.0))


def _display_spacing(points: np.ndarray) -> float:
    """A generous point spacing: the 90th percentile of nearest-distinct-neighbour distances.

    A high percentile rather than the mean, so sparse regions of an uneven sampling close too
    (measured on at most 20k sampled points).
    """
    import numpy as np
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return 0.0
    sample = points
    if len(points) > 20_000:
        sample = points[np.random.default_rng(0).choice(len(points), 20_000, replace=False)]
    dist, _ = cKDTree(points).query(sample, k=2)
    d = dist[:, 1]
    d = d[d > 0]
    return float(np.percentile(d, 90)) if len(d) else 0.0


#: Marker diameter as a multiple of that spacing: random (area-uniform) samplings have holes
#: several spacings wide. On the tutorial's 8k-point armadillo 2.0 left holes through which the
#: far side showed, 2.5 a few, 3.0 none without visible blur (docs/tutorial.md, Measurements).
SPACING_TO_DIAMETER = 3.0


def _draw_cloud(ax: Any, points: np.ndarray, rgb: np.ndarray, view: tuple[float, float], *,
                up: str, point_size: float | None, shade: float, panel: float,
                spacing: float | None = None) -> None:
    import numpy as np
    xy, depth = project(points, view[0], view[1], up)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = 0.04 * float((hi - lo).max() or 1.0)
    if point_size is None:
        spacing = _display_spacing(points) if spacing is None else spacing
        extent = float((hi - lo).max() + 2 * pad) or 1.0
        if spacing > 0:
            # the panel's longer side spans ``extent`` data units (aspect is equal)
            diameter_pt = SPACING_TO_DIAMETER * spacing * panel * 72.0 * 0.92 / extent
            point_size = float(np.clip(diameter_pt ** 2, 0.1, 60.0))
        else:
            point_size = default_point_size(len(points), panel)
    order = np.argsort(depth, kind="stable")  # painter's order: far first, near drawn on top
    colors = rgb[order]
    if shade > 0 and len(depth) > 1:
        span = float(depth.max() - depth.min()) or 1.0
        near = (depth[order] - depth.min()) / span
        colors = colors * ((1.0 - shade) + shade * near)[:, None]
    ax.scatter(xy[order, 0], xy[order, 1], c=np.clip(colors, 0, 1), s=point_size,
               marker="o", linewidths=0, edgecolors="none")
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()


# ---------------------------------------------------------------------------- clouds
def plot_cloud(points_or_cloud: Any, field: Any = None, *, path: str | os.PathLike | None = None,
               views: Sequence[tuple[float, float]] = DEFAULT_VIEWS, categorical: bool | None = None,
               cmap: str = "viridis", vmin: float | None = None, vmax: float | None = None,
               clip: float | None = None,
               point_size: float | None = None, shade: float = 0.35, up: str = "y",
               title: str | None = None, label: str | None = None, panel: float = 3.2,
               dpi: float = 100, max_points: int = MAX_PLOT_POINTS, seed: int = 0) -> Any:
    """Render a cloud coloured by a per-point field, from one or several views.

    Parameters
    ----------
    points_or_cloud : PointCloud, (n, 3) array, or a file to read
    field : (n,) array, (n, 3) colours, str or None
        Per-point values (a signature, labels, types, an edge indicator), colours (uint8, or
        floats in [0, 1]; e.g. ``cloud.colors``), or the name of a field of the cloud;
        ``None`` draws the shape in one colour.
    path : path, optional
        Write the picture there (atomically), in the format its extension names (``.png``,
        ``.pdf``, ``.svg``, ...; PNG without one).
    views : sequence of (elev, azim) in degrees
        One panel per view; see :func:`view_basis`.
    categorical : bool, optional
        Labels (palette + legend) or a scalar (colour map + colour bar); default guessed by
        :func:`is_categorical`. Label -1 and NaN values are grey.
    cmap, vmin, vmax : colour map and its range for scalar fields (default: the data range).
    clip : float, optional
        Percent clipped at each end of the colour range (e.g. 1: the 1st to 99th percentile),
        in [0, 50), for signatures whose few extreme values would flatten the rest; the
        colour bar then shows arrows.
    point_size : float, optional
        Marker area in pt², in (0, (72·panel)²] (at most a marker as wide as the panel);
        default: markers ``SPACING_TO_DIAMETER`` times the mean point spacing wide, so the
        surface closes.
    shade : float
        Depth cue in [0, 1]: far points are darkened by up to this fraction.
    up : {"x", "y", "z"}
        The shape's vertical axis (meshes from OBJ/OFF are usually y-up).
    title, label : figure title; the colour bar's (or legend's) label. Like every title and
        name of this module, a non-string is converted with ``str()`` (as matplotlib's
        ``set_title`` does), and ``$...$`` mathtext is checked before drawing (a bad one is a
        ``ValueError`` naming the argument; ``\\$`` is a literal dollar sign).
    panel : float
        Panel size in inches, in (0, ``MAX_PANEL``] (50).
    dpi : float
        Resolution of raster formats, in (0, ``MAX_DPI``] (1200; default 100); a raster
        picture over ``MAX_PIXELS`` (10⁸) pixels is refused.
    max_points : int
        Larger clouds are drawn from a seeded random subsample of this size (noted in the
        title); an integer ≥ 1.
    seed : int
        Seed of that subsample (default 0: the same points every time).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    from ._args import count, is_real
    from ._args import seed as checked_seed

    # every option checked by name before anything is read or drawn: a NaN dpi, a point size
    # of 1e300 (Agg hung for minutes) or a negative max_points died deep in matplotlib/NumPy
    _check_figure(dpi=dpi, panel=panel, shade=shade, clip=clip)
    if isinstance(views, (str, bytes)) or not hasattr(views, "__iter__"):
        raise ValueError(f"views must be a sequence of (elev, azim) pairs, got {views!r}")
    views = [_check_view(v, f"views[{i}]") for i, v in enumerate(views)]
    if not views:
        raise ValueError("views must name at least one (elev, azim) pair")
    max_points = count(max_points, "max_points")
    max_size = (72.0 * panel) ** 2  # pt²: a marker as wide as the panel
    if point_size is not None and (not is_real(point_size) or
                                   not (np.isfinite(point_size) and 0 < point_size <= max_size)):
        raise ValueError(f"point_size must be a marker area in pt² in (0, {max_size:.0f}] (a "
                         f"marker as wide as the panel) or None, got {point_size!r}")
    for name, value in (("vmin", vmin), ("vmax", vmax)):
        if value is not None and (not is_real(value) or not np.isfinite(value)):
            raise ValueError(f"{name} must be a finite number or None, got {value!r}")
    if vmin is not None and vmax is not None and vmin > vmax:
        raise ValueError(f"vmin must not exceed vmax, got vmin={vmin!r} > vmax={vmax!r}")
    if categorical is not None and not isinstance(categorical, (bool, np.bool_)):
        raise ValueError(f"categorical must be True, False or None, got {categorical!r}")
    checked_seed(seed)
    _colormap(cmap)
    title = _text(title, "title")
    points, fields, source = _as_points_and_fields(points_or_cloud)
    n = len(points)
    values, field_name = _resolve_field(field, fields, n, source)
    label = _text(label if label is not None else field_name, "label")

    note = None
    if n > max_points:
        keep = np.sort(np.random.default_rng(seed).choice(n, size=max_points, replace=False))
        note = f"{max_points:,} of {n:,} points shown"
    else:
        keep = slice(None)
    pts = points[keep]

    mappable = None
    legend: list[tuple[str | None, np.ndarray]] = []  # (label text, colour); None: unassigned
    if values is None:
        rgb = np.tile(PLAIN_RGB, (len(pts), 1))
    elif values.ndim == 2:
        rgb = _rgb_of(values)[keep]
    else:
        if categorical is None:
            categorical = is_categorical(values, name=field_name)
        if categorical:
            rgb_all, present = label_colors(values)
            rgb = rgb_all[keep]
            pal = palette(int((present >= 0).sum()))
            legend = [(_label_text(l), pal[i]) for i, l in enumerate(present[present >= 0])]
            if (present < 0).any():
                legend.append((None, np.array(UNASSIGNED_RGB)))
        else:
            from matplotlib.colors import Normalize
            from matplotlib.cm import ScalarMappable

            vals = np.asarray(values, dtype=np.float64)
            lo, hi = _colour_range(vals, clip)
            lo = vmin if vmin is not None else lo
            hi = vmax if vmax is not None else hi
            if hi <= lo:
                hi = lo + 1.0  # a constant field: one colour, but a valid colour bar
            norm = Normalize(lo, hi, clip=True)
            cm = _colormap(cmap)
            sub = vals[keep]
            rgb = cm(norm(np.where(np.isfinite(sub), sub, lo)))[:, :3]
            rgb[~np.isfinite(sub)] = UNASSIGNED_RGB
            mappable = ScalarMappable(norm=norm, cmap=cm)

    spacing = _display_spacing(pts) if point_size is None else None
    extra = 0.9 if (mappable is not None or legend) else 0.0
    fig = _figure(panel * len(views) + extra, panel + (0.35 if (title or note) else 0.0))
    axes = fig.subplots(1, len(views), squeeze=False)[0]
    for ax, view in zip(axes, views):
        _draw_cloud(ax, pts, rgb, view, up=up, point_size=point_size, shade=shade, panel=panel,
                    spacing=spacing)
        if len(views) > 1:
            ax.set_title(f"elev {view[0]:g}°, azim {view[1]:g}°", fontsize=8)
    if mappable is not None:
        cb = fig.colorbar(mappable, ax=list(axes), shrink=0.8, fraction=0.05, pad=0.02,
                          extend=_extend(values, mappable.norm))
        if label:
            cb.set_label(label)
    elif legend:
        from matplotlib.patches import Patch

        shown = legend if len(legend) <= 16 else legend[:15]
        handles = [Patch(color=c, label=("unassigned" if l is None else l)) for l, c in shown]
        if len(legend) > 16:
            handles.append(Patch(color="white", label=f"... {len(legend)} in all"))
        fig.legend(handles=handles, loc="outside right center", fontsize=7, frameon=False,
                   title=label or "label", title_fontsize=8)
    heading = " — ".join(s for s in (title, note) if s)
    if heading:
        fig.suptitle(heading, fontsize=10)
    _save(fig, path, dpi)
    return fig


def plot_panels(panels: Sequence[tuple[Any, Any, str]], *, path: str | os.PathLike | None = None,
                view: tuple[float, float] = DEFAULT_VIEWS[0], up: str = "y",
                cmap: str = "viridis", clip: float | None = None, shade: float = 0.35,
                panel: float = 2.6, colorbar: bool = True, title: str | None = None,
                dpi: float = 100) -> Any:
    """Several clouds or fields side by side: ``panels`` is a list of ``(cloud, field, title)``.

    For comparisons such as the HKS at several t, or a clean and a noisy cloud. Each panel has
    its own colour range (and a small colour bar, for scalar fields); labels get the palette.
    ``clip`` is as in :func:`plot_cloud`.

    Parameters
    ----------
    panels : sequence of (cloud, field, title)
        ``cloud`` a PointCloud, (n, 3) array or file; ``field`` as in :func:`plot_cloud`
        (None: one colour); ``title`` the panel's heading. Clouds over
        ``MAX_PLOT_POINTS`` are drawn from a seeded subsample.
    path : path, optional
        Write the picture there (atomically), in the format its extension names (``.png``,
        ``.pdf``, ``.svg``, ...; PNG without one).
    view : (elev, azim)
        One view for every panel, in degrees (see :func:`view_basis`).
    up : {"x", "y", "z"}
        The shapes' vertical axis.
    cmap : str
        Colour map of scalar fields.
    clip : float, optional
        Percent clipped at each end of each panel's colour range.
    shade : float
        Depth cue in [0, 1].
    panel : float
        Panel width in inches.
    colorbar : bool
        A small colour bar under each scalar panel (default True).
    title : str, optional
        Figure title.
    dpi : float
        Resolution of raster formats (default 100).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np
    panels = _triples(panels, "panels", "cloud, field, title")
    if not panels:
        raise ValueError("panels must not be empty")
    panels = [(c, f, _text(name, f"panels[{i}]'s title")) for i, (c, f, name) in enumerate(panels)]
    title = _text(title, "title")
    _check_figure(dpi=dpi, panel=panel, shade=shade, clip=clip)
    view = _check_view(view)
    _check_up(up)
    _colormap(cmap)
    # elongated shapes (a chain of spheres from the side) get shorter panels, not white bands
    aspect = 0.0
    for cloud, _, _ in panels:
        xy, _ = project(_as_points_and_fields(cloud)[0], view[0], view[1], up)
        ext = xy.max(axis=0) - xy.min(axis=0)
        aspect = max(aspect, float(ext[1] / ext[0]) if ext[0] > 0 else 1.0)
    height = panel * float(np.clip(aspect, 0.35, 1.3))
    fig = _figure(panel * len(panels), height + (0.45 if colorbar else 0.2) + (0.3 if title else 0))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    for ax, (cloud, field, name) in zip(axes, panels):
        pts, fields, source = _as_points_and_fields(cloud)
        values, field_name = _resolve_field(field, fields, len(pts), source)
        if len(pts) > MAX_PLOT_POINTS:
            keep = np.sort(np.random.default_rng(0).choice(len(pts), MAX_PLOT_POINTS, replace=False))
            pts, values = pts[keep], (None if values is None else values[keep])
        mappable = None
        if values is None:
            rgb = np.tile(PLAIN_RGB, (len(pts), 1))
        elif values.ndim == 2:
            rgb = _rgb_of(values)
        elif is_categorical(values, name=field_name):
            rgb, _ = label_colors(values)
        else:
            vals = np.asarray(values, dtype=np.float64)
            lo, hi = _colour_range(vals, clip)
            norm = Normalize(lo, hi if hi > lo else lo + 1.0, clip=True)
            cm = _colormap(cmap)
            rgb = cm(norm(np.where(np.isfinite(vals), vals, lo)))[:, :3]
            rgb[~np.isfinite(vals)] = UNASSIGNED_RGB
            mappable = ScalarMappable(norm=norm, cmap=cm)
        _draw_cloud(ax, pts, rgb, view, up=up, point_size=None, shade=shade, panel=panel)
        ax.set_title(name or "", fontsize=9)
        if colorbar:
            # every panel gets a colour bar's room (hidden for labels) so all keep one size
            shown = mappable if mappable is not None else ScalarMappable(cmap=_colormap(cmap))
            extend = _extend(vals, mappable.norm) if mappable is not None else "neither"
            cb = fig.colorbar(shown, ax=ax, orientation="horizontal", fraction=0.05, pad=0.02,
                              shrink=0.8, extend=extend)
            if mappable is None:
                cb.ax.set_visible(False)
            else:
                cb.ax.tick_params(labelsize=6)
                cb.formatter.set_powerlimits((-2, 3))
                cb.update_ticks()
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, path, dpi)
    return fig


# ---------------------------------------------------------------------------- diagrams
def plot_persistence_diagram(diagram: Any, tau: float | None = None, *,
                             path: str | os.PathLike | None = None, title: str | None = None,
                             dpi: float = 100) -> Any:
    """The 0-dimensional persistence diagram of a superlevel-set filtration.

    Each cluster is a point (birth, death) below the diagonal; clusters that never die
    (``death = -inf``) sit on the bottom edge as triangles. With ``tau`` the line
    ``death = birth - tau`` is drawn: clusters below it (lifespan > τ) are the segments kept.

    Parameters
    ----------
    diagram : PersistenceDiagram or Segmentation
        With ``births`` and ``deaths`` arrays (e.g. ``Segmentation.diagram``), or a
        persistence segmentation, whose diagram is drawn.
    tau : float, optional
        The persistence threshold τ ≥ 0 to draw; clusters are then coloured kept / merged.
    path : path, optional
        Write the picture there (atomically), in the format its extension names (``.png``,
        ``.pdf``, ``.svg``, ...; PNG without one).
    title : str, optional
        Default: "persistence diagram (N clusters)".
    dpi : float
        Resolution of raster formats (default 100).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    from ._args import is_real

    if not (hasattr(diagram, "births") and hasattr(diagram, "deaths")) and \
            getattr(diagram, "diagram", None) is not None:
        diagram = diagram.diagram  # a persistence Segmentation: its diagram
    if not (hasattr(diagram, "births") and hasattr(diagram, "deaths")):
        what = ("a Segmentation without a diagram (only the persistence segmentation has "
                "one)" if hasattr(diagram, "labels") else type(diagram).__name__)
        raise TypeError("plot_persistence_diagram: diagram must be a PersistenceDiagram "
                        "(Segmentation.diagram) or a persistence Segmentation, got " + what)
    if tau is not None and (not is_real(tau) or not np.isfinite(tau) or tau < 0):
        # a lifespan (birth - death) is never negative: a negative τ kept every cluster
        raise ValueError(f"tau must be a finite number >= 0 or None, got {tau!r}")
    title = _text(title, "title")
    _check_figure(dpi=dpi, panel=1.0)
    births = np.asarray(diagram.births, dtype=np.float64)
    deaths = np.asarray(diagram.deaths, dtype=np.float64)
    finite = np.isfinite(deaths)
    fig = _figure(4.4, 4.2)
    ax = fig.subplots()
    values = np.concatenate([births, deaths[finite]]) if len(births) else np.array([0.0, 1.0])
    lo, hi = float(values.min()), float(values.max())
    span = (hi - lo) or 1.0
    bottom = lo - 0.08 * span
    ax.plot([bottom, hi + 0.05 * span], [bottom, hi + 0.05 * span], color="0.6", lw=1,
            label="birth = death")
    kept = (births - deaths) > tau if tau is not None else np.ones(len(births), bool)
    for mask, colour, name in ((kept, "C3", "kept"), (~kept, "C0", "merged")):
        m = mask & finite
        if m.any():
            ax.scatter(births[m], deaths[m], s=18, color=colour,
                       label=name if tau is not None else "cluster", zorder=3)
    if (~finite).any():
        ax.scatter(births[~finite], np.full((~finite).sum(), bottom), marker="v", s=40,
                   color="C3", clip_on=False, zorder=4, label="never dies")
    if tau is not None:
        xs = np.array([bottom + tau, hi + 0.05 * span])
        ax.plot(xs, xs - tau, color="C3", ls="--", lw=1, label=f"τ = {tau:.3g}")
    ax.set_xlim(bottom, hi + 0.05 * span)
    ax.set_ylim(bottom, hi + 0.05 * span)
    ax.set_xlabel("birth (signature value at the peak)")
    ax.set_ylabel("death (value where it merges)")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title or f"persistence diagram ({len(births)} clusters)", fontsize=10)
    _save(fig, path, dpi)
    return fig


def plot_balance(types: Any, *, path: str | os.PathLike | None = None, title: str | None = None,
                 dpi: float = 100) -> Any:
    """The clustering-balance curve of :class:`SegmentTypes`, its minimum marked.

    ``types.balance[k-1]`` is the balance with k types; the number of types chosen is the
    curve's minimum (Jung et al. 2003).

    Parameters
    ----------
    types : SegmentTypes or Segmentation
        From :func:`pcshape.group_segments` (its ``balance`` and ``n_types``), or a
        segmentation made with ``segment(..., types=...)``, which keeps one.
    path : path, optional
        Write the picture there (atomically), in the format its extension names (``.png``,
        ``.pdf``, ``.svg``, ...; PNG without one).
    title : str, optional
        Default: "N segments → K types".
    dpi : float
        Resolution of raster formats (default 100).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    if not hasattr(types, "balance") and hasattr(getattr(types, "params", None), "get") and \
            types.params.get("types") is not None:
        types = types.params["types"]  # segment(..., types=...) keeps its SegmentTypes there
    dropped = getattr(types, "params", {}).get("types_dropped") if hasattr(
        getattr(types, "params", None), "get") else None
    if dropped is not None and not hasattr(types, "balance"):
        # remove_small_segments removed the types it could not regroup: say so, not "got a
        # Segmentation", which the caller did pass as documented
        raise ValueError(f"plot_balance: this segmentation has no types any more ({dropped}); "
                         "group its segments again with pcshape.group_segments(seg)")
    if not (hasattr(types, "balance") and hasattr(types, "n_types")):
        raise TypeError("plot_balance: types must be a SegmentTypes (pcshape.group_segments(seg)"
                        ", or a Segmentation from segment(..., types=...)), got "
                        f"{type(types).__name__}")
    title = _text(title, "title")
    _check_figure(dpi=dpi, panel=1.0)
    balance = np.asarray(types.balance, dtype=np.float64)
    ks = np.arange(1, len(balance) + 1)
    fig = _figure(4.6, 3.2)
    ax = fig.subplots()
    ok = np.isfinite(balance)
    ax.plot(ks[ok], balance[ok], "o-", color="C0", ms=4)
    if ok.any():
        best = int(np.nanargmin(balance))
        ax.scatter([ks[best]], [balance[best]], s=90, facecolors="none", edgecolors="C3",
                   linewidths=2, zorder=3, label=f"minimum: {ks[best]} types")
        ax.legend(fontsize=8)
    ax.set_xlabel("number of types")
    ax.set_ylabel("clustering balance")
    ax.set_title(title or f"{len(balance)} segments → {types.n_types} types", fontsize=10)
    if len(ks) <= 30:
        ax.set_xticks(ks)
    _save(fig, path, dpi)
    return fig


def plot_spectrum(eig: Any, *, path: str | os.PathLike | None = None, title: str | None = None,
                  dpi: float = 100) -> Any:
    """Eigenvalues λ_i against i, with Weyl's law λ_i ≈ 4π i / area for comparison.

    The area is the total mass (Σ A_i/3 over the points' triangle areas); a spectrum that
    bends away from the line early signals too small a neighbourhood or a noisy operator.

    Parameters
    ----------
    eig : Eigensystem
        Its ``values`` and ``mass``.
    path : path, optional
        Write the picture there (atomically), in the format its extension names (``.png``,
        ``.pdf``, ``.svg``, ...; PNG without one).
    title : str, optional
        Default: "spectrum (k eigenpairs)".
    dpi : float
        Resolution of raster formats (default 100).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    from .signatures import _eig_floats

    # an operator: "no attribute 'values'"; a dict or NpzFile: "not 'method'" from float()
    values = _eig_floats(eig, "plot_spectrum")
    title = _text(title, "title")
    _check_figure(dpi=dpi, panel=1.0)
    idx = np.arange(len(values))
    fig = _figure(4.6, 3.2)
    ax = fig.subplots()
    ax.plot(idx, values, ".", color="C0", ms=4, label="λ_i")
    area = float(np.sum(eig.mass)) if getattr(eig, "mass", None) is not None else 0.0
    if area > 0:
        ax.plot(idx, 4 * np.pi * idx / area, "--", color="C3", lw=1,
                label=f"Weyl 4πi/area (area {area:.3g})")
    ax.set_xlabel("i")
    ax.set_ylabel("eigenvalue λ_i")
    ax.legend(fontsize=8)
    ax.set_title(title or f"spectrum ({len(values)} eigenpairs)", fontsize=10)
    _save(fig, path, dpi)
    return fig


def plot_retrieval(query_cloud: Any, matches: Sequence[tuple[str, Any, float]], *,
                   path: str | os.PathLike | None = None, query_name: str | None = None,
                   view: tuple[float, float] = DEFAULT_VIEWS[0], up: str = "y",
                   panel: float = 2.2, title: str | None = None, dpi: float = 100) -> Any:
    """A retrieval sheet: the query, then each match with its name and distance.

    ``matches`` is a list of ``(name, cloud, distance)``, best first (the top 5 in the paper's
    figure); a cloud is a PointCloud, an ``(n, 3)`` array or a file to read. Each shape gets
    its own panel and scale.

    Parameters
    ----------
    query_cloud : PointCloud, (n, 3) array or a file to read
        The query shape, drawn first (in orange).
    matches : sequence of (name, cloud, distance)
        As above.
    path : path, optional
        Write the picture there (atomically), in the format its extension names (``.png``,
        ``.pdf``, ``.svg``, ...; PNG without one).
    query_name : str, optional
        Shown in the query's panel title.
    view : (elev, azim)
        One view for every panel, in degrees.
    up : {"x", "y", "z"}
        The shapes' vertical axis.
    panel : float
        Panel width in inches.
    title : str, optional
        Figure title.
    dpi : float
        Resolution of raster formats (default 100).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import numpy as np

    from ._args import is_real

    matches = _triples(matches, "matches", "name, cloud, distance")
    for i, entry in enumerate(matches):
        if not is_real(entry[2]):
            raise ValueError(f"matches[{i}]: the distance must be a number, got {entry[2]!r}")
    _check_figure(dpi=dpi, panel=panel)
    view = _check_view(view)
    _check_up(up)
    title = _text(title, "title")
    query_name = _text(query_name, "query_name")  # query_name=5: "can only concatenate str"
    panels = [(f"query{': ' + query_name if query_name else ''}", query_cloud, None)]
    panels += [(_text(name, f"matches[{i}]'s name"), cloud, float(dist))
               for i, (name, cloud, dist) in enumerate(matches)]
    fig = _figure(panel * len(panels), panel + 0.5)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for i, (ax, (name, cloud, dist)) in enumerate(zip(axes, panels)):
        pts, _, _ = _as_points_and_fields(cloud)
        if len(pts) > MAX_PLOT_POINTS:
            pts = pts[np.random.default_rng(0).choice(len(pts), MAX_PLOT_POINTS, replace=False)]
        rgb = np.tile((0.93, 0.55, 0.25) if i == 0 else PLAIN_RGB, (len(pts), 1))
        _draw_cloud(ax, pts, rgb, view, up=up, point_size=None, shade=0.45, panel=panel)
        ax.set_title(name if dist is None else f"{i}. {name}\nd = {dist:.4g}", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, path, dpi)
    return fig


# ---------------------------------------------------------------------------- command line
def add_png_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--png OUT.png`` (a picture of the computed field) to a command's parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("--png", metavar="OUT.png", default=None,
                        help="also write a picture of the result (the cloud coloured by it)")


def save_field_png(args: argparse.Namespace, cloud: Any, field: Any, *,
                   title: str | None = None, **kwargs: Any) -> str | None:
    """Write ``args.png`` when the user asked for it; return its path (or None).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed arguments (``args.png`` from :func:`add_png_argument`; absent or None:
        nothing is written).
    cloud : PointCloud or (n, 3) array
    field : array, str or None
        As in :func:`plot_cloud`.
    title : str, optional
        Figure title.
    **kwargs
        Passed on to :func:`plot_cloud`.
    """
    out = getattr(args, "png", None)
    if not out:
        return None
    plot_cloud(cloud, field, path=out, title=title, **kwargs)
    return os.fspath(out)


__all__ = ["plot_cloud", "plot_panels", "plot_persistence_diagram", "plot_balance", "plot_spectrum",
           "plot_retrieval", "add_png_argument", "save_field_png", "palette", "is_categorical",
           "label_colors", "project", "view_basis", "default_point_size"]
