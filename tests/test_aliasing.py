"""Results own their arrays; seeds follow one rule; trimesh-like inputs; warnings at the
user's line; the mass as a matrix (integration audit, session 20: defects 1, 2, 3, 5, 9)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import pcshape
from pcshape import datasets
from pcshape.errors import PcshapeWarning


def _shares(a, b) -> bool:
    return np.shares_memory(np.asarray(a), np.asarray(b))


# ----------------------------------------------------------------- defect 1: aliasing
def test_clouds_and_operators_do_not_alias_a_reused_buffer():
    # frames streamed into one buffer: every cloud and operator was the last frame
    buf = np.empty((400, 3))
    frames, clouds, ops = [], [], []
    for name in ("sphere", "torus"):
        frames.append(datasets.load(name, n=400).points.copy())
        buf[:] = frames[-1]
        clouds.append(pcshape.PointCloud(buf))
        ops.append(pcshape.laplacian(buf))
    for frame, cloud, op in zip(frames, clouds, ops):
        np.testing.assert_array_equal(cloud.points, frame)
        np.testing.assert_array_equal(op.points, frame)
    assert pcshape.PointCloud(buf).points is not buf


def test_check_points_and_from_points_own_their_arrays():
    P = datasets.load("sphere", n=200).points.copy()
    for out in (pcshape.check_points(P)[0], pcshape.PointCloud.from_points(P).points,
                pcshape.check_points(P[::1])[0]):
        assert not _shares(out, P)
    F = np.asfortranarray(P)  # a converted array is new already: kept, C-ordered
    assert pcshape.check_points(F)[0].flags.c_contiguous


@pytest.mark.parametrize("method", ["spcl", "pcdl"])
def test_operator_points_are_not_the_clouds(method):
    cloud = datasets.load("sphere", n=300)
    op = pcshape.laplacian(cloud, method=method)
    assert not _shares(op.points, cloud.points)
    P = cloud.points.copy()
    assert not _shares(pcshape.laplacian(P, method=method).points, P)


def test_cloud_copies_every_given_array():
    cloud0 = datasets.load("sphere", n=100)
    normals = cloud0.normals.copy()
    colors = np.zeros((100, 3), np.uint8)
    field = np.arange(100)
    mask = np.ones(100, bool)
    c = pcshape.PointCloud(cloud0.points, normals=normals, colors=colors,
                           fields={"f": field}, valid_mask=mask)
    for mine, given in ((c.points, cloud0.points), (c.normals, normals), (c.colors, colors),
                        (c.fields["f"], field), (c.valid_mask, mask)):
        assert not _shares(mine, given)
    assert c.points.flags.writeable  # not read-only: numba would compile every kernel again


def test_derived_clouds_share_no_array_with_their_source():
    c = datasets.load("mechanical_part", n=300)
    c = pcshape.PointCloud(c.points, normals=c.normals, colors=np.full((len(c), 3), 7, np.uint8),
                           fields=c.fields)
    for derived in (c.normalized(), c.with_noise(0.1), c.subset(np.arange(len(c))),
                    c.subsample(len(c)).cloud):
        for a, b in ((derived.points, c.points), (derived.normals, c.normals),
                     (derived.colors, c.colors)):
            assert not _shares(a, b)
        for key in c.fields:
            assert not _shares(derived.fields[key], c.fields[key])


def test_eigensystem_mass_is_its_own():
    op = pcshape.laplacian(datasets.load("sphere", n=300))
    before = op.mass.copy()
    lam = pcshape.eigensystem(op, 6).values
    eig = pcshape.eigensystem(op, 6)
    assert not _shares(eig.mass, op.mass)
    m = eig.mass
    m /= m.sum()  # normalising "my" eigensystem's mass changed op.mass (λ₁ 1.917 -> 24.14)
    np.testing.assert_array_equal(op.mass, before)
    np.testing.assert_array_equal(pcshape.eigensystem(op, 6).values, lam)
    fast = pcshape.eigensystem(op, 6, method="fast")
    assert not _shares(fast.mass, op.mass)
    short = eig.truncated(3)
    for a, b in ((short.mass, eig.mass), (short.vectors, eig.vectors), (short.values, eig.values)):
        assert not _shares(a, b)


def test_remove_small_segments_shares_nothing_with_its_input():
    cloud = datasets.load("torus", n=600)
    seg = pcshape.segment(cloud, k=30, types=2)
    _, cleaned = pcshape.remove_small_segments(seg, 0.05)
    assert seg.diagram is not None
    for name in ("births", "deaths", "peaks"):
        assert not _shares(getattr(cleaned.diagram, name), getattr(seg.diagram, name))
    if "types" in seg.params and "types" in cleaned.params:
        assert not _shares(cleaned.params["types"].point_types, seg.params["types"].point_types)


# ----------------------------------------------------------------- defect 2: seeds
@pytest.mark.parametrize("bad", [1.5, True, -1, "1", [1]])
def test_with_noise_refuses_bad_seeds_naming_seed(bad):
    c = datasets.load("sphere", n=100)
    with pytest.raises(ValueError, match=r"^seed must be a non-negative integer, None or a "
                                         r"numpy\.random\.Generator"):
        c.with_noise(0.1, seed=bad)


def test_with_noise_seed_rule():
    c = datasets.load("sphere", n=100)
    np.testing.assert_array_equal(c.with_noise(0.1, seed=1.0).points, c.with_noise(0.1, seed=1).points)
    np.testing.assert_array_equal(c.with_noise(0.1, seed=np.int64(2)).points,
                                  c.with_noise(0.1, seed=2).points)
    np.testing.assert_array_equal(c.with_noise(0.1, seed=np.random.default_rng(3)).points,
                                  c.with_noise(0.1, seed=3).points)
    a, b = c.with_noise(0.1, seed=None), c.with_noise(0.1, seed=None)  # fresh entropy
    assert not np.array_equal(a.points, b.points)


def test_eigensystem_seed_rule():
    op = pcshape.laplacian(datasets.load("sphere", n=700))  # past the dense path: seeded
    with pytest.raises(ValueError, match=r"^seed must be an integer >= 0, got None: .*reproducible"):
        pcshape.eigensystem(op, 5, seed=None)
    for bad in (-1, True, 1.5, "0"):
        with pytest.raises(ValueError, match=r"^seed must be an integer >= 0, got "):
            pcshape.eigensystem(op, 5, seed=bad)
    one = pcshape.eigensystem(op, 5, seed=1)
    whole = pcshape.eigensystem(op, 5, seed=1.0)  # a whole float, as every other seed
    np.testing.assert_array_equal(one.values, whole.values)
    assert whole.params["seed"] == 1 and type(whole.params["seed"]) is int


# ----------------------------------------------------------------- defect 3: .vertices
class _Vertices:
    """What trimesh.PointCloud / trimesh.Trimesh look like to pcshape: a .vertices array, on
    an object of the trimesh package."""

    def __init__(self, vertices):
        self.vertices = vertices


_Vertices.__module__ = "trimesh.points"


def test_other_objects_vertices_are_not_taken_for_points():
    # scipy.spatial.Voronoi's .vertices are the Voronoi vertices: PointCloud(Voronoi(P)) of
    # 200 points was taken as a cloud of its 1,192 vertices
    from scipy.spatial import ConvexHull, Voronoi

    P = datasets.load("sphere", n=200).points
    for obj in (Voronoi(P), ConvexHull(P)):
        with pytest.raises(pcshape.InputError, match="points must be a numeric"):
            pcshape.PointCloud(obj)
    with pytest.raises(pcshape.InputError):  # normals are never read off .vertices
        pcshape.PointCloud(P, normals=_Vertices(P))


def test_objects_with_vertices_are_accepted():
    P = datasets.load("sphere", n=300).points.copy()
    obj = _Vertices(P)
    for cloud in (pcshape.PointCloud(obj), pcshape.PointCloud.from_points(obj)):
        np.testing.assert_array_equal(cloud.points, P)
        assert not _shares(cloud.points, P)
    np.testing.assert_array_equal(pcshape.check_points(obj)[0], P)
    op = pcshape.laplacian(obj)
    ref = pcshape.laplacian(P)
    assert abs(op.stiffness - ref.stiffness).max() == 0
    with pytest.raises(pcshape.InputError, match=r"points must have shape \(n, 3\), got \(300, 2\)"):
        pcshape.PointCloud(_Vertices(P[:, :2]))


def test_trimesh_objects_are_accepted():
    trimesh = pytest.importorskip("trimesh")
    P = datasets.load("sphere", n=300).points
    assert pcshape.segment(trimesh.PointCloud(P), k=20).labels.shape == (300,)
    mesh = trimesh.creation.icosphere(2)
    np.testing.assert_array_equal(pcshape.PointCloud(mesh).points, np.asarray(mesh.vertices))
    assert pcshape.laplacian(mesh).n_points == len(mesh.vertices)
    # describe() took np.asarray(shape) itself: an object array, refused
    from pcshape.similarity import describe, descriptor_distance

    assert descriptor_distance(describe(trimesh.PointCloud(P), {"k": 20}),
                               describe(P, {"k": 20})) == 0.0


# ----------------------------------------------------------------- defect 5: warning line
def test_check_points_warns_at_the_callers_line(tmp_path):
    P = datasets.load("sphere", n=50).points.copy()
    P[0] = np.nan
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        pcshape.check_points(P, drop_nonfinite=True)
    assert [w.filename for w in rec if issubclass(w.category, PcshapeWarning)] == [__file__]
    path = tmp_path / "nan.xyz"
    np.savetxt(path, P)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        pcshape.read(path)  # pcshape.read's attribution stays at its caller
    dropped = [w for w in rec if "dropped" in str(w.message)]
    assert [w.filename for w in dropped] == [__file__]


# ----------------------------------------------------------------- defect 9: mass matrix
def test_eigensystem_takes_a_mass_matrix_or_a_list():
    op = pcshape.laplacian(datasets.load("sphere", n=300))
    ref = pcshape.eigensystem(op, 6).values
    for pair in ((op.stiffness, np.diag(op.mass)), (op.stiffness, sp.diags(op.mass)),
                 [op.stiffness, op.mass], [op.stiffness, op.mass[:, None]]):
        np.testing.assert_array_equal(pcshape.eigensystem(pair, 6).values, ref)
    dense = np.diag(op.mass)
    dense[0, 1] = 1e-3
    sparse = sp.lil_matrix(sp.diags(op.mass))
    sparse[2, 3] = 1e-3
    for M in (dense, sparse.tocsr()):
        with pytest.raises(ValueError, match=r"mass matrix has 1 non-zero off-diagonal"):
            pcshape.eigensystem((op.stiffness, M), 6)
    with pytest.raises(ValueError, match=r"mass matrix is \(3, 3\) for a stiffness of 300"):
        pcshape.eigensystem((op.stiffness, np.eye(3)), 6)


def test_the_built_in_shapes_hand_their_arrays_over():
    """Since the clouds copy what they are given, the generators' fresh arrays were copied
    once in the generator's PointCloud and again by load()'s replace(): a 1,000,000-point
    sphere peaked at 91.6 MiB against 61.0. Peak over the memory the cloud keeps, 200,000
    points: sphere 2.23 before, 1.56 now."""
    import tracemalloc

    tracemalloc.start()
    try:
        cloud = datasets.load("sphere", 200_000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1.8 * (cloud.points.nbytes + cloud.normals.nbytes)
    assert not _shares(cloud.points, cloud.normals)


def test_seeds_wider_than_int64_are_accepted():
    # np.random.default_rng takes them (a SeedSequence's 128-bit entropy); the one seed rule
    # called np.isfinite on such a Python int: a TypeError from NumPy naming no argument
    import numpy.random

    wide = numpy.random.SeedSequence(7).entropy
    cloud = datasets.load("sphere", n=200)
    a = cloud.subsample(10, method="random", seed=wide)
    assert np.array_equal(a.index, cloud.subsample(10, method="random", seed=wide).index)
    assert cloud.with_noise(0.1, seed=2 ** 64).points.shape == (200, 3)
