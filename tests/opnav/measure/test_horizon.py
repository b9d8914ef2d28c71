"""Horizon-based position (Christian–Robinson) against the exact limb conic of opnav.geometry."""

from __future__ import annotations

import numpy as np
import pytest
from limb_fixtures import CAMERA, limb, mean_chi2_bounds, perturb, rotation

from opnav.failure import FailureCode
from opnav.measure.apparent_size import range_from_apparent_radius
from opnav.bodies import get_body
from opnav.camera import Camera
from opnav.measure.horizon import HorizonOptions, PointNoise, harmonic_basis, solve_horizon, whitening
from opnav.measure.limb_noise import EdgeNoiseModel, limb_point_correlation

TRIAXIAL = (2000e3, 1500e3, 1000e3)
CLEAN = HorizonOptions(ransac_iterations=0, inlier_sigma=np.inf)  # plain weighted least squares

SCENARIOS = {
    "sphere on axis": ((1737.4e3,) * 3, np.eye(3), [0.0, 0.0, 1.2e7], (0.0, 2 * np.pi)),
    "triaxial off axis": (TRIAXIAL, rotation([30, 40, 10]), [2e6, 1.5e6, 1.2e7], (0.0, 2 * np.pi)),
    "triaxial crescent": (TRIAXIAL, rotation([-20, 70, 35]), [-0.3e6, 0.2e6, 1.0e7], (0.3, 0.3 + np.radians(110))),
    "oblate cut by border": (get_body("Jupiter").radii_m, rotation([80, 0, 20]), [0.9e8, 0.2e8, 5e8], (0.0, 2 * np.pi)),
}


@pytest.mark.parametrize("name", SCENARIOS)
def test_noise_free_points_give_exact_position(name):
    radii, R, r, arc = SCENARIOS[name]
    truth, uv, _ = limb(radii, R, r, arc=arc)
    if name.endswith("border"):
        assert len(uv) < 380  # the limb really is cut by the image border
    fit = solve_horizon(CAMERA, uv, radii, R, noise=PointNoise(sigma_px=0.1), options=CLEAN)
    assert fit
    err = np.linalg.norm(fit.position_cam_m - truth.body_center_cam_m) / np.linalg.norm(r)
    assert err < 1e-9
    assert fit.n_rejected == 0


def test_noise_free_with_lens_distortion():
    cam = Camera(2900.0, 2905.0, 515.0, 508.0, 1024, 1024, dist=(-0.3, 0.1, 5e-4, -3e-4, 0.0))
    ideal = Camera(cam.fx, cam.fy, cam.cx, cam.cy, 1024, 1024)
    radii, R, r, _ = SCENARIOS["triaxial off axis"]
    truth, uv_ideal, _ = limb(radii, R, r, camera=ideal)
    xn = (uv_ideal - [cam.cx, cam.cy]) / [cam.fx, cam.fy]
    uv = cam.distort(xn) * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    assert np.max(np.linalg.norm(uv - uv_ideal, axis=1)) > 5.0  # distortion matters here
    fit = solve_horizon(cam, uv, radii, R, noise=PointNoise(sigma_px=0.1), options=CLEAN)
    assert np.linalg.norm(fit.position_cam_m - truth.body_center_cam_m) / np.linalg.norm(r) < 1e-9


def test_sphere_reduces_to_closed_form_range():
    radius = 1737.4e3
    r = np.array([1.5e6, -1.0e6, 1.6e7])
    truth, uv, _ = limb((radius,) * 3, rotation([10, 20, 30]), r, arc=(1.0, 3.0))
    assert len(uv) > 100
    fit = solve_horizon(CAMERA, uv, (radius,) * 3, None, noise=PointNoise(sigma_px=0.1), options=CLEAN)
    rng_closed, _ = range_from_apparent_radius(radius, truth.apparent_radius_rad, 0.0)
    assert np.linalg.norm(fit.position_cam_m) == pytest.approx(rng_closed, rel=1e-10)
    # ‖n‖ = 1/cos θ for a sphere: the whitened cone vector is the scaled line of sight
    assert np.linalg.norm(fit.cone.n) == pytest.approx(1.0 / np.cos(truth.apparent_radius_rad), rel=1e-10)


@pytest.mark.parametrize("name", ["triaxial off axis", "triaxial crescent"])
def test_covariance_matches_monte_carlo_scatter(name):
    radii, R, r, arc = SCENARIOS[name]
    truth, uv, normal = limb(radii, R, r, arc=arc, n=300)
    rng = np.random.default_rng(4)
    sigma = rng.uniform(0.05, 0.2, len(uv))  # heteroscedastic, known per point
    errs, covs = [], []
    for _ in range(200):
        fit = solve_horizon(CAMERA, perturb(uv, normal, sigma, rng), radii, R, noise=PointNoise(sigma_px=sigma),
                            options=CLEAN)
        errs.append(fit.position_cam_m - truth.body_center_cam_m)
        covs.append(fit.position_cov_cam_m2)
    errs = np.array(errs)
    P = np.mean(covs, axis=0)
    L = np.linalg.cholesky(P)
    w = np.linalg.solve(L, errs.T).T  # whitened errors: identity covariance if P is right
    ratio = np.sqrt(np.linalg.eigvalsh(np.cov(w.T)))
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio
    nees = np.einsum("ni,ij,nj->n", errs, np.linalg.inv(P), errs).mean()
    lo, hi = mean_chi2_bounds(3, len(errs))
    assert lo < nees < hi
    # the covariance is not trivially large: 1-σ range error is a small fraction of range
    assert np.sqrt(P[2, 2]) / np.linalg.norm(r) < 1e-3


def test_outlier_limb_points_are_rejected():
    radii, R, r, _ = SCENARIOS["triaxial off axis"]
    truth, uv, normal = limb(radii, R, r, n=400)
    rng = np.random.default_rng(7)
    bad = rng.choice(len(uv), size=60, replace=False)
    noisy = perturb(uv, normal, 0.1, rng)
    noisy[bad] -= normal[bad] * rng.uniform(2.0, 30.0, len(bad))[:, None]  # terminator-like inner edges
    fit = solve_horizon(CAMERA, noisy, radii, R, noise=PointNoise(sigma_px=0.1))
    flagged = ~fit.cone.inliers
    assert set(bad) <= set(np.flatnonzero(flagged))
    assert fit.n_rejected <= len(bad) + 2  # good points are (almost) all kept
    err = fit.position_cam_m - truth.body_center_cam_m
    assert err @ np.linalg.solve(fit.position_cov_cam_m2, err) < 16.27  # χ²(3) 99.9%
    plain = solve_horizon(CAMERA, noisy, radii, R, noise=PointNoise(sigma_px=0.1), options=CLEAN)
    assert np.linalg.norm(plain.position_cam_m - truth.body_center_cam_m) > 20 * np.linalg.norm(err)


def test_expected_failures_are_values_and_misuse_raises():
    radii, R, r, _ = SCENARIOS["triaxial off axis"]
    _, uv, _ = limb(radii, R, r, n=400)
    few = solve_horizon(CAMERA, uv[:4], radii, R, noise=PointNoise(sigma_px=0.1))
    assert not few and few.code is FailureCode.TOO_FEW_POINTS
    with pytest.raises(ValueError, match="uv_px"):
        solve_horizon(CAMERA, uv[:, :1], radii, R, noise=PointNoise(sigma_px=0.1))
    with pytest.raises(ValueError, match="sigma_px"):
        PointNoise()
    with pytest.raises(ValueError, match="radii_m"):
        solve_horizon(CAMERA, uv, (1.0, -1.0, 1.0), R, noise=PointNoise(sigma_px=0.1))
    with pytest.raises(ValueError, match="R_cam_from_body"):
        solve_horizon(CAMERA, uv, radii, 2 * R, noise=PointNoise(sigma_px=0.1))


def test_whitening_factorises_the_shape_matrix():
    body = get_body("Earth")
    R = rotation([12, -40, 77])
    T = whitening(body.radii_m, R)
    assert np.allclose(T.T @ T, body.shape_matrix(R), rtol=1e-12, atol=0)


def test_systematic_offset_sensitivities_and_consider_covariance():
    radii, R, r, arc = SCENARIOS["triaxial crescent"]
    truth, uv, normal = limb(radii, R, r, arc=arc)
    fit = solve_horizon(CAMERA, uv, radii, R, noise=PointNoise(sigma_px=0.1, normal=normal), options=CLEAN)
    S = fit.bias_sensitivity_m_per_px
    phi = np.arctan2(normal[:, 1], normal[:, 0])
    for k, pattern in enumerate((np.ones(len(uv)), np.cos(phi), np.sin(phi))):
        b = 0.05
        shifted = solve_horizon(CAMERA, uv + b * pattern[:, None] * normal, radii, R, noise=PointNoise(sigma_px=0.1),
                                options=CLEAN)
        moved = shifted.position_cam_m - fit.position_cam_m
        assert np.linalg.norm(moved) > 100.0  # a 0.05 px systematic offset is a large position error
        assert np.allclose(moved, b * S[:, k], rtol=0.02, atol=1e-3 * np.linalg.norm(moved))
    common = solve_horizon(CAMERA, uv + 0.05 * normal, radii, R, noise=PointNoise(sigma_px=0.1), options=CLEAN)
    assert common.position_cam_m[2] < fit.position_cam_m[2]  # a larger-looking body is a closer body
    consider = solve_horizon(CAMERA, uv, radii, R, options=CLEAN,
                             noise=PointNoise(sigma_px=0.1, normal=normal, bias_sigma_px=0.1, harmonic_sigma_px=0.2))
    extra = consider.position_cov_cam_m2 - fit.position_cov_cam_m2
    assert np.allclose(extra, S @ np.diag([0.01, 0.04, 0.04]) @ S.T)
    with pytest.raises(ValueError, match="normal"):
        solve_horizon(CAMERA, uv, radii, R, noise=PointNoise(sigma_px=0.1, bias_sigma_px=0.1))
    with pytest.raises(ValueError, match="harmonic_sigma_px"):
        solve_horizon(CAMERA, uv, radii, R, noise=PointNoise(sigma_px=0.1, normal=normal, harmonic_sigma_px=-1.0))


def test_correlated_limb_noise_needs_the_sandwich_covariance():
    """Noise correlated along the limb (eq. N2: neighbours 1 px apart share ≈ 0.7 of it): the sandwich
    covariance (eq. H5) matches the Monte Carlo scatter; the independent-point covariance is ≈ 3× too small
    in variance (points 1.4 px apart)."""
    radii, R, r, arc = SCENARIOS["triaxial crescent"]
    truth, uv, normal = limb(radii, R, r, arc=arc, n=600)
    model = EdgeNoiseModel(correlation_amplitude=0.7, correlation_length_px=6.0)
    corr = limb_point_correlation(uv, 0.1, model=model)
    chol = np.linalg.cholesky(corr.toarray())
    rng = np.random.default_rng(21)
    nees_sandwich, nees_indep = [], []
    for _ in range(150):
        noisy = uv + normal * (0.1 * chol @ rng.normal(size=len(uv)))[:, None]
        fit = solve_horizon(CAMERA, noisy, radii, R, noise=PointNoise(sigma_px=0.1, point_corr=corr), options=CLEAN)
        indep = solve_horizon(CAMERA, noisy, radii, R, noise=PointNoise(sigma_px=0.1), options=CLEAN)
        e = fit.position_cam_m - truth.body_center_cam_m
        nees_sandwich.append(e @ np.linalg.solve(fit.position_cov_cam_m2, e))
        nees_indep.append(e @ np.linalg.solve(indep.position_cov_cam_m2, e))
        assert np.allclose(fit.position_cam_m, indep.position_cam_m)  # same estimator, only its covariance differs
    lo, hi = mean_chi2_bounds(3, len(nees_sandwich))
    assert lo < np.mean(nees_sandwich) < hi
    assert np.mean(nees_indep) > 2 * hi
    # the offset sensitivities are those of the estimator, not of its covariance
    with_corr = solve_horizon(CAMERA, uv, radii, R, noise=PointNoise(sigma_px=0.1, normal=normal, point_corr=corr),
                              options=CLEAN)
    without = solve_horizon(CAMERA, uv, radii, R, noise=PointNoise(sigma_px=0.1, normal=normal), options=CLEAN)
    assert np.allclose(with_corr.bias_sensitivity_m_per_px, without.bias_sensitivity_m_per_px)


def test_harmonic_modes_about_a_reference_angle_are_a_rotation_of_the_plain_ones():
    """b₁ cos(φ − ψ) + b₂ sin(φ − ψ) is the plain pair rotated by ψ: S_ψ = S₀ M(ψ); the consider term
    uses σ₂ for the mode across ψ."""
    radii, R, r, arc = SCENARIOS["triaxial crescent"]
    _, uv, normal = limb(radii, R, r, arc=arc)
    psi = np.radians(35.0)
    plain = solve_horizon(CAMERA, uv, radii, R, noise=PointNoise(sigma_px=0.1, normal=normal), options=CLEAN)
    rot = solve_horizon(CAMERA, uv, radii, R, options=CLEAN,
                        noise=PointNoise(sigma_px=0.1, normal=normal, offset_basis=harmonic_basis(psi),
                                         bias_sigma_px=0.1, harmonic_sigma_px=0.2, cross_harmonic_sigma_px=0.01))
    c, s = np.cos(psi), np.sin(psi)
    M = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    S = rot.bias_sensitivity_m_per_px
    assert np.allclose(S, plain.bias_sensitivity_m_per_px @ M, rtol=1e-9, atol=1e-9 * np.abs(S).max())
    assert np.allclose(rot.position_cov_cam_m2 - plain.position_cov_cam_m2, S @ np.diag([0.01, 0.04, 1e-4]) @ S.T)


def test_modes_measured_otherwise_replace_the_point_noise_in_the_covariance():
    radii, R, r, arc = SCENARIOS["triaxial crescent"]
    _, uv, normal = limb(radii, R, r, arc=arc)
    P_b = np.array([[4e-6, 1e-6, 0.0], [1e-6, 2e-6, 0.0], [0.0, 0.0, 1e-6]])  # px², the modes' own estimate
    fits = [solve_horizon(CAMERA, uv, radii, R, options=CLEAN,
                          noise=PointNoise(sigma_px=s, normal=normal, mode_cov_px2=P_b, bias_sigma_px=0.01))
            for s in (0.05, 0.5)]
    S = fits[0].bias_sensitivity_m_per_px
    for fit in fits:  # eq. (H7): S P_b Sᵀ plus the consider term, whatever the points' own σ
        assert np.allclose(fit.position_cov_cam_m2, S @ (P_b + np.diag([1e-4, 0.0, 0.0])) @ S.T, rtol=1e-6)
    basis = harmonic_basis(0.7)  # the same covariance when the consider modes have another basis
    rotated = solve_horizon(CAMERA, uv, radii, R, options=CLEAN,
                            noise=PointNoise(sigma_px=0.1, normal=normal, mode_cov_px2=P_b, offset_basis=basis))
    S_b = rotated.bias_sensitivity_m_per_px @ np.linalg.inv(basis)
    assert np.allclose(rotated.position_cov_cam_m2, S_b @ P_b @ S_b.T, rtol=1e-6)
    with pytest.raises(ValueError, match="normal"):
        PointNoise(sigma_px=0.1, mode_cov_px2=P_b)
    with pytest.raises(ValueError, match="symmetric"):
        PointNoise(sigma_px=0.1, normal=normal, mode_cov_px2=np.ones((2, 2)))
