"""Retrieval benchmark on the 95 PSB meshes: feature vectors vs ShapeDNA, HKS histogram, D2.

The feature vector comes twice: ours and the paper's literal one (``fv_paper``).

Each mesh (19 classes of 5; the class is read from the model id, see
``../shared/data/README.md``) becomes a cloud of 5,000 area-uniform samples scaled into
the unit box. Four conditions:

* ``clean``       the samples as they are;
* ``noisy``       Gaussian noise σ = 0.5·ε per coordinate (the paper's model-scale noise, p = 0.5);
* ``incomplete``  30 % of the points removed by a plane cut with a random normal;
  ``incomplete:J`` (J = 1, 2, …) cuts the same samples with other random planes: one cut per
  model leaves the incomplete rows noisy (NN moves by up to 0.10 between cuts);
* ``rotated``     the clean clouds under a random rotation (seeded by the model id), not put
  back into the unit box. The operator is rotation-invariant (its matrices agree to 1e-14), so
  the clean operators and eigensystems are reused with the rotated points: only what the
  descriptors read from the points (their scale, D2) sees the rotation.

``--scales box,area,...`` adds rows of the feature vector and the HKS histogram under other
``scale=`` options than the default (``fv_paper`` always uses ``"box"``, the paper's unit box).

For every condition it prints the retrieval metrics of :func:`pcshape.evaluate.retrieval`
(NN, first tier, second tier, E-measure, DCG, top-5 hit rate) of each descriptor side by
side, and the run time. Eigensystems are cached (``--cache``), so a rerun costs seconds.

Usage::

    python benchmarks/retrieval.py [--k 100] [--method spcl] [--cache DIR] [--conditions clean,noisy]
    python benchmarks/retrieval.py --conditions incomplete,incomplete:1,incomplete:2
                                   [--fv JSON] [--scales box,pca_box,area,rms]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# one BLAS thread: the solves are many and small, and on a shared machine threaded BLAS
# oversubscribes the cores (measured: 1.4 s instead of 24 s per 5,000-point eigensystem)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "psb" / "off"

# first id of each class range (the README's table); 261-280 (Spring) is not in the benchmark
CLASS_STARTS = [1, 21, 41, 61, 81, 101, 121, 141, 161, 181, 201, 221, 241, 281, 301, 321, 341,
                361, 381]
CLASS_NAMES = ["Human", "Cup", "Glasses", "Airplane", "Ant", "Chair", "Octopus", "Table", "Teddy",
               "Hand", "Plier", "Fish", "Bird", "Armadillo", "Bust", "Mech", "Bearing", "Vase",
               "Fourleg"]
N_SAMPLES = 5000
NOISE_P = 0.5
CUT_FRACTION = 0.3
#: the seed of cut J of model i is 1000 + i + CUT_SEED_STEP·J (``incomplete:J``)
CUT_SEED_STEP = 7919


def class_of(model_id: int) -> str:
    for start, name in zip(CLASS_STARTS, CLASS_NAMES):
        if start <= model_id < start + 20:
            return name
    raise ValueError(f"model id {model_id} is in no PSB class")


def mesh_ids() -> list[int]:
    if not DATA.is_dir():
        raise SystemExit(f"retrieval benchmark: the PSB meshes are missing ({DATA})")
    ids = sorted(int(p.stem) for p in DATA.glob("*.off"))
    if len(ids) != 95:
        raise SystemExit(f"retrieval benchmark: expected 95 meshes in {DATA}, found {len(ids)}")
    return ids


def sample_points(model_id: int, n: int = N_SAMPLES) -> np.ndarray:
    """``n`` area-uniform samples of mesh ``model_id`` (seeded by the id)."""
    from pcshape.io.mesh import sample_mesh

    sample = sample_mesh(DATA / f"{model_id}.off", n, method="area", seed=model_id)
    return np.asarray(sample.cloud.points, dtype=np.float64)


def plane_cut(points: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """Remove ``fraction`` of the points on one side of a plane with a random normal."""
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    height = points @ normal
    return points[height > np.quantile(height, fraction)]


def random_rotation(seed: int) -> np.ndarray:
    """A uniformly random rotation matrix (QR of a Gaussian matrix, signs fixed, det +1)."""
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def rotated(item, model_id: int):
    """``(cloud, op, eig)`` of the clean cloud rotated about its centroid by
    :func:`random_rotation` (seed 2000 + id): the operator's points and normals rotated, its
    matrices and the eigensystem reused (the SPCL is rotation-invariant)."""
    from dataclasses import replace

    from pcshape.cloud import PointCloud

    cloud, op, eig = item
    rot = random_rotation(2000 + model_id)
    centre = op.points.mean(axis=0)
    points = (op.points - centre) @ rot.T + centre
    op = replace(op, points=points, normals=op.normals @ rot.T)
    return PointCloud(points), op, eig


def make_cloud(model_id: int, condition: str):
    from pcshape.cloud import PointCloud

    cloud = PointCloud(sample_points(model_id)).normalized()
    if condition == "noisy":
        cloud = cloud.with_noise(NOISE_P, seed=model_id).normalized()
    elif condition == "incomplete" or condition.startswith("incomplete:"):
        # "incomplete:J" is another random cut of the same samples (J = 0: the benchmark's)
        cut = int(condition.partition(":")[2] or 0)
        seed = 1000 + model_id + CUT_SEED_STEP * cut
        cloud = PointCloud(plane_cut(cloud.points, CUT_FRACTION, seed=seed)).normalized()
    elif condition != "clean":
        raise ValueError(condition)
    return cloud


def cache_version() -> str:
    """Names the code that makes the cached clouds, operators and eigensystems.

    :func:`pcshape.batch.code_fingerprint` (a hash of pcshape's sources) and a hash of this
    script's cloud-making functions and constants: a cache written by other code is never
    reused (one keyed on method, k and size alone reproduced the tables of an older version).
    """
    import hashlib
    import inspect

    from pcshape.batch import code_fingerprint

    h = hashlib.sha256()
    for fn in (sample_points, plane_cut, make_cloud, spectrum):
        h.update(inspect.getsource(fn).encode() + b"\0")
    h.update(repr((N_SAMPLES, NOISE_P, CUT_FRACTION)).encode())
    return f"{code_fingerprint()}-{h.hexdigest()[:8]}"


def spectrum(model_id: int, condition: str, *, method: str, k: int, cache: Path):
    """``(cloud, operator, eigensystem)`` of one model in one condition, cached on disk.

    The cache folder is keyed on the code version (:func:`cache_version`) as well as on the
    method, k and cloud size.
    """
    import pickle

    import pcshape
    from pcshape.io.atomic import atomic_write

    path = (cache / f"{method}-k{k}-n{N_SAMPLES}-{cache_version()}" / condition
            / f"{model_id}.pkl")
    if path.exists():
        with open(path, "rb") as fh:
            return pickle.load(fh)
    cloud = make_cloud(model_id, condition)
    op = pcshape.laplacian(cloud, method=method)
    # this script's own cache is the one to use (pcshape's, via $PCSHAPE_CACHE, is not needed)
    eig = pcshape.eigensystem(op, k, cache=False)
    with atomic_write(path, "wb") as fh:
        pickle.dump((cloud, op, eig), fh, protocol=pickle.HIGHEST_PROTOCOL)
    return cloud, op, eig


# "fv_paper": the paper's feature vector exactly (t = 0.001, array scaled to a maximum of 1);
# "feature_vector": what `pcshape index` builds (log-scaled columns, t = 0.005 for k = 100)
DESCRIPTORS = ("feature_vector", "fv_paper", "shapedna", "hks_histogram", "d2")
SCALED = ("feature_vector", "hks_histogram")  # the descriptors with a scale= option
METRICS = (("NN", "nearest_neighbor"), ("FT", "first_tier"), ("ST", "second_tier"),
           ("E", "e_measure"), ("DCG", "dcg"), ("top5", "top5_hit_rate"))


def row_names(scales=()) -> list[str]:
    """The table's rows: :data:`DESCRIPTORS`, then ``"NAME scale=S"`` for each extra scale."""
    return list(DESCRIPTORS) + [f"{name} scale={s}" for s in scales for name in SCALED]


def describe_all(items, *, fv_params=None, scales=()):
    """The descriptors of every ``(cloud, op, eig)`` (:func:`row_names`), and the seconds each
    row took."""
    from pcshape.similarity import (DEFAULT_BUILD, d2_distribution, feature_vector, hks_histogram,
                                    shapedna)

    fv_params = {**DEFAULT_BUILD["descriptor_params"], **(fv_params or {})}
    names = row_names(scales)
    out = {name: [] for name in names}
    seconds = dict.fromkeys(names, 0.0)
    for cloud, op, eig in items:
        fns = [("feature_vector", lambda: feature_vector(eig, op, **fv_params)),
               ("fv_paper", lambda: feature_vector(eig, op, normalization="max", scale="box")),
               ("shapedna", lambda: shapedna(eig, op=op)),
               ("hks_histogram", lambda: hks_histogram(eig, op)),
               ("d2", lambda: d2_distribution(cloud))]
        for s in scales:
            fns += [(f"feature_vector scale={s}",
                     lambda s=s: feature_vector(eig, op, **{**fv_params, "scale": s})),
                    (f"hks_histogram scale={s}", lambda s=s: hks_histogram(eig, op, scale=s))]
        for name, fn in fns:
            start = time.perf_counter()
            out[name].append(fn())
            seconds[name] += time.perf_counter() - start
    return out, seconds


def distance_matrix(descriptors) -> np.ndarray:
    """The pairwise distances of ``descriptors``, by :meth:`pcshape.ShapeIndex.distance_matrix`
    (the code `pcshape query` ranks with, so the tables measure it; the index also refuses
    descriptors built with different parameters)."""
    from pcshape.similarity import ShapeIndex

    index = ShapeIndex.from_descriptors((str(i), d, None) for i, d in enumerate(descriptors))
    return index.distance_matrix()


def run_condition(condition: str, ids: list[int], *, method: str, k: int, cache: Path,
                  fv_params=None, scales=()) -> dict:
    from pcshape.evaluate.retrieval import retrieval

    labels = [class_of(i) for i in ids]
    start = time.perf_counter()
    if condition == "rotated":  # the clean spectra, rotated points (see the module's doc)
        items = [rotated(spectrum(i, "clean", method=method, k=k, cache=cache), i) for i in ids]
    else:
        items = [spectrum(i, condition, method=method, k=k, cache=cache) for i in ids]
    spectra_s = time.perf_counter() - start
    descriptors, seconds = describe_all(items, fv_params=fv_params, scales=scales)
    scores = {}
    for name in row_names(scales):
        start = time.perf_counter()
        d = distance_matrix(descriptors[name])
        seconds[name] += time.perf_counter() - start
        scores[name] = retrieval(d, labels)
    return {"scores": scores, "seconds": seconds, "spectra_s": spectra_s,
            "n_points": float(np.mean([len(c.points) for c, _, _ in items]))}


def print_table(condition: str, result: dict, *, method: str, k: int) -> None:
    print(f"\n== {condition}: {len(CLASS_STARTS) * 5} clouds, mean {result['n_points']:.0f} points, "
          f"operator {method}, k = {k}; operators + eigensystems {result['spectra_s']:.1f} s "
          f"(0 when cached)")
    width = max(16, *(len(name) + 1 for name in result["scores"]))
    header = f"{'descriptor':<{width}}" + "".join(f"{m:>7}" for m, _ in METRICS) + f"{'time s':>9}"
    print(header)
    print("-" * len(header))
    for name, s in result["scores"].items():
        row = f"{name:<{width}}" + "".join(f"{getattr(s, f):>7.3f}" for _, f in METRICS)
        print(row + f"{result['seconds'][name]:>9.1f}")


def _known_condition(condition: str) -> bool:
    name, _, cut = condition.partition(":")
    if cut:
        return name == "incomplete" and cut.isdigit()
    return name in ("clean", "noisy", "incomplete", "rotated")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--method", default="spcl", help="Laplacian (spcl, robust, pcdl)")
    parser.add_argument("--k", type=int, default=100, help="eigenpairs per cloud")
    parser.add_argument("--cache", type=Path,
                        default=Path(os.environ.get("PCSHAPE_BENCH_CACHE",
                                                    "/tmp/pcshape-retrieval-cache")),
                        help="folder of cached operators and eigensystems")
    parser.add_argument("--conditions", default="clean,noisy,incomplete",
                        help="comma-separated: clean, noisy, incomplete, rotated; "
                             "incomplete:J is the J-th other random cut (incomplete:0 = incomplete)")
    parser.add_argument("--scales", default="", metavar="LIST",
                        help="extra rows: feature_vector and hks_histogram with these scale= "
                             "options (comma-separated, e.g. box,pca_box,area,rms)")
    parser.add_argument("--fv", default=None, metavar="JSON",
                        help="extra feature_vector parameters, e.g. '{\"t\": 0.01}'")
    args = parser.parse_args(argv)
    ids = mesh_ids()
    import json

    fv_params = {} if args.fv is None else json.loads(args.fv)
    scales = [s for s in args.scales.split(",") if s]
    from pcshape.similarity.descriptors import SCALES

    bad = [s for s in scales if s not in SCALES] + \
        [c for c in args.conditions.split(",") if not _known_condition(c)]
    if bad:
        parser.error(f"unknown scale(s) or condition(s): {', '.join(bad)}")
    # load every pcshape module the run uses now, next to the fingerprint (memoised at its first
    # call), so that an edit of the sources during a long run cannot slip in under the same key
    import importlib

    for module in ("pcshape", "pcshape.cloud", "pcshape.io.mesh", "pcshape.operator",
                   "pcshape.operator.spcl", "pcshape.operator.robust", "pcshape.operator.pcdl",
                   "pcshape.spectrum", "pcshape.similarity", "pcshape.evaluate.retrieval"):
        importlib.import_module(module)
    print(f"cache {args.cache}, code {cache_version()}")
    total = time.perf_counter()
    nn = {}
    for condition in args.conditions.split(","):
        result = run_condition(condition, ids, method=args.method, k=args.k, cache=args.cache,
                               fv_params=fv_params, scales=scales)
        print_table(condition, result, method=args.method, k=args.k)
        nn[condition] = result["scores"]
        sys.stdout.flush()
    if "clean" in nn and "noisy" in nn:
        drop = nn["clean"]["feature_vector"].nearest_neighbor - nn["noisy"]["feature_vector"].nearest_neighbor
        print(f"\nfeature vector NN drop clean -> noisy: {drop:+.3f}")
    if "clean" in nn and "rotated" in nn:
        for name in nn["clean"]:
            a, b = nn["clean"][name], nn["rotated"][name]
            print(f"{name}: NN / FT clean {a.nearest_neighbor:.3f} / {a.first_tier:.3f}, "
                  f"rotated {b.nearest_neighbor:.3f} / {b.first_tier:.3f}")
    print(f"total {time.perf_counter() - total:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
