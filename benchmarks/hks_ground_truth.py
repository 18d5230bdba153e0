"""The armadillo HKS at t = 0.001 against the surface's own: which point-cloud operator is right?

Issue 2 asks that the SPCL's HKS at t = 0.001 on 15,000 area samples of ``armadillo.obj``
correlate ≥ 0.9 with robust_laplacian's. This script measures both against a reference
that neither point cloud operator sees: the mesh itself. The mesh (43,243 vertices) gets
its intrinsic-Delaunay cotangent Laplacian (``robust_laplacian.mesh_laplacian``, a finite
element discretisation that converges on the true surface), its eigenvectors are
interpolated barycentrically to the sample points (each sample lies in a known face), and
the HKS of all three is compared with the same number of modes.

    python benchmarks/hks_ground_truth.py             # 150 / 300 / 600 modes (~3 min)
    python benchmarks/hks_ground_truth.py --shortcuts # + kernel pairs cut by mesh geodesics
    python benchmarks/hks_ground_truth.py --by-n 5000,15000,50000,100000   # low eigenvalues
    python benchmarks/hks_ground_truth.py --held-out   # every model of shared/data/models
    python benchmarks/hks_ground_truth.py --held-out --compare n_neighbors=16,slope_keep=2

``--shortcuts`` asks how much of the SPCL's gap to the surface comes from kernel pairs that
short-circuit it (a chord across a thin claw or a gap between two fingers). The mesh tells
the geodesic distance of every pair (Dijkstra over its edges, each sample joined to the
corners of its face), which a point cloud does not know; the SPCL is re-solved without the
pairs whose geodesic exceeds a multiple of the chord, and the same correlations are printed,
next to the same rule with geodesics taken on the cloud's own k-nearest-neighbour graph.

``--held-out`` asks whether a finding on the test's cloud holds elsewhere: the same check on
that cloud, then on the other samplings of the armadillo (seeds 1, 2) and on the other models. Their meshes are
coarser than 15,000 samples (2,032-7,229 vertices), too coarse for 300 converged modes, so
each is first split by midpoint subdivision, which keeps the very same polyhedral surface,
until it has at least 30,000 vertices. ``--compare`` adds SPCL settings (``name=value``
pairs, ``;`` between settings) next to the defaults.

Figures and their reading: docs/operator.md ("Against the surface's own HKS").
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

import pcshape
from pcshape import PointCloud

ROOT = Path(__file__).resolve().parents[1]
ARMADILLO = ROOT.parent / "shared" / "data" / "models" / "armadillo.obj"


def hks(values: np.ndarray, vectors: np.ndarray, t: float, modes: int) -> np.ndarray:
    return (np.exp(-values[:modes] * t)[None, :] * vectors[:, :modes] ** 2).sum(axis=1)


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


def _normalised_mesh(path: Path, n: int, seed: int):
    """The area samples normalised as the issue's test does, and the mesh's vertices under
    the same similarity transform, its faces and each sample's face."""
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
    return cloud, vertices, np.asarray(mesh.faces), sample.face_index


def mesh_reference(path: Path, n: int, modes: int, seed: int = 0):
    """Samples (normalised as the issue's test does), the mesh's eigenvalues, and its
    eigenvectors interpolated to the samples."""
    import robust_laplacian
    import trimesh

    cloud, vertices, faces, face_index = _normalised_mesh(path, n, seed)
    L, M = robust_laplacian.mesh_laplacian(vertices, faces)
    eig = pcshape.eigensystem((L.tocsr(), M.diagonal()), k=modes)
    corners = faces[face_index]
    bary = trimesh.triangles.points_to_barycentric(vertices[corners], cloud.points)
    phi = np.einsum("ij,ijk->ik", bary, eig.vectors[corners])
    return cloud, eig.values, phi, len(vertices)


def _pair_distances(graph, sources: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                    limit: float) -> np.ndarray:
    """Shortest-path length in ``graph`` from node ``sources[r]`` to node ``cols`` of every
    pair (rows sorted), bounded by ``limit`` (inf beyond)."""
    from scipy.sparse.csgraph import dijkstra

    n = len(sources)
    out = np.empty(len(rows))
    starts = np.searchsorted(rows, np.arange(n + 1))
    for a in range(0, n, 500):
        b = min(n, a + 500)
        d = dijkstra(graph, directed=False, indices=sources[a:b], limit=limit)
        for i in range(a, b):
            out[starts[i]:starts[i + 1]] = d[i - a, cols[starts[i]:starts[i + 1]]]
    return out


def shortcut_study(path: Path, op: Any, lambda_1: float, t: float, modes: int,
                   mesh_hks: np.ndarray, truth: np.ndarray, robust_hks: np.ndarray) -> None:
    """The SPCL ``op`` (λ_1 its first non-zero eigenvalue) re-solved without the kernel pairs
    whose geodesic exceeds a multiple of their chord: geodesics from the mesh, then from the
    cloud's own k-NN graphs."""
    import scipy.sparse as sp
    import trimesh
    from scipy.spatial import cKDTree

    n = len(op.points)
    cloud, vertices, faces, face_index = _normalised_mesh(path, n, 0)
    np.testing.assert_allclose(cloud.points, op.points, atol=1e-12)
    pts, nv = cloud.points, len(vertices)
    w = op.stiffness.tocoo()
    off = w.row < w.col
    rows, cols = w.row[off], w.col[off]
    order = np.argsort(rows, kind="stable")
    rows, cols = rows[order], cols[order]
    chord = np.linalg.norm(pts[rows] - pts[cols], axis=1)
    limit = 4.0 * float(chord.max())
    # the mesh's edges, plus each sample joined to the three corners of its face
    edges = trimesh.Trimesh(vertices, faces, process=False).edges_unique
    corners = faces[face_index]
    legs = np.linalg.norm(pts[:, None, :] - vertices[corners], axis=2)
    g = sp.coo_matrix((np.r_[np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1),
                             legs.ravel()],
                       (np.r_[edges[:, 0], nv + np.repeat(np.arange(n), 3)],
                        np.r_[edges[:, 1], corners.ravel()])), shape=(nv + n, nv + n)).tocsr()
    geodesic = {"mesh": _pair_distances(g.maximum(g.T), nv + np.arange(n), rows, nv + cols, limit)}
    for kk in (8, 12):
        dist, idx = cKDTree(pts).query(pts, kk + 1)
        g = sp.coo_matrix((dist[:, 1:].ravel(), (np.repeat(np.arange(n), kk), idx[:, 1:].ravel())),
                          shape=(n, n)).tocsr()
        geodesic[f"{kk}-NN graph"] = _pair_distances(g.maximum(g.T), np.arange(n), rows, cols,
                                                     limit)
    keep = op.params["slope_keep"] * op.epsilon
    print(f"\nSPCL without the kernel pairs whose geodesic exceeds r x the chord "
          f"({len(rows)} pairs; 'far': only chords longer than slope_keep = {keep:.4f}); "
          f"HKS t = {t}, {modes} modes")
    print("  geodesics from    rule          pairs cut  spcl~robust  spcl~mesh  spcl~mesh(all)  "
          "λ_1 / λ_1 before")
    for source, geo in geodesic.items():
        for r, far in ((1.5, True), (2.0, True), (2.0, False)):
            cut = (geo > r * chord) & ((chord > keep) if far else True)
            drop = sp.coo_matrix((np.ones(cut.sum()), (rows[cut], cols[cut])),
                                 shape=op.stiffness.shape).tocsr()
            drop = drop + drop.T
            s = op.stiffness - op.stiffness.multiply(drop)
            s = (s - sp.diags(np.asarray(s.sum(axis=1)).ravel())).tocsr()
            eig = pcshape.eigensystem((s, op.mass), k=modes)
            h = hks(eig.values, eig.vectors, t, modes)
            rule = f"r = {r}" + (", far" if far else "")
            print(f"  {source:16s}  {rule:12s}  {cut.mean():8.3%}  {pearson(h, robust_hks):11.3f}  "
                  f"{pearson(h, mesh_hks):9.3f}  {pearson(h, truth):14.3f}  "
                  f"{eig.values[1] / lambda_1:16.3f}")


def eigenvalues_by_n(path: Path, sizes: list[int], k: int = 51) -> None:
    """λ_j / λ_j of the mesh for both point-cloud operators as the sampling grows."""
    cols = (1, 2, 5, 10, 20, 50)
    print(f"\nlow eigenvalues / the mesh's, by number of area samples (j = "
          f"{', '.join(map(str, cols))}):")
    print(f"  {'samples':>8s}  {'spcl':^41s}  {'robust':^41s}")
    for n in sizes:
        cloud, mesh_vals, _, _ = mesh_reference(path, n, k)
        ours = pcshape.eigensystem(pcshape.spcl(cloud), k=k).values
        robust = pcshape.eigensystem(pcshape.laplacian(cloud, method="robust"), k=k).values
        a = " ".join(f"{ours[j] / mesh_vals[j]:6.3f}" for j in cols)
        b = " ".join(f"{robust[j] / mesh_vals[j]:6.3f}" for j in cols)
        print(f"  {n:8d}  {a}  {b}", flush=True)


# the test's own cloud first (seed 0), for the settings' figures there, then the held-out ones
HELD_OUT = [("armadillo.obj", 0), ("armadillo.obj", 1), ("armadillo.obj", 2), ("camel_b.obj", 0), ("bunny.off", 0),
            ("cow.off", 0), ("elephant.obj", 0), ("fertility.off", 0), ("cheburashka.off", 0),
            ("screwdriver.off", 0), ("fandisk.off", 0)]


def subdivided_reference(path: Path, n: int, modes: int, seed: int = 0, min_vertices: int = 30000,
                         sampler: Any = None):
    """As :func:`mesh_reference`, on the mesh split by midpoint subdivision (the same surface)
    until it has ``min_vertices``: each sample is placed in the child of its face that holds
    it (the children are coplanar with their parent, so barycentric coordinates find it).
    ``sampler(path, n, seed)``: the samples, as :func:`_normalised_mesh` returns them (the
    default; ``uneven_mesh.py`` passes an uneven one)."""
    import robust_laplacian
    import trimesh

    cloud, vertices, faces, face_index = (sampler or _normalised_mesh)(path, n, seed)
    parent = np.arange(len(faces))
    while len(vertices) < min_vertices:
        vertices, faces, children = trimesh.remesh.subdivide(vertices, faces, return_index=True)
        owner = np.empty(len(faces), dtype=np.int64)
        owner[np.concatenate(list(children.values()))] = np.repeat(
            np.fromiter(children.keys(), dtype=np.int64), [len(c) for c in children.values()])
        parent = parent[owner]
    order = np.argsort(parent, kind="stable")
    starts = np.searchsorted(parent[order], np.arange(parent.max() + 2))
    best, score = face_index.copy(), np.full(n, -np.inf)
    for c in range(int(np.diff(starts).max())):
        child = order[np.minimum(starts[face_index] + c, starts[face_index + 1] - 1)]
        inside = trimesh.triangles.points_to_barycentric(vertices[faces[child]], cloud.points).min(axis=1)
        better = inside > score
        best[better], score[better] = child[better], inside[better]
    L, M = robust_laplacian.mesh_laplacian(np.asarray(vertices), np.asarray(faces))
    eig = pcshape.eigensystem((L.tocsr(), M.diagonal()), k=modes)
    corners = faces[best]
    bary = trimesh.triangles.points_to_barycentric(vertices[corners], cloud.points)
    return cloud, eig.values, np.einsum("ij,ijk->ik", bary, eig.vectors[corners]), len(vertices)


def max_ipr(op: Any, eig: Any) -> float:
    m = op.mass
    return float((m.sum() * (m[:, None] * eig.vectors ** 4).sum(axis=0)).max())


def _settings(text: str | None) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = [{}]
    for item in filter(None, (text or "").split(";")):
        kw = {}
        for pair in item.split(","):
            name, value = pair.split("=")
            value = value.strip()
            try:
                kw[name.strip()] = int(value) if value.isdigit() else float(value)
            except ValueError:  # a word: bandwidth=local
                kw[name.strip()] = value
        out.append(kw)
    return out


def held_out(n: int, t: float, modes: int, settings: list[dict[str, Any]]) -> None:
    """HKS at ``t`` against the surface's (subdivided mesh) and robust_laplacian's, and the
    largest IPR, for each setting on every held-out cloud."""
    print(f"held-out clouds: {n} area samples, HKS t = {t}, {modes} modes; per setting: "
          f"Pearson ~ mesh / ~ robust, max IPR")
    names = ["defaults" if not kw else ",".join(f"{k}={v}" for k, v in kw.items()) for kw in settings]
    print(f"  {'model':18s} {'vertices':>8s} {'robust~mesh':>11s}  " + "  ".join(f"{x:>24s}" for x in names))
    for name, seed in HELD_OUT:
        path = ARMADILLO.parent / name
        if not path.exists():
            continue
        cloud, mesh_vals, mesh_phi, nv = subdivided_reference(path, n, modes, seed)
        truth = hks(mesh_vals, mesh_phi, t, modes)
        robust = pcshape.eigensystem(pcshape.laplacian(cloud, method="robust"), k=modes)
        rob = hks(robust.values, robust.vectors, t, modes)
        cells = []
        for kw in settings:
            op = pcshape.spcl(cloud, **kw)
            eig = pcshape.eigensystem(op, k=modes)
            h = hks(eig.values, eig.vectors, t, modes)
            cells.append(f"{pearson(h, truth):.3f} / {pearson(h, rob):.3f} / {max_ipr(op, eig):4.0f}")
        print(f"  {name + ':' + str(seed):18s} {nv:8d} {pearson(rob, truth):11.3f}  "
              + "  ".join(f"{c:>24s}" for c in cells), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=15000)
    ap.add_argument("--t", type=float, default=0.001)
    ap.add_argument("--modes", default="150,300,600")
    ap.add_argument("--shortcuts", action="store_true",
                    help="also re-solve the SPCL without the pairs that short-circuit the "
                         "surface (300 modes)")
    ap.add_argument("--by-n", default=None, metavar="N1,N2,...",
                    help="only print the low eigenvalues against the mesh's for these sample "
                         "counts")
    ap.add_argument("--held-out", action="store_true",
                    help="the same check on the armadillo's other samplings and the other "
                         "models, against their subdivided meshes (300 modes)")
    ap.add_argument("--compare", default=None, metavar="K=V,...;K=V,...",
                    help="with --held-out: SPCL settings to show beside the defaults")
    args = ap.parse_args(argv)
    if not ARMADILLO.exists():
        # a benchmark fails loudly without its data (../shared/data/README); tests skip
        print(f"shared data absent: {ARMADILLO}", file=sys.stderr)
        return 1
    if args.held_out:
        held_out(args.n, args.t, 300, _settings(args.compare))
        return 0
    if args.by_n:
        eigenvalues_by_n(ARMADILLO, [int(v) for v in args.by_n.split(",")])
        return 0
    modes = sorted(int(m) for m in args.modes.split(","))
    top = modes[-1]
    cloud, mesh_vals, mesh_phi, nv = mesh_reference(ARMADILLO, args.n, top)
    op = pcshape.spcl(cloud)
    ours = pcshape.eigensystem(op, k=top)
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
    for k in sorted({1, 2, 5, 10, 20, 50, 100, 200, 299, top - 1}):
        if k < top:
            print(f"  {k:5d}  {ours.values[k] / mesh_vals[k]:7.3f}  "
                  f"{robust.values[k] / mesh_vals[k]:7.3f}  {mesh_vals[k]:12.1f}")
    if args.shortcuts:
        m = min(300, top)
        shortcut_study(ARMADILLO, op, float(ours.values[1]), args.t, m,
                       hks(mesh_vals, mesh_phi, args.t, m),
                       truth, hks(robust.values, robust.vectors, args.t, m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
