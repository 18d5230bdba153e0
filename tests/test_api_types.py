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


def test_datasets_docstring_names_the_generators_that_take_m():
    """The module docstring said every generator is f(n=..., seed=0, ...), but
    square_grid(400) gives 160,000 points: its first argument is the side m."""
    for name in datasets.names():
        first = next(iter(inspect.signature(getattr(datasets, name)).parameters))
        if first != "n":
            assert f"``{name}({first}=" in datasets.__doc__, name
    assert len(datasets.square_grid(4)) == 16 and len(datasets.load("square_grid", n=16)) == 16
