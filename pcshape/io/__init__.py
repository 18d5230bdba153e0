"""Reading and writing point clouds and meshes.

Readers are registered by file extension (after trimesh's ``exchange`` loaders); each
returns plain arrays in a :class:`RawCloud` and raises :class:`pcshape.InputError` naming
the file and the problem. :func:`read` adds the checks every format shares: the path is a
readable file, non-finite points are dropped with a :class:`pcshape.PcshapeWarning`, and at
least ``min_points`` points remain. Any other exception a parser raises is turned into an
``InputError`` too, so a caller never sees a parser's traceback.

Formats (see ``docs/io.md``): ``.ply`` (ascii/binary, clouds or meshes), ``.pcd`` (ascii,
binary, binary_compressed), ``.xyz``/``.txt``/``.csv``/``.pts``, ``.npy``, and meshes
``.off``, ``.obj``, ``.stl`` (their vertices).
"""
from __future__ import annotations

import os
from typing import Any, Callable

import numpy as np

from ..cloud import MIN_POINTS, PointCloud, _Owned, check_points
from ..errors import InputError, MemoryBudgetError
from ._raw import RawCloud, text_path
from .mesh import Mesh, MeshSample, sample_mesh

__all__ = ["read", "read_mesh", "check_file", "write_cloud", "READERS", "MESH_READERS",
           "register_reader", "Mesh", "MeshSample", "sample_mesh", "RawCloud",
           "supported_extensions"]

# extension (lower case, with the dot) -> (format name, module, function); imported on use so
# that reading one format does not import every parser
_READERS: dict[str, tuple[str, str, str]] = {
    ".ply": ("PLY", ".ply", "read_ply"),
    ".pcd": ("PCD", ".pcd", "read_pcd"),
    ".xyz": ("text", ".text", "read_text"),
    ".txt": ("text", ".text", "read_text"),
    ".csv": ("text", ".text", "read_text"),
    ".pts": ("text", ".text", "read_text"),
    ".asc": ("text", ".text", "read_text"),
    ".npy": ("NPY", ".npy", "read_npy"),
    ".off": ("OFF", ".meshfmt", "read_off"),
    ".obj": ("OBJ", ".meshfmt", "read_obj"),
    ".stl": ("STL", ".meshfmt", "read_stl"),
}
# formats that can carry faces
_MESH_EXTENSIONS = {".ply", ".off", ".obj", ".stl"}

READERS: dict[str, Callable[[str], RawCloud]] = {}
MESH_READERS = _MESH_EXTENSIONS


def register_reader(extension: str, function: Callable[[str], RawCloud], *,
                    name: str | None = None) -> None:
    """Register ``function(path) -> RawCloud`` for files ending in ``extension``.

    Parameters
    ----------
    extension : str
        File extension, with or without the dot; matched case-insensitively. It replaces
        the built-in reader of that extension, if any.
    function : callable
        ``function(path: str) -> RawCloud``; :func:`read` then checks the points it returns
        as for every format.
    name : str, optional
        Format name used in messages; default the extension in upper case.
    """
    # checked here: an int died in .lower(), and a None function was accepted and failed at
    # the first read with "'NoneType' object is not callable"
    if not isinstance(extension, str):
        raise TypeError(f"extension must be a str such as '.xyz' or 'xyz', got "
                        f"{type(extension).__name__} {extension!r}")
    body = extension[1:] if extension.startswith(".") else extension
    if not body or any(c in body for c in "./\\ \t\n"):
        raise ValueError("extension must be one file extension such as '.xyz' or 'xyz' (no "
                         f"other dot, no separator or space), got {extension!r}")
    if not callable(function):
        raise TypeError(f"function must be a callable function(path) -> RawCloud, got "
                        f"{type(function).__name__}")
    if name is not None and not isinstance(name, str):
        raise TypeError(f"name must be a str (the format's name in messages) or None, got "
                        f"{type(name).__name__}")
    ext = extension.lower() if extension.startswith(".") else "." + extension.lower()
    READERS[ext] = function
    _READERS.pop(ext, None)
    _NAMES[ext] = name or ext[1:].upper()


_NAMES: dict[str, str] = {}


def supported_extensions() -> list[str]:
    """The file extensions :func:`read` understands."""
    return sorted(set(_READERS) | set(READERS))


def _reader_for(path: str) -> tuple[str, Callable[[str], RawCloud]]:
    ext = os.path.splitext(path)[1].lower()
    if ext in READERS:
        return _NAMES.get(ext, ext[1:].upper()), READERS[ext]
    if ext not in _READERS:
        known = " ".join(supported_extensions())
        what = f"unknown file extension {ext!r}" if ext else "no file extension"
        raise InputError(f"{what}; supported: {known}", path)
    import importlib

    fmt, module, func = _READERS[ext]
    return fmt, getattr(importlib.import_module(module, __name__), func)


# what is wrong with a path, worded once: pcshape.read and every command say the same
NO_FILE = "no such file"
DANGLING = "no such file (a dangling symbolic link)"
LINK_LOOP = "a symbolic link loop"
DIRECTORY = "is a directory, not a file"
NOT_REGULAR = "not a regular file"
DENIED = "permission denied"
EMPTY = "file is empty"


def check_file(path: str | bytes | os.PathLike, *, allow_empty: bool = False) -> str:
    """Refuse, naming the file, a path that cannot be read as a file; return it as ``str``.

    The messages :func:`read` and the command line give (``FILE: what``): a missing file,
    a dangling symbolic link, a link loop, a directory, a FIFO or device (reading would
    block or never end), no read permission, an empty file (unless ``allow_empty``).

    Parameters
    ----------
    path : str, bytes or path-like
    allow_empty : bool
        Accept a file of 0 bytes (default False: an :class:`InputError`).

    Returns
    -------
    str
        ``path`` as ``str`` (a bytes path decoded with ``os.fsdecode``).
    """
    import errno
    import stat

    path = text_path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:  # links that lead back to themselves
            raise InputError(LINK_LOOP, path) from None
        if exc.errno in (errno.EACCES, errno.EPERM):  # a folder on the way is not searchable
            raise InputError(DENIED, path) from None
        if exc.errno not in (errno.ENOENT, errno.ENOTDIR):
            raise InputError(f"cannot be opened ({exc.strerror or exc})", path) from None
        raise InputError(DANGLING if os.path.islink(path) else NO_FILE, path) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(DIRECTORY, path)
    if not stat.S_ISREG(st.st_mode):  # a FIFO or device would block or never end
        raise InputError(NOT_REGULAR, path)
    if not os.access(path, os.R_OK):
        raise InputError(DENIED, path)
    if st.st_size == 0 and not allow_empty:
        raise InputError(EMPTY, path)
    return path


#: bytes a reader looks at before it reads a file whole: enough for a PCD header and a few
#: hundred lines of text, so a file that is not of its format (20 GB of zeros) is refused at
#: once instead of after reading it all
HEAD_BYTES = 1 << 16
#: a parse this small is not checked against the memory budget: no budget is set so low (the
#: interpreter with NumPy and SciPy takes about 100 MB)
_NO_BUDGET_BELOW = 64e6


def read_whole(path: str, fmt: str, head_check: Callable[[bytes, int], float], *,
               hint: str = "convert it to a binary format (.npy, binary .ply), or subsample "
                           "or split it") -> bytes:
    """Read a file whole, once its first bytes and the memory its parse will take pass.

    Parameters
    ----------
    path : str
        The file (already :func:`check_file`-ed).
    fmt : str
        Format name for the messages ("text", "OFF", ...).
    head_check : callable ``head_check(head, size) -> float``
        Given the first :data:`HEAD_BYTES` bytes (all of a shorter file) and the file's size,
        raises :class:`InputError` (its path may be None: the file's is added) when they show
        it is not of the format, else returns the bytes the parse will hold at its peak (the
        reader's measured expansion).
    hint : str
        The way out the refusal names.

    Raises
    ------
    InputError
        From ``head_check``.
    MemoryBudgetError
        The parse would take more than :func:`pcshape.memory.memory_budget`: refused before
        the file is read (a 20 GB file took 18 s and 21 GB before its first bytes were
        looked at).
    """
    from ..memory import check_budget, format_size

    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        head = fh.read(HEAD_BYTES)
        try:
            need = head_check(head, size)
        except InputError as exc:
            if exc.path is not None:
                raise
            raise InputError(exc.reason, path) from None
        if need > _NO_BUDGET_BELOW:  # psutil's look at the memory cost 0.14 ms a read
            check_budget(need, f"{path}: reading this {format_size(size)} {fmt} file",
                         hint=hint)
        if len(head) < HEAD_BYTES:  # the whole file is already here
            return head
        fh.seek(0)
        return fh.read()


def text_head_check(base: float, per_line: float,
                    not_text: str) -> Callable[[bytes, int], float]:
    """A ``head_check`` for :func:`read_whole` of a line-based text format.

    The parse holds about ``base`` bytes per byte of file plus ``per_line`` bytes per line
    (Python strings and lists per line); the lines are counted in the head. A NUL byte in the
    head is ``not_text`` (binary data, or a sparse file of zeros).
    """

    def check(head: bytes, size: int) -> float:
        if b"\x00" in head:
            raise InputError(not_text, None)
        lines_per_byte = (head.count(b"\n") + 1) / max(len(head), 1)
        return size * (base + per_line * min(lines_per_byte, 0.5))

    return check


def _one_line(text: Any) -> str:
    return " ".join(str(text).split())


def _parse(path: str) -> tuple[str, RawCloud]:
    """Run the format's parser, turning every failure into an :class:`InputError`."""
    path = check_file(path)
    fmt, reader = _reader_for(path)
    try:
        raw = reader(path)
    except (InputError, MemoryBudgetError):  # the budget's refusal names size and way out
        raise
    except MemoryError:
        raise InputError(f"not enough memory to read this {fmt} file", path) from None
    except PermissionError:
        raise InputError(DENIED, path) from None
    except IsADirectoryError:
        raise InputError(DIRECTORY, path) from None
    except UnicodeDecodeError:
        raise InputError(f"not a valid {fmt} file (undecodable bytes in a text part)",
                         path) from None
    except Exception as exc:  # noqa: BLE001 - any parser failure is bad input, said in one line
        detail = _one_line(exc) or type(exc).__name__
        raise InputError(f"not a valid {fmt} file ({detail})", path) from None
    return fmt, raw


def read(path: str | bytes | os.PathLike, *, min_points: int = MIN_POINTS) -> PointCloud:
    """Read a point cloud (or a mesh's vertices) from a file.

    Parameters
    ----------
    path : str, bytes or path-like
        A ``.ply``, ``.pcd``, ``.xyz``/``.txt``/``.csv``/``.pts``, ``.npy``, ``.off``,
        ``.obj`` or ``.stl`` file; the extension picks the reader.
    min_points : int
        Fewest finite points accepted (4 by default: the operators need a neighbourhood).

    Returns
    -------
    PointCloud
        ``points`` (n, 3) float64; ``normals``, ``colors`` and other per-point ``fields``
        when the file has them; ``source`` the path; ``valid_mask`` which of the file's
        points were kept.

    Raises
    ------
    InputError
        ``"FILE: what is wrong"`` for a missing, unreadable, empty, malformed or truncated
        file, an unknown extension, or fewer than ``min_points`` finite points.

    Warns
    -----
    PcshapeWarning
        When points with NaN or inf coordinates were dropped (says how many); when the file
        stores the coordinates in a type (float32, float16, integers) whose step at the
        cloud's largest |coordinate| exceeds 10 % of the median nearest-neighbour distance:
        the shape is quantised (float32 steps 0.5 at 4.2e6), see ``docs/io.md``.
    """
    path = text_path(path)
    _, raw = _parse(path)
    # too few usable points is an error on its own: no "dropped" warning before it, so the
    # command line prints exactly one line
    coords = np.asarray(raw.points, dtype=np.float64)
    if coords.ndim == 2 and coords.shape[1] == 3:
        n_finite = int(np.isfinite(coords).all(axis=1).sum())
        if n_finite < min_points:
            dropped = len(coords) - n_finite
            why = f" ({dropped} with NaN/inf coordinates)" if dropped else ""
            raise InputError(f"the file has {n_finite} valid point(s){why}; at least "
                             f"{min_points} are needed", path)
    points, kept = check_points(raw.points, name="the file", min_points=min_points,
                                drop_nonfinite=True, path=path)
    all_kept = bool(kept.all())
    from ._precision import check_resolution

    check_resolution(points, getattr(raw, "coord_dtype", None), path,
                     step=getattr(raw, "coord_step", None))

    def pick(values: np.ndarray | None) -> Any:
        if values is None:
            return None
        return _Owned(values if all_kept else values[kept])

    # the reader's arrays and check_points' copy are this call's own: handed over, not
    # copied again by PointCloud (a 1,000,000-point PLY read took 24.8 MiB more at peak)
    return PointCloud(_Owned(points), normals=pick(raw.normals), colors=pick(raw.colors),
                      fields={k: pick(v) for k, v in raw.fields.items()}, source=path,
                      valid_mask=_Owned(kept))


def read_mesh(path: str | bytes | os.PathLike) -> Mesh:
    """Read a triangle mesh (``.off``, ``.obj``, ``.stl``, or ``.ply`` with faces).

    Polygons are split into triangles (fans). Raises :class:`InputError` for files with no
    faces, face indices out of range, or non-finite vertices.

    Parameters
    ----------
    path : str, bytes or path-like
        A ``.off``, ``.obj``, ``.stl`` or ``.ply`` file; the extension picks the reader. A
        point-cloud-only format (``.pcd``, ``.xyz``, ``.npy``, …) is an :class:`InputError`.

    Returns
    -------
    Mesh
        ``vertices`` (nv, 3) float64, ``faces`` (nf, 3) int64, ``source`` the path,
        ``normals`` the file's vertex normals or None.
    """
    path = text_path(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in _MESH_EXTENSIONS and ext in _READERS:
        raise InputError(f"{ext} files hold point clouds, not meshes; "
                         f"mesh formats: {' '.join(sorted(_MESH_EXTENSIONS))}", path)
    fmt, raw = _parse(path)
    if raw.faces is None or len(raw.faces) == 0:
        raise InputError(f"this {fmt} file has no faces (it is a point cloud, not a mesh)", path)
    vertices = np.asarray(raw.points, dtype=np.float64)
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices).all(axis=1)).sum())
        raise InputError(f"{bad} mesh vertices have NaN or inf coordinates", path)
    return Mesh(vertices, raw.faces, source=path, normals=raw.normals)


def write_cloud(path: str | bytes | os.PathLike, cloud: PointCloud | Any,
                **per_point_fields: Any) -> None:
    """Write a cloud (plus extra per-point fields) to ``.ply``, ``.xyz``/``.txt`` or ``.npy``.

    See :func:`pcshape.io.write.write_cloud`.

    Parameters
    ----------
    path : str, bytes or path-like
        Output file; its extension picks the format. Written atomically.
    cloud : PointCloud or (n, 3) array
    **per_point_fields : (n,) or (n, k) arrays
        Extra per-point columns, e.g. ``hks=values``, ``label=labels``.
    """
    from .write import write_cloud as _write

    _write(path, cloud, **per_point_fields)
