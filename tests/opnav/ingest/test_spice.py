"""SPICE ingest: kernels written from a simulated pass give back the simulator's geometry (1 mm, 1e-9 rad)."""

from __future__ import annotations

import numpy as np
import pytest
from ingest_fixtures import simulated_pass
from scipy.spatial.transform import Rotation
from spice_fixtures import CAM_FRAME, SC_NAME, TARGET_VELOCITY_KMS, write_kernels

from opnav.ingest import SpiceOptions, spice_frames
from replay.imageio import read_image


@pytest.fixture(scope="module")
def kernels(tmp_path_factory):
    p = simulated_pass(tmp_path_factory.mktemp("pass"))
    return p, write_kernels(p, p.folder / "kernels")


def _angle(q1, q2) -> float:
    return float((Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude())


def test_kernels_give_back_the_simulated_geometry(kernels):
    p, k = kernels
    options = SpiceOptions(kernels=k.meta, observer=SC_NAME, target="MARS", camera_frame=CAM_FRAME, abcorr="NONE")
    info, frames = spice_frames(k.frames_csv, options, read_image)
    frames = list(frames)
    assert info.body == "Mars" and np.allclose(info.radii_m, p.info.radii_m, rtol=1e-15)
    assert info.extra["spice.abcorr"] == "NONE" and info.extra["truth.kind"] == "reconstructed reference"
    assert len(frames) == len(p.frames)
    for got, want in zip(frames, p.frames):
        assert got.camera == want.camera  # from the IK
        np.testing.assert_array_equal(got.image, want.image)
        assert np.linalg.norm(got.truth.position_m - want.truth.position_m) < 1e-3
        assert np.linalg.norm(got.truth.velocity_mps - want.truth.velocity_mps) < 1e-6
        assert _angle(got.q_inertial_from_cam, want.truth.q_inertial_from_cam) < 1e-9
        assert _angle(got.q_inertial_from_body, want.q_inertial_from_body) < 1e-9
        assert np.arccos(min(1.0, got.sun_dir_inertial @ want.sun_dir_inertial)) < 1e-9
        assert got.sun_distance_m == pytest.approx(want.sun_distance_m, abs=1e-3)
        np.testing.assert_allclose(got.truth.center_px, want.truth.center_px, rtol=0, atol=1e-6)


def test_light_time_correction_moves_the_target_by_its_light_time(kernels):
    """With LT the target is where it was one light time earlier: the camera position relative to it grows by
    v_target·lt (the target moves at TARGET_VELOCITY_KMS relative to the barycentre), the attitude is unchanged."""
    _, k = kernels
    geometric, corrected = (
        list(spice_frames(k.frames_csv, SpiceOptions(kernels=k.meta, observer=SC_NAME, target="MARS", camera_frame=CAM_FRAME,
                                                     abcorr=abcorr), read_image)[1])
        for abcorr in ("NONE", "LT"))
    for g, c in zip(geometric, corrected):
        lt = np.linalg.norm(g.truth.position_m) / 299792458.0
        np.testing.assert_allclose(c.truth.position_m - g.truth.position_m, TARGET_VELOCITY_KMS * 1e3 * lt, rtol=1e-3)
        assert np.array_equal(g.q_inertial_from_cam, c.q_inertial_from_cam)


def test_default_correction_is_lt_s_and_recorded(kernels):
    p, k = kernels
    info, frames = spice_frames(k.frames_csv, SpiceOptions(kernels=k.meta, observer=SC_NAME, target="MARS",
                                                           camera_frame=CAM_FRAME), read_image)
    assert info.extra["spice.abcorr"] == "LT+S" and "abcorr LT+S" in info.extra["truth.source"]
    assert len(list(frames)) == len(p.frames)
