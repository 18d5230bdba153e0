"""Speed of Algorithm 1 once the neighbour graph exists: ``python benchmarks/persistence_speed.py [N]``.

Builds a ν = 10 nearest-neighbour graph on N points of a sphere (default 150,000) and a smooth
signature with many maxima, then times :func:`pcshape.persistence_segmentation` (both passes:
the full filtration for the diagram and the cut), excluding the graph construction and the
one-off numba compilation.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp


def main(n: int = 150_000) -> int:
    from pcshape.operator.local import knn
    from pcshape.segmentation.persistence import persistence_segmentation

    rng = np.random.default_rng(0)
    x = rng.normal(size=(n, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    t0 = time.perf_counter()
    idx, _ = knn(x, 10)
    g = sp.csr_matrix((np.ones(idx.size), (np.repeat(np.arange(n), 10), idx.ravel())), shape=(n, n))
    g = g.maximum(g.T).tocsr()
    t_graph = time.perf_counter() - t0
    f = np.sin(5 * x[:, 0]) * np.cos(4 * x[:, 1]) + 0.3 * np.sin(7 * x[:, 2])
    import warnings

    with warnings.catch_warnings():  # the compile run's subgraph is disconnected: never mind
        warnings.simplefilter("ignore")
        persistence_segmentation(None, f[:1000], n_segments=2, graph=g[:1000, :1000])
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        seg = persistence_segmentation(None, f, n_segments=20, graph=g)
        best = min(best, time.perf_counter() - t0)
    print(f"{n} points, {g.nnz // 2} edges (graph built in {t_graph:.2f} s): "
          f"{seg.params['n_maxima']} maxima, {seg.n_segments} segments, "
          f"persistence segmentation {best:.3f} s (best of 3)")
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("n", nargs="?", type=int, default=150_000,
                        help="number of points (default 150000)")
    raise SystemExit(main(parser.parse_args().n))
