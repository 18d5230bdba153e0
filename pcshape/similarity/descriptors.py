"""Shape descriptors and their distances.

* :func:`feature_vector` — the paper's persistent-HKS feature vector (section "Feature Points
  and Feature Vectors", after Dey et al. 2010), compared by :func:`shape_distance`;
* :func:`shapedna` — the area-normalised spectrum (Reuter et al. 2006);
* :func:`hks_histogram` — histograms of the scale-normalised HKS at a few times;
* :func:`d2_distribution` — the D2 shape distribution (Osada et al. 2002), no Laplacian.

Every descriptor is a :class:`Descriptor` (``kind``, ``values``, ``params``); two descriptors
are comparable only when kind and params agree (:func:`descriptor_distance` refuses the
rest). Scale: eigenvalues are rescaled as if the cloud had been normalised to size 1
(``λ · s²``; s is √(area) by default, the paper's longest side of the bounding box with
``scale="box"``, see :data:`SCALES`), so the times mean the same whatever the cloud's units
and orientation. See ``docs/similarity.md`` for the measurements that chose the defaults.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._args import check_same_operator, count, expect, is_real, positive, user_stacklevel

FEATURE_VECTOR = "feature_vector"
SHAPEDNA = "shapedna"
HKS_HISTOGRAM = "hks_histogram"
D2 = "d2"
KINDS = (FEATURE_VECTOR, SHAPEDNA, HKS_HISTOGRAM, D2)
#: parts of the neighbour graph under this fraction of the points are strays (the paper's 1 %)
MIN_COMPONENT = 0.01


def _plain(params: dict[str, Any]) -> dict[str, Any]:
    """``params`` as plain JSON types (what an index stores and compares)."""
    return json.loads(json.dumps(params, sort_keys=True, default=_to_json))


def _to_json(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


@dataclass(frozen=True, eq=False)
class Descriptor:
    """A whole-shape descriptor.

    Attributes
    ----------
    kind : str
        ``"feature_vector"``, ``"shapedna"``, ``"hks_histogram"`` or ``"d2"``.
    values : ndarray
        The descriptor itself (shape fixed by ``params``).
    params : dict
        Everything that determined it (descriptor parameters and the operator / eigensystem
        it came from); descriptors are comparable only when their params are equal. Besides
        the operator's method and the eigenpairs, the spectral descriptors record
        ``operator_params`` (the operator's non-default settings) and, for ShapeDNA and the
        HKS histogram computed without ``op``, ``"parts": "all"``; each is absent when it
        is what :func:`pcshape.similarity.describe` does (``op`` given, default operator).
    """

    kind: str
    values: np.ndarray
    params: dict[str, Any] = field(default_factory=dict)

    def distance(self, other: "Descriptor") -> float:
        """:func:`descriptor_distance` to ``other``.

        Parameters
        ----------
        other : Descriptor
            Of the same kind and parameters.
        """
        return descriptor_distance(self, other)


@dataclass(frozen=True, eq=False)
class FeatureVector(Descriptor):
    """The paper's feature vector: HKS of the persistent feature points at several times.

    Attributes
    ----------
    values : (n_points, n_times) float64
        Row i: the HKS of feature point i at ``times`` (log-scaled, or scaled to a maximum
        of 1: see :func:`feature_vector`); rows ordered by persistence (most persistent
        first). Rows ``n_valid:`` are padding (zeros) for shapes with fewer than
        ``n_points`` persistent maxima.
    n_valid : int
        Number of genuine feature points.
    peaks : (n_valid,) int64
        Index (into the cloud) of each feature point: the maximum of the HKS at ``t`` in its
        persistent cluster.
    persistence : (n_valid,) float64
        Lifespan of each feature point's cluster in the superlevel-set filtration of the
        HKS at ``t`` (``inf`` for the global maximum), relative to the HKS range over the
        points kept by ``min_component``.
    times : (n_times,) float64
        The times of the columns, in units of the shape's size s (``params["scale"]``, as
        ``t``): with the default ``"area"`` the shape scaled to unit area, so the HKS of the
        cloud itself at ``times * A`` (A the area of the parts kept by ``min_component``);
        unit-box units only for ``"box"``.
    """

    n_valid: int = 0
    peaks: np.ndarray | None = None
    persistence: np.ndarray | None = None
    times: np.ndarray | None = None


# ----------------------------------------------------------------------------- helpers
#: the ways to measure a shape's size s for unit-size times (``scale=`` of :func:`feature_vector`
#: and :func:`hks_histogram`; docs/similarity.md, "Scale"). Each is 1 on the unit square (a
#: face of the unit box) and scales with the shape.
SCALES = ("area", "box", "pca_box", "rms")
#: the RMS distance of the unit square from its centre, √(1/12 + 1/12)
_RMS_UNIT_SQUARE = float(np.sqrt(1.0 / 6.0))


def _check_scale(scale: Any) -> str:
    if not isinstance(scale, str) or scale not in SCALES:
        raise ValueError(f"scale must be one of {', '.join(repr(s) for s in SCALES)}, "
                         f"got {scale!r}")
    return scale


def _box_scale(points: np.ndarray) -> float:
    """s: the longest side of the bounding box (1 for a cloud already in the unit box)."""
    points = np.asarray(points, dtype=np.float64)
    s = float((points.max(axis=0) - points.min(axis=0)).max())
    if not np.isfinite(s) or s <= 0:
        raise ValueError("the cloud's bounding box has zero size")
    return s


def _shape_scale(scale: str, points: np.ndarray | None, mass: np.ndarray) -> float:
    """The size s of the shape (``points`` and their ``mass``, the kept parts only) under
    ``scale`` (one of :data:`SCALES`); every one is 1 on the unit square and proportional
    to a uniform scaling of the shape."""
    mass = np.asarray(mass, dtype=np.float64)
    if scale == "area":
        s = float(np.sqrt(mass.sum()))
        if not np.isfinite(s) or s <= 0:
            raise ValueError("the shape has zero area (the eigensystem's mass sums to 0)")
        return s
    if points is None:
        return 1.0
    if scale == "box":
        return _box_scale(points)
    points = np.asarray(points, dtype=np.float64)
    w = mass / mass.sum() if mass.sum() > 0 else np.full(len(points), 1.0 / len(points))
    centred = points - w @ points
    if scale == "rms":
        s = float(np.sqrt(w @ np.einsum("ij,ij->i", centred, centred))) / _RMS_UNIT_SQUARE
    else:  # "pca_box": the bounding box in the area-weighted principal axes
        _, axes = np.linalg.eigh((centred * w[:, None]).T @ centred)
        s = float(np.ptp(centred @ axes, axis=0).max())
    if not np.isfinite(s) or s <= 0:
        raise ValueError("the cloud's points all coincide: it has no size")
    return s


def _unit_size_spectrum(eig: Any, points: np.ndarray | None, main: np.ndarray | None = None,
                       scale: str = "box") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(λ, φ, mass)`` rescaled to the unit-size normalisation of ``points`` (of
    ``points[main]`` when a mask of the shape's own parts is given), the size s measured as
    ``scale`` says (:func:`_shape_scale`).

    Scaling a surface by 1/s multiplies λ by s², areas (mass) by 1/s² and, to keep
    ``Φᵀ M Φ = I``, the eigenvectors by s.
    """
    if points is not None and len(points) != np.shape(eig.vectors)[0]:
        raise ValueError(f"eig has {np.shape(eig.vectors)[0]} points but op {len(points)}: "
                         "they must describe the same cloud")
    _check_finite(eig, "values", "vectors", "mass")
    mass = np.asarray(eig.mass, dtype=np.float64)
    if main is None:
        s = _shape_scale(scale, points, mass)
    else:
        s = _shape_scale(scale, None if points is None else np.asarray(points)[main], mass[main])
    values = np.clip(np.asarray(eig.values, dtype=np.float64), 0.0, None) * s * s
    # a zero mode's round-off eigenvalue (1e-15) times a huge t underflowed e^{-λt} of the
    # constant mode too: every HKS 0, and the heat-trace normalisation 0/0 (t_max=1e20 gave NaN)
    from ..signatures import nonzero_modes

    zero = np.ones(len(values), dtype=bool)
    zero[nonzero_modes(eig)] = False
    values[zero] = 0.0
    return values, np.asarray(eig.vectors, dtype=np.float64) * s, mass / (s * s)


def _check_finite(eig: Any, *names: str) -> None:
    # a NaN eigenvector entry gave that point a NaN HKS, which np.histogram silently drops
    # (and np.sort moves a NaN eigenvalue out of ShapeDNA's first k): refuse it instead
    bad = [name for name in names if not np.isfinite(np.asarray(getattr(eig, name), dtype=np.float64)).all()]
    if bad:
        raise ValueError(f"the eigensystem has NaN or inf {' and '.join(bad)}")


#: ``params["parts"]`` of a ShapeDNA or HKS histogram computed without ``op``: every point
#: and mode counts (no 1 % rule) and, for the histogram, s comes from the mass alone.
#: Absent (what ``describe`` and files written before the key have): ``op`` was given.
ALL_PARTS = "all"


def _eig_source(eig: Any, op: Any = None, *, parts: bool = False) -> dict[str, Any]:
    """What a spectral descriptor records of where ``eig`` came from: the operator's
    ``method``, the number of ``eigenpairs``, the operator's non-default settings
    (``operator_params``, absent when all are the builder's defaults) and, where ``parts``
    (the descriptors whose ``op`` is optional), ``"parts": "all"`` when ``op`` is None.

    Descriptors of another kernel width, neighbour count or with op left out had params
    equal to those of the defaults, and indexes compared them: a ball_and_cube's vector from
    ``kernel_width=2`` was 5.66 from its own entry (5.92 from a torus), a torus with an
    8-point island 0.741 from its own ShapeDNA entry without op (0.0004 with it).
    """
    params = getattr(eig, "params", {}) or {}
    operator = params.get("operator", {}) if isinstance(params, dict) else {}
    method = getattr(op, "method", None) or (operator.get("method") if isinstance(operator, dict) else None)
    out: dict[str, Any] = {"operator": method, "eigenpairs": int(len(eig.values))}
    record = getattr(op, "params", None) if op is not None else operator
    from ..operator import non_default_settings

    settings = non_default_settings(record)
    if settings:
        out["operator_params"] = settings
    if parts and op is None:
        out["parts"] = ALL_PARTS
    return out


def _hks_rows(values: np.ndarray, vectors: np.ndarray, times: np.ndarray,
              rows: np.ndarray | slice = slice(None)) -> np.ndarray:
    """:func:`pcshape.signatures.hks` (the paper's ``k_t(x, x) = Σ_i exp(-λ_i t) φ_i(x)²``) of
    the rescaled spectrum, for ``x`` in rows only; shape ``(len(rows), len(times))``. Without
    hks's check of the times: the callers fix them on the unit-size spectrum by design
    (feature_vector's t and its log-spaced range, hks_histogram's t_min..t_max), the same
    for every shape so that descriptors compare; a warning per shape would be noise."""
    from types import SimpleNamespace

    from ..signatures import hks

    return hks(SimpleNamespace(values=values, vectors=vectors[rows]), times, check=False)


# ----------------------------------------------------------------------- feature vector
def feature_vector(eig: Any, op: Any, *, n_points: int = 15, n_times: int = 15, t: float = 0.001,
                   t_max: float = 1.0, nu: int = 10, normalization: str = "log",
                   min_component: float = MIN_COMPONENT, scale: str = "area") -> FeatureVector:
    """The persistent-HKS feature vector of a shape (paper: "Feature Points and Feature Vectors").

    1. HKS ``k_t(x, x) = Σ exp(-λ_i t) φ_i(x)²`` at the small time ``t``;
    2. its ``n_points`` most persistent clusters (:func:`pcshape.persistence_segmentation`
       with ``n_segments=n_points``) and, in each, the point of maximum HKS (the analogue of
       Dey et al.'s "central triangle");
    3. the HKS of those points at ``n_times`` log-spaced times from ``t`` to ``t_max``;
    4. the ``(n_points, n_times)`` array, rows ordered by persistence, scaled to a maximum
       of 1 (the paper, ``normalization="max"``) or log-scaled (the default, see below).

    Parameters
    ----------
    eig : Eigensystem
        Eigenpairs of ``op`` (``L φ = λ M φ``).
    op : LaplaceOperator
        The operator (its points set the scale, see ``scale``; its neighbour graph the
        clusters).
    n_points, n_times : int
        Size of the vector (the paper: 15 × 15).
    t : float
        Time of the clustering HKS, **in units of the shape's size**: eigenvalues are
        rescaled by s² (s given by ``scale``, measured on the parts kept by
        ``min_component``, so far stray points do not shrink the shape), which is exactly
        what normalising the cloud to size 1 would give; ``scale="box"`` is the paper's unit
        box. The paper's 0.001 needs enough eigenpairs for the truncated HKS sum to
        converge, ``t >= 4 ln 10 / λ_max`` (Sun et al. 2009): about 460 eigenpairs on a
        unit-box PSB cloud, where λ_k ≈ 20 k.
        With k = 100 (λ_max ≈ 2000) use t ≈ 0.005 — what :func:`pcshape.similarity.describe`
        and ``pcshape index`` do (``docs/similarity.md``; in the default area units Weyl's
        law, λ_k A ≈ 4π k, gives λ_100 ≈ 1250 on any surface).
    t_max : float
        Largest time of the columns, in the same units as ``t`` (of the shape's size s,
        see ``scale``; unit-area units by default, unit-box only for ``scale="box"``);
        default chosen on the PSB benchmark (``docs/similarity.md``: 0.3 to 4 score alike,
        0.1 worse).
    nu : int
        Neighbours per point of the clustering graph (the paper's ν).
    normalization : {"log", "max"}
        ``"max"``: the paper's — the array divided by its maximum. Then the smallest time
        dominates every distance (HKS values fall by orders of magnitude from ``t`` to
        ``t_max``) and the overall scale depends on the single sharpest feature point.
        ``"log"`` (default, measured better on the PSB benchmark, ``docs/similarity.md``):
        each column divided by the mean HKS over the surface at that time
        (``Σ_i e^{-λ_i t} / A``; Sun et al. 2009's scale-normalised HKS), then the natural
        log, so every time contributes and 0 means "as much heat as the average point".

    min_component : float
        Feature points are taken only on connected parts (of the ν-neighbour graph) holding
        at least this fraction of the points: the paper's 1 % rule for outlier segments.
        Without it a few stray points cut off by a hole or a plane cut each become a
        never-dying cluster with a huge HKS (heat has nowhere to go) and take the first rows.
        The persistence is computed on those parts alone, so a stray part's bars take no
        row (nor count in the HKS range of ``persistence``); the mean heat of ``"log"`` and
        the size s of ``t`` are taken over the same points. Parts under the fraction that
        together hold most of the points are no strays (a shape of many small pieces): then
        every point counts. The strays' points are left out, not the eigenpairs they took:
        each far stray point is a component of its own and takes one of ``eig``'s pairs, so
        the shape is described by fewer modes. :func:`pcshape.similarity.describe` (and
        ``pcshape index`` / ``query``) solves the extra pairs; with ``eig`` of your own, ask
        for k plus the strays' pairs.
    scale : {"area", "box", "pca_box", "rms"}
        How the size s that rescales the spectrum (``λ s²``, so that ``t`` means the same on
        every shape) is measured, over the parts kept by ``min_component``; each is 1 on the
        unit square:

        * ``"area"`` (default): ``s = √A``, A the surface area (the eigensystem's total
          mass) — the shape scaled to unit area, as ShapeDNA (Reuter et al. 2006) and Sun et
          al.'s scale-normalised HKS do. Invariant to rigid motions and to bending.
        * ``"box"``: the longest side of the axis-aligned bounding box — the paper's unit-box
          normalisation, in the cloud's own coordinates; **not** rotation invariant (a PSB
          human rotated 45° came out farther from itself than the other humans are,
          docs/similarity.md).
        * ``"pca_box"``: the longest side of the bounding box in the area-weighted principal
          axes; rotation invariant unless two principal moments are equal (a cube, a sphere),
          where the axes are arbitrary.
        * ``"rms"``: the area-weighted RMS distance from the area centroid, ÷ √(1/6) (its
          value on the unit square); rotation invariant.

    Returns
    -------
    FeatureVector
        Fewer than ``n_points`` persistent maxima (e.g. a sphere-like shape): the genuine
        rows come first and the rest are zero rows; ``n_valid`` counts the genuine ones.
        For ``"max"`` a zero row is "no heat"; for ``"log"`` it is "the average point". Either
        way it is an ordinary row for :func:`shape_distance`, so a missing feature point
        costs its partner row's distance to that neutral row.
    """
    expect(eig, "eigensystem", "feature_vector", "eig")
    expect(op, "operator", "feature_vector", "op")
    n_points = count(n_points, "n_points")
    n_times = count(n_times, "n_times")
    t = positive(t, "t")
    t_max = positive(t_max, "t_max")
    if t_max < t:
        raise ValueError(f"t_max ({t_max}) must be >= t ({t})")
    if normalization not in ("log", "max"):
        raise ValueError(f"normalization must be 'log' or 'max', got {normalization!r}")
    if not (is_real(min_component) and 0.0 <= min_component < 1.0):
        raise ValueError(f"min_component must be a number in [0, 1), got {min_component!r}")
    min_component = float(min_component)
    scale = _check_scale(scale)
    points = getattr(op, "points", None)
    check_same_operator(eig, op)

    import scipy.sparse as sp

    from ..graph import neighbor_graph
    from ..segmentation.persistence import persistence_segmentation

    graph = neighbor_graph(op, nu=nu)
    main, n_stray = _large_components(graph, min_component)
    # the size of the shape's own parts: one stray point 1e3 away made the box 6,500 times
    # the bunny's, so t = 0.001 diffused it flat and every such shape got one vector
    values, vectors, mass = _unit_size_spectrum(eig, points, main, scale)
    f = _hks_rows(values, vectors, np.array([t]))[:, 0]
    # the filtration of the main part alone: components share no edge, so its bars are the
    # same as in the whole graph's, but a stray component's bars (its never-dying one and
    # any finite ones) can no longer take the n_points slots and then be dropped (4 strips
    # of 28 points beside fused_spheres cost 4 of 15 feature points)
    kept = np.flatnonzero(main)
    f_main = f[kept]
    sub = graph if n_stray == 0 else sp.csr_matrix(graph)[kept][:, kept]
    from .._concurrency import quiet_notes

    # fewer maxima than n_points is expected (e.g. a sphere) and handled by padding; only
    # this thread's PcshapeWarnings are hidden (catch_warnings, not thread-safe, left
    # PcshapeWarning ignored for good after 4 threads ran feature_vector)
    with quiet_notes():
        seg = persistence_segmentation(None, f_main, n_segments=n_points, nu=nu, graph=sub)
    peaks, lifespans = _cluster_maxima(f_main, np.asarray(seg.labels), seg)
    # bars no longer than round-off are ties of a flat HKS, not features (the segmentation's
    # own LEAF_RTOL rule): a constant HKS (k = 1, or t = 50) varies by 8e-15 of its value,
    # and gave 13 "feature points" of persistence 0.27 (13 rows of 1.0 under "max"); now
    # the never-dying cluster's maximum alone
    from ..segmentation.persistence import LEAF_RTOL

    real = ~np.isfinite(lifespans) | (lifespans > LEAF_RTOL * float(np.abs(f_main).max()))
    peaks, lifespans = peaks[real], lifespans[real]
    order = np.lexsort((-f_main[peaks], -lifespans))[:n_points]
    peaks, lifespans = kept[peaks[order]], lifespans[order]

    times = np.geomspace(t, t_max, n_times)
    rows = _hks_rows(values, vectors, times, peaks)
    out = np.zeros((n_points, n_times))
    if normalization == "log":
        # the area-weighted mean HKS over the kept points; on a connected cloud this is the
        # heat trace over the area, Σ e^{-λ_i t} / A (since Σ_x m_x φ_i(x)² = 1)
        w = mass * main
        mean_heat = (w @ _hks_rows(values, vectors, times)) / float(w.sum())
        # HKS > 0 always (the constant mode); the floor only guards round-off
        out[:len(peaks)] = np.log(np.maximum(rows / mean_heat, 1e-300))
    else:
        out[:len(peaks)] = rows
        peak_max = out.max()
        if peak_max > 0:
            out /= peak_max
    span = float(f_main.max() - f_main.min()) or 1.0
    params = {"n_points": n_points, "n_times": n_times, "t": t, "t_max": t_max, "nu": nu,
              "normalization": normalization, "min_component": min_component,
              "scale": scale, **_eig_source(eig, op)}
    return FeatureVector(kind=FEATURE_VECTOR, values=out, params=_plain(params),
                         n_valid=len(peaks), peaks=peaks.astype(np.int64),
                         persistence=lifespans / span, times=times)


def _large_components(graph: Any, min_fraction: float) -> tuple[np.ndarray, int]:
    """``(mask, n_small)``: the points whose connected component holds at least
    ``min_fraction`` of the points (the largest always counts), and how many components
    are smaller. When those smaller ones hold most of the points, none is a stray (a shape
    of many small pieces, 200 screws): every point is kept, and ``n_small`` is 0 — else the
    unit box, the histogram and the feature points came from the largest piece alone."""
    from scipy.sparse.csgraph import connected_components

    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    big = sizes >= min_fraction * len(comp)
    big[np.argmax(sizes)] = True
    mask = big[comp]
    if 2 * int(np.count_nonzero(mask)) < len(mask):
        return np.ones(len(mask), dtype=bool), 0
    return mask, int((~big).sum())


def _cluster_maxima(f: np.ndarray, labels: np.ndarray, seg: Any) -> tuple[np.ndarray, np.ndarray]:
    """The HKS maximum of every cluster and the cluster's lifespan (from the diagram)."""
    valid = labels >= 0
    ids = np.unique(labels[valid])
    peaks = np.empty(len(ids), dtype=np.int64)
    idx = np.nonzero(valid)[0]
    lab = labels[valid]
    # argmax per label, vectorised: sort by (label, -f) and take each label's first entry
    order = np.lexsort((-f[idx], lab))
    first = np.r_[0, np.nonzero(np.diff(lab[order]))[0] + 1]
    peaks[:] = idx[order[first]]
    lifespans = np.zeros(len(peaks))
    diagram = getattr(seg, "diagram", None)
    if diagram is not None and len(diagram.peaks):
        life = dict(zip(np.asarray(diagram.peaks).tolist(), np.asarray(diagram.lifespans).tolist()))
        lifespans = np.array([life.get(int(p), 0.0) for p in peaks], dtype=np.float64)
    else:  # no diagram: rank by height, the best available proxy
        lifespans = f[peaks] - f.min()
    return peaks, lifespans


def shape_distance(a: FeatureVector, b: FeatureVector) -> float:
    """Distance between two feature vectors, invariant to the order of their feature points.

    The rows (feature points) of ``a`` and ``b`` are matched one-to-one by an optimal
    assignment (Hungarian method, :func:`scipy.optimize.linear_sum_assignment`) minimising the
    total Euclidean distance between matched rows; the distance is the mean matched cost::

        d(a, b) = min_π (1/n) Σ_i ‖a_i − b_π(i)‖₂

    It is symmetric, zero for identical vectors (in any row order) and satisfies the triangle
    inequality (a minimum-cost matching metric). Padding rows are zeros, so a feature point
    that one shape lacks costs the norm of the other shape's row.

    Parameters
    ----------
    a, b : FeatureVector
        From :func:`feature_vector` with equal ``params`` and shapes (else ``ValueError``);
        other objects, and descriptors of another kind, are a ``TypeError``.

    Returns
    -------
    float
        ``d(a, b)`` above, ≥ 0.
    """
    return _distance(FEATURE_VECTOR, a, b)


def _assignment_distance(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    cost = cdist(a, b)
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].sum() / len(a))


# ---------------------------------------------------------------------------- ShapeDNA
def shapedna(eig: Any, *, k: int = 50, op: Any = None) -> Descriptor:
    """ShapeDNA (Reuter et al. 2006): the first ``k`` non-zero eigenvalues normalised by area.

    ``values[i] = λ_{i+1} · A / (4π (i+1))`` for i = 0..k-1, with A = Σ mass the surface
    area and λ_1 ≤ λ_2 ≤ … the non-zero eigenvalues. ``λ A`` is scale invariant; dividing by
    ``4π i`` (Weyl's law ``λ_i ≈ 4π i / A``) makes every entry ≈ 1 on any surface, so the
    distance (Euclidean) weighs low and high eigenvalues alike instead of being dominated by
    the last, least accurate ones. Every zero mode is skipped
    (:func:`pcshape.signatures.nonzero_modes`, with the eigensystem's ``zero_tol``): one per
    connected component. A cloud of several components therefore gets the spectrum of their
    union (the non-zero eigenvalues of all components, merged in ascending order), scaled by
    the total area. ``k`` is clamped to the non-zero eigenvalues available (``eig.k`` minus
    the zero modes), with a :class:`~pcshape.PcshapeWarning` as :func:`~pcshape.gps` gives,
    and the clamped value is part of ``params``. An eigensystem with only
    zero modes is an :class:`~pcshape.InputError`; NaN or inf values or mass a ``ValueError``.

    With ``op``, only the shape's own parts count, as in :func:`feature_vector`: the
    components of its neighbour graph that hold at least 1 % of the points. A and the
    eigenvalues are theirs (a mode belongs to them when they hold most of its mass,
    Σ_main m_i φ_i² ≥ ½). A stray point's star reaches the body and took 11 % of a torus's
    area, and a 5-point island adds its own eigenvalues: ShapeDNA distances of 0.87 and 1.42
    from the clean torus, against 0.03 for a resample and 1.30 for a ball-and-cube.

    Parameters
    ----------
    eig : Eigensystem
        At least 2 eigenpairs of ``L φ = λ M φ`` (paper eq. W-hat); its mass gives A.
    k : int
        Number of non-zero eigenvalues (default 50), clamped as above.
    op : LaplaceOperator, optional
        The operator ``eig`` came from (same points; an op of another size, or whose mass
        is not ``eig``'s, is a ``ValueError``): its neighbour graph gives the parts that
        count (above), and its ``method`` is recorded in ``params`` (otherwise the
        eigensystem's own record of it). None: every point and every mode counts.

    Returns
    -------
    Descriptor
        ``kind="shapedna"``, ``values`` (k,), ``params`` ``{"k", "operator", "eigenpairs"}``,
        and ``"operator_params"`` for an operator of non-default settings and
        ``"parts": "all"`` without ``op`` (so that such a descriptor is not compared with
        those of ``describe``, which passes ``op``).
    """
    from ..signatures import _eig_floats, no_nonzero_eigenvalue, nonzero_modes

    # a dict or np.load's NpzFile passed expect (dict.values is a method) and died in float()
    values = _eig_floats(eig, "shapedna")
    if op is not None:
        expect(op, "operator", "shapedna", "op")
    k = count(k, "k")
    if len(values) < 2:
        raise ValueError("shapedna needs at least 2 eigenpairs")
    _check_finite(eig, "values", "mass")
    check_same_operator(eig, op)
    modes, area = _shapedna_modes(eig, op)
    nonzero = np.sort(values[modes])
    if not len(nonzero):
        raise no_nonzero_eigenvalue(eig)
    if k > len(nonzero):
        # shapedna(eig50, k=50) gave 49 values in silence where gps(eig50, 50) warned
        import warnings

        from ..errors import PcshapeWarning

        own = " of the shape's own parts" if op is not None and len(modes) < len(
            nonzero_modes(eig)) else ""
        warnings.warn(f"shapedna: k={k} non-zero eigenvalues asked of an eigensystem with "
                      f"{len(nonzero)}{own}; using {len(nonzero)} (compute more eigenpairs "
                      "for more)", PcshapeWarning, stacklevel=user_stacklevel())
        k = len(nonzero)
    i = np.arange(1, k + 1)
    dna = nonzero[:k] * area / (4.0 * np.pi * i)
    params = {"k": k, **_eig_source(eig, op, parts=True)}
    return Descriptor(kind=SHAPEDNA, values=dna, params=_plain(params))


def _shapedna_modes(eig: Any, op: Any = None, main: np.ndarray | None = None
                    ) -> tuple[np.ndarray, float]:
    """``(modes, area)``: the eigenpairs :func:`shapedna` takes its values from (the
    non-zero modes; with ``op``, those whose mass lies mostly on the parts holding at least
    1 % of the points) and the area A it scales them by. ``eig`` checked by the caller.
    ``main``: those parts' mask (:func:`_large_components` of ``op``'s neighbour graph), if
    the caller has it."""
    from ..signatures import nonzero_modes

    mass = np.asarray(eig.mass, dtype=np.float64)
    # skipping values[0] alone left the other components' zero modes as the first entries
    modes = nonzero_modes(eig)
    area = float(np.sum(mass))
    if op is not None:
        if main is None:
            from ..graph import neighbor_graph

            main = _large_components(neighbor_graph(op), MIN_COMPONENT)[0]
        if not main.all():
            _check_finite(eig, "vectors")
            vectors = np.asarray(eig.vectors, dtype=np.float64)[main][:, modes]
            share = mass[main] @ vectors ** 2   # each mode's M-mass on the shape's own parts
            modes = modes[share >= 0.5]
            area = float(np.sum(mass[main]))
    return modes, area


def shapedna_distance(a: Descriptor, b: Descriptor) -> float:
    """Euclidean distance between two ShapeDNA vectors (see :func:`shapedna`).

    Parameters
    ----------
    a, b : Descriptor
        ShapeDNA descriptors with equal ``params`` (else ``ValueError``); other objects,
        and descriptors of another kind, are a ``TypeError``.
    """
    return _distance(SHAPEDNA, a, b)


def _euclidean(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b))


# ------------------------------------------------------------------------ HKS histogram
def hks_histogram(eig: Any, op: Any = None, *, n_times: int = 8, t_min: float = 0.001,
                  t_max: float = 0.1, bins: int = 32, upper: float = 4.0,
                  scale: str = "area") -> Descriptor:
    """Histograms of the scale-normalised HKS at ``n_times`` log-spaced times.

    At each time t the HKS is divided by its area mean (``Σ e^{-λ_i t} / A``; Sun et al.'s
    scaling, so the values have mean 1 on any shape) and histogrammed over ``[0, upper]``
    into ``bins`` bins weighted by the points' areas (values above ``upper`` count in the last
    bin). ``values`` is ``(n_times, bins)``, each row summing to 1. Times are in units of the
    shape's size (eigenvalues rescaled by s², s given by ``scale``, by default √(area); the
    size is that of the connected parts holding at least 1 % of the points, as in
    :func:`feature_vector`). An eigensystem with NaN or inf values,
    vectors or mass is refused (``ValueError``) rather than histogrammed without those points.

    The HKS is the paper's eq. ``hks:def``, ``k_t(x, x) = Σ_i e^{-λ_i t} φ_i(x)²``.

    Parameters
    ----------
    eig : Eigensystem
    op : LaplaceOperator, optional
        The operator ``eig`` came from (same points): its points set the scale s (see
        ``scale``) and its neighbour graph the parts that count. None: every point counts,
        and s comes from ``eig``'s mass alone (``"area"``) or is 1 (the other scales: the
        cloud is taken as already of size 1).
    n_times : int
        Number of times (rows), log-spaced from ``t_min`` to ``t_max``; default 8.
    t_min, t_max : float
        First and last time, > 0, ``t_max ≥ t_min``, in units of the shape's size s (see
        ``scale``: unit-area units by default, unit-box only for ``scale="box"``); default
        0.001 and 0.1.
    bins : int
        Histogram bins per time over ``[0, upper]``; default 32.
    upper : float
        Upper end of the histogram range, in units of the area mean (default 4, > 0).
    scale : {"area", "box", "pca_box", "rms"}
        How the size s of the shape is measured, as in :func:`feature_vector` (default
        ``"area"``, ``s = √A``; ``"box"`` is the paper's axis-aligned box, not rotation
        invariant). With ``op=None``, ``"area"`` still rescales (it needs only the mass) and
        the others take s = 1.

    Returns
    -------
    Descriptor
        ``kind="hks_histogram"``, ``values`` (n_times, bins), ``params`` the arguments and the
        operator method and number of eigenpairs (``"operator_params"`` and ``"parts":
        "all"`` as for :func:`shapedna`).
    """
    expect(eig, "eigensystem", "hks_histogram", "eig")
    if op is not None:
        expect(op, "operator", "hks_histogram", "op")
    n_times = count(n_times, "n_times")
    bins = count(bins, "bins")
    t_min, t_max = positive(t_min, "t_min"), positive(t_max, "t_max")
    upper = positive(upper, "upper")
    if t_max < t_min:
        raise ValueError(f"t_max ({t_max}) must be >= t_min ({t_min})")
    scale = _check_scale(scale)
    points = getattr(op, "points", None)
    check_same_operator(eig, op)
    main = None
    if op is not None:
        from ..graph import neighbor_graph

        # the size of the shape's own parts, as in feature_vector (a far stray point
        # made t_min mean a time thousands of times longer)
        main = _large_components(neighbor_graph(op), MIN_COMPONENT)[0]
    values, vectors, mass = _unit_size_spectrum(eig, points, main, scale)
    times = np.geomspace(t_min, t_max, n_times)
    h = _hks_rows(values, vectors, times)
    if main is not None and not main.all():
        # over the shape's own parts: a stray part's constant mode adds 1 to the heat trace
        # (doubling it at t_max on a torus) and its points take histogram weight
        h, mass = h[main], mass[main]
    area = float(mass.sum())
    # the area mean of the HKS; on the whole cloud it is the heat trace Σ e^{-λ_i t} / A
    h = h * area / (mass @ h)
    weights = mass / area
    edges = np.linspace(0.0, upper, bins + 1)
    hist = np.empty((n_times, bins))
    for j in range(n_times):  # n_times histograms; each is vectorised
        hist[j] = np.histogram(np.clip(h[:, j], 0.0, upper), bins=edges, weights=weights)[0]
    hist /= hist.sum(axis=1, keepdims=True)
    params = {"n_times": n_times, "t_min": t_min, "t_max": t_max, "bins": bins, "upper": upper,
              "scale": scale, **_eig_source(eig, op, parts=True)}
    return Descriptor(kind=HKS_HISTOGRAM, values=hist, params=_plain(params))


def hks_histogram_distance(a: Descriptor, b: Descriptor) -> float:
    """Mean over times of the L1 distance between the HKS histograms (in [0, 2]).

    Parameters
    ----------
    a, b : Descriptor
        HKS-histogram descriptors with equal ``params`` (else ``ValueError``); other
        objects, and descriptors of another kind, are a ``TypeError``.
    """
    return _distance(HKS_HISTOGRAM, a, b)


def _mean_row_l1(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).sum(axis=-1).mean())


# ---------------------------------------------------------------------------------- D2
def d2_distribution(cloud: Any, *, n_pairs: int = 200_000, bins: int = 64, upper: float = 3.0,
                    seed: int = 0) -> Descriptor:
    """The D2 shape distribution (Osada et al. 2002): distances between random point pairs.

    ``n_pairs`` pairs of points are drawn (seeded, so the descriptor is reproducible); their
    distances, divided by the mean distance (Osada's scale normalisation), are histogrammed
    over ``[0, upper]`` into ``bins`` bins (larger values count in the last bin); ``values`` is
    the normalised histogram (sums to 1). Needs no Laplacian. ``cloud`` is a PointCloud or an
    ``(n, 3)`` array. Pairs of a point with itself are dropped; when every drawn pair is one
    (tiny clouds with few pairs), a ``ValueError`` says so. Pairs are drawn by row, so the
    same rows moved rigidly or scaled give the identical histogram, while the same points in
    another row order draw other pairs (a permuted 3,000-point torus: L1 0.016 from itself,
    about what another seed gives, 0.013). Rows are drawn uniformly, not the surface by
    area, so the histogram follows the sampling density; and one far outlier moves the
    mean that normalises it (a point 1,000 units from a 2,000-point torus: L1 1.53 from the
    clean torus, a cube 0.296; docs/similarity.md, "D2").

    Parameters
    ----------
    cloud : PointCloud or (n, 3) array
        An array needs at least 2 finite points (:func:`pcshape.check_points`); points that
        all coincide are an :class:`~pcshape.InputError`.
    n_pairs : int
        Number of random pairs drawn (default 200,000; ~48 bytes each, checked against the
        memory budget).
    bins : int
        Histogram bins over ``[0, upper]``; default 64.
    upper : float
        Upper end of the range, in units of the mean pair distance (default 3, > 0).
    seed : int or None
        Seed of :func:`numpy.random.default_rng` for the pairs (default 0; None: fresh
        entropy, so two calls differ).

    Returns
    -------
    Descriptor
        ``kind="d2"``, ``values`` (bins,) summing to 1, ``params`` the four arguments.
    """
    from ..cloud import PointCloud, check_points

    n_pairs = count(n_pairs, "n_pairs")
    from ..memory import check_budget

    # the two index arrays, the pair vectors and their lengths: ~6 doubles a pair
    check_budget(48.0 * n_pairs, f"the D2 distribution of {n_pairs} random pairs",
                 hint="ask for fewer n_pairs")
    bins = count(bins, "bins")
    upper = positive(upper, "upper")
    seed = None if seed is None else count(seed, "seed", minimum=0)
    pts = cloud.points if isinstance(cloud, PointCloud) else check_points(cloud, min_points=2)[0]
    source = cloud.source if isinstance(cloud, PointCloud) else None
    with np.errstate(over="ignore"):
        extent = float(np.ptp(pts, axis=0).max())
    if not extent > 0 or not np.isfinite(extent):
        from ..errors import InputError

        raise InputError("all points coincide: D2 is undefined" if not extent > 0 else
                         "the points' bounding box overflows (coordinates near ±1.8e308)",
                         source)
    # in units of a power of two near the extent: D2 is scale-free and a power of two divides
    # exactly, but distances of a cloud at 1e300 overflowed and every bin came out NaN
    from ..cloud import power_of_two_near

    pts = pts / power_of_two_near(extent)
    rng = np.random.default_rng(seed)
    i = rng.integers(0, len(pts), n_pairs)
    j = rng.integers(0, len(pts), n_pairs)
    keep = i != j
    if not keep.any():  # else the mean of no distance is NaN and so is every bin
        raise ValueError(f"none of the {n_pairs} random pair(s) joins two different points "
                         f"(the cloud has {len(pts)}): D2 needs more pairs")
    d = np.linalg.norm(pts[i[keep]] - pts[j[keep]], axis=1)
    mean = float(d.mean())
    if mean <= 0:  # only coincident points drawn
        from ..errors import InputError

        raise InputError(f"all {n_pairs} random pairs join coincident points: D2 needs more "
                         "pairs", source)
    hist = np.histogram(np.clip(d / mean, 0.0, upper), bins=bins, range=(0.0, upper))[0]
    params = {"n_pairs": n_pairs, "bins": bins, "upper": upper, "seed": seed}
    return Descriptor(kind=D2, values=hist / hist.sum(), params=_plain(params))


def d2_distance(a: Descriptor, b: Descriptor) -> float:
    """L1 distance between two D2 histograms (Osada et al.'s recommended L1 of the PDFs).

    Parameters
    ----------
    a, b : Descriptor
        D2 descriptors with equal ``params`` (else ``ValueError``); other objects, and
        descriptors of another kind, are a ``TypeError``.
    """
    return _distance(D2, a, b)


def _l1(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).sum())


# ------------------------------------------------------------------------- dispatching
_DISTANCES = {FEATURE_VECTOR: shape_distance, SHAPEDNA: shapedna_distance,
              HKS_HISTOGRAM: hks_histogram_distance, D2: d2_distance}
# the one implementation of each distance, on value arrays: the public *_distance functions
# above and ShapeIndex (queries, distance matrices, `pcshape query`) both call these
_VALUE_DISTANCES = {FEATURE_VECTOR: _assignment_distance, SHAPEDNA: _euclidean,
                    HKS_HISTOGRAM: _mean_row_l1, D2: _l1}


_DISTANCE_NAMES = {FEATURE_VECTOR: "shape_distance", SHAPEDNA: "shapedna_distance",
                   HKS_HISTOGRAM: "hks_histogram_distance", D2: "d2_distance"}


def _distance(kind: str, a: Descriptor, b: Descriptor) -> float:
    """``kind``'s distance between two comparable descriptors of that kind (checked first)."""
    _check_descriptors(a, b)
    for d in (a, b):
        # the kind picks the metric, so a descriptor of another kind would silently get the
        # wrong one (a histogram's rows matched as feature points) or SciPy's own error
        if d.kind != kind:
            raise TypeError(f"{_DISTANCE_NAMES[kind]} expects {kind!r} descriptors, got a "
                            f"{d.kind!r} descriptor; use descriptor_distance for any kind")
    _check_comparable(a, b)
    return distance_function(kind)(np.asarray(a.values, dtype=np.float64),
                                   np.asarray(b.values, dtype=np.float64))


def _check_descriptors(a: Any, b: Any) -> None:
    for d in (a, b):
        if not isinstance(d, Descriptor):
            raise TypeError(f"expected descriptors (e.g. pcshape.feature_vector(eig)), got a "
                            f"{type(d).__name__}; describe the shape first")


def _check_comparable(a: Descriptor, b: Descriptor) -> None:
    _check_descriptors(a, b)
    if a.kind != b.kind:
        raise ValueError(f"cannot compare a {a.kind!r} descriptor with a {b.kind!r} descriptor")
    pa, pb = _plain(a.params), _plain(b.params)
    if pa != pb:
        diff = sorted(k for k in set(pa) | set(pb) if pa.get(k) != pb.get(k))
        shown = ", ".join(f"{k}: {pa.get(k)!r} vs {pb.get(k)!r}" for k in diff)
        raise ValueError(f"incompatible {a.kind} descriptors (different parameters: {shown})"
                         f"{_params_hint(diff)}")
    if np.shape(a.values) != np.shape(b.values):
        raise ValueError(f"incompatible {a.kind} descriptors: shapes {np.shape(a.values)} "
                         f"and {np.shape(b.values)}")
    for d in (a, b):
        if not np.isfinite(np.asarray(d.values, dtype=np.float64)).all():
            raise ValueError(f"a {d.kind} descriptor has NaN or inf values")


def _params_hint(diff: list[str]) -> str:
    """A hint for differing ``parts`` / ``operator_params`` (the keys a plain call adds)."""
    hint = ""
    if "parts" in diff:
        hint += ("; parts='all' means op was left out (every point and mode counts): pass "
                 "op=, the operator the eigensystem came from, as describe() does")
    if "operator_params" in diff:
        hint += ("; operator_params are the operator's non-default settings: build both "
                 "operators alike (describe() and pcshape index use the defaults but for the "
                 "build's bandwidth, pcshape index --bandwidth)")
    return hint


def descriptor_distance(a: Descriptor, b: Descriptor) -> float:
    """The distance of the descriptors' kind (refuses descriptors that are not comparable).

    Parameters
    ----------
    a, b : Descriptor
        Of the same kind (any of ``KINDS``) and with equal ``params``; else ``ValueError``.
    """
    # comparable first: descriptors of two kinds are a ValueError here (either kind is
    # legitimate input), where the per-kind functions raise TypeError for the wrong kind
    _check_comparable(a, b)
    try:
        fn = _DISTANCES[a.kind]
    except KeyError:
        raise ValueError(f"unknown descriptor kind {a.kind!r}; known: {', '.join(KINDS)}") from None
    return fn(a, b)


def distance_function(kind: str):
    """The distance of descriptors of ``kind`` on raw value arrays: ``f(values_a, values_b)``
    (the very function :func:`shape_distance`, :func:`shapedna_distance`,
    :func:`hks_histogram_distance` and :func:`d2_distance` apply after their checks).

    Parameters
    ----------
    kind : str
        ``"feature_vector"``, ``"shapedna"``, ``"hks_histogram"`` or ``"d2"``.
    """
    try:
        return _VALUE_DISTANCES[kind]
    except (KeyError, TypeError):
        raise ValueError(f"unknown descriptor kind {kind!r}; known: {', '.join(KINDS)}") from None
