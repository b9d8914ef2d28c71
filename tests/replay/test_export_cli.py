"""``opnav export``: dataset frames as 16-bit images, camera JSON and geometry JSON that ``opnav measure`` reads."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from replay_fixtures import make_dataset

from opnav.camera import Camera
from opnav.mcap_format import DatasetReader
from replay.cli import main
from replay.imageio import read_image


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = make_dataset(tmp_path_factory.mktemp("export") / "ds.mcap", 4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frames = {f.index: f for f in DatasetReader(path)}
    return path, frames


@pytest.mark.parametrize("fmt, suffix", [("png", ".png"), ("tiff", ".tif")])
def test_exported_frames_are_the_datasets_bits_and_geometry(dataset, tmp_path, capsys, fmt, suffix):
    path, frames = dataset
    out = tmp_path / "out"
    assert main(["export", str(path), "-o", str(out), "--frames", "1:4", "--every", "2", "--format", fmt]) == 0
    assert "2 frames written" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"frame_{k:06d}{ext}" for k in (1, 3) for ext in (suffix, ".camera.json", ".json"))  # no temporary files left
    for k in (1, 3):
        frame = frames[k]
        image = read_image(out / f"frame_{k:06d}{suffix}")
        assert image.dtype == np.uint16 and np.array_equal(image, frame.image)
        assert Camera.from_dict(json.loads((out / f"frame_{k:06d}.camera.json").read_text())) == frame.camera
        geo = json.loads((out / f"frame_{k:06d}.json").read_text())
        assert geo["index"] == k and geo["t_ns"] == frame.t_ns
        assert geo["q_inertial_from_cam"] == frame.q_inertial_from_cam.tolist()
        assert np.array_equal(geo["R_cam_from_body"], frame.R_cam_from_body)
        assert np.array_equal(geo["sun_dir_cam"], frame.sun_dir_cam)
        assert geo["truth"]["center_px"] == frame.truth.center_px.tolist()


def test_measure_reads_an_exported_frame_with_its_measure_args(dataset, tmp_path, capsys):
    path, frames = dataset
    out = tmp_path / "out"
    assert main(["export", str(path), "-o", str(out), "--frames", "2:3"]) == 0
    capsys.readouterr()
    geo = json.loads((out / "frame_000002.json").read_text())
    args = [a if not a.endswith(".camera.json") else str(out / a) for a in geo["measure_args"]]
    assert main(["measure", str(out / geo["image"]), *args, "--gain", "8", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["status"] == "ok"
    np.testing.assert_allclose(d["horizon_center_px"], frames[2].truth.center_px, atol=0.5)
    assert d["range_m"] == pytest.approx(np.linalg.norm(frames[2].truth.position_m), rel=0.02)


def test_an_empty_selection_writes_nothing_and_a_bad_file_is_named(dataset, tmp_path, capsys):
    path, _ = dataset
    assert main(["export", str(path), "-o", str(tmp_path / "none"), "--frames", "10:20"]) == 1
    assert "no readable frame in the selection" in capsys.readouterr().err and not (tmp_path / "none").exists()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    assert main(["export", str(bad), "-o", str(tmp_path / "x")]) == 2
    assert str(bad) in capsys.readouterr().err
