"""The point cloud: an ``(n, 3)`` float64 array plus optional per-point fields."""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, NamedTuple

import numpy as np

from ._args import count, is_real, user_stacklevel
from ._args import seed as _seed
from .errors import InputError, PcshapeWarning

MIN_POINTS = 4


#: the libraries whose objects carry their points in ``.vertices`` (trimesh.PointCloud,
#: trimesh.Trimesh, Open3D's TriangleMesh): others' ``.vertices`` are something else
#: (scipy.spatial.Voronoi's are the Voronoi vertices, not the input points; ConvexHull's are
#: indices), so they are not taken for coordinates
VERTICES_FROM = ("trimesh", "open3d")


def _vertices_of(values: Any) -> Any:
    """``values.vertices`` for an object of :data:`VERTICES_FROM` that is not array-like but
    carries its points there (``trimesh.PointCloud``, ``trimesh.Trimesh``: what
    ``trimesh.load`` returns), else ``values``. Neither library is imported; NumPy made
    "setting an array element with a sequence" of such an object."""
    if isinstance(values, (np.ndarray, list, tuple, dict, str, bytes)) or \
            hasattr(values, "__array__") or hasattr(values, "__array_interface__"):
        return values  # a DataFrame's .vertices would be a column
    module = type(values).__module__ or ""
    if module.split(".")[0] not in VERTICES_FROM:
        return values
    vertices = getattr(values, "vertices", None)
    return values if vertices is None else vertices


def _as_float(values: Any, name: str, path: Any = None, *, vertices: bool = True) -> np.ndarray:
    """``values`` as float64, or an :class:`InputError` saying why not (a path, text, complex
    numbers), shared by :func:`check_points` and :class:`PointCloud`. An object with a
    ``.vertices`` array (a trimesh point cloud or mesh) gives its vertices. May return
    ``values`` itself or a view of it: :func:`_unshared` makes the copy where that matters."""
    if isinstance(values, (str, bytes, os.PathLike)):
        # np.asarray("bunny.ply", float) fails with "could not convert string to float"
        raise InputError(f"{name} must be a PointCloud or an (n, 3) array, got the path "
                         f"{os.fsdecode(values)!r}: read it with pcshape.read(path)", path)
    if vertices:  # coordinates, not normals
        values = _vertices_of(values)
    if np.iscomplexobj(values):
        # NumPy drops the imaginary part with only a ComplexWarning
        raise InputError(f"{name} must be real numbers, got a complex array", path)
    try:
        return np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric (n, 3) array ({exc})", path) from None


def _may_share(arr: np.ndarray, source: Any) -> bool:
    """Whether ``arr``, made from the caller's ``source``, may share its memory: an array
    that overlaps it, or anything an ``__array__`` object (a DataFrame, trimesh's vertices)
    handed out; a conversion from a list or a tuple is new."""
    if isinstance(source, np.ndarray):
        return bool(np.may_share_memory(arr, source))
    return not isinstance(source, (list, tuple))


def _unshared(arr: np.ndarray, source: Any) -> np.ndarray:
    """``arr``, made from the caller's ``source``, as a C-contiguous array no one else holds:
    copied when it may share ``source``'s memory, never twice (a conversion from float32 or a
    list is already new). Stored arrays stay writeable (a read-only one would make numba
    compile every kernel again, ~60 s cold), so an alias let a later in-place write to the
    caller's buffer change a validated cloud or operator: frames streamed into one buffer gave
    three clouds equal to the last frame."""
    out = np.ascontiguousarray(arr)
    return out.copy() if _may_share(out, source) else out


class _Owned:
    """An array that pcshape code made and hands over to a :class:`PointCloud`: stored as is,
    not copied (``PointCloud(_Owned(a))``). For new arrays only, never the caller's."""

    __slots__ = ("array",)

    def __init__(self, array: np.ndarray) -> None:
        self.array = array


def _take(value: Any, convert: Any) -> np.ndarray:
    """``convert(value)``, copied unless ``value`` is :class:`_Owned` or the conversion made a
    new array (:func:`_unshared`)."""
    if isinstance(value, _Owned):
        return np.ascontiguousarray(convert(value.array))
    return _unshared(convert(value), value)


def check_points(points: Any, *, name: str = "points", min_points: int = MIN_POINTS,
                 drop_nonfinite: bool = False, path: str | os.PathLike | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Validate once, at the door: return ``(points, kept_mask)``.

    ``points`` becomes a C-contiguous ``(n, 3)`` float64 array of its own (a copy where it
    would share the input's memory, so that writing to the input later cannot change it).
    Rows with NaN or inf are dropped with a :class:`PcshapeWarning` when ``drop_nonfinite``
    is true, else they are an :class:`InputError`. ``kept_mask`` marks, in the input's order,
    the rows that were kept.

    Parameters
    ----------
    points : array-like
        Coordinates of shape (n, 3), or an object with such a ``.vertices`` array (a
        ``trimesh.PointCloud``; a ``trimesh.Trimesh``'s vertices only, see
        :func:`pcshape.sample_mesh` to sample its surface). A path (str, bytes, path-like)
        is refused with a hint to read it with :func:`pcshape.read`.
    name : str
        What the messages call the array (default ``"points"``).
    min_points : int
        Fewest rows accepted after dropping non-finite ones (default 4: the operators need
        a neighbourhood); fewer is an :class:`InputError`.
    drop_nonfinite : bool
        Drop rows with NaN or inf with a :class:`PcshapeWarning` (True) or refuse them with
        an :class:`InputError` (False, the default).
    path : str or path-like, optional
        The file the points came from: named in every error and warning.

    Returns
    -------
    points : (m, 3) float64 array
        C-contiguous, only the kept rows; never a view of the input.
    kept_mask : (n,) bool array
        True for the input rows that were kept.
    """
    min_points = count(min_points, "min_points", minimum=0)
    arr = _as_float(points, name, path)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (n, 3), got {arr.shape}", path)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        bad = int((~finite).sum())
        if not drop_nonfinite:
            raise InputError(f"{name} has {bad} row(s) with NaN or inf", path)
        where = f"{os.fspath(path)}: " if path is not None else ""
        # at the user's line, whether they called check_points or pcshape.read
        warnings.warn(f"{where}dropped {bad} of {len(arr)} points with NaN/inf coordinates",
                      PcshapeWarning, stacklevel=user_stacklevel())
        arr = arr[finite]
    if len(arr) < min_points:
        raise InputError(f"{name} has {len(arr)} valid point(s); at least {min_points} are needed", path)
    return _unshared(arr, points), finite


def power_of_two_near(x: float) -> float:
    """The power of two nearest ``x`` > 0 on a log scale, within float64's range: a scale
    that divides exactly. ``2.0 ** round(log2(x))`` overflowed (OverflowError) from
    x ≈ 1.27e308, where the nearest power is 2^1024."""
    return float(np.ldexp(1.0, int(np.clip(np.round(np.log2(x)), -1074, 1023))))


def lexicographic_order(points: np.ndarray) -> np.ndarray:
    """Indices that sort ``points`` by x, then y, then z (stable: copies keep their row order).

    Computing in this order makes a result depend on the points, not on the order of the
    rows they came in (the voxel subsample, the robust adapter, farthest-point sampling's
    start)."""
    points = np.asarray(points)
    return np.lexsort((points[:, 2], points[:, 1], points[:, 0]))


def nearest_distinct_distances(points: np.ndarray, *,
                               exact: tuple[np.ndarray, np.ndarray] | None = None
                               ) -> tuple[np.ndarray, np.ndarray]:
    """``(d, inverse)``: for each distinct position of ``points``, the distance to the nearest
    other position (NaN when there is only one), and each point's position (``np.unique``'s
    inverse). Copies of a point cannot hide its neighbours: a KD-tree query for the 9 nearest
    saw only copies where a point had 9 of them (8 cube corners repeated 25 times were "all
    identical"), and storage so coarse that nearly every point is a copy of another left no
    distance at all. ``exact``: ``np.unique(points, axis=0, return_inverse=True)``, where the
    caller has it."""
    from scipy.spatial import cKDTree

    if exact is None:
        exact = np.unique(np.asarray(points, dtype=np.float64), axis=0, return_inverse=True)
    uniq, inverse = exact[0], np.ravel(exact[1])
    if len(uniq) < 2:
        return np.full(len(uniq), np.nan), inverse
    dist, _ = cKDTree(uniq, balanced_tree=False).query(uniq, k=2)
    return dist[:, 1], inverse


def distinct_spacing(points: np.ndarray) -> float | None:
    """The mean distance from a point to its nearest *distinct* point; None if all coincide
    (:func:`nearest_distinct_distances`, spread back over the copies)."""
    d, inverse = nearest_distinct_distances(points)
    if len(d) < 2:
        return None
    return float(d[inverse].mean())


SUBSAMPLE_METHODS = ("voxel", "farthest", "random")


def _voxel_cells(points: np.ndarray, size: float) -> tuple[np.ndarray, int]:
    """The cubic cell of side ``size`` each point falls in: ``(cell id per point, cells)``,
    ids numbered 0..cells-1 in the order of the cells' keys."""
    lo = points.min(axis=0)
    key = np.floor((points - lo) / size).astype(np.int64)
    if int(key.max(initial=0)) < (1 << 21):
        # one int64 per cell (21 bits an axis), much faster to sort than rows of three
        packed = (key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2]
        _, cell = np.unique(packed, return_inverse=True)
    else:
        _, cell = np.unique(key, axis=0, return_inverse=True)
    cell = np.ravel(cell)
    return cell, int(cell.max(initial=-1)) + 1


def _voxel_size_for(points: np.ndarray, n_target: int, *, tol: float = 0.02,
                    iterations: int = 40) -> float:
    """A cell size whose grid has at most ``n_target`` occupied cells and, where the grid's
    steps allow, no fewer than ``(1 - tol) n_target`` (a run sized to a memory budget can
    ask for n and get no more); the closest count found otherwise, under n if any was.

    Secant steps in log-log space (the count falls like size^-d, d ≈ 2 on a surface, 3 in
    a volume, measured from the last two tries) inside a bracket that bisection keeps
    shrinking when a step would leave it. (``pcshape.solvers.voxel_subsample`` does a
    looser search, d fixed at 2 and 5 % either side, for the fast eigensolver.)
    """
    extent = float((points.max(axis=0) - points.min(axis=0)).max())
    if extent <= 0:
        return 1.0
    goal = n_target * (1.0 - tol / 2)           # aim inside the accepted band
    size = extent / np.sqrt(n_target)
    small, big = 0.0, np.inf          # sizes known to give too many / too few cells
    best, best_key = size, (True, np.inf)   # key: (over n_target, distance to it)
    prev = None
    for _ in range(iterations):
        count = _voxel_cells(points, size)[1]
        key = (count > n_target, abs(count - n_target))
        if key < best_key:
            best, best_key = size, key
        if (1.0 - tol) * n_target <= count <= n_target:
            break
        if count > n_target:
            small = max(small, size)
        else:
            big = min(big, size)
        d = 2.0
        if prev is not None and prev[1] != count and prev[0] != size:
            d = -np.log(count / prev[1]) / np.log(size / prev[0])
            d = float(np.clip(d, 1.0, 3.0)) if np.isfinite(d) else 2.0
        prev = (size, count)
        step = size * (count / goal) ** (1.0 / d)
        if not small < step < big:
            step = np.sqrt(small * big) if np.isfinite(big) and small > 0 else (
                2.0 * size if count > n_target else 0.5 * size)
        size = step
    return float(best)


def voxel_representatives(points: np.ndarray, size: float) -> np.ndarray:
    """Sorted indices of one point per occupied cubic cell of side ``size``: the point
    nearest the centroid of the cell's points (ties: the lexicographically smallest
    coordinates), so that a voxel subsample keeps real samples rather than averaged positions.

    The same points in any row order give the same kept points: everything is computed in
    the coordinates' lexicographic order (by index, the two points of a cell, always an exact
    tie, were decided by which came first, and the centroid's sums by the order of the rows:
    28 of 983 representatives of a mechanical part changed under a permutation).
    """
    canonical = lexicographic_order(points)
    pts = points[canonical]
    cell, cells = _voxel_cells(pts, size)
    counts = np.bincount(cell, minlength=cells).astype(np.float64)
    centroid = np.stack([np.bincount(cell, weights=pts[:, j], minlength=cells)
                         for j in range(3)], axis=1) / counts[:, None]
    d2 = ((pts - centroid[cell]) ** 2).sum(axis=1)
    order = np.lexsort((np.arange(len(pts)), d2, cell))
    first = np.ones(len(order), dtype=bool)
    first[1:] = cell[order][1:] != cell[order][:-1]
    return np.sort(canonical[order[first]]).astype(np.int64)


class Subsample(NamedTuple):
    """A subsample of a cloud (:meth:`PointCloud.subsample`) and where its points came from.

    Attributes
    ----------
    cloud : PointCloud
        The kept points, with their normals, colours and fields; ``source`` as the original's.
    index : (m,) int64 array
        Each kept point's index into the original cloud's points: ``original.points[index]
        == cloud.points``. Sorted for ``voxel`` and ``random``; in selection order for
        ``farthest`` (every prefix is itself a farthest-point sample).
    voxel : float or None
        The cell size used (``voxel`` method), in the cloud's units; else None.
    """

    cloud: "PointCloud"
    index: np.ndarray
    voxel: float | None


@dataclass(frozen=True, eq=False)
class PointCloud:
    """A 3D point cloud.

    The cloud owns its arrays: arrays given to it that it would otherwise share with the
    caller (float64 coordinates, uint8 colours, fields, a mask) are copied, so a later write
    to the caller's buffer does not change the cloud, and clouds derived from it
    (:meth:`normalized`, :meth:`with_noise`, :meth:`subset`) share no array with it. The
    stored arrays are writeable; writing to them changes the cloud, as with any NumPy array.

    ``points`` may also be an object with a ``.vertices`` (n, 3) array: a
    ``trimesh.PointCloud``, or a ``trimesh.Trimesh``, of which only the vertices are used
    (:func:`pcshape.sample_mesh` samples a mesh's surface instead).

    Attributes
    ----------
    points : (n, 3) float64
        Coordinates.
    normals : (n, 3) float64 or None
        Normals read from the file, when it had them.
    colors : (n, 3) uint8 or None
        RGB colours read from the file, when it had them.
    fields : dict[str, (n,) array]
        Any other per-point fields from the file (intensity, curvature, labels...).
    source : str or None
        The file the cloud was read from.
    valid_mask : (n_input,) bool or None
        For a cloud read from a file: which of the file's points were kept (finite).
        Outputs written "in input order" use it to put back the dropped points.
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    source: str | None = None
    valid_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        source = self.source
        pts = _take(self.points, lambda v: _as_float(v, "points", source))
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"points must have shape (n, 3), got {pts.shape}", self.source)
        object.__setattr__(self, "points", pts)
        n = len(pts)
        if self.normals is not None:
            normals = _take(self.normals, lambda v: _as_float(v, "normals", source, vertices=False))
            if normals.shape != (n, 3):
                raise InputError(f"normals must have shape ({n}, 3), got {normals.shape}",
                                 self.source)
            object.__setattr__(self, "normals", normals)
        if self.colors is not None:
            def as_rgb(given: Any) -> np.ndarray:
                colors = np.asarray(given)
                if colors.ndim != 2 or colors.shape != (n, 3):
                    raise InputError(f"colors must have shape ({n}, 3), got {colors.shape}",
                                     source)
                if colors.dtype != np.uint8:
                    # floats in [0, 1] are scaled; anything else is clipped to 0..255
                    if colors.dtype.kind == "f" and colors.size and np.nanmax(colors) <= 1.0:
                        colors = colors * 255.0
                    colors = np.clip(np.nan_to_num(np.rint(colors.astype(np.float64))), 0, 255)
                    colors = colors.astype(np.uint8)
                return colors

            object.__setattr__(self, "colors", _take(self.colors, as_rgb))
        if not isinstance(self.fields, Mapping):
            raise TypeError(f"fields must be a mapping of name -> (n,) array, got "
                            f"{type(self.fields).__name__}")
        fields = {}
        for key, value in self.fields.items():
            if isinstance(value, _Owned):
                arr = np.asarray(value.array)
            else:
                arr = np.asarray(value)
                if _may_share(arr, value):
                    arr = arr.copy()  # the layout as given (fields are written, not computed on)
            if arr.ndim == 0 or len(arr) != n:
                rows = len(arr) if arr.ndim else 0
                raise InputError(f"field {key!r} has {rows} rows for {n} points", self.source)
            fields[key] = arr
        object.__setattr__(self, "fields", fields)
        if self.valid_mask is not None:
            mask = _take(self.valid_mask, lambda v: np.asarray(v, dtype=bool))
            if mask.ndim != 1 or int(mask.sum()) != n:
                raise InputError(f"valid_mask must mark exactly the {n} kept rows, it marks "
                                 f"{int(mask.sum())}", self.source)
            object.__setattr__(self, "valid_mask", mask)

    # ------------------------------------------------------------------ basics
    @classmethod
    def from_points(cls, points: Any, **kwargs: Any) -> "PointCloud":
        """Validate ``points`` (finite, ``(n, 3)``, or an object with such ``.vertices``, as
        :func:`check_points`) and wrap them; the cloud owns a copy of them."""
        pts, _ = check_points(points)
        return cls(_Owned(pts), **kwargs)  # check_points' array is new: one copy, not two

    def __len__(self) -> int:
        return len(self.points)

    @property
    def n_points(self) -> int:
        return len(self.points)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The axis-aligned bounding box ``(lower, upper)``."""
        return self.points.min(axis=0), self.points.max(axis=0)

    def subset(self, index: np.ndarray) -> "PointCloud":
        """The cloud restricted to ``index`` (an index array or a boolean mask), fields too."""
        index = np.asarray(index)
        n = len(self.points)
        if index.dtype == bool:
            if index.shape != (n,):
                raise ValueError(f"a boolean index must have one entry per point ({n}), got "
                                 f"shape {index.shape}")
        elif index.size == 0:
            index = index.astype(np.int64)
        elif index.dtype.kind not in "iu" or index.ndim != 1:
            raise ValueError(f"index must be a 1-D array of point indices or a boolean mask, "
                             f"got {index.dtype} of shape {index.shape}")
        elif index.min() < -n or index.max() >= n:
            bad = int(index.max()) if index.max() >= n else int(index.min())
            raise ValueError(f"index {bad} is out of range for a cloud of {n} points")
        # indexing makes new arrays: handed over, not copied again
        pick = (lambda a: None if a is None else _Owned(a[index]))
        return replace(self, points=_Owned(self.points[index]), normals=pick(self.normals),
                       colors=pick(self.colors),
                       fields={k: _Owned(v[index]) for k, v in self.fields.items()},
                       valid_mask=None)

    def subsample(self, n: int | None = None, *, voxel: float | None = None,
                  method: str = "voxel", seed: int | None = 0) -> Subsample:
        """A smaller cloud of original points: ``(cloud, index, voxel)``, a :class:`Subsample`.

        Like Open3D's ``voxel_down_sample`` / ``farthest_point_down_sample`` /
        ``random_down_sample``, except that every kept point is one of this cloud's points
        (``index`` says which) and keeps its normal, colour and fields.

        Parameters
        ----------
        n : int, optional
            How many points to keep. ``voxel``: the cell size is searched so that at most
            ``n`` cells are occupied, and no fewer than 0.98 n where the grid's steps allow
            (on a few hundred points they may not: the closest count then); ``farthest``:
            exactly ``n`` (fewer when the cloud has fewer distinct positions); ``random``:
            exactly ``n``. ``n >= len(self)`` keeps every point.
        voxel : float, optional
            ``voxel`` method only, instead of ``n``: the cell side, in the cloud's units.
        method : {"voxel", "farthest", "random"}
            ``voxel`` (default): one point per occupied cubic cell, the one nearest the cell's
            centroid: near-uniform in space whatever the scanner's density, deterministic.
            ``farthest``: farthest-point sampling (deterministic, compiled; O(n·m) time).
            ``random``: ``n`` points uniformly at random without replacement (``seed``).
        seed : int or None
            ``random`` only: the seed (default 0: reproducible; None: fresh entropy).

        Returns
        -------
        Subsample
            ``cloud``, ``index`` into this cloud's points, and the ``voxel`` size used.

        Examples
        --------
        >>> import pcshape
        >>> cloud = pcshape.datasets.load("sphere", n=20_000)   # a unit sphere
        >>> sub = cloud.subsample(2_000)            # voxel grid: 0.98 n to n points
        >>> 1_960 <= len(sub.cloud) <= 2_000
        True
        >>> seg = pcshape.segment(sub.cloud)        # segment the subsample; seg.peak's
        >>> rows = sub.index[seg.peak]              # points are these rows of the original
        >>> bool((cloud.points[rows] == sub.cloud.points[seg.peak]).all())
        True
        >>> small = cloud.subsample(voxel=0.1)      # one point per 0.1 x 0.1 x 0.1 cell
        >>> small.voxel
        0.1
        """
        from ._args import count, positive

        if not isinstance(method, str) or method not in SUBSAMPLE_METHODS:
            raise ValueError(f"subsample method must be one of {', '.join(SUBSAMPLE_METHODS)}, "
                             f"got {method!r}")
        if n is not None and voxel is not None:
            raise ValueError("subsample takes n or voxel, not both")
        if voxel is not None:
            if method != "voxel":
                raise ValueError(f"voxel= is the cell size of method 'voxel'; method "
                                 f"{method!r} takes n")
            voxel = positive(voxel, "voxel")
            extent = float((self.points.max(axis=0) - self.points.min(axis=0)).max())
            if not extent / voxel < 2.0 ** 52:
                # cell numbers past 2^52 are no longer exact integers (1e-300 gave 2 cells)
                raise ValueError(f"voxel {voxel:g} is too small for the cloud's extent "
                                 f"{extent:g}: over 2^52 cells per axis")
        elif n is None:
            raise ValueError("subsample needs n (points to keep)"
                             + (" or voxel (the cell size)" if method == "voxel" else ""))
        else:
            n = count(n, "n")
        if seed is not None and method == "random":
            seed = _seed(seed)  # the one seed rule (_args.seed), as with_noise's
        total = len(self.points)
        size = None
        if n is not None and n >= total:
            index = np.arange(total, dtype=np.int64)
        elif method == "voxel":
            size = voxel if voxel is not None else _voxel_size_for(self.points, n)
            index = voxel_representatives(self.points, size)
        elif method == "farthest":
            from .segmentation.heatwalk import farthest_point_sample

            index = np.asarray(farthest_point_sample(self.points, n), dtype=np.int64)
        else:
            rng = np.random.default_rng(seed)
            index = np.sort(rng.choice(total, size=n, replace=False)).astype(np.int64)
        return Subsample(self.subset(index), index, None if size is None else float(size))

    @property
    def n_input(self) -> int:
        """Rows in the original input (kept and dropped); ``n_points`` when nothing was dropped."""
        return len(self.points) if self.valid_mask is None else len(self.valid_mask)

    def to_input_order(self, values: Any, fill: Any = -1) -> np.ndarray:
        """Per-point ``values`` spread back over the input's rows, ``fill`` where dropped.

        E.g. segment labels written for the original file: ``cloud.to_input_order(labels)``
        has one row per row of the file, -1 for the NaN points :func:`pcshape.read` dropped.
        """
        values = np.asarray(values)
        if values.ndim == 0 or len(values) != len(self.points):
            rows = len(values) if values.ndim else 0
            raise ValueError(f"values have {rows} rows for {len(self.points)} points")
        if not is_real(fill):  # a string fill made the whole result a string array
            raise ValueError(f"fill must be a number, got {fill!r}")
        if self.valid_mask is None:
            return values.copy()
        out_dtype = np.result_type(values.dtype, np.min_scalar_type(fill))
        out = np.full((len(self.valid_mask),) + values.shape[1:], fill, dtype=out_dtype)
        out[self.valid_mask] = values
        return out

    # ---------------------------------------------------------------- geometry
    def spacing(self) -> float:
        """ε: the mean distance from a point to its nearest neighbour.

        (The operators' kernel scale, ``LaplaceOperator.epsilon``, reads ε differently: as the
        spacing of an even sampling of the same density, about twice this on random samples.)
        Exact duplicates are skipped (the distance to the nearest *distinct* point is used),
        so that repeated points in a scan do not drive ε to zero.
        """
        if len(self.points) < 2:
            raise InputError("spacing needs at least 2 points", self.source)
        eps = distinct_spacing(self.points)
        if eps is None:
            raise InputError("all points are identical: the spacing is zero", self.source)
        return eps

    def normalized(self) -> "PointCloud":
        """Scale into the unit bounding box, as the paper does.

        Translates the box's lower corner to the origin and divides by the box's largest
        side, so the aspect ratio is kept and the longest side becomes 1.
        """
        lo, hi = self.bounds()
        with np.errstate(over="ignore", invalid="ignore"):
            size = float((hi - lo).max())
        if not np.isfinite(size):
            # coordinates near ±1.7e308: hi - lo overflows (it used to be called "zero size")
            raise InputError("cannot normalise: the bounding box's size overflows float64 "
                             f"(coordinates up to {float(np.abs(self.points).max()):.3g})",
                             self.source)
        if size <= 0:
            raise InputError("cannot normalise: the bounding box has zero size", self.source)
        # the normals, colours and fields are copied (replace() passes this cloud's, which
        # the new cloud must not share); the new points are handed over
        return replace(self, points=_Owned((self.points - lo) / size))

    def with_noise(self, p: float, seed: int | None = 0) -> "PointCloud":
        """Add Gaussian noise with σ = p·ε per coordinate (the paper's model-scale noise).

        Only the coordinates move: normals, colours and fields are kept as they were (copies
        of them), so the normals stay those of the clean surface (a ground truth to compare
        the noisy cloud's estimates with; the operators estimate their own from the points).

        Parameters
        ----------
        p : float
            Noise level, finite and >= 0, in units of :meth:`spacing`.
        seed : int, None or numpy.random.Generator
            An integer >= 0 (default 0: reproducible), None (fresh entropy), as every seed
            in pcshape; or a ``numpy.random.Generator``, which is drawn from (and advanced).
        """
        if not (is_real(p) and np.isfinite(p) and p >= 0):
            raise ValueError(f"noise level p must be a finite number >= 0, got {p}")
        if isinstance(seed, np.random.Generator):
            rng = seed
        else:
            try:
                seed = _seed(seed)
            except ValueError:  # 1.5 / True / -1 reached NumPy, whose message named no argument
                raise ValueError(f"seed must be a non-negative integer, None or a "
                                 f"numpy.random.Generator, got {seed!r}") from None
            rng = np.random.default_rng(seed)
        sigma = p * self.spacing()
        noisy = self.points + rng.normal(scale=sigma, size=self.points.shape)
        return replace(self, points=_Owned(noisy))

    # ------------------------------------------------------------------ output
    def write(self, path: str | os.PathLike, **per_point_fields: Any) -> None:
        """Write to ``.ply`` (fields as scalar properties, plus colours), ``.xyz`` or ``.npy``.

        The file is written atomically: to a temporary file beside it, then renamed.
        """
        from .io import write_cloud

        write_cloud(path, self, **per_point_fields)
