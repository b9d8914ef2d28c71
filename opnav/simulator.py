"""The simulator loop: a scenario → dataset metadata and a stream of :class:`opnav.frame.Frame`.

For frame i at time t_i (``Scenario.time``) the simulator

1. samples the trajectory (``opnav.trajectory``) and the Sun (``opnav.ephemeris`` or fixed),
2. points the camera at the body centre with the scenario's offset and up-vector
   (``opnav.pointing.look_at``) — the *true* attitude — and orients the body (pole + spin),
3. computes the analytic truth with the true attitude (``opnav.geometry.limb_truth``: projected
   centre, limb conic, apparent radius),
4. renders the image (``opnav.render.render_frame``) and
5. stores the *measured* attitude, the true one rotated by a seeded knowledge error.

Steps 1–3 for all frames form a :class:`SimulationPlan`, computed once (one trajectory
propagation, one ephemeris call) and checked before any image is rendered, so a scenario whose
camera enters the body or loses the body behind it fails fast with the frame named.  Steps 4–5
use generators seeded by ``SeedSequence(seed, spawn_key=(i, stream))``: any frame can be
regenerated alone, bit for bit, from (scenario, i).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

import opnav
from opnav.ephemeris import SunGeometry, sun_from_body
from opnav.frame import DatasetInfo, Frame, FrameTruth
from opnav.geometry import LimbTruth, limb_truth
from opnav.mcap_format.schemas import SCENARIO_TOML_KEY
from opnav.pointing import look_at, perturb_attitude
from opnav.render import render_frame
from opnav.scenario import Scenario
from opnav.starfield import random_catalog
from opnav.trajectory import Trajectory, sample_trajectory

F64 = NDArray[np.float64]

STREAM_ATTITUDE = 0
"""Per-frame random stream of the attitude-knowledge error."""
STREAM_RENDER = 1
"""Per-frame random stream of the sensor noise (shot, read, cosmic rays)."""


class SimulationError(ValueError):
    """A scenario whose geometry cannot be imaged; the message names the frame and time."""


@dataclass(frozen=True)
class SimulationPlan:
    """Geometry of every frame of a scenario, computed before rendering.

    Attributes
    ----------
    scenario : Scenario
    t_ns : ndarray (N,) int64
        Mid-exposure UTC times, ns since the Unix epoch.
    trajectory : Trajectory
        Spacecraft states at the frame times (t_s relative to the start).
    sun : SunGeometry
        Body → Sun unit vectors (N, 3) and distances (N,), inertial.
    q_inertial_from_cam : ndarray (N, 4)
        True camera attitudes, (x, y, z, w).
    q_inertial_from_body : ndarray (N, 4)
        Body orientations.
    truth : tuple of LimbTruth
        Analytic limb truth per frame, with the true attitude.
    stars_dir_inertial, stars_mag : ndarray (M, 3), (M,), or None
        The scenario's star catalogue.
    """

    scenario: Scenario
    t_ns: NDArray[np.int64]
    trajectory: Trajectory
    sun: SunGeometry
    q_inertial_from_cam: F64
    q_inertial_from_body: F64
    truth: tuple[LimbTruth, ...]
    stars_dir_inertial: F64 | None
    stars_mag: F64 | None

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.size)


def frame_rng(seed: int, index: int, stream: int) -> np.random.Generator:
    """Generator for one frame and stream, independent of every other (frame, stream)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, stream)))


def _where(scenario: Scenario, index: int, t_ns: int) -> str:
    t = np.datetime64(int(t_ns), "ns")
    return f"{scenario.source}: frame {index} (t = {t}Z)"


def _sun(scenario: Scenario, t_ns: NDArray[np.int64]) -> SunGeometry:
    if scenario.sun.source == "fixed":
        n = t_ns.size
        return SunGeometry(np.tile(scenario.sun.direction, (n, 1)), np.full(n, scenario.sun.distance_m))
    return sun_from_body(scenario.body.naif_id, t_ns)


def plan_simulation(scenario: Scenario) -> SimulationPlan:
    """Trajectory, Sun, attitudes and analytic truth for every frame of ``scenario``.

    Raises
    ------
    SimulationError
        A frame whose camera is inside the body, or whose limb is not an ellipse in front of
        the camera (the message names the scenario file, frame index and time).
    """
    t_ns = scenario.time.t_ns
    t_s = (t_ns - scenario.time.start_ns) / 1e9
    traj = sample_trajectory(scenario.trajectory, t_s)
    sun = _sun(scenario, t_ns)
    q_body = scenario.pole.q_inertial_from_body(t_s)
    att = scenario.attitude
    radii = np.asarray(scenario.body.radii_m)
    q_cam = np.empty((t_ns.size, 4))
    truths = []
    for i, (pos, t) in enumerate(zip(traj.position_m, t_s)):
        R_body = Rotation.from_quat(q_body[i])
        if np.sum(np.square(R_body.inv().apply(pos) / radii)) <= 1.0:
            raise SimulationError(f"{_where(scenario, i, t_ns[i])}: the camera is inside the body "
                                  f"(range {np.linalg.norm(pos):.6g} m from the centre)")
        offset = np.asarray(att.offset_rad) + np.asarray(att.offset_rate_radps) * t
        if np.max(np.abs(offset)) >= np.pi / 2:
            raise SimulationError(f"{_where(scenario, i, t_ns[i])}: the pointing offset {offset.tolist()} rad "
                                  "puts the body behind the camera")
        try:
            R_cam = look_at(-pos, att.up_inertial, offset_rad=offset)
        except ValueError as exc:
            raise SimulationError(f"{_where(scenario, i, t_ns[i])}: {exc}") from None
        q_cam[i] = R_cam.as_quat()
        R_cam_from_body = (R_cam.inv() * R_body).as_matrix()
        try:
            truths.append(limb_truth(scenario.camera, radii, R_cam_from_body, R_cam.inv().apply(-pos)))
        except ValueError as exc:
            raise SimulationError(f"{_where(scenario, i, t_ns[i])}: no finite limb ({exc})") from None
    stars = scenario.stars
    if stars.enabled and stars.count > 0:
        star_seed = scenario.seed if stars.seed is None else stars.seed
        dirs, mags = random_catalog(stars.count, seed=star_seed, mag_min=stars.mag_min, mag_max=stars.mag_max)
    else:
        dirs, mags = None, None
    return SimulationPlan(scenario, t_ns, traj, sun, q_cam, q_body, tuple(truths), dirs, mags)


def simulate_frame(plan: SimulationPlan, index: int) -> Frame:
    """Render frame ``index`` of a plan (the same bytes whether or not other frames were rendered)."""
    if not 0 <= index < plan.n_frames:
        raise IndexError(f"frame index {index} outside 0..{plan.n_frames - 1}")
    sc = plan.scenario
    R_cam = Rotation.from_quat(plan.q_inertial_from_cam[index])
    R_cam_from_inertial = R_cam.inv().as_matrix()
    R_cam_from_body = R_cam_from_inertial @ Rotation.from_quat(plan.q_inertial_from_body[index]).as_matrix()
    truth = plan.truth[index]
    sun_dir = plan.sun.direction[index]
    stars_cam = None if plan.stars_dir_inertial is None else plan.stars_dir_inertial @ R_cam_from_inertial.T
    rendered = render_frame(
        sc.camera,
        sc.body,
        R_cam_from_body,
        truth.body_center_cam_m,
        R_cam_from_inertial @ sun_dir,
        float(plan.sun.distance_m[index]),
        surface=sc.surface,
        optics=sc.optics,
        sensor=sc.sensor,
        rng=frame_rng(sc.seed, index, STREAM_RENDER),
        stars_dir_cam=stars_cam,
        stars_mag=plan.stars_mag,
        stars_dir_inertial=plan.stars_dir_inertial,
    )
    q_measured = perturb_attitude(
        plan.q_inertial_from_cam[index], sc.attitude.error_sigma_rad, frame_rng(sc.seed, index, STREAM_ATTITUDE)
    )
    return Frame(
        index=index,
        t_ns=int(plan.t_ns[index]),
        image=rendered.image,
        camera=sc.camera,
        exposure_s=sc.sensor.exposure_s,
        q_inertial_from_cam=q_measured,
        q_inertial_from_body=plan.q_inertial_from_body[index].copy(),
        sun_dir_inertial=sun_dir.copy(),
        sun_distance_m=float(plan.sun.distance_m[index]),
        truth=FrameTruth(
            position_m=plan.trajectory.position_m[index].copy(),
            velocity_mps=plan.trajectory.velocity_mps[index].copy(),
            q_inertial_from_cam=plan.q_inertial_from_cam[index].copy(),
            body_center_cam_m=truth.body_center_cam_m,
            center_px=truth.center_px,
            limb_conic=truth.conic,
            apparent_radius_rad=truth.apparent_radius_rad,
            stars=rendered.stars,
        ),
    )


def dataset_info(scenario: Scenario) -> DatasetInfo:
    """File metadata of a simulated dataset (the scenario TOML travels with it)."""
    return DatasetInfo(
        body=scenario.body.name,
        radii_m=scenario.body.radii_m,
        gm=scenario.body.gm,
        scenario=scenario.name,
        seed=scenario.seed,
        generator=f"opnav.simulator {opnav.__version__}",
        epoch_utc=scenario.time.start_utc,
        extra={SCENARIO_TOML_KEY: scenario.text, "n_frames": str(scenario.time.n_frames)},
    )


def simulate(scenario: Scenario) -> tuple[DatasetInfo, Iterator[Frame]]:
    """Dataset metadata and a lazy iterator over the frames of ``scenario``.

    The plan (geometry of all frames) is computed and checked here, before returning, so
    geometric errors surface before any file is opened; images are rendered as the iterator
    is consumed.
    """
    plan = plan_simulation(scenario)
    return dataset_info(scenario), (simulate_frame(plan, i) for i in range(plan.n_frames))
