"""Sharp edges on fandisk.off: precision and recall of ``pcshape.sharp_edges`` (docs/curvature.md).

    python benchmarks/sharp_edges.py                 # seeds 0-2, the table's settings
    python benchmarks/sharp_edges.py --seeds 1 --n 50000

Ground truth: the mesh edges with dihedral angle > 30°. For each seed of 20,000 area samples
(SPCL operator): precision = flagged points within 2ε of such an edge / flagged; recall = points
within 2ε of one that are flagged / those points; coverage = share of the true edges' length
(sampled every ε/8) with a flagged point within 2ε; recall 1ε = points within 1ε that are
flagged. ε = mean nearest-neighbour distance of the samples.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

import pcshape

ROOT = Path(__file__).resolve().parents[1]
FANDISK = ROOT.parent / "shared" / "data" / "models" / "fandisk.off"
SETTINGS = [{}, {"radius": 1.5}, {"radius": 2.5}, {"angle": 25.0}, {"angle": 40.0},
            {"refine": False}, {"rule": "pairs", "radius": 2.5}]


def edge_samples(V: np.ndarray, F: np.ndarray, angle: float, step: float) -> np.ndarray:
    sys.path.insert(0, str(ROOT / "tests"))
    from _meshgt import face_adjacency

    ed, _, _, dih = face_adjacency(V, F)
    A, B = V[ed[dih > angle, 0]], V[ed[dih > angle, 1]]
    m = np.maximum(2, np.ceil(np.linalg.norm(B - A, axis=1) / step).astype(int))
    return np.concatenate([A[i] + np.linspace(0, 1, m[i])[:, None] * (B[i] - A[i])
                           for i in range(len(A))])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)
    if not FANDISK.exists():
        # a benchmark fails loudly without its data (../shared/data/README); tests skip
        print(f"shared data absent: {FANDISK}", file=sys.stderr)
        return 1
    mesh = pcshape.read_mesh(FANDISK)
    print(f"fandisk, {args.n} area samples, SPCL; truth: dihedral > 30°")
    print(f"{'seed':>4}  {'settings':<34} {'flagged':>7} {'precision':>9} {'recall':>7} "
          f"{'coverage':>8} {'recall 1ε':>9} {'time':>6}")
    for seed in range(args.seeds):
        pts = pcshape.sample_mesh(mesh, args.n, method="area", seed=seed).cloud.points
        eps = float(cKDTree(pts).query(pts, k=2)[0][:, 1].mean())
        truth = edge_samples(mesh.vertices, mesh.faces, 30.0, eps / 8)
        dist = cKDTree(truth).query(pts)[0]
        op = pcshape.laplacian(pts, method="spcl")
        for kw in SETTINGS:
            start = time.perf_counter()
            flagged = pcshape.sharp_edges(op, **kw)
            elapsed = time.perf_counter() - start
            cover = cKDTree(pts[flagged]).query(truth)[0]
            label = ", ".join(f"{k}={v}" for k, v in kw.items()) or "defaults"
            print(f"{seed:>4}  {label:<34} {int(flagged.sum()):>7} "
                  f"{(dist[flagged] <= 2 * eps).mean():>9.3f} {flagged[dist <= 2 * eps].mean():>7.3f} "
                  f"{(cover <= 2 * eps).mean():>8.3f} {flagged[dist <= eps].mean():>9.3f} "
                  f"{elapsed:>5.2f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
