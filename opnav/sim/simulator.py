"""The simulator loop: a scenario → dataset metadata and a stream of :class:`opnav.frame.Frame`.

For frame i at time t_i (``Scenario.time``) the simulator

1. samples the trajectory (``opnav.sim.trajectory``) and the Sun (``opnav.sim.ephemeris`` or fixed),
2. points the camera at the body centre with the scenario's offset and up-vector
   (``opnav.sim.pointing.look_at``) — the *true* attitude — and orients the body (pole + spin),
3. computes the analytic truth with the true attitude (``opnav.geometry.limb_truth``: projected
   centre, limb conic, apparent radius),
4. renders the image (``opnav.sim.render.render_frame``),
5. bounds the body's centre and radius from the noise-free body signal (Cramér–Rao,
   ``opnav.sim.crlb.body_bound``; stars, hot pixels and cosmic rays do not move with the body and do
   not enter its derivatives, their light enters the noise) and
6. stores the *measured* attitude, the true one rotated by a seeded knowledge error.

Steps 1–3 for all frames form a :class:`SimulationPlan`, computed once (one trajectory
propagation, one ephemeris call) and checked before any image is rendered, so a scenario whose
camera enters the body or loses the body behind it fails fast with the frame named.  Steps 4–5
use generators seeded by ``SeedSequence(seed, spawn_key=(i, stream))``: any frame can be
regenerated alone, bit for bit, from (scenario, i).
"""

from __future__ import annotations

import multiprocessing
import os
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

import opnav
from opnav.frame import DatasetInfo, Frame, FrameTruth
from opnav.geometry import LimbTruth, limb_truth
from opnav.mcap_format.body_photometry import law_metadata
from opnav.mcap_format.schemas import SCENARIO_TOML_KEY
from opnav.sim.crlb import GRADIENT_TAPS, BodyBound, body_bound, sensor_variance_dn2
from opnav.sim.ephemeris import SunGeometry, sun_from_body
from opnav.sim.pointing import look_at, perturb_attitude
from opnav.sim.render import PSF_TRUNCATE_SIGMAS, Rendered, render_frame
from opnav.sim.scenario import Scenario
from opnav.sim.starfield import draw_stars, random_catalog
from opnav.sim.trajectory import Trajectory, sample_trajectory
from opnav.workers import die_with_parent, worker_forks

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


def _body_window(camera, truth: LimbTruth, psf_sigma_px: float) -> tuple[slice, slice] | None:
    """(rows, cols) of the image holding all of the body's blurred signal plus the derivative
    stencil's reach: the limb ellipse's box in image pixels, grown by the PSF support (as
    ``opnav.sim.render``) and ``GRADIENT_TAPS.size // 2``; None when it misses the image."""
    ideal = truth.ellipse.points(256)
    uv = camera.project(np.column_stack([ideal, np.ones(len(ideal))]) @ camera.K_inv.T)
    pad = int(np.ceil(PSF_TRUNCATE_SIGMAS * psf_sigma_px)) + GRADIENT_TAPS.size // 2 + 2
    lo = np.floor(uv.min(axis=0)).astype(int) - pad
    hi = np.ceil(uv.max(axis=0)).astype(int) + pad + 1
    c0, r0 = max(lo[0], 0), max(lo[1], 0)
    c1, r1 = min(hi[0], camera.width), min(hi[1], camera.height)
    if c1 <= c0 or r1 <= r0:
        return None
    return slice(r0, r1), slice(c0, c1)


def frame_bound(scenario: Scenario, rendered: Rendered, truth: LimbTruth, R_cam_from_inertial: F64) -> BodyBound | None:
    """Cramér–Rao bound of the body's projected centre and apparent radius in one rendered frame.

    The body's noise-free signal is ``rendered.signal_e`` with the drawn stars taken out again
    (same positions, flux and PSF as ``opnav.sim.render``); the noise variance is the sensor's
    (``opnav.sim.crlb.sensor_variance_dn2`` on all the light, dark current included); pixels at full
    well or at the ADC's top code carry no information.  The radius is the limb ellipse's
    geometric-mean semi-axis √(ab).  In image pixels (the ideal pixels of the truth when the camera
    has no distortion).  None when the body left no signal in the image, or none that carries
    information (every body pixel saturated).
    """
    sensor, camera = scenario.sensor, scenario.camera
    window = _body_window(camera, truth, scenario.optics.psf_sigma_px)
    if window is None:
        return None
    total_e = rendered.signal_e[window] + sensor.dark_current_e_per_s * sensor.exposure_s
    body_e = rendered.signal_e[window].copy()
    stars = rendered.stars
    if stars is not None and len(stars.flux_e):
        uv = camera.project(stars.dir_inertial @ R_cam_from_inertial.T) - [window[1].start, window[0].start]
        draw_stars(body_e, uv, -stars.flux_e, scenario.optics.effective_star_sigma_px)
    if not np.any(body_e > 0):
        return None
    g = sensor.gain_e_per_dn
    variance = sensor_variance_dn2(total_e if sensor.shot_noise else np.zeros_like(total_e), gain_e_per_dn=g, read_noise_e=sensor.read_noise_e)
    informative = (total_e < sensor.full_well_e) & (total_e / g + sensor.bias_dn < sensor.max_dn)
    center = camera.project(truth.body_center_cam_m[None])[0]
    radius = float(np.sqrt(np.prod(truth.ellipse.semi_axes_px)))
    try:
        bound = body_bound(body_e / g, variance, center, radius, origin_px=(window[1].start, window[0].start), informative=informative)
    except np.linalg.LinAlgError:  # no pixel carries information on the body (all saturated or no signal): no bound
        return None
    return bound if np.all(np.isfinite(bound.center_cov_px2)) and np.isfinite(bound.radius_sigma_px) else None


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
    bound = frame_bound(sc, rendered, truth, R_cam_from_inertial)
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
            crlb_center_cov_px2=None if bound is None else bound.center_cov_px2,
            crlb_radius_sigma_px=None if bound is None else bound.radius_sigma_px,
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
        extra={SCENARIO_TOML_KEY: scenario.text, **card_fields(scenario), **law_metadata(scenario.surface.law)},
    )


def card_fields(scenario: Scenario) -> dict[str, str]:
    """The dataset card's documented ``opnav.extra`` fields (v1.1) of a simulated dataset: frame count,
    attitude-knowledge σ, sensor gain, bias and saturation level, and the synthetic star catalogue (datasets/README.md)."""
    fields = {
        "n_frames": str(scenario.time.n_frames),
        "attitude_sigma_rad": ",".join(repr(float(s)) for s in scenario.attitude.error_sigma_rad),
        "gain_e_per_dn": repr(float(scenario.sensor.gain_e_per_dn)),
        "bias_dn": repr(float(scenario.sensor.bias_dn)),
        "saturation_dn": repr(scenario.sensor.saturation_dn),
    }
    stars = scenario.stars
    if stars.enabled and stars.count > 0:
        fields |= {
            "stars.catalogue": "synthetic",
            "stars.count": str(stars.count),
            "stars.seed": str(scenario.seed if stars.seed is None else stars.seed),
            "stars.mag_min": repr(float(stars.mag_min)),
            "stars.mag_max": repr(float(stars.mag_max)),
        }
    return fields


def simulate(scenario: Scenario, *, workers: int = 0) -> tuple[DatasetInfo, Iterator[Frame]]:
    """Dataset metadata and a lazy iterator over the frames of ``scenario``.

    The plan (geometry of all frames) is computed and checked here, before returning, so
    geometric errors surface before any file is opened; images are rendered as the iterator
    is consumed.  ``workers`` > 1: rendered by that many forked processes, in order, at most two frames per
    worker ahead of the consumer (the same bytes: each frame depends on the plan and its index only); where
    processes cannot be forked, in this one.
    """
    check_memory(scenario)
    plan = plan_simulation(scenario)
    if workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if workers > 1 and plan.n_frames > 1 and "fork" in multiprocessing.get_all_start_methods():
        return dataset_info(scenario), _forked_frames(plan, workers)
    return dataset_info(scenario), (simulate_frame(plan, i) for i in range(plan.n_frames))


_PLAN: SimulationPlan | None = None
"""The plan forked workers render from (set in the parent before the fork, inherited)."""


def _render(index: int) -> Frame:
    return simulate_frame(_PLAN, index)


def _forked_frames(plan: SimulationPlan, workers: int) -> Iterator[Frame]:
    global _PLAN
    _PLAN = plan
    try:
        with worker_forks(), multiprocessing.get_context("fork").Pool(workers, initializer=die_with_parent,
                                                                      initargs=(os.getpid(),)) as pool:
            ahead: deque = deque()
            for i in range(plan.n_frames):
                ahead.append(pool.apply_async(_render, (i,)))
                if len(ahead) >= 2 * workers:
                    yield ahead.popleft().get()
            while ahead:
                yield ahead.popleft().get()
    finally:
        _PLAN = None


def memory_estimate_bytes(scenario: Scenario) -> int:
    """Peak memory of simulating, bytes, from the sizes the scenario asks for: the plan (~1.7 KiB per
    frame, measured on 4,000 frames) and one frame's rendering (measured on 256²–512² frames: ~6 float64
    images, ~1.5 per supersample², the limb band at limb_supersample², ~150 B per catalogue star; an
    upper bound for the band since the body's size is not yet known)."""
    cam, optics = scenario.camera, scenario.optics
    pixels = cam.width * cam.height
    band = min(pixels, 8 * (cam.width + cam.height) * optics.near_limb_band_px)
    stars = scenario.stars.count if scenario.stars.enabled else 0
    plan = 2048 * scenario.time.n_frames
    return int(plan + 8 * pixels * (6 + 1.5 * optics.supersample**2) + 32 * band * optics.limb_supersample**2 + 150 * stars)


def available_memory_bytes() -> int | None:
    """Memory the system can give without swapping (Linux MemAvailable), None where unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(scenario: Scenario, available: int | None = None) -> None:
    """SimulationError naming the keys when simulating would need more memory than the system has."""
    need = memory_estimate_bytes(scenario)
    have = available_memory_bytes() if available is None else available
    if have is not None and need > 0.8 * have:
        cam, optics = scenario.camera, scenario.optics
        raise SimulationError(
            f"{scenario.source}: simulating needs about {need / 2**30:.3g} GiB (camera.width × camera.height = "
            f"{cam.width} × {cam.height}, optics.supersample = {optics.supersample}, optics.limb_supersample = "
            f"{optics.limb_supersample}, stars.count = {scenario.stars.count}, time.n_frames = {scenario.time.n_frames}), "
            f"more than the {have / 2**30:.3g} GiB this machine has available; reduce them")
