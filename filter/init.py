"""Filter initialisation: from a dataset prior, or from the first measurement(s).

Position from one measurement, inertial frame (R_ic = R_cam_from_inertialᵀ):

- horizon vector available (finite ``position_cam_m``):  r = −R_ic p,
  P_rr = R_ic (Σ_p + A(p)) R_icᵀ, A the attitude-error term of :mod:`filter.models`;
- else LOS + range, ρ from ``range_m`` or, failing that, from the apparent radius of a sphere of
  the body's mean radius, ρ = R / sin α with σ_ρ = ρ σ_α / tan α (Mortari et al., eqs. 39–41):
  r = −ρ R_ic m,  P_rr = R_ic (ρ² (Σ_m + A(m)) + σ_ρ² m mᵀ) R_icᵀ; a shape-free measurement's
  limb-offset sensitivities give G = ∂r/∂b = −R_ic (ρ ∂m/∂b − m ρ/tan α ∂α/∂b) (bias states below;
  the consider term is removed from P_rr by blocks, across and along the LOS, as P_rr has no
  LOS–range correlation).

Velocity, documented initial covariance:

- ``TWO_FRAMES`` (default): from positions r₁, r₂ of the first two usable frames Δt apart, the
  state is set at the second: v₂ = (r₂ − r₁)/Δt + ½ a(r₂) Δt (Taylor to second order), with
  P_rr = P₂, P_rv = P₂/Δt, P_vv = (P₁ + P₂)/Δt² (the first-order propagation of both position
  errors; the neglected third-order term |ȧ| Δt²/6, ȧ the two-body jerk, is added as a variance per axis);
- ``MEASUREMENT_PRIOR_VELOCITY``: position from the first usable frame, velocity from
  ``InitConfig.velocity_mps`` with an isotropic ``velocity_sigma_mps``, uncorrelated;
- ``PRIOR``: a full :class:`Prior` (e.g. from the dataset's header or a ground solution).

Limb-offset bias states (``NavConfig.limb_bias_states``).  A horizon fix is p = p_true + S b + w
(``Measurement.position_bias_sensitivity_m_per_px`` S, offsets b ~ N(0, P_c = ``Measurement.offset_cov_px2``), white w with
the covariance of :func:`filter.models.white_position_covariance`).  The states are the offsets in units of the
frame's own P_c: b = L (√f c + √(1 − f) g), L = P_c^½ (:func:`filter.models.covariance_square_root`), c, g ~ N(0, I)
(:mod:`filter.ekf`), so the fix's inertial error is e_r = G L (√f c + √(1 − f) g) + u with G = R_ic S and
u ~ N(0, P_w).  The state starts at zero bias with the covariance of the linear map of the independent inputs: with
one fix, P = M diag(P_w, I, I) Mᵀ (+ the a-priori velocity variance); with two fixes, g₁ = ρ g₂ + n (first-order
Gauss–Markov, ρ = exp(−Δt/τ), n ~ N(0, (1 − ρ²) I)), each fix with its own L, and e_v = (e_r₂ − e_r₁)/Δt,
P = M diag(P_w₁, P_w₂, I, I, (1 − ρ²) I) Mᵀ (+ the jerk variance).  f = 0 drops c; with G = 0 this is the 6-state
covariance above, bordered.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.measure.measurement import Measurement

from filter.dynamics import DynamicsConfig, acceleration
from filter.models import (
    attitude_covariance,
    bias_sensitivity,
    consider_term,
    offset_covariance,
    psd_difference,
    unit_bias_jacobians,
    white_position_covariance,
)

F64 = NDArray[np.float64]


class InitMode(str, Enum):
    """How :class:`filter.ekf.NavFilter` obtains its first state."""

    TWO_FRAMES = "two_frames"
    MEASUREMENT_PRIOR_VELOCITY = "measurement_prior_velocity"
    PRIOR = "prior"


@dataclass(frozen=True)
class Prior:
    """State ``x`` (6,) (r m, v m/s; inertial, body-relative) and covariance ``P`` (6, 6) at ``t_ns``."""

    t_ns: int
    x: F64
    P: F64

    def __post_init__(self) -> None:
        x = np.asarray(self.x, dtype=np.float64)
        P = np.asarray(self.P, dtype=np.float64)
        if x.shape != (6,) or not np.isfinite(x).all():
            raise ValueError(f"Prior.x must be 6 finite numbers, got shape {x.shape}")
        if P.shape != (6, 6) or not np.isfinite(P).all() or not np.allclose(P, P.T, rtol=1e-9, atol=0):
            raise ValueError("Prior.P must be a finite symmetric 6×6 matrix")
        if np.linalg.eigvalsh(P).min() <= 0:
            raise ValueError("Prior.P must be positive definite")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "t_ns", int(self.t_ns))


@dataclass(frozen=True)
class InitConfig:
    """Initialisation options.

    Attributes
    ----------
    mode : InitMode
        ``TWO_FRAMES`` (default), ``MEASUREMENT_PRIOR_VELOCITY`` or ``PRIOR``.
    prior : Prior or None
        Required for ``PRIOR``.
    velocity_mps : (3,) tuple
        A-priori velocity for ``MEASUREMENT_PRIOR_VELOCITY``, inertial, m/s.
    velocity_sigma_mps : float
        Its isotropic one-sigma, m/s; make it cover the approach speed uncertainty (km/s when unknown).
    """

    mode: InitMode = InitMode.TWO_FRAMES
    prior: Prior | None = None
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_sigma_mps: float = 5e3

    def __post_init__(self) -> None:
        if self.mode is InitMode.PRIOR and self.prior is None:
            raise ValueError("InitConfig: mode PRIOR needs a prior")
        if not self.velocity_sigma_mps > 0:
            raise ValueError(f"InitConfig.velocity_sigma_mps must be positive, got {self.velocity_sigma_mps!r}")


@dataclass(frozen=True)
class PositionFix:
    """Inertial position ``r`` (3,), m, and covariance ``P`` (3, 3), m², from one measurement at ``t_ns``.

    ``P_white`` (3, 3) is the part of ``P`` without the limb-offset consider term, ``G`` (3, 3) = R_ic S
    the inertial position error per px of offset and ``offset_cov_px2`` (3, 3) the offsets' covariance P_c
    (module notes; P = P_white + G P_c Gᵀ, G zero when the measurement has no consider term).
    """

    t_ns: int
    r: F64
    P: F64
    P_white: F64
    G: F64
    offset_cov_px2: F64


def position_fix(meas: Measurement, R_cam_from_inertial: ArrayLike, mean_radius_m: float, *,
                 attitude_sigma_rad: float | ArrayLike = 0.0) -> PositionFix | None:
    """Position fix from one measurement (module notes), or None if it carries no usable position."""
    if not meas:
        return None
    R_ic = np.asarray(R_cam_from_inertial, dtype=np.float64).T
    p = np.asarray(meas.position_cam_m, dtype=np.float64)
    Sp = np.asarray(meas.position_cov_cam_m2, dtype=np.float64)
    if np.isfinite(p).all() and np.isfinite(Sp).all():
        A = attitude_covariance(p, attitude_sigma_rad)
        P = R_ic @ (Sp + A) @ R_ic.T
        Pw = R_ic @ (white_position_covariance(meas) + A) @ R_ic.T
        return PositionFix(int(meas.t_ns), -R_ic @ p, 0.5 * (P + P.T), 0.5 * (Pw + Pw.T),
                           R_ic @ bias_sensitivity(meas), offset_covariance(meas))
    m = np.asarray(meas.los_cam, dtype=np.float64)
    Sm = np.asarray(meas.los_cov, dtype=np.float64)
    if not (np.isfinite(m).all() and np.isfinite(Sm).all()):
        return None
    m = m / np.linalg.norm(m)
    Gc = np.zeros((3, 3))  # ∂p/∂b, camera frame
    if np.isfinite(meas.range_m) and np.isfinite(meas.range_sigma_m):
        rho, s_rho = float(meas.range_m), float(meas.range_sigma_m)
    elif np.isfinite(meas.apparent_radius_rad) and np.isfinite(meas.apparent_radius_sigma_rad):
        alpha = float(meas.apparent_radius_rad)
        rho = mean_radius_m / np.sin(alpha)  # Mortari et al. eq. 39
        s_rho = rho * float(meas.apparent_radius_sigma_rad) / np.tan(alpha)  # eq. 41
        L = np.asarray(meas.los_bias_sensitivity_per_px, dtype=np.float64)
        d_alpha = np.asarray(meas.radius_bias_sensitivity_rad_per_px, dtype=np.float64)
        if np.isfinite(L).all() and np.isfinite(d_alpha).all():
            Gc = rho * L - np.outer(m, rho / np.tan(alpha) * d_alpha)  # p = ρ m, ρ = R / sin α
    else:
        return None
    Pc = rho**2 * (Sm + attitude_covariance(m, attitude_sigma_rad)) + s_rho**2 * np.outer(m, m)
    P = R_ic @ Pc @ R_ic.T
    Pb = offset_covariance(meas) if Gc.any() else np.zeros((3, 3))
    # Pc has no LOS–range correlation (the Measurement carries none): remove the consider term block by block
    C = consider_term(Gc, Pb)
    along = np.outer(m, m)
    across = np.eye(3) - along
    Pw = R_ic @ psd_difference(Pc, across @ C @ across + along @ C @ along) @ R_ic.T
    return PositionFix(int(meas.t_ns), -rho * (R_ic @ m), 0.5 * (P + P.T), 0.5 * (Pw + Pw.T), -R_ic @ Gc, Pb)


def state_from_two_fixes(first: PositionFix, second: PositionFix, dyn: DynamicsConfig) -> Prior:
    """State and covariance at ``second.t_ns`` from two position fixes (module notes, ``TWO_FRAMES``).

    Raises
    ------
    ValueError
        If the fixes are not in strictly increasing time order.
    """
    dt = _fix_interval_s(first, second, "state_from_two_fixes")
    v, jerk = _two_fix_velocity(first, second, dyn, dt)
    P = np.zeros((6, 6))
    P[:3, :3] = second.P
    P[:3, 3:] = second.P / dt
    P[3:, :3] = second.P / dt
    P[3:, 3:] = (first.P + second.P) / dt**2 + jerk**2 * np.eye(3)
    return Prior(second.t_ns, np.concatenate([second.r, v]), 0.5 * (P + P.T))


def _fix_interval_s(first: PositionFix, second: PositionFix, caller: str) -> float:
    """Time from ``first`` to ``second``, s; ValueError naming ``caller`` unless it is positive."""
    dt = (second.t_ns - first.t_ns) * 1e-9
    if not dt > 0:
        raise ValueError(f"{caller}: fixes must be in increasing time, got Δt = {dt} s")
    return dt


def _two_fix_velocity(first: PositionFix, second: PositionFix, dyn: DynamicsConfig, dt: float) -> tuple[F64, float]:
    """v₂ to second order and the one-sigma of its neglected third-order term |ȧ| Δt²/6 (module notes)."""
    a = acceleration(second.r, dyn)
    v = (second.r - first.r) / dt + 0.5 * a * dt
    rn = np.linalg.norm(second.r)
    u = second.r / rn
    a_dot = -dyn.gm * (v - 3.0 * (u @ v) * u) / rn**3  # two-body jerk, d/dt(−μ r/|r|³)
    return v, float(np.linalg.norm(a_dot) * dt**2 / 6.0)


def _linear_map(M: F64, blocks: list[F64]) -> F64:
    """M diag(blocks) Mᵀ (independent 3 × 3 input blocks), symmetrised."""
    inputs = np.zeros((3 * len(blocks), 3 * len(blocks)))
    for k, block in enumerate(blocks):
        inputs[3 * k:3 * k + 3, 3 * k:3 * k + 3] = block
    P = M @ inputs @ M.T
    return 0.5 * (P + P.T)


def biased_state_from_two_fixes(first: PositionFix, second: PositionFix, dyn: DynamicsConfig,
                                tau_s: float, constant_fraction: float = 0.0) -> tuple[F64, F64]:
    """State [r, v, g] (9,) and covariance (9, 9) at ``second.t_ns`` with the unit limb-offset bias states, or
    [r, v, c, g] (12,) with a constant part (``constant_fraction`` f > 0).

    Each fix's offsets are b = L (√f c + √(1 − f) g) with its own L; the Gauss–Markov parts at the two fixes are
    correlated by ρ = exp(−Δt/τ): g₁ = ρ g₂ + n, n ~ N(0, (1 − ρ²) I) (module notes).

    Raises
    ------
    ValueError
        If the fixes are not in strictly increasing time order.
    """
    dt = _fix_interval_s(first, second, "biased_state_from_two_fixes")
    v, jerk = _two_fix_velocity(first, second, dyn, dt)
    rho = float(np.exp(-dt / tau_s))
    I, Z = np.eye(3), np.zeros((3, 3))
    C1, G1 = unit_bias_jacobians(first.G, first.offset_cov_px2, constant_fraction)  # ∂e_r/∂c, ∂e_r/∂g
    C2, G2 = unit_bias_jacobians(second.G, second.offset_cov_px2, constant_fraction)
    # inputs u₁, u₂, c, g₂, n; e_r₂ = C₂ c + G₂ g₂ + u₂, e_r₁ = C₁ c + G₁ (ρ g₂ + n) + u₁
    M = np.block([
        [Z, I, C2, G2, Z],
        [-I / dt, I / dt, (C2 - C1) / dt, (G2 - rho * G1) / dt, -G1 / dt],
        [Z, Z, I, Z, Z],
        [Z, Z, Z, I, Z],
    ])
    blocks = [first.P_white, second.P_white, I, I, (1.0 - rho**2) * I]
    if constant_fraction == 0:  # no constant part: drop c's row and column
        M = np.delete(np.delete(M, np.s_[6:9], axis=1), np.s_[6:9], axis=0)
        blocks = [blocks[i] for i in (0, 1, 3, 4)]
    P = _linear_map(M, blocks)
    P[3:6, 3:6] += jerk**2 * np.eye(3)
    return np.concatenate([second.r, v, np.zeros(M.shape[0] - 6)]), P


def biased_state_from_fix_and_velocity(fix: PositionFix, cfg: InitConfig, constant_fraction: float = 0.0) -> tuple[F64, F64]:
    """State [r, v, g] (9,) and covariance at ``fix.t_ns`` with the unit bias states (e_r = G L g + u, a-priori
    velocity); with a constant part (f > 0) [r, v, c, g] (12,) (module notes)."""
    I, Z = np.eye(3), np.zeros((3, 3))
    C, G = unit_bias_jacobians(fix.G, fix.offset_cov_px2, constant_fraction)
    if constant_fraction == 0:
        M = np.block([[I, Z, G], [Z, I, Z], [Z, Z, I]])
        blocks = [fix.P_white, cfg.velocity_sigma_mps**2 * I, I]
    else:
        M = np.block([[I, Z, C, G], [Z, I, Z, Z], [Z, Z, I, Z], [Z, Z, Z, I]])
        blocks = [fix.P_white, cfg.velocity_sigma_mps**2 * I, I, I]
    x = np.concatenate([fix.r, np.asarray(cfg.velocity_mps, dtype=np.float64), np.zeros(M.shape[0] - 6)])
    return x, _linear_map(M, blocks)


def state_from_fix_and_velocity(fix: PositionFix, cfg: InitConfig) -> Prior:
    """State at ``fix.t_ns`` from a position fix and the configured a-priori velocity (uncorrelated)."""
    P = np.zeros((6, 6))
    P[:3, :3] = fix.P
    P[3:, 3:] = cfg.velocity_sigma_mps**2 * np.eye(3)
    return Prior(fix.t_ns, np.concatenate([fix.r, np.asarray(cfg.velocity_mps, dtype=np.float64)]), P)
