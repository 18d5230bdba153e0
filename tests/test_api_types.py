"""What the public functions accept and say, as a user's script meets them (integration audit,
session 20): the kind of ``eig`` they need, bytes paths, the check of HKS times, ShapeDNA's
clamped ``k``, and the datasets' sizes."""
from __future__ import annotations

import inspect
import os
import warnings

import numpy as np
import pytest

import pcshape
from pcshape import datasets
from pcshape.io import check_file, write_cloud
from pcshape.signatures import check_times


@pytest.fixture(scope="module")
def sphere30():
    op = pcshape.laplacian(datasets.load("sphere", n=500, seed=0))
    return op, pcshape.eigensystem(op, 30)


def _recorded(call):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = call()
    return out, [w for w in caught if issubclass(w.category, pcshape.PcshapeWarning)]


def test_heat_walk_and_shapedna_name_a_mapping_given_as_eig(sphere30, tmp_path):
    """A dict or np.load's NpzFile has .values (a method), which passed the duck-typed check
    and died in "float() argument must be a string or a real number, not 'method'"; a str
    or an int given to heat_walk was a ValueError where every other function raises a
    TypeError."""
    _, eig = sphere30
    np.savez(tmp_path / "e.npz", values=eig.values, vectors=eig.vectors, mass=eig.mass)
    as_dict = {"values": eig.values, "vectors": eig.vectors, "mass": eig.mass}
    with np.load(tmp_path / "e.npz") as npz:
        for wrong, name in ((npz, "NpzFile"), (as_dict, "dict"), ("e.npz", "str"), (3, "int")):
            for call, caller in ((lambda e: pcshape.heat_walk(e, None), "heat_walk"),
                                 (lambda e: pcshape.shapedna(e), "shapedna")):
                with pytest.raises(TypeError, match=f"^{caller}: eig must be an Eigensystem "
                                   rf"\(pcshape.eigensystem\(op\)\), got {name}$"):
                    call(wrong)


def test_read_and_write_take_bytes_paths(tmp_path):
    """b"pc.ply" was "unknown file extension b'.ply'" (a bytes extension against str keys)."""
    cloud = datasets.load("sphere", n=200, seed=0)
    for ext in ("ply", "xyz", "npy"):
        path = os.fsencode(tmp_path / f"pc.{ext}")
        write_cloud(path, cloud)
        back = pcshape.read(path)
        assert np.array_equal(back.points, cloud.points) or np.allclose(back.points,
                                                                        cloud.points)
        assert back.source == os.fsdecode(path)
    cloud.write(os.fsencode(tmp_path / "method.ply"))
    assert len(pcshape.read(os.fsencode(tmp_path / "method.ply"))) == 200
    assert check_file(os.fsencode(tmp_path / "pc.ply")) == str(tmp_path / "pc.ply")
    off = tmp_path / "tet.off"
    off.write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n"
                   "3 1 2 3\n")
    mesh = pcshape.read_mesh(os.fsencode(off))
    assert mesh.vertices.shape == (4, 3) and mesh.source == str(off)
    assert len(pcshape.sample_mesh(os.fsencode(off), 50, seed=0).cloud) == 50
    with pytest.raises(pcshape.InputError, match="no such file"):
        pcshape.read(os.fsencode(tmp_path / "missing.ply"))


def test_hks_warns_once_for_times_the_eigensystem_cannot_show(sphere30):
    """hks(eig30, 1e-6) returned a truncated signature in silence, where segment(t=) and
    `pcshape hks -t` warned (check_times)."""
    _, eig = sphere30
    h, caught = _recorded(lambda: pcshape.hks(eig, 1e-6))
    assert len(caught) == 1
    assert str(caught[0].message).startswith("hks: t = 1e-06 is finer than 30 eigenpairs "
                                             "resolve")
    assert caught[0].filename == __file__  # the user's line
    # several bad times: still one warning per call, naming 3 of them
    _, caught = _recorded(lambda: pcshape.hks(eig, [1e-6, 1e-5, 1e-4, 1e-3, 0.5, 1e4]))
    assert len(caught) == 1 and "(and 2 more times)" in str(caught[0].message)
    assert str(caught[0].message).count("t = ") == 3
    # ten thousand times cost three messages (check_times' tests run vectorised)
    _, caught = _recorded(lambda: pcshape.hks(eig, np.zeros(10**4)))
    assert len(caught) == 1 and str(caught[0].message).count("t = 0 ") == 1
    # the times check_times passes, and hks_times' range, are quiet; check=False is quiet
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_times(eig, 0.5) == []
        pcshape.hks(eig, 0.5)
        pcshape.hks(eig, pcshape.hks_times(eig, 15))
        quiet = pcshape.hks(eig, 1e-6, check=False)
    assert np.array_equal(quiet, h)
    with pytest.raises(TypeError, match="check must be True or False"):
        pcshape.hks(eig, 0.5, check="no")


def test_segment_checks_its_times_once(sphere30):
    """segment checks a given t with check_times and then computes hks(eig, t): one warning,
    not two; its default t (0.1/λ_1, truncated by 30 pairs: e^(-t·λ_k) = 0.32) is its own
    choice, not checked again (`pcshape segment -k 10` printed "hks: t = 0.0134 is finer
    than 10 eigenpairs resolve" naming pipeline.py)."""
    op, eig = sphere30
    _, caught = _recorded(lambda: pcshape.segment(op.points, op=op, eig=eig, t=1e-6))
    assert len(caught) == 1 and caught[0].filename == __file__
    assert not str(caught[0].message).startswith("hks:")
    t = pcshape.segmentation.pipeline.default_t(eig)
    messages, _ = _recorded(lambda: check_times(eig, t))
    assert messages and "truncated" in messages[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pcshape.segment(op.points, op=op, eig=eig)


def test_internal_callers_of_the_hks_choose_their_times_quietly(sphere30):
    """The descriptors fix their times on the unit-size spectrum for every shape alike: a
    30-pair eigensystem does not resolve feature_vector's t = 0.001 nor hks_histogram's
    t_min, and that is by design, not news for each shape."""
    op, eig = sphere30
    messages, _ = _recorded(lambda: check_times(eig, 1e-3))
    assert messages and "truncated" in messages[0]  # what hks(eig, 0.001) itself would say
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pcshape.feature_vector(eig, op)
        pcshape.hks_histogram(eig, op)
        pcshape.hks_histogram(eig)


def test_shapedna_warns_when_it_clamps_k(sphere30):
    """gps(eig30, 30) warned that 29 non-zero modes were there; shapedna(eig30, k=50) gave
    29 values in silence."""
    _, eig = sphere30
    dna, caught = _recorded(lambda: pcshape.shapedna(eig, k=50))
    assert len(dna.values) == 29 and dna.params["k"] == 29
    assert len(caught) == 1 and caught[0].filename == __file__
    assert str(caught[0].message) == ("shapedna: k=50 non-zero eigenvalues asked of an "
                                      "eigensystem with 29; using 29 (compute more "
                                      "eigenpairs for more)")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(pcshape.shapedna(eig, k=29).values) == 29


def test_datasets_docstring_names_the_generators_that_take_m():
    """The module docstring said every generator is f(n=..., seed=0, ...), but
    square_grid(400) gives 160,000 points: its first argument is the side m."""
    for name in datasets.names():
        first = next(iter(inspect.signature(getattr(datasets, name)).parameters))
        if first != "n":
            assert f"``{name}({first}=" in datasets.__doc__, name
    assert len(datasets.square_grid(4)) == 16 and len(datasets.load("square_grid", n=16)) == 16


def test_pcshape_hks_warns_once_for_a_time_it_cannot_show(tmp_path, capsys):
    """`pcshape hks -t` checks its times (check_times) before computing them: the checked
    hks would have said it a second time."""
    from pcshape.cli import main

    path = tmp_path / "sphere.npy"
    np.save(path, datasets.load("sphere", 500).points)
    assert main(["hks", str(path), "-k", "20", "-t", "1e-6", "-o", str(tmp_path / "h.ply")]) == 0
    err = capsys.readouterr().err
    assert err.count("is finer than") == 1, err


def test_more_public_functions_name_a_mapping_given_as_eig(tmp_path):
    """default_t and plot_spectrum died in float() ("not 'method'") on a dict or np.load's
    NpzFile; Eigensystem.load(None) in os.stat ("path should be string, bytes, ...")."""
    from pcshape.plot import plot_spectrum
    from pcshape.segmentation.pipeline import default_t

    np.savez(tmp_path / "e.npz", values=np.arange(3.0))
    with np.load(tmp_path / "e.npz") as npz:
        for fn in (default_t, plot_spectrum):
            for bad in ({"values": np.arange(3.0)}, npz):
                with pytest.raises(TypeError, match=f"{fn.__name__}: eig must be an Eigensystem"):
                    fn(bad)
    for bad in (None, {}, 3):
        with pytest.raises(TypeError, match="Eigensystem.load: path must be a file path"):
            pcshape.Eigensystem.load(bad)


def test_read_hands_its_arrays_over_without_a_second_copy(tmp_path, monkeypatch):
    """pcshape.read's PointCloud copied the arrays check_points had just made (peak +24.8 MiB
    on a 1,000,000-point PLY): the cloud's points are check_points' array itself."""
    import pcshape.io as io_module

    path = tmp_path / "c.ply"
    pcshape.PointCloud(datasets.load("sphere", 300).points).write(path)
    made = {}
    original = io_module.check_points

    def spy(*args, **kwargs):
        made["points"], kept = original(*args, **kwargs)
        return made["points"], kept

    monkeypatch.setattr(io_module, "check_points", spy)
    assert pcshape.read(path).points is made["points"]
