"""Rendered limb-extraction scenarios with analytic truth, shared by the extraction tests and benchmarks.

Each scenario is a frozen description (image size, apparent radius, centre, phase, surface,
optics, signal level, stars, hot pixels).  :func:`build` turns it into a :class:`Scene` (camera,
body, pose, Sun, sensor with the exposure that puts the body's brightest pixel at ``peak_e``),
renders the noise-free signal once, and :func:`noisy_image` draws a new sensor realisation per
seed (so 50 seeds cost one render).  Truth is ``opnav.geometry.limb_truth`` of the same pose.

The default camera is Du et al.'s (2016, §6): f = 200 mm, K = 83.8 px/mm (f = 16 760 px),
3.5° field on 1024² px.  ``du_circle`` is the paper's standard circle: 256², radius 100 px,
centre (128, 128), a unit step (exact pixel coverage from ``opnav.sim.render.render_coverage``, no
PSF) with additive Gaussian noise of variance 0.01.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from opnav.bodies import Body, body_from_radii, get_body
from opnav.camera import Camera
from opnav.geometry import LimbTruth, limb_truth
from opnav.sim.render import AU_M, OpticsConfig, SurfaceConfig, render_coverage, render_signal
from opnav.sim.sensor import SensorConfig, apply_sensor
from opnav.sim.starfield import star_photon_flux

F64 = NDArray[np.float64]

DU_FOCAL_PX = 200.0 * 83.8  # f = 200 mm × 83.8 px/mm


@dataclass(frozen=True)
class LimbScenario:
    """One benchmark/test scenario (see the module note). Angles in degrees for readability."""

    name: str
    size: int = 1024
    focal_px: float = DU_FOCAL_PX
    radius_px: float = 300.0
    center_px: tuple[float, float] = (600.3, 480.7)
    phase_deg: float = 0.0
    sun_azimuth_deg: float = 180.0
    body: str = "Moon"
    radii_m: tuple[float, float, float] | None = None
    euler_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    surface: SurfaceConfig = field(default_factory=SurfaceConfig)
    optics: OpticsConfig = field(default_factory=OpticsConfig)
    peak_e: float = 6000.0
    read_noise_e: float = 10.0
    hot_pixel_fraction: float = 0.0
    n_stars: int = 0
    unit_step_noise_var: float | None = None


@dataclass(frozen=True)
class Scene:
    """A built scenario: everything the renderer and the extractor need, plus truth."""

    scenario: LimbScenario
    camera: Camera
    body: Body
    R_cam_from_body: F64
    r_cam_m: F64
    sun_dir_cam: F64
    sensor: SensorConfig
    signal_e: F64
    truth: LimbTruth
    stars_dir_cam: F64 | None = None
    stars_mag: F64 | None = None


SCENARIOS: dict[str, LimbScenario] = {
    s.name: s
    for s in (
        LimbScenario("du_circle", size=256, focal_px=2000.0, radius_px=100.0, center_px=(128.0, 128.0),
                     body="Europa", unit_step_noise_var=0.01, optics=OpticsConfig(psf_sigma_px=0.0)),
        LimbScenario("full_1024"),
        LimbScenario("gibbous_60", phase_deg=60.0),
        LimbScenario("crescent_120", phase_deg=120.0),
        LimbScenario("small_r15", radius_px=15.0, center_px=(420.6, 610.2), phase_deg=30.0),
        LimbScenario("border_cut", center_px=(930.4, 500.2), phase_deg=30.0, sun_azimuth_deg=0.0),
        LimbScenario("textured_oblate_corner", body="Jupiter", radius_px=110.0, center_px=(150.2, 160.7), phase_deg=40.0,
                     sun_azimuth_deg=225.0, euler_deg=(70.0, 20.0, 30.0),
                     surface=SurfaceConfig(albedo=0.5, texture_amplitude=0.35, texture_seed=3)),
        LimbScenario("low_snr", radius_px=150.0, center_px=(500.5, 530.3), phase_deg=30.0, peak_e=250.0),
        LimbScenario("stars_hot_pixels", radius_px=150.0, center_px=(480.2, 520.9), phase_deg=30.0, n_stars=40,
                     hot_pixel_fraction=2e-3),
    )
}


def _camera(s: LimbScenario) -> Camera:
    c = (s.size - 1) / 2.0
    return Camera(s.focal_px, s.focal_px, c, c, s.size, s.size)


def range_for_radius(radius_m: float, radius_px: float, focal_px: float, *, small_angle: bool = False) -> float:
    """Range (m) at which a sphere of radius ``radius_m`` on the optical axis has image radius ``radius_px``
    on a focal length of ``focal_px``: ρ = R / sin θ with θ = atan(r_px / f) (exact on axis), or with
    ``small_angle`` θ = r_px / f (the rule of :func:`pose`, ≈ 1 + θ²/3 relatively too far)."""
    theta = radius_px / focal_px if small_angle else np.arctan(radius_px / focal_px)
    return radius_m / np.sin(theta)


def pose(s: LimbScenario, camera: Camera, body: Body, center_px=None, range_scale: float = 1.0) -> F64:
    """Body centre (camera frame, m) that projects to ``center_px`` with apparent radius ≈ ``radius_px``
    (largest semi-axis, small-angle :func:`range_for_radius`)."""
    uv = np.asarray(s.center_px if center_px is None else center_px, dtype=np.float64)
    rho = range_for_radius(max(body.radii_m), s.radius_px, s.focal_px, small_angle=True) * range_scale
    return rho * camera.pixel_to_ray(uv[None])[0]


def sun_direction(r_cam_m: F64, phase_deg: float, sun_azimuth_deg: float) -> F64:
    """Unit body → Sun vector (camera frame) at phase angle ``phase_deg`` from the body → camera direction,
    tilted towards image azimuth ``sun_azimuth_deg`` (0: +u, 90: +v) so that that side of the limb is lit.

    ``r_cam_m`` (3,), m, is the body centre in the camera frame."""
    los = r_cam_m / np.linalg.norm(r_cam_m)
    az = np.radians(sun_azimuth_deg)
    perp = np.array([np.cos(az), np.sin(az), 0.0])
    perp -= (perp @ los) * los
    perp /= np.linalg.norm(perp)
    a = np.radians(phase_deg)
    return np.cos(a) * (-los) + np.sin(a) * perp


def signal(scene_or_s, camera: Camera, body: Body, R: F64, r_cam_m: F64, sun: F64, *, exposure_s: float,
           qe: float, stars_dir_cam=None, stars_mag=None) -> F64:
    """Noise-free expected electrons (H, W) of a scenario at pose ``r_cam_m`` (unit step for ``du_circle``)."""
    s = scene_or_s
    if s.unit_step_noise_var is not None:
        return render_coverage(camera, body, R, r_cam_m, optics=s.optics)
    img, _ = render_signal(camera, body, R, r_cam_m, sun, AU_M, surface=s.surface, optics=s.optics,
                           exposure_s=exposure_s, quantum_efficiency=qe, stars_dir_cam=stars_dir_cam, stars_mag=stars_mag)
    return img


def build(s: LimbScenario | str) -> Scene:
    """Build a scenario: camera, pose, Sun, sensor exposure for ``peak_e``, stars, noise-free signal, truth."""
    s = SCENARIOS[s] if isinstance(s, str) else s
    camera = _camera(s)
    body = get_body(s.body) if s.radii_m is None else body_from_radii(s.radii_m)
    R = Rotation.from_euler("xyz", s.euler_deg, degrees=True).as_matrix()
    r = pose(s, camera, body)
    sun = sun_direction(r, s.phase_deg, s.sun_azimuth_deg)
    sensor = SensorConfig(read_noise_e=s.read_noise_e, hot_pixel_fraction=s.hot_pixel_fraction, hot_pixel_e=4.0 * s.peak_e)
    stars_dir = stars_mag = None
    if s.unit_step_noise_var is None:
        unit = signal(s, camera, body, R, r, sun, exposure_s=1.0, qe=sensor.quantum_efficiency)
        exposure = s.peak_e / float(unit.max())
        sensor = replace(sensor, exposure_s=exposure)
        if s.n_stars:
            rng = np.random.default_rng(12345)
            uv = rng.uniform(10, s.size - 10, size=(s.n_stars, 2))
            stars_dir = camera.pixel_to_ray(uv)
            # peak ≈ 0.3–3 × the body's peak for a Gaussian PSF: flux = peak · 2πσ²
            flux_e = s.peak_e * rng.uniform(0.3, 3.0, s.n_stars) * 2 * np.pi * s.optics.effective_star_sigma_px**2
            per_mag0 = float(star_photon_flux(0.0)) * s.optics.aperture_area_m2 * s.optics.transmission
            stars_mag = -2.5 * np.log10(flux_e / (per_mag0 * sensor.quantum_efficiency * exposure))
    sig = signal(s, camera, body, R, r, sun, exposure_s=sensor.exposure_s, qe=sensor.quantum_efficiency,
                 stars_dir_cam=stars_dir, stars_mag=stars_mag)
    truth = limb_truth(camera, body.radii_m, R, r)
    return Scene(s, camera, body, R, r, sun, sensor, sig, truth, stars_dir, stars_mag)


def reference_signal(sc: Scene, factor: int) -> F64:
    """Noise-free electrons of ``sc`` rendered a second way, free of the pixel response of ``opnav.sim.psf`` (eq. 6′'s
    linear cells) and of the renderer's pixel tiers: unblurred on a grid ``factor``× finer (``limb_supersample`` 4
    there) over the body's box, blurred there by the Gaussian PSF, binned back to pixels — the frames the limb-profile
    fit's floor is calibrated on (``scripts/calibrate_offset_model.py --floor-reference``).  At 8× the fit's offsets
    agree with a 16× grid's within 5e-4 px; at 4× they do not.  Bodies without stars only."""
    cam, sigma = sc.camera, sc.scenario.optics.psf_sigma_px
    c = np.asarray(sc.truth.center_px, dtype=np.float64)
    reach = float(sc.scenario.radius_px) * 1.2 + 6.0 * sigma + 10.0
    u0, v0 = max(int(c[0] - reach), 0), max(int(c[1] - reach), 0)
    u1, v1 = min(int(c[0] + reach) + 1, cam.width), min(int(c[1] + reach) + 1, cam.height)
    fine = Camera(cam.fx * factor, cam.fy * factor, (cam.cx - u0 + 0.5) * factor - 0.5, (cam.cy - v0 + 0.5) * factor - 0.5,
                  (u1 - u0) * factor, (v1 - v0) * factor)
    hi, _ = render_signal(fine, sc.body, sc.R_cam_from_body, sc.r_cam_m, sc.sun_dir_cam, AU_M, surface=sc.scenario.surface,
                          optics=replace(sc.scenario.optics, psf_sigma_px=0.0, limb_supersample=4, supersample=1),
                          exposure_s=sc.sensor.exposure_s, quantum_efficiency=sc.sensor.quantum_efficiency)
    k = 2 * int(np.ceil(6.0 * sigma * factor)) + 1
    hi = cv2.GaussianBlur(hi, (k, k), sigma * factor, borderType=cv2.BORDER_CONSTANT)
    out = np.zeros((cam.height, cam.width))
    out[v0:v1, u0:u1] = hi.reshape(v1 - v0, factor, u1 - u0, factor).sum(axis=(1, 3))
    return out


def noisy_image(scene: Scene, seed: int) -> F64 | NDArray[np.uint16]:
    """One noisy realisation: the sensor model (uint16 DN) or, for ``du_circle``, unit step + N(0, var)."""
    rng = np.random.default_rng(seed)
    s = scene.scenario
    if s.unit_step_noise_var is not None:
        return scene.signal_e + rng.normal(0.0, np.sqrt(s.unit_step_noise_var), scene.signal_e.shape)
    return apply_sensor(scene.signal_e, scene.sensor, rng)
