"""Ground truth read off a triangle mesh for the edge, curvature and operator-accuracy tests."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def face_adjacency(V: np.ndarray, F: np.ndarray):
    """Interior edges as (vertex pair, face 1, face 2, dihedral angle in degrees)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    fid = np.tile(np.arange(len(F)), 3)
    key = e[:, 0] * len(V) + e[:, 1]
    order = np.argsort(key, kind="stable")
    key, fid, e = key[order], fid[order], e[order]
    same = key[1:] == key[:-1]
    f1, f2, ed = fid[:-1][same], fid[1:][same], e[:-1][same]
    dih = np.degrees(np.arccos(np.clip((fn[f1] * fn[f2]).sum(1), -1, 1)))
    return ed, f1, f2, dih


def dihedral_components(V, F, angle: float = 30.0) -> np.ndarray:
    """Component of each face: faces joined across edges whose dihedral angle is < angle."""
    _, f1, f2, dih = face_adjacency(V, F)
    ok = dih < angle
    g = sp.csr_matrix((np.ones(ok.sum()), (f1[ok], f2[ok])), shape=(len(F), len(F)))
    return connected_components(g, directed=False)[1]


def distance_to_sharp_edges(V, F, points, angle: float = 30.0, step: float = 1e-3):
    """Distance of each point to the mesh edges with dihedral angle > angle (to ``step``)."""
    ed, _, _, dih = face_adjacency(V, F)
    A, B = V[ed[dih > angle, 0]], V[ed[dih > angle, 1]]
    m = np.maximum(2, np.ceil(np.linalg.norm(B - A, axis=1) / step).astype(int))
    samples = np.concatenate([A[i] + np.linspace(0, 1, m[i])[:, None] * (B[i] - A[i])
                              for i in range(len(A))])
    return cKDTree(samples).query(points)[0]


def ground_truth_bench():
    """benchmarks/hks_ground_truth.py as a module, so that test and benchmark measure the
    same thing (the mesh's own spectrum, interpolated to its area samples)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "hks_ground_truth.py"
    spec = importlib.util.spec_from_file_location("hks_ground_truth", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench
