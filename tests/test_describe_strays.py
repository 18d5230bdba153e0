"""describe(): far stray points take none of the build's k modes of the shape.

Each far isolated point is a connected component of the operator and takes one zero eigenpair
of the k that describe() solves. The feature vector and the HKS histogram drop the strays'
points (the 1 % rule) but used to keep only k − (strays) modes of the shape itself: a
3,000-point fused_spheres with 30 points 10-20 diameters away was 0.083 from the clean cloud's
feature vector at k = 100 (0.776 to a torus). describe() now solves the pairs the strays took.
"""
from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import pcshape
from pcshape import datasets
from pcshape.similarity import (ShapeIndex, describe, descriptor_distance, feature_vector,
                                hks_histogram)
from pcshape.similarity.pipeline import build_params, index_params

K = 30
N_STRAYS = 20


def _with_strays(points: np.ndarray, m: int, seed: int = 7) -> np.ndarray:
    """``points`` and ``m`` isolated points 10 to 20 of its diameters from its centre."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(m, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    far = 10 * np.linalg.norm(np.ptp(points, axis=0)) * d * rng.uniform(1, 2, (m, 1))
    return np.vstack([points, points.mean(axis=0) + far])


@pytest.fixture(scope="module")
def torus_points() -> np.ndarray:
    return datasets.load("torus", 1500).points


def _literal_k(points: np.ndarray, kind: str):
    """The descriptor from the build's k pairs taken literally (describe() before the fix)."""
    build = build_params(descriptor=kind, k=K)
    op = pcshape.laplacian(pcshape.PointCloud.from_points(points).normalized(), method="spcl")
    eig = pcshape.eigensystem(op, K, seed=0)
    fn = feature_vector if kind == "feature_vector" else hks_histogram
    return fn(eig, op, **build["descriptor_params"])


@pytest.mark.parametrize("kind", ["feature_vector", "hks_histogram"])
def test_far_stray_points_leave_the_descriptor_of_the_clean_cloud(torus_points, kind):
    """torus 1500 + 20 far points, k = 30: feature vector 0.164 from the clean cloud's, HKS
    histogram 0.536; now 2.5e-14 / 7e-16 (with the operator before b79872a, whose ε the
    strays moved, 0.0059 / 0.0068)."""
    build = {"descriptor": kind, "k": K}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pcshape.PcshapeWarning)  # isolated points, said
        noisy = _with_strays(torus_points, N_STRAYS)
        clean, strays = describe(torus_points, build), describe(noisy, build)
        before = _literal_k(noisy, kind)
    # the index's params are unchanged: eigenpairs is the build's k, however many were solved
    assert strays.params == clean.params == before.params
    assert strays.params["eigenpairs"] == K
    index = ShapeIndex(kind, index_params(build_params(**build)), build_params(**build))
    index.add("clean", clean)
    index.add("strays", strays)
    after_d, before_d = descriptor_distance(clean, strays), descriptor_distance(clean, before)
    assert before_d > 0.1      # the defect, measured by the literal-k path
    assert after_d < 0.05 and after_d < 0.2 * before_d


def test_the_descriptor_gets_k_modes_of_the_shape(torus_points, monkeypatch):
    """The eigensystem handed to the feature vector holds K modes whose M-mass lies mostly
    on the shape's own parts (zero modes included) and one more pair per far point."""
    from pcshape.graph import neighbor_graph
    from pcshape.similarity import descriptors

    seen = {}
    original = descriptors.feature_vector

    @functools.wraps(original)  # describe() reads the descriptor's parameters off it
    def spy(eig, op, **kwargs):
        seen["eig"], seen["op"] = eig, op
        return original(eig, op, **kwargs)

    monkeypatch.setattr(descriptors, "feature_vector", spy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pcshape.PcshapeWarning)
        describe(_with_strays(torus_points, N_STRAYS), {"k": K})
    eig, op = seen["eig"], seen["op"]
    main = descriptors._large_components(neighbor_graph(op), descriptors.MIN_COMPONENT)[0]
    assert int(main.sum()) == len(torus_points)
    share = np.asarray(eig.mass)[main] @ np.asarray(eig.vectors)[main] ** 2
    assert int(np.count_nonzero(share >= 0.5)) == K
    assert len(eig.values) == K + N_STRAYS


@pytest.mark.parametrize("name", ["torus", "ball_and_cube"])
def test_clouds_without_strays_are_described_as_before(name):
    """No stray: the k pairs are all the shape's, nothing is re-solved, and the descriptors
    are those of the literal-k path to the bit (index entries stay valid)."""
    points = datasets.load(name, 800).points
    for kind in ("feature_vector", "hks_histogram"):
        now, before = describe(points, {"descriptor": kind, "k": K}), _literal_k(points, kind)
        assert np.array_equal(now.values, before.values)
        assert now.params == before.params


def test_a_re_solve_does_not_repeat_the_operators_warnings(torus_points):
    """A stray part (not isolated points) is found only after the first solve, and the
    re-solve of the same operator gave its "connected components" warning a second time
    (`pcshape query` printed it twice)."""
    rng = np.random.default_rng(3)
    part = torus_points[:1] + 30.0 + 0.05 * rng.normal(size=(12, 3))
    cloud = np.vstack([torus_points, part])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        describe(cloud, {"k": K})
    said = [str(w.message) for w in caught if "connected components" in str(w.message)]
    assert len(said) == 1, said


def test_the_strays_are_those_of_the_feature_vectors_own_parameters(torus_points):
    """describe() counted the shape's modes with ν = 10 and the 1 % rule whatever the
    feature vector was given: with ``min_component=0`` (no part is a stray) it still solved
    K + 20 pairs for the 20 far points, and the record said K."""
    noisy = _with_strays(torus_points, N_STRAYS)
    params = {"t": 0.005, "min_component": 0.0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pcshape.PcshapeWarning)
        got = describe(noisy, {"k": K, "descriptor_params": params})
        op = pcshape.laplacian(pcshape.PointCloud.from_points(noisy).normalized(),
                               method="spcl")
        literal = feature_vector(pcshape.eigensystem(op, K, seed=0), op, **params)
    assert np.array_equal(got.values, literal.values)
    assert got.params == literal.params
