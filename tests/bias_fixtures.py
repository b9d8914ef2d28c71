"""Synthetic limb-offset biases for the filter and calibration tests: horizon measurements shifted by offsets b through
a sensitivity S that makes their consider term S diag(σ²) Sᵀ 9× the white variances (as on the flyby)."""

from dataclasses import replace

import numpy as np

from filter.models import tangent_basis

BIAS_SIGMA_PX = np.array([1.0, 0.5, 0.5])


def biased(meas, rng, offsets=None, sigmas=None):
    """Add one constant limb-offset bias b ~ N(0, diag σ²) (or the per-frame ``offsets`` (n, 3)) to
    every horizon position: p + S b, with S = [m a₀, e₁ a₁, e₂ a₁] per frame (tangent basis of the
    LOS) so that the consider term S diag(σ²) Sᵀ is 9× the white range and cross-range variances, as
    on the flyby (≈ 90 % of Σ_p); ``sigmas`` (n, 3) states each frame's own offset σ instead of σ.
    Returns the measurements and b."""
    b = BIAS_SIGMA_PX * rng.normal(size=3) if offsets is None else offsets
    out = []
    for k, m in enumerate(meas):
        sig = BIAS_SIGMA_PX if sigmas is None else sigmas[k]
        basis = tangent_basis(m.los_cam)
        s_lat = m.range_m * np.sqrt(np.linalg.eigvalsh(m.los_cov)[-1])
        S = np.stack([3.0 * m.range_sigma_m / BIAS_SIGMA_PX[0] * basis[:, 2],
                      3.0 * s_lat / BIAS_SIGMA_PX[1] * basis[:, 0], 3.0 * s_lat / BIAS_SIGMA_PX[2] * basis[:, 1]], axis=1)
        out.append(replace(m, position_cam_m=m.position_cam_m + S @ (b if b.ndim == 1 else b[k]),
                           position_cov_cam_m2=m.position_cov_cam_m2 + S @ np.diag(sig**2) @ S.T,
                           position_bias_sensitivity_m_per_px=S, offset_sigma_px=np.array(sig, dtype=np.float64)))
    return out, b


def constant_plus_markov(t_s, f, tau_s, rng):
    """Offsets b_k = c + g_k (n, 3): c ~ N(0, f Σ_b) fixed, g first-order Gauss–Markov with variance
    (1 − f) Σ_b and time constant τ, exact discretisation at the times ``t_s``."""
    sig_g = np.sqrt(1.0 - f) * BIAS_SIGMA_PX
    g = [sig_g * rng.normal(size=3)]
    for dt in np.diff(t_s):
        rho = np.exp(-dt / tau_s)
        g.append(rho * g[-1] + np.sqrt(1.0 - rho**2) * sig_g * rng.normal(size=3))
    return np.sqrt(f) * BIAS_SIGMA_PX * rng.normal(size=3) + np.array(g)
