"""A saturated dataset frame: replay's stages and ``measure_image`` give the same numbers with the dataset's saturation
level, ``opnav measure --frame`` reports that level as the dataset's and replay's own numbers, and the recording counts
the saturated limb points per frame."""

import dataclasses
import json
import re
import warnings

import numpy as np
import pytest
from replay_fixtures import make_dataset, rrd_column, small_scenario_text

from opnav.limb import ExtractionConfig
from opnav.mcap_format import DatasetReader
from opnav.mcap_format.reader import saturation_dn
from opnav.measure.pipeline import measure_image
from replay import stages
from replay.cli import main
from replay.replay_cmd import ReplayOptions, replay_dataset

LEVEL_DN = 30000.0 / 8.0 + 100.0  # datasets/default.toml's sensor: the full well clips below the 12-bit code


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """Two frames of the small scenario at 128², its brightest pixels ≈ 4× over the full well (0.6 × 6.7e-5 / 1.6e-4 × (3500 / 875)²)."""
    d = tmp_path_factory.mktemp("saturated")
    text = re.sub(r"(?m)^exposure_s = \S+", "exposure_s = 6.7e-5", small_scenario_text(2, width=128, fx=875.0))
    dataset = make_dataset(d / "ds.mcap", text=text)
    out = replay_dataset(dataset, ReplayOptions(), rrd=d / "ds.rrd", report_dir=d / "rep", progress=False, plots=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(dataset)
        return dataset, d / "ds.rrd", reader.info, list(reader), {r.index: r for r in out.result.iter_rows()}


def test_replay_and_measure_image_give_the_same_numbers_on_a_saturated_frame(replayed):
    _, _, info, frames, _ = replayed
    frame = frames[1]
    assert saturation_dn(info) == LEVEL_DN
    options = ReplayOptions()
    pipeline, body = stages.build_pipeline(info, options)
    extraction = pipeline.extract(frame)
    replayed_m = pipeline.measure(frame, extraction, None)
    gain, bias = stages.sensor_model(info)
    # the clipped limb stays raw here (no unsaturated lit disk, no PSF known): replay's raw-limb noise model, as for canny in
    # test_replay.py's agreement test; saturated_noise_model widens it the same way in both
    assert extraction.limb_offsets is None and "clipped" in pipeline_note(info, frame)
    fm = measure_image(frame.t_ns, frame.image, frame.camera, ExtractionConfig(saturation_dn=saturation_dn(info)), body=body,
                       R_cam_from_body=frame.R_cam_from_body, sun_dir_cam=frame.sun_dir_cam,
                       photometry=stages.replay_photometry(info, options), gain_e_per_dn=gain, bias_dn=bias,
                       noise_model=stages.noise_model("du"))
    sat = extraction.saturation
    assert sat.source == "given" and sat.level_dn == LEVEL_DN and sat.n_points > 0
    assert sat == fm.extraction.saturation and np.array_equal(extraction.limb_points.saturated, fm.extraction.limb_points.saturated)
    assert np.array_equal(extraction.limb_points.uv_px, fm.extraction.limb_points.uv_px)
    assert replayed_m, replayed_m.reason
    for f in dataclasses.fields(replayed_m):
        a, b = getattr(replayed_m, f.name), getattr(fm.measurement, f.name)
        assert np.array_equal(a, b, equal_nan=np.asarray(a).dtype.kind == "f"), f.name


def pipeline_note(info, frame) -> str:
    """The photometric note of replay's extraction of ``frame``."""
    from opnav.measure.pipeline import photometric_extract

    return photometric_extract(frame.image, frame.camera, ExtractionConfig(saturation_dn=saturation_dn(info)),
                               body=stages.dataset_body(info), R_cam_from_body=frame.R_cam_from_body, sun_dir_cam=frame.sun_dir_cam,
                               photometry=stages.replay_photometry(info, ReplayOptions())).photometry


def test_measure_reports_the_dataset_s_level_and_replay_s_numbers(replayed, capsys):
    dataset, _, _, _, rows = replayed
    rc = main(["measure", str(dataset), "--frame", "1", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    d = json.loads(out)
    assert d["saturation"]["source"] == "dataset metadata" and d["saturation"]["level_dn"] == LEVEL_DN
    assert d["saturation"]["n_points"] > 0.5 * d["n_edge_points"]
    assert d["horizon_center_px"] == rows[1].center_px.tolist()
    rc = main(["measure", str(dataset), "--frame", "1", "--saturation-dn", "4000"])
    assert rc == 2 and "--saturation-dn do not apply to a dataset frame" in capsys.readouterr().err


def test_the_recording_counts_the_saturated_points_of_each_frame(replayed):
    _, rrd, info, frames, _ = replayed
    counts = rrd_column(rrd, "/photometry/saturated_points", "Scalars:scalars")
    pipeline, _ = stages.build_pipeline(info, ReplayOptions())
    assert sorted(counts) == [0, 1]
    for frame in frames:
        assert counts[frame.index].as_py() == [float(pipeline.extract(frame).saturation.n_points)]


def test_star_detection_flags_saturated_stars_at_the_limb_s_level(replayed, monkeypatch):
    from opnav.stars.catalog import dataset_catalog

    _, _, info, frames, _ = replayed
    frame = frames[0]
    pipeline, _ = stages.build_pipeline(info, ReplayOptions())
    extraction = pipeline.extract(frame)
    seen = []
    real = stages.detect_stars
    monkeypatch.setattr(stages, "detect_stars", lambda *a, **k: (seen.append(k["saturation_dn"]), real(*a, **k))[1])
    used = stages.solve_attitude(frame, extraction, dataset_catalog(info), stages.stored_attitude_cov(info), gain_e_per_dn=8.0)
    assert seen == [extraction.saturation.threshold_dn] and seen[0] < LEVEL_DN
    assert used.detections is not None and len(used.detections.saturated) == len(used.detections.uv_px)


def test_measure_an_image_says_whether_the_level_was_given_or_detected(tmp_path, capsys):
    import tifffile
    from saturation_fixtures import image, saturated_scene

    sc = saturated_scene(60.0, 1.5, size=96, radius_px=24.0)
    path = tmp_path / "clipped.tif"
    tifffile.imwrite(path, image(sc))
    cam = sc.camera
    base = ["measure", str(path), "--fx", repr(cam.fx), "--fy", repr(cam.fy), "--cx", repr(cam.cx), "--cy", repr(cam.cy),
            "--body", sc.body.name, "--body-rotation", *map(repr, sc.R_cam_from_body.ravel().tolist()),
            "--sun-dir", *map(repr, sc.sun_dir_cam.tolist()), "--json"]
    sources = []
    for extra in ([], ["--saturation-dn", repr(LEVEL_DN)]):
        assert main(base + extra) == 0
        d = json.loads(capsys.readouterr().out)
        sources.append(d["saturation"]["source"])
        assert abs(d["saturation"]["level_dn"] - LEVEL_DN) <= 1.0 and d["saturation"]["n_points"] > 0
    assert sources == ["detected", "--saturation-dn"]
    assert main(base + ["--saturation-dn", "-5"]) == 2 and "--saturation-dn must be" in capsys.readouterr().err
