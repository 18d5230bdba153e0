"""Readers, writers and mesh sampling (pcshape.io)."""
from __future__ import annotations

import os
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

import pcshape
from pcshape import InputError, PcshapeWarning, PointCloud
from pcshape.io import Mesh, read_mesh, sample_mesh, write_cloud

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"shared data not found at {DATA}")

RNG = np.random.default_rng(7)
PTS = RNG.normal(size=(40, 3))
NRM = PTS / np.linalg.norm(PTS, axis=1, keepdims=True)


# ------------------------------------------------------------------ PCD writer for tests
def pcd_bytes(columns, types, sizes, counts=None, data="ascii", width=None, height=1):
    """A PCD file from named columns (each (n,) or (n, count)); the test's own encoder."""
    names = list(columns)
    n = len(next(iter(columns.values())))
    counts = counts or [1] * len(names)
    width = n if width is None else width
    head = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {' '.join(names)}\n"
            f"SIZE {' '.join(map(str, sizes))}\nTYPE {' '.join(types)}\n"
            f"COUNT {' '.join(map(str, counts))}\nWIDTH {width}\nHEIGHT {height}\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n").encode()
    dts = [np.dtype(f"<{ {'F': 'f', 'U': 'u', 'I': 'i'}[t]}{s}") for t, s in zip(types, sizes)]
    cols = [np.asarray(columns[k]).astype(dt).reshape(n, c) for k, dt, c in zip(names, dts, counts)]
    if data == "ascii":
        lines = []
        for i in range(n):
            vals = []
            for col in cols:
                vals += [repr(v.item()) if col.dtype.kind == "f" else str(int(v)) for v in col[i]]
            lines.append(" ".join(vals))
        return head + ("\n".join(lines) + "\n").encode()
    if data == "binary":
        rec = np.empty(n, dtype=[(f"f{i}", dt, (c,)) for i, (dt, c) in enumerate(zip(dts, counts))])
        for i, col in enumerate(cols):
            rec[f"f{i}"] = col
        return head + rec.tobytes()
    import lzf

    raw = b"".join(col.tobytes() for col in cols)  # structure of arrays
    comp = lzf.compress(raw)
    return head + struct.pack("<II", len(comp), len(raw)) + comp


def _write(tmp_path, name, content: bytes) -> str:
    path = tmp_path / name
    path.write_bytes(content)
    return str(path)


# ------------------------------------------------------------------------------- PCD
@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_pcd_encodings_fields_and_colours(tmp_path, data):
    n = len(PTS)
    rgb = RNG.integers(0, 256, size=(n, 3))
    packed = (rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2]).astype(np.uint32)
    cols = {"x": PTS[:, 0], "y": PTS[:, 1], "z": PTS[:, 2], "normal_x": NRM[:, 0],
            "normal_y": NRM[:, 1], "normal_z": NRM[:, 2], "rgb": packed.view(np.float32),
            "intensity": np.arange(n) * 0.5, "label": np.arange(n) % 7, "_": np.zeros(n),
            "ring": np.arange(n) % 3 - 1}
    types = ["F", "F", "F", "F", "F", "F", "F", "F", "U", "U", "I"]
    sizes = [4, 4, 4, 4, 4, 4, 4, 8, 2, 1, 1]
    path = _write(tmp_path, f"c_{data}.pcd", pcd_bytes(cols, types, sizes, data=data))
    cloud = pcshape.read(path)
    np.testing.assert_allclose(cloud.points, PTS.astype(np.float32), rtol=0, atol=0)
    np.testing.assert_allclose(cloud.normals, NRM.astype(np.float32))
    np.testing.assert_array_equal(cloud.colors, rgb.astype(np.uint8))
    np.testing.assert_array_equal(cloud.fields["intensity"], np.arange(n) * 0.5)
    np.testing.assert_array_equal(cloud.fields["label"], np.arange(n) % 7)
    np.testing.assert_array_equal(cloud.fields["ring"], np.arange(n) % 3 - 1)
    assert "_" not in cloud.fields and "rgb" not in cloud.fields
    assert cloud.source == path and cloud.valid_mask.all()


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_pcd_all_type_sizes_and_count(tmp_path, data):
    n = 10
    cols = {"x": np.arange(n), "y": np.arange(n) * 2, "z": np.arange(n) * 3}
    types, sizes = ["F", "F", "F"], [8, 4, 8]
    for t, s in [("U", 1), ("U", 2), ("U", 4), ("U", 8), ("I", 1), ("I", 2), ("I", 4), ("I", 8),
                 ("F", 2)]:
        cols[f"{t}{s}"] = np.arange(n) + 1
        types.append(t)
        sizes.append(s)
    cols["hist"] = np.arange(3 * n).reshape(n, 3)
    types.append("F")
    sizes.append(4)
    counts = [1] * (len(cols) - 1) + [3]
    path = _write(tmp_path, "t.pcd", pcd_bytes(cols, types, sizes, counts=counts, data=data))
    cloud = pcshape.read(path)
    np.testing.assert_array_equal(cloud.points[:, 2], np.arange(n) * 3)
    for t, s in [("U", 1), ("U", 2), ("U", 8), ("I", 2), ("I", 8), ("F", 2)]:
        np.testing.assert_array_equal(cloud.fields[f"{t}{s}"], np.arange(n) + 1)
    for j in range(3):
        np.testing.assert_array_equal(cloud.fields[f"hist_{j}"], np.arange(n) * 3 + j)


def test_pcd_maximally_compressed_lzf_is_accepted(tmp_path):
    # constant columns compress ~88:1, LZF's limit; the corruption guard must let them through
    n = 200_000
    cols = {"x": np.zeros(n), "y": np.zeros(n), "z": np.ones(n)}
    blob = pcd_bytes(cols, "FFF", [4, 4, 4], data="binary_compressed")
    comp, raw = struct.unpack("<II", blob[blob.index(b"DATA binary_compressed\n") + 23:][:8])
    assert raw / comp > 85
    cloud = pcshape.read(_write(tmp_path, "z.pcd", blob))
    assert len(cloud) == n and (cloud.points[:, 2] == 1).all()


def test_pcd_organised_with_nan_pixels(tmp_path):
    w, h = 8, 5
    pts = RNG.normal(size=(w * h, 3))
    pts[::3] = np.nan
    cols = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    path = _write(tmp_path, "org.pcd", pcd_bytes(cols, "FFF", [4, 4, 4], data="binary_compressed",
                                                 width=w, height=h))
    with pytest.warns(PcshapeWarning, match=r"dropped 14 of 40 points"):
        cloud = pcshape.read(path)
    assert len(cloud) == 26 and len(cloud.valid_mask) == 40
    np.testing.assert_array_equal(cloud.valid_mask, np.isfinite(pts).all(axis=1))
    np.testing.assert_allclose(cloud.points, pts[cloud.valid_mask].astype(np.float32))
    labels = cloud.to_input_order(np.arange(26))
    assert (labels[::3] == -1).all() and labels[1] == 0


def test_pcd_rgba_as_uint(tmp_path):
    n = 6
    packed = np.array([0xFF102030] * n, dtype=np.uint32)
    cols = {"x": np.arange(n), "y": np.ones(n), "z": np.zeros(n), "rgba": packed}
    for data in ("ascii", "binary"):
        path = _write(tmp_path, f"rgba_{data}.pcd", pcd_bytes(cols, "FFFU", [4, 4, 4, 4],
                                                              data=data))
        cloud = pcshape.read(path)
        np.testing.assert_array_equal(cloud.colors, [[0x10, 0x20, 0x30]] * n)
        np.testing.assert_array_equal(cloud.fields["alpha"], [255] * n)


# ------------------------------------------------------------------------------- PLY
@pytest.mark.parametrize("text", [True, False])
def test_ply_cloud_with_normals_colours_and_fields(tmp_path, text):
    from plyfile import PlyData, PlyElement

    n = len(PTS)
    rgb = RNG.integers(0, 256, size=(n, 3)).astype(np.uint8)
    rec = np.empty(n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("nx", "f4"), ("ny", "f4"),
                             ("nz", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
                             ("quality", "f8"), ("label", "i4")])
    for i, c in enumerate("xyz"):
        rec[c] = PTS[:, i]
        rec["n" + c] = NRM[:, i]
    rec["red"], rec["green"], rec["blue"] = rgb.T
    rec["quality"] = np.linspace(0, 1, n)
    rec["label"] = np.arange(n) - 5
    path = str(tmp_path / "c.ply")
    PlyData([PlyElement.describe(rec, "vertex")], text=text).write(path)
    cloud = pcshape.read(path)
    np.testing.assert_array_equal(cloud.points, PTS.astype(np.float32))
    np.testing.assert_array_equal(cloud.normals, NRM.astype(np.float32))
    np.testing.assert_array_equal(cloud.colors, rgb)
    np.testing.assert_array_equal(cloud.fields["quality"], np.linspace(0, 1, n))
    np.testing.assert_array_equal(cloud.fields["label"], np.arange(n) - 5)


def test_ply_mesh_quads_are_split_into_triangles(tmp_path):
    from plyfile import PlyData, PlyElement

    v = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1)],
                 dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    faces = np.empty(2, dtype=[("vertex_indices", "i4", (4,))])
    faces["vertex_indices"] = [[0, 1, 2, 3], [0, 1, 4, 3]]
    path = str(tmp_path / "quads.ply")
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(faces, "face")],
            text=False).write(path)
    mesh = read_mesh(path)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [0, 1, 4], [0, 4, 3]])
    assert len(pcshape.read(path)) == 5
    # mixed polygon sizes take the per-face path
    mixed = np.empty(2, dtype=[("vertex_indices", object)])
    mixed["vertex_indices"] = [np.array([0, 1, 2]), np.array([0, 1, 4, 3])]
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(mixed, "face")],
            text=True).write(path)
    np.testing.assert_array_equal(read_mesh(path).faces, [[0, 1, 2], [0, 1, 4], [0, 4, 3]])


@pytest.mark.parametrize("text", [True, False])
def test_ply_fast_paths_agree_with_plyfile(tmp_path, text):
    from plyfile import PlyData, PlyElement

    from pcshape.io import ply as plymod

    n, m = 300, 500
    v = np.empty(n, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"),
                           ("blue", "u1"), ("label", "i2")])
    for c in "xyz":
        v[c] = RNG.normal(size=n)
    for c in ("red", "green", "blue"):
        v[c] = RNG.integers(0, 256, n)
    v["label"] = RNG.integers(-5, 5, n)
    f = np.empty(m, dtype=[("vertex_indices", "i4", (3,))])
    f["vertex_indices"] = RNG.integers(0, n, (m, 3))
    path = str(tmp_path / "m.ply")
    PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")], text=text).write(path)
    header = plymod._parse_header(path)
    if text:
        assert plymod._fast_ascii(path, header) is not None  # the fast path is taken
    general = plymod._plyfile(path, plymod._Header(header.fmt, header.elements, header.body_start))
    fast = pcshape.read_mesh(path)
    np.testing.assert_array_equal(fast.faces, general[1])
    np.testing.assert_array_equal(fast.faces, f["vertex_indices"])
    cloud = pcshape.read(path)
    np.testing.assert_array_equal(cloud.fields["label"], v["label"])
    np.testing.assert_array_equal(cloud.colors[:, 0], v["red"])
    np.testing.assert_array_equal(cloud.points[:, 1], v["y"])


# ------------------------------------------------------------------------------ text
def test_text_separators_header_and_comments(tmp_path):
    rows = "\n".join(f"{a},{b} ;{c}" for a, b, c in PTS)
    path = _write(tmp_path, "p.csv", f"# scanner export\nX, Y, Z\n{rows}\n\n# end\n".encode())
    cloud = pcshape.read(path)
    np.testing.assert_array_equal(cloud.points, PTS)


def test_text_named_columns(tmp_path):
    body = "\n".join(f"{i} {p[0]} {p[1]} {p[2]} {q[0]} {q[1]} {q[2]}"
                     for i, (p, q) in enumerate(zip(PTS, NRM)))
    path = _write(tmp_path, "p.txt", f"id x y z nx ny nz\n{body}\n".encode())
    cloud = pcshape.read(path)
    np.testing.assert_array_equal(cloud.points, PTS)
    np.testing.assert_array_equal(cloud.normals, NRM)
    np.testing.assert_array_equal(cloud.fields["id"], np.arange(len(PTS)))
    assert cloud.fields["id"].dtype.kind == "i"


def test_text_unnamed_extra_columns(tmp_path):
    rgb = RNG.integers(0, 256, size=(len(PTS), 3))
    with_normals = np.column_stack([PTS, NRM, np.arange(len(PTS)) * 0.25])
    with_colours = np.column_stack([PTS, rgb])
    plain = np.column_stack([PTS, PTS * 10])
    for name, table in [("n.xyz", with_normals), ("c.xyz", with_colours), ("p.xyz", plain)]:
        np.savetxt(tmp_path / name, table, fmt="%.17g")
    c = pcshape.read(tmp_path / "n.xyz")
    np.testing.assert_array_equal(c.normals, NRM)
    np.testing.assert_array_equal(c.fields["col6"], np.arange(len(PTS)) * 0.25)
    c = pcshape.read(tmp_path / "c.xyz")
    assert c.normals is None
    np.testing.assert_array_equal(c.colors, rgb)
    c = pcshape.read(tmp_path / "p.xyz")
    assert c.normals is None and c.colors is None and sorted(c.fields) == ["col3", "col4", "col5"]


def test_text_byte_order_mark_and_crlf(tmp_path):
    body = "\r\n".join(" ".join(repr(float(v)) for v in p) for p in PTS)
    path = _write(tmp_path, "bom.xyz", b"\xef\xbb\xbf" + body.encode())
    np.testing.assert_array_equal(pcshape.read(path).points, PTS)  # first point not lost


def test_pts_count_line_is_a_header(tmp_path):
    body = "\n".join(" ".join(repr(float(v)) for v in p) for p in PTS)
    path = _write(tmp_path, "p.pts", f"{len(PTS)}\n{body}\n".encode())
    np.testing.assert_array_equal(pcshape.read(path).points, PTS)


def test_one_long_row_of_numbers_is_refused_fast(tmp_path):
    """np.savetxt of a flattened array: one line of 2M numbers took 39 s and 968 MB to be
    refused (one field per column); now one line, at once, naming the count and the limit.
    "At once" is checked by the memory the refusal takes (the line is never split whole),
    not by a clock: a timed assertion fails on a loaded machine."""
    import tracemalloc

    from pcshape.io.text import MAX_COLUMNS

    row = np.full((1, 2_000_000), 1.5)  # not "1": CPython shares one-character strings
    cases = {"flat.xyz": None, "flat.csv": ",", "flat.pts": None}
    for name, sep in cases.items():
        path = tmp_path / name
        if name.endswith(".pts"):  # a count line first: the reader's other route
            path.write_text("1\n" + " ".join(["1.5"] * 2_000_000) + "\n")
        else:
            np.savetxt(path, row, fmt="%.1f", delimiter=sep or " ")
        size = path.stat().st_size
        tracemalloc.start()
        try:
            with pytest.raises(InputError) as info:
                pcshape.read(path)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        # a few copies of the text at most; split whole, the line was 2M str objects (> 100 MB)
        assert peak < 8 * size, (name, peak, size)
        line = 2 if name.endswith(".pts") else 1
        assert str(info.value).startswith(f"{path}: line {line}: 2000000 values in one line; ")
        assert f"at most {MAX_COLUMNS - 3} more fields ({MAX_COLUMNS} columns)" in str(info.value)
    np.save(tmp_path / "flat.npy", np.ones((5, 400_000)))
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match=r"shape \(5, 400000\): 400000 values in one row; "):
            pcshape.read(tmp_path / "flat.npy")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak  # refused from the header: the 16 MB of data never read
    # the limit itself is still a cloud, and a long comment or header line is skipped
    wide = np.column_stack([PTS, np.ones((len(PTS), MAX_COLUMNS - 3))])
    path = tmp_path / "wide.xyz"
    np.savetxt(path, wide, fmt="%.17g", header=" ".join(["w"] * 5000))
    c = pcshape.read(path)
    np.testing.assert_array_equal(c.points, PTS)
    assert len(c.fields) == MAX_COLUMNS - 6 and c.normals is None  # 3-5 are colours (1s)


# ------------------------------------------------------------------------------- NPY
def test_npy_plain_and_structured(tmp_path):
    np.save(tmp_path / "a.npy", PTS.astype(np.float32))
    np.testing.assert_array_equal(pcshape.read(tmp_path / "a.npy").points, PTS.astype(np.float32))
    np.save(tmp_path / "b.npy", np.column_stack([PTS, NRM]))
    np.testing.assert_array_equal(pcshape.read(tmp_path / "b.npy").normals, NRM)
    rec = np.zeros(len(PTS), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("w", "i2")])
    rec["x"], rec["y"], rec["z"] = PTS.T
    rec["w"] = 3
    np.save(tmp_path / "c.npy", rec)
    c = pcshape.read(tmp_path / "c.npy")
    np.testing.assert_array_equal(c.points, PTS)
    np.testing.assert_array_equal(c.fields["w"], 3)


# ----------------------------------------------------------------------- OFF/OBJ/STL
TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_off_obj_stl_meshes(tmp_path):
    vtxt = "\n".join(" ".join(map(str, v)) for v in TET_V)
    ftxt = "\n".join("3 " + " ".join(map(str, f)) for f in TET_F)
    off = _write(tmp_path, "t.off", f"OFF\n# comment\n4 4 6\n{vtxt}\n{ftxt}\n".encode())
    one_line = _write(tmp_path, "u.off", f"OFF 4 4 6\n{vtxt}\n{ftxt}\n".encode())
    obj = _write(tmp_path, "t.obj", ("# c\n" + "\n".join(f"v {' '.join(map(str, v))}" for v in TET_V)
                                     + "\nvt 0 0\n" + "\n".join(
                                         f"f {a + 1}/1 {b + 1}/1 {c + 1}/1" for a, b, c in TET_F[:3])
                                     + "\nf -4 -3 -2 -1\n").encode())
    tri = TET_V[TET_F].astype("<f4")
    stl_bin = bytes(80) + struct.pack("<I", 4) + b"".join(
        np.zeros(3, "<f4").tobytes() + t.tobytes() + b"\0\0" for t in tri)
    stl = _write(tmp_path, "t.stl", stl_bin)
    stl_txt = "solid t\n" + "".join(
        "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x} {y} {z}\n" for x, y, z in t)
        + "endloop\nendfacet\n" for t in tri) + "endsolid t\n"
    stl_a = _write(tmp_path, "a.stl", stl_txt.encode())
    for path in (off, one_line):
        mesh = read_mesh(path)
        np.testing.assert_array_equal(mesh.vertices, TET_V)
        np.testing.assert_array_equal(mesh.faces, TET_F)
        np.testing.assert_array_equal(pcshape.read(path).points, TET_V)
    for path in (stl, stl_a):
        # STL repeats each corner per triangle: merged, numbered by first appearance
        mesh = read_mesh(path)
        assert mesh.n_vertices == 4
        np.testing.assert_array_equal(mesh.vertices[mesh.faces], TET_V[TET_F])
        np.testing.assert_array_equal(mesh.vertices, TET_V[[0, 2, 1, 3]])
    mesh = read_mesh(obj)
    np.testing.assert_array_equal(mesh.vertices, TET_V)
    np.testing.assert_array_equal(mesh.faces[:3], TET_F[:3])
    np.testing.assert_array_equal(mesh.faces[3:], [[0, 1, 2], [0, 2, 3]])  # quad, fan split


def test_read_mesh_refuses_point_formats(tmp_path):
    np.savetxt(tmp_path / "p.xyz", PTS)
    with pytest.raises(InputError, match="point clouds, not meshes"):
        read_mesh(tmp_path / "p.xyz")
    write_cloud(tmp_path / "p.ply", PointCloud(PTS))
    with pytest.raises(InputError, match="no faces"):
        read_mesh(tmp_path / "p.ply")


# ------------------------------------------------------------------------ sampling
def _two_triangles() -> Mesh:
    # areas 0.5 and 1.5: a fair area sampler puts 1/4 of the points on face 0
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0], [4, 0, 0], [3, 3, 0]], float)
    return Mesh(v, np.array([[0, 1, 2], [3, 4, 5]]))


def test_sample_mesh_area_uniform_and_on_faces():
    mesh = _two_triangles()
    s = sample_mesh(mesh, 20000, seed=3)
    assert isinstance(s, pcshape.MeshSample) and len(s.cloud) == 20000
    frac = np.mean(s.face_index == 0)
    assert abs(frac - 0.25) < 4 * np.sqrt(0.25 * 0.75 / 20000)
    # every point lies inside its face: barycentric coordinates in [0, 1]
    tri = mesh.vertices[mesh.faces[s.face_index]]
    a, b = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    rel = s.cloud.points - tri[:, 0]
    coef = np.linalg.solve(np.stack([a[:, :2], b[:, :2]], axis=2), rel[:, :2, None])[..., 0]
    assert (coef >= -1e-12).all() and (coef.sum(axis=1) <= 1 + 1e-12).all()
    # uniform inside a face: the mean is the centroid
    on0 = s.cloud.points[s.face_index == 0]
    np.testing.assert_allclose(on0.mean(axis=0), [1 / 3, 1 / 3, 0], atol=0.02)
    np.testing.assert_allclose(s.cloud.normals, np.tile([0, 0, 1.0], (20000, 1)))


def test_sample_mesh_seeded_and_vertices():
    mesh = _two_triangles()
    a, b, c = (sample_mesh(mesh, 100, seed=s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.cloud.points, b.cloud.points)
    assert not np.array_equal(a.cloud.points, c.cloud.points)
    v = sample_mesh(mesh, method="vertices")
    assert v.face_index is None
    np.testing.assert_array_equal(v.cloud.points, mesh.vertices)
    sub = sample_mesh(mesh, 4, method="vertices", seed=0)
    np.testing.assert_array_equal(sub.cloud.points, mesh.vertices[sub.cloud.fields["vertex"]])
    with pytest.raises(ValueError):
        sample_mesh(mesh, 10, method="poisson")
    with pytest.raises(InputError, match="zero surface area"):
        sample_mesh(Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]])), 10)
    for bad in (10.5, True):
        with pytest.raises(ValueError, match="integer number of points"):
            sample_mesh(mesh, bad)
    assert len(sample_mesh(mesh, 10.0).cloud) == 10
    from pcshape.memory import MemoryBudgetError

    with pytest.raises(MemoryBudgetError, match="area samples"):
        sample_mesh(mesh, 10**13)  # refused before any allocation


def test_sample_mesh_from_path_and_duck_typed_mesh(tmp_path):
    from types import SimpleNamespace

    # an octahedron; any object with vertices and faces (e.g. a trimesh.Trimesh) is accepted
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                  [0, 3, 5]])
    s1 = sample_mesh(SimpleNamespace(vertices=v, faces=f), 500, seed=0)
    path = tmp_path / "octa.off"
    path.write_text("OFF\n%d %d 0\n" % (len(v), len(f))
                    + "".join("%r %r %r\n" % tuple(map(float, x)) for x in v)
                    + "".join("3 %d %d %d\n" % tuple(x) for x in f))
    s2 = sample_mesh(path, 500, seed=0)
    np.testing.assert_array_equal(s1.cloud.points, s2.cloud.points)
    assert s2.cloud.source == str(path)
    # on the octahedron |x|+|y|+|z| = 1, and the stored normals point outwards
    np.testing.assert_allclose(np.abs(s2.cloud.points).sum(axis=1), 1.0)
    assert (np.einsum("ij,ij->i", s2.cloud.normals, s2.cloud.points) > 0).all()


# --------------------------------------------------------------------------- writing
@pytest.mark.parametrize("ext", ["ply", "xyz", "npy"])
def test_write_read_round_trip(tmp_path, ext):
    n = len(PTS)
    rgb = RNG.integers(0, 256, size=(n, 3)).astype(np.uint8)
    cloud = PointCloud(PTS, normals=NRM, fields={"part": np.arange(n) % 4})
    hks = RNG.random((n, 2))
    path = tmp_path / f"out.{ext}"
    cloud.write(path, hks=hks, labels=np.arange(n) - 3, colors=rgb, flag=np.arange(n) % 2 == 0)
    back = pcshape.read(path)
    np.testing.assert_array_equal(back.points, PTS)
    np.testing.assert_array_equal(back.normals, NRM)
    np.testing.assert_array_equal(back.colors, rgb)
    np.testing.assert_array_equal(back.fields["part"], np.arange(n) % 4)
    np.testing.assert_array_equal(back.fields["labels"], np.arange(n) - 3)
    np.testing.assert_array_equal(back.fields["hks_0"], hks[:, 0])
    np.testing.assert_array_equal(back.fields["hks_1"], hks[:, 1])
    np.testing.assert_array_equal(back.fields["flag"], np.arange(n) % 2 == 0)
    assert sorted(os.listdir(tmp_path)) == [f"out.{ext}"]  # no temporary left behind


def test_write_plain_points_and_errors(tmp_path):
    write_cloud(tmp_path / "p.npy", PTS)
    assert np.load(tmp_path / "p.npy").shape == (len(PTS), 3)
    write_cloud(tmp_path / "p.xyz", PointCloud(PTS))
    assert (tmp_path / "p.xyz").read_text().startswith("# x y z\n")
    with pytest.raises(InputError, match="output formats"):
        write_cloud(tmp_path / "p.vtk", PTS)
    with pytest.raises(ValueError, match="rows"):
        write_cloud(tmp_path / "q.ply", PTS, hks=np.zeros(3))
    assert not (tmp_path / "q.ply").exists()


def test_write_replaces_existing_file_atomically(tmp_path, monkeypatch):
    path = tmp_path / "o.ply"
    write_cloud(path, PTS)
    before = path.read_bytes()

    import plyfile

    def broken(self, stream):
        stream.write(b"ply\npartial")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(plyfile.PlyData, "write", broken)
    with pytest.raises(RuntimeError):
        write_cloud(path, PTS * 2)
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["o.ply"]


# ------------------------------------------------------------------- read() behaviour
def test_nan_points_dropped_with_count(tmp_path):
    pts = PTS.copy()
    pts[[2, 5, 9]] = np.nan
    pts[11, 1] = np.inf
    np.savetxt(tmp_path / "n.xyz", np.column_stack([pts, np.arange(len(pts))]))
    with pytest.warns(PcshapeWarning, match=r"n\.xyz: dropped 4 of 40 points"):
        cloud = pcshape.read(tmp_path / "n.xyz")
    assert len(cloud) == 36
    np.testing.assert_array_equal(np.flatnonzero(~cloud.valid_mask), [2, 5, 9, 11])
    # fields follow the points they belong to
    np.testing.assert_array_equal(cloud.fields["col3"], np.flatnonzero(cloud.valid_mask))


def test_clean_file_gives_no_warning(tmp_path):
    np.savetxt(tmp_path / "c.xyz", PTS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pcshape.read(tmp_path / "c.xyz")


def test_min_points_is_a_parameter(tmp_path):
    np.savetxt(tmp_path / "two.xyz", PTS[:2])
    with pytest.raises(InputError, match="2 valid point"):
        pcshape.read(tmp_path / "two.xyz")
    assert len(pcshape.read(tmp_path / "two.xyz", min_points=1)) == 2


def test_unreadable_file_even_as_root(tmp_path, monkeypatch):
    # chmod 000 does not stop root, so simulate both ways a permission problem shows up
    np.savetxt(tmp_path / "u.xyz", PTS)
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(InputError, match=r"u\.xyz: permission denied"):
        pcshape.read(tmp_path / "u.xyz")
    monkeypatch.undo()
    import pcshape.io.text as text

    def denied(path):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(text, "read_text", denied)
    with pytest.raises(InputError, match=r"u\.xyz: permission denied"):
        pcshape.read(tmp_path / "u.xyz")


def test_register_reader(tmp_path):
    from pcshape.io import RawCloud, register_reader, supported_extensions

    def read_sq(path):
        return RawCloud(np.loadtxt(path) ** 2)

    register_reader(".sq", read_sq, name="squares")
    try:
        np.savetxt(tmp_path / "a.sq", PTS)
        np.testing.assert_allclose(pcshape.read(tmp_path / "a.sq").points, PTS ** 2)
        assert ".sq" in supported_extensions()
        (tmp_path / "b.sq").write_text("nonsense")
        with pytest.raises(InputError, match="not a valid squares file"):
            pcshape.read(tmp_path / "b.sq")
    finally:
        pcshape.io.READERS.pop(".sq")


def test_parser_exceptions_are_wrapped(tmp_path, monkeypatch):
    import pcshape.io.text as text

    def boom(path):
        raise struct.error("unpack requires a buffer of 12 bytes\nsecond line")

    monkeypatch.setattr(text, "read_text", boom)
    np.savetxt(tmp_path / "a.xyz", PTS)
    with pytest.raises(InputError) as info:
        pcshape.read(tmp_path / "a.xyz")
    assert str(info.value).startswith(str(tmp_path / "a.xyz") + ": not a valid text file")
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------------- real data
@needs_data
def test_every_scan_loads():
    expected = {"milk.pcd": 13704, "chef.pcd": 5092, "car6.pcd": 10031, "cturtle.pcd": 167198,
                "bun0.pcd": 397, "rops_cloud.pcd": 32087}
    files = sorted((DATA / "scans").glob("*.pcd"))
    assert len(files) >= 8
    for f in files:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            cloud = pcshape.read(f)
        assert np.isfinite(cloud.points).all() and len(cloud) >= 300
        if f.name in expected:
            assert len(cloud) == expected[f.name] and not caught
        else:  # the organised Kinect frames: 640x480 with NaN pixels, coloured
            assert len(cloud.valid_mask) == 640 * 480 > len(cloud)
            assert cloud.colors is not None and cloud.colors.std() > 10
            assert any(issubclass(w.category, PcshapeWarning) for w in caught)
    assert pcshape.read(DATA / "scans" / "chef.pcd").normals is not None
    assert "intensity" in pcshape.read(DATA / "scans" / "cturtle.pcd").fields
    assert "curvature" in pcshape.read(DATA / "scans" / "bun0.pcd").fields


@needs_data
@pytest.mark.slow
def test_every_model_loads():
    files = sorted((DATA / "models").iterdir())
    assert len(files) >= 9
    for f in files:
        cloud = pcshape.read(f)
        mesh = read_mesh(f)
        assert len(cloud) == mesh.n_vertices > 1000
        assert mesh.n_faces > mesh.n_vertices  # closed-ish surfaces: about 2 faces per vertex
    assert read_mesh(DATA / "models" / "armadillo.obj").n_vertices == 43243


@needs_data
@pytest.mark.slow
def test_psb_sample_loads():
    files = sorted((DATA / "psb" / "off").glob("*.off"))
    assert files
    for f in files[::6]:
        mesh = read_mesh(f)
        seg = DATA / "psb" / "seg" / f.stem / f"{f.stem}_0.seg"
        if seg.exists():  # one label per face: the face order must be the file's
            assert len(np.loadtxt(seg)) == mesh.n_faces
        s = sample_mesh(mesh, 2000, seed=0)
        assert s.face_index.max() < mesh.n_faces


def test_ascii_ply_with_more_rows_than_its_header_is_refused(tmp_path):
    rows = "\n".join(f"{i} {i % 7} {i % 3}" for i in range(100))
    head = ("ply\nformat ascii 1.0\nelement vertex 50\nproperty float x\nproperty float y\n"
            "property float z\nend_header\n")
    path = _write(tmp_path, "extra.ply", (head + rows + "\n").encode())
    with pytest.raises(InputError, match="promises 50 vertices .* 100 non-empty lines"):
        pcshape.read(path)
    ok = _write(tmp_path, "ok.ply", (head.replace("50", "100") + rows + "\n\n").encode())
    assert len(pcshape.read(ok)) == 100


def test_ascii_stl_cut_short_is_refused(tmp_path):
    facet = ("facet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0 0\n"
             "  vertex 0 1 0\n endloop\nendfacet\n")
    whole = "solid t\n" + facet + facet.replace("0 0 0", "1 1 0") + "endsolid t\n"
    assert len(pcshape.read(_write(tmp_path, "ok.stl", whole.encode()))) == 4
    cut = whole[: whole.rindex("endsolid")]
    with pytest.raises(InputError, match="no 'endsolid'"):
        pcshape.read(_write(tmp_path, "cut.stl", cut.encode()))


@pytest.mark.parametrize("prop", ["property quaternion x", "property list uchar quad x"])
def test_ply_property_of_an_unknown_type_is_named(tmp_path, prop):
    # it was reported as a truncated body ("needs at least 17 bytes"), from a guessed size
    head = f"ply\nformat ascii 1.0\nelement vertex 3\n{prop}\nproperty float y\nend_header\n"
    path = _write(tmp_path, "quat.ply", (head + "1 2\n3 4\n5 6\n").encode())
    with pytest.raises(InputError, match="quat.ply: PLY property 'x' has an unknown type"):
        pcshape.read(path)


# ----------------------------------------------------------------- argument checks
def test_sample_mesh_defaults_work():
    # sample_mesh(mesh) with its own defaults (n=None, method="area") raised "area sampling
    # needs a positive number of points n, got None"; None now means one sample per vertex
    mesh = _two_triangles()
    s = sample_mesh(mesh)
    assert len(s.cloud) == mesh.n_vertices and len(s.face_index) == mesh.n_vertices
    np.testing.assert_array_equal(s.cloud.points, sample_mesh(mesh, mesh.n_vertices).cloud.points)


def test_sample_mesh_same_points_as_before_for_valid_calls():
    import hashlib

    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                  [0, 3, 5]])
    mesh = Mesh(v * [1, 2, 3], f)
    s = sample_mesh(mesh, np.int64(500), seed=np.int32(4))  # NumPy scalars are integers too
    np.testing.assert_array_equal(s.cloud.points, sample_mesh(mesh, 500, seed=4).cloud.points)
    # the digest of what was drawn before the argument checks were added (correctly rounded
    # arithmetic only: the same bits on any machine)
    digest = hashlib.sha256(s.cloud.points.tobytes() + s.cloud.normals.tobytes()
                            + s.face_index.tobytes()).hexdigest()[:16]
    assert digest == "a9511af2132d3052"


@pytest.mark.parametrize("kwargs, message", [
    (dict(n="300"), "n must be an integer number of points or None"),  # was coerced to 300
    (dict(n=[3]), "n must be an integer number of points or None"),
    (dict(n={}), "n must be an integer number of points or None"),
    (dict(n=1j), "n must be an integer number of points or None"),
    (dict(n=float("nan")), "n must be an integer number of points or None"),
    (dict(n=10, seed="x"), "seed must be a non-negative integer or None"),  # NumPy's TypeError
    (dict(n=10, seed=-1), "seed must be a non-negative integer or None"),
    (dict(n=10, seed=2.5), "seed must be a non-negative integer or None"),
    (dict(n=10, method=5), "method must be 'area' or 'vertices'"),
    (dict(n=0), "positive number of points"),
    (dict(n=0, method="vertices"), "n must be positive"),
])
def test_sample_mesh_names_a_bad_argument(kwargs, message):
    with pytest.raises(ValueError, match=message):
        sample_mesh(_two_triangles(), **kwargs)


def test_mesh_faces_must_be_vertex_indices():
    v = _two_triangles().vertices
    # 0.5 and 1.7 were truncated to vertices 0 and 1
    with pytest.raises(InputError, match="indices, got float64 values such as 0.5$"):
        Mesh(v, np.array([[0.5, 1.7, 2.0]]))
    with pytest.raises(InputError, match="mesh faces must be integer vertex indices"):
        Mesh(v, np.array([["a", "b", "c"]]))
    m = Mesh(v, np.array([[0.0, 1.0, 2.0]]))  # whole floats (a text file's) are indices
    assert m.faces.dtype == np.int64 and m.faces.tolist() == [[0, 1, 2]]


@pytest.mark.parametrize("extension, function, error, message", [
    (5, lambda p: None, TypeError, "extension must be a str"),  # died in .lower()
    ("", lambda p: None, ValueError, "extension must be one file extension"),
    (".", lambda p: None, ValueError, "extension must be one file extension"),
    (".tar.gz", lambda p: None, ValueError, "extension must be one file extension"),
    ("a/b", lambda p: None, ValueError, "extension must be one file extension"),
    # accepted, then every read of a .foo file failed: "'NoneType' object is not callable"
    ("foo", None, TypeError, "function must be a callable"),
])
def test_register_reader_checks_its_arguments(extension, function, error, message):
    from pcshape.io import READERS, register_reader

    before = dict(READERS)
    with pytest.raises(error, match=message):
        register_reader(extension, function)
    assert READERS == before
    with pytest.raises(TypeError, match="name must be a str"):
        register_reader(".foo", lambda p: None, name=5)
    assert ".foo" not in READERS


# --------------------------------------------------------- storage resolution (float32 far out)
# a georeferenced offset: float32 steps 0.5 at 4.2e6, 20 times the torus' median spacing 0.0246
FAR = np.array([5e5, 4.2e6, 300.0])


def _ply_xyz(path, points, dtype):
    from plyfile import PlyData, PlyElement

    v = np.empty(len(points), dtype=[("x", dtype), ("y", dtype), ("z", dtype)])
    v["x"], v["y"], v["z"] = np.asarray(points).T
    PlyData([PlyElement.describe(v, "vertex")]).write(str(path))
    return str(path)


def _pcd_xyz(tmp_path, name, points, data="binary"):
    cols = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    return _write(tmp_path, name, pcd_bytes(cols, ["F"] * 3, [4] * 3, data=data))


def _quantised(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pcshape.read(path)
    return [str(w.message) for w in caught
            if issubclass(w.category, PcshapeWarning) and "quantised" in str(w.message)]


@pytest.mark.parametrize("n", [3000, 12000])  # 12000: past the 5000-point sample's shortcut
def test_float32_far_from_the_origin_warns_once_naming_the_file(tmp_path, n):
    torus = pcshape.datasets.torus(n, seed=0).points
    for path in (_ply_xyz(tmp_path / "far.ply", torus + FAR, "f4"),
                 _pcd_xyz(tmp_path, "far.pcd", torus + FAR),
                 _pcd_xyz(tmp_path, "far_ascii.pcd", torus + FAR, data="ascii")):
        found = _quantised(path)
        assert len(found) == 1, found
        msg = found[0]
        assert msg.startswith(f"{path}: ") and "\n" not in msg
        assert "float32" in msg and "|y| = 4.2e+06 is 0.5" in msg
        assert "float64" in msg and "offset" in msg  # what to do


def test_float32_npy_far_from_the_origin_warns(tmp_path):
    path = tmp_path / "far.npy"
    np.save(path, (pcshape.datasets.torus(2000, seed=1).points + FAR).astype(np.float32))
    assert len(_quantised(str(path))) == 1


@pytest.mark.parametrize("n", [3000, 12000])
def test_float32_near_the_origin_and_float64_far_out_do_not_warn(tmp_path, n):
    torus = pcshape.datasets.torus(n, seed=0).points
    paths = [_ply_xyz(tmp_path / "near.ply", torus, "f4"),
             _pcd_xyz(tmp_path, "near.pcd", torus),
             _ply_xyz(tmp_path / "far64.ply", torus + FAR, "f8"),
             _write(tmp_path, "far64.pcd", pcd_bytes(
                 {"x": torus[:, 0] + FAR[0], "y": torus[:, 1] + FAR[1],
                  "z": torus[:, 2] + FAR[2]}, ["F"] * 3, [8] * 3, data="binary"))]
    for path in paths:
        with warnings.catch_warnings():
            warnings.simplefilter("error", PcshapeWarning)
            cloud = pcshape.read(path)
        assert len(cloud) == n


def test_resolution_check_threshold_is_ten_percent_of_the_spacing():
    from pcshape.io._precision import LIMIT, check_resolution

    from pcshape.cloud import nearest_distinct_distances

    grid = np.stack(np.meshgrid(np.arange(30.0), np.arange(30.0), [0.0]), -1).reshape(-1, 3)
    # the torus (spacing 0.0246 * 40) rounded to whole units, int16: step 1 over its median
    # spacing, warned; a unit grid steps 1 = its spacing too, but is a lattice of its own
    # (tests/test_precision.py): not warned; spacing 1 / LIMIT: step at the limit
    snapped = np.round(pcshape.datasets.torus(3000, seed=0).points * 40)
    h = np.median(nearest_distinct_distances(snapped)[0])
    with pytest.warns(PcshapeWarning, match=r"as integers \(int16\)"):
        assert check_resolution(snapped, np.dtype(np.int16), "s.ply") == pytest.approx(1 / h)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PcshapeWarning)
        assert check_resolution(grid, np.dtype(np.int16), "g.ply") == pytest.approx(1.0)
        assert check_resolution(grid / LIMIT, np.dtype(np.int16), "g.ply") == pytest.approx(LIMIT)
        assert check_resolution(grid, np.dtype(np.float64), "g.ply") is None


@pytest.mark.parametrize("name", ["far.xyz", "far.csv", "far.pts"])
def test_decimal_text_with_too_few_digits_far_from_the_origin_warns(tmp_path, name):
    # np.savetxt(..., fmt="%g") of a georeferenced scan: 6 digits, "4.2e+06" on every row,
    # 4,789 of 5,000 points copies of others, read without a word before
    torus = pcshape.datasets.torus(3000, seed=0).points * 0.3 + FAR
    path = tmp_path / name
    if name.endswith(".pts"):  # the count line first
        body = "\n".join(" ".join(f"{v:g}" for v in p) for p in torus)
        path.write_text(f"{len(torus)}\n{body}\n")
    else:
        np.savetxt(path, torus, fmt="%g", delimiter="," if name.endswith(".csv") else " ")
    found = _quantised(str(path))
    assert len(found) == 1, found
    assert found[0].startswith(f"{path}: coordinates are stored as decimal text, whose last "
                               "digit written at |z| = 300.") and "exact copies" in found[0]
    assert "more digits" in found[0]
    coarse = tmp_path / "coarse.xyz"  # near the origin, one decimal: 96.6 % of points merged
    np.savetxt(coarse, torus - FAR, fmt="%.1f")
    assert len(_quantised(str(coarse))) == 1


def test_decimal_text_with_enough_digits_or_on_an_exact_grid_does_not_warn(tmp_path):
    torus = pcshape.datasets.torus(3000, seed=0).points * 0.3
    grid = np.stack(np.meshgrid(np.arange(40), np.arange(40), [0]), -1).reshape(-1, 3)
    plane = np.c_[torus[:, :2], np.full(len(torus), 5.0)]  # z "5.0" on every row: exact
    files = {"far17.xyz": (torus + FAR, "%.17g"), "near.xyz": (torus, "%g"),
             "grid.xyz": (grid, "%d"),  # integers at their own spacing: nothing was lost
             "plane.xyz": (plane, None), "zeros.xyz": (plane * [1, 1, 0], None),
             "digits3.xyz": (torus, "%.3f")}  # a digit at 0.14 spacings, 0.28 % copies
    for name, (points, fmt) in files.items():
        if fmt is None:  # pcshape's own writer: the shortest repr, "5.0" and "0.0"
            pcshape.PointCloud(points).write(tmp_path / name)
        else:
            np.savetxt(tmp_path / name, points, fmt=fmt)
        with warnings.catch_warnings():
            warnings.simplefilter("error", PcshapeWarning)
            pcshape.read(tmp_path / name)
    header = tmp_path / "named.txt"  # named columns, x y z not first
    header.write_text("i x y z\n" + "\n".join(f"{i} {p[0]:g} {p[1]:g} {p[2]:g}"
                                               for i, p in enumerate(torus + FAR)) + "\n")
    assert len(_quantised(str(header))) == 1


# ------------------------------------------- huge files: refused before being read whole
HUGE = 20 * 2**30  # sparse: no disk used, but 18 s and 21 GB when read whole


@pytest.mark.parametrize("ext, reason", [(".pcd", "not a PCD file"), (".xyz", "NUL bytes"),
                                         (".txt", "NUL bytes"), (".off", "NUL bytes"),
                                         (".obj", "NUL bytes")])
def test_a_huge_file_of_zeros_is_refused_from_its_first_bytes(tmp_path, monkeypatch, ext,
                                                               reason):
    # the budget would refuse it too: unlimited, so only the look at the head refuses it
    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "none")
    path = tmp_path / f"z{ext}"
    with open(path, "wb") as fh:
        fh.truncate(HUGE)
    with pytest.raises(InputError, match=reason) as info:
        pcshape.read(path)
    assert str(path) in str(info.value)


PCD_HEAD = (b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
            b"WIDTH 100000000\nHEIGHT 1\nPOINTS 100000000\nDATA binary\n")


# text heads longer than the 64 kB a reader looks at first (then the sparse zeros follow)
@pytest.mark.parametrize("ext, head", [(".xyz", b"1 2 3\n" * 20000),
                                       (".off", b"OFF\n1 0 0\n" + b"0 0 0\n" * 20000),
                                       (".obj", b"v 1 2 3\n" * 20000), (".pcd", PCD_HEAD)],
                         ids=["xyz", "off", "obj", "pcd"])
def test_a_file_whose_parse_is_over_the_budget_is_refused_before_it_is_read(
        tmp_path, monkeypatch, ext, head):
    from pcshape.errors import MemoryBudgetError

    monkeypatch.setenv("PCSHAPE_MEMORY_BUDGET", "1GB")
    path = tmp_path / f"big{ext}"
    with open(path, "wb") as fh:  # a real head, then 2 GB of sparse zeros
        fh.write(head)
        fh.truncate(2 * 2**30)
    with pytest.raises(MemoryBudgetError, match="over the memory budget of 1 GB") as info:
        pcshape.read(path)
    message = str(info.value)
    assert message.startswith(f"{path}: reading this 2.15 GB ") and "\n" not in message
    # an ordinary file is read under that budget
    np.savetxt(tmp_path / "ok.xyz", PTS)
    assert len(pcshape.read(tmp_path / "ok.xyz")) == len(PTS)
