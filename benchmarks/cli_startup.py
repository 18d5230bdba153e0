"""Cold start of the command line: `pcshape hks` on a 3,000-point cloud with -k 20.

Target (issue 7): under 5 s end to end on 2 cores, numba kernels loaded from their on-disk
cache (cache=True). Prints the median, minimum and maximum wall time of the runs (a fresh
interpreter each time) and their median CPU time, the time of `pcshape --help` (imports only)
and the per-stage split of the last run (-v).

    python benchmarks/cli_startup.py [--runs 5] [-n 3000] [-k 20]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CPU_TIMES: list[float] = []


def timed(cmd: list[str]) -> tuple[float, str]:
    """Wall time of a fresh process; its CPU time (user + sys) is added to CPU_TIMES."""
    import resource

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU_TIMES.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{r.stderr}")
    return elapsed, r.stderr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("-n", type=int, default=3000)
    ap.add_argument("-k", type=int, default=20)
    args = ap.parse_args()
    exe = [sys.executable, "-m", "pcshape"]
    with tempfile.TemporaryDirectory() as tmp:
        cloud = Path(tmp) / "sphere.npy"
        rng = np.random.default_rng(0)
        x = rng.normal(size=(args.n, 3))
        np.save(cloud, x / np.linalg.norm(x, axis=1, keepdims=True))
        out = str(Path(tmp) / "out.ply")
        cmd = exe + ["hks", str(cloud), "-k", str(args.k), "-o", out, "-q"]
        timed(cmd)  # warm the numba cache and the OS file cache once
        helps = [timed(exe + ["--help"])[0] for _ in range(args.runs)]
        CPU_TIMES.clear()
        runs = [timed(cmd)[0] for _ in range(args.runs)]
        cpu = list(CPU_TIMES)
        _, stages = timed(exe + ["hks", str(cloud), "-k", str(args.k), "-o", out, "-v"])
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print(f"pcshape --help: median {statistics.median(helps):.2f} s")
    print(f"pcshape hks ({args.n} points, -k {args.k}), cold process: median "
          f"{statistics.median(runs):.2f} s, min {min(runs):.2f} s, max {max(runs):.2f} s "
          f"over {args.runs} runs (target < 5 s); CPU time (user+sys) median "
          f"{statistics.median(cpu):.2f} s — on a loaded machine the wall time overstates")
    print("stages of one run (-v):")
    for line in stages.strip().splitlines():
        print("   ", line)


if __name__ == "__main__":
    main()
