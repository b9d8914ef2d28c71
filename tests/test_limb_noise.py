"""Edge-noise model (eq. N1): Cramér–Rao formula against an efficient estimator's Monte Carlo scatter."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr
from scipy.stats import norm

from opnav.limb_noise import (
    EdgeNoiseModel,
    calibrate_efficiency,
    edge_noise_dn,
    edge_sigma_px,
    estimate_noise_dn,
    limb_point_cov,
)


def _edge_rows(x0, *, rows, half_width, blur, step, base):
    """Pixel-integrated blurred step b + h Φ((x0 − t)/σ_b) on rows × (2·half_width + 1) pixels, and ∂/∂x0.

    Pixel mean over [x − ½, x + ½]: σ_b [F(u₊) − F(u₋)], F(u) = uΦ(−u) − φ(u), u = (t − x0)/σ_b.
    """
    x = np.arange(-half_width, half_width + 1, dtype=float)
    up = (x[None] + 0.5 - x0[:, None]) / blur
    um = (x[None] - 0.5 - x0[:, None]) / blur
    F = lambda u: u * ndtr(-u) - norm.pdf(u)  # noqa: E731
    mean = base + step * blur * (F(up) - F(um))
    d_x0 = step * (ndtr(-um) - ndtr(-up))
    return np.repeat(mean[:, None], rows, axis=1), np.repeat(d_x0[:, None], rows, axis=1)


@pytest.mark.parametrize("blur", [0.7, 1.5])
def test_cramer_rao_formula_matches_efficient_estimator_scatter(blur):
    rng = np.random.default_rng(11)
    trials, rows, step, noise = 400, 5, 200.0, 12.0
    x0 = rng.uniform(-0.5, 0.5, trials)
    image, _ = _edge_rows(x0, rows=rows, half_width=10, blur=blur, step=step, base=50.0)
    image = image + rng.normal(0.0, noise, image.shape)
    est = np.zeros(trials)  # maximum-likelihood x0 (known b, h, σ_b) by vectorised Gauss–Newton
    for _ in range(20):
        model, d = _edge_rows(est, rows=rows, half_width=10, blur=blur, step=step, base=50.0)
        est = est + np.sum(d * (image - model), axis=(1, 2)) / np.sum(d * d, axis=(1, 2))
    scatter = np.std(est - x0, ddof=1)
    predicted = edge_sigma_px(noise, step, blur, model=EdgeNoiseModel(window_px=rows))
    assert scatter == pytest.approx(float(predicted), rel=0.1)


def test_sigma_scales_with_noise_over_contrast_and_efficiency():
    base = edge_sigma_px(10.0, 100.0, 1.0)
    assert edge_sigma_px(20.0, 100.0, 1.0) == pytest.approx(2 * base)
    assert edge_sigma_px(10.0, 200.0, 1.0) == pytest.approx(base / 2)
    assert edge_sigma_px(10.0, 100.0, 1.0, model=EdgeNoiseModel(efficiency=3.0)) == pytest.approx(3 * base)
    assert edge_sigma_px(10.0, 100.0, 1.0, model=EdgeNoiseModel(min_sigma_px=1.0)) == 1.0


def test_point_covariance_is_sigma_squared_along_the_normal():
    normal = np.array([[1.0, 0.0], [0.6, 0.8], [0.0, -2.0]])
    sigma = np.array([0.1, 0.2, 0.3])
    cov = limb_point_cov(normal, sigma, model=EdgeNoiseModel(tangent_fraction=0.5))
    n = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)
    assert np.allclose(np.einsum("ni,nij,nj->n", n, cov, n), sigma**2)
    assert np.allclose(np.einsum("ni,nij,nj->n", t, cov, t), (0.5 * sigma) ** 2)
    assert np.allclose(np.einsum("ni,nij,nj->n", n, cov, t), 0.0)


def test_shot_noise_adds_in_quadrature():
    assert edge_noise_dn(3.0, [400.0]) == pytest.approx([3.0])
    assert edge_noise_dn(3.0, [400.0], gain_e_per_dn=4.0) == pytest.approx([np.sqrt(9.0 + 100.0)])


def test_noise_estimate_ignores_structure():
    rng = np.random.default_rng(3)
    v, u = np.mgrid[0:256, 0:256]
    scene = 200.0 * (np.hypot(u - 128, v - 128) < 70) + 0.5 * u + 40.0
    image = scene + rng.normal(0.0, 5.0, scene.shape)
    assert estimate_noise_dn(image) == pytest.approx(5.0, rel=0.05)


def test_calibrated_efficiency_recovers_kappa_despite_outliers():
    rng = np.random.default_rng(5)
    predicted = rng.uniform(0.02, 0.2, 5000)
    errors = 2.5 * predicted * rng.normal(size=predicted.size)
    errors[:50] += rng.choice([-1, 1], 50) * rng.uniform(3.0, 10.0, 50)  # 1% gross outliers, px
    assert calibrate_efficiency(errors, predicted) == pytest.approx(2.5, rel=0.05)


def test_bad_input_raises_with_the_parameter_name():
    with pytest.raises(ValueError, match="step_dn"):
        edge_sigma_px(1.0, [0.0], 1.0)
    with pytest.raises(ValueError, match="noise_dn"):
        edge_sigma_px(-1.0, [1.0], 1.0)
    with pytest.raises(ValueError, match="window_px"):
        EdgeNoiseModel(window_px=0.0)
    with pytest.raises(ValueError, match="normal"):
        limb_point_cov(np.ones(3), 0.1)
