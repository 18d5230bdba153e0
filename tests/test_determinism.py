"""Determinism (issue 8): the same input, parameters and seed give bit-identical signatures
and labels — across processes (the CLI run twice) and within one process (the API twice).
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def cli(*argv) -> None:
    r = subprocess.run([sys.executable, "-m", "pcshape", *map(str, argv)], capture_output=True,
                       text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr


@pytest.fixture(scope="module")
def cloud_file(tmp_path_factory) -> Path:
    from pcshape import datasets

    path = tmp_path_factory.mktemp("det") / "torus.npy"
    np.save(path, datasets.load("torus", n=800, seed=3).points)
    return path


def test_hks_cli_twice_gives_identical_bytes(cloud_file, tmp_path):
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    cli("hks", cloud_file, "-k", "20", "--times", "4", "-o", a, "-q")
    cli("hks", cloud_file, "-k", "20", "--times", "4", "-o", b, "-q")
    assert a.read_bytes() == b.read_bytes()


def test_segment_cli_twice_gives_identical_bytes(cloud_file, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        cli("segment", cloud_file, "-k", "20", "--types", "auto", "-o", out, "-q")
    names = sorted(p.name for p in a.iterdir())
    assert "labels.txt" in names and names == sorted(p.name for p in b.iterdir())
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.mark.slow
def test_example_twice_gives_identical_results(tmp_path):
    """The whole pipeline, segmentation included (labels.txt, segmented.ply, segments.json)."""
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        cli("example", "-o", out, "-n", "800", "-k", "24", "-q")
    names = sorted(p.name for p in a.iterdir())
    assert {"hks.ply", "eigenvalues.txt", "labels.txt", "segmented.ply", "segments.json"} <= set(names)
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_api_twice_in_one_process_is_bit_identical(cloud_file):
    """Within one process too: no state (an ARPACK seed, a cache) leaks between calls."""
    from pcshape import eigensystem, hks, persistence_segmentation, spcl

    pts = np.load(cloud_file)
    runs = []
    for _ in range(2):
        op = spcl(pts)
        eig = eigensystem(op, k=20)
        h = hks(eig, [0.01, 0.1])
        seg = persistence_segmentation(op, h[:, 1])
        runs.append((op.stiffness.data.copy(), eig.values, eig.vectors, h, seg.labels))
    for first, second in zip(*runs):
        assert np.array_equal(first, second)
