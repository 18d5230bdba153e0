"""Persistence segmentation (Algorithm 1): agreement with GUDHI's ToMATo, τ and K semantics."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

import pcshape
from pcshape import datasets
from pcshape.graph import neighbor_graph, neighbor_lists
from pcshape.segmentation.persistence import auto_segments, persistence_segmentation

gudhi_tomato = pytest.importorskip("gudhi.clustering.tomato")


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal up to a permutation of the labels."""
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


@pytest.fixture(scope="module")
def clouds():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = {}
        for name, cloud in [("sphere", datasets.sphere(1500, seed=1)),
                            ("torus", datasets.torus(1500, seed=2)),
                            ("fused", datasets.fused_spheres(1500, seed=3))]:
            out[name] = (cloud, pcshape.laplacian(cloud, method="robust"))
        return out


@pytest.fixture(scope="module")
def spcl_operators(clouds):
    """The same clouds under the SPCL, whose own weights make the "spcl" graph."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {name: (cloud, pcshape.spcl(cloud)) for name, (cloud, _) in clouds.items()}


def wavy(points: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(3, 3)) * 3
    return np.sin(points @ w).sum(axis=1) + 0.05 * rng.normal(size=len(points))


@pytest.mark.parametrize("name", ["sphere", "torus", "fused"])
@pytest.mark.parametrize("kind", ["spcl", "knn"])
@pytest.mark.parametrize("operator", ["spcl", "robust"])
def test_equals_tomato(clouds, spcl_operators, name, kind, operator):
    cloud, op = (spcl_operators if operator == "spcl" else clouds)[name]
    graph = neighbor_graph(op, nu=10, kind=kind)
    f = wavy(cloud.points, seed=len(name))
    lists = neighbor_lists(graph)
    for tau in (0.05, 0.3, 1.0):
        seg = persistence_segmentation(op, f, tau=tau, neighbors=kind)
        ref = gudhi_tomato.Tomato(graph_type="manual", density_type="manual", merge_threshold=tau)
        ref.fit(lists, weights=f)
        assert seg.n_segments == ref.n_clusters_
        assert same_partition(seg.labels, ref.labels_)
    ref = gudhi_tomato.Tomato(graph_type="manual", density_type="manual")
    ref.fit(lists, weights=f)
    assert len(seg.diagram.births) == ref.n_leaves_
    for k in (1, 3, 6):
        seg = persistence_segmentation(op, f, n_segments=k, neighbors=kind)
        ref.n_clusters_ = k  # ToMATo re-cuts its hierarchy without refitting
        assert seg.n_segments == ref.n_clusters_ == k
        assert same_partition(seg.labels, ref.labels_)


def test_tie_semantics_lifespan_equal_to_tau_merges():
    # a path graph 0-1-2 with f = 3, 1, 2: the lower peak (2) has prominence 2 - 1 = 1
    g = sp.csr_matrix(np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=float))
    f = np.array([3.0, 1.0, 2.0])
    assert persistence_segmentation(None, f, tau=1.0, graph=g).n_segments == 1  # <= merges
    assert persistence_segmentation(None, f, tau=0.999, graph=g).n_segments == 2
    seg = persistence_segmentation(None, f, tau=0.5, graph=g)
    assert seg.labels.tolist() == [0, 0, 1]  # point 1 joins its highest neighbour
    assert seg.peak.tolist() == [0, 2] and seg.peak_value.tolist() == [3.0, 2.0]
    d = seg.diagram
    assert d.births.tolist() == [3.0, 2.0] and d.deaths[1] == 1.0 and d.deaths[0] == -np.inf
    # the paper's literal rule compares the two maxima: 3 - 2 = 1
    assert persistence_segmentation(None, f, tau=1.0, rule="peaks", graph=g).n_segments == 1
    assert persistence_segmentation(None, f, tau=0.9, rule="peaks", graph=g).n_segments == 2


def test_disconnected_components_never_merge():
    g = sp.block_diag([sp.csr_matrix(np.ones((3, 3)) - np.eye(3))] * 2).tocsr()
    f = np.array([1.0, 2.0, 3.0, 0.5, 0.2, 0.1])
    seg = persistence_segmentation(None, f, tau=100.0, graph=g)
    assert seg.n_segments == 2 and (~np.isfinite(seg.diagram.deaths)).sum() == 2
    with pytest.warns(pcshape.PcshapeWarning, match="1 segment asked, 2 given: the neighbour "
                                                    "graph has 2 connected components"):
        assert persistence_segmentation(None, f, n_segments=1, graph=g).n_segments == 2
    with pytest.warns(pcshape.PcshapeWarning, match="7 segments asked, 2 given: f has 2 local"):
        assert persistence_segmentation(None, f, n_segments=7, graph=g).n_segments == 2


def test_n_segments_and_leaves(clouds):
    cloud, op = clouds["fused"]
    f = wavy(cloud.points, seed=7)
    for k in (2, 5, 9):
        seg = persistence_segmentation(op, f, n_segments=k)
        assert seg.n_segments == k
        assert seg.sizes.sum() == len(f) and (seg.sizes > 0).all()
        assert np.all(np.diff(seg.peak_value) <= 0)  # numbered by decreasing peak
        assert np.array_equal(f[seg.peak], seg.peak_value)
        assert seg.leaves.sum() == len(seg.diagram.births)
        # every point's segment is the one whose peak it flows to: peaks label themselves
        assert np.array_equal(seg.labels[seg.peak], np.arange(k))


def test_auto_is_the_widest_lifespan_gap():
    from pcshape.segmentation import PersistenceDiagram

    d = PersistenceDiagram(births=np.array([10.0, 9, 8, 3, 2.5]),
                           deaths=np.array([-np.inf, 1, 2, 2.9, 2.4]),
                           peaks=np.arange(5))
    # finite lifespans 8, 6, 0.1, 0.1 -> widest (relative) gap after the second: 1 + 2 segments
    assert auto_segments(d) == 3
    # the gap is relative: 100, 50 | 1 beats 1000 | 100, 50 ... only on a log scale
    d = PersistenceDiagram(births=np.r_[2000.0, 1001, 101, 51, 2], deaths=np.r_[-np.inf, 1, 1, 1, 1],
                           peaks=np.arange(5))
    assert auto_segments(d) == 2  # (1000+δ)/(100+δ) = 9.2 beats (50+δ)/(1+δ) = 5.5, δ = 10
    g = sp.diags([np.ones(49), np.ones(49)], [-1, 1]).tocsr()  # a path
    x = np.linspace(0, 1, 50, endpoint=False)
    f = -np.cos(6 * np.pi * x) + 0.001 * np.cos(50 * x)
    seg = persistence_segmentation(None, f, graph=g)  # neither tau nor n_segments: auto
    assert seg.params["auto"] and seg.n_segments == 3  # the three humps of the sine


def test_bad_arguments(clouds):
    cloud, op = clouds["sphere"]
    f = wavy(cloud.points, 0)
    with pytest.raises(ValueError, match="at most one"):
        persistence_segmentation(op, f, tau=0.1, n_segments=3)
    with pytest.raises(ValueError, match="values"):
        persistence_segmentation(op, f[:-1], tau=0.1)
    with pytest.raises(ValueError, match="NaN"):
        persistence_segmentation(op, np.where(np.arange(len(f)) == 3, np.nan, f), tau=0.1)
    with pytest.raises(ValueError, match="tau"):
        persistence_segmentation(op, f, tau="widest")
    with pytest.raises(ValueError, match="explicit"):
        persistence_segmentation(op, f, n_segments=3, rule="peaks")
    with pytest.raises(ValueError, match="kind"):
        neighbor_graph(op, kind="delaunay")


def test_a_given_graph_is_checked_and_a_directed_one_symmetrised():
    from scipy.spatial import cKDTree

    points = datasets.torus(600, seed=0).points
    n = len(points)
    _, nearest = cKDTree(points).query(points, 6)
    directed = sp.csr_matrix((np.ones(n * 5), (np.repeat(np.arange(n), 5),
                                               nearest[:, 1:].ravel())), shape=(n, n))
    f = np.random.default_rng(0).random(n)
    with pytest.warns(pcshape.PcshapeWarning, match="not symmetric"):
        seg = persistence_segmentation(None, f, tau=0.2, graph=directed)
    symmetric = ((directed + directed.T) > 0).astype(float)
    expected = persistence_segmentation(None, f, tau=0.2, graph=symmetric)
    assert seg.n_segments == expected.n_segments
    assert np.array_equal(seg.labels, expected.labels)
    with pytest.raises(ValueError, match="square"):
        persistence_segmentation(None, f[:5], graph=sp.random(5, 6, 0.5, format="csr"))
    with pytest.raises(TypeError, match="adjacency"):
        persistence_segmentation(None, f, graph="knn")
    with pytest.raises(ValueError, match="values"):
        persistence_segmentation(None, f[:-1], graph=symmetric)


def test_neighbor_graph_is_symmetric_with_nu_per_row(clouds):
    _, op = clouds["torus"]
    for kind in ("spcl", "knn"):
        g = neighbor_graph(op, nu=10, kind=kind)
        assert (abs(g - g.T)).nnz == 0 and g.diagonal().sum() == 0
        deg = np.diff(g.indptr)
        assert deg.min() >= 10 or kind == "spcl"
        # symmetrising only adds edges: each row keeps its own nu best
        w = op.weights() if kind == "spcl" else None
        if w is not None:
            row = w.getrow(5)
            best = row.indices[np.argsort(-row.data)[:10]]
            assert set(best) <= set(g.getrow(5).indices)


def test_round_off_maxima_are_not_merges():
    # a 40-point path with two bumps, beside a 6-point fragment on which f is flat up to
    # round-off (as the HKS is on a small component: its constant mode alone survives)
    rng = np.random.default_rng(0)
    x = np.linspace(0, 1, 40)
    bumps = np.exp(-((x - 0.25) / 0.1) ** 2) + 0.8 * np.exp(-((x - 0.75) / 0.1) ** 2)
    flat = 7.0 * (1 + 1e-15 * rng.standard_normal(6))
    f = np.concatenate([bumps, flat])
    edges = [(i, i + 1) for i in range(39)] + [(40 + i, 41 + i) for i in range(5)]
    rows, cols = np.array(edges).T
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(46, 46))
    g = (g + g.T).tocsr()
    seg = persistence_segmentation(None, f, tau=1e-3, graph=g)
    assert len(seg.diagram.births) > 3           # the fragment has several tied "maxima"
    assert seg.n_segments == 3
    fragment = seg.labels[40]
    assert (seg.labels[40:] == fragment).all()
    assert seg.leaves[fragment] == 1             # ... which are one maximum, not a merge
    assert sorted(seg.leaves.tolist()) == [1, 1, 1]
    # so the paper's outlier rule recognises the fragment as a never-merged patch
    keep, clean = pcshape.remove_small_segments(seg, min_fraction=0.2)
    assert not keep[40:].any() and keep[:40].all() and clean.n_segments == 2
    # a real merge still counts: with a τ above the second bump's lifespan it joins the first
    seg2 = persistence_segmentation(None, f, tau=0.9, graph=g)
    assert seg2.n_segments == 2 and seg2.leaves[seg2.labels[0]] == 2


def test_tau_must_be_a_non_negative_number():
    g = sp.csr_matrix(np.ones((3, 3)) - np.eye(3))
    f = np.array([3.0, 2.0, 1.0])
    for bad in (-1.0, np.nan, "x", [1.0]):
        with pytest.raises(ValueError, match="tau must be"):
            persistence_segmentation(None, f, tau=bad, graph=g)
    with pytest.raises(ValueError, match="tau must be"):
        persistence_segmentation(None, f, tau=-0.5, graph=g, rule="peaks")
    assert persistence_segmentation(None, f, tau=np.inf, graph=g).n_segments == 1
    assert persistence_segmentation(None, f, tau=0, graph=g).n_segments == 1


def test_auto_count_ignores_round_off_maxima():
    # a flat signature (the HKS at a t far beyond 1/λ_1) carries only round-off maxima: the
    # automatic count is then one segment per component, not one per round-off maximum
    rng = np.random.default_rng(1)
    n = 60
    g = sp.diags([np.ones(n - 1), np.ones(n - 1)], [-1, 1], format="csr")
    g[29, 30] = g[30, 29] = 0  # two components of 30 points
    g.eliminate_zeros()
    f = 5.0 * (1 + 1e-14 * rng.standard_normal(n))
    seg = persistence_segmentation(None, f, graph=g)
    assert len(seg.diagram.births) > 4 and seg.n_segments == 2
    # real structure is still found beside it
    f2 = f + np.r_[np.sin(np.linspace(0, 3 * np.pi, 30)), np.zeros(30)]
    assert persistence_segmentation(None, f2, graph=g).n_segments == 3


def test_auto_count_and_its_tau_drop_the_same_bars():
    # births six decades apart (found in review): a per-bar round-off cut dropped the bar of
    # peak 2 (life 1e-4 at 1e6) but kept peak 4's (life 5e-5 at 1), and the τ then taken
    # from all bars kept peak 2 and merged peak 4. One cut for all bars keeps them in step.
    f = np.array([2e6, 1e6 - 1e-4, 1e6, 1 - 5e-5, 1.0, 0.0])
    g = sp.diags([np.ones(5), np.ones(5)], [-1, 1], format="csr")
    seg = persistence_segmentation(None, f, graph=g)
    assert seg.n_segments == 1
    f2 = np.array([2e6, 1e6 - 1e-4, 1e6, 5.0, 10.0, 0.0])  # peak 4 lives 5: real
    seg2 = persistence_segmentation(None, f2, graph=g)
    assert sorted(seg2.peak.tolist()) == [0, 4]


def test_keeping_every_maximum_reports_tau_zero():
    """All maxima kept: τ = 0 gives the same partition (and is a number JSON can hold);
    −inf only where a lifespan is exactly 0."""
    from pcshape.segmentation import PersistenceDiagram
    from pcshape.segmentation.persistence import tau_for_segments

    d = PersistenceDiagram(births=np.array([3.0, 2.0, 1.5]), deaths=np.array([-np.inf, 1.0, 1.0]),
                           peaks=np.array([0, 1, 2]))
    assert tau_for_segments(d, 3) == (0.0, 3) and tau_for_segments(d, 5) == (0.0, 3)
    tied = PersistenceDiagram(births=np.array([3.0, 1.0]), deaths=np.array([-np.inf, 1.0]),
                              peaks=np.array([0, 1]))
    assert tau_for_segments(tied, 2) == (-np.inf, 2)


def test_values_that_are_not_numbers_are_named():
    cloud = datasets.sphere(300, seed=0)
    op = pcshape.spcl(cloud)
    for call in (lambda f: persistence_segmentation(op, f, tau=0.1),
                 lambda f: pcshape.local_maxima(op, f)):
        with pytest.raises(ValueError, match="f must be real numbers, one per point"):
            call("abc")
        with pytest.raises(ValueError, match="f must be one value per point"):
            call(np.zeros((300, 3)))
    f = cloud.points[:, 2]
    assert persistence_segmentation(op, f[:, None], tau=0.1).n_segments == \
        persistence_segmentation(op, f, tau=0.1).n_segments  # an (n, 1) column is fine


def test_a_given_graph_keeps_its_stored_zeros_as_edges():
    # a distance graph stores 0.0 between coinciding points: still an edge ("only its pattern
    # is read"); dropping it split a path in two
    from pcshape.segmentation.persistence import persistence_diagram

    rows, cols = [0, 1, 1, 2, 2, 3], [1, 0, 2, 1, 3, 2]
    graph = sp.csr_matrix(([1.0, 1.0, 0.0, 0.0, 1.0, 1.0], (rows, cols)), shape=(4, 4))
    diagram = persistence_diagram(graph, np.array([3.0, 1.0, 0.5, 2.0]))
    assert diagram.deaths.tolist() == [-np.inf, 0.5]
