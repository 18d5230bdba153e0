"""``pcshape info`` on clouds with stray points and small far parts (audit 13, item 5)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from pcshape.cli import main


def sphere_points(n: int, seed: int = 0, center=(0.0, 0.0, 0.0), radius: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    return np.asarray(center) + radius * x / np.linalg.norm(x, axis=1, keepdims=True)


def info_json(capsys, path) -> dict:
    assert main(["info", str(path), "--json", "-q"]) == 0
    return json.loads(capsys.readouterr().out)


def info_text(capsys, path) -> str:
    assert main(["info", str(path), "-q"]) == 0
    return capsys.readouterr().out


def test_a_part_smaller_than_the_neighbour_count_is_its_own_component(capsys, tmp_path):
    # the audit's cloud: a 10-NN graph joined the 5-point island 100 away to the sphere,
    # while the operator (and hks/segment's warning) has 2 components
    pts = np.vstack([sphere_points(1000, 0), sphere_points(5, 1, center=(100.0, 0, 0), radius=0.01)])
    np.save(tmp_path / "twocomp.npy", pts)
    s = info_json(capsys, tmp_path / "twocomp.npy")
    assert s["components"] == 2 and s["component_sizes"] == [1000, 5]
    # the reach is the SPCL kernel's, 4.5 √t, √t = ε ≈ 0.11 here: between the sphere's
    # neighbour distances and the gap
    assert 0.3 < s["component_reach"] < 1.0
    assert "without edges longer than" in s["component_graph"]
    out = info_text(capsys, tmp_path / "twocomp.npy")
    assert "connected components: 2 of the symmetrised 10-nearest-neighbour graph" in out
    assert "(sizes 1000, 5)" in out


@pytest.mark.parametrize("name", ["torus", "sphere", "fibonacci_sphere"])
def test_one_clean_shape_stays_one_component(capsys, tmp_path, name):
    import pcshape

    pts = getattr(pcshape.datasets, name)(2000)
    np.save(tmp_path / "shape.npy", np.asarray(getattr(pts, "points", pts)))
    s = info_json(capsys, tmp_path / "shape.npy")
    assert s["components"] == 1 and s["strays"] == 0


def test_one_stray_point_is_reported_beside_the_mean_spacing(capsys, tmp_path):
    clean = sphere_points(800, 0)
    np.save(tmp_path / "clean.npy", clean)
    np.save(tmp_path / "outlier.npy", np.vstack([clean, [[1e4, 0, 0]]]))
    c = info_json(capsys, tmp_path / "clean.npy")
    s = info_json(capsys, tmp_path / "outlier.npy")
    # ε stays PointCloud.spacing(), the mean: the stray moves it 200x ...
    assert s["spacing"] > 100 * c["spacing"]
    # ... so the median, the strays and the mean without them come with it
    assert s["strays"] == 1 and c["strays"] == 0 and s["stray_factor"] == 10.0
    assert s["spacing_without_strays"] == pytest.approx(c["spacing"], rel=1e-9)
    assert s["spacing_median"] == pytest.approx(c["spacing_median"], rel=0.02)
    assert 0.5 * c["spacing"] < c["spacing_median"] < c["spacing"]
    assert s["components"] == 2 and s["component_sizes"] == [800, 1]
    out = info_text(capsys, tmp_path / "outlier.npy")
    assert "1 stray point with no neighbour within 10 x the median: without it the mean is" in out
    assert "stray point" not in info_text(capsys, tmp_path / "clean.npy")


@pytest.mark.parametrize("near", [False, True])
def test_spacing_is_the_clouds_own_from_the_shared_neighbour_table(capsys, tmp_path, near):
    """info takes ε from the components' neighbour table (one sort, one table: it used to
    sort four times and build two); where points closer than the duplicate tolerance but not
    copies are grouped there, it falls back to its own pass: the same ε either way."""
    import pcshape

    pts = sphere_points(900, 3)
    pts = np.vstack([pts, pts[:40], pts[40:60] + (1e-13 if near else 0.0)])
    np.save(tmp_path / "c.npy", pts)
    s = info_json(capsys, tmp_path / "c.npy")
    unit = pcshape.PointCloud(pts).normalized()  # info works on unit-box points
    size = float(np.ptp(pts, axis=0).max())
    assert s["spacing"] == pytest.approx(unit.spacing() * size, rel=1e-12)
    assert s["duplicates"] == (40 if near else 60)


def test_identical_points_have_no_spacing_statistics(capsys, tmp_path):
    np.save(tmp_path / "same.npy", np.ones((10, 3)))
    s = info_json(capsys, tmp_path / "same.npy")
    assert s["spacing"] is None and s["spacing_median"] is None and s["strays"] == 0
    assert s["components"] == 1 and s["component_reach"] is None
