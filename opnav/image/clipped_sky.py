"""A sky clipped at a floor: the pixels whose value the sensor or the product cut off from below (left-censored).

A detector that clips its electrons at zero before adding the bias, or a product whose bias was subtracted and whose
negative values were set to zero, leaves a dark sky whose noise piles up at one lowest value: half the sky pixels when
the sky's true level is the floor itself.  The mean of such a pixel is not its signal plus a constant: E[max(X, L)]
bends away from the signal where that is within a few noise σ of the floor, which is the outer wing of every blurred
limb.  A fit that takes the clipped sky for a Gaussian one reads the bend as a limb moved inward (the independent
renderer's low-SNR Moon, 400 e⁻ peak over 15 e⁻ read noise clipped at 0 e⁻: radius −0.024 px, 6 standard errors over
30 frames; 0.003 px with the same noise unclipped).

:func:`sky_floor` tells such a sky and fits the Gaussian under it by maximum likelihood of the left-censored data (Tobin
1958, *Econometrica* 26, 24–36; eq. K0 below, the same fit as ``scipy.stats.norm.fit`` of ``scipy.stats.CensoredData``
from its sufficient statistics in 1 ms instead of 40); :func:`censored_moments`
gives a pixel's mean, its slope and its variance under the floor (the moments of a censored normal variable; Johnson,
Kotz and Balakrishnan 1994, *Continuous Univariate Distributions* 1, § 13.10):

    Y = L where X < c, else X;   X ~ N(μ, s²),  z = (μ − c)/s
    E[Y] = L + (μ − L) Φ(z) + s φ(z),   ∂E[Y]/∂μ = Φ(z) + (c − L) φ(z)/s                                   (K1)
    E[(Y − L)²] = (μ − L)² Φ(z) + 2 (μ − L) s φ(z) + s² (Φ(z) − z φ(z)),   Var Y = E[(Y − L)²] − (E[Y] − L)²   (K2)

c is the threshold below which a value reads L: L itself for real-valued data, L + ½ for integer DN (the values that
round to the floor).  With n_c values at the floor and the rest yᵢ:

    ln ℒ(μ, s) = n_c ln Φ((c − μ)/s) − Σᵢ [ln s + (yᵢ − μ)²/2s²]                                              (K0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, special

F64 = NDArray[np.float64]

MIN_FRACTION = 0.05
"""A sky whose lowest value holds at least this fraction of its pixels is clipped there (an unclipped Gaussian sky of
10³ pixels holds ~10⁻³ at its minimum)."""
MAX_FRACTION = 0.95
"""…and at most this fraction: above it the sky is flat (no noise to fit under the floor)."""
MIN_VALUES = 50
"""Fewer sky values than this tell nothing."""
TOP_QUANTILE = 0.95
"""The sky values above this quantile are taken as right-censored (stars, hot pixels, cosmic rays)."""
MIN_SIGMA_QUANTA = 1.0
"""A fitted σ under the floor below this many quanta (1 DN for integer data) is the rounding of a nearly flat sky, not
a clip: None."""


@dataclass(frozen=True)
class SkyFloor:
    """A clipped sky: the floor value ``level_dn`` (L) and the threshold ``threshold_dn`` (c) below which a value reads
    L (eq. K1), the mean ``mean_dn`` and σ ``sigma_dn`` of the Gaussian sky under the clip, and the fraction of the sky
    at the floor."""

    level_dn: float
    threshold_dn: float
    mean_dn: float
    sigma_dn: float
    fraction: float


def sky_floor(values: ArrayLike) -> SkyFloor | None:
    """The :class:`SkyFloor` of the sky pixels ``values`` (DN), or None when they are not clipped from below (their lowest
    value holds less than :data:`MIN_FRACTION` or more than :data:`MAX_FRACTION` of them, there are fewer than
    :data:`MIN_VALUES`, or the σ under the floor is below :data:`MIN_SIGMA_QUANTA` of integer data).  The values above
    their :data:`TOP_QUANTILE` quantile count only as being above it (right-censored in eq. K0), so that stars and hot
    pixels among them do not widen the sky."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size < MIN_VALUES:
        return None
    level = float(v.min())
    at = v == level
    fraction = float(np.mean(at))
    if not MIN_FRACTION <= fraction <= MAX_FRACTION:
        return None
    integer = np.array_equal(v, np.rint(v))
    threshold = level + (0.5 if integer else 0.0)
    top = float(np.quantile(v, TOP_QUANTILE)) + (0.5 if integer else 0.0)
    mid = v[~at & (v < top)]
    mean, sigma = _censored_fit(mid, int(at.sum()), threshold, int(np.sum(v >= top)), top)
    if integer and sigma < MIN_SIGMA_QUANTA:
        return None
    return SkyFloor(level, threshold, float(mean), float(sigma), fraction)


def _censored_fit(values: F64, n_low: int, low: float, n_high: int, high: float) -> tuple[float, float]:
    """(μ, s) maximising eq. K0 with ``n_high`` values more over ``high`` (each ln Φ((μ − high)/s)): quasi-Newton
    (BFGS) in (μ, ln s) with the analytic gradient, from the floor's threshold and the values' spread."""
    n, s1, s2 = values.size, float(values.sum()), float(values @ values)

    def nll(p: F64) -> tuple[float, F64]:
        mu, log_s = float(p[0]), float(p[1])
        s = np.exp(log_s)
        a, b = (low - mu) / s, (mu - high) / s
        la, lb = special.log_ndtr(a), special.log_ndtr(b)
        ra, rb = np.exp(-0.5 * a * a - 0.5 * np.log(2.0 * np.pi) - la), np.exp(-0.5 * b * b - 0.5 * np.log(2.0 * np.pi) - lb)
        q = s2 - 2.0 * mu * s1 + n * mu * mu
        value = -(n_low * la + n_high * lb - n * log_s - q / (2.0 * s * s))
        d_mu = -(-n_low * ra / s + n_high * rb / s + (s1 - n * mu) / (s * s))
        d_log_s = -(-n_low * ra * a - n_high * rb * b - n + q / (s * s))
        return value, np.array([d_mu, d_log_s])

    spread = np.sqrt(max(s2 / max(n, 1) - (s1 / max(n, 1)) ** 2, 1e-12))
    best = optimize.minimize(nll, [low, np.log(spread)], jac=True, method="BFGS")
    return float(best.x[0]), float(np.exp(best.x[1]))


def censored_moments(mu: ArrayLike, sigma: ArrayLike, floor: SkyFloor) -> tuple[F64, F64, F64]:
    """(E[Y], ∂E[Y]/∂μ, Var Y) of pixels whose unclipped value is N(``mu``, ``sigma``²) (DN) read through ``floor``
    (eqs. K1, K2)."""
    mu, s = np.asarray(mu, dtype=np.float64), np.asarray(sigma, dtype=np.float64)
    L, c = floor.level_dn, floor.threshold_dn
    z = (mu - c) / s
    cdf, pdf = special.ndtr(z), np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)
    above = mu - L
    mean = above * cdf + s * pdf
    second = above * above * cdf + 2.0 * above * s * pdf + s * s * (cdf - z * pdf)
    return L + mean, cdf + (c - L) * pdf / s, np.maximum(second - mean * mean, 1e-12 * s * s)


__all__ = ["SkyFloor", "censored_moments", "sky_floor"]
