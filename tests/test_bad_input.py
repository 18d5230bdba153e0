"""Bad input through the Python API: the generated corpus, and property-based fuzzing.

Every malformed input must give :class:`pcshape.InputError` (a ``ValueError``) with the
file in a one-line message, or a valid cloud; never another exception, never a hang.
"""
from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import pcshape
from pcshape import InputError, PcshapeWarning, PointCloud, check_points

from badinput import Case, make_corpus

_KINDS = [c.kind for c in make_corpus(tempfile.mkdtemp(prefix="pcshape-corpus-"))]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Case]:
    root = tmp_path_factory.mktemp("corpus")
    cases = make_corpus(root)
    yield {c.kind: c for c in cases}
    locked = root / "unreadable.xyz"
    if locked.exists():
        locked.chmod(0o644)  # let pytest clean the folder up


def check_valid_cloud(cloud: PointCloud) -> None:
    assert isinstance(cloud, PointCloud)
    assert cloud.points.dtype == np.float64 and cloud.points.ndim == 2
    assert cloud.points.shape[1] == 3 and len(cloud) >= 4
    assert np.isfinite(cloud.points).all()
    if cloud.valid_mask is not None:
        assert int(cloud.valid_mask.sum()) == len(cloud)
    for value in [cloud.normals, cloud.colors, *cloud.fields.values()]:
        assert value is None or len(value) == len(cloud)


def check_error(exc: InputError, path: str) -> None:
    message = str(exc)
    assert isinstance(exc, ValueError)
    assert message.startswith(f"{path}: ") and len(message) > len(path) + 5
    assert "\n" not in message and "Traceback" not in message


def test_corpus_is_large_and_covers_issue_8():
    assert len(_KINDS) >= 50 and len(set(_KINDS)) == len(_KINDS)
    text = " ".join(_KINDS)
    for needle in ["empty-", "ply-ascii-fewer", "ply-binary-cut", "pcd-ascii-fewer",
                   "pcd-binary-cut", "off-fewer", "wrong-uncompressed", "width-height",
                   "pcd-unknown-field-type", "lzf-corrupt", "lzf-random", "garbage-", "stray-token",
                   "only-nan", "-1-points", "-2-points", "-3-points", "all-identical", "collinear",
                   "1e12", "1e-12", "mixed-nan-inf", "directory", "unreadable", "count-1e12"]:
        assert needle in text, needle


@pytest.mark.timeout(10)
@pytest.mark.parametrize("kind", _KINDS)
def test_read_bad_input(corpus, kind):
    case = corpus[kind]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            cloud = pcshape.read(case.path)
        except InputError as exc:
            assert case.must_fail is not False, f"{kind} should read: {exc}"
            check_error(exc, case.path)
            # an error comes alone (no "dropped" warning first): the CLI prints one line
            assert not [w for w in caught if issubclass(w.category, PcshapeWarning)]
            return
    assert case.must_fail is not True, f"{kind} should have been refused"
    check_valid_cloud(cloud)
    ours = [w for w in caught if issubclass(w.category, PcshapeWarning)]
    assert bool(ours) == case.warns, [str(w.message) for w in ours]
    if ours:
        assert "dropped" in str(ours[0].message) and case.path in str(ours[0].message)


def test_read_mesh_bad_input(corpus):
    # read_mesh shares the parsers: the same files fail the same way, or give a valid mesh
    for case in corpus.values():
        if os.path.splitext(case.path)[1] not in (".off", ".obj", ".stl", ".ply"):
            continue
        try:
            mesh = pcshape.read_mesh(case.path)
        except InputError as exc:
            check_error(exc, case.path)
        else:
            assert mesh.faces.max() < mesh.n_vertices and np.isfinite(mesh.vertices).all()


def test_huge_and_tiny_coordinates_keep_their_values(corpus):
    big = pcshape.read(corpus["xyz-coordinates-1e12"].path)
    tiny = pcshape.read(corpus["xyz-coordinates-1e-12"].path)
    np.testing.assert_allclose(big.points / 1e12, tiny.points / 1e-12, rtol=1e-12)
    assert 1e11 < np.abs(big.points).max() < 1e13


# ---------------------------------------------------------------------- Hypothesis
EXTENSIONS = [".ply", ".pcd", ".xyz", ".off", ".npy", ".obj", ".stl", ".csv"]
# PCSHAPE_FUZZ_EXAMPLES=2000 for a deeper run than the suite's quick one
FUZZ_EXAMPLES = int(os.environ.get("PCSHAPE_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=FUZZ_EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def _read_any(path: str) -> None:
    try:
        cloud = pcshape.read(path)
    except InputError as exc:
        check_error(exc, path)
    else:
        check_valid_cloud(cloud)


@FUZZ
@given(blob=st.binary(max_size=2048), ext=st.sampled_from(EXTENSIONS))
def test_random_bytes(tmp_path, blob, ext):
    path = tmp_path / f"fuzz{ext}"
    path.write_bytes(blob)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        _read_any(str(path))


def _seed_files() -> dict[str, bytes]:
    """Small valid files of every format, to be mutated (deeper than random bytes)."""
    root = Path(tempfile.mkdtemp(prefix="pcshape-seed-"))
    cloud = pcshape.datasets.sphere(30, seed=1)
    out = {}
    for ext in (".ply", ".xyz", ".npy"):
        cloud.write(root / f"s{ext}", label=np.arange(30))
        out[ext] = (root / f"s{ext}").read_bytes()
    for case in make_corpus(root / "c"):
        if case.kind in ("good-pcd-ascii", "good-pcd-binary-compressed", "good-off"):
            out[case.kind] = Path(case.path).read_bytes()
    return out


SEEDS = _seed_files()


@FUZZ
@given(name=st.sampled_from(sorted(SEEDS)), data=st.data())
def test_mutated_valid_files(tmp_path, name, data):
    blob = bytearray(SEEDS[name])
    action = data.draw(st.sampled_from(["truncate", "flip", "insert", "replace-digit"]))
    pos = data.draw(st.integers(0, len(blob) - 1))
    if action == "truncate":
        blob = blob[:pos]
    elif action == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            blob[data.draw(st.integers(0, len(blob) - 1))] ^= data.draw(st.integers(1, 255))
    elif action == "insert":
        blob[pos:pos] = data.draw(st.binary(min_size=1, max_size=16))
    else:
        digits = [i for i, b in enumerate(blob) if chr(b).isdigit()]
        if digits:
            blob[data.draw(st.sampled_from(digits))] = ord(data.draw(st.sampled_from("x-.e9 ")))
    ext = name if name.startswith(".") else {"good-pcd-ascii": ".pcd", "good-off": ".off",
                                             "good-pcd-binary-compressed": ".pcd"}[name]
    path = tmp_path / f"mut{ext}"
    path.write_bytes(bytes(blob))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PcshapeWarning)
        _read_any(str(path))


def test_a_value_near_the_float_maximum_reads_back_from_text(tmp_path):
    """Hypothesis's find: 1.7e308 written to .xyz as "1.7e+308" beside "1.0" and zeros was
    refused ("Numerical result out of range": the written-precision estimate took 10 ** 309)."""
    arr = np.zeros((12, 3))
    arr[0, 0], arr[-1, 0] = 1.0, 1.7e308
    path = tmp_path / "arr.xyz"
    pcshape.io.write_cloud(path, PointCloud(arr), value=np.arange(12))
    np.testing.assert_array_equal(pcshape.read(path).points, arr)


@FUZZ
@given(arr=hnp.arrays(np.float64, st.tuples(st.integers(0, 30), st.just(3)),
                      elements=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                         st.sampled_from([1e12, -1e-12, 5e-324, 1.7e308]))),
       ext=st.sampled_from([".ply", ".xyz", ".npy"]))
def test_random_arrays_through_writers_and_readers(tmp_path, arr, ext):
    """Whatever points are written, reading gives back exactly the finite rows, or refuses."""
    path = tmp_path / f"arr{ext}"
    pcshape.io.write_cloud(path, PointCloud(arr), value=np.arange(len(arr)))
    finite = np.isfinite(arr).all(axis=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            cloud = pcshape.read(path)
        except InputError as exc:
            check_error(exc, str(path))
            assert finite.sum() < 4
            return
    assert finite.sum() >= 4
    np.testing.assert_array_equal(cloud.points, arr[finite])
    np.testing.assert_array_equal(cloud.fields["value"], np.flatnonzero(finite))
    np.testing.assert_array_equal(cloud.valid_mask, finite)
    assert any(issubclass(w.category, PcshapeWarning) for w in caught) == (not finite.all())


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)
wild = st.one_of(finite_or_not, st.sampled_from([0.0, 1e12, -1e12, 1e-12, 1e300, -1e308]))


@FUZZ
@given(arr=hnp.arrays(dtype=st.sampled_from([np.float64, np.float32, np.int32]),
                      shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=12),
                      elements=None))
def test_check_points_random_arrays(arr):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for drop in (False, True):
            try:
                points, kept = check_points(arr, drop_nonfinite=drop)
            except InputError as exc:
                assert "\n" not in str(exc)
                continue
            assert points.shape == (int(kept.sum()), 3) and len(points) >= 4
            assert np.isfinite(points).all() and points.dtype == np.float64


@FUZZ
@given(arr=hnp.arrays(np.float64, st.tuples(st.integers(0, 40), st.sampled_from([2, 3, 4])),
                      elements=wild))
def test_point_cloud_random_arrays(arr):
    try:
        cloud = PointCloud.from_points(arr)
    except InputError:
        return
    check_valid_cloud(cloud)


@settings(FUZZ, max_examples=max(30, FUZZ_EXAMPLES // 2))
@given(arr=hnp.arrays(np.float64, st.tuples(st.integers(4, 30), st.just(3)),
                      elements=st.floats(-1e6, 1e6, allow_nan=False, width=32)),
       dup=st.integers(0, 3))
def test_spcl_random_arrays(arr, dup):
    """spcl on random (often degenerate) arrays: an InputError or a valid operator."""
    if dup:  # repeated, coplanar and collinear points are common in real scans
        arr = np.concatenate([arr, arr[: dup * 3]])
        if dup == 2:
            arr[:, 2] = 0.0
        if dup == 3:
            arr[:, 1:] = arr[:, :1] * np.array([2.0, -1.0])
    try:
        op = pcshape.spcl(arr)
    except InputError as exc:
        assert "\n" not in str(exc)
        return
    n = len(arr)
    w = op.stiffness
    assert w.shape == (n, n)
    assert np.isfinite(w.data).all() and np.isfinite(op.mass).all()
    assert abs(w - w.T).max() <= 1e-9 * max(1.0, abs(w).max())
    np.testing.assert_allclose(np.asarray(w.sum(axis=1)).ravel(), 0.0,
                               atol=1e-8 * max(1.0, abs(w).max()))
    assert (op.mass > 0).all()


# ------------------------------------------------------- bad arguments, found by fuzzing
@pytest.fixture(scope="module")
def two_clouds():
    from pcshape import datasets

    c, c2 = datasets.sphere(800, seed=0), datasets.torus(600, seed=0)
    op, op2 = pcshape.laplacian(c), pcshape.laplacian(c2)
    return c, op, pcshape.eigensystem(op, 30), c2, op2, pcshape.eigensystem(op2, 30)


def test_operators_refuse_non_finite_or_too_small_parameters():
    from pcshape import datasets

    c = datasets.sphere(300, seed=0)
    bad = [(pcshape.robust_laplacian, {"n_neighbors": 0}), (pcshape.robust_laplacian,
                                                           {"n_neighbors": 2}),
           (pcshape.pcdl, {"epsilon": np.nan}), (pcshape.pcdl, {"epsilon": 0.0}),
           (pcshape.spcl, {"epsilon": np.inf}), (pcshape.spcl, {"kernel_width": np.inf}),
           (pcshape.spcl, {"n_neighbors": 12.5})]
    for build, kwargs in bad:
        if build is pcshape.robust_laplacian:
            pytest.importorskip("robust_laplacian")
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            build(c, **kwargs)


def test_pieces_of_another_cloud_are_refused(two_clouds):
    c, op, eig, c2, op2, eig2 = two_clouds
    with pytest.raises(ValueError, match="op has 600 points but the cloud 800"):
        pcshape.segment(c, op=op2, k=30)
    with pytest.raises(ValueError, match="eig has 600 points"):
        pcshape.segment(c, op=op, eig=eig2)
    for describe, args in ((pcshape.hks_histogram, (eig, op2)), (pcshape.feature_vector,
                                                                 (eig2, op))):
        with pytest.raises(ValueError, match="same cloud"):
            describe(*args)
    # as many points, other positions (a torus and a sphere of 700): accepted until the
    # ninth session, and the result was the other cloud's
    from pcshape import datasets

    torus, ball = datasets.torus(700, seed=1), datasets.sphere(700, seed=2)
    op_t, op_b = pcshape.laplacian(torus), pcshape.laplacian(ball)
    with pytest.raises(ValueError, match="op was built on other points"):
        pcshape.segment(torus, op=op_b, k=20)
    with pytest.raises(ValueError, match="eig was solved for another operator"):
        pcshape.segment(torus, op=op_t, eig=pcshape.eigensystem(op_b, 20))
    # the operator of the normalised cloud is still this cloud's
    assert pcshape.segment(torus, op=pcshape.laplacian(torus.normalized()), k=20).n_segments >= 1
    eig_b = pcshape.eigensystem(op_b, 20)
    for describe in (pcshape.hks_histogram, pcshape.feature_vector):
        with pytest.raises(ValueError, match="same cloud"):
            describe(eig_b, op_t)
    normalised = pcshape.laplacian(torus.normalized())
    pcshape.feature_vector(pcshape.eigensystem(normalised, 20), normalised)  # one operator: fine


def test_non_finite_arguments_and_descriptors_are_refused(two_clouds):
    from dataclasses import replace

    c, op, eig, *_ = two_clouds
    with pytest.raises(ValueError, match="radius"):
        pcshape.sharp_edges(op, radius=np.nan)
    for kwargs in ({"threshold": np.nan}, {"barrier_radius": np.nan}, {"min_seed": 0}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            pcshape.curvature_segmentation(op, **kwargs)
    seg = pcshape.segment(c, op=op, eig=eig)
    for alpha in (np.nan, -1.0, 2.0):
        with pytest.raises(ValueError, match="alpha"):
            pcshape.group_segments(seg, alpha=alpha)
    fv = pcshape.feature_vector(eig, op)
    bad = replace(fv, values=np.full_like(fv.values, np.nan))
    with pytest.raises(ValueError, match="NaN"):
        pcshape.ShapeIndex(fv.kind).add("bad", bad)
    with pytest.raises(ValueError, match="NaN"):
        pcshape.shape_distance(fv, bad)


def test_eigensystem_and_signature_arguments(two_clouds):
    c, op, eig, *_ = two_clouds
    for kwargs in ({"sigma": np.nan}, {"tol": "a"}, {"k": None}, {"seed": "x"}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            pcshape.eigensystem(op, **{"k": 10, **kwargs})
    with pytest.raises(TypeError, match="cache"):
        pcshape.eigensystem(op, 10, cache=3)
    with pytest.raises(TypeError, match="LaplaceOperator"):
        pcshape.eigensystem(c.points, 10)
    with pytest.raises(ValueError, match="1..30"):
        eig.truncated(-1)
    h = pcshape.hks(eig, 1e300)  # the long-time limit 1/area, without overflow
    np.testing.assert_allclose(h, 1.0 / eig.mass.sum(), rtol=1e-9)


def test_wrong_kinds_of_argument_say_what_was_expected(two_clouds):
    """Passing the operator where the eigensystem goes (and the like) died deep inside with
    "'LaplaceOperator' object has no attribute 'values'"; a path where points go, with
    "could not convert string to float"."""
    c, op, eig, *_ = two_clouds
    seg = pcshape.segment(c, op=op, eig=eig)
    f = np.ones(len(c))
    wrong = [("Eigensystem", pcshape.hks, (op, 0.1)), ("Eigensystem", pcshape.hks_times, (op,)),
             ("Eigensystem", pcshape.wks, (op,)), ("Eigensystem", pcshape.gps, (op,)),
             ("Eigensystem", pcshape.heat_kernel, (op, 0.1, [0])),
             ("LaplaceOperator", pcshape.persistence_segmentation, (eig, f)),
             ("LaplaceOperator", pcshape.neighbor_graph, (c,)),
             ("LaplaceOperator", pcshape.local_maxima, (eig, f)),
             ("LaplaceOperator", pcshape.ring_neighborhoods, (c, 0)),
             ("LaplaceOperator", pcshape.curvature_segmentation, (eig,)),
             ("LaplaceOperator", pcshape.sharp_edges, (c,)),
             ("Segmentation", pcshape.group_segments, (seg.labels,)),
             ("Segmentation", pcshape.remove_small_segments, (eig,)),
             ("Eigensystem", pcshape.feature_vector, (op, eig)),
             ("Eigensystem", pcshape.hks_histogram, (op,)),
             ("Eigensystem", pcshape.shapedna, (op,))]
    for expected, call, args in wrong:
        with pytest.raises(TypeError, match=f"{call.__name__}: .* must be an? {expected}"):
            call(*args)
    for kwargs, expected in (({"op": eig}, "LaplaceOperator"),
                             ({"op": op, "eig": op}, "Eigensystem"),
                             ({"method": "heatwalk", "eig": op}, "Eigensystem")):
        with pytest.raises(TypeError, match=f"segment: .* must be an? {expected}"):
            pcshape.segment(c, **kwargs)
    with pytest.raises(InputError, match="got the path 'bunny.ply': read it with pcshape.read"):
        pcshape.segment("bunny.ply")
    for energies in ([np.nan], []):
        with pytest.raises(ValueError, match="energies"):
            pcshape.wks(eig, energies=energies)
    with pytest.raises(ValueError, match="n must be an integer"):
        pcshape.wks(eig, n=2.5)


def test_face_labels_must_fit_the_mesh():
    from pcshape.evaluate import point_labels_to_faces, sample_labels_to_faces

    faces = np.array([[0, 1, 2], [1, 2, 3]])
    assert point_labels_to_faces(faces, [0, 0, 1, 1]).tolist() == [0, 1]
    for labels, match in (([0, 1], "one label per mesh vertex"), ([0.7, 0, 1, 1], "integers")):
        with pytest.raises(ValueError, match=match):
            point_labels_to_faces(faces, labels)
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        point_labels_to_faces(faces.ravel(), [0, 0, 1, 1])
    with pytest.raises(ValueError, match="2 faces"):
        sample_labels_to_faces(faces, [0, 5], [1, 1])


def test_counts_and_sizes_are_not_truncated_or_coerced():
    from pcshape import datasets
    from pcshape.errors import MemoryBudgetError

    for build, kwargs in ((datasets.cube, {"side": 0.0}), (datasets.sphere, {"radius": np.nan}),
                          (datasets.fused_spheres, {"radii": (1.0, -1.0)})):
        with pytest.raises(ValueError, match="finite and > 0"):
            build(100, **kwargs)
    with pytest.raises(ValueError, match="integer"):
        datasets.sphere(2.5)
    c = datasets.sphere(400, seed=0)
    op = pcshape.laplacian(c)
    eig = pcshape.eigensystem(op, 20)
    f = pcshape.hks(eig, 0.05)
    for kwargs in ({"n_segments": 5.5}, {"n_segments": True}, {"nu": 2.5}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            pcshape.persistence_segmentation(op, f, **kwargs)
    assert pcshape.persistence_segmentation(op, f, n_segments=np.int64(3)).n_segments == 3
    with pytest.raises(ValueError, match="integer"):
        pcshape.hks_times(eig, 2.5)
    with pytest.raises(MemoryBudgetError, match="D2"):
        pcshape.d2_distribution(c, n_pairs=10**12)
    # an int past int64 is a whole number: np.isfinite refused it with a TypeError
    from pcshape._args import count

    assert count(10 ** 30, "k") == 10 ** 30
    with pytest.raises(ValueError, match="k must be >= 1, got -1000000000000000000000000000000"):
        count(-10 ** 30, "k")
    with pytest.raises(ValueError, match="n_neighbors must be >= 3"):
        pcshape.spcl(c, n_neighbors=-10 ** 30)
