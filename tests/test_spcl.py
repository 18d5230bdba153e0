"""Known answers and invariants of the SPCL (pcshape/operator/spcl.py, issue 2)."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import pcshape
from pcshape import InputError, PointCloud, datasets, eigensystem, spcl
from pcshape import read as pcshape_read
from pcshape.operator.spcl import truncation_factor

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SPHERE_TRUTH = np.concatenate([[l * (l + 1)] * (2 * l + 1) for l in range(1, 6)])  # 35 values


def random_sphere(n: int, seed: int = 0) -> np.ndarray:
    return datasets.sphere(n, seed=seed).points


def fibonacci_sphere(n: int) -> np.ndarray:
    return datasets.fibonacci_sphere(n, seed=None).points


def sphere_errors(op) -> np.ndarray:
    vals = eigensystem(op, k=36).values
    assert abs(vals[0]) <= 1e-8 * vals[-1]
    return np.abs(vals[1:36] - SPHERE_TRUTH) / SPHERE_TRUTH


@pytest.fixture(scope="module")
def sphere_op():
    return spcl(random_sphere(10_000))


# ------------------------------------------------------------------ known answers
def test_random_sphere_eigenvalues(sphere_op):
    """10,000 random points: l(l+1), l = 1..5, mean error ≤ 3%, max ≤ 6% (defaults)."""
    err = sphere_errors(sphere_op)
    assert err.mean() <= 0.03, err.mean()
    assert err.max() <= 0.06, err.max()


def test_fibonacci_sphere_eigenvalues():
    err = sphere_errors(spcl(fibonacci_sphere(10_000)))
    assert err.mean() <= 0.02, err.mean()


def test_literal_reading_is_off_by_the_truncation_factor():
    """t = ε², cut-off 3ε and no correction: eigenvalues scale by the share of the
    kernel's second moment inside the cut-off, 1 - e^{-9/4}(1 + 9/4) ≈ 0.657 (the '1.5×')."""
    x = fibonacci_sphere(10_000)
    literal = eigensystem(spcl(x, kernel_width=1.0, cutoff=3.0, truncation_correction=False), k=9)
    ratio = literal.values[1:9] / SPHERE_TRUTH[:8]
    assert truncation_factor(3.0) == pytest.approx(0.657, abs=1e-3)
    np.testing.assert_allclose(ratio, truncation_factor(3.0), rtol=0.05)


def test_unit_square_grid_neumann_eigenvalues():
    g = np.linspace(0.0, 1.0, 100)
    gx, gy = np.meshgrid(g, g)
    op = spcl(np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    vals = eigensystem(op, k=5).values
    np.testing.assert_allclose(vals[1:4] / np.pi ** 2, [1.0, 1.0, 2.0], rtol=0.05)
    # boundary points own half (edges) or a quarter (corners) of an interior point's area
    a = op.areas.reshape(100, 100)
    assert a[50, 50] == pytest.approx(3.0 * (1 / 99) ** 2, rel=1e-6)
    assert a[0, 50] == pytest.approx(a[50, 50] / 2, rel=1e-6)
    assert a[0, 0] == pytest.approx(a[50, 50] / 4, rel=1e-6)
    assert op.mass.sum() == pytest.approx(1.0, rel=1e-6)


# --------------------------------------------------------------------- invariants
def test_operator_invariants(sphere_op):
    op = sphere_op
    L = op.stiffness
    assert sp.isspmatrix_csr(L) and op.symmetric and op.method == "spcl"
    assert abs(L - L.T).max() == 0.0
    assert np.abs(np.asarray(L.sum(axis=1))).max() <= 1e-10 * L.diagonal().max()
    assert np.all(L.diagonal() > 0)
    off = L - sp.diags(L.diagonal())
    assert off.max() <= 0.0
    np.testing.assert_allclose(op.mass, op.areas / 3.0)
    assert np.all(op.mass > 0)
    assert op.neighbors.shape == (10_000, op.params["n_neighbors"])
    assert not np.any(op.neighbors == np.arange(10_000)[:, None])
    for key in ("n_neighbors", "kernel_width", "cutoff", "epsilon", "truncation_correction", "area"):
        assert key in op.params
    # Σ A_i/3 is a quadrature of the sphere's area
    assert op.mass.sum() == pytest.approx(4 * np.pi, rel=0.01)


def test_rigid_motions_and_scaling_leave_the_operator_unchanged():
    """The operator sees the shape, not the coordinate frame: a rotation and translation
    give the same Ŵ and mass (the cell grid and PCA frames do not leak in), normals rotate
    with the cloud, and scaling by s scales the eigenvalues by 1/s²."""
    from scipy.spatial.transform import Rotation

    cloud = datasets.ball_and_cube(3000, seed=1)
    rot = Rotation.random(random_state=3).as_matrix()
    base = spcl(cloud.points)
    moved = spcl(cloud.points @ rot.T + [3.0, -7.0, 0.5])
    assert (base.stiffness != 0).nnz == (moved.stiffness != 0).nnz
    scale = abs(base.stiffness).max()
    assert abs(base.stiffness - moved.stiffness).max() <= 1e-9 * scale
    np.testing.assert_allclose(moved.mass, base.mass, rtol=1e-9)
    np.testing.assert_allclose((base.normals @ rot.T * moved.normals).sum(axis=1), 1.0,
                               atol=1e-9)
    scaled = spcl(cloud.points * 2.5)
    np.testing.assert_allclose(eigensystem(scaled, k=8).values[1:] * 2.5 ** 2,
                               eigensystem(base, k=8).values[1:], rtol=1e-8)


def test_rate_floor_raises_only_the_points_below_half_the_median_rate():
    """floor_rates: the grid's corners (a quarter disc: rate ≈ ¼ of the median) are raised
    to ½, and so are the edge points just below it; the interior is left alone; Ŵ stays
    exactly symmetric with zero row sums; min_rate=0 gives the unfloored operator."""
    pts = datasets.square_grid(40).points
    plain = spcl(pts, min_rate=0.0)
    op = spcl(pts)

    def rates(o):
        return o.stiffness.diagonal() / o.mass

    median = np.median(rates(plain))
    before, after = rates(plain) / median, rates(op) / median
    low = before < 0.5
    assert plain.params["rates_raised"] == 0 and op.params["rates_raised"] == low.sum() > 0
    assert before[low].min() < 0.3 and after.min() >= 0.5 * (1 - 1e-9)
    L, P = op.stiffness, plain.stiffness
    assert abs(L - L.T).max() == 0.0
    assert np.abs(np.asarray(L.sum(axis=1))).max() <= 1e-10 * L.diagonal().max()
    assert (L != 0).nnz == (P != 0).nnz
    diff = abs(L - P).tocoo()
    big = diff.data > 1e-12 * abs(P).max()  # the diagonals are summed again: rounding
    changed = np.unique(np.r_[diff.row[big], diff.col[big]])
    near_low = np.unique(np.r_[np.flatnonzero(low), P[low].indices])
    assert set(changed) <= set(near_low)
    with pytest.raises(ValueError, match="min_rate"):
        spcl(pts, min_rate=1.5)


def test_psd_and_one_zero_eigenvalue_per_component():
    a = random_sphere(1500, 1)
    b = random_sphere(1200, 2) * 0.7 + [4.0, 0.0, 0.0]
    op = spcl(np.vstack([a, b]))
    with pytest.warns(Warning):  # eigensystem names the two components
        vals = eigensystem(op, k=10).values
    lam_max = spla.eigsh(op.stiffness, k=1, M=sp.diags(op.mass), which="LA",
                         return_eigenvectors=False)[0]
    assert np.all(vals >= -1e-8 * lam_max)
    assert np.sum(np.abs(vals) <= 1e-8 * lam_max) == 2
    assert vals[2] > 1.0


def test_normals_sphere_accurate_and_outward(sphere_op):
    x = sphere_op.points
    cos = np.einsum("ij,ij->i", sphere_op.normals, x)
    angle = np.degrees(np.arccos(np.clip(np.abs(cos), 0, 1)))
    assert angle.mean() < 2.0
    assert np.all(cos > 0), "normals are not consistently oriented outward"
    np.testing.assert_allclose(np.linalg.norm(sphere_op.normals, axis=1), 1.0)


@pytest.mark.skipif(not (DATA / "models" / "fandisk.off").exists(), reason="shared data absent")
def test_normals_fandisk_away_from_sharp_edges():
    """fandisk vertices whose neighbourhood holds no vertex of a sharp edge (dihedral
    angle > 30°, from the mesh): mean angle to the mesh's vertex normal < 3°."""
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.load(DATA / "models" / "fandisk.off", process=False)
    v = np.asarray(mesh.vertices)
    sharp = mesh.face_adjacency_edges[mesh.face_adjacency_angles > np.radians(30)]
    on_edge = np.zeros(len(v), bool)
    on_edge[sharp.ravel()] = True
    op = spcl(v)
    away = ~(on_edge | on_edge[op.neighbors].any(axis=1))
    assert away.sum() > len(v) / 3
    cos = np.abs(np.einsum("ij,ij->i", op.normals, mesh.vertex_normals))
    assert np.degrees(np.arccos(np.clip(cos[away], 0, 1))).mean() < 3.0


def test_accepts_point_cloud_and_does_not_modify_input():
    x = random_sphere(800, 3)
    before = x.copy()
    a = spcl(x)
    b = spcl(PointCloud(x))
    np.testing.assert_array_equal(x, before)
    assert abs(a.stiffness - b.stiffness).max() == 0.0


def test_epsilon_parameter_sets_the_kernel():
    x = random_sphere(800, 4)
    op = spcl(x, epsilon=0.2, kernel_width=1.0)
    assert op.epsilon == 0.2 and op.params["t"] == pytest.approx(0.04)
    assert op.params["epsilon_given"] is True


# --------------------------------------------------------------------- bad input
@pytest.mark.parametrize("points, match", [
    (np.zeros((3, 3)), "at least 4"),
    (np.ones((20, 3)), "identical"),
    (np.c_[np.linspace(0, 1, 30), 2 * np.linspace(0, 1, 30), np.zeros(30)], "collinear"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 0], [1, 1, 0.0]]), "NaN"),
    (np.zeros((10, 2)), "shape"),
])
def test_bad_input_is_an_input_error(points, match):
    with pytest.raises(InputError, match=match):
        spcl(points)


@pytest.mark.parametrize("kwargs", [dict(n_neighbors=2), dict(kernel_width=0.0), dict(cutoff=-1.0),
                                    dict(epsilon=-1.0), dict(area="mesh"), dict(max_slope=0.0),
                                    dict(max_slope=1.5)])
def test_bad_parameters(kwargs):
    with pytest.raises(ValueError):
        spcl(random_sphere(100, 5), **kwargs)


def test_one_far_outlier_does_not_merge_the_scan_into_duplicates():
    """Duplicate and collinearity tolerances follow the bulk of the cloud: a stray point at
    1e9 beside a unit sphere made every sphere point a "duplicate" (2 distinct points)."""
    import warnings

    pts = datasets.load("sphere", n=400, seed=0).points
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for far in (1e3, 1e9):
            op = spcl(np.vstack([pts, [far, 0.0, 0.0]]))
            assert "duplicates_merged" not in op.params
            assert op.stiffness.shape == (401, 401)
    from pcshape.operator.local import duplicate_groups
    group, first, _ = duplicate_groups(np.vstack([pts, pts[:5], [1e9, 0, 0]]))
    assert len(first) == 401


def test_far_strays_beyond_the_trim_do_not_inflate_epsilon():
    """ε is the 2 %-trimmed mean local area without the gaps of far strays: 90 points 10-20
    diameters from a 3,000-point fused_spheres (3 %, past the trim) made ε 36 x the cloud's,
    λ_1 12 x too small and 2 segments of 4 (sampling_area, GAP_AREA)."""
    pts = datasets.load("fused_spheres", n=3000).points
    rng = np.random.default_rng(7)
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    far = pts.mean(0) + 10 * np.linalg.norm(np.ptp(pts, 0)) * d * rng.uniform(1, 2, (300, 1))
    clean = spcl(pts).epsilon
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for m in (90, 300):
            assert spcl(np.vstack([pts, far[:m]])).epsilon == pytest.approx(clean, rel=1e-12)
    from pcshape.operator.spcl import GAP_AREA, sampling_area

    # without gaps it is the trimmed mean (scipy.stats.trim_mean's algorithm), to the bit
    a = rng.gamma(4.0, size=1000)
    lo, hi = 20, 980
    assert sampling_area(a) == float(np.mean(np.sort(a)[lo:hi]))
    # an area past the gap is left out before trimming
    assert sampling_area(np.r_[a, GAP_AREA * 10 * np.median(a)]) == sampling_area(a)


def test_a_sparse_part_of_the_sampling_is_no_gap():
    """Areas over GAP_AREA x the median are left out of ε only while they are strays (under
    GAP_SHARE of the points): a sphere of radius 40 beside the unit one, 29 % of the points,
    is a sparse part, and leaving it out broke it into 550 components."""
    from scipy.sparse.csgraph import connected_components

    small = datasets.fibonacci_sphere(1500, seed=None).points
    big = datasets.fibonacci_sphere(600, seed=None).points * 40.0 + [120.0, 0.0, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        op = spcl(np.vstack([small, big]))
    assert connected_components(op.stiffness, directed=False)[0] == 2


# --- arguments (session 11's hostile-argument battery): one ValueError naming each -------

_CLOUD_300 = None


def _cloud_300() -> np.ndarray:
    global _CLOUD_300
    if _CLOUD_300 is None:
        _CLOUD_300 = random_sphere(300)
    return _CLOUD_300


_NOT_NUMBERS = ["1", None, [1.0], 1j, True, {}]


@pytest.mark.parametrize("name, value", [
    *[(name, v) for name in ("kernel_width", "cutoff") for v in _NOT_NUMBERS],
    *[("epsilon", v) for v in _NOT_NUMBERS if v is not None],
    *[(name, v) for name in ("max_slope", "slope_keep", "min_rate")
      for v in _NOT_NUMBERS + [np.nan, np.inf]],
    ("max_slope", 0.0), ("max_slope", 1.5), ("min_rate", -0.1), ("min_rate", 2.0),
    ("slope_keep", -1.0),
    # out of floating-point range: OverflowError (34, 'Numerical result out of range') before
    ("kernel_width", 1e300), ("cutoff", 1e300), ("epsilon", 1e300), ("kernel_width", 1e-300),
    ("epsilon", 1e-300),
])
def test_spcl_arguments_are_checked_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        spcl(_cloud_300(), **{name: value})


@pytest.mark.parametrize("value", ["yes", None, 2, 0])
def test_truncation_correction_must_be_a_bool(value):
    with pytest.raises(ValueError, match="truncation_correction must be True or False"):
        spcl(_cloud_300(), truncation_correction=value)


def test_numpy_scalars_and_whole_floats_give_the_same_operator():
    x = _cloud_300()
    ref = spcl(x)
    same = spcl(x, n_neighbors=np.int64(12), kernel_width=np.float64(1.0), cutoff=np.float32(4.5),
                max_slope=np.float64(0.6), slope_keep=np.float64(2.5), min_rate=np.float32(0.5),
                truncation_correction=np.bool_(True))
    assert (ref.stiffness != same.stiffness).nnz == 0
    assert np.array_equal(ref.mass, same.mass)
    assert type(same.params["n_neighbors"]) is int and spcl(x, n_neighbors=12.0).params[
        "n_neighbors"] == 12


def test_huge_slope_keep_is_the_uncut_operator_without_overflow():
    # slope_keep only spares pairs from the slope cut, and no pair beyond the kernel's reach
    # has a weight: 1e300 (which overflowed when squared) spares every pair, as no cut does
    x = _cloud_300()
    huge = spcl(x, max_slope=0.05, slope_keep=1e300)
    uncut = spcl(x, max_slope=1.0)
    assert (huge.stiffness != uncut.stiffness).nnz == 0
    assert (spcl(x, max_slope=0.05).stiffness != uncut.stiffness).nnz > 0  # a steep cut does cut


def test_a_kernel_wider_than_the_cloud_is_checked_against_the_memory_budget(monkeypatch):
    # cutoff 1e3 pairs nearly every point with every other: the n² entries were allocated
    # unannounced (swapping, or NumPy's MemoryError)
    from pcshape.errors import MemoryBudgetError

    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "50MB")
    cloud = datasets.sphere(4000, seed=0)
    with pytest.raises(MemoryBudgetError, match="the kernel matrix .* per point"):
        spcl(cloud, cutoff=1e3)
    assert spcl(cloud).stiffness.nnz > 0  # the default kernel fits easily


# ------------------------------------------------------------------ local bandwidth
def uneven_sphere(n: int, seed: int) -> np.ndarray:
    """``n`` random points of the unit sphere, 80 % of them on the upper half (4 : 1)."""
    pool = random_sphere(4 * n, seed)
    return np.vstack([pool[pool[:, 2] > 0][: int(0.8 * n)],
                      pool[pool[:, 2] <= 0][: n - int(0.8 * n)]])


def test_local_bandwidth_follows_an_uneven_sampling():
    """One ε is too narrow a kernel where the sampling is sparse: on 6,000 points of a
    4 : 1 sphere the first 15 non-zero eigenvalues err by 8.2 % (mean) with the global
    bandwidth and 2.9 % with the local one (seed 0, measured); the rate floor, which the
    global kernel's sparse half trips (22 points), raises none."""
    pts = uneven_sphere(6000, seed=0)
    glob, loc = spcl(pts), spcl(pts, bandwidth="local")
    err_global = sphere_errors(glob)[:15].mean()
    err_local = sphere_errors(loc)[:15].mean()
    assert err_global > 0.07 and err_local < 0.04
    assert loc.params["rates_raised"] == 0 and glob.params["rates_raised"] > 0
    lo, hi = loc.params["bandwidth_range"]
    assert loc.params["bandwidth"] == "local" and 0.4 < lo < 0.8 < 1.3 < hi < 2.5
    assert (loc.stiffness != loc.stiffness.T).nnz == 0
    assert abs(loc.stiffness.sum(axis=1)).max() < 1e-9 * abs(loc.stiffness).max()


def test_local_bandwidth_changes_little_on_an_even_sampling():
    """ρ ≈ 1 wherever the density is the average one: on a Fibonacci sphere the kernel
    factors stay within 2 % of 1 and the eigenvalues within 0.1 % of the global ones."""
    op = spcl(fibonacci_sphere(5000), bandwidth="local")
    lo, hi = op.params["bandwidth_range"]
    assert 0.98 < lo <= hi < 1.02
    a = eigensystem(op, k=16).values[1:]
    b = eigensystem(spcl(fibonacci_sphere(5000)), k=16).values[1:]
    np.testing.assert_allclose(a, b, rtol=1e-3)


def test_local_bandwidth_counts_copies_once():
    pts = uneven_sphere(3000, seed=1)
    a = eigensystem(spcl(pts, bandwidth="local"), k=12).values
    doubled = spcl(np.vstack([pts, pts[:400]]), bandwidth="local")
    assert doubled.params["duplicates_merged"] == 400
    np.testing.assert_allclose(eigensystem(doubled, k=12).values, a, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("bad", ["adaptive", None, 1, "Local"])
def test_bandwidth_must_be_named(bad):
    with pytest.raises(ValueError, match="bandwidth must be 'global', 'local' or 'auto'"):
        spcl(random_sphere(200), bandwidth=bad)


def test_auto_bandwidth_goes_local_only_where_the_density_varies():
    """The 99th / 1st percentile of ρ: about 1.5 on an even random sphere (global, the very
    same operator), 2.8 on the 4 : 1 one (local, the very same operator as asked for), 7 on a
    sphere beside a sparse shell of 3.2 % of the points (which the 95th / 5th percentile
    missed: 1.34, and the global kernel broke the shell into 82 components)."""
    even, uneven = random_sphere(4000, seed=2), uneven_sphere(4000, seed=2)
    a = spcl(even, bandwidth="auto")
    assert a.params["bandwidth_used"] == "global" and a.params["density_spread"] < 1.7
    assert (a.stiffness != spcl(even).stiffness).nnz == 0
    b = spcl(uneven, bandwidth="auto")
    assert b.params["bandwidth_used"] == "local" and b.params["density_spread"] > 2.0
    assert b.params["bandwidth"] == "auto"
    assert (b.stiffness != spcl(uneven, bandwidth="local").stiffness).nnz == 0
    assert "density_spread" not in spcl(even).params
    shell = np.vstack([random_sphere(3000, seed=5), 3.0 * random_sphere(99, seed=6)])
    assert spcl(shell, bandwidth="auto").params["bandwidth_used"] == "local"


def test_local_bandwidth_ignores_a_far_stray_point_for_its_reach():
    """A stray point far off has the largest area, hence ρ at the clip (4), yet pairs with
    nothing: it no longer sets the grid's side or the fallback's search radius for every
    other point (one at 1e7: a 25.5 s, 1.1 GB fallback before; now the sphere's own reach),
    and the sphere's rows are those of the sphere alone."""
    from pcshape.operator.local import reach_factor
    from pcshape.operator.spcl import local_bandwidth

    x = random_sphere(3000, seed=4)
    y = np.vstack([x, [[1e7, 1e7, 1e7]]])
    op = spcl(y, bandwidth="local")
    rho = local_bandwidth(y, op.mass)
    assert rho[-1] == 4.0 and reach_factor(y, rho, 0.5) == pytest.approx(rho[:-1].max())
    alone = spcl(x, bandwidth="local")
    diff = abs(op.stiffness[:3000, :3000] - alone.stiffness).max()
    assert diff <= 1e-9 * abs(alone.stiffness).max()
    # a copy of the stray point is no neighbour of it: its reach stays out of the grid's
    from pcshape.operator.spcl import _distinct_nearest, _geometry

    z = np.vstack([y, y[-1:]])
    geo = _geometry(z, 12, None)
    rho_z = local_bandwidth(z, geo.mass, geo.group)
    assert reach_factor(z, rho_z, 0.5, _distinct_nearest(z, geo)) < 4.0


def test_local_bandwidth_keeps_the_scan_line_floor():
    """Scan lines 1/40 apart, 4 : 1 denser along them on one half: the global kernel is
    widened to the quadrature's floor (COARSE_REACH × the spacing across the lines); the
    local kernel's narrow points fell below it again (40 % of them). Now none does, with a
    warning that says how many were widened."""
    from pcshape.operator.spcl import COARSE_REACH

    rng = np.random.default_rng(0)
    b, rows = 1 / 40, []
    for line in range(40):
        xl = np.arange(0, 0.5, b / 6) + rng.uniform(0, b / 6)
        xr = np.arange(0.5, 1, b / 1.5) + rng.uniform(0, b / 1.5)
        x = np.r_[xl[xl < 0.5], xr[xr < 1]]
        rows.append(np.c_[x, np.full(len(x), (line + 0.5) * b), 1e-4 * rng.standard_normal(len(x))])
    pts = np.vstack(rows)
    with pytest.warns(Warning, match="point\\(s\\) of the local kernel; widening"):
        op = spcl(pts, bandwidth="local")
    floor = COARSE_REACH * op.params["coarse_spacing"]
    lo, _ = op.params["bandwidth_range"]
    assert lo * np.sqrt(op.params["t"]) >= floor * (1 - 1e-12)
    assert op.params["bandwidth_widened"] > 0.2 * len(pts)


@pytest.mark.slow  # a real scan, 13 s
def test_local_bandwidth_spares_each_points_nearest_pair():
    """Kinect frame car6.pcd: one point whose nearest neighbours lie 2.4-2.7 ε away sits in
    a dense neighbourhood (ρ ≈ 0.6), so its local keep radius was 1.7 ε, the slope cut took
    every pair and the point became its own component (a second zero eigenvalue). The cut
    now spares each point's nearest pair: one component, as with the global kernel."""
    from scipy.sparse.csgraph import connected_components

    path = DATA / "scans" / "car6.pcd"
    if not path.exists():
        pytest.skip(f"shared data absent: {path}")
    points = pcshape_read(path).points
    # doubled too: a copy is no neighbour (its distance 0 spared nothing, 2 components)
    for cloud in (points, np.vstack([points, points])):
        w = spcl(cloud, bandwidth="local").weights()
        assert connected_components(w, directed=False)[0] == 1


def test_star_neighbors_caps_only_the_stars_that_needed_more():
    """A star is widened (12, 24, 48, ... neighbours) until certified; star_neighbors=24 keeps
    every star certified within 24 as it was and gives the others the triangles found among
    their 24 nearest (a random sphere of 2,000 points has such stars)."""
    from pcshape.operator.local import local_geometry

    pts = random_sphere(2000, seed=3)
    size = local_geometry(pts, 12).star_size
    wide = size > 24
    assert 0 < wide.sum() < len(pts)
    full, capped = spcl(pts), spcl(pts, star_neighbors=24)
    np.testing.assert_array_equal(capped.areas[~wide], full.areas[~wide])
    assert (capped.areas[wide] != full.areas[wide]).any()
    assert full.params["star_neighbors"] == 48 and capped.params["star_neighbors"] == 24
    from pcshape.operator import non_default_settings

    assert non_default_settings(capped.params) == {"star_neighbors": 24}
    for bad in (2, 0, "48", 4.5, None, True):
        with pytest.raises(ValueError, match="star_neighbors"):
            spcl(pts, star_neighbors=bad)
    # a star starts from n_neighbors: a smaller cap acts as n_neighbors. With the default 48,
    # n_neighbors=64 used to be refused ("star_neighbors ... must be >= 64, got 48")
    small, twelve = spcl(pts, star_neighbors=11), spcl(pts, star_neighbors=12)
    np.testing.assert_array_equal(small.areas, twelve.areas)
    assert small.params == twelve.params  # one operator, one record (and cache key)
    wide = spcl(pts, n_neighbors=64)
    assert wide.params["n_neighbors"] == 64 and np.all(wide.mass > 0)


@pytest.mark.parametrize("ratio, jitter", [(10, 0.0), (30, 0.0), (40, 0.0), (60, 0.0),
                                           (60, 1e-7), (100, 0.0)])
def test_star_reaches_as_far_as_its_frame_on_scan_lines(ratio, jitter):
    """Ten scan lines `ratio` x denser along than across: at 30 : 1 the next line is ~60
    points away, past the 48 a star may take. Capped there too, the stars saw one line each
    and the cloud kept 5.6 % of its area; the frame widens to see two dimensions, and the
    star may go as far. Frames capped at 96 neighbours failed from about 50 : 1 (at 60 : 1
    with 1e-7 of noise 15 % of the normals were right and 6 % of the area was kept; exact
    lines at 100 : 1 were refused as spanning no surface). And the lines are one surface:
    the coarse spacing measured only along them (a lower bound) left the kernel's floor too
    low to join them from about 30 : 1, ten lines made ten components."""
    from scipy.sparse.csgraph import connected_components

    lines, per = 10, 600
    across = np.linspace(0.0, 1.0, lines) * ratio / (per - 1) * (lines - 1)
    pts = np.c_[np.tile(np.linspace(0.0, 1.0, per), lines), np.repeat(across, per),
                np.zeros(lines * per)]
    pts += jitter * np.random.default_rng(0).standard_normal(pts.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scan-line widening of the kernel says so
        op = spcl(pts)
    area = across.max()
    assert 0.95 * area < op.mass.sum() < 1.01 * area
    assert np.all(np.abs(op.normals[:, 2]) > 0.99)
    assert op.params["coarse_spacing"] == pytest.approx(across[1], rel=1e-3)
    assert connected_components(op.stiffness, directed=False)[0] == 1


@pytest.mark.parametrize("cloud, ratio, seed, kwargs", [
    ("scan_lines", 30, 1, {}), ("scan_lines", 60, 2, {}),
    ("scan_lines", 20, 1, {"n_neighbors": 16}), ("grid", 0, 1, {}),
    ("grid", 0, 1, {"bandwidth": "local"})])
def test_the_operator_does_not_depend_on_the_row_order_on_lattices(cloud, ratio, seed, kwargs):
    """Neighbours at equal distance come in the order of their coordinates, not the
    KD-tree's traversal (which follows the row order), also where a tie straddles the last
    place of a neighbour table: on ten scan lines 30 : 1 a permuted copy had 3 masses 67 %
    apart and a stiffness entry 53 %; ordering within the rows alone left 60 : 1 at 67 % / 50 %
    and 20 : 1 with 16 neighbours at 20 % / 12 %; the local kernel's widths moved a grid's
    stiffness by 1.1 %."""
    if cloud == "scan_lines":
        across = np.linspace(0.0, 1.0, 10) * ratio / 599 * 9
        pts = np.c_[np.tile(np.linspace(0.0, 1.0, 600), 10), np.repeat(across, 600),
                    np.zeros(6000)]
    else:
        g = np.linspace(0.0, 1.0, 70)
        pts = np.c_[np.repeat(g, 70), np.tile(g, 70), np.zeros(4900)]
    perm = np.random.default_rng(seed).permutation(len(pts))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scan-line widening of the kernel says so
        a, b = spcl(pts, **kwargs), spcl(pts[perm], **kwargs)
    np.testing.assert_allclose(b.mass, a.mass[perm], rtol=1e-12, atol=0)
    moved = a.stiffness[perm][:, perm]
    assert abs(moved - b.stiffness).max() <= 1e-12 * abs(a.stiffness).max()


def test_a_wire_is_not_widened_by_its_own_length():
    """A 1-D cloud (a helix) has no cross direction: its rows are queried wider in vain, and
    the coarse spacing fell back to the 384th neighbour's distance, which widened the kernel
    and gave 775 entries per row (49 before the wider queries); the star of a frame that
    never saw two dimensions took all 384 neighbours too."""
    t = np.linspace(0.0, 4 * np.pi, 20_000)
    pts = np.c_[np.cos(t), np.sin(t), 0.1 * t]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate neighbourhoods and the widening say so
        op = spcl(pts)
    assert op.stiffness.nnz / len(pts) < 100
    from pcshape.operator.local import local_geometry

    assert local_geometry(pts, 12, max_star_neighbors=48).star_size.max() <= 48


def test_an_inconsistent_assembly_is_refused_naming_the_row(monkeypatch):
    """One CI run got a kernel matrix with an unwritten slot (a column index
    7885630733924069222) from a fill pass that kept fewer entries than its count pass; SciPy
    took it silently (and a product with it can crash). Both assemblies (the cell grid, the
    KD-tree fallback) now check each row's entries and the column indices."""
    from pcshape.operator import local
    from pcshape.operator.local import check_rows

    check_rows(np.array([3, 4, 1]), np.array([3, 4, 1]), np.array([0, 2, 1]), 3)
    with pytest.raises(RuntimeError, match=r"row 1 has 3 entries where its count pass found 4 "
                                           r"\(2 such row\(s\)\)"):
        check_rows(np.array([3, 3, 2]), np.array([3, 4, 1]), np.array([0]), 3)
    points = datasets.load("sphere", 400).points

    fill = local._grid_fill

    def garbage_fill(*args):  # the grid's fill, then one slot as the CI run had it
        fill(*args)
        args[-4][7] = 7885630733924069222 if args[-4].dtype == np.int64 else -5

    monkeypatch.setattr(local, "_grid_fill", garbage_fill)
    with pytest.raises(RuntimeError, match="entry 7 has the column index"):
        spcl(points)
    monkeypatch.undo()

    assemble = local._assemble

    def short_assemble(*args):  # the fallback's fill one entry short in row 5
        indptr, indices, data, deg, found, counts = assemble(*args)
        found = found.copy()
        found[5] -= 1
        return indptr, indices, data, deg, found, counts

    monkeypatch.setattr(local, "_assemble", short_assemble)
    far = np.vstack([points, [[1e9, 1e9, 1e9], [-1e9, -1e9, -1e9]]])  # no grid for these
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pcshape.PcshapeWarning)
        with pytest.raises(RuntimeError, match="row 5 has"):
            spcl(far)
