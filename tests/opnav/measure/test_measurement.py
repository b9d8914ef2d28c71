"""Measurement assembly: LOS / apparent radius / range / centre from the horizon solve and the cone fits."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from limb_fixtures import CAMERA, limb, mean_chi2_bounds, perturb, rotation

from opnav.measure.apparent_size import apparent_size_from_ellipse, fit_circular_cone, naive_from_ellipse, range_from_apparent_radius
from opnav.limb import LimbPoints
from opnav.measure.horizon import HorizonOptions, PointNoise
from opnav.measure.limb_noise import EdgeNoiseModel, edge_noise_dn, edge_sigma_px, persistent_point_covariance
from opnav.measure.measurement import Measurement, measure_limb, measure_limb_points
from opnav.failure import Failure, FailureCode

CLEAN = HorizonOptions(ransac_iterations=0, inlier_sigma=np.inf)
MOON = (1737.4e3,) * 3
TRIAXIAL = (2000e3, 1500e3, 1000e3)


def test_failure_is_falsy_nan_and_json_ready():
    m = Measurement.failure(5, "du", Failure(FailureCode.NO_BODY, "nothing above threshold"), n_points=3)
    assert not m and m.status == "no_body" and m.n_points == 3
    assert np.all(np.isnan(m.position_cam_m)) and np.isnan(m.range_m)
    d = json.loads(json.dumps(m.to_dict()))
    assert d["reason"] == "nothing above threshold" and len(d["los_cov"]) == 3
    with pytest.raises(ValueError, match="needs an opnav.failure.Failure"):
        Measurement.failure(5, "du", "no_body")


def test_noise_free_measurement_matches_analytic_truth():
    R = rotation([30, 40, 10])
    r = np.array([2e6, 1.5e6, 1.2e7])
    truth, uv, _ = limb(TRIAXIAL, R, r)
    m = measure_limb(7, "analytic", CAMERA, uv, noise=PointNoise(sigma_px=0.1), radii_m=TRIAXIAL, R_cam_from_body=R,
                     options=CLEAN)
    assert m and m.t_ns == 7 and m.method == "analytic" and m.n_points == len(uv) and m.n_rejected == 0
    assert np.allclose(m.center_px, truth.center_px, atol=1e-7, rtol=0)
    assert m.apparent_radius_rad == pytest.approx(truth.apparent_radius_rad, rel=1e-9)
    assert m.range_m == pytest.approx(np.linalg.norm(r), rel=1e-10)
    assert np.allclose(m.los_cam, r / np.linalg.norm(r), atol=1e-12)
    assert np.allclose(m.los_cov @ m.los_cam, 0.0, atol=1e-18)  # rank 2: tangent plane only
    assert np.linalg.matrix_rank(m.los_cov, tol=1e-6 * np.abs(m.los_cov).max()) == 2
    assert m.range_sigma_m**2 == pytest.approx(m.los_cam @ m.position_cov_cam_m2 @ m.los_cam)


def test_reported_sigmas_match_monte_carlo_scatter():
    R = rotation([10, -30, 50])
    r = np.array([-1.2e6, 0.8e6, 1.3e7])
    truth, uv, normal = limb(TRIAXIAL, R, r, n=300)
    rng = np.random.default_rng(9)
    los_true = r / np.linalg.norm(r)
    out = []
    for _ in range(150):
        m = measure_limb(0, "mc", CAMERA, perturb(uv, normal, 0.15, rng), noise=PointNoise(sigma_px=0.15),
                         radii_m=TRIAXIAL, R_cam_from_body=R, options=CLEAN)
        los_err = m.los_cam - los_true
        out.append(
            (
                m.range_m - np.linalg.norm(r),
                m.apparent_radius_rad - truth.apparent_radius_rad,
                *(m.center_px - truth.center_px),
                los_err @ np.linalg.pinv(m.los_cov, rcond=1e-9, hermitian=True) @ los_err,
            )
        )
        last = m
    out = np.array(out)
    scatter = np.std(out[:, :4], axis=0, ddof=1)
    reported = [last.range_sigma_m, last.apparent_radius_sigma_rad, *np.sqrt(np.diag(last.center_cov_px2))]
    assert np.allclose(scatter, reported, rtol=0.2), (scatter, reported)
    lo, hi = mean_chi2_bounds(2, len(out))  # LOS NEES is χ²(2): the covariance has rank 2
    assert lo < out[:, 4].mean() < hi


def test_circular_cone_without_shape_gives_los_and_radius_with_honest_sigmas():
    r = np.array([2.5e6, -1.5e6, 1.4e7])
    truth, uv, normal = limb(MOON, np.eye(3), r, arc=(0.5, 0.5 + np.radians(160)), n=300)
    clean = fit_circular_cone(CAMERA, uv, noise=PointNoise(sigma_px=0.1), options=CLEAN)
    los_true = r / np.linalg.norm(r)
    assert np.allclose(clean.los_cam, los_true, atol=1e-12)
    assert clean.radius_rad == pytest.approx(np.arcsin(MOON[0] / np.linalg.norm(r)), rel=1e-10)
    rng = np.random.default_rng(2)
    e1 = np.cross(los_true, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(los_true, e1)
    errs = []
    for _ in range(150):
        s = fit_circular_cone(CAMERA, perturb(uv, normal, 0.1, rng), noise=PointNoise(sigma_px=0.1), options=CLEAN)
        errs.append((s.los_cam @ e1, s.los_cam @ e2, s.radius_rad - clean.radius_rad))
    errs = np.array(errs)
    B = np.array([e1, e2])
    reported = np.r_[np.sqrt(np.diag(B @ s.los_cov @ B.T)), s.radius_sigma_rad]
    assert np.allclose(np.std(errs, axis=0, ddof=1), reported, rtol=0.2)
    m = measure_limb(0, "cone", CAMERA, uv, noise=PointNoise(sigma_px=0.1), options=CLEAN)
    assert m and np.isnan(m.range_m) and np.all(np.isnan(m.position_cam_m))
    assert np.allclose(m.center_px, truth.center_px, atol=1e-7)


def test_range_from_apparent_radius_agrees_with_mortari_eq_41():
    radius, D, sigma_r_px = 1737.5e3, 5.0e7, 0.05
    f_over_d = CAMERA.fx
    r_px = f_over_d * radius / np.sqrt(D**2 - radius**2)  # Mortari eq. 39
    theta = np.arctan(r_px / f_over_d)
    sigma_theta = sigma_r_px / f_over_d * np.cos(theta) ** 2
    rng, sigma = range_from_apparent_radius(radius, theta, sigma_theta)
    assert rng == pytest.approx(D, rel=1e-12)
    assert sigma == pytest.approx((D**2 - radius**2) ** 1.5 / (f_over_d * D * radius) * sigma_r_px, rel=1e-9)  # eq. 41
    with pytest.raises(ValueError, match="radius_m"):
        range_from_apparent_radius(0.0, theta, sigma_theta)


def test_conic_cone_is_unbiased_where_the_naive_ellipse_centre_is_not():
    r = np.array([5.0e6, 3.0e6, 1.2e7])  # large, far off axis
    truth = limb(MOON, np.eye(3), r)[0]
    los_true = r / np.linalg.norm(r)
    cone = apparent_size_from_ellipse(CAMERA, truth.ellipse, cov5=np.diag([0.01, 0.01, 0.01, 0.01, 1e-6]))
    assert np.allclose(cone.los_cam, los_true, atol=1e-9)
    assert cone.radius_rad == pytest.approx(np.arcsin(MOON[0] / np.linalg.norm(r)), rel=1e-8)
    assert np.all(np.isfinite(cone.los_cov)) and cone.radius_sigma_rad > 0
    naive = naive_from_ellipse(CAMERA, truth.ellipse, MOON[0])
    los_bias_px = np.arccos(np.clip(naive.los_cam @ los_true, -1, 1)) / CAMERA.ifov_rad
    assert los_bias_px > 5.0  # ellipse centre ≠ projected centre under perspective
    assert abs(naive.range_m / np.linalg.norm(r) - 1) > 1e-3


def test_measure_limb_points_uses_the_edge_noise_model():
    R = rotation([5, 5, 5])
    r = np.array([0.4e6, 0.2e6, 1.1e7])
    truth, uv, normal = limb(TRIAXIAL, R, r, n=300)
    rng = np.random.default_rng(1)
    step = rng.uniform(300.0, 3000.0, len(uv))
    blur = np.full(len(uv), 0.9)
    model = EdgeNoiseModel(efficiency=2.0)
    sigma = edge_sigma_px(20.0, step, blur, model=model)
    errs, covs = [], []
    for _ in range(100):
        pts = LimbPoints(perturb(uv, normal, sigma, rng), uv, normal, step, blur, "synthetic")
        m = measure_limb_points(0, CAMERA, pts, noise_dn=20.0, radii_m=TRIAXIAL, R_cam_from_body=R, noise_model=model)
        errs.append(m.position_cam_m - r)
        covs.append(m.position_cov_cam_m2)
    errs = np.array(errs)
    nees = np.einsum("ni,nij,nj->n", errs, np.linalg.inv(np.array(covs)), errs).mean()
    lo, hi = mean_chi2_bounds(3, len(errs))
    assert lo < nees < hi
    assert m.method == "synthetic" and 0.5 < m.nis < 1.5
    empty = LimbPoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), "du")
    assert not measure_limb_points(0, CAMERA, empty, noise_dn=1.0, radii_m=TRIAXIAL)


def test_the_persistent_patterns_share_is_what_its_errors_move_the_solve_by():
    """Marking part of the pattern persistent leaves the frame's covariance as it was and adds its share P (eq. H6) to
    ``offset_cov_px2``: errors drawn from that part alone (correlated along the limb, eq. N3) move the solved position
    with covariance S P Sᵀ, and the covariance minus S·offset_cov·Sᵀ (the filter's white part) stays positive.  A
    persistent floor adds only what the share lacks, to both."""
    R = rotation([5, 5, 5])
    r = np.array([0.4e6, 0.2e6, 1.1e7])
    _, uv, normal = limb(TRIAXIAL, R, r, n=200)
    pts = LimbPoints(uv, uv, normal, np.full(len(uv), 2000.0), np.full(len(uv), 0.9), "synthetic")
    plain = EdgeNoiseModel(efficiency=2.0, bias_sigma_px=0.03, harmonic_sigma_px=0.04, pattern_sigma_px=0.08,
                           pattern_correlation_amplitude=0.9, pattern_correlation_length_px=40.0)
    model = replace(plain, persistent_pattern_sigma_px=0.07)
    a, b = (measure_limb_points(0, CAMERA, pts, noise_dn=20.0, radii_m=TRIAXIAL, R_cam_from_body=R, noise_model=m)
            for m in (plain, model))
    np.testing.assert_array_equal(a.position_cov_cam_m2, b.position_cov_cam_m2)
    np.testing.assert_allclose(a.offset_cov_px2, np.diag([0.03, 0.04, 0.04]) ** 2)
    P = b.offset_cov_px2 - a.offset_cov_px2
    np.testing.assert_allclose(b.offset_sigma_px, np.sqrt(np.diag(b.offset_cov_px2)))
    assert np.linalg.eigvalsh(P).min() > 0 and np.sqrt(np.diag(P)).max() > 0.005, P
    S = b.position_bias_sensitivity_m_per_px
    white = b.position_cov_cam_m2 - S @ b.offset_cov_px2 @ S.T
    assert np.linalg.eigvalsh(0.5 * (white + white.T)).min() > -1e-9 * np.linalg.eigvalsh(b.position_cov_cam_m2).max()
    C = persistent_point_covariance(uv, np.ones(len(uv)), model=model).toarray()
    L = np.linalg.cholesky(C + 1e-12 * np.eye(len(uv)))
    rng = np.random.default_rng(4)
    moved = []
    for _ in range(300):
        e = L @ rng.standard_normal(len(uv))
        shifted = LimbPoints(uv + e[:, None] * normal, uv + e[:, None] * normal, normal, pts.step_dn, pts.blur_px, "synthetic")
        moved.append(measure_limb_points(0, CAMERA, shifted, noise_dn=20.0, radii_m=TRIAXIAL, R_cam_from_body=R,
                                         noise_model=model).position_cam_m - b.position_cam_m)
    Winv = np.linalg.inv(np.linalg.cholesky(S @ P @ S.T))
    ratio = np.linalg.eigvalsh(Winv @ np.cov(np.array(moved).T) @ Winv.T)
    assert 0.7 < ratio.min() and ratio.max() < 1.4, ratio
    floor = replace(model, persistent_offset_sigma_px=(0.05, 0.005))  # above the share in b₀, below it in b₁, b₂
    c = measure_limb_points(0, CAMERA, pts, noise_dn=20.0, radii_m=TRIAXIAL, R_cam_from_body=R, noise_model=floor)
    rest = np.maximum(np.array([0.05, 0.005, 0.005]) ** 2 - np.diag(P), 0.0)
    assert rest[0] > 0 and not rest[1:].any()
    np.testing.assert_allclose(c.offset_cov_px2, b.offset_cov_px2 + np.diag(rest), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(c.position_cov_cam_m2, b.position_cov_cam_m2 + S @ np.diag(rest) @ S.T, rtol=1e-9)
    with pytest.raises(ValueError, match="persistent_pattern_sigma_px"):
        EdgeNoiseModel(pattern_sigma_px=0.01, persistent_pattern_sigma_px=0.02)
    with pytest.raises(ValueError, match="persistent_offset_sigma_px"):
        EdgeNoiseModel(persistent_offset_sigma_px=(-0.1, 0.0))


def _render_triaxial_tiff(path):
    """A 384² frame of a rotated triaxial body (radius ≈ 110 px) and its truth."""
    import tifffile
    from scipy.spatial.transform import Rotation

    from opnav.bodies import body_from_radii
    from opnav.camera import Camera
    from opnav.sim.render import AU_M, OpticsConfig, SurfaceConfig, render_signal
    from opnav.sim.sensor import SensorConfig, apply_sensor

    cam = Camera.from_fov(np.radians(12.0), 384)
    body = body_from_radii(TRIAXIAL)
    rot = Rotation.from_euler("xyz", [35, -50, 20], degrees=True)
    r = np.array([0.3e6, -0.2e6, 2.2e7])
    to_cam = -r / np.linalg.norm(r)
    sun = np.cos(0.5) * to_cam + np.sin(0.5) * np.array([1.0, 0.0, 0.0])
    sun /= np.linalg.norm(sun)
    signal, _ = render_signal(cam, body, rot.as_matrix(), r, sun, AU_M, surface=SurfaceConfig(), optics=OpticsConfig(),
                              exposure_s=1e-6, quantum_efficiency=0.6)
    scale = 4800.0 / signal.max()
    image = apply_sensor(signal * scale, SensorConfig(exposure_s=1e-6 * scale), np.random.default_rng(3))
    tifffile.imwrite(path, image)
    return cam, rot, r, sun


def test_opnav_measure_cli_reports_horizon_position_with_covariance(tmp_path, capsys):
    from replay.cli import main

    path = tmp_path / "frame.tif"
    cam, rot, r, sun = _render_triaxial_tiff(path)
    base = [str(path), "--fx", str(cam.fx), "--fy", str(cam.fy), "--cx", str(cam.cx), "--cy", str(cam.cy),
            "--sun-dir", *map(str, sun), "--body-radii", *map(str, TRIAXIAL), "--json"]

    def run(extra):
        code = main(["measure", *base, *extra])
        return code, json.loads(capsys.readouterr().out)

    code, out = run(["--body-quat", *map(str, rot.as_quat())])
    assert code == 0 and out["horizon_status"] == "ok"
    for key in ("position_cam_m", "position_cov_cam_m2", "los_cov", "apparent_radius_sigma_rad", "range_m", "conic_position_cam_m"):
        assert out[key] is not None, key
    err = np.asarray(out["position_cam_m"]) - r
    P = np.asarray(out["position_cov_cam_m2"])
    assert err @ np.linalg.solve(P, err) < 16.27  # χ²(3) 99.9%
    assert abs(out["range_m"] / np.linalg.norm(r) - 1) < 2e-3
    los = np.asarray(out["position_cam_m"]) / out["range_m"]
    assert np.allclose(np.asarray(out["los_cov"]) @ los, 0.0, atol=1e-15)
    # the orientation matters: the same frame with the identity orientation is far off, so none is refused
    code, wrong = run(["--body-quat", "0", "0", "0", "1"])
    assert code == 0 and np.linalg.norm(np.asarray(wrong["position_cam_m"]) - r) > 20 * np.linalg.norm(err)
    assert main(["measure", *base]) == 2
    assert "is not a sphere" in capsys.readouterr().err
    assert main(["measure", *base, "--body-quat", "0", "0", "0", "2"]) == 2
    assert "not unit" in capsys.readouterr().err
    assert main(["measure", *base, "--body-quat", "0", "0", "0", "1", "--body-rotation", *["1", "0", "0", "0", "1", "0", "0", "0", "1"]]) == 2
    assert "not both" in capsys.readouterr().err


def test_pixel_level_points_and_non_edges_in_limb_points():
    R = rotation([5, 5, 5])
    r = np.array([0.4e6, 0.2e6, 1.1e7])
    truth, uv, normal = limb(TRIAXIAL, R, r, n=300)
    step = np.full(len(uv), 1000.0)
    model = EdgeNoiseModel(bias_sigma_px=0.0, harmonic_sigma_px=0.0)
    sub = LimbPoints(uv, uv, normal, step, np.full(len(uv), 0.9), "du")
    pix = LimbPoints(uv, uv, normal, step, np.full(len(uv), np.nan), "canny")
    m_sub = measure_limb_points(0, CAMERA, sub, noise_dn=5.0, radii_m=TRIAXIAL, R_cam_from_body=R, noise_model=model, options=CLEAN)
    m_pix = measure_limb_points(0, CAMERA, pix, noise_dn=5.0, radii_m=TRIAXIAL, R_cam_from_body=R, noise_model=model, options=CLEAN)
    sigma_sub = float(edge_sigma_px(5.0, 1000.0, 0.9, model=model))
    sigma_pix = float(np.sqrt(edge_sigma_px(5.0, 1000.0, 0.0, model=model) ** 2 + 1.0 / 12.0))
    ratio = np.sqrt(m_pix.position_cov_cam_m2[2, 2] / m_sub.position_cov_cam_m2[2, 2])
    assert ratio == pytest.approx(sigma_pix / sigma_sub, rel=1e-6)  # quantisation variance 1/12 px² added
    bad = step.copy()
    bad[:7] = -50.0  # dark-to-bright: not a limb edge
    m_bad = measure_limb_points(0, CAMERA, LimbPoints(uv, uv, normal, bad, sub.blur_px, "du"), noise_dn=5.0,
                                radii_m=TRIAXIAL, R_cam_from_body=R, noise_model=model, options=CLEAN)
    assert m_bad.n_points == len(uv) and m_bad.n_rejected == 7 and not m_bad.inliers[:7].any()


def _wide_frame_nees(radius_px: float, phase_deg: float, seed: int) -> float:
    """Position NEES (3 dof) of replay's measurement model on one rendered Mars-like wide-field frame (textured
    lunar-Lambert, PSF σ 1 px, hot pixels), against the analytic truth of the rendered pose."""
    from opnav.limb import extract, ExtractionConfig
    from opnav.measure.limb_noise import DU_ZERNIKE5_WIDE
    from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
    from opnav.sim.render import OpticsConfig, SurfaceConfig

    rng = np.random.default_rng(seed)
    scene = build(LimbScenario(
        f"wide_r{radius_px:g}", focal_px=3500.0, radius_px=radius_px, center_px=tuple(rng.uniform(380, 640, 2)),
        phase_deg=phase_deg, sun_azimuth_deg=float(rng.uniform(0, 360)), body="Mars",
        surface=SurfaceConfig(albedo=0.17, texture_amplitude=0.2, texture_seed=int(rng.integers(1000))),
        optics=OpticsConfig(aperture_diameter_m=0.005, psf_sigma_px=1.0, limb_supersample=4),
        peak_e=20000.0, read_noise_e=8.0, hot_pixel_fraction=2e-5,
    ))  # fmt: skip
    ext = extract(noisy_image(scene, seed), scene.camera, ExtractionConfig(method="du"), sun_dir_cam=scene.sun_dir_cam,
                  body=scene.body, R_cam_from_body=scene.R_cam_from_body)  # fmt: skip
    sky = max(ext.segmentation.background_dn - scene.sensor.bias_dn, 0.0)
    m = measure_limb_points(0, scene.camera, ext.limb_points, noise_dn=ext.noise_dn, radii_m=scene.body.radii_m,
                            R_cam_from_body=scene.R_cam_from_body, noise_model=DU_ZERNIKE5_WIDE,
                            gain_e_per_dn=scene.sensor.gain_e_per_dn, background_dn=sky)  # fmt: skip
    e = m.position_cam_m - scene.r_cam_m  # truth: the rendered pose, not the algorithm
    return float(e @ np.linalg.solve(m.position_cov_cam_m2, e))


@pytest.mark.parametrize("radius_px", [40.0, 150.0])
def test_wide_model_sigma_matches_rendered_scatter(radius_px):
    # seeds disjoint from the calibration's (scripts/calibrate_limb_offsets.py uses 100·R + seed + phase)
    nees = [_wide_frame_nees(radius_px, phase, 7 * int(radius_px) + s + int(phase)) for phase in (35.0, 60.0) for s in range(4)]
    ratio = np.sqrt(np.mean(nees) / 3.0)  # actual scatter / reported σ
    assert 0.75 < ratio < 1.25, (ratio, nees)


def _narrow_scene(phase_deg: float):
    """A rendered smooth lunar-Lambert Moon of 250 px radius (f = 5852 px, PSF σ 0.8 px, 1024², peak 4800 e⁻):
    the photometric state of ``DU_ZERNIKE5`` at a pose and phase that are not among its calibration scenes."""
    from opnav.sim.limb_scenarios import LimbScenario, build

    return build(LimbScenario(f"narrow_{phase_deg:g}", focal_px=5852.0, radius_px=250.0, center_px=(530.3, 470.8),
                              phase_deg=phase_deg, sun_azimuth_deg=200.0, peak_e=4800.0))


def _extract(scene, image):
    from opnav.limb import extract, ExtractionConfig

    return extract(image, scene.camera, ExtractionConfig(), sun_dir_cam=scene.sun_dir_cam, body=scene.body,
                   R_cam_from_body=scene.R_cam_from_body)


@pytest.mark.parametrize("phase_deg", [20.0, 100.0])
def test_calibrated_noise_correlation_matches_rendered_seed_scatter(phase_deg):
    """The per-point noise of the du extraction (offset minus the noise-free frame's offset at the same edge
    pixel; points beyond 4 σ left out, as the solve's residual test does) summed along the limb with the b₀
    and cos(φ − ψ) modes: its seed-to-seed std over 240 seeds (±5 % sampling error; over 60 the sums' heavy tail, a
    few seeds 3–4 MADs out, swung it by 30 % when the renderer's PSF changed) matches √(mᵀ C m) of eq. N1–N3 (κ and
    the noise correlation of DU_ZERNIKE5, calibrated on other scenes) within 20 % (measured 1.09 / 1.08 at 20°,
    1.00 / 0.99 at 100°);
    treating the points as independent under-predicts it by ≥ 1.8×."""
    from dataclasses import replace

    from scipy.spatial import cKDTree

    from opnav.limb.ellipse_fit import sampson_distance
    from opnav.measure.horizon import harmonic_basis, offset_modes
    from opnav.measure.limb_noise import DU_ZERNIKE5, LimbIllumination, limb_point_correlation
    from opnav.sim.limb_scenarios import noisy_image
    from opnav.sim.sensor import apply_sensor

    scene = _narrow_scene(phase_deg)
    noise_only = replace(DU_ZERNIKE5, pattern_sigma_px=0.0, pattern_correlation_amplitude=0.0)
    quiet = apply_sensor(scene.signal_e, replace(scene.sensor, shot_noise=False, read_noise_e=0.0), np.random.default_rng(0))
    ref = _extract(scene, quiet).limb_points
    ref_off = sampson_distance(scene.truth.conic, ref.uv_ideal_px)
    psi = LimbIllumination.from_directions(scene.sun_dir_cam, scene.r_cam_m, scene.camera.fx, scene.camera.fy).sun_azimuth_rad
    sums, model, indep = [], [], []
    for seed in range(240):
        ext = _extract(scene, noisy_image(scene, 100 + seed))
        lp = ext.limb_points
        d, j = cKDTree(ref.uv_px).query(lp.uv_px)
        noise = sampson_distance(scene.truth.conic, lp.uv_ideal_px) - ref_off[j]  # truth: the exact limb conic
        sky = ext.segmentation.background_dn - scene.sensor.bias_dn
        sigma = edge_sigma_px(edge_noise_dn(ext.noise_dn, sky + 0.5 * lp.step_dn, scene.sensor.gain_e_per_dn),
                              lp.step_dn, lp.blur_px, model=noise_only)
        ok = (d < 0.7) & (np.abs(noise) < 4.0 * sigma)
        C = limb_point_correlation(lp.uv_px[ok], sigma[ok], model=noise_only)
        modes = offset_modes(lp.normal[ok], int(ok.sum()), harmonic_basis(psi))[:, :2]
        m = modes * sigma[ok, None]
        sums.append(noise[ok] @ modes)
        model.append(np.sqrt(np.einsum("nk,nk->k", m, C @ m)))
        indep.append(np.sqrt(np.sum(m * m, axis=0)))
    ratio = np.std(sums, axis=0, ddof=1) / np.mean(model, axis=0)
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio
    assert np.all(np.std(sums, axis=0, ddof=1) / np.mean(indep, axis=0) > 1.8)


def test_sun_aligned_offset_harmonic_grows_with_phase_as_the_model_says():
    """On noise-free rendered frames at 20° and 100° (held out: other pose, Sun azimuth and phases than the
    calibration scenes) the least-squares limb-offset harmonic towards the Sun grows with the phase, is
    within 3× of the model's σ₁(α) at both, and the one across the Sun stays below 0.1 of it; the
    measurement carries the model's covariance in its decorrelated basis."""
    from dataclasses import replace

    from opnav.limb.ellipse_fit import sampson_distance
    from opnav.measure.horizon import harmonic_basis, offset_modes
    from opnav.measure.limb_noise import DU_ZERNIKE5, LimbIllumination
    from opnav.measure.measurement import extraction_illumination, measure_extraction
    from opnav.sim.sensor import apply_sensor

    b1 = {}
    for phase in (20.0, 100.0):
        scene = _narrow_scene(phase)
        quiet = apply_sensor(scene.signal_e, replace(scene.sensor, shot_noise=False, read_noise_e=0.0), np.random.default_rng(0))
        ext = _extract(scene, quiet)
        lp = ext.limb_points
        theta = float(np.arcsin(scene.body.mean_radius_m / np.linalg.norm(scene.r_cam_m)))
        lit = LimbIllumination.from_directions(scene.sun_dir_cam, scene.r_cam_m, scene.camera.fx, scene.camera.fy, theta)
        modes = offset_modes(lp.normal, len(lp.normal), harmonic_basis(lit.sun_azimuth_rad))
        b = np.linalg.lstsq(modes, sampson_distance(scene.truth.conic, lp.uv_ideal_px), rcond=None)[0]
        s0, s1, _ = DU_ZERNIKE5.offset_sigmas(lit.phase_rad, lit.angular_radius_rad)
        assert 1 / 3 < abs(b[1]) / s1 < 3 and 1 / 3 < abs(b[0]) / s0 < 3, (phase, b, s0, s1)
        assert abs(b[2]) < 0.1 * abs(b[1])
        b1[phase] = (abs(b[1]), s1)
        meas = measure_extraction(0, scene.camera, ext, image=quiet, radii_m=scene.body.radii_m,
                                  R_cam_from_body=scene.R_cam_from_body, noise_model=DU_ZERNIKE5,
                                  gain_e_per_dn=scene.sensor.gain_e_per_dn, sun_dir_cam=scene.sun_dir_cam)
        B = meas.offset_basis
        used = extraction_illumination(scene.camera, ext, scene.sun_dir_cam)  # α, ψ, θ at the extraction's conic
        assert used.angular_radius_rad == pytest.approx(theta, rel=1e-3)
        M = harmonic_basis(used.sun_azimuth_rad)
        assert np.allclose(B @ np.diag(meas.offset_sigma_px**2) @ B.T, M @ DU_ZERNIKE5.offset_covariance(
            used.phase_rad, used.angular_radius_rad) @ M.T, atol=1e-10)
    assert b1[100.0][0] > 1.3 * b1[20.0][0] and b1[100.0][1] > 1.3 * b1[20.0][1]

