"""Coinciding points downstream of the operator (issue 8: duplicates are handled).

The operators give a group of coinciding points one local geometry and keep them out of each
other's neighbour lists. Everything that reads the rows or the lists must then treat the group
as one point: a cloud with every point twice must segment, find feature points and flag sharp
edges exactly as the cloud itself, each copy with its original's result.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import pcshape
from pcshape import datasets
from pcshape.graph import distinct_points


@pytest.fixture(scope="module")
def sphere_twice():
    pts = datasets.load("sphere", n=400, seed=0).points
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clean = pcshape.laplacian(pts)
        doubled = pcshape.laplacian(np.vstack([pts, pts]))
        f_clean = pcshape.hks(pcshape.eigensystem(clean, 30), 0.05)
        f_doubled = pcshape.hks(pcshape.eigensystem(doubled, 30), 0.05)
    return clean, doubled, f_clean, f_doubled


def test_the_distinct_view_is_the_clean_operator(sphere_twice):
    clean, doubled, _, _ = sphere_twice
    assert distinct_points(clean) is None
    twins = distinct_points(doubled)
    assert twins is not None and len(twins.first) == 400
    np.testing.assert_array_equal(twins.group, np.tile(np.arange(400), 2))
    np.testing.assert_allclose(twins.op.stiffness.toarray(), clean.stiffness.toarray(),
                               rtol=1e-12, atol=1e-12 * abs(clean.stiffness).max())
    np.testing.assert_allclose(twins.op.mass, clean.mass, rtol=1e-12)
    assert abs(twins.op.stiffness.sum(axis=1)).max() < 1e-12 * abs(clean.stiffness).max()


@pytest.mark.parametrize("kind", ["spcl", "knn"])
def test_neighbor_graph_ties_each_copy_to_its_original(sphere_twice, kind):
    clean, doubled, _, _ = sphere_twice
    g = pcshape.neighbor_graph(doubled, kind=kind)
    assert (g != g.T).nnz == 0 and g.diagonal().max() == 0
    assert all(g[i, i + 400] for i in range(400))          # every copy tied to its original
    # among the originals, the clean cloud's graph
    assert (g[:400, :400] != pcshape.neighbor_graph(clean, kind=kind)).nnz == 0


@pytest.mark.parametrize("tau", [0.0, "auto"])
@pytest.mark.parametrize("kind", ["spcl", "knn"])
def test_persistence_of_a_doubled_cloud_is_the_clouds(sphere_twice, kind, tau):
    # tau = 0 keeps every maximum: the test that copies make no maxima of their own
    clean, doubled, f_clean, f_doubled = sphere_twice
    a = pcshape.persistence_segmentation(clean, f_clean, tau=tau, neighbors=kind)
    b = pcshape.persistence_segmentation(doubled, f_doubled, tau=tau, neighbors=kind)
    assert b.n_segments == a.n_segments and b.params["duplicates"] == 400
    np.testing.assert_array_equal(b.labels[:400], a.labels)
    np.testing.assert_array_equal(b.labels[400:], a.labels)
    assert (b.peak % 400 == a.peak).all()
    # each peak is the copy with the pair's higher value
    pair = np.maximum(f_doubled[:400], f_doubled[400:])
    np.testing.assert_array_equal(b.peak_value, pair[a.peak])
    np.testing.assert_array_equal(f_doubled[b.peak], pair[a.peak])


def test_feature_points_of_a_doubled_cloud_are_the_clouds(sphere_twice):
    clean, doubled, f_clean, f_doubled = sphere_twice
    a = pcshape.local_maxima(clean, f_clean)
    b = pcshape.local_maxima(doubled, f_doubled)
    assert len(a) > 3
    np.testing.assert_array_equal(np.sort(b % 400), np.sort(a))
    # the copy that carries the group's (slightly) higher value stands for it
    other = np.where(b < 400, b + 400, b - 400)
    assert (f_doubled[b] >= f_doubled[other]).all()
    r = pcshape.ring_neighborhoods(doubled, 7 + 400)
    assert (r.one < 400).all() and 7 not in r.two
    np.testing.assert_array_equal(r.two, pcshape.ring_neighborhoods(clean, 7).two)


def test_curvature_and_edges_of_a_doubled_cube_are_the_cubes():
    pts = datasets.load("cube", n=3000, seed=0).points
    clean = pcshape.laplacian(pts)
    doubled = pcshape.laplacian(np.vstack([pts, pts]))
    edges = pcshape.sharp_edges(clean)
    np.testing.assert_array_equal(pcshape.sharp_edges(doubled), np.tile(edges, 2))
    a = pcshape.curvature_segmentation(clean)
    b = pcshape.curvature_segmentation(doubled)
    assert b.n_segments == a.n_segments
    np.testing.assert_array_equal(b.labels, np.tile(a.labels, 2))
    assert b.params["sharp"] == 2 * a.params["sharp"]


def test_local_maxima_refuses_nan(sphere_twice):
    clean, _, f_clean, _ = sphere_twice
    f = f_clean.copy()
    f[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        pcshape.local_maxima(clean, f)
    masked = f_clean.copy()
    top = pcshape.local_maxima(clean, f_clean)[0]
    masked[top] = -np.inf  # a mask: that point is never a maximum, the rest still work
    got = pcshape.local_maxima(clean, masked)
    assert top not in got and len(got) > 0


def test_operators_that_list_copies_as_neighbours_get_clean_lists():
    """robust_laplacian's neighbour lists are k-nearest on the raw points, copies included:
    the distinct view takes the distinct points' own k nearest, so edges and curvature still
    match the single cloud. The view is computed once per operator."""
    from dataclasses import replace

    from pcshape.operator.local import knn, pca_frames

    def listing_copies(points):
        op = pcshape.laplacian(points)
        nb, _ = knn(points, 16)
        return replace(op, neighbors=nb, normals=pca_frames(points, nb)[2], method="other",
                       params={"method": "other"})

    pts = datasets.load("cube", n=2000, seed=0).points
    single, doubled = listing_copies(pts), listing_copies(np.vstack([pts, pts]))
    view = distinct_points(doubled)
    assert view is distinct_points(doubled)  # cached
    assert not (view.op.neighbors == np.arange(2000)[:, None]).any()
    for rule in ("crease", "pairs"):
        np.testing.assert_array_equal(pcshape.sharp_edges(doubled, rule=rule)[:2000],
                                      pcshape.sharp_edges(single, rule=rule))


def test_many_copies_of_one_point_are_grouped_without_quadratic_cost():
    """c copies of one point were c²/2 pairs for the KD-tree's pair query: 8,000 zeros beside
    a 20,000-point sphere took 1.9 GB in duplicate_groups (pcshape info, the operators)."""
    import tracemalloc

    from pcshape.operator.local import duplicate_groups

    sphere = datasets.sphere(20000, seed=0).points
    cloud = np.vstack([sphere, np.zeros((8000, 3)), sphere[:5] + 1e-12])
    tracemalloc.start()
    group, first, counts = duplicate_groups(cloud)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 100e6, peak  # O(n) arrays only (1.9 GB before)
    assert len(first) == 20001 and counts.max() == 8000
    assert (group[20000:28000] == group[20000]).all()
    np.testing.assert_array_equal(group[28000:], group[:5])  # near-copies join their points
    np.testing.assert_array_equal(group[:20000], np.arange(20000))  # first points keep order



def test_knn_components_count_copies_with_their_position():
    # 25 copies of each of a cube's 8 corners filled every corner's k nearest with its own
    # copies: 8 "components" for one cube (pcshape info's report)
    from pcshape.graph import knn_component_sizes

    cube = datasets.cube(600, seed=0).points
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    cloud = np.concatenate([cube, np.repeat(corners, 25, axis=0)])
    assert knn_component_sizes(cloud, 8).tolist() == [len(cloud)]
    apart = np.concatenate([cube, cube + 10.0])
    assert sorted(knn_component_sizes(apart, 8).tolist()) == [600, 600]


@pytest.mark.parametrize("copies", ["every", "every tenth"])
def test_the_rate_floor_raises_a_doubled_cloud_where_it_raises_the_cloud(copies):
    """The floor's rates counted the weight between two copies of a point (the kernel at
    distance 0, which the single point does not have): on a doubled mechanical part other
    points were raised and the eigenvalues moved by 1e-3, the HKS by 7 %."""
    pts = datasets.load("mechanical_part", n=4000).points
    more = pts if copies == "every" else pts[::10]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clean = pcshape.spcl(pts)
        doubled = pcshape.spcl(np.vstack([pts, more]))
        e_clean, e_doubled = (pcshape.eigensystem(op, 40) for op in (clean, doubled))
    assert clean.params["rates_raised"] > 0  # the floor is at work on this cloud
    np.testing.assert_allclose(e_doubled.values[1:], e_clean.values[1:], rtol=1e-9)
    t = 0.1 / e_clean.values[1]
    np.testing.assert_allclose(pcshape.hks(e_doubled, t)[:len(pts)], pcshape.hks(e_clean, t),
                               rtol=1e-9)
