"""Time and peak memory of the heat walk, each size in its own process.

For each size the eigensystem (100 eigenpairs of the SPCL of the fused-spheres shape) is
computed and saved in one process; a fresh process then loads it with
``Eigensystem.load`` and runs :func:`pcshape.heat_walk`, and reports its wall time and its
peak resident memory (``ru_maxrss``, which includes Python, NumPy and the loaded
eigenvectors). The issue's bound: under 1.5 GB at 30,000 points. Sizes over 50,000 are refused
up front (the message suggests ``decimate=``); for them no full eigensystem is solved and
``decimate=10000`` is timed instead (farthest-point sampling, operator and eigenpairs on the
samples, the walk, labels carried back over the full cloud's neighbour graph).

Usage::

    python benchmarks/heatwalk_memory.py            # 10,000 and 30,000 points
    python benchmarks/heatwalk_memory.py 10000 30000 100000
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

K = 100
T = 0.01
MAX_POINTS = 50_000   # heatwalk.MAX_POINTS: larger sizes go through decimated()
DECIMATE = 10_000


def prepare(n: int, path: str) -> None:
    import pcshape
    from pcshape import datasets

    cloud = datasets.fused_spheres(n=n).normalized()
    op = pcshape.laplacian(cloud, method="spcl")
    start = time.perf_counter()
    eig = pcshape.eigensystem(op, K)
    eig.save(path)
    np_path = path + ".pts.npy"
    import numpy as np

    np.save(np_path, cloud.points)
    print(json.dumps({"eig_seconds": time.perf_counter() - start}))


def walk(path: str, decimate: int | None) -> None:
    import resource

    import numpy as np

    import pcshape
    from pcshape.errors import InputError

    eig = pcshape.Eigensystem.load(path)
    op = None
    if decimate is not None:
        op = pcshape.laplacian(np.load(path + ".pts.npy"), method="robust")
    out: dict = {"n": eig.n_points, "k": eig.k}
    start = time.perf_counter()
    try:
        seg = pcshape.heat_walk(eig, T, decimate=decimate, op=op)
        out.update(seconds=time.perf_counter() - start, segments=seg.n_segments,
                   iterations=seg.params["iterations"])
    except InputError as exc:
        out.update(refused=str(exc), seconds=time.perf_counter() - start)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps(out))


def decimated(n: int, m: int) -> None:
    """Large clouds: no full eigensystem. The operator of all n points (for its neighbour
    graph), the up-front refusal, then ``decimate=m``, which solves on the m samples."""
    import resource

    import pcshape
    from pcshape import datasets
    from pcshape.errors import InputError

    import numpy as np

    cloud = datasets.fused_spheres(n=n).normalized()
    part = cloud.fields["part"]
    start = time.perf_counter()
    op = pcshape.laplacian(cloud, method="spcl")
    out: dict = {"n": n, "op_seconds": time.perf_counter() - start}
    start = time.perf_counter()
    try:
        pcshape.heat_walk(None, T, op=op, k=K)
    except InputError as exc:
        out.update(refused=str(exc), refuse_seconds=time.perf_counter() - start)
    start = time.perf_counter()
    seg = pcshape.heat_walk(None, T, decimate=m, op=op, k=K)
    out.update(seconds=time.perf_counter() - start, segments=seg.n_segments,
               iterations=seg.params["iterations"], stages=seg.params["stage_seconds"],
               accumulators=seg.params["n_accumulators"],
               # share of each sphere in its main region (the fused-spheres check)
               share=[float(np.bincount(seg.labels[part == i]).max() / (part == i).sum())
                      for i in np.unique(part)],
               peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    print(json.dumps(out))


def _run(*argv: str) -> dict:
    res = subprocess.run([sys.executable, __file__, *argv], capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(sizes: list[int]) -> None:
    print(f"heat walk, t = {T}, {K} eigenpairs, fused spheres (SPCL); one process per run")
    print(f"{'points':>8} {'mode':>16} {'eig (s)':>8} {'walk (s)':>9} {'peak RSS (MB)':>14}  notes")
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            if n > MAX_POINTS:
                r = _run("--decimated", str(n), str(DECIMATE))
                print(f"{n:>8} {'refused':>16} {'-':>8} {r['refuse_seconds']:>9.2f} "
                      f"{'-':>14}  {r['refused']}")
                print(f"{n:>8} {f'decimate={DECIMATE}':>16} {'-':>8} {r['seconds']:>9.2f} "
                      f"{r['peak_rss_mb']:>14.0f}  {r['segments']} segments, "
                      f"{r['iterations']} iterations; eigensystem on the samples inside the "
                      f"walk time; operator of all {n} points {r['op_seconds']:.1f} s",
                      flush=True)
                print("          stages (s): " + ", ".join(f"{k} {v:.1f}"
                                                       for k, v in r["stages"].items()))
                print(f"          {r['accumulators']} accumulators; share of each sphere in "
                      f"its main region: " + " ".join(f"{v:.2f}" for v in r["share"]))
                continue
            path = os.path.join(tmp, f"eig{n}.npz")
            prep = _run("--prepare", str(n), path)
            for mode, dec in [("full", None)]:
                r = _run("--walk", path, str(dec or 0))
                note = (r["refused"] if "refused" in r else
                        f"{r['segments']} segments, {r['iterations']} iterations")
                print(f"{r['n']:>8} {mode:>16} {prep['eig_seconds']:>8.1f} {r['seconds']:>9.2f} "
                      f"{r['peak_rss_mb']:>14.0f}  {note}", flush=True)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--prepare":
        prepare(int(sys.argv[2]), sys.argv[3])
    elif len(sys.argv) > 1 and sys.argv[1] == "--decimated":
        decimated(int(sys.argv[2]), int(sys.argv[3]))
    elif len(sys.argv) > 1 and sys.argv[1] == "--walk":
        walk(sys.argv[2], int(sys.argv[3]) or None)
    else:
        import argparse

        parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
        parser.add_argument("sizes", nargs="*", type=int, default=[10_000, 30_000],
                            help="numbers of points (default: 10000 30000)")
        main(parser.parse_args().sizes)
