"""Heat Walks on point clouds (pcshape.segmentation.heatwalk)."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import rand_score

import pcshape
from pcshape import datasets
from pcshape.errors import InputError
from pcshape.segmentation.heatwalk import (farthest_point_sample, heat_walk,
                                           propagate_labels)
from pcshape.spectrum import Eigensystem


@pytest.fixture(scope="module")
def spheres():
    cloud = datasets.fused_spheres(n=2000).normalized()
    op = pcshape.laplacian(cloud.points, method="robust")
    eig = pcshape.eigensystem(op, 60)
    return cloud, op, eig


def _dense_kernel(eig, t):
    return (eig.vectors * np.exp(-eig.values * t)) @ eig.vectors.T


def _parts_and_regions(part, labels):
    """Main region of each part, and each part's share of its points in it."""
    main, share = [], []
    for i in np.unique(part):
        lab, cnt = np.unique(labels[part == i], return_counts=True)
        main.append(lab[np.argmax(cnt)])
        share.append(cnt.max() / cnt.sum())
    return np.array(main), np.array(share)


def test_spheres_get_their_own_regions(spheres):
    cloud, _, eig = spheres
    part = cloud.fields["part"]
    seg = heat_walk(eig, 0.01)
    assert seg.labels.shape == part.shape and seg.labels.min() >= 0
    assert seg.n_segments == len(seg.peak) == len(seg.peak_value)
    # the walk alone leaves the big spheres in several pieces; the plateau merge unites them
    assert seg.params["n_walk_regions"] > 8
    # exactly one accumulator per sphere (plus, possibly, a dissipator)
    assert seg.params["n_accumulators"] == 8
    main, share = _parts_and_regions(part, seg.labels)
    # no region is the main region of two spheres
    assert len(set(main.tolist())) == 8
    # ... and each accumulator is dominated by its own sphere
    for r in range(seg.params["n_accumulators"]):
        assert np.bincount(part[seg.labels == r]).argmax() == np.nonzero(main == r)[0][0]
    purity = [np.bincount(part[seg.labels == r]).max() for r in range(seg.n_segments)]
    assert sum(purity) / len(part) >= 0.9
    assert share.min() >= 0.85


@pytest.mark.xfail(strict=True, reason="the big sphere next to the hot end sphere gives 11-14% "
                   "of its points (the cap facing it) to that sphere's region: the HKS rises "
                   "monotonically across that neck (docs/heatwalk.md)")
def test_each_sphere_mostly_in_its_region(spheres):
    cloud, _, eig = spheres
    _, share = _parts_and_regions(cloud.fields["part"], heat_walk(eig, 0.01).labels)
    assert share.min() >= 0.9


def test_merge_plateaus_rule():
    from pcshape.segmentation.heatwalk import _merge_plateaus
    # regions 0 and 1 on one plateau (10.0, 10.1, flow 9.9); region 2 a lower bump (8.0)
    # whose boundary with 0 carries more heat (8.5) than its exemplar: kept apart, since the
    # flow is far below the higher exemplar
    flow = np.array([[-np.inf, 9.9, 8.5], [9.9, -np.inf, 2.0], [8.5, 2.0, -np.inf]])
    group = _merge_plateaus(flow, np.array([10.0, 10.1, 8.0]), 0.03)
    assert group[0] == group[1] == 1 and group[2] == 2
    assert np.array_equal(_merge_plateaus(flow, np.array([10.0, 10.1, 8.0]), 0.001),
                          [0, 1, 2])


def _reference_merge(flow, potential, delta):
    """The merge sweep written out plainly: every pair i < j by decreasing flow (ties in
    row-major order), a Python union-find, groups compared through their best exemplars."""
    r = len(potential)
    parent = list(range(r))
    best = [float(p) for p in potential]

    def find(a):
        while parent[a] != a:
            a = parent[a]
        return a

    # a pair without a finite flow never merges (left out: NaN would upset the sort)
    pairs = [(i, j) for i in range(r) for j in range(i + 1, r) if np.isfinite(flow[i, j])]
    pairs.sort(key=lambda ij: -flow[ij])          # sort is stable
    for i, j in pairs:
        a, b = find(i), find(j)
        if a == b:
            continue
        if flow[i, j] >= (1.0 - delta) * max(best[a], best[b]):
            keep, drop = (a, b) if best[a] >= best[b] else (b, a)
            parent[drop] = keep
    return np.array([find(a) for a in range(r)])


def test_merge_matches_the_reference_sweep(monkeypatch):
    """The merge sorts only the pairs that can ever join and sweeps them compiled; its groups
    must be the plain sweep's exactly: ties in flow and potential, non-finite flows, an
    asymmetric table, delta >= 1 (the pre-filter's bound changes sign), several row blocks."""
    from pcshape.segmentation import heatwalk
    from pcshape.segmentation.heatwalk import _merge_plateaus

    rng = np.random.default_rng(0)
    for trial in range(300):
        if trial == 150:  # the rest scans the table a few rows at a time
            monkeypatch.setattr(heatwalk, "BLOCK_BYTES", 8 * 32 * 3)
        r = int(rng.integers(1, 33))
        levels = int(rng.integers(2, 6))            # few distinct values: many ties
        pot = rng.integers(1, levels + 1, r).astype(float)
        if trial % 3:
            pot += rng.random(r).round(1)
        flow = rng.integers(0, levels + 1, (r, r)) * rng.choice([1.0, 0.5, 0.9])
        if trial % 2:
            flow = np.maximum(flow, flow.T)
        if trial % 5 == 0:
            flow[rng.random((r, r)) < 0.1] = -np.inf
        if trial % 7 == 0:
            flow[rng.random((r, r)) < 0.05] = rng.choice([np.nan, np.inf])
        delta = float(rng.choice([0.0, 0.05, 0.1, 0.3, 0.5, 1.0, 1.5, 3.0]))
        expected = _reference_merge(flow, pot, delta)
        got = _merge_plateaus(flow, pot, delta)
        assert np.array_equal(got, expected), (trial, r, delta)


def test_merge_of_thousands_of_regions():
    # 3,000 regions (ball_and_cube at tol = 0 gives 3,740): the Python sweep over all 4.5M
    # pairs took 66 s (benchmarks/heatwalk_merge.py times it: no timed unit tests); the
    # regions' groups are checked against the rule on smaller copies above
    from pcshape.segmentation.heatwalk import _merge_plateaus

    rng = np.random.default_rng(1)
    r = 3000
    pot = rng.uniform(1, 2, r)
    flow = np.minimum(rng.uniform(0.5, 2, (r, r)), np.minimum.outer(pot, pot) * 1.02)
    flow = np.minimum(flow, flow.T)
    group = _merge_plateaus(flow, pot, 0.1)
    assert len(group) == r and 1 <= len(np.unique(group)) < r


def test_merge_tables_are_checked_against_the_memory_budget(monkeypatch, spheres):
    from pcshape.errors import MemoryBudgetError
    from pcshape.segmentation.heatwalk import _merge_plateaus

    _, _, eig = spheres
    walk = heat_walk(eig, 0.01, tol=0.0, merge=0, dissipator=False)
    r = walk.params["n_walk_regions"]
    assert 8 * r * r > 100_000
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "100kB")
    with pytest.raises(MemoryBudgetError, match=f"{r}×{r} region flow table"):
        heat_walk(eig, 0.01, tol=0.0, dissipator=False)
    # the candidate pairs: every one of 4950 can merge at delta = 0.5
    with pytest.raises(MemoryBudgetError, match="candidate region pairs"):
        _merge_plateaus(np.ones((100, 100)), np.ones(100), 0.5)


def test_flow_table_is_the_dense_one(monkeypatch):
    """flow[a, b] = max k_t(x, y) over x in a, y in b, x != y, symmetric; made a block of rows
    at a time and symmetrised a block at a time (no second r × r array)."""
    from pcshape.segmentation import heatwalk

    eig = _two_blob_eig()
    t = 0.05
    scaled = eig.vectors * np.exp(-eig.values * t)
    s1 = np.einsum("ij,ij->i", scaled, eig.vectors)
    labels = np.random.default_rng(2).integers(0, 7, len(s1))
    kernel = _dense_kernel(eig, t)
    np.fill_diagonal(kernel, -np.inf)
    expected = np.array([[kernel[np.ix_(labels == a, labels == b)].max() for b in range(7)]
                         for a in range(7)])
    monkeypatch.setattr(heatwalk, "BLOCK_BYTES", 8 * 7 * 2)   # 2 rows of the 7 x 7 table
    flow, _, _ = heatwalk._flows_and_noise(scaled, eig.vectors, s1, labels, 7, 13)
    assert np.allclose(flow, expected, rtol=1e-12, atol=1e-12)
    assert np.array_equal(flow, flow.T)


def test_roots_of_the_votes_match_a_plain_walk():
    """_roots: the smallest member of the cycle each vote path ends in, by pointer jumping;
    checked against following every path by hand, and on a long chain (the Python walk with
    ``z not in path`` on a list took 37 s for 50,000 links)."""
    from pcshape.segmentation.heatwalk import _roots

    def plain(link):
        out = []
        for y in range(len(link)):
            seen = []
            while y not in seen:
                seen.append(y)
                y = int(link[y])
            out.append(min(seen[seen.index(y):]))   # the cycle the path closed
        return out

    rng = np.random.default_rng(3)
    for trial in range(500):
        m = int(rng.integers(1, 30))
        link = rng.integers(0, m, m)
        if trial % 2:
            link = np.where(rng.random(m) < 0.3, np.arange(m), link)   # fixed points
        assert _roots(link).tolist() == plain(link), link
    chain = np.append(np.arange(1, 50_000), 49_998)    # ends in the 2-cycle 49998 <-> 49999
    roots = _roots(chain)   # a path of 50,000 links: the list walk took 37 s
    assert (roots == 49_998).all()


def test_default_t_is_the_eigensystems(spheres):
    # the walk handed default_t the eigenvalues alone, without the eigensystem's zero
    # tolerance: with zero_tol just above λ1 the walk ran at 0.1/λ1 instead of 0.1/λ2
    from pcshape.segmentation.pipeline import default_t

    _, op, eig = spheres
    params = dict(eig.params or {}, zero_tol=float(eig.values[1]) * 1.01)
    tol_eig = Eigensystem(values=eig.values, vectors=eig.vectors, mass=eig.mass, params=params)
    assert default_t(tol_eig) < 0.9 * default_t(eig)
    assert heat_walk(tol_eig, None, merge=0, dissipator=False).params["t"] == default_t(tol_eig)
    assert heat_walk(eig, None, merge=0, dissipator=False).params["t"] == default_t(eig)
    decimated = heat_walk(tol_eig, None, decimate=500, op=op, merge=0, dissipator=False)
    assert decimated.params["t"] == default_t(tol_eig)


@pytest.mark.slow
def test_balls_of_ball_and_cube_separate():
    # a second shape, so the merge is not fitted to the fused spheres: six balls on a cube
    cloud = datasets.ball_and_cube(n=3000, balls=6).normalized()
    part = cloud.fields["part"]
    eig = pcshape.eigensystem(pcshape.laplacian(cloud.points, method="robust"), 100)
    seg = heat_walk(eig, 0.05)
    without = heat_walk(eig, 0.05, merge=0)
    main, share = _parts_and_regions(part, seg.labels)
    assert len(set(main.tolist())) == 7                      # cube and every ball apart
    assert seg.params["n_accumulators"] == 7 < without.params["n_accumulators"]
    assert share[1:].min() >= 0.75


ARMADILLO = __import__("pathlib").Path(__file__).resolve().parents[2] / "shared" / "data" / \
    "models" / "armadillo.obj"


@pytest.mark.slow
def test_plateau_merge_keeps_the_limbs_of_the_armadillo():
    """The tutorial's armadillo at t = 0.1: the walk gives arms, legs, tail and head + body.
    The noise level used to be read at the kernel's hottest other point, ~37 spacings uphill
    at this t (0.385 instead of 0.0024), and the merge then left 1 region + the dissipator."""
    if not ARMADILLO.exists():
        pytest.skip(f"shared data missing: {ARMADILLO}")
    cloud = pcshape.sample_mesh(ARMADILLO, 8000, seed=0).cloud.normalized()
    eig = pcshape.eigensystem(pcshape.spcl(cloud), 100)
    walk = heat_walk(eig, 0.1, merge=0)
    seg = heat_walk(eig, 0.1)
    assert walk.params["n_accumulators"] >= 6
    assert seg.params["noise"] < 0.01
    assert seg.params["n_accumulators"] == walk.params["n_accumulators"]
    assert rand_score(walk.labels, seg.labels) == 1.0


def test_exemplars_and_values(spheres):
    _, _, eig = spheres
    seg = heat_walk(eig, 0.01, dissipator=False)
    hks = np.einsum("ij,ij->i", eig.vectors * np.exp(-eig.values * 0.01), eig.vectors)
    # each region's exemplar lies in that region and carries its s¹ = HKS value
    assert np.array_equal(seg.labels[seg.peak], np.arange(seg.n_segments))
    assert np.allclose(seg.peak_value, hks[seg.peak])
    assert seg.params["converged"] and seg.params["dissipator"] is None


def test_block_size_does_not_change_the_result(spheres):
    _, _, eig = spheres
    a = heat_walk(eig, 0.01, block_size=61)
    b = heat_walk(eig, 0.01, block_size=1000)
    assert rand_score(a.labels, b.labels) >= 0.95


def test_literal_rule_oversegments(spheres):
    # tol=0 is the paper's rule read literally; on a sampled surface it leaves many more
    # regions (docs/heatwalk.md) -- the reason for the default slack
    _, _, eig = spheres
    literal = heat_walk(eig, 0.01, tol=0.0, dissipator=False, merge=0)
    assert literal.n_segments > 2 * heat_walk(eig, 0.01, dissipator=False, merge=0).n_segments
    # the plateau merge alone already collapses most of them
    assert heat_walk(eig, 0.01, tol=0.0, dissipator=False).n_segments < literal.n_segments / 10


def _two_blob_eig():
    """A hand-made eigensystem whose kernel has two accumulators and a flat middle."""
    x = np.linspace(0, 1, 60)
    # a dumbbell-like 1-D "surface": heat collects at both ends, the middle dissipates
    lam = np.array([0.0, 2.0, 40.0])
    phi = np.column_stack([np.ones_like(x), np.cos(np.pi * x) * 1.4, np.cos(2 * np.pi * x)])
    return Eigensystem(lam, phi, np.full(len(x), 1.0 / len(x)))


def test_dissipator_on_a_flat_middle():
    eig = _two_blob_eig()
    seg = heat_walk(eig, 0.05, tol=0.0)
    d = seg.params["dissipator"]
    lab = seg.labels
    # two accumulators at the ends, the flat middle dissipates
    assert seg.params["n_accumulators"] == 2 and d == 2 and seg.n_segments == 3
    assert lab[0] != lab[-1] and d not in (lab[0], lab[-1])
    assert (lab[25:36] == d).all()
    hks = np.einsum("ij,ij->i", eig.vectors * np.exp(-eig.values * 0.05), eig.vectors)
    assert np.isclose(seg.peak_value[d], hks[lab == d].mean())
    assert lab[seg.peak[d]] == d


def test_dissipator_criterion_matches_dense_kld():
    eig = _two_blob_eig()
    t = 0.05
    seg = heat_walk(eig, t, tol=0.0, dissipator=False)
    seg_d = heat_walk(eig, t, tol=0.0, dissipator=True)
    K = np.maximum(_dense_kernel(eig, t), 0)
    n = len(K)
    P = K / K.sum(axis=1, keepdims=True)
    expected = np.zeros(n, dtype=bool)
    for i in range(seg.n_segments):
        m = seg.labels == i
        pi = _dense_kernel(eig, t)[m].sum(axis=0)
        pi = np.maximum(pi / pi.sum(), 1e-6 / n)
        for x in np.nonzero(m)[0]:
            p = P[x]
            nz = p > 0
            kl_u = np.sum(p[nz] * np.log(p[nz] * n))
            kl_i = np.sum(p[nz] * np.log(p[nz] / pi[nz]))
            expected[x] = kl_u < kl_i
    expected[seg.peak] = False
    got = seg_d.labels == seg_d.params["dissipator"] if seg_d.params["dissipator"] is not None \
        else np.zeros(n, dtype=bool)
    assert np.array_equal(got, expected)


def _capped_kernel_eig():
    """A hand-made 4-point eigensystem whose kernel is exactly ``K`` below at t = 1.

    Points: c (0, HKS 3.0) and h (1, HKS 4.0) are two samples of one hill, h its top;
    b (2, HKS 3.0) tops a second hill; x (3, HKS 0.9) lies on h's hill (k_t(x, h) = 1.0 is
    its largest kernel value). The heat h receives from c, k_t(h, c) = 3.3, exceeds
    what c holds, s(c) = 3.0: exactly the case the paper's ``min(k_t(x, y), s^m(y))``
    is for.
    """
    K = np.array([[3.0, 3.3, 0.0, 0.5],
                  [3.3, 4.0, 0.0, 1.0],
                  [0.0, 0.0, 3.0, 0.85],
                  [0.5, 1.0, 0.85, 0.9]])
    w, q = np.linalg.eigh(K)
    assert w.min() > 0
    # e^{-λ t} = w / w_max at t = 1: the kernel is K / w_max, and the walk is scale-free
    return Eigensystem(np.log(w.max() / w), q, np.ones(4)), K / w.max()


def test_vote_caps_the_kernel_at_the_candidates_potential():
    """Step 4, ``e^{m+1}(x) = argmax_{y∈E^m} min(k_t(x, y), s^m(y))``, traced by hand.

    With tol = 0.2 a point's own entry counts 0.8·s(x). Round 1 (E = all, s = HKS):
    c: own 2.4 < min(3.3, s(h) = 4.0) = 3.3 -> h.  h: own 3.2 > min(3.3, s(c) = 3.0) = 3.0
    (and min(1.0, 0.9) from x) -> h stays.  b: own 2.4 > 0.85 -> stays.  x: own 0.72 <
    min(1.0, 4.0) = 1.0 from h -> h.  E = {h, b}.  Round 2: x picks h (1.0 > 0.85), c picks
    h: E unchanged, converged. Regions {c, h, x} with exemplar h (its hill's top) and {b}.
    Without the min, h would follow k_t(h, c) = 3.3 > 3.2 to c, the cycle c <-> h would
    make c (the smaller index) the exemplar, and x would then join b (0.85 > k_t(x, c) = 0.5).
    """
    eig, kernel = _capped_kernel_eig()
    assert np.allclose(_dense_kernel(eig, 1.0), kernel)
    seg = heat_walk(eig, 1.0, tol=0.2, merge=0, dissipator=False)
    assert seg.params["converged"] and seg.params["iterations"] == 2
    assert np.array_equal(seg.peak, [1, 2])
    assert np.array_equal(seg.labels, [0, 0, 1, 0])
    assert np.allclose(seg.peak_value, np.diag(kernel)[[1, 2]])   # s¹ of h and b


def test_decimate_carries_labels_to_every_point(spheres):
    cloud, op, eig = spheres
    part = cloud.fields["part"]
    # more points than max_points: refused without decimate, runs with it
    with pytest.raises(InputError, match="decimate="):
        heat_walk(eig, 0.01, max_points=1000)
    seg = heat_walk(eig, 0.01, decimate=600, op=op, max_points=1000)
    assert seg.labels.shape == (len(part),) and (seg.labels >= 0).all()
    assert seg.params["decimate"] == 600
    full = heat_walk(eig, 0.01)
    # the decimated walk sees the same kernel (restricted), so the parts come out alike
    assert rand_score(part, seg.labels) >= 0.8
    assert rand_score(full.labels, seg.labels) >= 0.8


def test_decimate_solves_on_the_samples(spheres):
    cloud, op, _ = spheres
    part = cloud.fields["part"]
    seg = heat_walk(None, 0.01, decimate=800, op=op, k=60)
    assert seg.labels.shape == (len(part),) and seg.params["decimate"] == 800
    assert seg.params["k"] == 60
    assert rand_score(part, seg.labels) >= 0.9
    # the same through pcshape.segment, which then solves no full eigensystem
    seg2 = pcshape.segment(cloud, method="heatwalk", op=op, t=0.01, k=60, decimate=800)
    assert np.array_equal(seg2.labels, seg.labels)
    with pytest.raises(ValueError, match="op="):
        heat_walk(None, 0.01)


def test_decimate_builds_the_sample_operator_with_the_ops_settings(spheres, monkeypatch):
    """The samples' operator is of the same kind *and settings* as ``op`` (it was the
    method's defaults: a local bandwidth or another kernel width was dropped), less a
    given ε, which is the full cloud's spacing."""
    import pcshape.operator as operator_module

    cloud, _, _ = spheres
    op = pcshape.spcl(cloud, bandwidth="local", kernel_width=1.2, epsilon=0.05)
    seen = []
    real = operator_module.laplacian

    def spy(points, method="spcl", **kwargs):
        seen.append((method, kwargs))
        return real(points, method=method, **kwargs)

    monkeypatch.setattr(operator_module, "laplacian", spy)
    heat_walk(None, 0.01, decimate=500, op=op, k=30)
    assert seen == [("spcl", {"kernel_width": 1.2, "bandwidth": "local"})]
    # "auto" passes on what it chose on the whole cloud (the samples would choose anew)
    seen.clear()
    auto = pcshape.spcl(cloud, bandwidth="auto")
    heat_walk(None, 0.01, decimate=500, op=auto, k=30)
    assert seen == [("spcl", {"bandwidth": auto.params["bandwidth_used"]})]


def test_farthest_point_sample_is_spread_and_deterministic():
    rng = np.random.default_rng(1)
    pts = rng.random((500, 3))
    a = farthest_point_sample(pts, 50)
    assert np.array_equal(a, farthest_point_sample(pts, 50))
    assert len(np.unique(a)) == 50
    from scipy.spatial import cKDTree
    cover = cKDTree(pts[a]).query(pts)[0].max()
    rand_cover = cKDTree(pts[rng.choice(500, 50, replace=False)]).query(pts)[0].max()
    assert cover < rand_cover


def test_propagate_labels_follows_graph(spheres):
    cloud, op, _ = spheres
    samples = farthest_point_sample(op.points, 700)
    lab = propagate_labels(op, samples, cloud.fields["part"][samples])
    assert np.array_equal(lab[samples], cloud.fields["part"][samples])
    assert (lab == cloud.fields["part"]).mean() > 0.95


def test_refuses_huge_clouds_up_front():
    eig = Eigensystem(np.zeros(2), np.zeros((10, 2)), np.ones(10))
    with pytest.raises(InputError, match="decimate="):
        heat_walk(eig, 0.1, max_points=5)


def test_size_refusal_suggests_a_decimate_that_fits():
    # the hint was always decimate=10000: under max_points=1000 following it was refused again
    eig = Eigensystem(np.zeros(2), np.zeros((2000, 2)), np.ones(2000))
    with pytest.raises(InputError, match=r"e\.g\. decimate=1000 \(or raise max_points\)"):
        heat_walk(eig, 0.1, max_points=1000)
    eig = Eigensystem(np.zeros(2), np.zeros((60_000, 2)), np.ones(60_000))
    with pytest.raises(InputError, match=r"e\.g\. decimate=10000 \(or raise max_points\)"):
        heat_walk(eig, 0.1)


def test_segment_refuses_a_long_walk_before_the_eigensystem(monkeypatch):
    import pcshape.spectrum

    cloud = datasets.sphere(1200, seed=0)
    monkeypatch.setattr(pcshape.spectrum, "eigensystem", lambda *a, **k: pytest.fail("solved"))
    with pytest.raises(InputError, match="1200 points .* decimate="):
        pcshape.segment(cloud, method="heatwalk", max_points=1000)
    for bad in ({"plateau": 1.0}, {"merge": -1.0}, {"tol": 2.0}, {"max_iter": 2.5},
                {"tol": None}, {"plateau": "0.1"}):  # refused before it too
        with pytest.raises(ValueError, match=next(iter(bad))):
            pcshape.segment(cloud, method="heatwalk", **bad)


@pytest.mark.parametrize("kwargs, match", [
    ({"t": -1.0}, "t must be"), ({"t": 0.1, "tol": 1.5}, "tol"),
    ({"t": 0.1, "max_iter": 0}, "max_iter"), ({"t": 0.1, "decimate": 10}, "op="),
    ({"t": 0.1, "block_size": 0}, "block_size"), ({"t": 0.1, "merge": -1.0}, "merge"),
    ({"t": 0.1, "plateau": 1.0}, "plateau"), ({"t": 0.1, "plateau": float("nan")}, "plateau"),
])
def test_bad_arguments(kwargs, match):
    eig = _two_blob_eig()
    with pytest.raises(ValueError, match=match):
        heat_walk(eig, **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"t": "0.1"}, "t must be a positive number, got '0.1'"),
    ({"t": float("inf")}, "t must be finite"), ({"t": True}, "t must be a positive number"),
    ({"t": 0.1, "block_size": "8"}, "block_size must be an integer"),
    ({"t": 0.1, "block_size": 2.5}, "block_size must be an integer"),
    ({"t": 0.1, "max_points": "10"}, "max_points must be an integer"),
    ({"t": 0.1, "max_points": None}, "max_points must be an integer"),
    ({"t": 0.1, "k": "100"}, "k must be an integer"), ({"t": 0.1, "k": 0}, "k must be >= 1"),
    ({"t": 0.1, "max_iter": "5"}, "max_iter must be an integer"),
    ({"t": 0.1, "tol": "0.1"}, "tol must be a number"),
])
def test_bad_arguments_are_named(kwargs, match):
    # t="0.1" died with "ufunc 'isfinite' not supported for the input types"
    with pytest.raises(ValueError, match=match):
        heat_walk(_two_blob_eig(), **kwargs)


def test_numpy_scalars_are_numbers():
    eig = _two_blob_eig()
    plain = heat_walk(eig, 0.05, tol=0.0, max_iter=50, block_size=16, max_points=100, k=3)
    numpy = heat_walk(eig, np.float64(0.05), tol=np.float32(0.0), max_iter=np.int64(50),
                      block_size=np.int32(16), max_points=np.int64(100), k=np.int16(3),
                      merge=np.float64(2.0), plateau=np.float64(0.12))
    assert np.array_equal(plain.labels, numpy.labels) and numpy.params["t"] == 0.05


@pytest.mark.parametrize("kwargs, match", [
    ({"decimate": 2.7}, "decimate must be an integer"), ({"decimate": 3}, "decimate must be >= 4"),
    ({"decimate": True}, "decimate must be an integer"),
    ({"dissipator": "no"}, "dissipator must be True or False"),
])
def test_arguments_are_not_coerced(spheres, kwargs, match):
    # 2.7 samples ran as 2 and the string "no" ran the dissipator
    _, op, eig = spheres
    with pytest.raises(ValueError, match=match):
        heat_walk(eig, 0.01, op=op, **kwargs)


def test_operator_of_another_cloud_is_refused(spheres):
    _, op, _ = spheres
    eig = _two_blob_eig()
    with pytest.raises(ValueError, match="same cloud"):
        heat_walk(eig, 0.1, op=op)
    # as many points (2000), another cloud: its mass differs
    other = pcshape.laplacian(datasets.sphere(2000, seed=3).points, method="robust")
    with pytest.raises(ValueError, match="another operator"):
        heat_walk(spheres[2], 0.01, op=other, decimate=500)


def test_farthest_point_sample_never_takes_a_copy_twice():
    pts = datasets.load("sphere", n=300, seed=0).points
    doubled = np.vstack([pts, pts])
    s = farthest_point_sample(doubled, 400)
    assert len(s) == 300 and len(np.unique(s)) == 300
    assert len(np.unique(doubled[s], axis=0)) == 300
    assert len(farthest_point_sample(doubled, 120)) == 120


def test_heat_walk_refuses_a_non_finite_eigensystem():
    op = pcshape.laplacian(datasets.load("sphere", n=400, seed=0))
    eig = pcshape.eigensystem(op, 20)
    vectors = eig.vectors.copy()
    vectors[7, 3] = np.nan
    bad = Eigensystem(values=eig.values, vectors=vectors, mass=eig.mass, params=eig.params)
    with pytest.raises(ValueError, match="NaN or inf"):
        heat_walk(bad, None)


def test_progress_is_reported_per_block_of_rows(spheres):
    # the command line showed only the elapsed time while the walk ran (issue 7: a progress
    # display for the heat walk)
    _, op, eig = spheres
    n = eig.vectors.shape[0]
    calls = []
    seg = heat_walk(eig, 0.01, block_size=97, progress=lambda done, total: calls.append((done, total)))
    plain = heat_walk(eig, 0.01, block_size=97)
    assert np.array_equal(seg.labels, plain.labels)
    assert all(total == n and 0 < done <= n for done, total in calls)
    passes = sum(done == n for done, _ in calls)
    # every vote round, the flow pass and the dissipator each end at n
    assert passes >= seg.params["iterations"] + 1
    assert len(calls) >= passes * (n // 97)
    with pytest.raises(TypeError, match="progress must be a callable"):
        heat_walk(eig, 0.01, progress="yes")


def test_op_must_be_an_operator():
    cloud = datasets.sphere(300, seed=0)
    eig = pcshape.eigensystem(pcshape.spcl(cloud), k=20)
    with pytest.raises(TypeError, match="op"):
        pcshape.heat_walk(eig, None, op=eig)


def test_propagated_labels_keep_a_samples_minus_one():
    # a sample labelled -1 (a segment --remove-outliers dropped) was taken for "not reached":
    # its points took the label of the straight-line nearest sample, across the gap
    from types import SimpleNamespace

    from scipy.spatial import cKDTree

    t = np.linspace(0, 1, 200)
    arms = np.vstack([np.c_[t, 0 * t, 0 * t], np.c_[t, 0 * t + 0.05, 0 * t]])
    _, nbr = cKDTree(arms).query(arms, k=4)
    graph = SimpleNamespace(points=arms, neighbors=nbr[:, 1:])   # each arm its own chain
    labels = propagate_labels(graph, np.array([0, 199, 300]), np.array([0, -1, 1]))
    assert set(labels[:200]) == {0, -1} and (labels[:200] == -1).sum() == 100
    assert (labels[200:] == 1).all()


def _permuted(cloud, k, seed=5):
    """The cloud's SPCL and k eigenpairs, and the same for a row permutation of it: the
    operator built anew on the permuted points, the eigenvectors' rows permuted (the walk's
    own part, without the solver's round-off)."""
    pts = np.asarray(cloud.points, dtype=np.float64)
    op = pcshape.spcl(pts)
    eig = pcshape.eigensystem(op, k)
    perm = np.random.default_rng(seed).permutation(len(pts))
    p_op = pcshape.spcl(pts[perm])
    p_eig = Eigensystem(eig.values, np.ascontiguousarray(eig.vectors[perm]), p_op.mass,
                        dict(eig.params or {}))
    return op, eig, p_op, p_eig, perm


@pytest.mark.parametrize("name, n, k", [("mechanical_part", 1500, 20),
                                        ("ball_and_cube", 2000, 30)])
def test_row_order_does_not_change_the_walk(name, n, k):
    """A row permutation P of the cloud gives P·labels, label for label, and the same peaks.
    Cycles of mutual votes collapsed to their smallest input index, so the walk regions
    depended on the order of the rows: mechanical_part 1500 / 20 eigenpairs, Rand index
    0.9987 against the permuted run; ball_and_cube 2000 / 30, 158 walk regions against 146,
    Rand index 0.9768."""
    op, eig, p_op, p_eig, perm = _permuted(datasets.load(name, n=n), k)
    a = heat_walk(eig, None, op=op)
    b = heat_walk(p_eig, None, op=p_op)
    assert a.params["n_walk_regions"] == b.params["n_walk_regions"]
    assert np.array_equal(b.labels, a.labels[perm])
    assert np.array_equal(perm[b.peak], a.peak)
    assert np.array_equal(b.peak_value, a.peak_value)
    # the decimated walk too (farthest-point samples of the permuted cloud, same eigenvectors)
    a = heat_walk(eig, None, op=op, decimate=400)
    b = heat_walk(p_eig, None, op=p_op, decimate=400)
    assert np.array_equal(b.labels, a.labels[perm])


def test_accumulators_are_numbered_by_decreasing_peak():
    """Labels follow the heat, not the input order: accumulators by decreasing exemplar HKS,
    then the dissipator."""
    op, eig, *_ = _permuted(datasets.load("mechanical_part", n=1500), 20)
    seg = heat_walk(eig, None, op=op)
    acc = seg.params["n_accumulators"]
    assert acc > 3
    assert (np.diff(seg.peak_value[:acc]) <= 0).all()
    assert np.array_equal(seg.labels[seg.peak[:acc]], np.arange(acc))


def test_farthest_point_sample_ignores_the_row_order():
    """On a grid many distances tie; they went to the lower index, so the 50 samples of a
    30 × 30 grid and of a row permutation of it shared 22 positions. Now the same positions,
    in the same order."""
    g = datasets.square_grid(30).points
    perm = np.random.default_rng(1).permutation(len(g))
    a = farthest_point_sample(g, 50)
    b = perm[farthest_point_sample(g[perm], 50)]
    assert np.array_equal(g[a], g[b])


@pytest.fixture(scope="module")
def doubled_ball_and_cube():
    p = datasets.ball_and_cube(1000).points
    single = pcshape.laplacian(p)
    double = pcshape.laplacian(np.vstack([p, p]))
    return (single, pcshape.eigensystem(single, 30)), (double, pcshape.eigensystem(double, 30))


def test_coinciding_points_are_one_point(doubled_ball_and_cube):
    """A doubled cloud walks as the single one: copies share a label, the noise level and the
    decay are the distinct points' (they were 4e-16 and 0: each point's nearest was its copy,
    and the vote's ``tol`` discounted a point's own column but not its copy's)."""
    (op1, e1), (op2, e2) = doubled_ball_and_cube
    n = len(op1.points)
    a = heat_walk(e1, None, op=op1)
    b = heat_walk(e2, None, op=op2)
    assert np.array_equal(b.labels[:n], b.labels[n:])
    assert np.array_equal(a.labels, b.labels[:n]) and np.array_equal(a.peak, b.peak)
    assert b.params["noise"] == pytest.approx(a.params["noise"], rel=1e-6)
    assert b.params["decay"] == pytest.approx(a.params["decay"], rel=1e-6)
    assert b.params["duplicates"] == n and "duplicates" not in a.params
    # decimated, and with the eigensystem solved inside the walk: the same
    for kw in ({"decimate": 300}, {"k": 30}):
        a = heat_walk(e1 if "decimate" in kw else None, None, op=op1, **kw)
        b = heat_walk(e2 if "decimate" in kw else None, None, op=op2, **kw)
        assert np.array_equal(b.labels[:n], b.labels[n:])
        assert np.array_equal(a.labels, b.labels[:n])


def test_modes_where_copies_cancel_drop_out():
    """The doubled cloud's operator has modes with opposite values on the two copies
    (eigenvalues ~15.5 on sphere(200) twice, absent from the single cloud's spectrum); the
    walk uses each mode's mean over the copies, so they carry no heat. With the same 60
    modes constant on the copies the walk is the single cloud's, exactly."""
    p = datasets.sphere(200).points
    op1 = pcshape.laplacian(p)
    a = heat_walk(pcshape.eigensystem(op1, 60), None, op=op1)
    op2 = pcshape.laplacian(np.vstack([p, p]))
    eig = pcshape.eigensystem(op2, 90)
    # each mode's share of its mass norm in its (mass-weighted) mean over the two copies
    m = op2.mass[:, None]
    means = (m[:200] * eig.vectors[:200] + m[200:] * eig.vectors[200:]) / (m[:200] + m[200:])
    symmetric = (means ** 2 * (m[:200] + m[200:])).sum(axis=0)
    # every mode is one or the other, and the opposite ones are there
    assert np.allclose(np.minimum(symmetric, 1 - symmetric), 0, atol=1e-8)
    assert (symmetric < 0.5).sum() >= 6
    keep = np.nonzero(symmetric > 0.5)[0][:60]
    b = heat_walk(Eigensystem(eig.values[keep], eig.vectors[:, keep], eig.mass, eig.params),
                  a.params["t"], op=op2)
    assert np.array_equal(b.labels[:200], b.labels[200:])
    assert np.array_equal(a.labels, b.labels[:200])
    assert b.params["noise"] == pytest.approx(a.params["noise"], rel=1e-6)


@pytest.mark.parametrize("t_lambda", [5, 20])
def test_one_accumulator_gives_no_dissipator(t_lambda):
    """One region covering the cloud has the cloud's own mean heat, which the KLD test cannot
    tell from uniform: the sign was the Fiedler tilt's (1011 of 2000 points at t·λ₁ = 5) or
    round-off's (1999 at t·λ₁ = 20). Now one segment, and heat_walk says why."""
    from pcshape.errors import PcshapeWarning

    op = pcshape.laplacian(datasets.fused_spheres(800))
    eig = pcshape.eigensystem(op, 30)
    with pytest.warns(PcshapeWarning, match="one accumulator region formed.*t·λ₁ = "
                      f"{t_lambda}.*no dissipator"):
        seg = heat_walk(eig, t_lambda / eig.values[1], op=op)
    assert seg.n_segments == 1 and seg.params["dissipator"] is None
    assert (seg.labels == 0).all() and seg.params["n_accumulators"] == 1


def test_a_region_as_uniform_as_the_cloud_gives_no_dissipator(spheres):
    """The level the test needs: a region whose mean distribution is no further from the
    cloud's mean than uniform heat is (all points but one) is skipped, at any t, and at
    t·λ₁ = 20 so is the one point's (its heat has spread everywhere); half the spheres, at
    the walk's t, are tested as before."""
    from pcshape.segmentation.heatwalk import _dissipators

    cloud, _, eig = spheres
    n = eig.vectors.shape[0]
    almost_all = np.ones(n, dtype=np.int64)
    almost_all[0] = 0
    half = (cloud.fields["part"] >= 4).astype(np.int64)
    for labels, t, skips in ((almost_all, 20 / eig.values[1], [True, True]),
                             (almost_all, 0.01, [False, True]),
                             (half, 0.01, [False, False])):
        scaled = eig.vectors * np.exp(-eig.values * t)
        is_diss, skipped, level = _dissipators(scaled, eig.vectors, labels, 2, None)
        assert level > 0 and skipped.tolist() == skips
        assert not is_diss[labels == 1].any() or not skips[1]
