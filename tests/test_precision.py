"""The storage-resolution warning of ``pcshape.read`` (``pcshape.io._precision``): a lattice
of the data's own is not coarse storage, and text rounded to a step near the spacing is."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import pcshape
from pcshape import PcshapeWarning
from pcshape.io.text import _written_step

FAR = np.array([5e5, 4.2e6, 300.0])


def _quantised(path) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pcshape.read(path)
    return [str(w.message) for w in caught
            if issubclass(w.category, PcshapeWarning) and "quantised" in str(w.message)]


def _save(path, points, fmt=None):
    if path.suffix == ".npy":
        np.save(path, points)
    else:
        np.savetxt(path, points, fmt="%.18e" if fmt is None else fmt)
    return path


def _with_repeats(points, share=0.1, seed=0):
    """``points`` with ``share`` of its rows recorded a second time, in shuffled order."""
    rng = np.random.default_rng(seed)
    again = points[rng.choice(len(points), int(share * len(points)), replace=False)]
    both = np.r_[points, again]
    return both[rng.permutation(len(both))]


GRID = np.stack(np.meshgrid(np.arange(60), np.arange(60), [0]), -1).reshape(-1, 3)


@pytest.mark.parametrize("name, kind", [("g.xyz", "%d"), ("g32.npy", np.int32),
                                        ("g16.npy", np.int16), ("f32.npy", np.float32),
                                        ("far32.npy", "far")])
def test_an_integer_grid_with_repeated_rows_does_not_warn(tmp_path, name, kind):
    # a 60 x 60 unit grid (voxel indices, a depth image's pixels) with 360 rows recorded twice
    # (9.1 % copies): step 1 = spacing 1, exactly represented; "%d" text, int32/int16 and
    # float32 at 4.2e6 (integers below 2^24 are exact, step 0.5) all warned before
    grid = _with_repeats(GRID)
    if kind == "%d":
        path = _save(tmp_path / name, grid, "%d")
    elif kind == "far":
        path = _save(tmp_path / name, (grid + FAR).astype(np.float32))
    else:
        path = _save(tmp_path / name, grid.astype(kind))
    assert _quantised(path) == []


def test_voxel_indices_of_a_surface_with_repeated_rows_do_not_warn(tmp_path):
    torus = pcshape.datasets.torus(60000, seed=1).points * 20
    voxels = _with_repeats(np.unique(np.floor(torus), axis=0).astype(np.int64))
    assert _quantised(_save(tmp_path / "v.xyz", voxels, "%d")) == []
    assert _quantised(_save(tmp_path / "v.npy", voxels.astype(np.int32))) == []


@pytest.mark.parametrize("scale, copies", [(30, 0.169), (60, 0.044)])
def test_a_surface_rounded_to_integers_still_warns(tmp_path, scale, copies):
    # the torus (spacing 0.0246 * scale) rounded to whole units: 16.9 % / 4.4 % copies, and
    # only 71 % / 27 % of the positions one unit from their nearest (holes beside the merges)
    snapped = np.round(pcshape.datasets.torus(5000, seed=0).points * scale)
    assert 1 - len(np.unique(snapped, axis=0)) / len(snapped) == pytest.approx(copies, abs=2e-3)
    for path in (_save(tmp_path / "s.xyz", snapped, "%d"),
                 _save(tmp_path / "s.npy", snapped.astype(np.int32))):
        found = _quantised(path)
        assert len(found) == 1 and found[0].startswith(f"{path}: "), found


@pytest.mark.parametrize("scale", [0.5, 0.6])
def test_text_rounded_to_a_step_near_the_spacing_warns_with_few_copies(tmp_path, scale):
    # "%.2f" on the torus scaled 0.5 / 0.6 (spacing 0.0123 / 0.0147): 6.4 % / 4.4 % copies,
    # 4.4 % under the 5 % that was needed before, the digit 0.71 of the snapped spacing
    path = _save(tmp_path / "t.xyz", pcshape.datasets.torus(5000, seed=0).points * scale,
                 "%.2f")
    found = _quantised(path)
    assert len(found) == 1 and "decimal text" in found[0] and "is 0.01," in found[0]


def test_text_digit_exactly_half_the_spacing_does_not_warn(tmp_path):
    # "%.2f" on the torus * 0.7: the snapped median spacing is exactly two digits, computed
    # 0.01999999999999999, so the ratio 0.5000000000000002 warned by float noise alone; the
    # rule is "more than half" (eigenvalues 2.2 % off, 2.5 % at * 0.6, 1.6 % at * 0.8)
    from pcshape.io._precision import LIMIT_TEXT, check_resolution

    pts = np.round(pcshape.datasets.torus(5000, seed=0).points * 0.7, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PcshapeWarning)
        ratio = check_resolution(pts, None, None, step=np.full(3, 0.01))
    assert ratio == pytest.approx(LIMIT_TEXT, rel=1e-12)
    assert _quantised(_save(tmp_path / "t.xyz", pts, "%.2f")) == []


def test_more_copies_than_points_on_a_lattice_warns(tmp_path):
    # the torus * 10 rounded to integers: every position has a neighbour one unit away (a
    # lattice of its own, to look at) but 71 % of the points are copies: merged by storage
    snapped = np.round(pcshape.datasets.torus(5000, seed=0).points * 10)
    assert len(_quantised(_save(tmp_path / "m.xyz", snapped, "%d"))) == 1


def test_a_dense_plane_rounded_to_integers_warns(tmp_path):
    # 4000 random points on z = 0 at 1.5 per unit cell (true spacing 0.38) rounded to whole
    # units: every cell is filled (99.5 % of the positions one unit from their nearest) and
    # 48.2 % are copies, under MERGED; but 24 % of the positions hold 3 or more points, which
    # rows recorded twice never give
    rng = np.random.default_rng(0)
    pts = np.round(np.c_[rng.uniform(0, np.sqrt(4000 / 1.5), (4000, 2)), np.zeros(4000)])
    for path in (_save(tmp_path / "p.xyz", pts, "%d"),
                 _save(tmp_path / "p.npy", pts.astype(np.int32))):
        assert len(_quantised(path)) == 1, path


def test_a_grid_with_rows_drawn_again_at_random_does_not_warn(tmp_path):
    # 30 % more rows drawn with replacement (23 % copies): 3.9 % of the positions hold 3 or
    # 4 points, under MULTIPLE
    grid = np.r_[GRID, GRID[np.random.default_rng(0).integers(0, len(GRID), 1080)]]
    assert _quantised(_save(tmp_path / "g.xyz", grid, "%d")) == []


def test_a_checkerboard_of_a_grid_does_not_warn(tmp_path):
    # the (i + j) even cells of the 60 x 60 grid: every nearest neighbour sqrt 2 steps away,
    # exactly represented; only whole numbers of steps counted as a lattice, and it warned
    board = GRID[(GRID[:, 0] + GRID[:, 1]) % 2 == 0]
    assert _quantised(_save(tmp_path / "c.xyz", board, "%d")) == []
    assert _quantised(_save(tmp_path / "c.npy", _with_repeats(board).astype(np.int16))) == []


def test_an_integer_column_beside_fixed_decimals_keeps_its_step(tmp_path):
    # the torus * 40 (spacing 0.98) to 3 decimals, z to whole units, fmt "%.3f %.3f %d": the
    # 5 digits of "52.123" made z's step 0.001 and nothing warned; written all "%d" it warns
    pts = np.round(pcshape.datasets.torus(5000, seed=0).points * 40, 3)
    pts[:, 2] = np.round(pts[:, 2])
    path = _save(tmp_path / "m.xyz", pts, ["%.3f", "%.3f", "%d"])
    lines = path.read_text().splitlines()
    np.testing.assert_allclose(_written_step(lines, 0, 3, [0, 1, 2]), [1e-3, 1e-3, 1])
    found = _quantised(path)
    assert len(found) == 1 and "at |z| = " in found[0] and " is 1, " in found[0], found


def test_written_step_takes_the_significant_digits_the_writer_kept():
    # "%g" of a depth camera's cloud whose z is whole millimetres: z is written "0.891", its
    # values end there; the writer kept 6 digits (0.140083), so z is exact to 1e-6
    lines = ["0.140083 -0.26378 0.891", "0.1391 -0.263781 0.89", "-0.138123 0.2 0.445"]
    np.testing.assert_allclose(_written_step(lines, 0, 3, [0, 1, 2]), [1e-6, 1e-6, 1e-6])
    # fixed decimals: every axis keeps its place, whatever the magnitudes
    lines = ["500000.12 4200000.50 0.05", "500001.00 4200001.25 0.07"]
    np.testing.assert_allclose(_written_step(lines, 0, 3, [0, 1, 2]), [0.01, 0.01, 0.01])
    np.testing.assert_allclose(_written_step(["3 7 0", "12 5 1", "59 1 0"], 0, 3, [0, 1, 2]),
                               [1, 1, 1])
    # a format per column, z to two decimals ("0.80" padded): z keeps its 0.01
    lines = ["0.140083 -0.263780 0.80", "0.139100 -0.263781 0.89"]
    np.testing.assert_allclose(_written_step(lines, 0, 3, [0, 1, 2]), [1e-6, 1e-6, 0.01])
    # fixed decimals beside an integer column: the padded columns' digits are no count of S
    lines = ["52.120 -3.451 13", "51.903 -3.400 -12", "-0.125 50.010 7"]
    np.testing.assert_allclose(_written_step(lines, 0, 3, [0, 1, 2]), [1e-3, 1e-3, 1])


def test_g_text_of_a_cloud_with_millimetre_z_does_not_warn(tmp_path):
    # like milk.pcd written with np.savetxt(fmt="%g"): spacing 0.0015, z on whole millimetres
    # in the source itself; "0.891" read as a 1e-3 digit warned (0.68 spacings), no copies
    pts = pcshape.datasets.torus(5000, seed=0).points * 0.06 + [0.0, 0.0, 0.8]
    pts[:, 2] = np.round(pts[:, 2], 3)
    path = _save(tmp_path / "mm.xyz", pts, "%g")
    assert _quantised(path) == []
    path = _save(tmp_path / "mm2.xyz", pts, "%.3f")  # here the writer stopped at 1e-3
    assert len(_quantised(path)) == 1


def test_an_outlier_far_out_does_not_set_the_text_step(tmp_path):
    # np.savetxt's "%.18e": the point at 1e20 is written to 1e2, the torus to 1e-19; the place
    # at the largest |x| (100, 4000 spacings) is not the one the points sit on
    # (first: the digits are read from the first 2,000 lines)
    pts = np.vstack([[[1e20, 0.0, 0.0]], pcshape.datasets.torus(3000, seed=0).points])
    assert _quantised(_save(tmp_path / "o.xyz", pts)) == []
    # the same torus rounded to "%.2f" with the outlier: still the torus's own 0.01
    path = _save(tmp_path / "o2.xyz", np.vstack([[[1e9, 0.0, 0.0]], pts[1:] * 0.4]), "%.2f")
    assert len(_quantised(path)) == 1
