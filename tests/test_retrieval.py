"""Retrieval metrics on small hand-made cases whose answers are worked out by hand."""
from __future__ import annotations

import numpy as np
import pytest

from pcshape.evaluate.retrieval import retrieval


def _from_rankings(rankings: dict[int, list[int]], n: int) -> np.ndarray:
    """A distance matrix whose row i ranks the other shapes as ``rankings[i]``."""
    d = np.zeros((n, n))
    for i, order in rankings.items():
        for rank, j in enumerate(order, 1):
            d[i, j] = rank
    return d


def _same(labels) -> np.ndarray:
    """labels[i] == labels[j] for every pair (np.equal.outer refuses strings before numpy 1.24)."""
    arr = np.asarray(labels)
    return arr[:, None] == arr[None, :]


def test_perfect_two_classes_of_three():
    labels = ["a", "a", "a", "b", "b", "b"]
    d = np.where(_same(labels), 0.1, 1.0)
    s = retrieval(d, labels)
    assert s.nearest_neighbor == s.first_tier == s.second_tier == s.dcg == s.top5_hit_rate == 1.0
    # 5 results (fewer than 32): P = 2/5, R = 2/2 -> E = 2PR/(P+R) = 0.8/1.4
    assert s.e_measure == pytest.approx(0.8 / 1.4)
    assert s.n_queries == 6


def test_hand_ranked_four_shapes():
    # classes: 0,1 -> a; 2,3 -> b; R = 1 for every query
    labels = ["a", "a", "b", "b"]
    rankings = {0: [2, 1, 3],   # relevant at rank 2
                1: [0, 2, 3],   # rank 1
                2: [0, 1, 3],   # rank 3
                3: [2, 0, 1]}   # rank 1
    s = retrieval(_from_rankings(rankings, 4), labels)
    assert s.nearest_neighbor == pytest.approx(0.5)
    assert s.first_tier == pytest.approx(0.5)          # top R=1
    assert s.second_tier == pytest.approx(0.75)        # top 2R=2: queries 0, 1, 3
    # DCG: rank 1 -> 1, rank 2 -> 1/log2(2) = 1, rank 3 -> 1/log2(3); ideal = 1
    assert s.dcg == pytest.approx((1 + 1 + 1 / np.log2(3) + 1) / 4)
    # E over the 3 results: each query finds its single relevant shape: P = 1/3, R = 1 -> 0.5
    assert s.e_measure == pytest.approx(0.5)
    assert s.top5_hit_rate == 1.0


def test_worst_case_relevant_last():
    labels = [0, 0, 1, 1, 1, 1, 1, 1]
    n = len(labels)
    rankings = {}
    for i in range(n):
        same = [j for j in range(n) if j != i and labels[j] == labels[i]]
        other = [j for j in range(n) if j != i and labels[j] != labels[i]]
        rankings[i] = other + same
    s = retrieval(_from_rankings(rankings, n), labels)
    assert s.nearest_neighbor == 0.0
    # class 0 (R=1): the 6 others first, its relevant shape at rank 7 -> 0 for both tiers.
    # class 1 (R=5): the 2 others first, the 5 relevant at ranks 3..7: first tier (top 5)
    # 3/5; second tier (top 10, i.e. all 7) 5/5
    assert s.first_tier == pytest.approx(6 * 0.6 / 8)
    assert s.second_tier == pytest.approx(6 * 1.0 / 8)
    # top-5: class 0 misses; class 1 has relevant shapes at ranks 3..5 -> hit
    assert s.top5_hit_rate == pytest.approx(6 / 8)
    # DCG: class 1 gains 1/log2(i) for i = 3..7, ideal 1 + Σ_{i=2..5} 1/log2(i);
    # class 0 gains 1/log2(7), ideal 1
    g1 = sum(1 / np.log2(i) for i in range(3, 8)) / (1 + sum(1 / np.log2(i) for i in range(2, 6)))
    assert s.dcg == pytest.approx((2 / np.log2(7) + 6 * g1) / 8)


def test_e_measure_uses_the_first_32_results():
    labels = [0] * 20 + [1] * 20
    d = np.where(_same(labels), 0.0, 1.0)
    s = retrieval(d, labels)
    p, r = 19 / 32, 1.0  # all 19 relevant within the first 32
    assert s.e_measure == pytest.approx(2 * p * r / (p + r))
    assert s.first_tier == 1.0 and s.nearest_neighbor == 1.0


def test_ties_broken_by_index_and_singletons_skipped():
    labels = ["a", "b", "a", "c"]  # b and c have no other member: skipped
    d = np.ones((4, 4))  # all tied: rank order is index order
    s = retrieval(d, labels)
    assert s.n_queries == 2
    # query 0: results 1, 2, 3 -> relevant (2) at rank 2; query 2: 0 at rank 1
    assert s.nearest_neighbor == pytest.approx(0.5)
    assert s.second_tier == pytest.approx(1.0)


def test_diagonal_is_ignored():
    labels = [0, 0, 1, 1]
    d = np.array([[9, 1, 2, 3], [1, 9, 2, 3], [2, 3, 9, 1], [2, 3, 1, 9]], dtype=float)
    assert retrieval(d, labels).nearest_neighbor == 1.0


@pytest.mark.parametrize("d, labels, match", [
    (np.zeros((3, 2)), [0, 0, 1], "square"),
    (np.zeros((3, 3)), [0, 0], "one entry per shape"),
    (np.full((3, 3), np.nan), [0, 0, 1], "NaN"),
    (np.zeros((3, 3)), [0, 1, 2], "no class"),
    (np.zeros((1, 1)), [0], "at least 2"),
])
def test_bad_input(d, labels, match):
    with pytest.raises(ValueError, match=match):
        retrieval(d, labels)


@pytest.mark.parametrize("labels", [None, 5, "aabb"])
def test_labels_that_are_no_sequence_are_named(labels):
    # None died in "'NoneType' object is not iterable"; a string counted its characters
    with pytest.raises(TypeError, match="labels must be a sequence of class labels"):
        retrieval(np.zeros((4, 4)), labels)
    with pytest.raises(ValueError, match="distance_matrix must be a square array of numbers"):
        retrieval([["a", "b"], ["c", "d"]], [0, 0])


def test_callable_as_pcshape_evaluate_retrieval():
    import pcshape

    labels = ["a", "a", "b", "b"]
    d = np.where(_same(labels), 0.1, 1.0)
    assert pcshape.evaluate.retrieval(d, labels) == retrieval(d, labels)


def test_the_retrieval_benchmark_never_reuses_another_code_versions_cache(tmp_path, monkeypatch):
    # its cache was keyed on method, k and size only, and a cache written sessions earlier
    # (before the slope cut and the rate floor) reproduced the documented tables exactly
    import importlib.util
    from pathlib import Path

    import pcshape.batch

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "retrieval.py"
    spec = importlib.util.spec_from_file_location("retrieval_benchmark", script)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    calls = []
    monkeypatch.setattr(bench, "make_cloud", lambda model_id, condition: calls.append(model_id)
                        or pcshape.datasets.sphere(n=60, seed=model_id).normalized())
    first = bench.spectrum(1, "clean", method="robust", k=5, cache=tmp_path)
    again = bench.spectrum(1, "clean", method="robust", k=5, cache=tmp_path)
    assert calls == [1] and np.array_equal(first[2].values, again[2].values)   # its own cache
    monkeypatch.setattr(pcshape.batch, "code_fingerprint", lambda: "other-code")
    bench.spectrum(1, "clean", method="robust", k=5, cache=tmp_path)
    assert calls == [1, 1]                     # another code version: computed afresh


def test_unlabelled_shapes_compete_but_are_no_class():
    # a ShapeIndex may hold shapes without a label (None, or "" in its file): they stay in the
    # rankings as distractors, but are neither queries nor anyone's match (np.unique raised
    # "'<' not supported between 'str' and 'NoneType'")
    rng = np.random.default_rng(0)
    d = rng.random((6, 6))
    with_unknown = retrieval(d, ["a", "a", "b", "b", None, ""])
    as_singletons = retrieval(d, ["a", "a", "b", "b", "c", "d"])
    assert with_unknown == as_singletons and with_unknown.n_queries == 4
    with pytest.raises(ValueError, match="two or more"):
        retrieval(d[:3, :3], ["a", None, None])
