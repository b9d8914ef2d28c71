"""Analytic two-body propagation by universal variables (any conic: ellipse, parabola, hyperbola).

This is the independent truth for the numerical propagator in :mod:`filter.dynamics` and for the
synthetic trajectories of :mod:`filter.synthetic`: it solves Kepler's equation in the universal
anomaly χ by Newton iterations and applies the Lagrange f and g coefficients, with no numerical
integration at all.

Maths (Curtis, *Orbital Mechanics for Engineering Students*, 3rd ed., §3.7, eqs. 3.49, 3.66–3.69;
Vallado, *Fundamentals of Astrodynamics*, Algorithm 8; Conway 1986 for Laguerre's iteration):

    α = 2/r₀ − v₀²/μ,   z = α χ²
    √μ Δt = (r₀·v₀ / √μ) χ² C(z) + (1 − α r₀) χ³ S(z) + r₀ χ          (Kepler, universal form)
    f = 1 − χ² C / r₀,   g = Δt − χ³ S / √μ,   r = f r₀ + g v₀
    ḟ = √μ / (r r₀) (α χ³ S − χ),   ġ = 1 − χ² C / r

with the Stumpff functions C(z), S(z).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def stumpff(z: ArrayLike) -> tuple[F64, F64]:
    """Stumpff functions C(z), S(z) (vectorised); series near z = 0 to avoid cancellation."""
    z = np.asarray(z, dtype=np.float64)
    C = np.empty_like(z)
    S = np.empty_like(z)
    small = np.abs(z) < 1e-3
    pos = (z > 0) & ~small
    neg = (z < 0) & ~small
    zs = z[small]
    C[small] = 0.5 - zs / 24.0 + zs**2 / 720.0 - zs**3 / 40320.0
    S[small] = 1.0 / 6.0 - zs / 120.0 + zs**2 / 5040.0 - zs**3 / 362880.0
    sz = np.sqrt(z[pos])
    C[pos] = (1.0 - np.cos(sz)) / z[pos]
    S[pos] = (sz - np.sin(sz)) / sz**3
    sz = np.sqrt(-z[neg])
    C[neg] = (np.cosh(sz) - 1.0) / -z[neg]
    S[neg] = (np.sinh(sz) - sz) / sz**3
    return C, S


def kepler_propagate(x0: ArrayLike, dt_s: ArrayLike, gm: float, *, tol: float = 1e-12, max_iter: int = 60) -> F64:
    """Two-body states (N, 6) at times ``dt_s`` (N,), s, after the state ``x0`` (6,) = (r m, v m/s).

    Raises
    ------
    ValueError
        If ``x0`` is not 6 finite numbers, ``gm`` is not positive, or Newton does not converge.
    """
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (6,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"kepler_propagate: x0 must be 6 finite numbers, got shape {x0.shape}")
    if not gm > 0:
        raise ValueError(f"kepler_propagate: gm must be positive, got {gm!r}")
    dt = np.atleast_1d(np.asarray(dt_s, dtype=np.float64))
    r0v, v0v = x0[:3], x0[3:]
    r0 = float(np.linalg.norm(r0v))
    sqmu = np.sqrt(gm)
    alpha = 2.0 / r0 - float(v0v @ v0v) / gm
    sigma0 = float(r0v @ v0v) / sqmu
    chi = sqmu * dt / r0  # ellipse/parabola start; Laguerre's iteration converges from it
    if alpha < -1e-12:  # hyperbola: Vallado's logarithmic start avoids cosh overflow on long arcs
        a = 1.0 / alpha
        sgn = np.where(dt >= 0, 1.0, -1.0)
        den = r0v @ v0v + sgn * np.sqrt(-gm * a) * (1.0 - r0 * alpha)
        arg = np.abs(-2.0 * gm * alpha * dt / den)
        chi = np.where(arg > 1.0, sgn * np.sqrt(-a) * np.log(np.maximum(arg, 1.0)), chi)
    n = 5.0  # Laguerre–Conway order (Conway 1986)
    done = np.zeros(dt.shape, dtype=bool)
    for _ in range(max_iter):
        z = alpha * chi**2
        C, S = stumpff(z)
        F = sigma0 * chi**2 * C + (1.0 - alpha * r0) * chi**3 * S + r0 * chi - sqmu * dt  # Kepler residual
        dF = sigma0 * chi * (1.0 - z * S) + (1.0 - alpha * r0) * chi**2 * C + r0  # = r(χ) > 0
        d2F = sigma0 * (1.0 - z * C) + (1.0 - alpha * r0) * chi * (1.0 - z * S)  # = dr/dχ
        root = np.sqrt(np.abs((n - 1.0) ** 2 * dF**2 - n * (n - 1.0) * F * d2F))
        step = n * F / (dF + np.sign(dF) * root)
        chi = np.where(done, chi, chi - step)  # freeze converged entries so round-off cannot undo them
        done |= np.abs(step) <= tol * np.maximum(1.0, np.abs(chi))
        if np.all(done):
            break
    else:
        raise ValueError("kepler_propagate: universal Kepler equation did not converge")
    z = alpha * chi**2
    C, S = stumpff(z)
    f = 1.0 - chi**2 / r0 * C
    g = dt - chi**3 * S / sqmu
    r = f[:, None] * r0v + g[:, None] * v0v
    rn = np.linalg.norm(r, axis=1)
    fd = sqmu / (rn * r0) * (alpha * chi**3 * S - chi)
    gd = 1.0 - chi**2 / rn * C
    v = fd[:, None] * r0v + gd[:, None] * v0v
    return np.concatenate([r, v], axis=1)
