"""Measurement models: Jacobians vs finite differences, apparent size vs exact limb geometry,
the attitude-error inflation vs simulated attitude errors, and unusable measurements."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filter.init import position_fix
from filter.models import (
    GeometryError,
    ModelKind,
    ViewGeometry,
    apparent_radius,
    measurement_jacobian,
    model_from_position_jacobian,
    predict_measurement,
    shape_free_bias_jacobian,
    tangent_basis,
    to_model_measurement,
    white_position_covariance,
    with_bias_states,
)
from dataclasses import replace
from filter.synthetic import noisy_measurement, pointing_quaternion
from opnav.bodies import get_body
from opnav.camera import Camera
from opnav.geometry import limb_truth
from opnav.measure.horizon import PointNoise
from opnav.measure.measurement import Measurement, measure_limb
from opnav.failure import Failure, FailureCode

MARS = get_body("Mars")
CAM = Camera.from_fov(np.radians(20.0), 1024)
R_BI = Rotation.from_euler("zyx", [40.0, 25.0, -10.0], degrees=True).as_matrix()


def _view(r, offset_deg=(3.0, -2.0)):
    """Camera pointed near the body from inertial position r, body centre off the boresight."""
    off = Rotation.from_euler("xy", offset_deg, degrees=True)
    q = pointing_quaternion(r, offset=off)
    R_ci = Rotation.from_quat(q).inv().as_matrix()
    geom = ViewGeometry(R_ci, CAM, np.asarray(MARS.radii_m), R_BI)
    truth = limb_truth(CAM, MARS.radii_m, R_ci @ R_BI.T, R_ci @ -r)
    meas = noisy_measurement(0, CAM, truth, np.random.default_rng(3), centroid_sigma_px=0.1, radius_sigma_px=0.1)
    return geom, truth, meas


POSITIONS = [np.array([3.0e7, -2.0e7, 1.0e7]), np.array([-6.0e6, 4.0e6, 9.0e6])]


@pytest.mark.parametrize("r", POSITIONS, ids=["far", "near"])
def test_apparent_radius_equals_exact_limb_cone(r):
    geom, truth, _ = _view(r)
    alpha, _ = apparent_radius(r, geom)
    assert alpha == pytest.approx(truth.apparent_radius_rad, rel=1e-12)
    sphere = ViewGeometry(geom.R_cam_from_inertial, CAM, np.asarray(MARS.radii_m), None)
    assert apparent_radius(r, sphere)[0] == pytest.approx(np.arcsin(MARS.mean_radius_m / np.linalg.norm(r)), rel=1e-12)


@pytest.mark.parametrize("kind", list(ModelKind))
@pytest.mark.parametrize("r", POSITIONS, ids=["far", "near"])
@pytest.mark.parametrize("spherical", [False, True], ids=["ellipsoid", "sphere"])
def test_jacobian_matches_central_differences(kind, r, spherical):
    geom, _, meas = _view(r)
    if spherical:
        geom = ViewGeometry(geom.R_cam_from_inertial, CAM, geom.radii_m, None)
    mm = to_model_measurement(meas, kind, geom, attitude_sigma_rad=1e-5)
    x = np.r_[r, 1000.0, -2000.0, 500.0]
    H = measurement_jacobian(x, mm, geom)
    h = 1e-6 * np.linalg.norm(r)
    fd = np.zeros_like(H)
    for i in range(3):
        e = np.zeros(6)
        e[i] = h
        fd[:, i] = (predict_measurement(x + e, mm, geom) - predict_measurement(x - e, mm, geom)) / (2 * h)
    np.testing.assert_allclose(H, fd, rtol=1e-6, atol=1e-7 * np.abs(H).max())
    np.testing.assert_array_equal(H[:, 3:], 0.0)  # position-only observables
    assert np.abs(H[:, :3]).min(axis=1).max() > 0  # every row depends on position


@pytest.mark.parametrize("kind", list(ModelKind))
def test_prediction_at_truth_reproduces_the_noise_free_measurement(kind):
    r = POSITIONS[0]
    geom, truth, _ = _view(r)
    exact = noisy_measurement(0, CAM, truth, np.random.default_rng(0), centroid_sigma_px=0.0, radius_sigma_px=0.0)
    mm = to_model_measurement(exact, kind, geom)
    z_pred = predict_measurement(np.r_[r, 0.0, 0.0, 0.0], mm, geom)
    scale = np.sqrt(np.diag(to_model_measurement(_view(r)[2], kind, geom).R))
    assert np.all(np.abs(mm.z - z_pred) < 1e-4 * scale)


def test_noise_covariance_comes_from_the_measurement():
    r = POSITIONS[0]
    geom, _, meas = _view(r)
    mm = to_model_measurement(meas, ModelKind.PIXEL_RADIUS, geom)
    np.testing.assert_allclose(mm.R[:2, :2], meas.center_cov_px2)
    mm = to_model_measurement(meas, ModelKind.POSITION, geom)
    np.testing.assert_allclose(mm.R, meas.position_cov_cam_m2)
    mm = to_model_measurement(meas, ModelKind.LOS_DIAMETER, geom)
    E = tangent_basis(meas.los_cam)[:, :2]
    np.testing.assert_allclose(mm.R[:2, :2], E.T @ meas.los_cov @ E)
    assert mm.R[2, 2] == pytest.approx((2 * meas.apparent_radius_sigma_rad) ** 2)
    assert np.linalg.eigvalsh(mm.R).min() > 0  # the rank-2 LOS covariance became a regular 2×2 block


@pytest.mark.parametrize("sigma", [2e-4, (1e-4, 2e-4, 6e-4)], ids=["isotropic", "per_axis"])
@pytest.mark.parametrize("kind", list(ModelKind))
def test_attitude_inflation_matches_simulated_attitude_errors(kind, sigma):
    """Rotate the camera by δθ ~ N(0, diag σ²) (camera axes) and compare the scatter of h with the R inflation."""
    r = POSITIONS[0]
    geom, _, meas = _view(r)
    mm0 = to_model_measurement(meas, kind, geom)
    mm1 = to_model_measurement(meas, kind, geom, attitude_sigma_rad=sigma)
    expected = mm1.R - mm0.R
    x = np.r_[r, 0.0, 0.0, 0.0]
    rots = Rotation.from_rotvec(np.random.default_rng(7).normal(0.0, np.broadcast_to(sigma, (3,)), (2000, 3)))
    zs = np.array([
        predict_measurement(x, mm0, ViewGeometry(R @ geom.R_cam_from_inertial, CAM, geom.radii_m, R_BI))
        for R in rots.as_matrix()
    ])
    cov = np.cov(zs.T)
    top = np.abs(expected).max()
    np.testing.assert_allclose(cov, expected, atol=0.1 * top)  # 2000 samples: ~3 % scatter on variances
    assert top > 0


def test_unusable_measurements_are_values_not_exceptions():
    geom, _, meas = _view(POSITIONS[0])
    failed = Measurement.failure(0, "du", Failure(FailureCode.TOO_FEW_POINTS, "3 limb points"))
    res = to_model_measurement(failed, ModelKind.LOS_DIAMETER, geom)
    assert not res and res.code == "measurement_too_few_points" and "3 limb points" in res.reason
    no_shape = Measurement(**{**meas.__dict__, "position_cam_m": np.full(3, np.nan)})
    res = to_model_measurement(no_shape, ModelKind.POSITION, geom)
    assert not res and res.code == "missing_position_cam_m"
    assert to_model_measurement(no_shape, ModelKind.LOS_DIAMETER, geom)  # LOS model does not need it


def test_geometry_error_when_body_is_behind_the_camera():
    r = POSITIONS[0]
    geom, _, meas = _view(r)
    mm = to_model_measurement(meas, ModelKind.PIXEL_RADIUS, geom)
    with pytest.raises(GeometryError):
        predict_measurement(np.r_[-r, 0.0, 0.0, 0.0], mm, geom)
    with pytest.raises(GeometryError):
        apparent_radius(np.array([1e5, 0.0, 0.0]), geom)


def test_position_fix_from_los_and_apparent_radius():
    """Without a horizon vector or range the fix uses ρ = R/sin α; it must agree with truth within its σ."""
    r = POSITIONS[0]
    geom, _, meas = _view(r)
    los_only = Measurement(**{**meas.__dict__, "position_cam_m": np.full(3, np.nan), "range_m": float("nan")})
    for m in (meas, los_only):
        fix = position_fix(m, geom.R_cam_from_inertial, MARS.mean_radius_m)
        err = fix.r - r
        assert err @ np.linalg.solve(fix.P, err) < 30.0  # χ²₃ at 99.9999 %


@pytest.mark.parametrize("bad", [-1e-5, (1e-5, 2e-5), (1e-5, np.nan, 0.0)])
def test_bad_attitude_sigma_is_rejected(bad):
    from filter.ekf import NavConfig

    with pytest.raises(ValueError, match="attitude_sigma_rad"):
        NavConfig(attitude_sigma_rad=bad)


def _with_consider(meas, seed=4):
    """The measurement with a random bias sensitivity S and σ_b, Σ_p = Σ_w + S diag(σ²) Sᵀ."""
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(3, 3)) * np.sqrt(np.trace(meas.position_cov_cam_m2))
    sigma = np.array([0.3, 0.2, 0.2])
    return replace(meas, position_cov_cam_m2=meas.position_cov_cam_m2 + S @ np.diag(sigma**2) @ S.T,
                   position_bias_sensitivity_m_per_px=S, offset_sigma_px=sigma)


@pytest.mark.parametrize("kind", list(ModelKind))
@pytest.mark.parametrize("r", POSITIONS, ids=["far", "near"])
def test_bias_chain_rule_jacobian_matches_central_differences(kind, r):
    """∂z/∂p of each model against central differences of its own prediction as a function of p = −R_ci r."""
    geom, _, meas = _view(r)
    mm = to_model_measurement(meas, kind, geom)
    J = model_from_position_jacobian(mm, meas, geom)
    Rci = geom.R_cam_from_inertial
    p = np.asarray(meas.position_cam_m)
    z = lambda q: predict_measurement(np.r_[-Rci.T @ q, 0.0, 0.0, 0.0], mm, geom)  # noqa: E731
    h = 1e-6 * np.linalg.norm(p)
    fd = np.stack([(z(p + h * e) - z(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7 * np.abs(J).max())


@pytest.mark.parametrize("kind", list(ModelKind))
def test_white_noise_excludes_the_consider_term(kind):
    geom, _, meas = _view(POSITIONS[0])
    biased = _with_consider(meas)
    np.testing.assert_allclose(white_position_covariance(biased), meas.position_cov_cam_m2,
                               rtol=1e-6, atol=1e-9 * np.abs(meas.position_cov_cam_m2).max())
    mm_white, JS = with_bias_states(to_model_measurement(biased, kind, geom), biased, geom)
    J = model_from_position_jacobian(mm_white, biased, geom)
    np.testing.assert_allclose(JS, J @ biased.position_bias_sensitivity_m_per_px, rtol=1e-12)
    if kind is ModelKind.POSITION:
        np.testing.assert_allclose(mm_white.R, to_model_measurement(meas, kind, geom).R,
                                   rtol=1e-6, atol=1e-9 * np.abs(meas.position_cov_cam_m2).max())
    lam = np.linalg.eigvalsh(mm_white.R)
    assert lam.min() >= -1e-12 * lam.max()  # PSD-clipped (up to round-off of the eigen-reconstruction)
    # no consider term: nothing to remove, no bias sensitivity
    mm0, JS0 = with_bias_states(to_model_measurement(meas, kind, geom), meas, geom)
    np.testing.assert_array_equal(JS0, 0.0)
    np.testing.assert_allclose(mm0.R, to_model_measurement(meas, kind, geom).R, rtol=1e-9, atol=1e-15)


def _shape_free(r, shift_px=(0.0, 0.0, 0.0), sigma_px=(0.3, 0.2)):
    """Shape-free measurement (circular-cone solve, no radii) of 150 noisy points on a 200° arc of the
    true limb circle of ``_view(r)``, moved by b₀ + b₁ cos φ + b₂ sin φ along their normals."""
    geom, truth, _ = _view(r)
    phi = np.linspace(-1.5, 2.0, 150)
    n = np.column_stack([np.cos(phi), np.sin(phi)])
    rad_px = CAM.fx * np.tan(truth.apparent_radius_rad)
    noise = np.random.default_rng(5).normal(0.0, 0.05, (150, 2))
    delta = np.column_stack([np.ones(150), n]) @ np.asarray(shift_px)
    uv = np.asarray(truth.center_px) + (rad_px + delta)[:, None] * n + noise
    meas = measure_limb(0, "du", CAM, uv,
                        noise=PointNoise(sigma_px=0.05, normal=n, bias_sigma_px=sigma_px[0], harmonic_sigma_px=sigma_px[1]))
    return geom, meas


def _los_z(meas, basis):
    """(ξ, η, 2α) of a measurement in a fixed tangent basis (eq. 2 of filter.models)."""
    e1, e2, m = basis.T
    los = meas.los_cam
    return np.array([e1 @ los / (m @ los), e2 @ los / (m @ los), 2.0 * meas.apparent_radius_rad])


@pytest.mark.parametrize("kind", [ModelKind.LOS_DIAMETER, ModelKind.PIXEL_RADIUS])
@pytest.mark.parametrize("r", POSITIONS, ids=["far", "near"])
def test_shape_free_bias_jacobian_matches_refits(kind, r):
    """∂z/∂b of a circular-cone measurement against central differences of z over refits of the
    points moved along their normals (the measurement's own sensitivities, chained into each model)."""
    geom, meas = _shape_free(r)
    assert not np.isfinite(meas.position_cam_m).any()
    mm = to_model_measurement(meas, kind, geom)
    JS = shape_free_bias_jacobian(mm, meas, geom)
    h = 1e-3
    if kind is ModelKind.LOS_DIAMETER:
        z = lambda m: _los_z(m, mm.basis)  # noqa: E731
    else:
        z = lambda m: to_model_measurement(m, kind, geom).z  # noqa: E731
    fd = np.stack([(z(_shape_free(r, h * e)[1]) - z(_shape_free(r, -h * e)[1])) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(JS, fd, rtol=1e-3, atol=1e-3 * np.abs(JS).max())  # first order: the refits move the weights too
    assert np.abs(JS).max() > 0


@pytest.mark.parametrize("kind", [ModelKind.LOS_DIAMETER, ModelKind.PIXEL_RADIUS])
def test_shape_free_white_noise_excludes_the_consider_term(kind):
    """With bias states the white R of a shape-free measurement equals the R of the same points
    measured without the consider term (σ_b = 0)."""
    geom, biased = _shape_free(POSITIONS[0])
    _, white = _shape_free(POSITIONS[0], sigma_px=(0.0, 0.0))
    R0 = to_model_measurement(white, kind, geom).R
    mm_w, JS = with_bias_states(to_model_measurement(biased, kind, geom), biased, geom)
    assert np.trace(to_model_measurement(biased, kind, geom).R) > 5 * np.trace(R0)  # the consider term dominates
    np.testing.assert_allclose(mm_w.R, R0, rtol=1e-5, atol=1e-6 * np.abs(R0).max())
    np.testing.assert_allclose(JS, shape_free_bias_jacobian(mm_w, biased, geom), rtol=1e-12)


def test_shape_free_position_fix_bias_sensitivity():
    """The position fix of a shape-free measurement (range from the apparent radius, mean radius):
    G = ∂r/∂b against central differences over refits, and P_white = P of the σ_b = 0 measurement."""
    r = POSITIONS[1]
    geom, meas = _shape_free(r)
    Rci = geom.R_cam_from_inertial
    fix = position_fix(meas, Rci, MARS.mean_radius_m)
    h = 1e-3
    fd = np.stack([(position_fix(_shape_free(r, h * e)[1], Rci, MARS.mean_radius_m).r
                    - position_fix(_shape_free(r, -h * e)[1], Rci, MARS.mean_radius_m).r) / (2 * h) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(fix.G, fd, rtol=1e-3, atol=1e-4 * np.abs(fd).max())
    np.testing.assert_allclose(fix.offset_cov_px2, np.diag([0.09, 0.04, 0.04]), rtol=1e-12)
    white = position_fix(_shape_free(r, sigma_px=(0.0, 0.0))[1], Rci, MARS.mean_radius_m)
    np.testing.assert_allclose(fix.P_white, white.P, rtol=1e-5, atol=1e-6 * np.abs(white.P).max())
