"""Command-line runs on the small clouds the degenerate-input audit (session 13) broke."""
from __future__ import annotations

import numpy as np

from pcshape import datasets
from pcshape.io import read

from _clihelp import run_cli


def test_curvature_segment_of_a_sparse_cloud(tmp_path, capsys):
    # was rc 1, "pcshape: error: IndexError: index 0 is out of bounds for axis 0 with size 0"
    path = tmp_path / "torus200.xyz"
    np.savetxt(path, datasets.torus(200, seed=1).points)
    rc, _, err = run_cli(["segment", "--method", "curvature", "-q", "-o", tmp_path / "out", path],
                         capsys)
    assert rc == 0, err
    labels = np.loadtxt(tmp_path / "out" / "labels.txt")
    assert len(labels) == 200 and (labels == 0).all()


def test_hks_with_one_nonzero_eigenvalue_writes_one_column(tmp_path, capsys):
    # k = 2: 15 equal times, written as 15 equal columns hks_t1.01, hks_t1.0057..., ..._14
    path = tmp_path / "sphere.xyz"
    np.savetxt(path, datasets.sphere(300, seed=0).points)
    out = tmp_path / "k2.ply"
    rc, _, err = run_cli(["hks", "-q", "-k", "2", "-o", out, path], capsys)
    assert rc == 0, err
    assert "returning 1 time instead of 15" in err
    fields = [name for name in read(out).fields if name.startswith("hks_t")]
    assert len(fields) == 1
