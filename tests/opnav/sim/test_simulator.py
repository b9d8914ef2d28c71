import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scenario_fixtures import TINY_TOML, with_trajectory
from scipy.spatial.transform import Rotation

from opnav.sim.ephemeris import sun_from_body
from opnav.sim.scenario import load_scenario, parse_scenario, with_overrides
from opnav.sim.simulator import SimulationError, plan_simulation, simulate, simulate_frame
from opnav.sim.trajectory import StraightApproach


def _tiny(text: str = TINY_TOML):
    return parse_scenario(text, source="tiny.toml")


def _frames_equal(a, b) -> bool:
    same = (
        a.index == b.index
        and a.t_ns == b.t_ns
        and a.image.dtype == b.image.dtype
        and a.image.tobytes() == b.image.tobytes()
        and a.camera == b.camera
        and a.sun_distance_m == b.sun_distance_m
    )
    for name in ("q_inertial_from_cam", "q_inertial_from_body", "sun_dir_inertial"):
        same &= np.array_equal(getattr(a, name), getattr(b, name))
    for name in ("position_m", "velocity_mps", "q_inertial_from_cam", "center_px", "limb_conic"):
        same &= np.array_equal(getattr(a.truth, name), getattr(b.truth, name))
    same &= np.array_equal(a.truth.stars.uv_px, b.truth.stars.uv_px)
    return bool(same)


def test_same_seed_same_frames_and_single_frame_regeneration():
    sc = _tiny()
    info1, frames1 = simulate(sc)
    info2, frames2 = simulate(sc)
    f1, f2 = list(frames1), list(frames2)
    assert info1 == info2 and info1.seed == 11 and info1.body == "Mars"
    assert len(f1) == 3
    assert all(_frames_equal(a, b) for a, b in zip(f1, f2))
    alone = simulate_frame(plan_simulation(sc), 2)  # frame 2 without rendering 0 and 1
    assert _frames_equal(alone, f1[2])
    assert f1[2].truth.stars.uv_px.shape[0] > 0  # the tiny scenario really has stars in view


def test_another_seed_changes_noise_and_attitude_error_but_not_geometry():
    a = list(simulate(_tiny())[1])[0]
    b = list(simulate(with_overrides(_tiny(), seed=12))[1])[0]
    assert a.image.tobytes() != b.image.tobytes()
    assert not np.array_equal(a.q_inertial_from_cam, b.q_inertial_from_cam)
    np.testing.assert_array_equal(a.truth.q_inertial_from_cam, b.truth.q_inertial_from_cam)
    np.testing.assert_array_equal(a.truth.position_m, b.truth.position_m)


def test_truth_is_the_projection_with_the_true_attitude():
    sc = _tiny()
    plan = plan_simulation(sc)
    cam = sc.camera
    for i in range(plan.n_frames):
        f = simulate_frame(plan, i)
        R_cam_from_inertial = Rotation.from_quat(f.truth.q_inertial_from_cam).inv()
        r_cam = R_cam_from_inertial.apply(-f.truth.position_m)
        np.testing.assert_allclose(f.truth.body_center_cam_m, r_cam, rtol=1e-12)
        np.testing.assert_allclose(f.truth.center_px, cam.project(r_cam[None])[0], atol=1e-9)
        # the scenario's pointing offset (0.02, -0.01) rad, analytically
        np.testing.assert_allclose(f.truth.center_px, [31.5 + 200 * np.tan(0.02), 31.5 + 200 * np.tan(-0.01)], atol=1e-8)
        # apparent radius of the (nearly spherical) Mars: asin(R/ρ) between the polar and equatorial values
        rho = np.linalg.norm(f.truth.position_m)
        assert np.arcsin(3376.2e3 / rho) < f.truth.apparent_radius_rad < np.arcsin(3396.19e3 / rho)
        # the measured attitude is not the truth, but close to it
        err = (Rotation.from_quat(f.truth.q_inertial_from_cam).inv() * Rotation.from_quat(f.q_inertial_from_cam)).magnitude()
        assert 0 < err < 6e-4
        # Sun from DE421 at the frame time, body orientation from the pole
        sun = sun_from_body(sc.body.naif_id, [f.t_ns])
        np.testing.assert_allclose(f.sun_dir_inertial, sun.direction[0], atol=1e-15)
        assert f.sun_distance_m == pytest.approx(sun.distance_m[0], rel=1e-15)
        pole = Rotation.from_quat(f.q_inertial_from_body).apply([0, 0, 1])
        np.testing.assert_allclose(pole, [np.cos(0.923205) * np.cos(5.544676), np.cos(0.923205) * np.sin(5.544676),
                                          np.sin(0.923205)], atol=1e-12)
        np.testing.assert_allclose(f.truth.position_m, plan.trajectory.position_m[i])


FULL_PHASE = TINY_TOML.replace(
    "error_sigma_rad = 1.0e-4", "error_sigma_rad = 1.0e-2"  # ~2 px at f = 200 px: the image must not follow it
).replace("albedo = 0.17", 'albedo = 0.17\nreflectance = "lommel_seeliger"').replace("enabled = true", "enabled = false")


def test_image_follows_the_true_attitude():
    sc = _tiny(FULL_PHASE)
    plan = plan_simulation(sc)
    # Sun behind the camera: zero phase, so the Lommel–Seeliger disk is flat and its centroid is the limb centre
    sun_dir = plan.trajectory.position_m / np.linalg.norm(plan.trajectory.position_m, axis=1, keepdims=True)
    plan = dataclasses.replace(plan, sun=dataclasses.replace(plan.sun, direction=sun_dir))
    v, u = np.mgrid[0:64, 0:64]
    for i in range(plan.n_frames):
        f = simulate_frame(plan, i)
        meas_shift = (Rotation.from_quat(f.truth.q_inertial_from_cam).inv() * Rotation.from_quat(f.q_inertial_from_cam)).magnitude()
        assert meas_shift * 200 > 0.3  # the measured attitude would move the body by > 0.3 px
        img = f.image.astype(float) - sc.sensor.bias_dn
        w = np.where(img > 0.5 * img.max(), img, 0.0)
        centroid = np.array([(w * u).sum(), (w * v).sum()]) / w.sum()
        conic_centre = -np.linalg.solve(f.truth.limb_conic[:2, :2], f.truth.limb_conic[:2, 2])
        assert np.linalg.norm(centroid - conic_centre) < 0.15


def test_measured_attitude_error_statistics_through_the_simulator():
    sigma = np.array([2e-4, 5e-5, 1e-3])
    text = (TINY_TOML.replace("width = 64", "width = 16").replace("height = 64", "height = 16")
            .replace("fx = 200.0", "fx = 40.0").replace("error_sigma_rad = 1.0e-4", f"error_sigma_rad = {sigma.tolist()}")
            .replace("n_frames = 3", "n_frames = 300").replace("cadence_s = 600.0", "cadence_s = 60.0")
            .replace("enabled = true", "enabled = false"))
    info, frames = simulate(_tiny(text))
    err = np.array([(Rotation.from_quat(f.truth.q_inertial_from_cam).inv() * Rotation.from_quat(f.q_inertial_from_cam)).as_rotvec()
                    for f in frames])
    n = err.shape[0]
    assert n == 300
    np.testing.assert_array_less(np.abs(err.mean(axis=0)), 4 * sigma / np.sqrt(n))
    assert np.all(np.abs(err.std(axis=0) / sigma - 1) < 4 / np.sqrt(2 * n))


STRAIGHT = with_trajectory(
    """type = "straight"
position_m = [1.0e7, 0.0, 0.0]
velocity_mps = [-6000.0, 0.0, 0.0]""",
)


def test_camera_inside_the_body_names_the_frame():
    # 10,000 km out at 6 km/s: the surface (3396 km) is crossed between frames 1 (6400 km) and 2 (2800 km)
    with pytest.raises(SimulationError, match=r"tiny\.toml: frame 2 \(t = 2026-10-01T00:20:00\.000000000Z\): the camera is inside the body"):
        simulate(_tiny(STRAIGHT))


def test_offset_drifting_behind_the_camera_is_an_error():
    text = TINY_TOML.replace("offset_rad = [0.02, -0.01]", "offset_rad = [0.02, -0.01]\noffset_rate_radps = [0.002, 0.0]")
    with pytest.raises(SimulationError, match=r"frame 2 .*behind the camera"):
        plan_simulation(_tiny(text))


def test_frame_index_checked():
    plan = plan_simulation(_tiny())
    with pytest.raises(IndexError, match="frame index 3"):
        simulate_frame(plan, 3)


DATASETS = Path(__file__).resolve().parents[3] / "datasets"


def _geometry(name):
    sc = load_scenario(DATASETS / f"{name}.toml")
    plan = plan_simulation(sc)
    pos = plan.trajectory.position_m
    rng = np.linalg.norm(pos, axis=1)
    phase = np.degrees(np.arccos(np.einsum("ij,ij->i", pos / rng[:, None], plan.sun.direction)))
    radius_px = np.array([t.apparent_radius_rad for t in plan.truth]) * sc.camera.fx
    inside = all(sc.camera.in_image(t.ellipse.points(64)).all() for t in plan.truth)
    return sc, rng, phase, radius_px, inside


def test_shipped_scenarios_have_the_geometry_they_promise():
    sc, rng, phase, radius, inside = _geometry("default")
    assert (sc.camera.width, sc.camera.height) == (1024, 1024) and 60 <= sc.time.n_frames <= 100 and sc.stars.enabled
    assert 75 < radius[0] < 85 and 290 < radius[-1] < 310 and np.all(np.diff(rng) < 0) and inside
    assert 30 < phase.min() and phase.max() < 40
    sc, rng, phase, radius, inside = _geometry("mars_flyby")
    assert 1e8 <= rng[0] <= 1e9 and 2e7 <= rng[-1] <= 5e7 and 10 < radius[0] < 100 and 200 < radius[-1] < 500 and inside
    sc, rng, phase, radius, inside = _geometry("moon_approach")
    assert isinstance(sc.trajectory, StraightApproach) and inside
    sc, rng, phase, radius, inside = _geometry("enceladus_crescent")
    assert 110 < phase.min() and phase.max() < 130 and inside


def test_a_frame_larger_than_memory_is_refused_before_allocating():
    import re

    from replay_fixtures import small_scenario_text

    from opnav.sim.scenario import parse_scenario
    from opnav.sim.simulator import SimulationError, check_memory, memory_estimate_bytes

    text = small_scenario_text(1, width=16384, fx=112000.0)
    text = re.sub(r"(?m)^supersample = .*$", "supersample = 16", text)
    scenario = parse_scenario(text, source="huge.toml")
    assert memory_estimate_bytes(scenario) > 16384**2 * 8 * 16**2  # the supersampled frame alone
    with pytest.raises(SimulationError, match=r"huge.toml: simulating needs about .* GiB \(camera.width × camera.height = 16384 × 16384, "
                                              r"optics.supersample = 16"):
        check_memory(scenario, available=64 * 2**30)
    small = parse_scenario(small_scenario_text(1, width=64, fx=440.0), source="small.toml")
    check_memory(small, available=64 * 2**30)
    many = parse_scenario(small_scenario_text(1, width=64, fx=440.0).replace("n_frames = 1", "n_frames = 1000000")
                          .replace("cadence_s = 555.0", "cadence_s = 1.0"), source="many.toml")
    with pytest.raises(SimulationError, match=r"time.n_frames = 1000000\), more than the 1 GiB"):
        check_memory(many, available=2**30)


def test_forked_workers_render_the_same_frames_in_order():
    """``simulate(workers=2)`` renders in forked processes, at most two frames per worker ahead: the same frames, in
    order, as one process; a negative count is refused."""
    from replay_fixtures import small_scenario_text

    scenario = parse_scenario(small_scenario_text(7, width=64, fx=440.0), source="small.toml")
    one = list(simulate(scenario)[1])
    two = list(simulate(scenario, workers=2)[1])
    assert [f.index for f in two] == list(range(7))
    for a, b in zip(one, two, strict=True):
        assert a.t_ns == b.t_ns and np.array_equal(a.image, b.image) and a.image.dtype == b.image.dtype
        np.testing.assert_array_equal(a.truth.position_m, b.truth.position_m)
        np.testing.assert_array_equal(a.q_inertial_from_cam, b.q_inertial_from_cam)
    with pytest.raises(ValueError, match="workers must be >= 0"):
        simulate(scenario, workers=-1)
