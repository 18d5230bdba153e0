"""The heat walk's vote slack ``tol`` on the fused spheres: the table of docs/heatwalk.md.

``datasets.fused_spheres(n=4000)`` (8 spheres, radii 1 and 0.6, chained), normalised into the
unit box, 100 eigenpairs of each operator. For each (operator, tol, t): the walk alone
(``merge=0, dissipator=False``) — its regions, how many distinct main regions the 8 spheres
have, the purity (share of points whose region's majority sphere is their own) and each
sphere's share in its main region — and, with the default plateau merge, the accumulators and
distinct main regions.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/heatwalk_tol.py
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np

import pcshape
from pcshape import datasets

ROWS = [("robust", 0.0, 0.01), ("robust", 0.0, 0.03), ("robust", 0.01, 0.01),
        ("robust", 0.02, 0.01), ("robust", 0.05, 0.01), ("robust", 0.02, 0.02),
        ("spcl", 0.0, 0.01), ("spcl", 0.02, 0.01), ("spcl", 0.05, 0.005)]


def describe(labels: np.ndarray, part: np.ndarray) -> tuple[int, float, list[float]]:
    spheres = int(part.max()) + 1
    main = [int(np.bincount(labels[part == p]).argmax()) for p in range(spheres)]
    share = [float(np.mean(labels[part == p] == main[p])) for p in range(spheres)]
    regions = np.unique(labels)
    majority = {int(r): int(np.bincount(part[labels == r], minlength=spheres).argmax())
                for r in regions}
    purity = float(np.mean(np.array([majority[int(r)] for r in labels]) == part))
    return len(set(main)), purity, share


def main() -> None:
    # no options: --help says what the script measures (it ran the whole benchmark)
    argparse.ArgumentParser(description=__doc__.strip().splitlines()[0]).parse_args()
    warnings.simplefilter("ignore")
    cloud = datasets.fused_spheres(n=4000).normalized()
    part = cloud.fields["part"]
    eigs = {m: pcshape.eigensystem(pcshape.laplacian(cloud, method=m), 100)
            for m in ("robust", "spcl")}
    print("| operator | tol | t | regions | distinct | purity | per sphere | merged: "
          "accumulators, distinct |")
    print("|---|---|---|---|---|---|---|---|")
    for method, tol, t in ROWS:
        walk = pcshape.heat_walk(eigs[method], t, tol=tol, merge=0, dissipator=False)
        distinct, purity, share = describe(walk.labels, part)
        merged = pcshape.heat_walk(eigs[method], t, tol=tol, dissipator=False)
        m_distinct, _, _ = describe(merged.labels, part)
        print(f"| {method} | {tol:g} | {t:g} | {walk.n_segments} | {distinct} | {purity:.3f} | "
              f"{' '.join(f'{x:.2f}' for x in share)} | {merged.n_segments}, {m_distinct} |",
              flush=True)


if __name__ == "__main__":
    main()
