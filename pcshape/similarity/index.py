"""A shape database: descriptors with names and class labels, nearest-shape queries, ``.npz`` files."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from .._args import user_stacklevel
from ..errors import InputError
from .descriptors import KINDS, Descriptor, FeatureVector, _plain, distance_function

FORMAT = "pcshape.shapeindex/1"


@dataclass(frozen=True, eq=False)
class QueryResult:
    """The ``top`` closest shapes of a query, closest first.

    Attributes
    ----------
    names : list[str]
    distances : (top,) float64
    labels : list[str or None]
    indices : (top,) int64
        Positions in the index.
    """

    names: list[str]
    distances: np.ndarray
    labels: list[str | None]
    indices: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self):
        return iter(zip(self.names, self.distances.tolist(), self.labels))


class ShapeIndex:
    """Descriptors of named shapes, all of one kind and built with the same parameters.

    Parameters
    ----------
    kind : str
        The descriptor kind (``"feature_vector"``, ``"shapedna"``, ``"hks_histogram"``, ``"d2"``).
    params : dict, optional
        The descriptor parameters every entry must have (``Descriptor.params``); taken from
        the first descriptor added when not given.
    build : dict, optional
        How a shape becomes a descriptor (:func:`pcshape.similarity.pipeline.build_params`);
        needed to query with a shape or a file rather than a descriptor.

    Notes
    -----
    A descriptor whose kind or params differ from the index's is refused (``ValueError``)
    by :meth:`add` and :meth:`query`: distances between descriptors built differently
    (another t, another operator, another k) mean nothing. With ``build``, the entries'
    params must also be what ``build`` gives (``ValueError`` from the constructor and the
    first :meth:`add`; :meth:`load` calls such a file corrupt), else no query with a file
    could match them. The file format is described in ``docs/similarity.md``.
    """

    def __init__(self, kind: str, params: dict[str, Any] | None = None,
                 build: dict[str, Any] | None = None):
        if kind not in KINDS:
            raise ValueError(f"unknown descriptor kind {kind!r}; choose one of {', '.join(KINDS)}")
        _check_build(kind, None if build is None else _plain(build))
        if params is not None and build is not None:
            _check_params(kind, _plain(params), _plain(build))
        self.kind = kind
        self.params = None if params is None else _plain(params)
        self.build = None if build is None else _plain(build)
        self._names: list[str] = []
        self._labels: list[str | None] = []
        self._values: list[np.ndarray] = []
        self._n_valid: list[int] = []
        self._stacked: np.ndarray | None = None
        #: :func:`pcshape.batch.code_fingerprint` of the code that described the shapes
        #: (set by ``pcshape index``; ``None`` where unknown)
        self.code: str | None = None

    # --------------------------------------------------------------------- contents
    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: str) -> bool:
        return name in self._names

    @property
    def names(self) -> list[str]:
        return list(self._names)

    @property
    def labels(self) -> list[str | None]:
        return list(self._labels)

    @property
    def values(self) -> np.ndarray:
        """All descriptors stacked, ``(n, *descriptor_shape)``."""
        if self._stacked is None:
            self._stacked = (np.stack(self._values) if self._values
                             else np.zeros((0,)))
        return self._stacked

    def descriptor(self, name: str) -> Descriptor:
        """The stored descriptor of ``name``."""
        try:
            i = self._names.index(name)
        except ValueError:
            raise KeyError(f"no shape named {name!r} in the index") from None
        return self._make(self._values[i], self._n_valid[i])

    def _make(self, values: np.ndarray, n_valid: int) -> Descriptor:
        if self.kind == "feature_vector":
            return FeatureVector(kind=self.kind, values=values, params=dict(self.params or {}),
                                 n_valid=int(n_valid))
        return Descriptor(kind=self.kind, values=values, params=dict(self.params or {}))

    def check(self, descriptor: Descriptor) -> None:
        """Raise ``ValueError`` unless ``descriptor`` is comparable with the index's entries."""
        if not isinstance(descriptor, Descriptor):
            raise TypeError(f"expected a Descriptor, got {type(descriptor).__name__}")
        if descriptor.kind != self.kind:
            raise ValueError(f"this index holds {self.kind!r} descriptors; got a "
                             f"{descriptor.kind!r} descriptor")
        if self.params is not None:
            got = _plain(descriptor.params)
            if got != self.params:
                diff = sorted(k for k in set(got) | set(self.params)
                              if got.get(k) != self.params.get(k))
                shown = "; ".join(f"{k}={got.get(k)!r} (index: {self.params.get(k)!r})" for k in diff)
                raise ValueError(f"descriptor built with incompatible parameters: {shown}"
                                 f"{_hint(diff)}")
        if not np.isfinite(np.asarray(descriptor.values, dtype=np.float64)).all():
            raise ValueError("descriptor has NaN or inf values (its shape could not be described)")
        expected = _shape_of(self.kind, self.params if self.params is not None
                             else _plain(descriptor.params))
        if expected is not None and np.shape(descriptor.values) != expected:
            # a descriptor whose values disagree with its own params: load calls such a file
            # corrupt, so save must never write one
            raise ValueError(f"descriptor shape {np.shape(descriptor.values)} differs from "
                             f"the {expected} its params give")
        if self._values and np.shape(descriptor.values) != self._values[0].shape:
            raise ValueError(f"descriptor shape {np.shape(descriptor.values)} differs from the "
                             f"index's {self._values[0].shape}")

    def add(self, name: str, descriptor: Descriptor, label: str | None = None) -> None:
        """Add a named shape (a non-empty string without NUL; names are unique) with an
        optional class label (a string)."""
        _check_text(name, "a shape name", "a string")
        if not name:
            raise ValueError("a shape name must not be empty")
        if label is not None:
            _check_text(label, "a label", "a string or None")
        if name in self._names:
            raise ValueError(f"a shape named {name!r} is already in the index")
        self.check(descriptor)
        if self.params is None:
            if self.build is not None:  # else a query with a file could never match it
                _check_params(self.kind, _plain(descriptor.params), self.build)
            self.params = _plain(descriptor.params)
        values = np.array(descriptor.values, dtype=np.float64)
        self._names.append(name)
        self._labels.append(label)
        self._values.append(values)
        self._n_valid.append(int(descriptor.n_valid) if isinstance(descriptor, FeatureVector)
                             else len(values))
        self._stacked = None

    # ---------------------------------------------------------------------- queries
    def distances(self, descriptor: Descriptor) -> np.ndarray:
        """Distance from ``descriptor`` to every entry, in index order."""
        self.check(descriptor)
        fn = distance_function(self.kind)
        q = np.asarray(descriptor.values, dtype=np.float64)
        return np.array([fn(q, v) for v in self._values], dtype=np.float64)

    def query(self, shape: Any, top: int = 5) -> QueryResult:
        """The ``top`` closest shapes to ``shape``, closest first (ties: index order).

        ``shape`` is a :class:`Descriptor` or — when the index records its build
        parameters — a PointCloud, an ``(n, 3)`` array or a file path, described with them.
        """
        from .._args import count

        top = count(top, "top")
        if len(self) == 0:
            raise ValueError("the index is empty")
        if not isinstance(shape, Descriptor):
            if self.build is None:
                raise ValueError("this index does not record how its descriptors were built; "
                                 "query it with a descriptor")
            from .pipeline import describe

            self.warn_if_other_code()
            shape = describe(shape, self.build)
        d = self.distances(shape)
        order = np.argsort(d, kind="stable")[:top]
        return QueryResult(names=[self._names[i] for i in order], distances=d[order],
                           labels=[self._labels[i] for i in order], indices=order.astype(np.int64))

    def warn_if_other_code(self, source: str | os.PathLike | None = None) -> None:
        """Warn (``PcshapeWarning``) when the index was described by other code than this;
        ``source``, the index's file, starts the message ("DB: this index was built ...")."""
        import warnings

        from ..batch import code_fingerprint
        from ..errors import PcshapeWarning

        if self.code is not None and self.code != code_fingerprint():
            where = "" if source is None else f"{os.fspath(source)}: "
            warnings.warn(f"{where}this index was built by another version of pcshape (code {self.code}, "
                          f"this one {code_fingerprint()}): the query is described by this one, "
                          "so distances may not compare like with like; rebuild it with "
                          "'pcshape index'", PcshapeWarning, stacklevel=user_stacklevel())

    def distance_matrix(self) -> np.ndarray:
        """All pairwise distances, ``(n, n)``, symmetric with a zero diagonal."""
        fn = distance_function(self.kind)
        n = len(self)
        d = np.zeros((n, n))
        for i in range(n):
            for j in range(i + 1, n):
                d[i, j] = d[j, i] = fn(self._values[i], self._values[j])
        return d

    # ------------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> None:
        """Write the index to one ``.npz`` file (atomically).

        Arrays: ``format``, ``kind``, ``params`` and ``build`` (JSON strings), ``names``,
        ``labels`` (``""`` where ``has_label`` is false), ``has_label``, ``values``
        ``(n, *shape)``, ``n_valid`` and ``code`` (the describing code's fingerprint, ``""`` if
        unknown) — readable by any NumPy, no pickles.
        """
        from ..io.atomic import atomic_write

        labels = ["" if lab is None else lab for lab in self._labels]
        shape = self._values[0].shape if self._values else (0,)
        values = self.values if self._values else np.zeros((0, *shape))
        with atomic_write(path, "wb") as fh:
            np.savez(fh, format=np.array(FORMAT), kind=np.array(self.kind),
                     params=np.array(json.dumps(self.params, sort_keys=True)),
                     build=np.array(json.dumps(self.build, sort_keys=True)),
                     names=np.array(self._names, dtype=str),
                     labels=np.array(labels, dtype=str),
                     has_label=np.array([lab is not None for lab in self._labels], dtype=bool),
                     values=values, n_valid=np.array(self._n_valid, dtype=np.int64),
                     code=np.array(self.code or ""))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ShapeIndex":
        """Read an index written by :meth:`save` (``InputError`` for anything else)."""
        path = os.fspath(path)
        if not os.path.exists(path):
            raise InputError("no such shape index", path)
        try:
            with open(path, "rb") as fh:
                magic = fh.read(4)
        except OSError as exc:
            raise InputError(f"cannot read shape index: {exc.strerror}", path) from None
        if magic != b"PK\x03\x04":  # an .npz is a zip archive
            raise InputError("not a pcshape shape index (.npz written by 'pcshape index')", path)
        try:
            # our own handle: NumPy leaks its own when a torn archive fails to open
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
                if "format" not in data or str(data["format"]) != FORMAT:
                    raise InputError("not a pcshape shape index (.npz written by 'pcshape index')", path)
                kind = str(data["kind"])
                params = json.loads(str(data["params"]))
                build = json.loads(str(data["build"]))
                names_raw, labels_raw = data["names"], data["labels"]
                has_label = np.asarray(data["has_label"])
                values = np.asarray(data["values"])
                n_valid = np.asarray(data["n_valid"])
                code = str(data["code"]) if "code" in data else ""  # older files: unknown
        except InputError:
            raise
        except KeyError as exc:  # NumPy: "labels is not a file in the archive"
            missing = str(exc.args[0]).split(" is not a file")[0] if exc.args else "?"
            raise InputError(f"corrupt shape index: it has no {missing!r} array (pcshape "
                             "index writes them all; rebuild it)", path) from None
        except Exception as exc:  # zip errors, bad JSON
            raise InputError(f"cannot read shape index ({type(exc).__name__}: {exc})", path) from None
        params, build = _before_scale(kind, params, build)
        build = _before_merge(kind, params, build)
        build = _before_cloud_points(build)
        names, labels, values, n_valid = _checked_contents(
            kind, params, build, names_raw, labels_raw, has_label, values, n_valid, path)
        index = cls(kind, params, build)
        index._names, index._labels = names, labels
        index._values = [values[i] for i in range(len(values))]
        index._n_valid = n_valid.tolist()
        index.code = code or None
        return index

    @classmethod
    def from_descriptors(cls, items: Iterable[tuple[str, Descriptor, str | None]],
                         build: dict[str, Any] | None = None) -> "ShapeIndex":
        """An index of ``(name, descriptor, label)`` triples (kind from the first)."""
        items = list(items)
        if not items:
            raise ValueError("no descriptors given")
        bad = next((i for i, item in enumerate(items)
                    if not isinstance(item, (tuple, list)) or len(item) != 3), None)
        if bad is not None:
            raise TypeError(f"items must be (name, descriptor, label) triples; item {bad} is "
                            f"{type(items[bad]).__name__}")
        index = cls(items[0][1].kind, build=build)
        for name, descriptor, label in items:
            index.add(name, descriptor, label)
        return index

    def __repr__(self) -> str:
        return f"ShapeIndex({self.kind!r}, {len(self)} shapes)"


# where a descriptor's shape comes from its params (files written by pcshape have them)
_SHAPE_PARAMS = {"feature_vector": ("n_points", "n_times"), "shapedna": ("k",),
                 "hks_histogram": ("n_times", "bins"), "d2": ("bins",)}


def _hint(diff: list[str]) -> str:
    """What to do about the two params keys a plain call records (see _NOT_OF_A_BUILD)."""
    from .descriptors import _params_hint

    return _params_hint(diff)


def _shape_of(kind: str, params: Any) -> tuple[int, ...] | None:
    """The values' shape ``params`` give a ``kind`` descriptor (None where they do not say)."""
    keys = _SHAPE_PARAMS.get(kind, ())
    if not isinstance(params, dict) or not all(isinstance(params.get(k), int) for k in keys):
        return None
    return tuple(params[k] for k in keys)


def _before_cloud_points(build: Any) -> Any:
    """The build of a file written before ``cloud_points``: its point clouds were described
    from every point, which the build then says (``CLOUD_POINTS_ALL``), so that a query
    cloud is described like the entries rather than thinned to today's default."""
    from .pipeline import CLOUD_POINTS_ALL

    if isinstance(build, dict) and "cloud_points" not in build:
        return {**build, "cloud_points": CLOUD_POINTS_ALL}
    return build


def _before_scale(kind: str, params: Any, build: Any) -> tuple[Any, Any]:
    """The records of a file written before the descriptors had ``scale``: its feature vectors
    and HKS histograms were scaled by the axis-aligned bounding box, ``scale="box"``, which
    is said in both records (so that a query with a file is described the same way) instead
    of leaving the new default to describe queries unlike the entries."""
    from .pipeline import descriptor_defaults

    if kind not in ("feature_vector", "hks_histogram") or not isinstance(params, dict):
        return params, build
    # what those descriptors recorded: every parameter of today's but scale (hand-made
    # descriptors may record fewer, and are left as they are)
    if "scale" in params or not set(descriptor_defaults(kind)) - {"scale"} <= set(params):
        return params, build
    params = {**params, "scale": "box"}
    if isinstance(build, dict) and build.get("descriptor", "feature_vector") == kind:
        old = build.get("descriptor_params", {})
        if isinstance(old, dict) and "scale" not in old:
            build = {**build, "descriptor_params": {**old, "scale": "box"}}
    return params, build


def _before_merge(kind: str, params: Any, build: Any) -> Any:
    """The build of a file written while ``build_params`` put a feature vector's
    ``descriptor_params`` in place of the build default ``{"t": 0.005}`` instead of merging
    them (``pcshape index --scale S`` without ``-t``): its entries were described with the
    function's default t = 0.001, which its ``params`` record and its build does not. The
    build is given that t, so that a query is described as the entries were (today's merge
    would give it 0.005 and ``load`` would call the file corrupt); rebuilding the database
    with ``pcshape index`` recomputes every file with t = 0.005."""
    from .pipeline import descriptor_defaults

    if kind != "feature_vector" or not isinstance(params, dict) or not isinstance(build, dict):
        return build
    old = build.get("descriptor_params")
    if (build.get("descriptor", "feature_vector") != kind or not isinstance(old, dict)
            or "t" in old or params.get("t") != descriptor_defaults(kind)["t"]):
        return build
    return {**build, "descriptor_params": {**old, "t": params["t"]}}


def _check_text(value: Any, what: str, kinds: str) -> None:
    """A name or a label: a string (``kinds`` says what else its caller accepts), no NUL."""
    if not isinstance(value, str):
        raise TypeError(f"{what} must be {kinds}, got {type(value).__name__}")
    if "\0" in value:
        raise ValueError(f"{what} must not contain NUL characters, got {value!r}")


def _check_build(kind: str, build: Any) -> None:
    """ValueError unless ``build`` is None or valid build parameters for ``kind`` descriptors:
    checked where an index is made as well as where one is read, so that ``save`` cannot
    write a file that ``load`` calls corrupt."""
    if build is None:
        return
    from .pipeline import build_params

    if not isinstance(build, dict):
        raise ValueError(f"build is not a JSON object but {type(build).__name__}")
    try:
        checked = build_params(**build)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"build parameters: {exc}") from None
    if checked["descriptor"] != kind:
        raise ValueError(f"built for {checked['descriptor']!r} descriptors but holds {kind!r} "
                         "ones")


#: params keys a descriptor records only when made otherwise than ``describe()`` makes it
#: (absent, as in files written before them: ``op`` given, the operator's default settings)
_NOT_OF_A_BUILD = {"parts": "the shape's own parts (op given)",
                   "operator_params": "the operator's defaults"}


def _check_params(kind: str, params: dict[str, Any], build: dict[str, Any]) -> None:
    """ValueError unless ``params`` (the entries' descriptor parameters) are what ``build``
    gives: its ``descriptor_params`` over the descriptor's defaults, its ``method`` as the
    operator, its ``k`` as the eigenpairs and its non-default ``bandwidth`` as the
    ``operator_params``. An index whose two records disagree loaded, and
    every query with a file failed with "descriptor built with incompatible parameters".

    Only the keys ``params`` has are compared (descriptors made by hand may record fewer);
    ShapeDNA's ``k`` is clamped to the non-zero eigenvalues a shape has, so it may be smaller
    than asked, never larger.
    """
    from .pipeline import build_descriptor_params, build_params

    full = build_params(**build)
    expected = build_descriptor_params(kind, full)
    diff = []
    for key in sorted(set(params) & set(expected)):
        got, want = params[key], expected[key]
        if kind == "shapedna" and key == "k":
            if not (isinstance(got, int) and 1 <= got <= min(int(want), int(full["k"]))):
                diff.append(f"k={got!r} (the build asks for at most {min(want, full['k'])})")
        elif got != want:
            diff.append(f"{key}={got!r} (the build gives {want!r})")
    # describe() passes op and builds the operator with its defaults: a record of parts
    # left in or of other operator settings is no descriptor of this build
    for key in sorted(set(params) & set(_NOT_OF_A_BUILD)):
        if key not in expected:
            diff.append(f"{key}={params[key]!r} (the build gives {_NOT_OF_A_BUILD[key]})")
    # a build of other operator settings (bandwidth "local") gives every spectral
    # descriptor its operator_params: a record of the operator without them is of the defaults
    if "operator" in params and "operator_params" in expected and "operator_params" not in params:
        diff.append(f"operator_params absent, the operator's defaults (the build gives "
                    f"{expected['operator_params']!r})")
    if diff:
        raise ValueError("the descriptors' parameters disagree with the build parameters the "
                         f"index records: {'; '.join(diff)}")


def _checked_contents(kind, params, build, names, labels, has_label, values, n_valid, path):
    """The arrays of an index file, checked: a damaged file is an InputError naming it, not
    a NumPy or AttributeError at the first query, nor garbage distances."""
    def bad(what: str) -> InputError:
        return InputError(f"corrupt shape index: {what}", path)

    if kind not in KINDS:
        raise bad(f"unknown descriptor kind {kind!r} (known: {', '.join(KINDS)})")
    if params is not None and not isinstance(params, dict):
        raise bad(f"params is not a JSON object but {type(params).__name__}")
    try:
        _check_build(kind, build)
        if isinstance(params, dict) and build is not None:
            _check_params(kind, params, build)
    except ValueError as exc:
        raise bad(str(exc)) from None
    for label, array in (("names", names), ("labels", labels)):
        if array.ndim != 1 or (array.size and array.dtype.kind != "U"):
            raise bad(f"{label} is not a list of strings ({array.dtype}, shape {array.shape})")
    if has_label.ndim != 1 or (has_label.size and has_label.dtype.kind != "b"):
        raise bad(f"has_label is not a list of booleans ({has_label.dtype})")
    if n_valid.ndim != 1 or (n_valid.size and n_valid.dtype.kind not in "iu"):
        raise bad(f"n_valid is not a list of integers ({n_valid.dtype})")
    n = len(names)
    if not (len(labels) == len(has_label) == len(values) == len(n_valid) == n):
        raise bad("array lengths disagree")
    names = [str(s) for s in names]
    if any(not s for s in names):
        raise bad("a shape name is empty")
    seen: set[str] = set()
    for s in names:
        if s in seen:
            raise bad(f"the shape name {s!r} appears twice")
        seen.add(s)
    labels = [str(s) if has else None for s, has in zip(labels, has_label)]
    if n == 0:
        return names, labels, np.zeros((0,)), np.zeros(0, dtype=np.int64)
    if params is None:
        raise bad("entries without descriptor params")
    if values.dtype.kind not in "iuf":
        raise bad(f"values are not real numbers ({values.dtype})")
    values = values.astype(np.float64)
    if values.ndim < 2:
        raise bad(f"values have shape {values.shape}, not (shapes, *descriptor)")
    keys = _SHAPE_PARAMS[kind]
    if all(isinstance(params.get(k), int) for k in keys):
        expected = tuple(params[k] for k in keys)
        if values.shape[1:] != expected:
            raise bad(f"{kind} descriptors of these params are {expected}, the values "
                      f"{values.shape[1:]}")
    finite = np.isfinite(values.reshape(n, -1)).all(axis=1)
    if not finite.all():
        shown = ", ".join(repr(names[i]) for i in np.flatnonzero(~finite)[:3])
        raise bad(f"NaN or inf values in {int((~finite).sum())} of {n} descriptors ({shown})")
    if ((n_valid < 0) | (n_valid > values.shape[1])).any():
        raise bad(f"n_valid outside 0..{values.shape[1]}")
    return names, labels, values, n_valid.astype(np.int64)
