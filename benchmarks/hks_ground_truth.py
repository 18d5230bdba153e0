"""The armadillo HKS at t = 0.001 against the surface's own: which point-cloud operator is right?

Issue 2 asks that the SPCL's HKS at t = 0.001 on 15,000 area samples of ``armadillo.obj``
correlate ≥ 0.9 with robust_laplacian's. This script measures both against a reference
that neither point cloud operator sees: the mesh itself. The mesh (43,243 vertices) gets
its intrinsic-Delaunay cotangent Laplacian (``robust_laplacian.mesh_laplacian``, a finite
element discretisation that converges on the true surface), its eigenvectors are
interpolated barycentrically to the sample points (each sample lies in a known face), and
the HKS of all three is compared with the same number of modes.

    python benchmarks/hks_ground_truth.py             # 150 / 300 / 600 modes (~3 min)

Figures and their reading: docs/operator.md ("Against the surface's own HKS").
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import pcshape
from pcshape import PointCloud

ROOT = Path(__file__).resolve().parents[1]
ARMADILLO = ROOT.parent / "shared" / "data" / "models" / "armadillo.obj"


def hks(values: np.ndarray, vectors: np.ndarray, t: float, modes: int) -> np.ndarray:
    return (np.exp(-values[:modes] * t)[None, :] * vectors[:, :modes] ** 2).sum(axis=1)


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


def mesh_reference(path: Path, n: int, modes: int, seed: int = 0):
    """Samples (normalised as the issue's test does), the mesh's eigenvalues, and its
    eigenvectors interpolated to the samples."""
    import robust_laplacian
    import trimesh

    mesh = trimesh.load(path, process=False)
    sample = pcshape.sample_mesh(path, n, method="area", seed=seed)
    raw = sample.cloud.points
    cloud = PointCloud(raw).normalized()
    # the same similarity transform for the mesh's vertices
    lo, scale = raw.min(axis=0), float(np.ptp(raw, axis=0).max())
    if not np.allclose((raw - lo) / scale, cloud.points, atol=1e-12):
        raise SystemExit("PointCloud.normalized() is no longer (x - min) / max extent; "
                         "update mesh_reference")
    vertices = (np.asarray(mesh.vertices) - lo) / scale
    faces = np.asarray(mesh.faces)
    L, M = robust_laplacian.mesh_laplacian(vertices, faces)
    eig = pcshape.eigensystem((L.tocsr(), M.diagonal()), k=modes)
    corners = faces[sample.face_index]
    bary = trimesh.triangles.points_to_barycentric(vertices[corners], cloud.points)
    phi = np.einsum("ij,ijk->ik", bary, eig.vectors[corners])
    return cloud, eig.values, phi, len(vertices)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=15000)
    ap.add_argument("--t", type=float, default=0.001)
    ap.add_argument("--modes", default="150,300,600")
    args = ap.parse_args(argv)
    if not ARMADILLO.exists():
        print(f"shared data absent: {ARMADILLO}")
        return 0
    modes = sorted(int(m) for m in args.modes.split(","))
    top = modes[-1]
    cloud, mesh_vals, mesh_phi, nv = mesh_reference(ARMADILLO, args.n, top)
    ours = pcshape.eigensystem(pcshape.spcl(cloud), k=top)
    robust = pcshape.eigensystem(pcshape.laplacian(cloud, method="robust"), k=top)
    truth = hks(mesh_vals, mesh_phi, args.t, top)
    print(f"armadillo, {args.n} area samples (unit box); reference: the mesh's cotangent "
          f"Laplacian on its {nv} vertices, {top} modes interpolated to the samples")
    print(f"HKS t = {args.t} Pearson correlation, each with the same number of modes:")
    print("  modes   spcl~robust  spcl~mesh  robust~mesh   spcl~mesh(all)  robust~mesh(all)")
    for m in modes:
        a = hks(ours.values, ours.vectors, args.t, m)
        b = hks(robust.values, robust.vectors, args.t, m)
        c = hks(mesh_vals, mesh_phi, args.t, m)
        print(f"  {m:5d}   {pearson(a, b):11.3f}  {pearson(a, c):9.3f}  {pearson(b, c):11.3f}"
              f"   {pearson(a, truth):14.3f}  {pearson(b, truth):16.3f}")
    print("eigenvalue / mesh eigenvalue:")
    print("      k     spcl   robust      mesh λ_k")
    for k in (1, 2, 5, 10, 20, 50, 100, 200, 299, top - 1):
        if k < top:
            print(f"  {k:5d}  {ours.values[k] / mesh_vals[k]:7.3f}  "
                  f"{robust.values[k] / mesh_vals[k]:7.3f}  {mesh_vals[k]:12.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
