"""Slow convergence checks of the SPCL (issue 2): the sphere's eigenvalue error falls as n grows,
and the armadillo's low eigenvalues approach its mesh's.

Apart from test_operator_accuracy.py (whose module fixture solves four armadillo clouds) so
that the two files, each minutes long, can run on different workers (README: ``-n auto
--dist loadfile``).
"""
from __future__ import annotations

import numpy as np
import pytest

from _meshgt import DATA, ground_truth_bench
from pcshape import eigensystem, spcl

ARMADILLO = DATA / "models" / "armadillo.obj"
TRUTH = np.concatenate([[l * (l + 1)] * (2 * l + 1) for l in range(1, 6)])

pytestmark = pytest.mark.slow


def random_sphere(n: int, seed: int = 0) -> np.ndarray:
    x = np.random.default_rng(seed).normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_sphere_error_falls_as_n_grows():
    errs = []
    for n in (2_000, 10_000, 50_000):
        vals = eigensystem(spcl(random_sphere(n)), k=36).values[1:]
        errs.append(float(np.mean(np.abs(vals - TRUTH) / TRUTH)))
    print("mean relative error at n = 2k, 10k, 50k:", errs)
    assert errs[0] > errs[1] > errs[2]


def test_armadillo_low_eigenvalues_converge_to_the_surfaces():
    """The SPCL's low eigenvalues on the armadillo approach the mesh's own (cotangent
    Laplacian on its 43,243 vertices) as the sampling grows: the mean |λ_j/λ_j^mesh - 1|
    over j = 1..20 is 6.3 % at 15,000 samples and 2.8 % at 50,000 (docs/operator.md)."""
    pytest.importorskip("robust_laplacian")
    pytest.importorskip("trimesh")
    if not ARMADILLO.exists():
        pytest.skip(f"shared data absent: {ARMADILLO}")
    bench = ground_truth_bench()
    errors = []
    for n in (15_000, 50_000):
        cloud, mesh_values, _, _ = bench.mesh_reference(ARMADILLO, n, 21)
        values = eigensystem(spcl(cloud), k=21).values
        errors.append(float(np.mean(np.abs(values[1:] / mesh_values[1:] - 1.0))))
    print("mean |λ_j/λ_j^mesh - 1|, j = 1..20, at 15k / 50k samples:", errors)
    assert errors[1] < errors[0] and errors[1] < 0.04
