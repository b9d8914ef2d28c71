"""Replay harness: frame loop, selection, frame accounting on damaged files, CLI exit codes and messages."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import chunks_of_frame, corrupt_chunk, make_dataset

from opnav.mcap_format import DatasetReader
from replay.cli import main
from replay.harness import STATUSES, Selection, range_frame
from replay.replay_cmd import ReplayOptions, replay_dataset

N = 6


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("replay") / "small.mcap", N, chunk_size=16384)  # one chunk per frame


def _truth_frames(path: Path) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return list(DatasetReader(path))


def _check_accounting(metrics: dict, result) -> None:
    fr = metrics["frames"]
    assert fr["total"] == sum(fr[s] for s in STATUSES) == len(result.rows)
    for s in STATUSES:
        assert fr[s] == sum(r.status == s for r in result.rows)


def test_replay_runs_every_stage_and_accounts_for_every_frame(dataset, tmp_path):
    out = replay_dataset(dataset, ReplayOptions(), rrd=tmp_path / "r.rrd", report_dir=tmp_path / "rep", progress=False, plots=False)
    assert out.error == "" and out.result.usable
    assert out.result.kept_rows == () and out.result.spool == tmp_path / "rep"  # rows streamed to the report, not kept
    assert [r.index for r in out.result.iter_rows()] == list(range(N))
    assert out.metrics["filter"]["n_steps"] == N
    _check_accounting(out.metrics, out.result)
    assert out.metrics["frames"]["total"] == N and out.metrics["frames"]["unreadable"] == 0
    assert [r.index for r in out.result.rows] == list(range(N))
    # every frame has a measurement here (full lit limb at ~40 px radius), so centre errors exist for all
    assert out.metrics["center_error_px"]["n"] == N
    assert out.metrics["center_error_px"]["max"] < 3.0
    # the filter initialises from the first two fixes and then carries a state on every frame
    assert np.all(np.isfinite([r.position_error_m for r in out.result.rows[1:]]))
    for stage in ("decode", "extraction", "measurement", "filter", "logging"):
        assert out.metrics["timing_ms"][stage] > 0
    assert (tmp_path / "r.rrd").stat().st_size > 0


def test_selection_frames_every_and_time_window(dataset, tmp_path):
    opts = ReplayOptions(selection=Selection(frame_start=1, frame_end=5, every=2))
    out = replay_dataset(dataset, opts, rrd=tmp_path / "a.rrd", report_dir=tmp_path / "a", progress=False, plots=False)
    assert [r.index for r in out.result.rows] == [1, 3]
    frames = _truth_frames(dataset)
    dt_s = (frames[1].t_ns - frames[0].t_ns) * 1e-9
    # seconds from the first frame: frames 2 and 3 only
    opts = ReplayOptions(start=f"{1.5 * dt_s}", end=f"{3.2 * dt_s}")
    out = replay_dataset(dataset, opts, rrd=tmp_path / "b.rrd", report_dir=tmp_path / "b", progress=False, plots=False)
    assert [r.index for r in out.result.rows] == [2, 3]
    iso = str(np.datetime64(frames[4].t_ns, "ns"))
    out = replay_dataset(dataset, ReplayOptions(start=iso), rrd=tmp_path / "c.rrd", report_dir=tmp_path / "c", progress=False, plots=False)
    assert [r.index for r in out.result.rows] == [4, 5]


def test_selection_rejects_bad_ranges():
    with pytest.raises(ValueError, match="--every"):
        Selection(every=0)
    with pytest.raises(ValueError, match="--frames"):
        Selection(frame_start=5, frame_end=2)


def test_range_frame_is_orthonormal_with_along_range_first():
    r = np.array([3.0e7, -4.0e7, 1.2e7])
    T = range_frame(r)
    np.testing.assert_allclose(T @ T.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[0], r / np.linalg.norm(r), atol=1e-15)
    assert np.linalg.det(T) == pytest.approx(1.0)


def test_corrupted_frames_and_truncated_tail_are_each_counted_once(dataset, tmp_path):
    frames = _truth_frames(dataset)
    data = bytearray(dataset.read_bytes())
    for k in (2,):
        (chunk,) = chunks_of_frame(dataset, frames[k].t_ns)
        corrupt_chunk(data, chunk)
    (last,) = chunks_of_frame(dataset, frames[N - 1].t_ns)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data[: last.chunk_start_offset + last.chunk_length // 2]))  # tail cut inside frame 5
    report = tmp_path / "report"
    rc = main(["replay", str(damaged), "--rrd", str(tmp_path / "d.rrd"), "--report", str(report), "--no-progress"])
    assert rc == 0  # intact frames were read
    metrics = json.loads((report / "metrics.json").read_text())
    fr = metrics["frames"]
    # frame 2 (damaged chunk, by its time) and frame 5 (cut with the tail, named by its index against the
    # card's n_frames = 6): every exposure of the file counted once
    assert fr["unreadable"] == 2
    assert fr["total"] == fr["measured"] + fr["no_measurement"] + fr["gated"] + fr["unreadable"] == N
    assert any("truncated" in d or "lost" in d for d in metrics["damage"])  # the cut tail, noted as damage too
    rows = (report / "frames.csv").read_text().splitlines()[1:]
    indices = [int(line.split(",")[0]) for line in rows]
    statuses = [line.split(",")[2] for line in rows]
    assert sorted(i for i in indices if i >= 0) == [0, 1, 3, 4, 5] and statuses.count("unreadable") == 2
    md = (report / "report.md").read_text()
    assert "File damage" in md and "unreadable" in md and str(damaged) in md


@pytest.mark.parametrize("content", [b"", b"not an mcap file\n" * 20])
def test_unreadable_file_gives_clear_error_report_and_exit_1(tmp_path, capsys, content):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    report = tmp_path / "rep"
    rc = main(["replay", str(bad), "--rrd", str(tmp_path / "x.rrd"), "--report", str(report), "--no-progress"])
    assert rc == 1
    err = capsys.readouterr().err
    assert str(bad) in err and "not an MCAP file" in err
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["frames"]["total"] == 0 and "not an MCAP file" in metrics["error"]


def test_missing_file_and_bad_flags(tmp_path, capsys, dataset):
    assert main(["replay", str(tmp_path / "none.mcap"), "--report", str(tmp_path / "r"), "--no-progress"]) == 1
    assert "no such file" in capsys.readouterr().err
    assert main(["replay", str(dataset), "--method", "nope", "--report", str(tmp_path / "r2"), "--no-progress"]) == 2
    assert "--method 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["replay", str(dataset), "--frames", "3"])
    assert "--frames expects A:B" in capsys.readouterr().err
    assert main(["replay", str(dataset), "--every", "0", "--no-progress"]) == 2
    assert "--every" in capsys.readouterr().err


def test_bias_model_flags_reach_the_filter_and_bad_values_are_refused(dataset, tmp_path, capsys):
    """``--bias-tau`` and ``--bias-constant-fraction`` set the filter's bias states (a 12-state filter with a constant
    part; the report's tuning names both); out-of-range values exit 2 naming the flag, and write no report."""
    report = tmp_path / "bias"
    rc = main(["replay", str(dataset), "--rrd", str(tmp_path / "b.rrd"), "--report", str(report), "--frames", "0:4",
               "--bias-tau", "3000", "--bias-constant-fraction", "0.4", "--no-progress", "--no-plots"])
    assert rc == 0
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["filter"]["tuning"]["limb_bias_states"] == {"enabled": True, "tau_s": 3000.0, "constant_fraction": 0.4}
    assert len(metrics["filter"]["state_labels"]) == 12
    assert "τ = 3000 s, constant fraction 0.4" in (report / "report.md").read_text()
    for flag, value in (("--bias-tau", "0"), ("--bias-constant-fraction", "1")):
        assert main(["replay", str(dataset), "--report", str(tmp_path / "r3"), flag, value, "--no-progress"]) == 2
        assert flag in capsys.readouterr().err and not (tmp_path / "r3").exists()


def test_cli_prints_summary_and_how_to_open(dataset, tmp_path, capsys):
    rrd = tmp_path / "cli.rrd"
    rc = main(["replay", str(dataset), "--rrd", str(rrd), "--report", str(tmp_path / "rep"), "--frames", "0:3", "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "| frames (total / measured / no meas. / gated / unreadable) | 3 /" in out
    assert f"recording: {rrd}" in out


def _rewrite(dataset: Path, path: Path, mutate) -> Path:
    from mcap_synth import frame_items, write_raw

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(dataset)
        frames = list(reader)
    write_raw(path, reader.info, frame_items(frames, mutate))
    return path


def test_bad_messages_become_unreadable_frames_named_in_the_report(dataset, tmp_path, capsys):
    from opnav.mcap_format import schemas as s

    def mutate(frame, topic, msg):
        if frame.index == 1 and topic == s.IMAGE.name:
            return None  # missing channel
        if frame.index == 3 and topic == s.ATTITUDE.name:
            msg.rotation.x = float("nan")  # NaN quaternion
        if frame.index == 4 and topic == s.CALIBRATION.name:
            return b"\xff\xfe not protobuf"  # undecodable message
        return msg

    bad = _rewrite(dataset, tmp_path / "bad_messages.mcap", mutate)
    report = tmp_path / "rep"
    assert main(["replay", str(bad), "--rrd", str(tmp_path / "b.rrd"), "--report", str(report), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert err.count("unreadable frame") == 3 and str(bad) in err and s.ATTITUDE.name in err
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["frames"]["total"] == N and metrics["frames"]["unreadable"] == 3
    assert metrics["frames"]["measured"] + metrics["frames"]["gated"] + metrics["frames"]["no_measurement"] == N - 3
    md = (report / "report.md").read_text()
    for topic in (s.IMAGE.name, s.ATTITUDE.name, s.CALIBRATION.name):
        assert topic in md


def test_nothing_usable_exits_1_with_a_full_report(dataset, tmp_path, capsys):
    from opnav.mcap_format import schemas as s

    bad = _rewrite(dataset, tmp_path / "no_images.mcap", lambda f, topic, m: None if topic == s.IMAGE.name else m)
    report = tmp_path / "rep"
    assert main(["replay", str(bad), "--rrd", str(tmp_path / "n.rrd"), "--report", str(report), "--no-progress"]) == 1
    assert "no usable frame" in capsys.readouterr().err
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["frames"]["total"] == metrics["frames"]["unreadable"] == N


def test_sensor_model_from_dataset_metadata():
    from opnav.frame import DatasetInfo
    from replay.stages import sensor_model

    base = dict(body="Mars", radii_m=(1.0, 1.0, 1.0), gm=1.0)
    assert sensor_model(DatasetInfo(**base, extra={"gain_e_per_dn": "2.5", "bias_dn": "90"})) == (2.5, 90.0)
    toml = "[camera]\nwidth = 8\n[sensor]\ngain_e_per_dn = 6.0\nbias_dn = 100.0\n"
    assert sensor_model(DatasetInfo(**base, extra={"scenario_toml": toml})) == (6.0, 100.0)
    assert sensor_model(DatasetInfo(**base)) == (None, 0.0)


def test_attitude_sigma_from_dataset_metadata():
    from opnav.frame import DatasetInfo
    from replay.stages import attitude_sigma

    base = dict(body="Mars", radii_m=(1.0, 1.0, 1.0), gm=1.0)
    assert attitude_sigma(DatasetInfo(**base, extra={"attitude_sigma_rad": "1e-5"})) == (1e-5, 1e-5, 1e-5)
    assert attitude_sigma(DatasetInfo(**base, extra={"attitude_sigma_rad": "1e-5,2e-5,3e-5"})) == (1e-5, 2e-5, 3e-5)
    toml = "[attitude]\nerror_sigma_rad = [3.0e-5, 3.0e-5, 1.0e-4]\n"
    assert attitude_sigma(DatasetInfo(**base, extra={"scenario_toml": toml})) == (3e-5, 3e-5, 1e-4)
    assert attitude_sigma(DatasetInfo(**base, extra={"scenario_toml": "[attitude]\nerror_sigma_rad = 2.0e-5\n"})) == (2e-5,) * 3
    assert attitude_sigma(DatasetInfo(**base)) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="one number or three"):
        attitude_sigma(DatasetInfo(**base, extra={"attitude_sigma_rad": "1e-5,2e-5"}))


def test_a_stage_raising_on_one_frame_is_counted_and_named(dataset, tmp_path):
    import dataclasses

    from replay import harness
    from replay.stages import build_pipeline

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(dataset)
        real, _ = build_pipeline(reader.info, ReplayOptions())

        def extract(frame):
            if frame.index == 2:
                raise RuntimeError("boom on frame 2")
            return real.extract(frame)

        result = harness.run_replay(reader.info, reader, dataclasses.replace(real, extract=extract), skipped=lambda: reader.skipped)
    row = result.rows[2]
    assert row.status == "no_measurement" and row.reason == "extraction raised RuntimeError: boom on frame 2"
    assert result.counts["total"] == N and sum(result.counts[s] for s in STATUSES) == N
    assert np.all(np.isfinite(row.position_error_m))  # the filter predicted through the failed frame


def test_a_star_solve_fallback_is_the_rows_reason_and_counted_in_the_report(dataset, tmp_path):
    """Frame 3's stored attitude is moved 1 mrad (its σ is 2e-5 rad): no star is identified, the frame
    uses the stored attitude, and says so in frames.csv; report.md shows the attitude counts."""
    import dataclasses

    from scipy.spatial.transform import Rotation

    from replay import harness
    from replay.report import write_report
    from replay.stages import build_pipeline

    off = Rotation.from_rotvec([1e-3, 0.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(dataset)
        pipeline, _ = build_pipeline(reader.info, ReplayOptions(attitude="stars"))
        frames = (
            dataclasses.replace(f, q_inertial_from_cam=(Rotation.from_quat(f.q_inertial_from_cam) * off).as_quat()) if f.index == 3 else f
            for f in reader
        )  # fmt: skip
        result = harness.run_replay(reader.info, frames, pipeline, spool=harness.RowSpool(tmp_path / "rep"))
    metrics = write_report(result, tmp_path / "rep", title="fallback", options={}, plots=False)
    att = metrics["filter"]["attitude"]
    assert att["frames_with_measurement"] == {"stars": N - 1, "stored": 1} and att["stored_fallback_reasons"] == {"too_few_matches": 1}
    rows = list(harness.read_frame_values(tmp_path / "rep" / "frames.csv"))
    reasons = {v[0]: v[harness.FRAME_COLUMNS.index("reason")] for v in rows}
    assert "stored attitude used — too_few_matches: 0 of" in reasons[3], reasons[3]
    assert all("stored attitude" not in r for i, r in reasons.items() if i != 3), reasons
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "| star solve | 5 |" in md and "| stored (the solve failed) | 1 |" in md and "| too_few_matches | 1 |" in md


def test_each_method_measures_with_its_own_noise_model(dataset, monkeypatch):
    """Raw limb (--no-photometric): mortari and zhang their own window and κ with the wide-field scene terms,
    the rest the du wide model; corrected limb: the method's own operator terms and the frame's offset σs (with the
    albedo contrast's share, ``opnav.measure.pipeline.albedo_offset_sigma``)."""
    from opnav.measure.limb_noise import DU_ZERNIKE5_CORRECTED, DU_ZERNIKE5_WIDE
    from opnav.measure.noise_models import MORTARI_NOISE
    from opnav.measure.noise_models import ZHANG_NOISE
    from replay import stages

    scene = lambda m: (m.min_sigma_px, m.bias_sigma_px, m.harmonic_sigma_px)  # noqa: E731
    for method, own in (("mortari", MORTARI_NOISE), ("zhang", ZHANG_NOISE)):
        model = stages.noise_model(method)
        assert (model.window_px, model.efficiency) == (own.window_px, own.efficiency)
        assert scene(model) == scene(DU_ZERNIKE5_WIDE) == (0.134, 0.361, 0.361)
    assert stages.noise_model("zhang") != stages.noise_model("mortari") != DU_ZERNIKE5_WIDE
    for method in ("du", "du-poly", "du-gauss", "canny"):
        assert stages.noise_model(method) == DU_ZERNIKE5_WIDE
    used = []
    real = stages.measure_extraction
    monkeypatch.setattr(stages, "measure_extraction", lambda *a, **k: (used.append(k["noise_model"]), real(*a, **k))[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(dataset)
        frame = next(iter(reader))
        for method, own in (("mortari", MORTARI_NOISE), ("zhang", ZHANG_NOISE), ("du", DU_ZERNIKE5_WIDE)):
            pipeline, _ = stages.build_pipeline(reader.info, ReplayOptions(method=method, photometric=False))
            assert pipeline.measure(frame, pipeline.extract(frame), None), method
            assert used[-1].efficiency == own.efficiency and used[-1].window_px == own.window_px, method
            assert scene(used[-1]) == scene(DU_ZERNIKE5_WIDE), method
        # with the correction (the default): the method's own operator terms, this frame's offset σs
        for method, own in (("mortari", MORTARI_NOISE), ("zhang", ZHANG_NOISE), ("du", DU_ZERNIKE5_CORRECTED)):
            pipeline, _ = stages.build_pipeline(reader.info, ReplayOptions(method=method))
            extraction = pipeline.extract(frame)
            assert extraction.limb_offsets is not None and pipeline.measure(frame, extraction, None), method
            assert used[-1].efficiency == own.efficiency and used[-1].window_px == own.window_px, method
            s0, s1 = extraction.limb_offsets.sigma_px  # the offset model's own, then the albedo contrast's share on top
            assert used[-1] == stages.corrected_noise_model(extraction), method
            assert used[-1].bias_sigma_px >= s0 and used[-1].harmonic_sigma_px >= s1, method


@pytest.mark.parametrize("method, case", [("du", "simulated"), ("canny", "simulated"), ("du", "sky above bias"), ("du", "no gain stated")])
def test_replay_measures_a_frame_as_opnav_measure_does_with_the_same_inputs(dataset, method, case):
    """Replay's extraction and measurement stages and ``measure_image`` (the function ``opnav measure`` calls),
    given the same inputs — body radii and orientation, the image, the dataset's gain, bias and stated
    reflectance law, the Sun direction — give the same corrected limb and the same Measurement, bit for bit.

    canny has no offset model (raw limb, replay's noise model, no segmentation: no sky term) and fails its
    fit-quality check on these frames (the same failure both ways); "sky above
    bias" lifts the image 40 DN (a sky glow: shot noise of the sky); "no gain stated" leaves the gain to
    the photon-transfer estimate."""
    import dataclasses

    from opnav.limb import ExtractionConfig
    from opnav.mcap_format.reader import saturation_dn
    from opnav.measure.pipeline import measure_image
    from replay import stages

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        info = DatasetReader(dataset).info
        frame = _truth_frames(dataset)[2]
        if case == "sky above bias":
            frame = dataclasses.replace(frame, image=frame.image + np.uint16(40))
        if case == "no gain stated":
            info = dataclasses.replace(info, extra={k: v for k, v in info.extra.items() if k not in ("scenario_toml", "gain_e_per_dn", "bias_dn")})
        options = ReplayOptions(method=method)
        pipeline, body = stages.build_pipeline(info, options)
        extraction = pipeline.extract(frame)
        gain, bias = stages.sensor_model(info)
        replayed = pipeline.measure(frame, extraction, None)
        raw_kw = {} if method != "canny" else {"noise_model": stages.noise_model(method)}
        config = ExtractionConfig(method=method, saturation_dn=saturation_dn(info))  # the dataset's saturation level, as replay
        fm = measure_image(frame.t_ns, frame.image, frame.camera, config, body=body,
                           R_cam_from_body=frame.R_cam_from_body, sun_dir_cam=frame.sun_dir_cam,
                           photometry=stages.replay_photometry(info, options), gain_e_per_dn=gain, bias_dn=bias, **raw_kw)
        measured = fm.measurement
    if method == "canny":  # its one fitEllipse takes in the frame's stars too (RMS ~5 px, centre ~6 px off): refused
        assert replayed.status == "inconsistent" and "RMS" in replayed.reason, replayed.reason
    else:
        assert replayed, replayed.reason
    assert (gain, bias) == ((None, 0.0) if case == "no gain stated" else (8.0, 100.0))
    assert (extraction.segmentation is None) == (method == "canny")
    assert (extraction.limb_offsets is None) == (method == "canny")
    assert np.array_equal(extraction.limb_points.uv_px, fm.extraction.limb_points.uv_px)
    for f in dataclasses.fields(replayed):
        a, b = getattr(replayed, f.name), getattr(measured, f.name)
        assert np.array_equal(a, b, equal_nan=np.asarray(a).dtype.kind == "f"), f.name


@pytest.mark.parametrize("extra, message", [
    ({"gain_e_per_dn": "0"}, "opnav.extra gain_e_per_dn = '0' must be a finite positive number"),
    ({"gain_e_per_dn": "nan"}, "must be a finite positive number"),
    ({"gain_e_per_dn": "x"}, "is not a number"),
    ({"scenario_toml": "[sensor]\ngain_e_per_dn = -2.0\n"}, "scenario TOML sensor.gain_e_per_dn = -2.0 must be"),
    ({"scenario_toml": "sensor = 5\n"}, "[sensor] of the embedded scenario TOML must be a table"),
])
def test_bad_sensor_metadata_is_refused_naming_the_key(extra, message):
    """issue 16: a dataset with gain ≤ 0 or NaN replayed with exit 0 and 0 of 12 frames measured."""
    from opnav.frame import DatasetInfo
    from replay.stages import sensor_model

    info = DatasetInfo(body="Moon", radii_m=(1.0, 1.0, 1.0), gm=1.0, scenario="x", seed=0, generator="test",
                       epoch_utc="2026-01-01T00:00:00Z", extra=extra)
    with pytest.raises(ValueError, match=re.escape(message)):
        sensor_model(info)


@pytest.mark.parametrize("flags", [["--start", "1e6"], ["--frames", "50:60"], ["--end", "2000-01-01T00:00:00"]])
def test_a_selection_past_the_data_leaves_no_output_and_says_why(dataset, tmp_path, capsys, flags):
    rrd, rep = tmp_path / "out" / "x.rrd", tmp_path / "out" / "rep"
    rc = main(["replay", str(dataset), *flags, "--rrd", str(rrd), "--report", str(rep), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "the selection (" in err and flags[0] in err and "holds none of its" in err and "nothing was written" in err
    assert not rrd.exists() and not rep.exists()


def test_a_frame_the_filter_cannot_process_is_flagged_not_fatal(dataset):
    """The filter raising on one frame (e.g. a time it cannot propagate to) costs that frame's step only."""
    import dataclasses

    from replay import harness
    from replay.stages import build_pipeline

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(dataset)
        real, _ = build_pipeline(reader.info, ReplayOptions())

        def step(frame, measurement, attitude=None):
            if frame.index == 3:
                raise ValueError("NavFilter.process: time went backwards")
            return real.step(frame, measurement, attitude)

        result = harness.run_replay(reader.info, reader, dataclasses.replace(real, step=step), skipped=lambda: reader.skipped)
    row = result.rows[3]
    assert row.status == "no_measurement" and "not propagated (ValueError: NavFilter.process: time went backwards)" in row.reason
    assert result.counts["total"] == N and [r.status for r in result.rows].count("measured") == N - 1
