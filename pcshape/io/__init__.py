"""Reading and writing point clouds and meshes.

Readers are registered by file extension; each returns plain arrays and raises
:class:`pcshape.InputError` naming the file and the problem.
"""
from __future__ import annotations

# Owned by the I/O work: read(), read_mesh(), write_cloud() and the reader registry.
