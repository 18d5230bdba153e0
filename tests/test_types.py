"""Clustering the clusters (segment types) and the outlier removal."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import pcshape
from pcshape import datasets
from pcshape.segmentation import Segmentation
from pcshape.segmentation.outliers import remove_small_segments
from pcshape.segmentation.types import clustering_balance, group_segments


def fake_segmentation(values, sizes, leaves=None) -> Segmentation:
    labels = np.repeat(np.arange(len(sizes)), sizes)
    peak = np.cumsum(sizes) - np.asarray(sizes)
    return Segmentation(labels=labels, n_segments=len(sizes), peak=peak,
                        peak_value=np.asarray(values, dtype=float), method="test",
                        leaves=None if leaves is None else np.asarray(leaves))


def test_two_obvious_groups():
    seg = fake_segmentation([1.0, 1.1, 1.05, 5.0, 5.2, 4.9], [10] * 6)
    ty = group_segments(seg, n_types="auto")
    assert ty.n_types == 2
    assert ty.segment_types.tolist() == [1, 1, 1, 0, 0, 0]  # type 0: highest values
    assert np.array_equal(ty.point_types, ty.segment_types[seg.labels])
    assert len(ty.balance) == 6 and np.argmin(ty.balance) == 1
    # ε(1) = ε(m) = Λ(1)/2 with α = 1/2
    v = seg.peak_value
    assert ty.balance[0] == pytest.approx(ty.balance[-1])
    assert ty.balance[0] == pytest.approx(0.5 * ((v - v.mean()) ** 2).sum())


def test_three_groups_and_fixed_count():
    v = [0.0, 0.1, 0.05, 4.0, 4.1, 4.05, 10.0, 10.1, 10.05]
    seg = fake_segmentation(v, [5] * 9)
    assert group_segments(seg).n_types == 3
    ty = group_segments(seg, n_types=2)  # the widest gap (4.1 -> 10.0) is cut first
    assert ty.segment_types.tolist() == [1] * 6 + [0] * 3
    assert group_segments(seg, n_types=9).n_types == 9
    # the unweighted inter-type term penalises many types: a small third group far from the
    # mean is not worth its own type (0, 0.1 | 3.0, 3.1, 3.05 | 9, 9.2 -> two types)
    seg = fake_segmentation([0.0, 0.1, 3.0, 3.1, 3.05, 9.0, 9.2], [5] * 7)
    assert group_segments(seg).n_types == 2


def test_balance_minimum_is_the_clustering_gain_maximum():
    # Jung et al.: Λ + Σ n_k (c_k − c̄)² is the total scatter, so at α = 1/2 minimising
    # ε = (Λ + Γ)/2 maximises the gain Σ (n_k − 1)(c_k − c̄)² = total − Λ − Γ
    from pcshape.segmentation.types import _single_linkage_1d

    v = np.random.default_rng(4).gamma(2.0, size=11)
    total = ((v - v.mean()) ** 2).sum()
    gain = []
    for k in range(1, 12):
        t = _single_linkage_1d(v, k)
        n = np.bincount(t, minlength=k)
        c = np.bincount(t, weights=v, minlength=k) / n
        gain.append(((n - 1) * (c - v.mean()) ** 2).sum())
    assert np.allclose(2 * clustering_balance(v) + np.array(gain), total)


def test_values_override_and_unassigned_points():
    seg = fake_segmentation([1.0, 2.0, 3.0], [4, 4, 4])
    labels = seg.labels.copy()
    labels[0] = -1
    from dataclasses import replace

    seg = replace(seg, labels=labels)
    ty = group_segments(seg, values=[0.0, 0.01, 10.0], n_types="auto")
    assert ty.n_types == 2 and ty.segment_types.tolist() == [1, 1, 0]
    assert ty.point_types[0] == -1
    assert np.array_equal(ty.values, [0.0, 0.01, 10.0])


def test_single_segment_and_errors():
    seg = fake_segmentation([1.0], [7])
    assert group_segments(seg).n_types == 1
    seg = fake_segmentation([1.0, 2.0], [3, 3])
    with pytest.raises(ValueError, match="values"):
        group_segments(seg, values=[1.0])
    with pytest.raises(ValueError, match="n_types"):
        group_segments(seg, n_types=3)
    with pytest.raises(ValueError, match="auto"):
        group_segments(seg, n_types="balance")


def test_balance_is_scale_and_shift_invariant_in_its_minimum():
    rng = np.random.default_rng(0)
    v = np.r_[rng.normal(0, 0.1, 5), rng.normal(3, 0.1, 4), rng.normal(7, 0.1, 3)]
    b = clustering_balance(v)
    assert np.argmin(b) == np.argmin(clustering_balance(5 * v + 2)) == 2


def test_remove_small_segments():
    # 1000 points: segment 2 (5 points, never merged) goes; segment 3 (5 points, merged) stays
    seg = fake_segmentation([4.0, 3.0, 2.0, 1.0], [600, 390, 5, 5], leaves=[3, 1, 1, 2])
    keep, clean = remove_small_segments(seg, min_fraction=0.01)
    assert keep.sum() == 995 and not keep[990:995].any()
    assert clean.n_segments == 3
    assert clean.peak_value.tolist() == [4.0, 3.0, 1.0] and clean.leaves.tolist() == [3, 1, 2]
    assert (clean.labels[keep] >= 0).all() and (clean.labels[~keep] == -1).all()
    assert clean.sizes.tolist() == [600, 390, 5]
    assert clean.params["outliers_removed"] == 5
    # without a merge record every small segment is removed
    seg = fake_segmentation([4.0, 3.0, 2.0, 1.0], [600, 390, 5, 5])
    assert remove_small_segments(seg)[1].n_segments == 2
    with pytest.raises(ValueError):
        remove_small_segments(seg, min_fraction=1.5)


def spectrum(cloud, k=60):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        op = pcshape.laplacian(cloud)
        return op, pcshape.eigensystem(op, k)


@pytest.mark.slow
@pytest.mark.parametrize("n_segments", [None, 8])
def test_fused_spheres_two_types(n_segments):
    # the paper's figure: eight segments re-clustered into two types; also the automatic count.
    # At the default t the two types are the chain's two end spheres vs the inner ones (see
    # docs/segmentation.md): the peak HKS there reflects position more than radius
    cloud = datasets.fused_spheres(3000)
    op, eig = spectrum(cloud)
    seg = pcshape.segment(cloud, n_segments=n_segments, op=op, eig=eig)
    ty = group_segments(seg, n_types="auto")
    assert ty.n_types == 2
    if n_segments:
        assert seg.n_segments == n_segments


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="measured: pcshape.segment's automatic count on these "
                   "3000 points (k=60) gives 4 segments with peaks on spheres 7, 0, 4, 2 (at "
                   "8000 points with the defaults: 4 segments on spheres 0, 2, 4, 7), not one "
                   "per sphere, and the automatic types split the chain's two end spheres from "
                   "the inner ones, not the big radius from the small (docs/segmentation.md)")
def test_fused_spheres_auto_types_follow_the_two_radii():
    # the paper's claim for its figure: one segment per sphere, re-clustered by radius
    cloud = datasets.fused_spheres(3000)
    part, kind = cloud.fields["part"], cloud.fields["kind"]
    op, eig = spectrum(cloud)
    seg = pcshape.segment(cloud, op=op, eig=eig)
    ty = group_segments(seg, n_types="auto")
    assert sorted(part[seg.peak].tolist()) == list(range(8))   # one segment per sphere
    assert ty.n_types == 2
    # two segments share a type exactly when their spheres share a radius
    same_type = ty.segment_types[:, None] == ty.segment_types[None, :]
    peak_kind = kind[seg.peak]
    assert np.array_equal(same_type, peak_kind[:, None] == peak_kind[None, :])


@pytest.mark.slow
def test_ball_and_cube_the_ball_stands_apart():
    # what holds at 8000 points with pcshape.segment's defaults: the ball's peak HKS is the
    # lowest, and the widest gap of the peak values (the single-linkage cut into two types)
    # separates the ball from the eight corners. n_types="auto" (Jung's balance) does NOT
    # reliably give 2 here: the corners' peak values spread 2-5 % and the balance splits them
    # for every α (docs/segmentation.md, "Clustering the clusters"), so no test asserts it
    cloud = datasets.ball_and_cube(8000, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg = pcshape.segment(cloud)
    ball = cloud.fields["part"][seg.peak] == 1
    assert ball.sum() == 1 and seg.n_segments == 9
    assert seg.peak_value[ball][0] == seg.peak_value.min()
    ty = group_segments(seg, n_types=2)
    assert ty.segment_types[ball].tolist() == [1] and (ty.segment_types[~ball] == 0).all()


def test_clustering_balance_matches_its_definition():
    """The one-pass balance equals ε(K) computed from the K-type grouping itself, for every K,
    on random values with ties (the definition in the module notes)."""
    from pcshape.segmentation.types import _single_linkage_1d

    rng = np.random.default_rng(0)
    for trial in range(60):
        v = rng.normal(size=int(rng.integers(1, 40))) * 10.0 ** rng.uniform(-3, 3)
        if trial % 3 == 0:
            v = np.concatenate([v, v[: len(v) // 2]])  # ties
        for alpha in (0.5, 0.3):
            got = clustering_balance(v, alpha)
            want = []
            for k in range(1, len(v) + 1):
                t = _single_linkage_1d(v, k)
                assert t.max() == k - 1 and (np.diff(t[np.argsort(-v, kind="stable")]) >= 0).all()
                cent = np.bincount(t, weights=v) / np.bincount(t)
                want.append(alpha * ((v - cent[t]) ** 2).sum()
                            + (1 - alpha) * ((cent - v.mean()) ** 2).sum())
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * max(1.0, np.ptp(v)) ** 2)


# ----------------------------------------------------------------- argument checks
@pytest.mark.parametrize("alpha", ["0.5", None, [0.5], 0.5j, {}, True, float("nan"), 1.5, -0.1])
def test_group_segments_names_a_bad_alpha(alpha):
    seg = fake_segmentation([1.0, 1.1, 5.0], [4, 4, 4])
    # alpha='0.5' died in "'<=' not supported between instances of 'float' and 'str'"
    with pytest.raises(ValueError, match="alpha must be a number between 0 and 1"):
        group_segments(seg, alpha=alpha)


@pytest.mark.parametrize("values", ["abc", np.array([1, 2, 3j]), [None, 1.0, 2.0]])
def test_group_segments_names_bad_values(values):
    seg = fake_segmentation([1.0, 1.1, 5.0], [4, 4, 4])
    with pytest.raises(ValueError, match="values must be one real number per segment"):
        group_segments(seg, values=values)


def test_group_segments_takes_numpy_scalars():
    seg = fake_segmentation([1.0, 1.1, 5.0, 5.1], [4, 4, 4, 4])
    a = group_segments(seg, n_types=np.int64(2), alpha=np.float32(0.5))
    b = group_segments(seg, n_types=2, alpha=0.5)
    assert a.segment_types.tolist() == b.segment_types.tolist()
    np.testing.assert_array_equal(a.balance, b.balance)


@pytest.mark.parametrize("bad", ["0.01", None, [0.01], 0.01j, {}, True, float("nan"), 1.0, -0.1])
def test_remove_small_segments_names_a_bad_min_fraction(bad):
    seg = fake_segmentation([1.0, 2.0], [99, 1], leaves=[1, 1])
    with pytest.raises(ValueError, match=r"min_fraction must be a share of the points in \[0, 1\)"):
        remove_small_segments(seg, min_fraction=bad)
    keep, _ = remove_small_segments(seg, min_fraction=np.float64(0.05))
    assert keep.sum() == 99


def test_remove_small_segments_warns_when_nothing_is_left():
    from pcshape.errors import PcshapeWarning

    seg = fake_segmentation([1.0, 2.0, 3.0], [30, 30, 40], leaves=[1, 1, 1])
    # all points unassigned, silently, looked like a result
    with pytest.warns(PcshapeWarning, match="min_fraction=0.5 drops every segment"):
        keep, clean = remove_small_segments(seg, min_fraction=0.5)
    assert not keep.any() and clean.n_segments == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert remove_small_segments(seg, min_fraction=0.35)[1].n_segments == 1


def test_a_label_past_n_segments_is_refused_clearly():
    # a hand-edited Segmentation with label 99 of 3 segments died in group_segments'
    # "index 99 is out of bounds" and remove_small_segments' broadcast ValueError
    from dataclasses import replace

    from pcshape.segmentation import Segmentation

    seg = Segmentation(labels=np.array([0, 0, 1, 1, 2, 2, -1]), n_segments=3,
                       peak=np.array([0, 2, 4]), peak_value=np.array([3.0, 2.0, 1.0]))
    assert group_segments(seg, n_types=2).n_types == 2
    for labels, bad in ((np.where(seg.labels == 0, 99, seg.labels), 99),
                        (np.where(seg.labels == 0, -3, seg.labels), -3)):
        broken = replace(seg, labels=labels)
        for call in (lambda: group_segments(broken), lambda: remove_small_segments(broken)):
            with pytest.raises(ValueError, match=f"seg has label {bad} but n_segments = 3: "
                                                 r"labels must be -1 \(unassigned\) or 0..2"):
                call()
    with pytest.raises(ValueError, match="seg has 2 peak_value entries for 3 segments"):
        remove_small_segments(replace(seg, peak_value=np.array([1.0, 2.0])))


def fake_walk(sizes, dissipator=True):
    """A heat-walk-like result: accumulators first, then (optionally) the dissipator."""
    seg = fake_segmentation(np.linspace(5.0, 1.0, len(sizes)), sizes)
    n_acc = len(sizes) - int(dissipator)
    return dataclasses.replace(seg, method="heatwalk", params={
        "dissipator": n_acc if dissipator else None, "n_accumulators": n_acc})


def test_remove_small_segments_renumbers_the_dissipator():
    # torus(2000), k = 60: 17 segments became 11 and params["dissipator"] still said 16
    # (its points were label 10); n_accumulators stayed 16
    keep, clean = remove_small_segments(fake_walk([500, 3, 400, 2, 95]))
    assert clean.n_segments == 3
    assert clean.params["dissipator"] == 2 and clean.params["n_accumulators"] == 2
    assert (clean.labels[-95:] == 2).all()  # the dissipator's points
    assert "dissipator_removed" not in clean.params
    # the dissipator itself dropped (ball_and_cube(3000), min_fraction 0.02: it said 26)
    keep, clean = remove_small_segments(fake_walk([600, 390, 5]), min_fraction=0.01)
    assert clean.n_segments == 2 and clean.params["dissipator"] is None
    assert clean.params["dissipator_removed"] is True and clean.params["n_accumulators"] == 2
    # none formed: None stays None, nothing says removed
    keep, clean = remove_small_segments(fake_walk([600, 395, 5], dissipator=False))
    assert clean.params["dissipator"] is None and "dissipator_removed" not in clean.params
    assert clean.params["n_accumulators"] == 2


def test_remove_small_segments_regroups_stored_types():
    # segment(..., types=...) stores SegmentTypes for every old segment: 27 entries for 11
    # segments after the removal, dropped points kept their old types
    seg = fake_segmentation([5.0, 4.9, 3.0, 1.0, 0.9], [500, 300, 5, 190, 5])
    seg.params.update(types=group_segments(seg, n_types="auto"), types_requested="auto")
    assert seg.params["types"].n_types == 3
    keep, clean = remove_small_segments(seg)
    ty = clean.params["types"]
    assert len(ty.segment_types) == clean.n_segments == 3 and len(ty.balance) == 3
    assert (ty.point_types[~keep] == -1).all() and (ty.point_types[keep] >= 0).all()
    np.testing.assert_array_equal(ty.segment_types,
                                  group_segments(clean, n_types="auto").segment_types)
    # a count above what is left: clamped with a warning, as segment(types=N)
    seg.params.update(types=group_segments(seg, n_types=5), types_requested=5)
    with pytest.warns(pcshape.PcshapeWarning, match="5 types asked of 3 segments; using 3"):
        clean = remove_small_segments(seg)[1]
    assert clean.params["types"].n_types == 3
    # types set by hand record no request: removed, and params says why
    seg.params.pop("types_requested")
    clean = remove_small_segments(seg)[1]
    assert "types" not in clean.params and "records no request" in clean.params["types_dropped"]
    assert "types" in seg.params  # the input is left as it was


def test_auto_types_count_round_off_as_a_tie():
    """Exact ties alone went to fewer types: [1, 1 + 1e-15, 1 + 2e-15, 1 + 3e-15] gave 2 types
    where [1, 1, 1, 1] gave 1, and a lattice's four symmetric corners (equal to 2e-15) gave
    2 types, or 3 with the rows permuted."""
    from pcshape.segmentation.types import _auto_count, clustering_balance

    for values in ([1, 1, 1, 1], [1, 1 + 1e-15, 1 + 2e-15, 1 + 3e-15], [7.0, 7.0 - 4e-15]):
        v = np.asarray(values, dtype=np.float64)
        assert _auto_count(v, clustering_balance(v, 0.5)) == 1, values
    # a real gap still counts, and its round-off twins do not add a type
    v = np.array([1.0, 1.0 + 1e-15, 2.0, 2.0 + 1e-15])
    assert _auto_count(v, clustering_balance(v, 0.5)) == 2
    # nor does an offset hide it (the balance is offset invariant; at a 1e-9 rule of "equal
    # values", [0, 1, 0, 1] + 1.7e9 was one type)
    for offset in (1e6, 1.7e9, -1e9):
        v = np.array([0.0, 1.0, 0.0, 1.0]) + offset
        assert _auto_count(v, clustering_balance(v, 0.5)) == 2, offset
