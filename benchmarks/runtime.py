"""Run-time table of the paper, on this machine: operator + eigenpairs, ours against the peer.

Rows are points × eigenpairs on area samples of ``armadillo.obj`` scaled into the unit box
(the paper's table: 15k×300, 50k×300, 150k×150, 150k×300). Columns: operator time, eigen
time, total and peak resident memory of each pipeline, each run in its own subprocess (so
the peak RSS is that pipeline's alone), and the ratio ours/peer of the totals:

* ``ours``  — ``pcshape.spcl`` + ``pcshape.eigensystem(op, k)`` (exact mode)
* ``fast``  — ``pcshape.spcl`` + ``pcshape.eigensystem(op, k, method="fast")``, with the
  Pearson correlation of its HKS (t = 0.1 and t = 0.001) against the exact mode's
* ``peer``  — ``robust_laplacian.point_cloud_laplacian`` + ``scipy.sparse.linalg.eigsh(L, k, M,
  sigma=-0.01)``, the best open pipeline

Module imports happen before the timers in both pipelines (the peer's ``scipy.sparse.linalg``
and ``robust_laplacian``; ours ``pcshape``'s modules, numba, SciPy's and scikit-sparse's);
loading our compiled kernels from numba's cache and starting its threads stay inside the
operator's time: every fresh process pays them. Compiling them, once per installation, does
not: a small warm-up run of each of our pipelines fills the cache before the table.

It also prints the eigenvalue error of ``ours`` and ``peer`` on the 10,000-point random
unit sphere (first 35 non-zero eigenvalues against l(l+1)), so speed and accuracy are read
together.

Usage::

    python benchmarks/runtime.py --quick            # 15k×300 only, plus the sphere
    python benchmarks/runtime.py                    # the full table (long: tens of minutes)
    python benchmarks/runtime.py --rows 50000x300 --pipelines ours,peer --threads 1

``--threads N`` sets the BLAS/OpenMP thread count of every pipeline alike (default: the
environment's). Measured figures and the machine they came from: ``docs/performance.md``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
ARMADILLO = DATA / "models" / "armadillo.obj"
FULL_ROWS = [(15000, 300), (50000, 300), (150000, 150), (150000, 300)]
QUICK_ROWS = [(15000, 300)]
PEER_SIGMA = -0.01


# ---------------------------------------------------------------------------------------------
# worker: one pipeline in a fresh process

def _worker(args: argparse.Namespace) -> None:
    import resource

    x = np.load(args.points)
    k = args.k
    out: dict = {}
    if args.pipeline in ("ours", "fast"):
        import pcshape
        # imports outside the timers, as the peer's (scipy.sparse.linalg, robust_laplacian)
        import pcshape.operator.spcl  # noqa: F401  (numba, scipy.spatial, scipy.sparse)
        import pcshape.solvers
        import scipy.linalg  # noqa: F401
        import scipy.sparse.linalg  # noqa: F401

        pcshape.solvers.have_cholmod()  # imports scikit-sparse

        t0 = time.perf_counter()
        op = pcshape.spcl(x)
        out["operator_s"] = time.perf_counter() - t0
        out["nnz_per_row"] = op.stiffness.nnz / len(x)
        t0 = time.perf_counter()
        eig = pcshape.eigensystem(op, k, method="exact" if args.pipeline == "ours" else "fast",
                                  cache=False)
        out["eigen_s"] = time.perf_counter() - t0
        out["info"] = {key: v for key, v in eig.params.get("info", {}).items()
                       if isinstance(v, (int, float, str))}
        values, vectors = eig.values, eig.vectors
    elif args.pipeline == "peer":
        import robust_laplacian
        import scipy.sparse.linalg as spla

        t0 = time.perf_counter()
        L, M = robust_laplacian.point_cloud_laplacian(x)
        out["operator_s"] = time.perf_counter() - t0
        out["nnz_per_row"] = L.nnz / len(x)
        t0 = time.perf_counter()
        values, vectors = spla.eigsh(L, k, M, sigma=PEER_SIGMA)
        out["eigen_s"] = time.perf_counter() - t0
        order = np.argsort(values)
        values, vectors = values[order], vectors[:, order]
    else:
        raise SystemExit(f"unknown pipeline {args.pipeline}")
    out["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    np.save(args.values_out, values)
    if args.hks_out:
        t = np.array([0.1, 0.001])
        np.save(args.hks_out, (vectors ** 2) @ np.exp(-np.outer(values, t)))
    print("RESULT " + json.dumps(out))


def _run_worker(pipeline: str, points: Path, k: int, tmp: Path, timeout: float,
                threads: int | None, hks: bool) -> dict:
    tag = f"{pipeline}-{points.stem}-{k}"
    cmd = [sys.executable, __file__, "--worker", pipeline, "--points", str(points), "--k", str(k),
           "--values-out", str(tmp / f"{tag}-values.npy")]
    if hks:
        cmd += ["--hks-out", str(tmp / f"{tag}-hks.npy")]
    env = dict(os.environ)
    if threads:
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMBA_NUM_THREADS"):
            env[var] = str(threads)
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    wall = time.perf_counter() - start
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            res = json.loads(line[7:])
            res["wall_s"] = wall
            res["values"] = str(tmp / f"{tag}-values.npy")
            res["hks"] = str(tmp / f"{tag}-hks.npy") if hks else None
            return res
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    return {"error": f"exit {proc.returncode}: {tail[0][:200]}"}


# ---------------------------------------------------------------------------------------------
# inputs

def armadillo_points(n: int, seed: int = 0) -> np.ndarray:
    """``n`` area samples of armadillo.obj, scaled into the unit bounding box."""
    try:
        import pcshape

        cloud = pcshape.sample_mesh(ARMADILLO, n, method="area", seed=seed).cloud
        pts = np.asarray(cloud.points, dtype=np.float64)
    except (AttributeError, ImportError):  # before pcshape.sample_mesh existed
        import trimesh

        mesh = trimesh.load(ARMADILLO, force="mesh")
        pts = np.asarray(trimesh.sample.sample_surface(mesh, n, seed=seed)[0], dtype=np.float64)
    lo = pts.min(axis=0)
    return (pts - lo) / float((pts.max(axis=0) - lo).max())


def random_sphere(n: int = 10000, seed: int = 0) -> np.ndarray:
    x = np.random.default_rng(seed).standard_normal((n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def sphere_error(values: np.ndarray) -> tuple[float, float]:
    """Mean and max relative error of λ_1..λ_35 against l(l+1), l = 1..5 (multiplicity 2l+1)."""
    exact = np.concatenate([[l * (l + 1)] * (2 * l + 1) for l in range(1, 6)])
    rel = np.abs(np.sort(values)[1:36] - exact) / exact
    return float(rel.mean()), float(rel.max())


# ---------------------------------------------------------------------------------------------

def _fmt_s(v) -> str:
    return f"{v:8.1f}" if isinstance(v, (int, float)) else f"{'-':>8}"


def _fmt_gb(v) -> str:
    return f"{v / 1e9:7.2f}" if isinstance(v, (int, float)) else f"{'-':>7}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the small rows (15k×300)")
    ap.add_argument("--rows", help="comma-separated NxK rows, e.g. 15000x300,50000x300")
    ap.add_argument("--pipelines", default="ours,fast,peer",
                    help="which of ours,fast,peer to run (default all)")
    ap.add_argument("--no-sphere", action="store_true", help="skip the sphere accuracy rows")
    ap.add_argument("--threads", type=int, default=None,
                    help="BLAS/OpenMP threads for every pipeline (default: environment's)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per pipeline run")
    ap.add_argument("--json", help="also write the results to this JSON file")
    # worker mode (internal)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--points", help=argparse.SUPPRESS)
    ap.add_argument("--k", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--values-out", help=argparse.SUPPRESS)
    ap.add_argument("--hks-out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        args.pipeline = args.worker
        _worker(args)
        return 0

    if not ARMADILLO.exists():
        # a benchmark fails loudly without its data (../shared/data/README); tests skip
        print(f"shared data absent: {ARMADILLO}", file=sys.stderr)
        return 1
    rows = FULL_ROWS
    if args.quick:
        rows = QUICK_ROWS
    if args.rows:
        rows = [tuple(int(v) for v in r.lower().split("x")) for r in args.rows.split(",")]
    pipelines = [p.strip() for p in args.pipelines.split(",") if p.strip()]
    try:
        import psutil

        mem = f"{psutil.virtual_memory().total / 1e9:.0f} GB RAM"
        load = " load average %.1f %.1f %.1f" % os.getloadavg()
    except Exception:
        mem, load = "", ""
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, {mem};"
          f"{load}; threads per pipeline: {args.threads or 'default'}")
    sys.path.insert(0, str(ROOT))
    from pcshape.solvers import cholmod_blas

    blas = cholmod_blas()
    if blas is None:  # printed "CHOLMOD: none BLAS"
        print("CHOLMOD: not installed, the exact solves factorise with SciPy's SuperLU "
              "(docs/performance.md: 15k x 300 about 0.8x the peer's time instead of 0.5x)")
    else:
        print(f"CHOLMOD: {blas} BLAS (docs/performance.md: an optimised one makes its "
              f"solves 5x faster)")
    results: dict = {"rows": [], "sphere": {}}
    with tempfile.TemporaryDirectory(prefix="pcshape-runtime-") as tmpname:
        tmp = Path(tmpname)
        if not args.no_sphere:
            pts = tmp / "sphere10k.npy"
            np.save(pts, random_sphere(10000))
            print("\nsphere, 10,000 random points, first 35 non-zero eigenvalues vs l(l+1):")
            for p in [p for p in pipelines if p in ("ours", "peer")]:
                res = _run_worker(p, pts, 36, tmp, args.timeout, args.threads, hks=False)
                if "error" in res:
                    print(f"  {p:5s}: {res['error']}")
                    continue
                mean, mx = sphere_error(np.load(res["values"]))
                results["sphere"][p] = {"mean_rel_err": mean, "max_rel_err": mx}
                print(f"  {p:5s}: mean {100 * mean:.2f}%  max {100 * mx:.2f}%")
        # numba compiles a kernel once per installation and source path (its cache), then
        # every process loads it; on a fresh checkout the first row to reach a kernel would
        # time the compilation. One small run of each of our pipelines fills the cache first
        # (the sphere rows above already ran "ours" through the operator and eigensystem).
        warm = [p for p in pipelines if p == "fast" or (p == "ours" and args.no_sphere)]
        if warm:
            pts = tmp / "warmup3k.npy"
            np.save(pts, armadillo_points(3000, seed=1))
            t_warm = time.perf_counter()
            for p in warm:
                _run_worker(p, pts, 150 if p == "ours" else 40, tmp, args.timeout, args.threads,
                            hks=False)
            print(f"\nwarm-up of the kernel cache (3,000 points, {', '.join(warm)}): "
                  f"{time.perf_counter() - t_warm:.1f} s")
        print("\n   points x k   pipeline  operator_s  eigen_s  total_s  peak_GB  nnz/row  "
              "ours/peer  notes")
        for n, k in rows:
            pts = tmp / f"arma{n}.npy"
            np.save(pts, armadillo_points(n))
            row: dict = {"n": n, "k": k}
            for p in pipelines:
                res = _run_worker(p, pts, k, tmp, args.timeout, args.threads,
                                  hks=p in ("ours", "fast"))
                row[p] = res
            peer_total = None
            if "peer" in row and "error" not in row["peer"]:
                peer_total = row["peer"]["operator_s"] + row["peer"]["eigen_s"]
            for p in pipelines:
                res = row[p]
                if "error" in res:
                    print(f"{n:>8} x {k:<4}  {p:8s}  {res['error']}")
                    continue
                total = res["operator_s"] + res["eigen_s"]
                res["total_s"] = total
                ratio = f"{total / peer_total:9.2f}" if peer_total and p != "peer" else f"{'':9}"
                notes = ""
                if p == "fast" and "ours" in row and "error" not in row["ours"]:
                    a, b = np.load(res["hks"]), np.load(row["ours"]["hks"])
                    corr = [float(np.corrcoef(a[:, j], b[:, j])[0, 1]) for j in range(2)]
                    res["hks_corr_vs_exact"] = corr
                    ex_total = row["ours"]["operator_s"] + row["ours"]["eigen_s"]
                    notes = (f"HKS corr vs exact t=0.1 {corr[0]:.4f} t=0.001 {corr[1]:.4f}; "
                             f"eigen {row['ours']['eigen_s'] / res['eigen_s']:.1f}x, total "
                             f"{ex_total / total:.1f}x faster than exact")
                if p == "ours":
                    info = res.get("info", {})
                    notes = " ".join(str(info[key]) for key in ("backend", "blas", "solver")
                                     if info.get(key))
                print(f"{n:>8} x {k:<4}  {p:8s}  {_fmt_s(res['operator_s'])}    "
                      f"{_fmt_s(res['eigen_s'])} {_fmt_s(total)}  {_fmt_gb(res['peak_rss_bytes'])}"
                      f"  {res['nnz_per_row']:7.1f}  {ratio}  {notes}", flush=True)
            results["rows"].append(row)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
