"""A generated corpus of malformed and hostile input files (nothing binary is committed).

Usage (Python API tests in ``tests/test_bad_input.py``; the CLI tests reuse it)::

    from badinput import make_corpus
    for case in make_corpus(tmp_path):
        ...   # case.path, case.kind, case.must_fail, case.warns

``make_corpus(tmpdir) -> list[Case]`` writes every file under ``tmpdir`` and returns one
:class:`Case` per input:

* ``path`` - the file (or directory / FIFO / missing path) to read;
* ``kind`` - a short identifier, e.g. ``"pcd-lzf-corrupt"`` (unique within the corpus);
* ``must_fail`` - what :func:`pcshape.read` must do: ``True`` raise :class:`pcshape.InputError`
  naming the file; ``False`` return a valid cloud; ``None`` either (e.g. an "unreadable"
  file when the tests run as root, who can read it anyway);
* ``warns`` - when ``must_fail`` is False: whether a :class:`pcshape.PcshapeWarning`
  (dropped NaN/inf points) is expected.

A file that reads fine may still be unusable further down (all points identical, collinear):
``kind`` says so, and the CLI must then give the one-line error too. The corpus covers the
kinds listed in issue 8: empty files; truncated PLY/PCD/OFF (headers promising more points
than present, cut mid-binary, absurd counts); wrong counts; unknown PCD field types; corrupt
LZF payloads; binary garbage under every extension; stray text tokens; only NaN; 1, 2 and 3
points; identical and collinear points; huge (1e12) and tiny (1e-12) coordinates; mixed
NaN/inf; directories, FIFOs, missing and unreadable paths; unknown extensions.
"""
from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["Case", "make_corpus"]


class Case(NamedTuple):
    path: str
    kind: str
    must_fail: bool | None
    warns: bool = False


def _lzf_compress(data: bytes) -> bytes:
    import lzf

    out = lzf.compress(data)
    if out is None:  # incompressible: lzf.compress gives up; store literal runs instead
        out = b"".join(bytes([min(32, len(data) - i) - 1]) + data[i:i + 32]
                       for i in range(0, len(data), 32))
    return out


def _pcd_header(fields="x y z", size="4 4 4", type_="F F F", count="1 1 1", width=None,
                height=1, points=None, data="ascii", n=4) -> bytes:
    width = n if width is None else width
    points = n if points is None else points
    return (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\n"
            f"SIZE {size}\nTYPE {type_}\nCOUNT {count}\nWIDTH {width}\nHEIGHT {height}\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n").encode()


def _ply_header(n, fmt="ascii", props=("float x", "float y", "float z"), faces=None) -> bytes:
    lines = ["ply", f"format {fmt} 1.0", f"element vertex {n}"]
    lines += [f"property {p}" for p in props]
    if faces is not None:
        lines += [f"element face {faces}", "property list uchar int vertex_indices"]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode()


def _xyz(points) -> bytes:
    return "".join(" ".join(repr(float(v)) for v in p) + "\n" for p in points).encode()


def make_corpus(tmpdir: str | os.PathLike) -> list[Case]:
    """Write the corpus into ``tmpdir`` (created if needed) and return its cases."""
    root = Path(tmpdir)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1234)
    cases: list[Case] = []

    def add(name: str, content: bytes | None, kind: str, must_fail: bool | None,
            warns: bool = False) -> Path:
        path = root / name
        if content is not None:
            path.write_bytes(content)
        cases.append(Case(str(path), kind, must_fail, warns))
        return path

    pts = rng.normal(size=(50, 3))
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)

    # --- valid controls (one per format), so "must succeed" paths are exercised too
    add("good.xyz", _xyz(pts), "good-xyz", False)
    add("good.pcd", _pcd_header(n=50) + _xyz(pts), "good-pcd-ascii", False)
    add("good.ply", _ply_header(50) + _xyz(pts), "good-ply-ascii", False)
    add("good.off", b"OFF\n4 4 0\n" + _xyz(tet) + b"3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n",
        "good-off", False)
    good_npy = root / "good.npy"
    np.save(good_npy, pts)
    cases.append(Case(str(good_npy), "good-npy", False))

    # --- empty files, every extension
    for ext in ("ply", "pcd", "xyz", "txt", "csv", "off", "obj", "stl", "npy"):
        add(f"empty.{ext}", b"", f"empty-{ext}", True)
    add("whitespace.xyz", b"  \n\n\t\n", "blank-lines-xyz", True)

    # --- truncated PLY
    add("trunc_ascii.ply", _ply_header(100) + _xyz(pts[:10]), "ply-ascii-fewer-vertices", True)
    binbody = pts.astype("<f4").tobytes()
    add("trunc_bin.ply", _ply_header(50, "binary_little_endian") + binbody[: len(binbody) // 2 + 3],
        "ply-binary-cut-mid-record", True)
    add("noend.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n",
        "ply-header-no-end", True)
    add("huge_count.ply", _ply_header(10**12, "binary_little_endian") + binbody,
        "ply-binary-count-1e12", True)
    add("huge_count_ascii.ply", _ply_header(10**12) + _xyz(pts), "ply-ascii-count-1e12", True)
    add("faces_cut.ply", _ply_header(4, faces=10) + _xyz(tet) + b"3 0 1 2\n",
        "ply-faces-fewer-than-header", True)
    add("bad_face_index.ply", _ply_header(4, faces=1) + _xyz(tet) + b"3 0 1 99\n",
        "ply-face-index-out-of-range", True)
    add("stray.ply", _ply_header(4) + b"0 0 0\n1 0 0\n0 abc 0\n0 0 1\n", "ply-ascii-stray-token",
        True)
    add("novertex.ply", b"ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n",
        "ply-no-vertex-element", True)
    add("noxyz.ply", b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float a\nend_header\n"
        b"1\n2\n3\n4\n", "ply-no-xyz-properties", True)
    add("badformat.ply", b"ply\nformat weird 1.0\nelement vertex 1\nproperty float x\nend_header\n",
        "ply-unknown-format", True)
    add("badtype.ply", b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float128 x\n"
        b"property float y\nproperty float z\nend_header\n" + _xyz(tet), "ply-unknown-type", True)
    add("negcount.ply", _ply_header(-5) + _xyz(tet), "ply-negative-count", True)

    # --- truncated / inconsistent PCD
    add("trunc_ascii.pcd", _pcd_header(n=100) + _xyz(pts[:10]), "pcd-ascii-fewer-points", True)
    add("extra_ascii.pcd", _pcd_header(n=10) + _xyz(pts[:20]), "pcd-ascii-more-points", True)
    add("trunc_bin.pcd", _pcd_header(n=50, data="binary") + binbody[:301],
        "pcd-binary-cut-mid-record", True)
    raw = b"".join(pts[:, i].astype("<f4").tobytes() for i in range(3))
    comp = _lzf_compress(raw)
    good_lzf = struct.pack("<II", len(comp), len(raw)) + comp
    add("good_lzf.pcd", _pcd_header(n=50, data="binary_compressed") + good_lzf,
        "good-pcd-binary-compressed", False)
    add("trunc_lzf.pcd", _pcd_header(n=50, data="binary_compressed") + good_lzf[: len(good_lzf) // 2],
        "pcd-lzf-cut", True)
    corrupt = bytearray(comp)
    for i in range(0, len(corrupt), 7):
        corrupt[i] ^= 0xA5
    add("corrupt_lzf.pcd", _pcd_header(n=50, data="binary_compressed")
        + struct.pack("<II", len(corrupt), len(raw)) + bytes(corrupt), "pcd-lzf-corrupt", True)
    add("lzf_wrong_size.pcd", _pcd_header(n=50, data="binary_compressed")
        + struct.pack("<II", len(comp), len(raw) * 2) + comp, "pcd-lzf-wrong-uncompressed-size",
        True)
    add("lzf_bomb.pcd", _pcd_header(n=10**8, data="binary_compressed")
        + struct.pack("<II", 16, 12 * 10**8) + bytes(16), "pcd-lzf-claims-1.2GB-from-16-bytes",
        True)
    add("lzf_random.pcd", _pcd_header(n=50, data="binary_compressed")
        + struct.pack("<II", 400, len(raw)) + rng.bytes(400), "pcd-lzf-random-payload", True)
    add("huge_points.pcd", _pcd_header(n=4, width=10**12, points=10**12, data="binary") + binbody,
        "pcd-binary-count-1e12", True)
    add("huge_points_ascii.pcd", _pcd_header(n=4, width=10**12, points=10**12) + _xyz(pts),
        "pcd-ascii-count-1e12", True)
    add("wh_mismatch.pcd", _pcd_header(n=50, width=7, height=3) + _xyz(pts),
        "pcd-width-height-vs-points", True)
    add("size_mismatch.pcd", _pcd_header(size="4 4", n=50) + _xyz(pts), "pcd-size-count-mismatch",
        True)
    add("unknown_type.pcd", _pcd_header(type_="F F X", n=50) + _xyz(pts), "pcd-unknown-field-type",
        True)
    add("bad_size.pcd", _pcd_header(size="4 4 3", n=50) + _xyz(pts), "pcd-float-size-3", True)
    add("count_zero.pcd", _pcd_header(count="1 1 0", n=50) + _xyz(pts), "pcd-count-zero", True)
    add("no_data.pcd", _pcd_header(n=4).replace(b"DATA ascii\n", b""), "pcd-no-data-line", True)
    add("bad_encoding.pcd", _pcd_header(n=4, data="zip") + _xyz(tet), "pcd-unknown-encoding", True)
    add("stray.pcd", _pcd_header(n=4) + b"0 0 0\n1 0 0\n0 1 zz\n0 0 1\n", "pcd-ascii-stray-token",
        True)
    add("no_xyz.pcd", _pcd_header(fields="a b c", n=4) + _xyz(tet), "pcd-no-xyz-fields", True)
    add("garbage_header.pcd", b"HELLO WORLD\n" + _xyz(tet), "pcd-garbage-header", True)

    # --- truncated / inconsistent OFF, OBJ, STL
    add("trunc.off", b"OFF\n100 10 0\n" + _xyz(pts[:20]), "off-fewer-vertices", True)
    add("trunc_faces.off", b"OFF\n4 10 0\n" + _xyz(tet) + b"3 0 1 2\n", "off-fewer-faces", True)
    add("nocounts.off", b"OFF\n", "off-no-counts", True)
    add("huge.off", b"OFF\n1000000000000 1 0\n" + _xyz(tet), "off-count-1e12", True)
    add("neg.off", b"OFF\n-4 0 0\n" + _xyz(tet), "off-negative-count", True)
    add("badface.off", b"OFF\n4 1 0\n" + _xyz(tet) + b"3 0 1 7\n", "off-face-index-out-of-range",
        True)
    add("stray.off", b"OFF\n4 0 0\n0 0 0\n1 0 0\n0 foo 0\n0 0 1\n", "off-stray-token", True)
    add("notoff.off", b"PLY\n4 0 0\n" + _xyz(tet), "off-wrong-magic", True)
    add("stray.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 x\nv 0 0 1\n", "obj-stray-token", True)
    add("badface.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 9\n", "obj-face-index-out-of-range",
        True)
    add("noverts.obj", b"# nothing\nf 1 2 3\n", "obj-no-vertices", True)
    stl = bytes(80) + struct.pack("<I", 10) + bytes(50 * 3)
    add("trunc.stl", stl, "stl-binary-cut", True)
    add("stl_ascii_cut.stl", b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n",
        "stl-ascii-cut", True)

    # --- binary garbage under every extension
    for ext in ("ply", "pcd", "xyz", "csv", "off", "obj", "stl", "npy"):
        add(f"garbage.{ext}", rng.bytes(4096), f"garbage-{ext}", True)
    add("garbage_ply_magic.ply", b"ply\n" + rng.bytes(2000), "garbage-after-ply-magic", True)
    add("npy_magic_garbage.npy", b"\x93NUMPY\x01\x00" + rng.bytes(500), "npy-corrupt-header", True)

    # --- text with stray tokens / wrong shapes
    add("stray.xyz", b"0 0 0\n1 0 0\n0 1 0\n0 0 1\nhello world 3\n1 1 1\n", "xyz-stray-token", True)
    add("ragged.xyz", b"0 0 0\n1 0 0\n0 1\n0 0 1\n1 1 1\n", "xyz-ragged-columns", True)
    add("two_cols.csv", b"x,y\n0,0\n1,0\n0,1\n1,1\n", "csv-two-columns", True)
    add("header_only.csv", b"x,y,z\n", "csv-header-only", True)
    add("latin1.xyz", "é 1 2\n".encode("latin-1") * 5, "xyz-not-utf8", True)
    add("utf16.xyz", _xyz(pts).decode().encode("utf-16"), "xyz-utf16", True)
    add("header_ok.csv", b"# exported\nX,Y,Z,intensity\n" + b"".join(
        f"{a},{b},{c},{i}\n".encode() for i, (a, b, c) in enumerate(pts)), "csv-with-header", False)

    # --- NumPy arrays of the wrong kind
    def npy(name, array, kind, must_fail, warns=False, **kw):
        path = root / name
        np.save(path, array, **kw)
        cases.append(Case(str(path), kind, must_fail, warns))

    npy("obj.npy", np.array([{"a": 1}, None], dtype=object), "npy-object-pickle", True,
        allow_pickle=True)
    npy("twocol.npy", rng.normal(size=(10, 2)), "npy-two-columns", True)
    npy("onedim.npy", rng.normal(size=30), "npy-one-dimensional", True)
    npy("strings.npy", np.array([["a", "b", "c"]] * 5), "npy-strings", True)
    npy("complex.npy", rng.normal(size=(10, 3)) + 1j, "npy-complex", True)
    header_only = root / "trunc.npy"
    np.save(header_only, rng.normal(size=(1000, 3)))
    header_only.write_bytes(header_only.read_bytes()[:300])
    cases.append(Case(str(header_only), "npy-truncated-data", True))
    big = root / "huge_shape.npy"
    hdr = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000, 3), }"
    hdr = hdr + " " * (118 - len(hdr)) + "\n"
    big.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(hdr)) + hdr.encode() + bytes(96))
    cases.append(Case(str(big), "npy-shape-1e12", True))

    # --- NaN / inf and too few points
    nan_pts = np.full((20, 3), np.nan)
    add("only_nan.xyz", _xyz(nan_pts), "xyz-only-nan", True)
    add("only_nan.pcd", _pcd_header(n=20) + _xyz(nan_pts), "pcd-only-nan", True)
    npy("only_nan.npy", nan_pts, "npy-only-nan", True)
    add("only_inf.ply", _ply_header(5) + b"inf 0 0\n-inf 1 1\nnan 2 2\ninf inf inf\n0 nan 0\n",
        "ply-only-inf-nan", True)
    mixed = pts.copy()
    mixed[::5, 0] = np.nan
    mixed[1::7, 2] = np.inf
    mixed[3::11, 1] = -np.inf
    add("mixed_nan_inf.xyz", _xyz(mixed), "xyz-mixed-nan-inf", False, warns=True)
    add("mixed_nan_inf.pcd", _pcd_header(n=50) + _xyz(mixed), "pcd-mixed-nan-inf", False, warns=True)
    npy("mixed_nan_inf.npy", mixed, "npy-mixed-nan-inf", False, warns=True)
    few_nan = pts[:6].copy()
    few_nan[:3] = np.nan
    add("three_left.xyz", _xyz(few_nan), "xyz-3-finite-after-nan", True)
    for k in (1, 2, 3):
        add(f"points_{k}.xyz", _xyz(pts[:k]), f"xyz-{k}-points", True)
        add(f"points_{k}.ply", _ply_header(k) + _xyz(pts[:k]), f"ply-{k}-points", True)
    add("points_1.pcd", _pcd_header(n=1) + _xyz(pts[:1]), "pcd-1-point", True)
    add("points_0.pcd", _pcd_header(n=0), "pcd-0-points", True)
    add("points_0.ply", _ply_header(0), "ply-0-points", True)
    add("points_4.xyz", _xyz(tet), "xyz-4-points-minimum", False)

    # --- degenerate but readable geometry (reading succeeds; later stages decide)
    add("identical.xyz", _xyz(np.ones((30, 3))), "xyz-all-identical (unusable downstream)", False)
    line = np.outer(np.linspace(0, 1, 40), [1.0, 2.0, 3.0])
    add("collinear.xyz", _xyz(line), "xyz-collinear (degenerate downstream)", False)
    add("huge_coords.xyz", _xyz(pts * 1e12), "xyz-coordinates-1e12", False)
    add("tiny_coords.xyz", _xyz(pts * 1e-12), "xyz-coordinates-1e-12", False)
    add("huge_coords.pcd", _pcd_header(n=50, data="binary") + (pts * 1e12).astype("<f4").tobytes(),
        "pcd-binary-coordinates-1e12", False)
    add("overflow_f4.pcd", _pcd_header(n=4) + b"1e39 0 0\n0 0 0\n1 0 0\n0 1 0\n",
        "pcd-ascii-value-overflows-declared-float32", None)

    # --- paths that are not regular readable files
    d = root / "a_directory.ply"
    d.mkdir(exist_ok=True)
    cases.append(Case(str(d), "directory-with-ply-name", True))
    cases.append(Case(str(root / "missing.xyz"), "missing-file", True))
    dangling = root / "dangling.pcd"
    if not dangling.is_symlink():
        dangling.symlink_to(root / "nowhere.pcd")
    cases.append(Case(str(dangling), "dangling-symlink", True))
    if hasattr(os, "mkfifo"):
        fifo = root / "fifo.xyz"
        if not fifo.exists():
            os.mkfifo(fifo)
        cases.append(Case(str(fifo), "fifo-would-block", True))
    locked = add("unreadable.xyz", _xyz(pts), "unreadable-permissions",
                 None if os.geteuid() == 0 else True)
    locked.chmod(0)
    add("unknown.foo", _xyz(pts), "unknown-extension", True)
    add("noextension", _xyz(pts), "no-extension", True)
    return cases
