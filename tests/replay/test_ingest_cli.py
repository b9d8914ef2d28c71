"""``opnav ingest table``: a dataset the reader reads back with the table's geometry as reference truth; bad
input exits 2 naming the file and frame and leaves nothing at the output."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ingest_fixtures import simulated_pass, write_table

from opnav.frame import TRUTH_KIND_REFERENCE, truth_provenance
from opnav.mcap_format import DatasetReader
from replay.cli import main


@pytest.fixture(scope="module")
def sim_pass(tmp_path_factory):
    return simulated_pass(tmp_path_factory.mktemp("pass"))


def test_ingest_table_writes_a_reference_dataset(sim_pass, tmp_path, capsys):
    table = write_table(sim_pass, sim_pass.folder / "geometry.csv")
    out = tmp_path / "out.mcap"
    code = main(["ingest", "table", str(table), "--body", "Mars", "-o", str(out), "--position-sigma", "25",
                 "--gain", "8", "--no-progress"])
    assert code == 0, capsys.readouterr().err
    reader = DatasetReader(out)
    provenance = truth_provenance(reader.info)
    assert provenance.kind == TRUTH_KIND_REFERENCE and provenance.position_sigma_m == 25.0
    assert provenance.attitude_sigma_rad is None and "σ position 25 m" in provenance.label
    assert reader.info.extra["gain_e_per_dn"] == "8.0"
    frames = list(reader)
    assert [f.t_ns for f in frames] == [f.t_ns for f in sim_pass.frames]
    for got, want in zip(frames, sim_pass.frames):
        np.testing.assert_allclose(got.truth.center_px, want.truth.center_px, rtol=0, atol=1e-9)


def test_simulated_file_reads_as_simulator_truth(sim_pass):
    assert truth_provenance(DatasetReader(sim_pass.dataset).info).label == "simulator truth"


def _assert_refused(args, out, capsys, *needles):
    code = main([*args, "-o", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    for needle in needles:
        assert needle in err
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]  # no temporary left


def test_image_size_disagreeing_with_the_camera_is_refused(sim_pass, tmp_path, capsys):
    table = write_table(sim_pass, sim_pass.folder / "geometry.csv")
    camera = tmp_path / "camera.json"
    c = sim_pass.frames[0].camera
    camera.write_text(json.dumps({**c.to_dict(), "width": 256, "height": 256, "cx": 127.5, "cy": 127.5}), encoding="utf-8")
    _assert_refused(["ingest", "table", str(table), "--body", "Mars", "--camera", str(camera)], tmp_path / "o.mcap", capsys,
                    "geometry.csv: row 1 (image 'frame_000.png')", "image is 128x128 px (W x H) but the camera is 256x256")


def test_a_bad_last_row_leaves_nothing_written(sim_pass, tmp_path, capsys):
    table = write_table(sim_pass, sim_pass.folder / "late.csv")
    lines = table.read_text(encoding="utf-8").splitlines()
    lines[-1] = lines[-1].replace("frame_003.png", "gone.png")
    table.write_text("\n".join(lines) + "\n", encoding="utf-8")
    _assert_refused(["ingest", "table", str(table), "--body", "Mars"], tmp_path / "o.mcap", capsys,
                    "late.csv: row 4 (image 'gone.png')", "no such file")


def test_unknown_body_is_refused(sim_pass, tmp_path, capsys):
    table = write_table(sim_pass, sim_pass.folder / "geometry.csv")
    _assert_refused(["ingest", "table", str(table), "--body", "Vulcan"], tmp_path / "o.mcap", capsys, "unknown body 'Vulcan'")


def test_ingest_fits_cli(tmp_path, capsys):
    sunpy_test = pytest.importorskip("sunpy.data.test")
    from pathlib import Path

    out = tmp_path / "sun.mcap"
    code = main(["ingest", "fits", str(Path(sunpy_test.rootdir) / "resampled_hmi.fits"), "--exposure", "0.1", "-o", str(out),
                 "--no-progress"])
    assert code == 0, capsys.readouterr().err
    reader = DatasetReader(out)
    frame = next(iter(reader))
    assert reader.info.body == "Sun" and frame.exposure_s == 0.1 and frame.truth is not None
    assert truth_provenance(reader.info).source.startswith("FITS headers (SDO/HMI")


def test_ingest_fits_without_exposure_is_named(tmp_path, capsys):
    sunpy_test = pytest.importorskip("sunpy.data.test")
    from pathlib import Path

    _assert_refused(["ingest", "fits", str(Path(sunpy_test.rootdir) / "resampled_hmi.fits")], tmp_path / "o.mcap", capsys,
                    "resampled_hmi.fits: no EXPTIME in the header")
