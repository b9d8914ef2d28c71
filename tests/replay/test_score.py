"""``replay.harness.score_frame``: the velocity, horizon-position and innovation scores against the frame's truth."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from replay_fixtures import make_dataset
from scipy.spatial.transform import Rotation

from filter.ekf import FilterStep
from opnav.mcap_format import DatasetReader
from opnav.measure.measurement import Measurement
from replay.harness import FRAME_COLUMNS, frame_values, range_frame, row_from_values, score_frame


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    path = make_dataset(tmp_path_factory.mktemp("score") / "one.mcap", 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return next(iter(DatasetReader(path)))


def _step(frame, dx: np.ndarray, P: np.ndarray, innovation: np.ndarray, S: np.ndarray) -> FilterStep:
    x = np.concatenate([frame.truth.position_m, frame.truth.velocity_mps, np.zeros(3)]) + dx
    nan = np.full((9, 9), np.nan)
    return FilterStep(0, frame.t_ns, "updated", "", "", "position", 0.0, x, P, x, P, nan, nan, innovation, innovation,
                      innovation, S, float(innovation @ np.linalg.solve(S, innovation)), 14.2, False)  # fmt: skip


def test_velocity_error_and_sigma_on_the_range_axes(frame):
    dv = np.array([0.3, -0.2, 0.05])
    P = np.diag([1e6, 4e6, 9e6, 0.04, 0.09, 0.16, 1.0, 1.0, 1.0])
    P[3, 4] = P[4, 3] = 0.01
    step = _step(frame, np.concatenate([[100.0, 0, 0], dv, np.zeros(3)]), P, np.array([1.0, -2.0, 3.0]), np.diag([4.0, 9.0, 16.0]))
    row = score_frame(frame, None, step, status="measured", reason="", timings_ms={})
    T = range_frame(frame.truth.position_m)
    np.testing.assert_allclose(row.velocity_error_rtn_mps, T @ dv, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(row.velocity_sigma_rtn_mps, np.sqrt(np.diag(T @ P[3:6, 3:6] @ T.T)), rtol=1e-12)
    # the along-range axis is the unit vector body → spacecraft
    np.testing.assert_allclose(T[0], frame.truth.position_m / np.linalg.norm(frame.truth.position_m), rtol=1e-12)
    np.testing.assert_array_equal(row.innovation, [1.0, -2.0, 3.0])
    np.testing.assert_array_equal(row.innovation_sigma, [2.0, 3.0, 4.0])
    assert np.all(np.isnan(row.meas_position_error_rtn_m))  # no measurement


def test_a_two_component_innovation_is_padded_and_the_row_survives_frames_csv(frame):
    step = _step(frame, np.zeros(9), np.eye(9), np.array([0.5, -0.5]), np.diag([0.25, 1.0]))
    row = score_frame(frame, None, step, status="measured", reason="", timings_ms={"decode": 1.0})
    np.testing.assert_array_equal(row.innovation[:2], [0.5, -0.5])
    np.testing.assert_array_equal(row.innovation_sigma[:2], [0.5, 1.0])
    assert np.isnan(row.innovation[2]) and np.isnan(row.innovation_sigma[2])
    values = frame_values(row)
    assert len(values) == len(FRAME_COLUMNS)
    back = row_from_values(values, row.timings_ms)
    for name in ("velocity_error_rtn_mps", "velocity_sigma_rtn_mps", "innovation", "innovation_sigma", "meas_position_error_rtn_m"):
        np.testing.assert_array_equal(getattr(back, name), getattr(row, name))


def test_horizon_position_error_and_reported_sigma_on_the_range_axes(frame):
    truth = frame.truth
    delta_cam = np.array([200.0, -100.0, 5000.0])
    cov_cam = np.array([[1e4, 3e3, 0.0], [3e3, 4e4, 0.0], [0.0, 0.0, 2.5e7]])
    r_cam = np.asarray(truth.body_center_cam_m) + delta_cam
    meas = Measurement(frame.t_ns, "du", "ok", "", np.asarray(truth.center_px), np.eye(2) * 0.01, r_cam / np.linalg.norm(r_cam),
                       np.eye(3) * 1e-10, truth.apparent_radius_rad, 1e-6, float(np.linalg.norm(r_cam)), 1e3, r_cam, cov_cam, 100, 0)  # fmt: skip
    row = score_frame(frame, meas, None, status="measured", reason="", timings_ms={})
    R = Rotation.from_quat(truth.q_inertial_from_cam).as_matrix()
    T = range_frame(truth.position_m)
    # spacecraft = −R r_cam: an error δ of the body centre in the camera is −R δ of the spacecraft, inertial
    np.testing.assert_allclose(row.meas_position_error_rtn_m, T @ (-R @ delta_cam), rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(row.meas_position_sigma_rtn_m, np.sqrt(np.diag(T @ R @ cov_cam @ R.T @ T.T)), rtol=1e-12)
    assert abs(row.meas_position_error_rtn_m[0]) > 4000  # mostly along the range (the boresight looks at the body)
