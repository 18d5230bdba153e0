"""Unevenly sampled meshes against the mesh's own spectrum: SPCL global / local and robust.

A held-out check of ``spcl(bandwidth="local")`` with a ground truth on real shapes. Each mesh
of ``shared/data/models`` (default: armadillo, cow, bunny) is sampled with a density that
varies smoothly along its longest bounding-box axis: a face is drawn with probability
∝ area · r^s, s ∈ [0, 1] its centroid's relative position along that axis, then a point
uniformly inside it (as ``pcshape.sample_mesh``), so the density runs r : 1 from one end
to the other (r = 1, 4, 16 by default; 1 is the even control). The cloud is normalised into
the unit box (``PointCloud.normalized()``) and the mesh's vertices with it.

The reference is the mesh's own intrinsic-Delaunay cotangent Laplacian
(``hks_ground_truth.subdivided_reference``: meshes under 30,000 vertices are first split by
midpoint subdivision, the same surface), its eigenvectors interpolated barycentrically to
the samples. For each operator the table gives, over the non-zero eigenvalues j = 1..20,
the mean and max of |λ_j / λ_j(mesh) - 1|, λ_1 / λ_1(mesh), and the Pearson correlation of
the HKS at t = 0.01 (100 modes each) with the mesh's. ``rho`` is the local bandwidth's
ρ range (``params["bandwidth_range"]``).

    python benchmarks/uneven_mesh.py                       # ~12 min on 2 cores (697 s)
    python benchmarks/uneven_mesh.py --models armadillo.obj --ratios 1,16 --n 15000

Clouds are at most 15,000 points; k = 100 modes.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

import pcshape
from pcshape import PointCloud

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hks_ground_truth as hgt  # noqa: E402  (the mesh reference and HKS helpers)

MODELS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "models"
OPERATORS = {"spcl": ("spcl", {}), "spcl-loc": ("spcl", {"bandwidth": "local"}),
             "robust": ("robust", {})}
MODES = 100
JMAX = 20


def uneven_sample(path: Path, n: int, ratio: float, seed: int):
    """``n`` points on the mesh at ``path``, density ∝ ``ratio``^s along the longest axis;
    returns (points, vertices, faces, face index), all in the file's coordinates."""
    import trimesh

    mesh = trimesh.load(path, process=False)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    axis = int(np.argmax(np.ptp(vertices, axis=0)))
    s = (tri[:, :, axis].mean(axis=1) - vertices[:, axis].min()) / np.ptp(vertices[:, axis])
    weight = area * float(ratio) ** s
    rng = np.random.default_rng(seed)
    face = rng.choice(len(faces), size=n, p=weight / weight.sum())
    u, v = np.sqrt(rng.random(n)), rng.random(n)
    bary = np.c_[1.0 - u, u * (1.0 - v), u * v]
    return np.einsum("ij,ijk->ik", bary, tri[face]), vertices, faces, face


def _normalised_uneven(ratio: float):
    """The ``sampler`` of ``hks_ground_truth.subdivided_reference`` (subdivision, child-face
    location, mesh eigenpairs, reused as they are) that samples unevenly."""
    def normalised(path: Path, n: int, seed: int):
        raw, vertices, faces, face = uneven_sample(path, n, ratio, seed)
        cloud = PointCloud(raw).normalized()
        lo, scale = raw.min(axis=0), float(np.ptp(raw, axis=0).max())
        if not np.allclose((raw - lo) / scale, cloud.points, atol=1e-12):
            raise SystemExit("PointCloud.normalized() is no longer (x - min) / max extent; "
                             "update uneven_mesh._normalised_uneven")
        return cloud, (vertices - lo) / scale, faces, face
    return normalised


def measure(path: Path, n: int, ratio: float, seed: int, t: float) -> list[str]:
    cloud, mesh_vals, mesh_phi, nv = hgt.subdivided_reference(
        path, n, MODES, seed, sampler=_normalised_uneven(ratio))
    truth = hgt.hks(mesh_vals, mesh_phi, t, MODES)
    ref = mesh_vals[1:JMAX + 1]
    rows = []
    for label, (method, kw) in OPERATORS.items():
        op = pcshape.laplacian(cloud, method=method, **kw)
        eig = pcshape.eigensystem(op, k=MODES)
        rel = eig.values[1:JMAX + 1] / ref
        err = np.abs(rel - 1.0)
        corr = hgt.pearson(hgt.hks(eig.values, eig.vectors, t, MODES), truth)
        rho = op.params.get("bandwidth_range") if kw.get("bandwidth") == "local" else None
        rho_text = f"{rho[0]:.2f}-{rho[1]:.2f}" if rho else ""
        rows.append(f"{path.name:14s} {ratio:5g}:1 {nv:8d} {label:8s} {err.mean():8.3f} "
                    f"{err.max():8.3f} {rel[0]:7.3f} {corr:8.3f} {rho_text:>10s}")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="armadillo.obj,cow.off,bunny.off",
                    help="comma-separated file names in shared/data/models")
    ap.add_argument("--ratios", default="1,4,16", help="density ratios end to end")
    ap.add_argument("--n", type=int, default=10000, help="samples per cloud (<= 15,000)")
    ap.add_argument("--t", type=float, default=0.01, help="HKS time (unit box)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not MODELS.exists():
        # a benchmark fails loudly without its data (../shared/data/README); tests skip
        print(f"shared data absent: {MODELS}", file=sys.stderr)
        return 1
    warnings.simplefilter("ignore")
    print(f"{args.n} samples, density r : 1 along the longest axis; against the mesh's "
          f"cotangent Laplacian: |λ_j/λ_j(mesh) - 1| over j = 1..{JMAX}, HKS t = {args.t} "
          f"Pearson ({MODES} modes)")
    print(f"{'model':14s} {'ratio':>7s} {'vertices':>8s} {'operator':8s} {'mean err':>8s} "
          f"{'max err':>8s} {'λ1 rel':>7s} {'HKS~mesh':>8s} {'rho':>10s}")
    for name in args.models.split(","):
        path = MODELS / name.strip()
        if not path.exists():
            print(f"{path}: no such model")
            continue
        for ratio in (float(r) for r in args.ratios.split(",")):
            for row in measure(path, args.n, ratio, args.seed, args.t):
                print(row, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
