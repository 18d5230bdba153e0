"""From a file or a cloud to a descriptor: read, unit box, operator, eigensystem, descriptor.

The *build parameters* (:data:`DEFAULT_BUILD`) say how a shape becomes a descriptor; a
:class:`~pcshape.similarity.ShapeIndex` stores them so that a query shape is described
exactly like the shapes in the index.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from .descriptors import D2, FEATURE_VECTOR, HKS_HISTOGRAM, KINDS, SHAPEDNA, Descriptor, _plain

# how a shape becomes a descriptor (stored in every index)
DEFAULT_BUILD: dict[str, Any] = {
    "descriptor": FEATURE_VECTOR,
    # feature vectors from k = 100 eigenpairs: t = 0.005 rather than the paper's 0.001, the
    # smallest t at which the truncated HKS has converged (4 ln 10 / λ_max, Sun et al. 2009,
    # with λ_100 ≈ 2000-2350 on unit-box PSB clouds); docs/similarity.md
    "descriptor_params": {"t": 0.005},
    "method": "spcl",        # Laplacian (pcshape.laplacian)
    # the SPCL's kernel width (pcshape.spcl): "local" follows the spacing, for unevenly
    # sampled shapes; descriptors of a "local" or "auto" build record operator_params
    # {"bandwidth": ...}: the setting asked for, so an "auto" index compares like with like
    "bandwidth": "global",
    "k": 100,                # eigenpairs (the PSB retrieval benchmark's choice, docs/similarity.md)
    "mesh_points": "area",   # meshes: "area" samples or their "vertices"
    "mesh_samples": 5000,    # number of area samples per mesh
    # point clouds with more points are described from a voxel subsample of about this many
    # (0: every point), so that a scan and a mesh's samples are described alike: a
    # 209,280-point Kinect frame spent 398.8 s on its descriptor at full size
    "cloud_points": 5000,
    "seed": 0,               # sampling seed (meshes) and eigen-solver start vector
}

MESH_ONLY = {".off", ".obj", ".stl"}
#: the smallest ``k`` and ``mesh_samples`` :func:`build_params` accepts (``pcshape index``'s
#: parser refuses smaller ones as usage errors)
MIN_K = 2
MIN_MESH_SAMPLES = 4
#: the ``cloud_points`` of the builds recorded before the key: every point was described
CLOUD_POINTS_ALL = 0


def build_params(**overrides: Any) -> dict[str, Any]:
    """:data:`DEFAULT_BUILD` with ``overrides`` applied, checked, as plain JSON types.

    ``descriptor_params`` are merged into the descriptor's build defaults (the feature
    vector's ``{"t": 0.005}``; none for the others): ``{"scale": "box"}`` gives
    ``{"scale": "box", "t": 0.005}``.

    ``ValueError`` for an unknown build parameter or descriptor, ``k`` under
    :data:`MIN_K`, ``mesh_samples`` under :data:`MIN_MESH_SAMPLES`, ``cloud_points`` other
    than 0 or an integer of at least :data:`MIN_MESH_SAMPLES`, a ``bandwidth`` other
    than ``"global"``, ``"local"`` or ``"auto"`` (the last two with a ``method`` other than
    ``"spcl"``, which has no such setting), and ``descriptor_params``
    the descriptor has no parameter of (or, for the feature vector, ``t`` above ``t_max``):
    refused here, before any shape is described, rather than by every shape in turn.
    """
    unknown = set(overrides) - set(DEFAULT_BUILD)
    if unknown:
        raise ValueError(f"unknown build parameter(s): {', '.join(sorted(unknown))}; "
                         f"known: {', '.join(DEFAULT_BUILD)}")
    build = {**DEFAULT_BUILD, **{k: v for k, v in overrides.items() if v is not None}}
    # descriptor_params are merged into the descriptor's build defaults, not put in their
    # place: {"scale": "area"} (what `pcshape index --scale area` passes) replaced the
    # feature vector's {"t": 0.005}, and the index was built with the function's t = 0.001
    # (a rotated, scaled ball_and_cube's second-rank distance 0.343 against 0.201)
    given = overrides.get("descriptor_params")
    if given is not None and not isinstance(given, dict):
        raise ValueError(f"descriptor_params must be a dict, got {type(given).__name__}")
    defaults = DEFAULT_BUILD["descriptor_params"] if build["descriptor"] == FEATURE_VECTOR else {}
    build["descriptor_params"] = {**defaults, **(given or {})}
    if build["descriptor"] not in KINDS:
        raise ValueError(f"unknown descriptor {build['descriptor']!r}; choose one of {', '.join(KINDS)}")
    if build["mesh_points"] not in ("area", "vertices"):
        raise ValueError(f"mesh_points must be 'area' or 'vertices', got {build['mesh_points']!r}")
    if build["bandwidth"] not in ("global", "local", "auto"):
        raise ValueError("bandwidth must be 'global', 'local' or 'auto', got "
                         f"{build['bandwidth']!r}")
    if build["bandwidth"] != "global" and build["method"] != "spcl":
        raise ValueError(f"bandwidth={build['bandwidth']!r} applies to method 'spcl' only, not "
                         f"{build['method']!r} (the SPCL's kernel width)")
    if int(build["k"]) < MIN_K:
        raise ValueError(f"k must be >= {MIN_K}, got {build['k']}")
    if int(build["mesh_samples"]) < MIN_MESH_SAMPLES:
        raise ValueError(f"mesh_samples must be >= {MIN_MESH_SAMPLES}, got {build['mesh_samples']}")
    cap = build["cloud_points"]
    if isinstance(cap, bool) or not isinstance(cap, (int, np.integer)) or not (
            cap == CLOUD_POINTS_ALL or cap >= MIN_MESH_SAMPLES):
        raise ValueError(f"cloud_points must be an integer >= {MIN_MESH_SAMPLES}, or "
                         f"{CLOUD_POINTS_ALL} for every point, got {cap!r}")
    _check_descriptor_params(build["descriptor"], build["descriptor_params"])
    return _plain(build)


def descriptor_defaults(kind: str) -> dict[str, Any]:
    """The parameters of the ``kind`` descriptor's function and their defaults (what a
    descriptor's ``params`` record besides the eigensystem's ``operator`` and ``eigenpairs``)."""
    import inspect

    from . import descriptors

    fn = {FEATURE_VECTOR: descriptors.feature_vector, SHAPEDNA: descriptors.shapedna,
          HKS_HISTOGRAM: descriptors.hks_histogram, D2: descriptors.d2_distribution}[kind]
    return {name: p.default for name, p in inspect.signature(fn).parameters.items()
            if p.kind is inspect.Parameter.KEYWORD_ONLY and name != "op"}


def index_params(build: dict[str, Any]) -> dict[str, Any]:
    """The ``params`` every descriptor of ``build`` records (:func:`describe`): the
    descriptor's defaults under its ``descriptor_params``, and for the spectral descriptors
    the Laplacian ``operator`` and the ``eigenpairs`` (ShapeDNA's ``k`` is at most ``k − 1``,
    the non-zero eigenvalues of ``k`` pairs of a connected shape).

    ``pcshape index`` gives its index these params, so that the build decides which files
    fit, not whichever file sorts first (a 40-point cloud in two pieces named ``0small.xyz``
    set ShapeDNA's k to 38 and had the 39 values of every other shape refused).
    """
    build = build_params(**build)
    kind = build["descriptor"]
    params = build_descriptor_params(kind, build)
    if kind == SHAPEDNA:
        params["k"] = min(int(params["k"]), int(build["k"]) - 1)
    return params


def build_descriptor_params(kind: str, build: dict[str, Any]) -> dict[str, Any]:
    """What a ``kind`` descriptor of the checked ``build`` (:func:`build_params`) records
    as ``params`` before any per-shape clamp: the descriptor's defaults under the build's
    ``descriptor_params``, and for the spectral ones the ``operator``, the ``eigenpairs``
    and, where the operator's settings are not its defaults (a ``"local"`` bandwidth), the
    ``operator_params`` its descriptors record."""
    params = _plain({**descriptor_defaults(kind), **build["descriptor_params"]})
    if kind != D2:
        params.update(operator=build["method"], eigenpairs=int(build["k"]))
        settings = operator_kwargs(build)
        if settings:
            params["operator_params"] = settings
    return params


def operator_kwargs(build: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of ``pcshape.laplacian`` besides the method that the checked
    ``build`` gives (its non-default ``bandwidth``; ``{}`` for the defaults): the very
    settings a descriptor of that operator records as ``operator_params``."""
    bandwidth = build.get("bandwidth", DEFAULT_BUILD["bandwidth"])
    return {} if bandwidth == DEFAULT_BUILD["bandwidth"] else {"bandwidth": bandwidth}


#: build parameters of the eigensystem: D2 is a distance histogram and uses none of them
SPECTRAL_BUILD = ("method", "k", "bandwidth")


def descriptor_build(build: dict[str, Any]) -> dict[str, Any]:
    """The parameters of the checked ``build`` that its descriptor depends on: the whole
    build, less :data:`SPECTRAL_BUILD` for D2. Builds that agree here describe a file alike,
    so ``pcshape index`` keys its checkpoints on this (a D2 rerun with another ``-k`` or
    ``--method`` recomputed every file to the same values); a spectral build's
    ``bandwidth`` is in it, so "local" and "global" checkpoints never stand in for each other."""
    if build["descriptor"] == D2:
        return {key: value for key, value in build.items() if key not in SPECTRAL_BUILD}
    return dict(build)


def _check_descriptor_params(kind: str, params: Any) -> None:
    # an unknown name (a typo) failed in every worker with a TypeError, after the whole run
    if not isinstance(params, dict):
        raise ValueError(f"descriptor_params must be a dict, got {type(params).__name__}")
    known = descriptor_defaults(kind)
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ValueError(f"{kind} has no parameter(s) {', '.join(unknown)}; its parameters: "
                         f"{', '.join(known)}")
    if "scale" in params:
        from .descriptors import _check_scale

        _check_scale(params["scale"])
    if kind == FEATURE_VECTOR:
        t, t_max = params.get("t", known["t"]), params.get("t_max", known["t_max"])
        if isinstance(t, (int, float)) and isinstance(t_max, (int, float)) and t > t_max:
            raise ValueError(f"the feature vector's t ({t}) must be <= its t_max ({t_max})")


def load_shape(path: str | os.PathLike, *, mesh_points: str = "area", mesh_samples: int = 5000,
               seed: int = 0) -> Any:
    """Read a cloud file, or sample a mesh file, into a :class:`~pcshape.PointCloud`.

    ``.off``/``.obj``/``.stl`` files, and ``.ply`` files with faces, are meshes: they give
    ``mesh_samples`` area-uniform samples (:func:`pcshape.sample_mesh`, seeded) or, with
    ``mesh_points="vertices"``, their vertices. Anything else goes through :func:`pcshape.read`.
    Bad files raise :class:`~pcshape.InputError` naming the file.
    """
    return _load_shape(path, mesh_points=mesh_points, mesh_samples=mesh_samples, seed=seed)[0]


def _load_shape(path: str | os.PathLike, *, mesh_points: str, mesh_samples: int,
                seed: int) -> tuple[Any, bool]:
    """:func:`load_shape`, and whether the file was a mesh (a PLY's header is read once)."""
    from ..io import read, read_mesh
    from ..io.mesh import sample_mesh

    path = os.fspath(path)
    if not _is_mesh_file(path):
        return read(path), False
    mesh = read_mesh(path)
    if mesh_points == "vertices":
        return sample_mesh(mesh, None, method="vertices").cloud, True
    return sample_mesh(mesh, int(mesh_samples), method="area", seed=seed).cloud, True


def _is_mesh_file(path: str | os.PathLike) -> bool:
    """Whether :func:`load_shape` reads ``path`` as a mesh (``.off``/``.obj``/``.stl``, or a
    ``.ply`` with faces)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    return ext in MESH_ONLY or (ext == ".ply" and _ply_has_faces(path))


def _ply_has_faces(path: str) -> bool:
    """True when a PLY header declares a non-empty face element.

    Parsed by the PLY reader's own header check, which reads the whole header (up to 1 MiB;
    the first 4096 bytes alone took a mesh with a long header for a cloud of its vertices)
    and raises the reader's :class:`~pcshape.InputError` for a header without ``end_header``.
    """
    from ..io.ply import _parse_header

    try:
        header = _parse_header(path)
    except OSError:
        return False  # let read() report it
    return any(el.name == "face" and el.count > 0 for el in header.elements)


def describe(shape: Any, build: dict[str, Any] | None = None, *, cache: Any = False) -> Descriptor:
    """The descriptor of ``shape`` (PointCloud, ``(n, 3)`` array or file path) under ``build``.

    A point cloud of more than ``build["cloud_points"]`` points (0: no limit; never under 2 k
    for the spectral descriptors) is first thinned to a voxel subsample of about that many
    (a mesh file gives ``build["mesh_samples"]`` samples instead). The cloud is then normalised to the unit bounding box (as the paper
    does); then the operator (``build["method"]``, with ``build["bandwidth"]`` for the SPCL), ``build["k"]``
    eigenpairs and the descriptor are computed.
    The spectral descriptors rescale the spectrum to their own ``scale`` (by default the
    shape's area, which a rotation does not change, unlike its axis-aligned box), so their
    times mean the same on every shape in any orientation.
    ``cache`` is passed to :func:`pcshape.eigensystem`.
    """
    from ..cloud import PointCloud

    build = build_params(**(build or {}))
    mesh = False
    if isinstance(shape, (str, os.PathLike)):
        cloud, mesh = _load_shape(shape, mesh_points=build["mesh_points"],
                                  mesh_samples=build["mesh_samples"], seed=build["seed"])
    elif isinstance(shape, PointCloud):
        cloud = shape
    else:
        cloud = PointCloud.from_points(shape)  # arrays, lists, objects with .vertices
    cap = int(build["cloud_points"])
    if cap != CLOUD_POINTS_ALL and build["descriptor"] != D2:
        # never below 2 k: a voxel subsample keeps a few % fewer than asked, and with
        # --cloud-points 50 -k 100 every cloud was refused in turn ("the cloud has 50 points")
        cap = max(cap, 2 * int(build["k"]))
    if not mesh and cap != CLOUD_POINTS_ALL and len(cloud.points) > cap:
        # a mesh has its own count (mesh_samples); a cloud is thinned to about as many
        # points, evenly (one original point per occupied voxel)
        cloud = cloud.subsample(cap, seed=int(build["seed"])).cloud
    kind, params = build["descriptor"], dict(build["descriptor_params"])
    if kind != D2 and len(cloud.points) < int(build["k"]):
        from ..errors import InputError

        # fewer eigenpairs would give a descriptor no index built with k can compare
        raise InputError(f"the cloud has {len(cloud.points)} points; descriptors built with "
                         f"k={build['k']} eigenpairs need at least {build['k']}",
                         shape if isinstance(shape, (str, os.PathLike)) else cloud.source)
    source = shape if isinstance(shape, (str, os.PathLike)) else cloud.source
    descriptor = _describe_cloud(cloud.normalized(), kind, params, build, cache)
    if not np.isfinite(np.asarray(descriptor.values, dtype=np.float64)).all():
        from ..errors import InputError

        # the index refused it later as a bare ValueError, naming no file
        raise InputError(f"its {kind} descriptor has NaN or inf values: the shape could not "
                         "be described (check its coordinates with 'pcshape info')", source)
    return descriptor


def _shape_mode_count(eig: Any, op: Any, main: np.ndarray, *, zero_modes: bool) -> int:
    """How many of ``eig``'s modes are the shape's own: the non-zero modes ShapeDNA keeps
    (:func:`~pcshape.similarity.descriptors._shapedna_modes`: those whose M-mass lies mostly,
    Σ_main m φ² ≥ ½, on the parts of the neighbour graph holding at least 1 % of the points,
    ``main``) and, with ``zero_modes``, the zero modes whose M-mass lies mostly on those parts
    too (the constant mode of each kept part, which the HKS sums as well).

    The eigensystem solves each connected component apart, so a mode lies on one component
    and its share is 0 or 1, but where the neighbour graph cuts a component the operator
    keeps whole; the ½ rule decides those.
    """
    from ..signatures import nonzero_modes
    from .descriptors import _shapedna_modes

    # the caller's main: its neighbour graph is built once for every solve round
    count = len(_shapedna_modes(eig, op, main)[0])
    if not zero_modes:
        return count
    zero = np.setdiff1d(np.arange(len(eig.values)), nonzero_modes(eig))
    if main.all() or not len(zero):
        return count + len(zero)
    vectors = np.asarray(eig.vectors, dtype=np.float64)[main][:, zero]
    share = np.asarray(eig.mass, dtype=np.float64)[main] @ vectors ** 2
    return count + int(np.count_nonzero(share >= 0.5))


def _eig_of_the_build(op: Any, want: int, build: dict[str, Any], cache: Any, *,
                      zero_modes: bool, nu: int = 10, min_component: float | None = None) -> Any:
    """The eigensystem of ``op`` with (at least) ``want`` modes of the shape's own parts
    (:func:`_shape_mode_count`): the build's k pairs, plus those the strays take, never
    beyond the cloud's n pairs, a few rounds at most.

    Each far stray point or small stray part is a connected component of the operator and
    takes one zero eigenpair (a stray part more) of the build's k, while the descriptors
    drop the strays' points (the 1 % rule) but not those pairs: the shape itself was
    described by fewer modes. A far isolated point (no neighbour in the graph) takes exactly
    one pair, its zero mode, which is among the lowest, so those pairs are asked for at once
    (a second solve of 130 pairs after 100 made a ball_and_cube with 30 such points 2.6 times
    slower to describe); the modes of a stray part (or of the extra pairs) are counted after
    the solve, which repeats, adding the pairs still missing each time. A cloud without
    strays gets the build's k pairs, solved once: the same descriptor to the bit.

    ``nu`` and ``min_component`` say which parts are strays: the descriptor's own (the
    feature vector's parameters; the defaults, ν = 10 and 1 %, otherwise). With the feature
    vector's ``min_component=0`` no part is a stray, and its k pairs are the build's k.
    """
    import scipy.sparse as sp

    from .._concurrency import quiet_notes
    from ..graph import neighbor_graph
    from ..spectrum import eigensystem
    from .descriptors import MIN_COMPONENT, _large_components

    graph = sp.csr_matrix(neighbor_graph(op, nu=nu))
    main = _large_components(graph, MIN_COMPONENT if min_component is None
                             else float(min_component))[0]
    n = len(op.points)
    alone = int(np.count_nonzero((graph.getnnz(axis=1) == 0) & ~main))
    pairs = min(int(build["k"]) + alone, n)
    eig = eigensystem(op, pairs, seed=int(build["seed"]), cache=cache)
    for _ in range(8):  # each round adds the pairs still missing
        short = want - _shape_mode_count(eig, op, main, zero_modes=zero_modes)
        more = min(pairs + short, n)
        if short <= 0 or more <= pairs:
            break
        pairs = more
        # the same operator again: its warnings (components, isolated points) were given by
        # the first solve, and `pcshape query` printed them twice
        with quiet_notes():
            eig = eigensystem(op, pairs, seed=int(build["seed"]), cache=cache)
    return eig


def _shapedna_of_the_build(op: Any, params: dict[str, Any], build: dict[str, Any],
                           cache: Any) -> Descriptor:
    """ShapeDNA with as many values as the build gives a connected shape.

    ``k`` eigenpairs hold ``k − z`` non-zero eigenvalues when the shape has z zero modes (one
    per connected component; the PCDL's symmetric part has more), and ShapeDNA clamped its
    length to that: an index built with ``-k 20`` took 19 values of most shapes, 18 of a shape
    in two pieces, and skipped it as incompatible. The missing pairs are solved for
    (:func:`_eig_of_the_build`), and the record keeps the build's eigenpair count: the
    descriptor is the first non-zero eigenvalues, however many pairs it took to reach them.

    The count is of the modes :func:`~pcshape.similarity.shapedna` keeps (with ``op``, not
    those of a part under 1 % of the points): counting every non-zero mode left a torus
    with an 18-point stray ribbon 18 values for ``-k 20`` (19 promised), skipped as
    "k=18 (index: 19)".
    """
    from dataclasses import replace

    from .descriptors import shapedna

    k_build = int(build["k"])
    want = min(int(params.get("k", descriptor_defaults(SHAPEDNA)["k"])), k_build - 1)
    eig = _eig_of_the_build(op, want, build, cache, zero_modes=False)
    dna = shapedna(eig, op=op, **{**params, "k": want})
    return replace(dna, params={**dna.params, "eigenpairs": k_build})


def _describe_cloud(cloud: Any, kind: str, params: dict[str, Any], build: dict[str, Any],
                    cache: Any) -> Descriptor:
    if kind == D2:
        from .descriptors import d2_distribution

        return d2_distribution(cloud, **params)
    from ..operator import laplacian

    op = laplacian(cloud, method=build["method"], **operator_kwargs(build))
    if kind == SHAPEDNA:
        return _shapedna_of_the_build(op, params, build, cache)
    from dataclasses import replace

    from .descriptors import feature_vector, hks_histogram

    # k modes of the shape itself, zero modes included (the HKS sums them): 30 far points
    # beside a 3,000-point fused_spheres took 30 of the 100 pairs, and its feature vector
    # was 0.083 from the clean cloud's (0.776 to a torus; now 0.0028). The record keeps the
    # build's k, so indexes compare as before (docs/similarity.md, "Stray points and
    # eigenpairs")
    k_build = int(build["k"])
    # which parts are strays is the feature vector's own call (its nu, min_component)
    own = {key: params[key] for key in ("nu", "min_component")
           if kind == FEATURE_VECTOR and key in params}
    eig = _eig_of_the_build(op, k_build, build, cache, zero_modes=True, **own)
    if kind == FEATURE_VECTOR:
        described = feature_vector(eig, op, **params)
    elif kind == HKS_HISTOGRAM:
        described = hks_histogram(eig, op, **params)
    else:
        raise AssertionError(kind)  # build_params checked it
    if len(eig.values) == k_build:  # no strays: the descriptor as it always was
        return described
    return replace(described, params={**described.params, "eigenpairs": k_build})
