"""Spacecraft dynamics about the target body, with the state-transition matrix.

State x = (r, v), (6,): spacecraft position (body centre → spacecraft, m) and velocity (m/s)
in the body-centred inertial frame.  The acceleration is

    a(r) = −μ r / |r|³                                                    (two-body)
         − (3/2) J₂ μ R² / |r|⁵ [(1 − 5 z²/|r|²) r + 2 z k],  z = r·k     (J₂, pole k)
         + μ_☉ [(s − r)/|s − r|³ − s/|s|³]                                 (Sun, third body)

(Vallado, *Fundamentals of Astrodynamics*, eqs. 8-30 (J₂) and 8-36 (third body); Montenbruck &
Gill, *Satellite Orbits*, eqs. 3.37 and 3.41) with its gradient G = ∂a/∂r written out in
:func:`acceleration_gradient`.  The state-transition matrix Φ(t, t₀) = ∂x(t)/∂x(t₀) obeys the
variational equations

    Φ̇ = A Φ,   A = [[0, I], [G(r), 0]],   Φ(t₀, t₀) = I                (Tapley, Schutz & Born,
                                                                        *Statistical OD*, eq. 4.2.10)

and is integrated with the state by :func:`scipy.integrate.solve_ivp` (42 equations).

Tuning: the defaults (DOP853, rtol 1e-10) keep the propagation error far below metre level over
days of a Mars approach; loosen ``rtol`` only if profiling shows the propagation dominates.
The Sun is held fixed at ``sun_position_m`` over the arc (its direction from Mars moves ≈1° a day;
the tidal term is ~10⁻⁶ of the central one at 10⁵ km), which is documented, not hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from opnav.bodies import Body

F64 = NDArray[np.float64]

GM_SUN = 1.32712440018e20
"""Sun's gravitational parameter, m³/s² (JPL DE430)."""

_I3 = np.eye(3)


@dataclass(frozen=True)
class DynamicsConfig:
    """Force model and integrator settings.

    Attributes
    ----------
    gm : float
        Central body's gravitational parameter, m³/s².
    j2 : float
        Unnormalised second zonal harmonic; 0 switches J₂ off.
    reference_radius_m : float
        Radius J₂ refers to, m.
    pole_inertial : (3,) tuple
        Unit spin axis of the body in the inertial frame (J₂ symmetry axis).
    sun_position_m : (3,) tuple or None
        Body centre → Sun, inertial, m, held constant over the arc; None switches the Sun off.
    gm_sun : float
        Sun's gravitational parameter, m³/s².
    rtol, atol_m : float
        solve_ivp relative tolerance and absolute position tolerance (m); the velocity and STM
        absolute tolerances are scaled from it.
    method : str
        solve_ivp explicit method ("DOP853" or "RK45").
    """

    gm: float
    j2: float = 0.0
    reference_radius_m: float = 0.0
    pole_inertial: tuple[float, float, float] = (0.0, 0.0, 1.0)
    sun_position_m: tuple[float, float, float] | None = None
    gm_sun: float = GM_SUN
    rtol: float = 1e-10
    atol_m: float = 1e-4
    method: str = "DOP853"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gm) and self.gm > 0):
            raise ValueError(f"DynamicsConfig.gm must be positive, got {self.gm!r}")
        k = np.asarray(self.pole_inertial, dtype=np.float64)
        if k.shape != (3,) or not np.isfinite(k).all() or abs(np.linalg.norm(k) - 1.0) > 1e-9:
            raise ValueError(f"DynamicsConfig.pole_inertial must be a unit 3-vector, got {self.pole_inertial!r}")
        if self.j2 and not self.reference_radius_m > 0:
            raise ValueError("DynamicsConfig.reference_radius_m must be positive when j2 is non-zero")
        if self.sun_position_m is not None:
            s = np.asarray(self.sun_position_m, dtype=np.float64)
            if s.shape != (3,) or not np.isfinite(s).all() or not np.linalg.norm(s) > 0:
                raise ValueError(f"DynamicsConfig.sun_position_m must be a finite non-zero 3-vector, got {self.sun_position_m!r}")
        if self.method not in ("DOP853", "RK45"):
            raise ValueError(f"DynamicsConfig.method must be 'DOP853' or 'RK45', got {self.method!r}")

    @classmethod
    def for_body(cls, body: Body, *, use_j2: bool = True, sun_position_m: ArrayLike | None = None,
                 pole_inertial: ArrayLike = (0.0, 0.0, 1.0)) -> DynamicsConfig:
        """Force model of a catalogue body: its GM, optionally its J₂ about ``pole_inertial``, and the Sun."""
        return cls(
            gm=body.gm,
            j2=body.j2 if use_j2 else 0.0,
            reference_radius_m=body.reference_radius_m,
            pole_inertial=tuple(float(c) for c in np.asarray(pole_inertial, dtype=float)),
            sun_position_m=None if sun_position_m is None else tuple(float(c) for c in np.asarray(sun_position_m, dtype=float)),
        )


def acceleration_and_gradient(r: ArrayLike, cfg: DynamicsConfig) -> tuple[F64, F64]:
    """Acceleration a (3,), m/s², and gravity gradient G = ∂a/∂r (3, 3), 1/s², at inertial ``r`` (3,), m.

    The J₂ gradient is d/dr of c r⁻⁵ [(1 − 5 z²/r²) r + 2 z k], c = −(3/2) J₂ μ R²:
    c r⁻⁵ [(1 − 5z²/r²) I − 5 (1 − 7z²/r²) r rᵀ/r² − 10 z (r kᵀ + k rᵀ)/r² + 2 k kᵀ].
    """
    r = np.asarray(r, dtype=np.float64)
    rn2 = float(r @ r)
    rn = np.sqrt(rn2)
    rr = np.outer(r, r) / rn2
    k0 = -cfg.gm / (rn2 * rn)
    a = k0 * r  # two-body
    G = k0 * (_I3 - 3.0 * rr)
    if cfg.j2:
        k = np.asarray(cfg.pole_inertial)
        zr = float(r @ k) / rn  # z / r
        c = -1.5 * cfg.j2 * cfg.gm * cfg.reference_radius_m**2 / rn**5
        a = a + c * ((1.0 - 5.0 * zr * zr) * r + 2.0 * zr * rn * k)  # Vallado eq. 8-30 in vector form
        rk = np.outer(r, k) / rn
        G = G + c * ((1.0 - 5.0 * zr * zr) * _I3 - 5.0 * (1.0 - 7.0 * zr * zr) * rr
                     - 10.0 * zr * (rk + rk.T) + 2.0 * np.outer(k, k))
    if cfg.sun_position_m is not None:
        sv = np.asarray(cfg.sun_position_m)
        d = sv - r
        dn = np.linalg.norm(d)
        a = a + cfg.gm_sun * (d / dn**3 - sv / np.linalg.norm(sv) ** 3)  # Vallado eq. 8-36
        G = G - cfg.gm_sun / dn**3 * (_I3 - 3.0 * np.outer(d, d) / dn**2)
    return a, G


def acceleration(r: ArrayLike, cfg: DynamicsConfig) -> F64:
    """Acceleration (3,), m/s², at inertial position ``r`` (3,), m (module equation)."""
    return acceleration_and_gradient(r, cfg)[0]


def acceleration_gradient(r: ArrayLike, cfg: DynamicsConfig) -> F64:
    """Gravity gradient G = ∂a/∂r (3, 3), 1/s², at inertial position ``r`` (3,), m."""
    return acceleration_and_gradient(r, cfg)[1]


def _rhs(_t: float, y: F64, cfg: DynamicsConfig) -> F64:
    r = y[:3]
    Phi = y[6:].reshape(6, 6)
    if cfg.j2 or cfg.sun_position_m is not None:
        a, G = acceleration_and_gradient(r, cfg)
    else:  # two-body only: the same formulas, inlined because this runs ~10² times per step
        rn2 = float(r @ r)
        k = -cfg.gm / (rn2 * np.sqrt(rn2))
        a = k * r
        G = k * (_I3 - (3.0 / rn2) * np.outer(r, r))
    out = np.empty(42)
    out[:3] = y[3:6]
    out[3:6] = a
    dPhi = out[6:].reshape(6, 6)
    dPhi[:3] = Phi[3:]  # Φ̇ = A Φ with A = [[0, I], [G, 0]]
    dPhi[3:] = G @ Phi[:3]
    return out


@dataclass(frozen=True)
class Propagation:
    """State ``x`` (6,) after ``dt_s`` seconds and the state-transition matrix ``stm`` (6, 6) = ∂x/∂x₀."""

    x: F64
    stm: F64
    dt_s: float
    n_rhs: int


def propagate(x0: ArrayLike, dt_s: float, cfg: DynamicsConfig) -> Propagation:
    """Propagate the state ``x0`` (6,) by ``dt_s`` seconds (either sign) with its STM.

    Raises
    ------
    ValueError
        If ``x0`` is not 6 finite numbers, or the integrator fails (e.g. the orbit hits the centre).
    """
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.shape != (6,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"propagate: x0 must be 6 finite numbers, got {np.asarray(x0).tolist()!r}")
    dt_s = float(dt_s)
    if not np.isfinite(dt_s):
        raise ValueError(f"propagate: dt_s must be finite, got {dt_s!r}")
    if dt_s == 0.0:
        return Propagation(x0.copy(), np.eye(6), 0.0, 0)
    y0 = np.concatenate([x0, np.eye(6).ravel()])
    # absolute tolerances: position in m, velocity scaled by the orbital rate, STM entries tiny so rtol governs
    scale_v = np.sqrt(cfg.gm / float(x0[:3] @ x0[:3]) ** 1.5)
    atol = np.concatenate([np.full(3, cfg.atol_m), np.full(3, cfg.atol_m * scale_v), np.full(36, 1e-12)])
    sol = solve_ivp(_rhs, (0.0, dt_s), y0, method=cfg.method, rtol=cfg.rtol, atol=atol, args=(cfg,))
    if not sol.success:
        raise ValueError(f"propagate: integration over {dt_s:.6g} s failed: {sol.message}")
    y = sol.y[:, -1]
    return Propagation(y[:6].copy(), y[6:].reshape(6, 6).copy(), dt_s, int(sol.nfev))
