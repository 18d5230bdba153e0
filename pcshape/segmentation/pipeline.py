"""The whole segmentation pipeline in one call: operator → eigensystem → signature → segments.

The default diffusion time is ``t = T_FACTOR / λ_1`` (λ_1 the first non-zero eigenvalue):
relative to the shape's own slowest mode, so it does not depend on the cloud's scale or
sampling, and it is the same for every model. ``T_FACTOR`` was chosen by measurement on the
Princeton benchmark (``benchmarks/psb.py --t-factors``; figures in ``docs/segmentation.md``,
with a measured alternative, ``default_t(eig, 0.7, modes=20)``, that follows the surface's
size rather than its length).
"""
from __future__ import annotations

import importlib
from typing import Any, Literal

import numpy as np

from . import Segmentation

#: t = T_FACTOR / median(λ_1 … λ_T_MODES), i.e. T_FACTOR / λ_1 with T_MODES = 1 (docs/segmentation.md
#: has the measurement that chose it, and the measured alternative 0.7 / median(λ_1 … λ_20))
T_FACTOR = 0.1
T_MODES = 1
#: eigenpairs segment() solves when neither ``k`` nor ``eig`` is given
DEFAULT_K = 300

Method = Literal["persistence", "heatwalk", "curvature"]


def default_t(eig: Any, factor: float = T_FACTOR, modes: int = T_MODES) -> float:
    """The documented default diffusion time ``factor / median(λ_1 … λ_modes)``.

    λ_1 ≤ λ_2 ≤ … are the non-zero eigenvalues (every component's zero mode skipped); the
    default (``modes = 1``) is ``factor / λ_1``. With ``modes = 20`` (and ``factor = 0.7``)
    the time follows the surface's size instead of its longest dimension: by Weyl's law
    λ_m ≈ 4πm / area, whereas λ_1 of a chain of spheres falls as its length squared. That
    rule was measured as a candidate default (docs/segmentation.md, "Diffusion time").
    With fewer than ``modes`` non-zero eigenvalues the median of those there are is taken.
    """
    from ..signatures import _eig_floats, no_nonzero_eigenvalue, nonzero_modes

    values = _eig_floats(eig, "default_t")  # a dict / NpzFile: "not 'method'" from float()
    nz = np.sort(values[nonzero_modes(eig)])
    if len(nz) == 0:
        raise no_nonzero_eigenvalue(eig)
    if int(modes) < 1:
        raise ValueError(f"modes must be >= 1, got {modes}")
    return float(factor / np.median(nz[: int(modes)]))


#: what segment() passes to each method itself; the rest of its keyword arguments go on
_OWN_OPTIONS = {"persistence": {"op", "f", "tau", "n_segments", "nu", "neighbors"},
                "heatwalk": {"eig", "t", "op", "k"},
                "curvature": {"op", "n_segments"}}
_METHODS = {"persistence": (".persistence", "persistence_segmentation"),
            "heatwalk": (".heatwalk", "heat_walk"),
            "curvature": (".curvature", "curvature_segmentation")}


def _check_options(method: str, kwargs: dict[str, Any]) -> None:
    """TypeError for a keyword the method does not take, before any eigenvector is computed
    (a typo such as ``n_segment=5`` died in the method, after the eigensystem)."""
    import inspect

    module, name = _METHODS[method]
    func = getattr(importlib.import_module(module, __package__), name)
    takes = [p for p in inspect.signature(func).parameters if p not in _OWN_OPTIONS[method]]
    unknown = sorted(set(kwargs) - set(takes))
    if unknown:
        raise TypeError(f"segment(method={method!r}) got unknown option(s) "
                        f"{', '.join(map(repr, unknown))}; besides segment's own it takes: "
                        f"{', '.join(takes) or 'none'}")


#: segment()'s own arguments that not every method uses, and the methods that use them
_USED_BY = {"nu": ("persistence",), "neighbors": ("persistence",),
            "k": ("persistence", "heatwalk"), "eigen": ("persistence", "heatwalk"),
            "eig": ("persistence", "heatwalk")}
_WHY = {"nu": "the neighbour graph of the persistence segmentation",
        "neighbors": "the neighbour graph of the persistence segmentation",
        "k": "the eigenpairs to compute; the curvature segmentation solves no eigensystem",
        "eigen": "how the eigensystem is solved; the curvature segmentation solves none",
        "eig": "an eigensystem; the curvature segmentation uses none"}


def _is_default(value: Any, default: Any) -> bool:
    if value is default or default is None or isinstance(value, bool):
        return value is default
    try:
        return bool(np.all(value == default)) and np.ndim(value) == 0
    except (TypeError, ValueError):
        return False


def _check_unused(method: str, given: dict[str, Any], decimate: Any) -> None:
    """ValueError for an argument ``method`` would silently ignore, as the CLI refuses
    ``--nu`` / ``-k`` / ``--fast`` there. An argument at its default is the same run as
    one left out, so it passes (``k``: left out or ``DEFAULT_K``)."""
    import inspect

    defaults = {name: p.default for name, p in inspect.signature(segment).parameters.items()}
    for name, value in given.items():
        if _is_default(value, defaults[name]) or (name == "k" and _is_default(value, DEFAULT_K)):
            continue
        if method not in _USED_BY[name]:
            raise ValueError(f"{name} ({_WHY[name]}) does not apply to method={method!r}; "
                             "leave it out")
    if not _is_default(given["eigen"], defaults["eigen"]):
        # the method uses it, but only when segment() solves the eigensystem itself
        if given["eig"] is not None:
            raise ValueError(f"eigen={given['eigen']!r} does not apply when eig is given: "
                             "no eigensystem is solved")
        if method == "heatwalk" and decimate is not None:
            raise ValueError(f"eigen={given['eigen']!r} does not apply to the heat walk with "
                             "decimate: the walk solves its own exact eigensystem on the samples")


def _check_k_with_eig(k: int, eig: Any) -> None:
    """ValueError for a ``k`` that ``eig`` contradicts: with ``eig`` given nothing is solved
    and every one of its pairs is used, so ``k=20`` with 50 pairs ran on all 50 without a word.
    A ``k`` that ``eig`` matches (``eig.k``, or more than the cloud's points, which
    :func:`pcshape.eigensystem` clamps to ``eig.k``) is the same run and passes."""
    have, n = int(eig.k), int(eig.n_points)
    if min(k, n) == have:
        return
    fix = (f"pass eig=eig.truncated({k}) for its first {k}" if k < have else
           f"pass eig=pcshape.eigensystem(op, {k})")
    raise ValueError(f"k={k} eigenpairs asked, but eig has {have}: with eig given, segment() "
                     f"solves none and uses all of eig's; leave k out, or {fix}")


def group_types(seg: Segmentation, types: int | str, *, stacklevel: int = 2) -> Any:
    """:func:`pcshape.group_segments` with ``n_types=types``, a count above the segments'
    clamped to them with a :class:`PcshapeWarning` (``segment(types=N)``, ``pcshape segment
    --types N`` and :func:`pcshape.remove_small_segments` share it).

    The number of segments is known only at the end (automatic counts, merges, outliers
    dropped), so it cannot be refused up front; ``segment(types=50)`` on 3 segments used to
    raise ``ValueError`` after the eigensystem and the segmentation were done, where the CLI
    warned and used 3.

    Parameters
    ----------
    seg : Segmentation
    types : int or "auto"
        The number of types asked (validated by the caller), or ``"auto"``.
    stacklevel : int
        Where the warning points, counted from the caller of ``group_types``'s caller (2: the
        user's call of a public function that calls this one).

    Returns
    -------
    SegmentTypes
    """
    import warnings

    from ..errors import PcshapeWarning
    from .types import group_segments

    if not isinstance(types, str) and seg.n_segments >= 1 and int(types) > seg.n_segments:
        warnings.warn(f"{int(types)} types asked of {seg.n_segments} segments; using "
                      f"{seg.n_segments}", PcshapeWarning, stacklevel=stacklevel + 1)
        types = int(seg.n_segments)
    return group_segments(seg, n_types=types)


def _as_cloud(cloud: Any):
    from ..cloud import PointCloud

    if isinstance(cloud, PointCloud):
        return cloud
    return PointCloud.from_points(cloud)


def segment(cloud: Any, method: Method = "persistence", *, n_segments: int | None = None,
            tau: float | str | None = None, t: float | None = None, k: int | None = None,
            types: int | str | None = None, operator: str | None = None, nu: int = 10,
            neighbors: Literal["spcl", "knn"] = "spcl", op: Any = None, eig: Any = None,
            eigen: Literal["exact", "fast"] = "exact", **kwargs: Any) -> Segmentation:
    """Segment a point cloud in one call.

    An argument the chosen method does not use (``nu``, ``neighbors``, ``k``, ``eigen``,
    ``eig``, ``tau``, ``t``, ``n_segments``: see each below) is a ``ValueError`` naming it and
    the method, as ``pcshape segment`` refuses ``--nu`` or ``-k`` there, rather than silently
    ignored; one passed at its default value (the same run as leaving it out) is accepted.
    A ``k`` given with ``eig`` is accepted only when ``eig`` has that many pairs (below).

    Parameters
    ----------
    cloud : PointCloud or (n, 3) array
    method : {"persistence", "heatwalk", "curvature"}
        ``"persistence"``: Algorithm 1 on the HKS (:func:`pcshape.persistence_segmentation`);
        ``"heatwalk"``: :func:`pcshape.heat_walk` (``eig``, ``t``); ``"curvature"``:
        :func:`pcshape.curvature_segmentation` (``op``). Extra ``kwargs`` go to the method.
    n_segments, tau :
        The number of segments, or τ (a number or ``"auto"``); neither: automatic.
    t : float, optional
        Diffusion time of the HKS; default ``T_FACTOR / λ_1`` (:func:`default_t`).
    k : int, optional
        Eigenpairs to compute (clamped to the cloud's size); default ``DEFAULT_K`` (300).
        Not for ``"curvature"``, which solves no eigensystem. With ``eig`` only a ``k``
        that ``eig`` matches (``eig.k``, or more than the cloud has points when ``eig.k`` is
        the cloud's size) is accepted: ``eig`` is used whole, so any other ``k`` is a
        ``ValueError`` (pass ``eig.truncated(k)`` for fewer pairs).
    types : int or "auto", optional
        Also group the segments into types (:func:`pcshape.group_segments`); the result is
        stored as ``params["types"]`` (a :class:`SegmentTypes`) and the request as
        ``params["types_requested"]`` (what :func:`pcshape.remove_small_segments` regroups
        the segments it keeps with). More types than the segmentation has segments (known
        only at the end) gives a :class:`PcshapeWarning` and one type per segment, as
        ``pcshape segment --types N`` does.
    operator : {"spcl", "robust", "pcdl"}, optional
        Laplacian method; default ``"spcl"``. With ``op`` the operator is ``op``'s own
        (recorded in ``params``); naming another method is a ``ValueError``.
    nu, neighbors :
        The neighbour graph of Algorithm 1 (``"persistence"`` only).
    op, eig : optional
        A precomputed operator and/or eigensystem of this cloud (re-segmenting then costs
        no new eigenvectors); ``eig`` not for ``"curvature"``, which uses none.
    eigen : {"exact", "fast"}
        How the eigensystem is solved when ``eig`` is not given (:func:`pcshape.eigensystem`'s
        ``method``; ``"fast"`` is approximate, for large clouds: docs/performance.md). Not
        for ``"curvature"``, with ``eig``, or for a heat walk with ``decimate`` (which solves
        its own exact eigensystem on the samples).

    Returns
    -------
    Segmentation
        ``params`` also records ``t``, ``k``, ``operator`` and, for an SPCL, its
        ``bandwidth`` (``op=pcshape.spcl(cloud, bandwidth="local")`` segments with the
        local kernel width).
    """
    from ..operator import laplacian
    from ..spectrum import eigensystem

    if method not in ("persistence", "heatwalk", "curvature"):
        raise ValueError(f"unknown segmentation method {method!r}; "
                         "choose 'persistence', 'heatwalk' or 'curvature'")
    if method == "heatwalk" and (n_segments is not None or tau is not None):
        # the walk finds its own regions; a count or a threshold would be silently ignored
        raise ValueError("n_segments and tau apply to the persistence segmentation (and "
                         "n_segments to curvature), not to the heat walk")
    if method == "curvature" and tau is not None:
        raise ValueError("tau applies to the persistence segmentation, not to curvature")
    if method == "curvature" and t is not None:
        raise ValueError("t (the HKS's diffusion time) applies to the persistence "
                         "segmentation and the heat walk, not to curvature")
    _check_unused(method, {"nu": nu, "neighbors": neighbors, "k": k, "eigen": eigen, "eig": eig},
                  kwargs.get("decimate"))
    from .._args import count, expect, positive

    # checked before the operator and the eigensystem are computed (t='0.1' was coerced,
    # t=True ran as 1.0, t=[0.1] died in float())
    if t is not None:
        t = positive(t, "t (the HKS's diffusion time)")
    if k is not None:
        k = count(k, "k (the number of eigenpairs)")
    if types is not None and not (isinstance(types, str) and types == "auto"):
        if isinstance(types, str):
            raise ValueError(f"types must be an integer or 'auto', got {types!r}")
        count(types, "types (the number of segment types)")
    _check_options(method, kwargs)
    from ..operator import METHODS, _choices

    if operator is not None and operator not in METHODS:
        raise ValueError(f"unknown Laplacian method operator={operator!r}; choose {_choices()}")
    if op is not None:
        expect(op, "operator", "segment", "op")
        built = getattr(op, "method", None)
        # op is used as it is; an operator= that names another method would be ignored
        if operator is not None and built is not None and operator != built:
            raise ValueError(f"operator={operator!r} but op is a {built!r} operator: "
                             "pass one or the other (op is used as it is)")
    if eig is not None:
        expect(eig, "eigensystem", "segment", "eig")
        if k is not None:
            _check_k_with_eig(k, eig)
    if k is None:
        k = DEFAULT_K
    # once: an array was validated into a PointCloud up to three times below
    cloud = _as_cloud(cloud)
    if method == "heatwalk":
        # before the operator and the eigensystem, which the walk would refuse afterwards
        heatwalk = importlib.import_module(".heatwalk", __package__)
        heatwalk.check_walk_arguments(**kwargs)
        if kwargs.get("decimate") is None:
            heatwalk.check_walk_size(len(cloud.points), k if eig is None else eig.k,
                                     kwargs.get("max_points", heatwalk.MAX_POINTS))
    if op is None:
        op = laplacian(cloud, method=operator or "spcl")
    else:  # a reused operator / eigensystem must be this cloud's, point for point
        from .._args import same_points

        points = cloud.points
        if len(op.points) != len(points):
            raise ValueError(f"op has {len(op.points)} points but the cloud {len(points)}: "
                             "pass the operator of this cloud")
        if not same_points(op.points, points, tol=1e-6):
            raise ValueError("op was built on other points than the cloud's (same count, "
                             "other positions): pass the operator of this cloud")
    if eig is not None and np.shape(eig.vectors)[0] != len(op.points):
        raise ValueError(f"eig has {np.shape(eig.vectors)[0]} points but the operator "
                         f"{len(op.points)}: pass the eigensystem of this cloud's operator")
    if eig is not None:
        from .._args import check_same_operator

        check_same_operator(eig, op)
    # a decimated heat walk solves its own eigensystem on the samples (heatwalk.py)
    need_eig = method == "persistence" or (method == "heatwalk" and
                                           (kwargs.get("decimate") is None or eig is not None))
    if need_eig and eig is None:
        eig = eigensystem(op, k, method=eigen)
    extra: dict[str, Any] = {"operator": getattr(op, "method", operator or "spcl")}
    op_record = getattr(op, "params", None)
    if isinstance(op_record, dict) and "bandwidth" in op_record:
        # the SPCL's kernel width ("global", "local" or "auto", and what "auto" chose): the
        # same operator name covers them all
        extra["bandwidth"] = op_record["bandwidth"]
        if op_record["bandwidth"] == "auto" and "bandwidth_used" in op_record:
            extra["bandwidth_used"] = op_record["bandwidth_used"]
    # what rebuilds the operator (builder(method)(points, **settings)): the name alone did
    # not say that an op=spcl(cloud, star_neighbors=96) was not the default one
    from ..operator import non_default_settings

    settings = non_default_settings(op_record)
    if settings:
        extra["operator_settings"] = settings
    if need_eig:
        if t is None:
            t = default_t(eig)
        else:
            from ..signatures import check_times

            check_times(eig, t, stacklevel=3)  # a t the eigensystem cannot show: say so
        extra.update(t=t, k=int(eig.k))
    if method == "persistence":
        from ..signatures import hks
        from .persistence import persistence_segmentation

        f = hks(eig, t, check=False)  # t is the default 0.1/λ_1 or was checked above
        seg = persistence_segmentation(op, f, tau=tau, n_segments=n_segments, nu=nu,
                                       neighbors=neighbors, **kwargs)
    elif method == "heatwalk":
        heat_walk = importlib.import_module(".heatwalk", __package__).heat_walk
        seg = heat_walk(eig, t, op=op, k=k, **kwargs)
    else:
        curvature_segmentation = importlib.import_module(".curvature", __package__).curvature_segmentation
        if n_segments is not None:
            kwargs["n_segments"] = n_segments
        seg = curvature_segmentation(op, **kwargs)
    seg.params.update(extra)
    if types is not None:
        seg.params["types"] = group_types(seg, types, stacklevel=2)
        seg.params["types_requested"] = types if isinstance(types, str) else int(types)
    return seg


__all__ = ["segment", "default_t", "T_FACTOR", "T_MODES", "DEFAULT_K"]
