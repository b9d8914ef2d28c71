"""Report numbers against an independent computation from the truth channel, and the metric definitions."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
from replay_fixtures import make_dataset, rrd_column
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from opnav.frame import DatasetInfo
from opnav.geometry import limb_truth
from opnav.mcap_format import DatasetReader
from replay.harness import FrameRow, ReplayResult
from replay.replay_cmd import ReplayOptions, replay_dataset
from replay.report import compute_metrics
from replay.stages import dataset_body

N = 5


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    dataset = make_dataset(tmp / "small.mcap", N)
    out = replay_dataset(dataset, ReplayOptions(), rrd=tmp / "r.rrd", report_dir=tmp / "report", progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(dataset)
        frames = list(reader)
    return out, frames, reader.info, tmp


def test_centre_errors_agree_with_truth_recomputed_from_the_pose(replayed):
    out, frames, info, tmp = replayed
    metrics = json.loads((tmp / "report" / "metrics.json").read_text())
    body = dataset_body(info)
    measured = rrd_column(tmp / "r.rrd", "/world/camera/image/center/measured", "Points2D:positions")
    assert len(measured) == metrics["center_error_px"]["n"] >= N - 1
    errors = []
    for f in frames:
        if f.index not in measured:
            continue
        # truth from the true pose alone: body centre in the true camera frame and the exact limb geometry
        R_true_cam_from_inertial = Rotation.from_quat(f.truth.q_inertial_from_cam).inv()
        R_cam_from_body = (R_true_cam_from_inertial * Rotation.from_quat(f.q_inertial_from_body)).as_matrix()
        r_cam = R_true_cam_from_inertial.apply(-np.asarray(f.truth.position_m))
        truth = limb_truth(f.camera, body.radii_m, R_cam_from_body, r_cam)
        uv = np.asarray(measured[f.index].values.to_pylist()[0], dtype=np.float64)  # float32 in the recording
        errors.append(np.linalg.norm(uv - truth.center_px))
    errors = np.array(errors)
    c = metrics["center_error_px"]
    assert c["mean"] == pytest.approx(errors.mean(), abs=2e-3)
    assert c["rms"] == pytest.approx(np.sqrt(np.mean(errors**2)), abs=2e-3)
    assert c["max"] == pytest.approx(errors.max(), abs=2e-3)


def test_final_position_error_agrees_with_the_filter_state_and_truth(replayed):
    out, frames, _, tmp = replayed
    metrics = json.loads((tmp / "report" / "metrics.json").read_text())
    final_t = metrics["filter"]["final_t_ns"]
    (last,) = [f for f in frames if f.t_ns == final_t]
    err = np.asarray(metrics["filter"]["final_x"][:3]) - last.truth.position_m
    assert metrics["position_error_m"]["final"] == pytest.approx(np.linalg.norm(err), rel=1e-9)
    assert metrics["position_error_frac_range"]["final"] == pytest.approx(
        np.linalg.norm(err) / np.linalg.norm(last.truth.position_m), rel=1e-9
    )


def test_report_files_and_accounting(replayed):
    out, _, _, tmp = replayed
    rep = tmp / "report"
    metrics = json.loads((rep / "metrics.json").read_text())
    for key in ("frames", "center_error_px", "position_error_m", "position_error_frac_range", "nees", "timing_ms"):
        assert key in metrics
    assert set(metrics["frames"]) >= {"total", "measured", "no_measurement", "gated", "unreadable"}
    assert set(metrics["center_error_px"]) >= {"mean", "rms", "max"}
    assert set(metrics["position_error_m"]) >= {"final", "rms"}
    assert set(metrics["nees"]) >= {"mean", "lower95", "upper95"}
    fr = metrics["frames"]
    assert fr["total"] == N == fr["measured"] + fr["no_measurement"] + fr["gated"] + fr["unreadable"]
    lines = (rep / "frames.csv").read_text().splitlines()
    assert len(lines) == N + 1
    md = (rep / "report.md").read_text()
    assert f"| {N} | {fr['measured']} | {fr['no_measurement']} | {fr['gated']} | {fr['unreadable']} |" in md
    for png in ("measurement_errors.png", "position_error.png", "consistency.png", "timing.png"):
        data = (rep / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"]({png})" in md


def _row(index: int, status: str, err_uv, pos_err, sigma, nees: float, nis: float, dof: int) -> FrameRow:
    nan2, nan3 = np.full(2, np.nan), np.full(3, np.nan)
    return FrameRow(
        index=index, t_ns=index * 10**9, status=status, reason="", center_px=np.asarray(err_uv, float) + 100.0,
        center_true_px=np.full(2, 100.0), center_error_px=np.asarray(err_uv, float), center_sigma_px=np.array([0.1, 0.1]),
        radius_error_rad=np.nan, los_error_rad=np.nan, range_true_m=1.0e6, meas_position_error_m=nan3,
        position_error_m=np.asarray(pos_err, float), position_sigma_m=np.asarray(sigma, float),
        position_error_rtn_m=np.asarray(pos_err, float), position_sigma_rtn_m=np.asarray(sigma, float),
        nees=nees, nis=nis, nis_dof=dof, timings_ms={"extraction": 2.0 * index, "filter": 1.0},
    ) if status != "unreadable" else FrameRow(index, index * 10**9, status, "bad", nan2, nan2, nan2, nan2, np.nan, np.nan,
                                              np.nan, nan3, nan3, nan3, nan3, nan3, np.nan, np.nan, 0, {})  # fmt: skip


def test_metric_definitions_on_hand_made_rows():
    rows = (
        _row(0, "measured", [3.0, 4.0], [1.0, 2.0, 2.0], [1.0, 1.0, 1.0], 9.0, 2.0, 3),  # |Δc| = 5, |Δr| = 3
        _row(1, "gated", [0.0, 1.0], [0.0, 0.0, 4.0], [2.0, 2.0, 2.0], 4.0, 50.0, 3),  # |Δc| = 1, |Δr| = 4
        _row(2, "unreadable", None, None, None, np.nan, np.nan, 0),
        _row(3, "measured", [0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], 0.0, 4.0, 3),  # |Δc| = 0, |Δr| = 0
    )
    rows = tuple(dataclasses.replace(r, center_nees=v, meas_position_nees=2 * v) for r, v in zip(rows, (1.0, 3.0, np.nan, 8.0)))
    counts = {"measured": 2, "no_measurement": 0, "gated": 1, "unreadable": 1, "total": 4}
    result = ReplayResult(DatasetInfo("Mars", (1.0, 1.0, 1.0), 1.0), rows, counts, (), 2.0, {})
    m = compute_metrics(result)
    assert m["frames"] == counts
    assert m["center_error_px"]["mean"] == pytest.approx(2.0)  # (5 + 1 + 0) / 3, gated frames were measured too
    assert m["center_error_px"]["rms"] == pytest.approx(np.sqrt(26.0 / 3.0))
    assert m["center_error_px"]["max"] == pytest.approx(5.0)
    assert m["position_error_m"]["final"] == pytest.approx(0.0)
    assert m["position_error_m"]["rms"] == pytest.approx(np.sqrt(25.0 / 3.0))
    assert m["position_error_m"]["max"] == pytest.approx(4.0)
    assert m["position_error_frac_range"]["final"] == pytest.approx(0.0)
    assert m["position_sigma_frac_range"]["final"] == pytest.approx(np.sqrt(3.0) / 1.0e6)
    assert m["nees"]["mean"] == pytest.approx(13.0 / 3.0)
    assert m["nees"]["lower95"] == pytest.approx(chi2.ppf(0.025, 9) / 3)
    assert m["nees"]["upper95"] == pytest.approx(chi2.ppf(0.975, 9) / 3)
    assert m["nis"]["mean"] == pytest.approx(3.0)  # the gated frame's NIS 50 is not a consistency sample
    assert m["timing_ms"]["extraction"] == pytest.approx(2.0)  # median of 0, 2, 6
    assert m["measurement_consistency"]["center_nees"]["mean"] == pytest.approx(4.0)  # measured and gated frames
    assert m["measurement_consistency"]["center_nees"]["upper95"] == pytest.approx(chi2.ppf(0.975, 6) / 3)
    assert m["measurement_consistency"]["position_nees"]["mean"] == pytest.approx(8.0)
    assert m["throughput_fps"] == pytest.approx(1.5)  # 3 processed frames in 2 s
