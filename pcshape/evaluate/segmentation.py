"""The Princeton segmentation benchmark's metrics (Chen, Golovinskiy, Funkhouser 2009).

Two per-face segmentations of one triangle mesh are compared with the benchmark's four
metrics, following its own C++ evaluation code (``segeval``):

* **Cut Discrepancy** (CD): the cut vertices of a segmentation are the endpoints of the mesh
  edges whose two faces carry different labels. Distances are shortest paths along mesh edges
  (Dijkstra, edge lengths) from the other segmentation's cut vertices; CD is the mean of those
  distances over the cut vertices of *both* segmentations pooled,
  ``(Σ_{v∈C2} d(v, C1) + Σ_{v∈C1} d(v, C2)) / (|C1| + |C2|)``, divided by the mesh's average
  radius (area-weighted mean distance of face centroids to the area-weighted centroid).
  Undefined (``nan``) when either segmentation has no cut; vertices that cannot reach the
  other cut (disconnected meshes) are left out.
* **Hamming distance** (HD), area-weighted: each segment of one segmentation is matched to the
  segment of the other it overlaps most; ``Rm = D_H(S1⇒S2)/‖S‖`` (missing rate, S2 the
  reference), ``Rf = D_H(S2⇒S1)/‖S‖`` (false-alarm rate), ``HD = (Rm + Rf)/2``.
* **Rand Index**, over faces, reported as ``1 − RI`` =
  ``(Σ_i C(a_i,2) + Σ_j C(b_j,2) − 2 Σ_ij C(n_ij,2)) / C(N,2)``. (The C++ divides by
  ``(N−1)/2`` in integer arithmetic; we use the exact ``C(N,2)``, a difference of O(1/N).)
* **Consistency Error** over faces (Martin et al. 2001): with
  ``E(S1,S2,f) = |R(S1,f) \\ R(S2,f)| / |R(S1,f)|``, ``GCE = min(Σ_f E12, Σ_f E21)/N`` and
  ``LCE = Σ_f min(E12, E21)/N``; both are 0 when either segmentation is trivial (one segment,
  or one segment per face), as in the benchmark.

The benchmark reads a segmentation as the connected components of equally labelled faces;
:func:`split_components` does the same, and :func:`score` applies it when
``split_components=True``.

**Labels, one rule for every function.** A segment id is an integer ≥ 0 of any size (signed or
unsigned 64-bit, or a whole float); the metrics see only which faces share an id, so ids are
renumbered, never cast to int64 (a uint64 id ≥ 2**63 used to wrap to a negative one). −1 marks
an unlabelled face, point or sample; any other negative id is a ``ValueError`` everywhere (it
used to be unlabelled in :func:`compare` / :func:`score` and an ordinary segment in the
standalone metrics). Where −1 goes:

* :func:`point_labels_to_faces`, :func:`sample_labels_to_faces`: −1 does not vote; a face with
  no vote is filled from its neighbours (``fill=True``) or stays −1. Their output is int64, so
  input ids beyond int64 are refused.
* :func:`compare`, :func:`score`, :class:`MeshScorer`: a *predicted* face −1 takes an adjacent
  face's label (with a warning); a reference (human) face −1 is refused.
* the standalone metrics (:func:`rand_index_error`, :func:`consistency_error`,
  :func:`hamming_distance`, :func:`cut_discrepancy`) and :func:`split_components` need a
  complete labelling and refuse −1: resolve it first, or leave those items out of both
  labelings.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from .._args import user_stacklevel


# ----------------------------------------------------------------------------- mesh helpers
def _mesh_arrays(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(mesh, tuple) and len(mesh) == 2:
        v, f = mesh
    else:
        v = getattr(mesh, "vertices", None)
        if v is None:
            v = getattr(mesh, "points", None)
        f = getattr(mesh, "faces", None)
        if v is None or f is None:
            # None died in "'NoneType' object has no attribute 'points'", a PointCloud in
            # "... no attribute 'faces'"
            what = type(mesh).__name__ + (" (a point cloud: it has no faces)" if v is not None
                                          else "")
            raise TypeError("mesh must be a Mesh (pcshape.read_mesh), a trimesh.Trimesh or a "
                            f"(vertices, faces) pair, got {what}")
    try:
        v = np.asarray(v, dtype=np.float64)
        f = np.asarray(f)
    except (TypeError, ValueError):
        raise ValueError("mesh must have (n, 3) vertices and (m, 3) triangle faces, got "
                         "arrays that are not numbers") from None
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError("mesh must have (n, 3) vertices and (m, 3) triangle faces")
    if f.size and f.dtype.kind not in "iu":
        with np.errstate(invalid="ignore"):
            whole = f.dtype.kind == "f" and bool(np.all(np.isfinite(f) & (f == np.round(f))))
        if not whole:
            raise ValueError(f"mesh faces must be integer vertex indices, got {f.dtype} values "
                             "that are not")
    f = f.astype(np.int64, copy=False)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"mesh faces refer to vertices {int(f.min())}..{int(f.max())}, but the "
                         f"mesh has {len(v)} vertices")
    return v, f


def _face_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def _edge_faces(f: np.ndarray, labels: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique undirected edges ``(u, v)`` and the pairs of faces that share an edge.

    Returns ``(edges (E, 2), pair_faces (P, 2), pair_edge (P,))``; a manifold edge gives one
    pair, an edge with k faces gives k − 1 pairs (a chain), a boundary edge none. With
    ``labels`` the chain of each edge runs through its faces in label order, so the equally
    labelled faces of a non-manifold edge are consecutive and the chain joins every pair of
    them (in face order, faces labelled [0, 1, 0] on one edge gave the pairs 0–1 and 1–2 and
    never joined the two 0s); still k − 1 pairs, not the k(k − 1)/2 of all pairs.
    """
    m = len(f)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    face_of = np.tile(np.arange(m), 3)
    edges, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.ravel()
    order = (np.argsort(inv, kind="stable") if labels is None
             else np.lexsort((labels[face_of], inv)))
    inv_s, face_s = inv[order], face_of[order]
    same = inv_s[1:] == inv_s[:-1]
    pairs = np.stack([face_s[:-1][same], face_s[1:][same]], axis=1)
    return edges, pairs, inv_s[:-1][same]


_INT64_MAX = np.iinfo(np.int64).max


def _whole(values: Any, what: str) -> np.ndarray:
    """Raveled integer, bool or whole-float values (ids, not scores), in their own dtype."""
    lab = np.asarray(values).ravel()
    if lab.dtype.kind not in "iub":
        with np.errstate(invalid="ignore"):
            integral = lab.dtype.kind == "f" and bool(np.all(np.isfinite(lab) & (lab == np.round(lab))))
        if not integral:
            raise ValueError(f"{what} labels must be integers (segment ids), got {lab.dtype} "
                             "values that are not")
    return lab


def _beyond_int64(lab: np.ndarray) -> bool:
    """Whether a cast to int64 would wrap (uint64 ≥ 2**63) or be undefined (floats)."""
    if not lab.size:
        return False
    if lab.dtype.kind == "u":
        return bool(lab.max() > np.uint64(_INT64_MAX))
    if lab.dtype.kind == "f":
        return bool(lab.max() >= 2.0 ** 63 or lab.min() < -2.0 ** 63)
    return False


def _refuse_negatives(lab: np.ndarray, what: str) -> None:
    """Negative ids other than −1 (the one unlabelled mark) are an error."""
    if lab.size and lab.min() < -1:
        bad = lab[lab < -1]
        raise ValueError(f"{what} labels hold {len(bad)} negative ids below -1 (e.g. "
                         f"{int(bad[0])}): segment ids are >= 0 and only -1 marks an unlabelled "
                         "item")


def _integral_labels(labels: Any, what: str) -> np.ndarray:
    """Labels as int64 under the module's rule: ids ≥ 0, −1 unlabelled, nothing else.

    For the functions that return labels (int64): ids beyond int64 are refused rather than
    wrapped.
    """
    lab = _whole(labels, what)
    if _beyond_int64(lab):
        raise ValueError(f"{what} labels reach {lab.max()}, beyond int64 (the type of the face "
                         "labels returned): renumber them first, e.g. "
                         "np.unique(labels, return_inverse=True)[1]")
    lab = lab.astype(np.int64, copy=False)
    _refuse_negatives(lab, what)
    return lab


def _faces_array(faces: Any) -> np.ndarray:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and f.dtype.kind not in "iu"):
        raise ValueError(f"faces must be an (m, 3) integer array of vertex indices, got shape "
                         f"{f.shape} of {f.dtype}")
    return f.astype(np.int64, copy=False)


def _renumber(lab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ids, index)``: the distinct values of a non-negative int64 array, ascending, and
    each entry's position among them (``lab == ids[index]``)."""
    if len(lab) and lab.max() < 4 * len(lab) + 1024:
        # small ids (the usual case): O(n) relabelling instead of a sort
        present = np.bincount(lab) > 0
        return np.flatnonzero(present), (np.cumsum(present) - 1)[lab]
    ids, index = np.unique(lab, return_inverse=True)
    return ids, index.ravel().astype(np.int64)


def _compact(labels: Any, n: int, what: str) -> np.ndarray:
    """A complete labelling of n items renumbered 0..K−1 (the metrics' input): ids of any size,
    −1 (unlabelled) refused."""
    lab = _whole(labels, what)
    if len(lab) != n:
        raise ValueError(f"{what} has {len(lab)} labels for {n} faces")
    if _beyond_int64(lab):
        # uint64 ids >= 2**63 (or huge whole floats): renumber the values themselves, which a
        # cast to int64 would have wrapped to negative ids
        if lab.dtype.kind == "f" and lab.min() < 0:
            raise ValueError(f"{what} labels hold negative ids ({lab.min():g}): segment ids "
                             "are >= 0")
        return np.unique(lab, return_inverse=True)[1].ravel().astype(np.int64)
    lab = lab.astype(np.int64, copy=False)
    if lab.size and lab.min() < 0:
        _refuse_negatives(lab, what)
        raise ValueError(
            f"{what}: {int((lab == -1).sum())} of {n} labels are -1 (unlabelled), and this "
            "metric needs every item labelled: compare/score fill unlabelled predicted faces "
            "from their neighbours, point_labels_to_faces(fill=True) fills them, or leave "
            "those items out of both labelings")
    return _renumber(lab)[1]


def split_components(faces: Any, labels: Any) -> np.ndarray:
    """Relabel so that every segment is one edge-connected component of equally labelled faces.

    Parameters
    ----------
    faces : (m, 3) int
        The mesh's triangles.
    labels : (m,) int
        One label per face, ids ≥ 0 (−1, unlabelled, is refused: resolve it first).

    Returns
    -------
    (m,) int64
        Component labels 0..K−1. Faces are joined across every edge they share with an
        equally labelled face, non-manifold edges (three or more faces) included.
    """
    f = np.asarray(faces, dtype=np.int64)
    lab = _compact(labels, len(f), "labels")
    _, pairs, _ = _edge_faces(f, lab)
    keep = lab[pairs[:, 0]] == lab[pairs[:, 1]]
    p = pairs[keep]
    m = len(f)
    g = sp.csr_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(m, m))
    _, comp = connected_components(g, directed=False)
    return _compact(comp, m, "components")


_split = split_components  # score() has a keyword of the same name


# --------------------------------------------------------------------------- labels to faces
def _fill_unlabelled(f: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Give faces labelled −1 the label of an adjacent labelled face, repeatedly."""
    lab = labels.copy()
    if (lab >= 0).all() or not (lab >= 0).any():
        return lab
    _, pairs, _ = _edge_faces(f)
    a, b = pairs[:, 0], pairs[:, 1]
    while True:
        missing = lab < 0
        if not missing.any():
            break
        ab = missing[a] & ~missing[b]
        ba = missing[b] & ~missing[a]
        if not (ab.any() or ba.any()):
            break  # faces in components with no label at all stay −1
        lab[a[ab]] = lab[b[ab]]
        lab[b[ba]] = lab[a[ba]]
    return lab


def point_labels_to_faces(faces: Any, point_labels: Any, *, fill: bool = True) -> np.ndarray:
    """Each face takes the most common label of its three vertices (Matlab's ``mode``).

    Ties (three different labels) go to the smallest label, as ``mode`` does. Vertex labels
    −1 (unassigned points) do not vote; a face with no labelled vertex takes an adjacent
    face's label when ``fill`` is true, else −1.

    Parameters
    ----------
    faces : (m, 3) int
        The mesh's triangles (vertex indices).
    point_labels : (nv,) int
        One label per mesh vertex (e.g. a segmentation of the mesh's vertices as a cloud):
        ids ≥ 0 within int64, −1 unassigned; other negative ids are a ``ValueError``.
    fill : bool
        Fill faces without a labelled vertex from their neighbours (default True).

    Returns
    -------
    (m,) int64
        One label per face.
    """
    f = _faces_array(faces)
    pl = _integral_labels(point_labels, "point")
    if f.size and (f.min() < 0 or f.max() >= len(pl)):
        raise ValueError(f"{len(pl)} point labels for faces that index vertices "
                         f"{int(f.min())}..{int(f.max())}: one label per mesh vertex is needed")
    v = pl[f]  # (m, 3)
    s = np.sort(v, axis=1)
    out = np.full(len(f), -1, dtype=np.int64)
    # a label held by two or three vertices wins; otherwise the smallest valid label
    pair01 = (s[:, 0] == s[:, 1]) & (s[:, 0] >= 0)
    pair12 = (s[:, 1] == s[:, 2]) & (s[:, 1] >= 0)
    smallest_valid = np.where(s[:, 0] >= 0, s[:, 0], np.where(s[:, 1] >= 0, s[:, 1], s[:, 2]))
    out[:] = smallest_valid
    out[pair12] = s[pair12, 1]
    out[pair01] = s[pair01, 0]
    return _fill_unlabelled(f, out) if fill else out


def sample_labels_to_faces(faces: Any, face_index: Any, sample_labels: Any, *,
                           fill: bool = True) -> np.ndarray:
    """Labels of area samples to faces: the most common label of the samples drawn from each face.

    ``face_index[i]`` is the face sample i came from (as :func:`pcshape.sample_mesh` records).
    Ties go to the smallest label; faces without a labelled sample take an adjacent face's
    label when ``fill`` is true, else −1.

    Parameters
    ----------
    faces : (m, 3) int
        The mesh's triangles.
    face_index : (s,) int
        The face of each sample, in 0..m−1 (``MeshSample.face_index``).
    sample_labels : (s,) int
        One label per sample: ids ≥ 0 within int64 (any size there), −1 unassigned (does
        not vote); other negative ids are a ``ValueError``.
    fill : bool
        Fill faces without a labelled sample from their neighbours (default True).

    Returns
    -------
    (m,) int64
        One label per face.
    """
    f = _faces_array(faces)
    fi = _whole(face_index, "face_index")
    sl = _integral_labels(sample_labels, "sample")
    if len(fi) != len(sl):
        raise ValueError(f"{len(fi)} face indices for {len(sl)} sample labels")
    if len(fi) and (fi.min() < 0 or fi.max() >= len(f)):
        raise ValueError(f"face_index holds {int(fi.min())}..{int(fi.max())} for {len(f)} faces")
    fi = fi.astype(np.int64, copy=False)
    ok = sl >= 0
    fi, sl = fi[ok], sl[ok]
    out = np.full(len(f), -1, dtype=np.int64)
    if len(sl):
        # count over the distinct labels, not over 0..max: with ids near 1e15 the sort key
        # face * (max + 1) + label passed 2**63 and 185 of 9408 faces came back -1. Ascending
        # ids keep "smallest label on ties"; the key now stays below faces * samples.
        ids, sl = _renumber(sl)
        k = len(ids)
        counts = sp.csr_matrix((np.ones(len(sl)), (fi, sl)), shape=(len(f), k)).toarray() \
            if len(f) * k <= 5e7 else None
        if counts is not None:
            has = counts.sum(axis=1) > 0
            out[has] = ids[np.argmax(counts[has], axis=1)]  # argmax: first (smallest) on ties
        else:  # large: sort (face, label) pairs and take the longest run per face
            key = fi * k + sl
            uniq, cnt = np.unique(key, return_counts=True)
            face_u, lab_u = uniq // k, uniq % k
            order = np.lexsort((lab_u, -cnt, face_u))
            face_o = face_u[order]
            first = np.r_[True, face_o[1:] != face_o[:-1]]
            out[face_o[first]] = ids[lab_u[order][first]]
    return _fill_unlabelled(f, out) if fill else out


def _unlabelled_resolved(f: np.ndarray, labels: Any, what: str) -> np.ndarray:
    """A predicted face labeling with its unlabelled faces (label −1; other negative ids are
    refused) given labels, so that every metric sees a partition of the faces.

    The benchmark's labelings have no −1; pcshape writes it for dropped points
    (:func:`pcshape.remove_small_segments`) and :func:`point_labels_to_faces` for faces
    without a labelled vertex. They used to be scored as one ordinary segment (an all −1
    prediction got 1 − RI = 0.667 against a two-part reference). Now an unlabelled face takes
    an adjacent labelled face's label (the ``fill`` rule of :func:`point_labels_to_faces`);
    faces still unlabelled, whole edge-connected parts of the mesh without any label, become
    one segment per part. A :class:`~pcshape.PcshapeWarning` says how many faces were
    resolved; a labeling with no labelled face is a ``ValueError``.
    """
    lab = _whole(labels, what)
    if len(lab) != len(f):
        raise ValueError(f"{what} has {len(lab)} labels for {len(f)} faces")
    if _beyond_int64(lab):
        if lab.dtype.kind != "f":  # uint64 ids >= 2**63 hold no -1: renumbered, not wrapped
            return _compact(lab, len(f), what)
        # whole floats past int64 beside -1: the ids renumbered, -1 kept for the fill (it was
        # refused as a negative id, while the same labels with small ids were filled)
        neg = lab < 0
        _refuse_negatives(np.where(neg, np.maximum(lab, -2.0), 0.0).astype(np.int64), what)
        ids = np.full(len(lab), -1, dtype=np.int64)
        ids[~neg] = np.unique(lab[~neg], return_inverse=True)[1].ravel()
        lab = ids
    lab = lab.astype(np.int64, copy=False)
    _refuse_negatives(lab, what)
    free = lab < 0
    if not free.any():
        return lab
    if free.all():
        raise ValueError(f"{what} labels every one of the {len(lab)} faces -1 (unlabelled): "
                         "there is no segmentation to score")
    lab = _fill_unlabelled(f, np.where(free, -1, lab))
    rest = lab < 0
    if rest.any():  # parts of the mesh with no label at all: one segment each
        _, pairs, _ = _edge_faces(f)
        p = pairs[rest[pairs[:, 0]] & rest[pairs[:, 1]]]
        m = len(f)
        g = sp.csr_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(m, m))
        _, comp = connected_components(g, directed=False)
        lab[rest] = lab.max() + 1 + np.unique(comp[rest], return_inverse=True)[1].ravel()
    import warnings

    from ..errors import PcshapeWarning

    warnings.warn(f"{what}: {int(free.sum())} of {len(lab)} faces are unlabelled (-1); "
                  f"{int(free.sum() - rest.sum())} took an adjacent face's label"
                  + (f", {int(rest.sum())} in parts of the mesh with no label at all are one "
                     "segment per part" if rest.any() else ""), PcshapeWarning,
                     stacklevel=user_stacklevel())
    return lab


# ---------------------------------------------------------------------------------- metrics
def _contingency(a: np.ndarray, b: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    na, nb = int(a.max()) + 1, int(b.max()) + 1
    return np.bincount(a * nb + b, weights=weights, minlength=na * nb).reshape(na, nb)


def _two_labelings(a: Any, b: Any) -> tuple[np.ndarray, np.ndarray]:
    """Two labelings of the same faces, compacted; empty ones are refused (the Rand index
    scored them 0.0, a perfect score for nothing; the consistency error died in a
    zero-size reduction)."""
    a = _compact(a, len(np.ravel(a)), "a")
    b = _compact(b, len(a), "b")
    if len(a) == 0:
        raise ValueError("a and b are empty: the metric needs at least one labelled face")
    return a, b


def rand_index_error(a: Any, b: Any) -> float:
    """``1 − RI`` between two labelings of the same faces (counts of faces).

    Parameters
    ----------
    a, b : (m,) int
        Two labelings of the same m faces (ids ≥ 0 of any size, or whole floats;
        −1, unlabelled, is a ``ValueError``: see the module notes).

    Returns
    -------
    float
        In [0, 1]; 0 for identical partitions.
    """
    a, b = _two_labelings(a, b)
    n = len(a)
    if n < 2:
        return 0.0
    c2 = lambda x: x * (x - 1) / 2.0  # noqa: E731
    nij = _contingency(a, b).astype(np.float64)
    num = c2(nij.sum(axis=1)).sum() + c2(nij.sum(axis=0)).sum() - 2.0 * c2(nij).sum()
    return float(num / c2(float(n)))


def consistency_error(a: Any, b: Any) -> tuple[float, float]:
    """``(GCE, LCE)`` between two labelings of the same faces (counts of faces).

    Parameters
    ----------
    a, b : (m,) int
        Two labelings of the same m faces (ids ≥ 0 of any size, or whole floats;
        −1, unlabelled, is a ``ValueError``: see the module notes).

    Returns
    -------
    (float, float)
        Both in [0, 1]; (0, 0) when either labeling is trivial.
    """
    a, b = _two_labelings(a, b)
    n = len(a)
    nij = _contingency(a, b).astype(np.float64)
    s1, s2 = nij.shape
    if s1 in (1, n) or s2 in (1, n):
        return 0.0, 0.0
    size_a = nij.sum(axis=1, keepdims=True)
    size_b = nij.sum(axis=0, keepdims=True)
    e12 = 1.0 - nij / size_a
    e21 = 1.0 - nij / size_b
    gce = min(float((e12 * nij).sum()), float((e21 * nij).sum())) / n
    lce = float((np.minimum(e12, e21) * nij).sum()) / n
    return gce, lce


def hamming_distance(mesh: Any, a: Any, b: Any) -> tuple[float, float, float]:
    """Area-weighted ``(HD, Rm, Rf)`` with ``b`` the reference (Huang & Dom 1995).

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh or (vertices, faces)
        A triangle mesh ((n, 3) vertices, (m, 3) faces).
    a : (m,) int
        The labeling scored, one label per face (ids ≥ 0; −1 is a ``ValueError``).
    b : (m,) int
        The reference labeling, likewise.

    Returns
    -------
    (float, float, float)
        ``HD = (Rm + Rf)/2``, the missing rate ``Rm`` and the false-alarm rate ``Rf``.
    """
    v, f = _mesh_arrays(mesh)
    a = _compact(a, len(f), "a")
    b = _compact(b, len(f), "b")
    area = _face_areas(v, f)
    return _hamming(_contingency(a, b, area), float(area.sum()))


def _hamming(inter: np.ndarray, total: float) -> tuple[float, float, float]:
    """``(HD, Rm, Rf)`` from the area contingency table (rows: scored, columns: reference)."""
    if total <= 0:
        return 0.0, 0.0, 0.0
    # D_H(S1⇒S2): for every reference segment, its area outside its best-matching S1 segment.
    # The clip keeps round-off (the summed overlaps can exceed the summed areas by an ulp)
    # from giving a rate of -5e-16.
    rm = min(max((total - float(inter.max(axis=0).sum())) / total, 0.0), 1.0)
    rf = min(max((total - float(inter.max(axis=1).sum())) / total, 0.0), 1.0)
    return (rm + rf) / 2.0, rm, rf


def average_radius(mesh: Any) -> float:
    """Area-weighted mean distance from face centroids to the area-weighted centroid.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh or (vertices, faces)
        A triangle mesh ((n, 3) vertices, (m, 3) faces).
    """
    v, f = _mesh_arrays(mesh)
    area = _face_areas(v, f)
    cent = v[f].mean(axis=1)
    total = area.sum()
    if total <= 0:
        return float(np.linalg.norm(v - v.mean(axis=0), axis=1).mean())
    c = (cent * area[:, None]).sum(axis=0) / total
    return float((area * np.linalg.norm(cent - c, axis=1)).sum() / total)


class _MeshGraph:
    """Edges, face adjacency and the edge-length graph of a mesh, built once per mesh."""

    def __init__(self, mesh: Any):
        self.v, self.f = _mesh_arrays(mesh)
        self.edges, self.pairs, self.pair_edge = _edge_faces(self.f)
        nv = len(self.v)
        length = np.linalg.norm(self.v[self.edges[:, 0]] - self.v[self.edges[:, 1]], axis=1)
        g = sp.csr_matrix((np.maximum(length, 1e-300), (self.edges[:, 0], self.edges[:, 1])),
                          shape=(nv, nv))
        self.graph = g.maximum(g.T).tocsr()
        self.radius = average_radius((self.v, self.f))
        self.area = _face_areas(self.v, self.f)

        self._cuts: dict[bytes, tuple[np.ndarray, np.ndarray | None]] = {}

    def cuts(self, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Cut vertices of a labeling and every vertex's distance to them (cached per labeling,
        so scoring against many references runs Dijkstra once per segmentation)."""
        key = labels.tobytes()
        hit = self._cuts.get(key)
        if hit is None:
            cut = labels[self.pairs[:, 0]] != labels[self.pairs[:, 1]]
            verts = np.unique(self.edges[np.unique(self.pair_edge[cut])].ravel())
            dist = (dijkstra(self.graph, directed=False, indices=verts, min_only=True)
                    if len(verts) else None)
            hit = self._cuts[key] = (verts, dist)
        return hit


def cut_discrepancy(mesh: Any, a: Any, b: Any, *, _graph: _MeshGraph | None = None) -> float:
    """Cut Discrepancy between two face labelings (see the module notes); ``nan`` if a has no cut.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh or (vertices, faces)
        A triangle mesh ((n, 3) vertices, (m, 3) faces).
    a, b : (m,) int
        Two labelings of the same m faces (ids ≥ 0 of any size, or whole floats;
        −1, unlabelled, is a ``ValueError``: see the module notes).

    Returns
    -------
    float
        CD in units of the mesh's average radius; ``nan`` when either labeling has no cut.
    """
    g = _graph if _graph is not None else _MeshGraph(mesh)
    a = _compact(a, len(g.f), "a")
    b = _compact(b, len(g.f), "b")
    ca, da = g.cuts(a)  # cut vertices, and every vertex's distance to them
    cb, db = g.cuts(b)
    if len(ca) == 0 or len(cb) == 0 or g.radius <= 0:
        return float("nan")
    vals = np.concatenate([da[cb], db[ca]])
    vals = vals[np.isfinite(vals)]
    if len(vals) == 0:
        return float("nan")
    return float(vals.mean() / g.radius)


# ----------------------------------------------------------------------------------- scoring
@dataclass(frozen=True)
class SegmentationScore:
    """The benchmark's metrics for one segmentation (averaged over references by :func:`score`).

    ``cd`` Cut Discrepancy, ``hd`` Hamming distance with its ``rm`` (missing rate) and ``rf``
    (false-alarm rate), ``ri`` the Rand Index error 1 − RI, ``gce``/``lce`` the consistency
    errors; ``n`` the number of references averaged (``cd`` over those where it is defined).

    Attributes
    ----------
    cd, hd, rm, rf, ri, gce, lce : float
        The metrics above (``cd`` is ``nan`` where undefined).
    n : int
        Number of references averaged (default 1).
    """

    cd: float
    hd: float
    rm: float
    rf: float
    ri: float
    gce: float
    lce: float
    n: int = 1

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


METRICS = ("cd", "hd", "rm", "rf", "ri", "gce", "lce")


def compare(mesh: Any, predicted: Any, reference: Any, *, _graph: _MeshGraph | None = None
            ) -> SegmentationScore:
    """All four metrics between one predicted and one reference face labeling.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh or (vertices, faces)
        A triangle mesh ((n, 3) vertices, (m, 3) faces).
    predicted : (m,) int
        The segmentation scored, one label per face; −1 marks an unlabelled face, resolved
        as :func:`score` says.
    reference : (m,) int
        The reference (human) segmentation, every face labelled (−1 is a ``ValueError``).

    Returns
    -------
    SegmentationScore
        With ``n = 1``.
    """
    g = _graph if _graph is not None else _MeshGraph(mesh)
    a = _compact(_unlabelled_resolved(g.f, predicted, "predicted"), len(g.f), "predicted")
    b = _compact(reference, len(g.f), "reference")
    cd = cut_discrepancy(None, a, b, _graph=g)
    hd, rm, rf = _hamming(_contingency(a, b, g.area), float(g.area.sum()))
    gce, lce = consistency_error(a, b)
    return SegmentationScore(cd=cd, hd=hd, rm=rm, rf=rf, ri=rand_index_error(a, b),
                             gce=gce, lce=lce)


def _mean(scores: Sequence[SegmentationScore]) -> SegmentationScore:
    vals = {}
    for m in METRICS:
        x = np.array([getattr(s, m) for s in scores], dtype=np.float64)
        x = x[np.isfinite(x)]
        vals[m] = float(x.mean()) if len(x) else float("nan")
    return SegmentationScore(n=len(scores), **vals)


class MeshScorer:
    """Scores many segmentations of one mesh against the same human segmentations.

    The mesh's edge graph and every human segmentation's cut distances are computed once and
    reused by each :meth:`score` call (the benchmark scores several methods per mesh).

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh or (vertices, faces)
        A triangle mesh ((n, 3) vertices, (m, 3) faces).
    human_segmentations : sequence of (m,) int
        The reference segmentations (at least one).
    split_components : bool
        Split every segment (predicted and human) into edge-connected components first, as
        the benchmark's own reader does.
    """

    def __init__(self, mesh: Any, human_segmentations: Sequence[Any], *,
                 split_components: bool = False):
        self.graph = _MeshGraph(mesh)
        self.split = split_components
        refs = [np.asarray(r) for r in human_segmentations]
        if not refs:
            raise ValueError("no human segmentations to score against")
        if split_components:
            refs = [_split(self.graph.f, r) for r in refs]
        self.humans = [_compact(r, len(self.graph.f), "human segmentation") for r in refs]

    def score(self, predicted_face_labels: Any) -> SegmentationScore:
        """The metrics of one face labeling, averaged over the human segmentations.

        Parameters
        ----------
        predicted_face_labels : (m,) int
            One label per face; −1 (unlabelled) as :func:`score` says.
        """
        # unlabelled faces are resolved before splitting: a split made the -1 faces segments
        pred = _unlabelled_resolved(self.graph.f, predicted_face_labels, "predicted")
        if self.split:
            pred = _split(self.graph.f, pred)
        return _mean([compare(None, pred, r, _graph=self.graph) for r in self.humans])

    def human_consistency(self) -> SegmentationScore:
        """Each human segmentation scored against all the others (leave one out), averaged."""
        refs = self.humans
        if len(refs) < 2:
            raise ValueError("need at least two human segmentations")
        per = [_mean([compare(None, refs[i], refs[j], _graph=self.graph)
                      for j in range(len(refs)) if j != i]) for i in range(len(refs))]
        return SegmentationScore(**{**_mean(per).as_dict(), "n": len(refs)})


def score(mesh: Any, predicted_face_labels: Any, human_segmentations: Sequence[Any], *,
          split_components: bool = False) -> SegmentationScore:
    """The benchmark's metrics for one mesh, averaged over all its human segmentations.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh or (vertices, faces)
    predicted_face_labels : (m,) int
        One label per face (see :func:`point_labels_to_faces`), ids ≥ 0 of any size. A face
        labelled −1 (unlabelled, as pcshape writes for dropped points) is not a segment
        of its own: it takes an adjacent labelled face's label, and the faces of a part of
        the mesh with no label at all are one segment per edge-connected part; a
        :class:`~pcshape.PcshapeWarning` says how many. Every face −1 is a ``ValueError``,
        as is any other negative id.
    human_segmentations : sequence of (m,) int
        The reference segmentations (the benchmark's ``N_K.seg`` files), every face
        labelled.
    split_components : bool
        Split every segment (predicted and human) into edge-connected components first, as
        the benchmark's own reader does (after the unlabelled faces are resolved).

    Returns
    -------
    SegmentationScore
        Each metric averaged over the references (``n`` of them).
    """
    return MeshScorer(mesh, human_segmentations, split_components=split_components).score(
        predicted_face_labels)


def human_consistency(mesh: Any, human_segmentations: Sequence[Any], *,
                      split_components: bool = False) -> SegmentationScore:
    """Humans against each other: each human segmentation scored against all the others
    (leave one out), then averaged.

    Parameters
    ----------
    mesh : Mesh, trimesh.Trimesh or (vertices, faces)
        A triangle mesh ((n, 3) vertices, (m, 3) faces).
    human_segmentations : sequence of (m,) int
        At least two.
    split_components : bool
        Split every segment into edge-connected components first.

    Returns
    -------
    SegmentationScore
        ``n`` the number of human segmentations.
    """
    return MeshScorer(mesh, human_segmentations,
                      split_components=split_components).human_consistency()


__all__ = ["SegmentationScore", "MeshScorer", "compare", "score", "human_consistency", "cut_discrepancy",
           "hamming_distance", "rand_index_error", "consistency_error", "average_radius",
           "point_labels_to_faces", "sample_labels_to_faces", "split_components", "METRICS"]
