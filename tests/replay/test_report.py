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
from replay.harness import STATUSES, FrameRow, ReplayResult, RowSpool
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
    for png in ("measurement_errors.png", "position_error.png", "consistency.png", "timing.png", "velocity_error.png",
                "horizon_position_error.png", "innovation.png"):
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


def _random_rows(n: int, seed: int) -> tuple[FrameRow, ...]:
    """Rows with every field filled (seeded), NaN where a status has no such quantity, varied timings."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        status = str(rng.choice(["measured", "measured", "measured", "gated", "no_measurement", "unreadable"]))
        v = lambda k, scale=1.0: rng.normal(scale=scale, size=k)  # noqa: E731
        has_meas = status in ("measured", "gated")
        has_state = status != "unreadable" and i > 2
        nan = lambda k: np.full(k, np.nan)  # noqa: E731
        center = 500.0 + v(2, 30.0) if has_meas else nan(2)
        true = 500.0 + v(2, 30.0)
        timings = {} if status == "unreadable" else {"decode": rng.exponential(2.0), "extraction": rng.exponential(30.0),
                                                       "extraction.edges": rng.exponential(5.0), "filter": rng.exponential(1.0)}
        if status != "unreadable" and i % 3:
            timings["logging"] = rng.exponential(4.0)
        rows.append(FrameRow(
            i, 10**9 * i + int(rng.integers(1000)), status, f"reason, {i} | x" if status != "measured" else "",
            center, true, center - true, np.abs(v(2, 0.2)) if has_meas else nan(2),
            float(rng.normal(scale=1e-5)) if has_meas else np.nan, float(abs(rng.normal(scale=1e-5))) if has_meas else np.nan,
            float(1e7 + rng.uniform(0, 1e6)), v(3, 1e3) if has_meas else nan(3),
            v(3, 5e2) if has_state else nan(3), np.abs(v(3, 5e2)) if has_state else nan(3),
            v(3, 5e2) if has_state else nan(3), np.abs(v(3, 5e2)) if has_state else nan(3),
            float(rng.chisquare(3)) if has_state else np.nan, float(rng.chisquare(3)) if has_meas else np.nan,
            3 if has_meas else 0, timings, float(rng.chisquare(2)) if has_meas else np.nan,
            float(rng.chisquare(3)) if has_meas else np.nan,
        ))  # fmt: skip
    return tuple(rows)


def _same_row(a: FrameRow, b: FrameRow) -> bool:
    return all(
        np.array_equal(x, y, equal_nan=True) if isinstance(x, (np.ndarray, float)) else x == y
        for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b))
    )


def test_spooled_rows_give_the_same_metrics_as_the_full_table(tmp_path):
    rows = _random_rows(400, seed=5)
    counts = {s: sum(r.status == s for r in rows) for s in STATUSES} | {"total": len(rows)}
    info = DatasetInfo("Mars", (1.0, 1.0, 1.0), 1.0)
    full = ReplayResult(info, rows, counts, (), 3.0, {"n_steps": 1})
    with RowSpool(tmp_path / "spool") as spool:
        for r in rows:
            spool.write(r)
    streamed = ReplayResult(info, (), counts, (), 3.0, {"n_steps": 1}, tmp_path / "spool")
    m_full, m_streamed = compute_metrics(full), compute_metrics(streamed)
    assert m_streamed == m_full  # exactly: the spool keeps every float's bits
    assert all(_same_row(a, b) for a, b in zip(streamed.iter_rows(), rows)) and len(streamed.rows) == len(rows)
    # and both match the definitions computed directly from the row objects
    meas = [r for r in rows if r.status in ("measured", "gated")]
    cn = np.array([np.linalg.norm(r.center_error_px) for r in meas])
    assert m_full["center_error_px"]["mean"] == pytest.approx(cn.mean(), rel=1e-12)
    assert m_full["center_error_px"]["rms"] == pytest.approx(np.sqrt(np.mean(cn**2)), rel=1e-12)
    assert m_full["center_error_px"]["max"] == cn.max()
    est = [r for r in rows if np.all(np.isfinite(r.position_error_m))]
    pn = np.array([np.linalg.norm(r.position_error_m) for r in est])
    assert m_full["position_error_m"]["rms"] == pytest.approx(np.sqrt(np.mean(pn**2)), rel=1e-12)
    assert m_full["position_error_m"]["final_index"] == est[-1].index
    used = [r.nis for r in rows if r.status == "measured"]
    assert m_full["nis"]["mean"] == pytest.approx(np.mean(used), rel=1e-12) and m_full["nis"]["n"] == len(used)
    processed = [r for r in rows if r.status != "unreadable"]
    assert m_full["timing_ms"]["logging"] == np.median([r.timings_ms["logging"] for r in processed if "logging" in r.timings_ms])
    totals = [sum(v for k, v in r.timings_ms.items() if "." not in k) for r in processed]
    assert m_full["per_frame_ms_median"] == pytest.approx(np.median(totals), rel=1e-12)
    assert m_full["throughput_fps"] == len(processed) / 3.0


def test_every_band_carries_a_verdict():
    """Every object of metrics.json with lower95/upper95 also says whether its value is inside (issue 13)."""
    from replay.report import add_verdicts, verdict

    metrics = {"nees": {"mean": 3.0, "lower95": 2.4, "upper95": 3.6},
               "deep": [{"final": 5.0, "lower95": 2.0, "upper95": 4.0}],
               "measurement_consistency": {"center_nees": {"mean": None, "lower95": None, "upper95": None}},
               "other": {"mean": 1.0}}
    add_verdicts(metrics)
    assert metrics["nees"]["inside_band"] is True and verdict(metrics["nees"]) == "inside"
    assert metrics["deep"][0]["inside_band"] is False and verdict(metrics["deep"][0]) == "OUTSIDE"
    assert metrics["measurement_consistency"]["center_nees"]["inside_band"] is None
    assert "inside_band" not in metrics["other"]


def test_a_replay_report_states_its_verdicts(replayed):
    """In a real replay's metrics.json every band has its verdict, and report.md says inside/OUTSIDE."""
    *_, tmp = replayed
    rep = tmp / "report"
    metrics = json.loads((rep / "metrics.json").read_text())

    def bands(o):
        if isinstance(o, dict):
            if "lower95" in o:
                yield o
            for v in o.values():
                yield from bands(v)

    found = list(bands(metrics))
    assert found and all("inside_band" in b for b in found)
    text = (rep / "report.md").read_text()
    assert ("inside" in text) or ("OUTSIDE" in text)


def test_per_step_chi2_band_is_the_single_value_interval_of_each_dof():
    from replay.report import _per_step_band

    lo, hi = _per_step_band(np.array([3, 0, 2, 3]))
    np.testing.assert_allclose(lo[[0, 2, 3]], chi2.ppf(0.025, [3, 2, 3]), rtol=1e-12)
    np.testing.assert_allclose(hi[[0, 2, 3]], chi2.ppf(0.975, [3, 2, 3]), rtol=1e-12)
    assert np.isnan(lo[1]) and np.isnan(hi[1])


def test_metrics_label_the_state_and_report_the_tuning(replayed):
    _, frames, _, tmp = replayed
    metrics = json.loads((tmp / "report" / "metrics.json").read_text())
    f = metrics["filter"]
    assert len(f["state_labels"]) == len(f["final_x"]) == len(f["final_sigma"]) == 9
    assert f["state_labels"][:6] == ["r_x (m)", "r_y (m)", "r_z (m)", "v_x (m/s)", "v_y (m/s)", "v_z (m/s)"]
    # the final velocity is the filter's estimate of the truth's (a 1σ-scale error, not a 9-vector of unknowns)
    last = next(fr for fr in frames if fr.t_ns == f["final_t_ns"])
    v_err = np.asarray(f["final_x"][3:6]) - last.truth.velocity_mps
    assert np.all(np.abs(v_err) < 10 * np.asarray(f["final_sigma"][3:6]))
    t = f["tuning"]
    assert t["Q"]["accel_psd_m2_s3"] > 0 and t["gating"]["probability"] == 0.9973
    assert t["gating"]["nis_threshold"] == pytest.approx(chi2.ppf(0.9973, 3), rel=1e-12)
    assert len(t["P0_sigma"]) == 9 and all(v > 0 for v in t["P0_sigma"])
    assert t["P0_sigma"][0] > f["final_sigma"][0]  # the filter learnt the position over the pass
    md = (tmp / "report" / "report.md").read_text()
    assert "## Filter tuning" in md and "| v_x (m/s) |" in md and "cross-range 1: ⊥ range and inertial +z" in md
    assert "start=None" not in md and "end=None" not in md


def test_the_mean_nees_gets_its_one_run_band_of_correlated_errors(replayed):
    """Beside the χ² band of independent steps, the report gives the band of one run's mean NEES from the filter's own
    error model (``filter.nees_band``, eq. B1), recorded step by step while the replay keeps no history: wider than the
    χ² band (the bias states keep the errors correlated), with fewer independent errors than steps, and judged."""
    _, _, _, tmp = replayed
    metrics = json.loads((tmp / "report" / "metrics.json").read_text())
    nees, one = metrics["nees"], metrics["nees"]["one_run"]
    assert one["mean"] == nees["mean"] and one["lower95"] < one["median"] < one["upper95"]
    assert one["upper95"] - one["lower95"] > nees["upper95"] - nees["lower95"]
    assert 1.0 <= one["effective_steps"] < one["n_steps"] == metrics["filter"]["n_steps"] - metrics["filter"]["counts"].get("waiting", 0)
    assert one["inside_band"] is (one["lower95"] <= one["mean"] <= one["upper95"])
    assert "one run's 95% band of correlated errors (eq. B1)" in (tmp / "report" / "report.md").read_text()
