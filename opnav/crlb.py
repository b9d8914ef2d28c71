"""Cramér–Rao lower bound of the body-centre position from the noise-free image.

For an image whose pixel means μ_k(θ) depend on parameters θ and whose pixels are independent
Gaussian with variances σ_k² (shot + read + rounding noise, evaluated at the truth), the Fisher
information is

    J_ij = Σ_k (∂μ_k/∂θ_i)(∂μ_k/∂θ_j) / σ_k²,        Cov(θ̂) ⪰ J⁻¹                       (1)

(Kay 1993, §3.9).  The dependence of σ_k² on θ adds a term (∂σ²/∂θ)²/(2σ⁴); relative to the
first it is 1/(2σ²) in electrons (< 1e-3 at the limb here), so it is omitted and the quoted bound
is larger than the exact one by at most that fraction.  The
derivatives are central differences of a caller-supplied renderer.  The centre's bound is the
(u, v) block of J⁻¹ with the other parameters (range, brightness) as nuisances; its
``sigma_px = √(tr Σ_uv)`` is what an RMS centre error |ê − e| is compared with.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class CenterBound:
    """CRLB of the projected centre: covariance (2, 2) px², ``sigma_px`` = √tr, full J⁻¹ over θ."""

    cov_px2: F64
    sigma_px: float
    cov_theta: F64


def fisher_information(mean_fn: Callable[[F64], F64], theta0: ArrayLike, steps: ArrayLike, variance: ArrayLike,
                       *, extra_derivatives: list[F64] | None = None) -> F64:
    """Eq. (1) by central differences of ``mean_fn(θ) → image`` with step ``steps[i]`` per parameter.

    ``extra_derivatives``: images ∂μ/∂θ for further parameters known analytically (e.g. brightness).
    """
    theta0 = np.asarray(theta0, dtype=np.float64)
    steps = np.asarray(steps, dtype=np.float64)
    var = np.asarray(variance, dtype=np.float64)
    if np.any(var <= 0):
        raise ValueError("variance must be positive in every pixel")
    grads = []
    for i in range(theta0.size):
        e = np.zeros_like(theta0)
        e[i] = steps[i]
        grads.append((mean_fn(theta0 + e) - mean_fn(theta0 - e)) / (2.0 * steps[i]))
    grads.extend(extra_derivatives or [])
    G = np.stack([g.ravel() for g in grads], axis=0)
    return (G / var.ravel()[None, :]) @ G.T


def center_bound(J: ArrayLike) -> CenterBound:
    """Bound on (θ₀, θ₁) = (u, v) of the inverse Fisher information (other parameters are nuisances)."""
    cov = np.linalg.inv(np.asarray(J, dtype=np.float64))
    c = cov[:2, :2]
    return CenterBound(cov_px2=c, sigma_px=float(np.sqrt(np.trace(c))), cov_theta=cov)


def sensor_variance_dn2(signal_e: ArrayLike, *, gain_e_per_dn: float, read_noise_e: float) -> F64:
    """Per-pixel DN variance (S + σ_read²)/g² + 1/12 of the sensor model (``opnav.sensor`` eq. 1–6)."""
    s = np.asarray(signal_e, dtype=np.float64)
    return (s + read_noise_e**2) / gain_e_per_dn**2 + 1.0 / 12.0
