"""Slow accuracy checks of the SPCL (issue 2) on the armadillo: spurious localised modes, and
the HKS's agreement and noise robustness (convergence in n: test_operator_convergence.py).

The armadillo checks share one module fixture: 15,000 area samples of armadillo.obj in the
unit box, the SPCL's 300 eigenpairs on the clean cloud and on its p = 0.5 noisy copy,
robust_laplacian's 300 on the clean cloud, and 60 on the p = 1.0 copy (HKS at t = 0.1 only
needs the modes with λt ≲ 30; t = 0.001 uses all 300, as the paper's feature vectors do).
"""
from __future__ import annotations

import numpy as np
import pytest

import pcshape
from _meshgt import DATA, ground_truth_bench
from pcshape import PointCloud, eigensystem, spcl

ARMADILLO = DATA / "models" / "armadillo.obj"

pytestmark = pytest.mark.slow


def ipr(eig) -> np.ndarray:
    """Inverse participation ratio (Σ m)·Σ m φ⁴ of each mass-normalised mode: 1 for a
    constant, ~n for a mode on a single point."""
    m = eig.mass
    return m.sum() * (m[:, None] * eig.vectors ** 4).sum(axis=0)


def hks(eig, t: float) -> np.ndarray:
    return (np.exp(-eig.values * t)[None, :] * eig.vectors ** 2).sum(axis=1)


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


@pytest.fixture(scope="module")
def armadillo():
    if not ARMADILLO.exists():
        pytest.skip(f"shared data absent: {ARMADILLO}")
    cloud = pcshape.sample_mesh(ARMADILLO, 15_000, method="area", seed=0).cloud
    cloud = PointCloud(cloud.points).normalized()
    noisy05 = cloud.with_noise(0.5, seed=1)
    noisy10 = cloud.with_noise(1.0, seed=1)
    return {
        "points": cloud.points,
        "spcl": eigensystem(spcl(cloud), k=300),
        "robust": eigensystem(pcshape.laplacian(cloud, method="robust"), k=300),
        "spcl@0.5": eigensystem(spcl(noisy05), k=300),
        "spcl@1.0": eigensystem(spcl(noisy10), k=60),
    }


def test_armadillo_no_spurious_localised_modes(armadillo):
    r = ipr(armadillo["spcl"])
    print(f"IPR of the first 300 modes: max {r.max():.1f}, >50: {(r > 50).sum()}; "
          f"robust_laplacian max {ipr(armadillo['robust']).max():.1f}")
    assert r.max() <= 50


def test_armadillo_hks_fine_scale_agrees_with_robust_laplacian(armadillo):
    """Issue 2: ≥ 0.9. 0.914 with stars widened to 48 neighbours at most (0.898 with 96: the 59
    stars that needed more lie at folds and tips, areas up to 7 × the median; docs/operator.md,
    "How far a star may reach"); 0.63 before the slope cut."""
    c = pearson(hks(armadillo["spcl"], 0.001), hks(armadillo["robust"], 0.001))
    print(f"HKS t=0.001 Pearson spcl vs robust: {c:.3f}")
    assert c >= 0.9


def test_armadillo_hks_fine_scale_near_the_surfaces_own(armadillo):
    """The reference neither point-cloud operator sees: the mesh's own intrinsic-Delaunay
    cotangent Laplacian on its 43,243 vertices, eigenvectors interpolated barycentrically
    to the samples (benchmarks/hks_ground_truth.py, docs/operator.md). At t = 0.001 the
    SPCL's HKS correlates 0.882 with it (0.875 with stars of up to 96 neighbours) and
    robust_laplacian's 0.892 (0.864 before the adapter centred the points: the library's
    result depends on where the origin lies). On the armadillo's samplings 1 and 2
    robust_laplacian reaches 0.924 / 0.935 (the SPCL 0.884 / 0.886) and it is the closer of
    the two on most held-out clouds of ``hks_ground_truth.py --held-out``."""
    pytest.importorskip("robust_laplacian")
    pytest.importorskip("trimesh")
    bench = ground_truth_bench()
    cloud, values, phi, _ = bench.mesh_reference(ARMADILLO, 15_000, 300)
    np.testing.assert_allclose(cloud.points, armadillo["points"], atol=1e-12)
    truth = bench.hks(values, phi, 0.001, 300)
    ours = pearson(hks(armadillo["spcl"], 0.001), truth)
    theirs = pearson(hks(armadillo["robust"], 0.001), truth)
    print(f"HKS t=0.001 Pearson with the mesh's own: spcl {ours:.3f}, robust_laplacian {theirs:.3f}")
    assert ours >= 0.85


def test_armadillo_hks_fine_scale_survives_noise(armadillo):
    c = pearson(hks(armadillo["spcl"], 0.001), hks(armadillo["spcl@0.5"], 0.001))
    print(f"HKS t=0.001 Pearson clean vs p=0.5: {c:.3f}")
    assert c >= 0.9


@pytest.mark.parametrize("noise_seed", [2, 3, 4])
def test_armadillo_hks_fine_scale_survives_other_noise_copies(armadillo, noise_seed):
    """The same check on three more p = 0.5 copies. Before the rate floor (min_rate),
    copy 2 gave 0.817: one claw-tip point at 0.19 x the median rate spiked to z = 62
    (docs/operator.md, "Under-resolved tips")."""
    cloud = PointCloud(armadillo["points"]).with_noise(0.5, seed=noise_seed)
    c = pearson(hks(armadillo["spcl"], 0.001), hks(eigensystem(spcl(cloud), k=300), 0.001))
    print(f"HKS t=0.001 Pearson clean vs p=0.5 (noise seed {noise_seed}): {c:.3f}")
    assert c >= 0.9


@pytest.mark.parametrize("noisy, bound", [("spcl@0.5", 0.95), ("spcl@1.0", 0.9)])
def test_armadillo_hks_noise_robustness(armadillo, noisy, bound):
    c = pearson(hks(armadillo["spcl"], 0.1), hks(armadillo[noisy], 0.1))
    print(f"HKS t=0.1 Pearson clean vs {noisy}: {c:.3f}")
    assert c >= bound
