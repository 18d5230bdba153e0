"""The SPCL (global and local bandwidth) and robust_laplacian on unevenly sampled spheres.

Prints the first eigenvalues and the mean / max relative error of the first 15 non-zero
eigenvalues against l(l+1) (unit sphere), on 10,000 points, for four samplings:

- ``even``: uniform random points;
- ``4:1``: 80 % of the points on the upper half, 20 % on the lower (a 4 : 1 density step);
- ``exp20:1``: density ∝ exp(1.5 z), a smooth gradient of e³ ≈ 20 : 1 pole to pole;
- ``fib``: the Fibonacci spiral, an even (near-lattice) control;

and three operators: ``spcl`` (``bandwidth="global"``, the default and the paper's one t),
``spcl-loc`` (``bandwidth="local"``, t_ij = t·ρ_iρ_j) and ``robust``. The last columns are
Σ A/3 / 4π (the areas) and the local bandwidth's ρ range. See docs/operator.md ("Uneven
sampling"). About 20 s on 2 cores (OMP_NUM_THREADS=1: 21 s wall).

Then two plane cases, with the relative errors of the first Neumann eigenvalues (printed in
%): a 100 × 100 grid of the unit square (π², π², 2π²) and scan lines 1/40 apart, 4 : 1
denser along them on the left half (π²·(1, 1, 2, 4, 4, 5, 5, 8)), where the local kernel
keeps the global one's scan-line floor; and the SPCL's build time on 10,000 sphere points
beside one stray point at 1e7 (its ρ at the clip, yet it pairs with nothing).

    python benchmarks/uneven_density.py
"""
from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import pcshape

N = 10_000
EXACT = np.repeat([l * (l + 1) for l in range(1, 4)], [2 * l + 1 for l in range(1, 4)])
# label -> (laplacian method, keyword arguments)
OPERATORS = {"spcl": ("spcl", {}), "spcl-loc": ("spcl", {"bandwidth": "local"}),
             "robust": ("robust", {})}


def random_sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    x = rng.standard_normal((n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def uneven_sphere(n: int, dense_share: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` points, ``dense_share`` of them on the upper half (0.8: a 4 : 1 density)."""
    pool = random_sphere(4 * n, rng)
    upper = pool[pool[:, 2] > 0][: int(n * dense_share)]
    lower = pool[pool[:, 2] <= 0][: n - int(n * dense_share)]
    return np.vstack([upper, lower])


def gradient_sphere(n: int, rate: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` points with density ∝ exp(``rate``·z), by rejection from 30·n random points
    (1.5: e³ ≈ 20 : 1 pole to pole; about 9·n of the 30·n are kept)."""
    pool = random_sphere(30 * n, rng)
    w = np.exp(rate * pool[:, 2])
    keep = pool[rng.random(len(pool)) < w / w.max()]
    if len(keep) < n:
        raise RuntimeError(f"gradient_sphere: only {len(keep)} of {n} points kept")
    return keep[:n]


def main() -> None:
    # no options: --help says what the script measures (it ran the whole benchmark)
    argparse.ArgumentParser(description=__doc__.strip().splitlines()[0]).parse_args()
    warnings.simplefilter("ignore")
    clouds = {"even": random_sphere(N, np.random.default_rng(1)),
              "4:1": uneven_sphere(N, 0.8, np.random.default_rng(0)),
              "exp20:1": gradient_sphere(N, 1.5, np.random.default_rng(2)),
              "fib": pcshape.datasets.fibonacci_sphere(N, seed=None).points}
    print(f"{'sampling':9} {'operator':8} {'lambda_1..3':24} {'mean err':>9} {'max err':>8} "
          f"{'sum(A/3)/4pi':>12} {'rho range':>12}")
    for name, points in clouds.items():
        for label, (method, kw) in OPERATORS.items():
            op = pcshape.laplacian(pcshape.PointCloud(points), method=method, **kw)
            values = pcshape.eigensystem(op, k=16).values[1:16]
            err = np.abs(values - EXACT) / EXACT
            rho = op.params.get("bandwidth_range") if label == "spcl-loc" else None
            rho_text = f"{rho[0]:.2f}-{rho[1]:.2f}" if rho else ""
            print(f"{name:9} {label:8} {np.array2string(values[:3], precision=3):24} "
                  f"{err.mean():9.3f} {err.max():8.3f} {op.mass.sum() / (4 * np.pi):12.3f} "
                  f"{rho_text:>12}", flush=True)


def scan_lines(seed: int = 0) -> np.ndarray:
    """Lines y = (k + ½)/40 of the unit square, spacing 1/240 along them for x < ½ and
    1/60 beyond (4 : 1), with 1e-4 of noise across the plane."""
    rng = np.random.default_rng(seed)
    b, rows = 1 / 40, []
    for line in range(40):
        left = np.arange(0, 0.5, b / 6) + rng.uniform(0, b / 6)
        right = np.arange(0.5, 1, b / 1.5) + rng.uniform(0, b / 1.5)
        x = np.r_[left[left < 0.5], right[right < 1]]
        rows.append(np.c_[x, np.full(len(x), (line + 0.5) * b),
                          1e-4 * rng.standard_normal(len(x))])
    return np.vstack(rows)


def planes() -> None:
    grid = np.linspace(0, 1, 100)
    square = np.c_[np.repeat(grid, 100), np.tile(grid, 100), np.zeros(10_000)]
    cases = {"grid 100x100": (square, np.pi ** 2 * np.array([1, 1, 2])),
             "scan lines 4:1": (scan_lines(), np.pi ** 2 * np.array([1, 1, 2, 4, 4, 5, 5, 8]))}
    print("\nplane, first Neumann eigenvalues: relative error (%), mean |error|")
    for name, (points, exact) in cases.items():
        for bw in ("global", "local"):
            op = pcshape.spcl(points, bandwidth=bw)
            values = pcshape.eigensystem(op, k=len(exact) + 1).values[1:]
            err = values / exact - 1.0
            print(f"{name:15} {bw:7} {np.array2string(100 * err, precision=2):44} "
                  f"{100 * np.abs(err).mean():6.2f}", flush=True)


def stray_point() -> None:
    x = random_sphere(N, np.random.default_rng(4))
    cloud = np.vstack([x, [[1e7, 1e7, 1e7]]])
    print("\n10,000 sphere points + one at 1e7: spcl build time (s)")
    for bw in ("global", "local"):
        start = time.perf_counter()
        pcshape.spcl(cloud, bandwidth=bw)
        print(f"{bw:7} {time.perf_counter() - start:6.2f}", flush=True)


if __name__ == "__main__":
    main()
    planes()
    stray_point()
