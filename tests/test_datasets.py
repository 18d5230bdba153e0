"""Built-in synthetic shapes: exact surfaces, uniform density, ground-truth parts."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pcshape import datasets


def chi2_uniform(counts, expected) -> float:
    """p-value of a chi-square test of the counts against the expected proportions."""
    counts = np.asarray(counts, float)
    expected = np.asarray(expected, float)
    expected = expected / expected.sum() * counts.sum()
    return stats.chisquare(counts, expected).pvalue


@pytest.mark.parametrize("name", datasets.names())
def test_every_shape_is_seeded_and_sized(name):
    a = datasets.load(name, n=2500, seed=3)
    b = datasets.load(name, n=2500, seed=3)
    c = datasets.load(name, n=2500, seed=4)
    expected_n = 2500 if name != "square_grid" else 50 * 50
    assert len(a) == expected_n and np.isfinite(a.points).all()
    np.testing.assert_array_equal(a.points, b.points)
    for key in a.fields:
        np.testing.assert_array_equal(a.fields[key], b.fields[key])
    if name != "square_grid":
        assert not np.array_equal(a.points, c.points)
    assert a.source == f"builtin:{name}"
    np.testing.assert_allclose(np.linalg.norm(a.normals, axis=1), 1.0, atol=1e-12)
    assert datasets.describe(name)


def test_load_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown built-in shape 'spere'"):
        datasets.load("spere")
    assert len(datasets.load("Fused-Spheres", n=100)) == 100


def test_sphere_uniform_on_surface():
    c = datasets.sphere(20000, seed=0, radius=2.0)
    np.testing.assert_allclose(np.linalg.norm(c.points, axis=1), 2.0)
    np.testing.assert_allclose(c.normals, c.points / 2.0)
    # Archimedes: z is uniform on [-r, r] for an area-uniform sphere
    assert stats.kstest(c.points[:, 2] / 2.0, "uniform", args=(-1, 2)).pvalue > 1e-3
    octant = (c.points > 0).astype(int) @ [1, 2, 4]
    assert chi2_uniform(np.bincount(octant, minlength=8), np.ones(8)) > 1e-3


def test_fibonacci_sphere_is_near_uniform():
    from scipy.spatial import cKDTree

    c = datasets.fibonacci_sphere(5000)
    np.testing.assert_allclose(np.linalg.norm(c.points, axis=1), 1.0)
    d, _ = cKDTree(c.points).query(c.points, k=2)
    nn = d[:, 1]
    # near-uniform: nearest-neighbour distances vary little (random sampling: ~50%)
    assert nn.std() / nn.mean() < 0.1
    r = datasets.sphere(5000)
    dr, _ = cKDTree(r.points).query(r.points, k=2)
    assert dr[:, 1].std() / dr[:, 1].mean() > 0.3


def test_torus_on_surface_and_area_uniform():
    R, r = 1.0, 0.35
    c = datasets.torus(20000, seed=1, major=R, minor=r)
    rho = np.hypot(c.points[:, 0], c.points[:, 1])
    np.testing.assert_allclose((rho - R) ** 2 + c.points[:, 2] ** 2, r ** 2, atol=1e-12)
    # outer half (rho > R) holds area ∝ ∫cos>0 (R + r cos v) dv = πR + 2r out of 2πR
    outer = np.mean(rho > R)
    expected = (np.pi * R + 2 * r) / (2 * np.pi * R)
    assert abs(outer - expected) < 4 * np.sqrt(expected * (1 - expected) / 20000)


def test_cube_faces_uniform():
    c = datasets.cube(12000, seed=2, side=2.0)
    face = c.fields["face"]
    assert chi2_uniform(np.bincount(face, minlength=6), np.ones(6)) > 1e-3
    axis, sign = face // 2, np.where(face % 2 == 1, 1.0, -1.0)
    np.testing.assert_allclose(c.points[np.arange(len(c)), axis], sign)
    assert (np.abs(c.points) <= 1 + 1e-12).all()


def test_capped_cylinder_parts_by_area():
    r, h = 0.5, 2.0
    c = datasets.capped_cylinder(12000, seed=0, radius=r, height=h)
    part = c.fields["part"]
    areas = [2 * np.pi * r * h, np.pi * r * r, np.pi * r * r]
    assert chi2_uniform(np.bincount(part, minlength=3), areas) > 1e-3
    rho = np.hypot(c.points[:, 0], c.points[:, 1])
    np.testing.assert_allclose(rho[part == 0], r)
    np.testing.assert_allclose(c.points[part == 1, 2], -h / 2)
    np.testing.assert_allclose(c.points[part == 2, 2], h / 2)
    assert (rho[part > 0] <= r + 1e-12).all()


def test_fused_spheres_ground_truth():
    c = datasets.fused_spheres(8000, seed=0, count=6, radii=(1.0, 0.5), overlap=0.3)
    part, kind = c.fields["part"], c.fields["kind"]
    assert set(np.unique(part)) == set(range(6))
    np.testing.assert_array_equal(kind, part % 2)
    # recover each sphere's centre and radius from its own points: they must lie exactly on it
    centres = []
    for i in range(6):
        p = c.points[part == i]
        radius = 1.0 if i % 2 == 0 else 0.5
        centre = p - radius * c.normals[part == i]
        np.testing.assert_allclose(centre, np.broadcast_to(centre[0], centre.shape), atol=1e-9)
        centres.append(centre[0])
    centres = np.array(centres)
    radii = np.where(np.arange(6) % 2 == 0, 1.0, 0.5)
    # a chain along x; consecutive spheres overlap; no point lies inside another sphere
    assert np.all(np.diff(centres[:, 0]) > 0) and np.allclose(centres[:, 1:], 0)
    gaps = np.diff(centres[:, 0])
    np.testing.assert_allclose(gaps, radii[:-1] + radii[1:] - 0.3 * 0.5)
    d = np.linalg.norm(c.points[:, None, :] - centres[None], axis=2)
    assert (d >= radii[None] - 1e-9).all()
    # area-uniform over what remains: density per unit area equal on big and small spheres
    per_area = [np.sum(part == i) / _cap_cut_area(i, radii, gaps) for i in range(6)]
    assert np.std(per_area) / np.mean(per_area) < 0.1


def _cap_cut_area(i, radii, gaps):
    """Area of sphere i outside its neighbours (caps cut by the planes of intersection)."""
    r = radii[i]
    area = 4 * np.pi * r * r
    for j, d in ((i - 1, gaps[i - 1] if i > 0 else None), (i + 1, gaps[i] if i < len(gaps) else None)):
        if d is None:
            continue
        rj = radii[j]
        x = (d * d + r * r - rj * rj) / (2 * d)  # distance from centre i to the cut plane
        area -= 2 * np.pi * r * (r - x)  # the cap of height r - x lies inside sphere j
    return area


def test_ball_and_cube_ground_truth():
    c = datasets.ball_and_cube(10000, seed=0, side=1.0, radius=0.45, balls=2)
    part, face = c.fields["part"], c.fields["face"]
    assert set(np.unique(part)) == {0, 1, 2}
    assert (face[part > 0] == -1).all() and set(np.unique(face[part == 0])) == set(range(6))
    cube = c.points[part == 0]
    assert np.allclose(np.abs(cube).max(axis=1), 0.5)
    centres = {1: np.array([0.725, 0, 0]), 2: np.array([-0.725, 0, 0])}
    for b, centre in centres.items():
        np.testing.assert_allclose(np.linalg.norm(c.points[part == b] - centre, axis=1), 0.45)
        # nothing of the cube inside the ball, nothing of the ball inside the cube
        assert (np.linalg.norm(cube - centre, axis=1) >= 0.45 - 1e-9).all()
        assert (np.abs(c.points[part == b]).max(axis=1) >= 0.5 - 1e-9).all()


def test_mechanical_part_fins():
    c = datasets.mechanical_part(12000, seed=0, fins=4)
    part = c.fields["part"]
    assert set(np.unique(part)) == set(range(7))
    fins = c.points[part >= 3]
    rho = np.hypot(fins[:, 0], fins[:, 1])
    assert (rho >= 0.5 - 1e-9).all() and (rho <= np.hypot(1.0, 0.06) + 1e-9).all()
    # fin k points along angle k·90°
    for k in range(4):
        p = c.points[part == 3 + k]
        deviation = np.angle(np.exp(1j * (np.arctan2(p[:, 1], p[:, 0]) - k * np.pi / 2)))
        assert np.abs(deviation).max() <= np.arcsin(0.06 / 0.5) + 1e-9  # half-thickness / radius
    side = c.points[part == 0]
    np.testing.assert_allclose(np.hypot(side[:, 0], side[:, 1]), 0.5)


def test_square_grid():
    c = datasets.square_grid(10)
    assert len(c) == 100 and np.all(c.points[:, 2] == 0)
    np.testing.assert_allclose(np.sort(np.unique(c.points[:, 0])), (np.arange(10) + 0.5) / 10)
    assert c.spacing() == pytest.approx(0.1)


# ----------------------------------------------------------------- argument checks
def _digest(cloud) -> str:
    import hashlib

    h = hashlib.sha256(cloud.points.tobytes())
    h.update(cloud.normals.tobytes())
    for key in sorted(cloud.fields):
        h.update(np.asarray(cloud.fields[key]).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("call, digest", [
    # digests of the clouds before the argument checks were added (same n, same seed: the
    # same bits; these generators use only correctly rounded arithmetic, so any machine)
    (lambda: datasets.load("sphere", n=300, seed=0), "f91ae8167c24aaba"),
    (lambda: datasets.load("sphere", n=1000, seed=7), "5cdc434a2b10b2b5"),
    (lambda: datasets.load("fused_spheres", n=1000, seed=7), "dbe41add6b386e17"),
    (lambda: datasets.load("cube", n=300, seed=0), "62e979c2f0c00ee6"),
    (lambda: datasets.load("square_grid", n=1000, seed=7), "d73b3bf3709c323c"),
    # NumPy scalars are integers like any other
    (lambda: datasets.sphere(np.int64(200), seed=np.int32(3)), "7d14265b3b0314e3"),
    (lambda: datasets.fused_spheres(np.int64(500), np.uint8(2), count=np.int64(3),
                                    radii=(1.0, np.float32(0.5)), overlap=np.float64(0.1)),
     "931f10bb4afa996a"),
])
def test_valid_calls_give_the_same_clouds_as_before(call, digest):
    assert _digest(call()) == digest


GENERATORS = [datasets.sphere, datasets.fibonacci_sphere, datasets.torus, datasets.fused_spheres,
              datasets.ball_and_cube, datasets.cube, datasets.capped_cylinder,
              datasets.mechanical_part]


@pytest.mark.parametrize("make", GENERATORS + [lambda n, seed: datasets.square_grid(10, seed)],
                         ids=[g.__name__ for g in GENERATORS] + ["square_grid"])
@pytest.mark.parametrize("seed", ["x", -1, 2.5, True, [1], float("nan")])
def test_a_bad_seed_is_named(make, seed):
    # NumPy's own "SeedSequence expects int or sequence of ints" named no argument, and
    # square_grid ignored any seed at all
    with pytest.raises(ValueError, match=r"seed must be a non-negative integer or None"):
        make(100, seed=seed)


@pytest.mark.parametrize("make", GENERATORS, ids=[g.__name__ for g in GENERATORS])
def test_a_size_over_the_memory_budget_is_refused_up_front(make, monkeypatch):
    from pcshape.errors import MemoryBudgetError

    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "1GB")
    # numpy was asked for 22 GiB ("Unable to allocate"), or the machine swapped
    with pytest.raises(MemoryBudgetError, match="1,000,000,000 points.*ask for fewer points"):
        make(10**9)


def test_square_grid_checks_its_side_count(monkeypatch):
    from pcshape.errors import MemoryBudgetError

    for bad in ("20", 20.5, float("inf"), None, True):  # coerced, truncated, OverflowError
        with pytest.raises(ValueError, match=r"m \(the points per side\) must be an integer"):
            datasets.square_grid(bad)
    with pytest.raises(ValueError, match=">= 2"):
        datasets.square_grid(1)
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "1GB")
    with pytest.raises(MemoryBudgetError, match="10,000,000,000 points"):
        datasets.square_grid(10**5)
    with pytest.raises(ValueError, match=r"n \(the number of points\) must be an integer"):
        datasets.load("square_grid", n="400")
    assert len(datasets.square_grid(np.int64(5))) == 25 == len(datasets.square_grid(5.0))


@pytest.mark.parametrize("kwargs, message", [
    (dict(overlap=float("nan")), "overlap must be a finite number below 2"),  # was 800 NaN points
    (dict(overlap=float("inf")), "overlap must be a finite number below 2"),
    (dict(overlap=2.0), "overlap must be a finite number below 2"),
    (dict(overlap="0.25"), "overlap must be a finite number below 2"),
    (dict(radii=(1.0,)), r"radii must be a pair \(big, small\)"),  # was an IndexError
    (dict(radii=None), r"radii must be a pair \(big, small\)"),
    (dict(radii=(1.0, 0.5, 0.2)), r"radii must be a pair \(big, small\)"),
    (dict(count=2.5), r"count \(the number of spheres\) must be an integer"),
    (dict(count=True), r"count \(the number of spheres\) must be an integer"),
    (dict(count=0), r"count \(the number of spheres\) must be >= 1"),
])
def test_fused_spheres_checks_its_shape_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        datasets.fused_spheres(200, **kwargs)


def test_fused_spheres_overlap_range_that_still_works():
    for overlap in (-0.5, 0.0, 1.9):  # gaps between the spheres; a small sphere nearly inside
        c = datasets.fused_spheres(300, overlap=overlap)
        assert len(c) == 300 and np.isfinite(c.points).all()


def test_part_counts_are_integers():
    with pytest.raises(ValueError, match=r"fins \(the number of fins\) must be an integer"):
        datasets.mechanical_part(200, fins=2.5)
    with pytest.raises(ValueError, match=r"fins \(the number of fins\) must be >= 0"):
        datasets.mechanical_part(200, fins=-1)
    with pytest.raises(ValueError, match=r"balls \(the number of balls, 1..6\) must be an integer"):
        datasets.ball_and_cube(200, balls=1.5)
    with pytest.raises(ValueError, match="balls must be between 1 and 6"):
        datasets.ball_and_cube(200, balls=7)
    assert len(datasets.mechanical_part(200, fins=np.int64(0))) == 200


@pytest.mark.parametrize("name", [None, 5, ["sphere"]])
def test_a_shape_name_that_is_no_string_is_named(name):
    # "'NoneType' object has no attribute 'strip'"
    with pytest.raises(TypeError, match="name must be a str, one of: sphere"):
        datasets.load(name)
    with pytest.raises(TypeError, match="name must be a str"):
        datasets.describe(name)


def test_a_self_intersecting_torus_is_warned_about():
    from pcshape.errors import PcshapeWarning

    with pytest.warns(PcshapeWarning, match="intersects itself"):
        datasets.torus(200, major=1.0, minor=1.0)
