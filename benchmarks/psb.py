"""The Princeton segmentation benchmark (Chen, Golovinskiy, Funkhouser 2009) on point clouds.

For every mesh in ``../shared/data/psb``: the cloud is the mesh's vertices (no faces are used
until scoring), normalised to the unit box; operator → eigensystem → HKS at
``t = factor / λ_1`` → persistence segmentation, with the number of segments the benchmark
gives algorithms that need one (the most common count among the model's human segmentations)
and fully automatically (``tau="auto"``). Point labels go to faces by the mode of each face's
three vertices. Printed next to in-run baselines: humans against each other (leave one out),
one segment for everything, and k-means on the coordinates with the same count.

    OMP_NUM_THREADS=1 python benchmarks/psb.py    # all 95 models, default t, per-model counts + auto
    python benchmarks/psb.py --operator robust --t-factors 0.05,0.1,0.2,0.5,1 \
        --no-baselines --no-auto --sweep 16       # the measurement behind T_FACTOR
    python benchmarks/psb.py --models 1,21,41 --split       # a few models; split components

Nothing is tuned per model or per category. Fails loudly when the data are missing.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "psb"

CATEGORIES = [(1, "Human"), (21, "Cup"), (41, "Glasses"), (61, "Airplane"), (81, "Ant"),
              (101, "Chair"), (121, "Octopus"), (141, "Table"), (161, "Teddy"), (181, "Hand"),
              (201, "Plier"), (221, "Fish"), (241, "Bird"), (281, "Armadillo"), (301, "Bust"),
              (321, "Mech"), (341, "Bearing"), (361, "Vase"), (381, "Fourleg")]
COLUMNS = ("cd", "hd", "rm", "rf", "ri", "gce", "lce")
HEAD = {"cd": "CD", "hd": "HD", "rm": "Rm", "rf": "Rf", "ri": "1-RI", "gce": "GCE", "lce": "LCE"}


def category(model: int) -> str:
    name = "?"
    for start, cat in CATEGORIES:
        if model >= start:
            name = cat
    return name


def kmeans_labels(points: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    from scipy.cluster.vq import kmeans2

    best, best_err = None, np.inf
    for r in range(4):  # a few restarts: k-means++ seeding, keep the lowest error
        cent, lab = kmeans2(points, k, minit="++", seed=seed + r)
        err = float(((points - cent[lab]) ** 2).sum())
        if err < best_err:
            best, best_err = lab, err
    return best


def run_model(model: int, args, factors: list[float]) -> dict:
    import pcshape
    from pcshape.evaluate import MeshScorer, point_labels_to_faces
    from pcshape.segmentation.pipeline import default_t

    mesh = pcshape.read_mesh(DATA / "off" / f"{model}.off")
    faces = mesh.faces
    humans = [np.loadtxt(p, dtype=np.int64) for p in sorted((DATA / "seg" / str(model)).glob("*.seg"))]
    counts = [len(np.unique(h)) for h in humans]
    k_seg = int(np.bincount(counts).argmax())  # the most common human count (smallest on ties)
    cloud = pcshape.PointCloud(mesh.vertices).normalized()
    t0 = time.perf_counter()
    op = pcshape.laplacian(cloud, method=args.operator)
    eig = pcshape.eigensystem(op, args.k, cache=args.cache)
    t_spec = time.perf_counter() - t0
    scorer = MeshScorer(mesh, humans, split_components=args.split)
    sc = lambda lab: scorer.score(point_labels_to_faces(faces, lab)).as_dict()  # noqa: E731
    out: dict = {"model": model, "category": category(model), "n_points": len(cloud),
                 "k_segments": k_seg, "humans": len(humans), "spectrum_s": t_spec, "runs": {}}
    t1 = time.perf_counter()
    from pcshape.evaluate import rand_index_error
    from pcshape.graph import neighbor_graph

    graph = neighbor_graph(op)
    out["ri_by_k"], out["lifespans"] = {}, {}
    for c in factors:
        t = default_t(eig, c, modes=args.t_modes)
        if args.sweep:  # 1-RI for K = 1..sweep (cheap; lets auto-K rules be compared offline)
            f = pcshape.hks(eig, t, check=False)  # segment's own default t, as the pipeline
            seg = pcshape.persistence_segmentation(None, f, n_segments=1, graph=graph)
            out["lifespans"][f"{c:g}"] = seg.diagram.lifespans.tolist()
            ris = []
            for kk in range(1, args.sweep + 1):
                lab = pcshape.persistence_segmentation(None, f, n_segments=kk, graph=graph).labels
                fl = point_labels_to_faces(faces, lab)
                ris.append(float(np.mean([rand_index_error(fl, h) for h in humans])))
            out["ri_by_k"][f"{c:g}"] = ris
        seg = pcshape.segment(cloud, n_segments=k_seg, t=t, op=op, eig=eig, graph=graph)
        out["runs"][f"count t={c:g}"] = sc(seg.labels) | {"segments": seg.n_segments}
        if args.auto:
            seg = pcshape.segment(cloud, tau="auto", t=t, op=op, eig=eig, graph=graph)
            out["runs"][f"auto t={c:g}"] = sc(seg.labels) | {"segments": seg.n_segments}
    out["segment_s"] = time.perf_counter() - t1
    if not args.no_baselines:
        out["runs"]["humans (LOO)"] = scorer.human_consistency().as_dict()
        out["runs"]["one segment"] = sc(np.zeros(len(cloud), dtype=np.int64))
        out["runs"]["k-means xyz"] = sc(kmeans_labels(cloud.points, k_seg))
    return out


def fmt(x: float) -> str:
    return "   -  " if not np.isfinite(x) else f"{round(x, 3) + 0.0:6.3f}"


def print_tables(results: list[dict]) -> None:
    methods = list(results[0]["runs"])
    print("\nPer category, mean 1-RI (the benchmark's Rand Index error):")
    print(f"{'category':<10}" + "".join(f"{m[:14]:>16}" for m in methods))
    by_cat = defaultdict(list)
    for r in results:
        by_cat[r["category"]].append(r)
    for cat, rs in by_cat.items():
        print(f"{cat:<10}" + "".join(f"{np.mean([r['runs'][m]['ri'] for r in rs]):16.3f}"
                                     for m in methods))
    print(f"\nOverall means over {len(results)} models (CD: over the pairs where it is defined):")
    print(f"{'method':<18}" + "".join(f"{HEAD[c]:>7}" for c in COLUMNS) + "   segs")
    for m in methods:
        vals = {c: np.array([r["runs"][m][c] for r in results], dtype=float) for c in COLUMNS}
        line = "".join(" " + fmt(np.nanmean(v) if np.isfinite(v).any() else np.nan)
                       for v in vals.values())
        segs = [r["runs"][m].get("segments") for r in results]
        segs = f"{np.mean(segs):6.1f}" if None not in segs else "      "
        print(f"{m:<18}{line}  {segs}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--k", type=int, default=50,
                   help="eigenpairs per model (default 50, as in every run in docs/segmentation.md)")
    p.add_argument("--operator", default="spcl", help="Laplacian: spcl (default), robust, pcdl")
    p.add_argument("--t-factors", default=None,
                   help="comma-separated c of t = c/median(λ_1..λ_M) (default: the library's "
                        "T_FACTOR)")
    p.add_argument("--t-modes", type=int, default=None,
                   help="M of the t rule (default: the library's T_MODES, 1: t = c/λ_1)")
    p.add_argument("--models", default=None, help="comma-separated model ids (default: all)")
    p.add_argument("--no-auto", dest="auto", action="store_false", help="skip the automatic mode")
    p.add_argument("--no-baselines", action="store_true", help="skip humans / one / k-means")
    p.add_argument("--split", action="store_true",
                   help="split every segment into connected components before scoring")
    p.add_argument("--sweep", type=int, default=0,
                   help="also record mean 1-RI for every K = 1..SWEEP (for choosing auto rules)")
    p.add_argument("--cache", default=None, help="on-disk eigensystem cache folder (re-runs are fast)")
    p.add_argument("--json", default=None, help="also write the per-model results here")
    p.add_argument("--from-json", default=None, help="only print the tables of a saved run")
    args = p.parse_args(argv)
    if args.from_json:
        print_tables(json.loads(Path(args.from_json).read_text()))
        return 0
    if not (DATA / "off").is_dir():
        raise SystemExit(f"psb.py: the benchmark data are missing: {DATA}")
    # imported before the run, not after it: a missing piece must not cost a 9-minute run
    from pcshape.io.atomic import atomic_write
    from pcshape.segmentation.pipeline import T_FACTOR, T_MODES

    if args.t_modes is None:
        args.t_modes = T_MODES

    factors = [T_FACTOR] if args.t_factors is None else [float(x) for x in args.t_factors.split(",")]
    models = (sorted(int(p.stem) for p in (DATA / "off").glob("*.off")) if args.models is None
              else [int(x) for x in args.models.split(",")])
    rule = "c/λ_1" if args.t_modes == 1 else f"c/median(λ_1..λ_{args.t_modes})"
    print(f"PSB: {len(models)} models, operator={args.operator}, k={args.k}, t = {rule} for c in "
          f"{factors}, split components before scoring: {'yes' if args.split else 'no'}")
    results = []
    start = time.perf_counter()
    for i, model in enumerate(models):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = run_model(model, args, factors)
        results.append(r)
        first = next(iter(r["runs"]))
        print(f"[{i + 1}/{len(models)}] model {model:3d} {r['category']:<9} n={r['n_points']:6d} "
              f"K={r['k_segments']:2d}  spectrum {r['spectrum_s']:5.1f}s  "
              f"1-RI {first}: {r['runs'][first]['ri']:.3f}", file=sys.stderr, flush=True)
    print_tables(results)
    print(f"\ntotal {time.perf_counter() - start:.0f} s")
    if args.json:
        with atomic_write(args.json, mode="w") as fh:
            json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
