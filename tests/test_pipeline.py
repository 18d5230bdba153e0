"""``pcshape.segment``: the one-call pipeline, its defaults, reuse of stages, other methods."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import pcshape
from pcshape import datasets
from pcshape.evaluate import rand_index_error
from pcshape.segmentation.pipeline import T_FACTOR, default_t


@pytest.fixture(scope="module")
def prepared():
    cloud = datasets.torus(1200, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        op = pcshape.laplacian(cloud)
        eig = pcshape.eigensystem(op, 30)
    return cloud, op, eig


def test_segment_end_to_end_from_an_array():
    pts = datasets.fused_spheres(800, seed=2).points
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg = pcshape.segment(pts, n_segments=3, k=20)
    assert isinstance(seg, pcshape.Segmentation)
    assert seg.n_segments == 3 and len(seg.labels) == len(pts)
    assert seg.method == "persistence" and seg.params["k"] == 20
    assert seg.params["operator"] == "spcl" and seg.params["t"] > 0


def test_default_t_is_relative_to_lambda_1(prepared):
    cloud, op, eig = prepared
    seg = pcshape.segment(cloud, op=op, eig=eig, n_segments=4)
    lam1 = eig.values[eig.values > 1e-8 * eig.values.max()].min()
    assert seg.params["t"] == pytest.approx(T_FACTOR / lam1)
    assert default_t(eig, 2.0) == pytest.approx(2.0 / lam1)
    nz = np.sort(eig.values[eig.values > 1e-8 * eig.values.max()])
    assert default_t(eig, 0.7, modes=20) == pytest.approx(0.7 / np.median(nz[:20]))
    assert default_t(eig, 0.7, modes=500) == pytest.approx(0.7 / np.median(nz))
    with pytest.raises(ValueError, match="modes"):
        default_t(eig, 0.7, modes=0)


def test_reuse_gives_the_same_segmentation(prepared):
    cloud, op, eig = prepared
    a = pcshape.segment(cloud, op=op, eig=eig, n_segments=5)
    b = pcshape.segment(cloud, op=op, eig=eig, tau=a.params["tau"])
    assert np.array_equal(a.labels, b.labels)
    f = pcshape.hks(eig, a.params["t"])
    c = pcshape.persistence_segmentation(op, f, n_segments=5)
    assert np.array_equal(a.labels, c.labels)


def test_types_and_auto(prepared):
    cloud, op, eig = prepared
    seg = pcshape.segment(cloud, op=op, eig=eig, types="auto")
    assert seg.params["auto"] and seg.n_segments >= 1
    ty = seg.params["types"]
    assert 1 <= ty.n_types <= seg.n_segments and len(ty.point_types) == len(cloud)


def test_bad_method(prepared):
    cloud, op, eig = prepared
    with pytest.raises(ValueError, match="method"):
        pcshape.segment(cloud, method="watershed", op=op, eig=eig)


def test_heatwalk_plugs_in(prepared):
    cloud, op, eig = prepared
    seg = pcshape.segment(cloud, method="heatwalk", op=op, eig=eig)
    assert isinstance(seg, pcshape.Segmentation) and len(seg.labels) == len(cloud)
    assert seg.params["t"] == pytest.approx(default_t(eig))


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["fused_spheres"])
def test_stable_under_noise(shape):
    # the same points with σ = 0.5 ε Gaussian noise: same count, Rand index >= 0.9.
    # (ball_and_cube: only at 8000 points, test below; mechanical_part does not meet it:
    # see docs/segmentation.md)
    clean = getattr(datasets, shape)(3000, seed=0)
    noisy = clean.with_noise(0.5, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = pcshape.segment(clean, k=60)
        b = pcshape.segment(noisy, k=60)
    assert a.n_segments == b.n_segments
    assert 1 - rand_index_error(a.labels, b.labels) >= 0.9


@pytest.mark.slow
def test_ball_and_cube_count_stable_under_noise():
    # the check at the dataset's default size and pcshape.segment's defaults (k = 300,
    # automatic count): one segment per cube corner plus the ball, clean and with σ = 0.5 ε
    # noise on the same points. At 3000 points maxima on the cube's edges live as long as the
    # ball's and the count is not stable (docs/segmentation.md, Known limitations)
    clean = datasets.ball_and_cube(8000, seed=0)
    noisy = clean.with_noise(0.5, seed=1)
    corners = np.array([[x, y, z] for x in (-.5, .5) for y in (-.5, .5) for z in (-.5, .5)])
    segs = []
    for cloud in (clean, noisy):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            seg = pcshape.segment(cloud)
        part = clean.fields["part"][seg.peak]
        assert (part == 1).sum() == 1  # one segment peaks on the ball
        d = np.linalg.norm(cloud.points[seg.peak[part == 0]][:, None] - corners[None], axis=2)
        assert sorted(d.argmin(axis=1).tolist()) == list(range(8)) and d.min(axis=1).max() < 0.1
        segs.append(seg)
    a, b = segs
    assert a.n_segments == b.n_segments == 9
    assert 1 - rand_index_error(a.labels, b.labels) >= 0.9


def test_segment_with_the_fast_eigensystem():
    cloud = datasets.fused_spheres(600, seed=4)
    seg = pcshape.segment(cloud, n_segments=4, k=15, eigen="fast")
    assert seg.n_segments == 4 and len(seg.labels) == len(cloud.points)


def test_segment_refuses_options_its_method_ignores():
    cloud = pcshape.datasets.load("torus", n=400, seed=0)
    with pytest.raises(ValueError, match="not to the heat walk"):
        pcshape.segment(cloud, method="heatwalk", n_segments=3, k=20)
    with pytest.raises(ValueError, match="not to curvature"):
        pcshape.segment(cloud, method="curvature", tau=0.1)


@pytest.mark.parametrize("method, kwargs, name", [
    # each ran silently ignoring the argument (same labels, params["k"] None), while tau and
    # t were refused there and the CLI refuses --nu / -k / --fast in the same cases
    ("curvature", dict(nu=3), "nu"),
    ("curvature", dict(neighbors="knn"), "neighbors"),
    ("curvature", dict(k=7), "k"),
    ("curvature", dict(eigen="fast"), "eigen"),
    ("curvature", dict(eig="EIG"), "eig"),
    ("heatwalk", dict(nu=6, eig="EIG"), "nu"),
    ("heatwalk", dict(neighbors="knn", eig="EIG"), "neighbors"),
])
def test_segment_refuses_arguments_its_method_does_not_use(prepared, method, kwargs, name):
    cloud, op, eig = prepared
    kwargs = {key: eig if value == "EIG" else value for key, value in kwargs.items()}
    with pytest.raises(ValueError, match=rf"^{name} \(.*\) does not apply to method='{method}'"):
        pcshape.segment(cloud, method=method, op=op, **kwargs)


def test_segment_refuses_eigen_where_no_eigensystem_is_solved(prepared):
    cloud, op, eig = prepared
    with pytest.raises(ValueError, match="eigen='fast' does not apply when eig is given"):
        pcshape.segment(cloud, op=op, eig=eig, eigen="fast", n_segments=3)
    with pytest.raises(ValueError, match="eigen='fast' does not apply to the heat walk with "
                                         "decimate"):
        pcshape.segment(cloud, method="heatwalk", op=op, eigen="fast", decimate=300)


def test_segment_accepts_the_arguments_its_method_uses_and_defaults(prepared):
    cloud, op, eig = prepared
    # an argument at its default is the same run as one left out (k: DEFAULT_K, 300)
    cube = datasets.cube(600, seed=0)
    a = pcshape.segment(cube, method="curvature")
    b = pcshape.segment(cube, method="curvature", k=300, nu=10, neighbors="spcl",
                        eigen="exact", eig=None)
    assert np.array_equal(a.labels, b.labels)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        seg = pcshape.segment(cloud, op=op, eig=eig, nu=6, neighbors="knn", n_segments=3)
    assert seg.n_segments == 3


@pytest.mark.parametrize("method", ["persistence", "heatwalk"])
@pytest.mark.parametrize("k", [20, 40, 300])
def test_segment_refuses_a_k_that_eig_contradicts(prepared, monkeypatch, method, k):
    # k=20 with a 30-pair eig ran on all 30 (persistence and heat walk alike), while eigen=
    # with eig was refused; k=300 (the default's value) too, as it was indistinguishable
    import pcshape.signatures

    cloud, op, eig = prepared

    def no_hks(*args, **kw):  # refused before anything is computed from eig
        raise AssertionError("the HKS was computed before k was checked")

    monkeypatch.setattr(pcshape.signatures, "hks", no_hks)
    fix = (rf"eig\.truncated\({k}\)" if k < 30 else rf"pcshape\.eigensystem\(op, {k}\)")
    with pytest.raises(ValueError, match=rf"^k={k} eigenpairs asked, but eig has 30: .*"
                                         rf"leave k out, or pass eig={fix}"):
        pcshape.segment(cloud, method=method, op=op, eig=eig, k=k)


def test_segment_takes_a_k_that_eig_matches():
    # eig.k itself, or a k above the cloud's size, which eigensystem clamps to eig.k: the run
    # is the one segment(k=...) without eig gives
    cloud = datasets.fibonacci_sphere(60)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        op = pcshape.laplacian(cloud)
        eig = pcshape.eigensystem(op, 60)
        alone = pcshape.segment(cloud, op=op, k=100, n_segments=2)
        for k in (60, 100, np.int64(60)):
            seg = pcshape.segment(cloud, op=op, eig=eig, k=k, n_segments=2)
            assert seg.params["k"] == 60
            np.testing.assert_array_equal(seg.labels, alone.labels)
        assert pcshape.segment(cloud, op=op, eig=eig.truncated(20),
                               n_segments=2).params["k"] == 20


def test_subpackages_are_attributes_after_a_plain_import():
    """The docs write pcshape.solvers.cholmod_blas(), pcshape.io.supported_extensions(), ..."""
    import subprocess
    import sys

    code = ("import pcshape; pcshape.solvers.cholmod_blas; pcshape.io.supported_extensions; "
            "pcshape.memory.parse_budget; pcshape.graph.neighbor_graph\n"
            "try:\n    pcshape.no_such_thing\nexcept AttributeError:\n    print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


def test_curvature_refuses_a_diffusion_time(prepared):
    cloud, op, _ = prepared
    with pytest.raises(ValueError, match="not to curvature"):
        pcshape.segment(cloud, method="curvature", t=0.1, op=op)


# ----------------------------------------------------------------- argument checks
def test_segment_refuses_an_operator_name_its_op_contradicts(prepared):
    """op= an SPCL with operator="robust" ran on the SPCL and said nothing."""
    cloud, op, eig = prepared[:3]
    with pytest.raises(ValueError, match=r"operator='robust' but op is a 'spcl' operator"):
        pcshape.segment(cloud, op=op, eig=eig, operator="robust")
    seg = pcshape.segment(cloud, op=op, eig=eig, operator=op.method)  # the same: accepted
    assert seg.params["operator"] == "spcl"
    # naming the default explicitly is checked too (it was taken for "not given")
    robust_like = dataclasses.replace(op, method="robust")
    with pytest.raises(ValueError, match=r"operator='spcl' but op is a 'robust' operator"):
        pcshape.segment(cloud, op=robust_like, eig=eig, operator="spcl")
    assert pcshape.segment(cloud, op=robust_like, eig=eig).params["operator"] == "robust"


@pytest.mark.parametrize("kwargs, error, message", [
    # coerced to 0.1 / run as 1.0 / died in float(): now refused before the operator is built
    (dict(t="0.1"), ValueError, r"t \(the HKS's diffusion time\) must be a positive number"),
    (dict(t=True), ValueError, r"t \(the HKS's diffusion time\) must be a positive number"),
    (dict(t=[0.1]), ValueError, r"t \(the HKS's diffusion time\) must be a positive number"),
    (dict(t=1j), ValueError, r"t \(the HKS's diffusion time\) must be a positive number"),
    (dict(t={}), ValueError, r"t \(the HKS's diffusion time\) must be a positive number"),
    (dict(t=-1.0), ValueError, r"t \(the HKS's diffusion time\) must be finite and > 0"),
    (dict(t=float("nan")), ValueError, r"t \(the HKS's diffusion time\) must be finite"),
    (dict(k="20"), ValueError, r"k \(the number of eigenpairs\) must be an integer"),
    (dict(types="many"), ValueError, "types must be an integer or 'auto'"),
    (dict(types=2.5), ValueError, r"types \(the number of segment types\) must be an integer"),
    # a typo died in persistence_segmentation, after the eigensystem had been solved
    (dict(n_segment=5), TypeError, r"segment\(method='persistence'\) got unknown option\(s\) "
                                   r"'n_segment'; besides segment's own it takes: rule, graph"),
    (dict(max_iter=10), TypeError, r"unknown option\(s\) 'max_iter'"),
    (dict(method="heatwalk", rule="peaks"), TypeError,
     r"segment\(method='heatwalk'\) got unknown option\(s\) 'rule'"),
    (dict(method="curvature", nope=1), TypeError,
     r"segment\(method='curvature'\) got unknown option\(s\) 'nope'"),
    (dict(operator="robst"), ValueError, r"unknown Laplacian method operator='robst'"),
])
def test_segment_names_a_bad_argument_before_computing(kwargs, error, message, monkeypatch):
    import pcshape.operator

    def no_operator(*args, **kw):  # the check must come first: nothing is computed
        raise AssertionError("the operator was built before the arguments were checked")

    monkeypatch.setattr(pcshape.operator, "laplacian", no_operator)
    with pytest.raises(error, match=message):
        pcshape.segment(datasets.torus(300, seed=0), **kwargs)


def test_segment_takes_numpy_scalars(prepared):
    cloud, op, eig = prepared
    a = pcshape.segment(cloud, op=op, eig=eig, n_segments=4, t=np.float32(0.05),
                        types=np.int64(2), k=np.int64(30))
    b = pcshape.segment(cloud, op=op, eig=eig, n_segments=4, t=float(np.float32(0.05)),
                        types=2, k=30)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.params["types"].n_types == 2 and isinstance(a.params["t"], float)


def test_remove_small_segments_keeps_the_heat_walk_params_true(prepared):
    """torus(1200), 30 pairs: 21 segments, the dissipator 20. After the removal its id and
    n_accumulators used to stay 20 (out of range), and the stored types kept 21 entries."""
    cloud, op, eig = prepared
    seg = pcshape.segment(cloud, method="heatwalk", op=op, eig=eig, types="auto")
    d = seg.params["dissipator"]
    assert d == seg.n_segments - 1 and seg.params["types_requested"] == "auto"
    keep, clean = pcshape.remove_small_segments(seg)
    assert clean.n_segments < seg.n_segments
    new = clean.params["dissipator"]
    assert new == clean.n_segments - 1 and clean.params["n_accumulators"] == new
    assert (clean.labels[seg.labels == d] == new).all()
    ty = clean.params["types"]
    assert len(ty.segment_types) == clean.n_segments and (ty.point_types[~keep] == -1).all()
    # the dissipator dropped (a threshold just above its size): None, and said so
    assert seg.sizes[d] < seg.sizes.max()
    keep, clean = pcshape.remove_small_segments(seg, (seg.sizes[d] + 0.5) / len(cloud))
    assert (clean.labels[seg.labels == d] == -1).all()
    assert clean.params["dissipator"] is None and clean.params["dissipator_removed"]
    assert clean.params["n_accumulators"] == clean.n_segments


def test_more_types_than_segments_is_clamped_with_a_warning(prepared):
    """segment(types=50) on 3 segments raised ValueError after the eigensystem and the
    segmentation were done, where `pcshape segment --types 50` warned and used 3."""
    cloud, op, eig = prepared
    with pytest.warns(pcshape.PcshapeWarning, match="50 types asked of 3 segments; using 3") as rec:
        seg = pcshape.segment(cloud, op=op, eig=eig, n_segments=3, types=50)
    assert rec[0].filename == __file__  # it points at the call
    assert seg.params["types"].n_types == 3 and seg.params["types_requested"] == 50
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a count that fits: no warning
        assert pcshape.segment(cloud, op=op, eig=eig, n_segments=3,
                               types=2).params["types"].n_types == 2


def test_segment_records_the_operators_own_settings():
    """``params["operator"]`` names the builder; an operator built with other settings than
    its defaults (op=spcl(cloud, star_neighbors=96)) now says which, as the descriptors do."""
    import warnings

    import pcshape
    from pcshape import datasets

    cloud = datasets.load("fused_spheres", n=1500, seed=0).normalized()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pcshape.PcshapeWarning)
        plain = pcshape.segment(cloud, k=40)
        other = pcshape.segment(cloud, op=pcshape.spcl(cloud, star_neighbors=96), k=40)
    assert "operator_settings" not in plain.params
    assert other.params["operator"] == "spcl"
    assert other.params["operator_settings"] == {"star_neighbors": 96}
