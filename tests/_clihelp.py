"""Shared by the CLI tests: running ``pcshape`` in-process and a text cloud with invalid rows."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pcshape import datasets
from pcshape.cli import main


def run_cli(args, capsys) -> tuple[int, str, str]:
    """``pcshape ARGS`` in this process: (exit code, stdout, stderr)."""
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def spheres_xyz_with_nan(folder: Path, n: int, seed: int, rows: list[int]) -> tuple[Path, int]:
    """``datasets.fused_spheres(n, seed)`` written as .xyz with a NaN row inserted before each
    of ``rows`` (indices into the clean points): ``(path, rows in the file)``."""
    pts = np.insert(datasets.fused_spheres(n, seed=seed).points, rows, np.nan, axis=0)
    path = folder / "spheres.xyz"
    np.savetxt(path, pts)
    return path, len(pts)
