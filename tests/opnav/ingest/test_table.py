"""Geometry table → frames: the simulator's geometry written as a table comes back exactly; bad rows are named."""

from __future__ import annotations

import numpy as np
import pytest
from ingest_fixtures import simulated_pass, write_table

from opnav.bodies import get_body
from opnav.ingest import IngestError, table_frames
from replay.imageio import read_image


@pytest.fixture(scope="module")
def sim_pass(tmp_path_factory):
    return simulated_pass(tmp_path_factory.mktemp("pass"))


def test_table_reproduces_the_simulated_geometry(sim_pass, tmp_path):
    table = write_table(sim_pass, sim_pass.folder / "geometry.csv")
    frames = list(table_frames(table, get_body("Mars"), read_image))
    assert len(frames) == len(sim_pass.frames)
    for got, want in zip(frames, sim_pass.frames):
        assert got.t_ns == want.t_ns and got.camera == want.camera
        np.testing.assert_array_equal(got.image, want.image)
        np.testing.assert_allclose(got.truth.position_m, want.truth.position_m, rtol=0, atol=1e-6)
        np.testing.assert_allclose(got.truth.center_px, want.truth.center_px, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.truth.limb_conic, want.truth.limb_conic, rtol=1e-9, atol=1e-12)
        assert got.truth.apparent_radius_rad == pytest.approx(want.truth.apparent_radius_rad, rel=1e-12)
        np.testing.assert_allclose(got.sun_dir_inertial, want.sun_dir_inertial, rtol=0, atol=1e-15)


def test_table_without_positions_has_no_truth(sim_pass):
    table = write_table(sim_pass, sim_pass.folder / "nopos.csv", position=False)
    frames = list(table_frames(table, get_body("Mars"), read_image))
    assert [f.truth for f in frames] == [None] * len(sim_pass.frames)


def _edit(path, old, new):
    path.write_text(path.read_text(encoding="utf-8").replace(old, new, 1), encoding="utf-8")


@pytest.mark.parametrize("old, new, expected", [
    (",fx,", ",focal,", "unknown column 'focal'"),
    ("frame_001.png", "missing.png", "missing.png"),
])
def test_bad_rows_are_named(sim_pass, old, new, expected):
    table = write_table(sim_pass, sim_pass.folder / "bad.csv")
    _edit(table, old, new)
    with pytest.raises(IngestError, match=expected) as err:
        list(table_frames(table, get_body("Mars"), read_image))
    assert "bad.csv" in str(err.value) and "row " in str(err.value)


def test_non_number_cell_names_row_and_column(sim_pass):
    table = write_table(sim_pass, sim_pass.folder / "nan.csv")
    lines = table.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    cells = lines[3].split(",")
    cells[header.index("fx")] = "abc"
    lines[3] = ",".join(cells)
    table.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(IngestError, match=r"row 3 \(image 'frame_002.png'\): column 'fx' is 'abc', expected a number"):
        list(table_frames(table, get_body("Mars"), read_image))
