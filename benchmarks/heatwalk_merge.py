"""The heat walk's plateau merge on thousands of walk regions: before and after (docs/heatwalk.md).

``tol = 0`` (the paper's capacity rule read literally) leaves thousands of walk regions; the
merge used to sweep all r(r-1)/2 region pairs in a Python loop (71 s of a 74 s walk on
ball_and_cube, 8,000 points, in the review that found it). This runs the walk twice on one
eigensystem: with the library's merge (pairs that can never merge filtered out in NumPy, the
rest swept by a compiled union-find; the flow table's per-region maxima compiled too), and
with the code as it was put back in their place ("before", kept here verbatim: the Python sweep
over every pair, and np.maximum.reduceat / np.maximum.at for the flow table). Both must give
the same labels.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/heatwalk_merge.py [n] [shape]   # 8000 ball_and_cube
"""
from __future__ import annotations

import time

import numpy as np

import pcshape
from pcshape import datasets
from pcshape.segmentation import heatwalk


def python_sweep(flow: np.ndarray, potential: np.ndarray, delta: float) -> np.ndarray:
    """``_merge_plateaus`` before the eleventh session, verbatim: every pair, in Python."""
    r = len(potential)
    parent = np.arange(r)
    best = potential.astype(np.float64).copy()

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    iu, ju = np.triu_indices(r, 1)
    f = flow[iu, ju]
    for p in np.argsort(-f, kind="stable"):
        a, b = find(int(iu[p])), find(int(ju[p]))
        if a == b or not np.isfinite(f[p]):
            continue
        if f[p] >= (1.0 - delta) * max(best[a], best[b]):
            keep, drop = (a, b) if best[a] >= best[b] else (b, a)
            parent[drop] = keep
    return np.array([find(a) for a in range(r)], dtype=np.int64)


def numpy_region_max(kb: np.ndarray, row_labels: np.ndarray, col_labels: np.ndarray,
                     flow: np.ndarray) -> None:
    """The flow table's reduction before the eleventh session (columns sorted by region)."""
    bounds = np.flatnonzero(np.r_[True, col_labels[1:] != col_labels[:-1]])
    np.maximum.at(flow, row_labels, np.maximum.reduceat(kb, bounds, axis=1))


def walk(eig, op) -> tuple[pcshape.Segmentation, float]:
    start = time.perf_counter()
    seg = pcshape.heat_walk(eig, None, op=op, tol=0.0)
    return seg, time.perf_counter() - start


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=8000, help="points (default 8000)")
    ap.add_argument("shape", nargs="?", default="ball_and_cube",
                    help="a built-in shape (default ball_and_cube)")
    args = ap.parse_args()
    n, shape = args.n, args.shape
    cloud = datasets.load(shape, n=n)
    op = pcshape.laplacian(cloud.points)
    eig = pcshape.eigensystem(op, 100)
    heatwalk._merge_plateaus(np.zeros((2, 2)), np.ones(2), 0.1)     # compile first
    after, t_after = walk(eig, op)
    library = heatwalk._merge_plateaus, heatwalk._region_max_kernel
    heatwalk._merge_plateaus = python_sweep
    heatwalk._region_max_kernel = lambda: numpy_region_max
    try:
        before, t_before = walk(eig, op)
    finally:
        heatwalk._merge_plateaus, heatwalk._region_max_kernel = library
    same = np.array_equal(before.labels, after.labels)
    print(f"{shape}, {n} points, {len(eig.values)} eigenpairs, tol = 0, default t = "
          f"{after.params['t']:.4g}: {after.params['n_walk_regions']} walk regions -> "
          f"{after.n_segments} segments; same labels before and after: {same}")
    print("           merge stage (s)  whole walk (s)  stages (s)")
    for name, seg, total in (("before", before, t_before), ("after", after, t_after)):
        stages = ", ".join(f"{k} {v:.2f}" for k, v in seg.params["stage_seconds"].items())
        print(f"  {name:7s} {seg.params['stage_seconds']['merge']:16.2f} {total:15.2f}  {stages}")
    if not same:
        raise SystemExit("the merges disagree")


if __name__ == "__main__":
    main()
