"""Navigation EKF: filterpy's ExtendedKalmanFilter driven one frame at a time.

Each call of :meth:`NavFilter.process` is one step:

1. **Predict** to the frame time t_k (integer ns; any cadence, gaps, repeated times) with our own
   propagation: x⁻ = φ(x⁺_{k−1}, Δt), F = Φ(t_k, t_{k−1}) from the variational equations
   (:mod:`filter.dynamics`), P⁻ = F P⁺ Fᵀ + Q with SNC Q (:mod:`filter.process_noise`).  filterpy's
   ``predict`` (x = F x) and ``predict_update`` (linearises at the pre-prediction state,
   rlabbe/filterpy#271) are not used; we set ``x``, ``P``, ``F``, ``Q`` and the priors explicitly.
2. **Gate**: innovation y = z − h(x⁻), S = H P⁻ Hᵀ + R, NIS ε = yᵀ S⁻¹ y (Bar-Shalom et al.,
   *Estimation with Applications to Tracking and Navigation*, eq. 5.4.1-6).  The update is skipped
   when ε > χ²_m(p_gate); the step is then a predict-only step flagged ``rejected`` with the reason.
3. **Update** with ``ExtendedKalmanFilter.update(z, HJacobian, Hx, R)`` — the analytic Jacobian of
   :mod:`filter.models`, R from the frame's own measurement covariance, Joseph-form covariance
   P⁺ = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ (filterpy's update implements exactly this form).

Limb-offset bias states (``NavConfig.limb_bias_states``).  The horizon solve's systematic limb
offsets b = (b₀, b₁, b₂) px (covariance P_c = ``Measurement.offset_cov_px2``: eq. H4 of :mod:`opnav.measure.horizon`
and the persistent pattern's share, eq. H6) are the same scene effect from frame to frame, so treating their
share S P_c Sᵀ of the covariance as white noise averages a bias down by √N.  The offsets' size changes along a pass
(a 20 px disk's offset σ is several times a 400 px disk's), so the states are the offsets in units of each frame's
own P_c: b_k = L_k g_k, L_k = P_c,k^½ (:func:`filter.models.covariance_square_root`), g ~ N(0, I) first-order
Gauss–Markov, ġ = −g/τ + white, Φ_gg = e^{−Δt/τ} I, Q_gg = (1 − e^{−2Δt/τ}) I (τ = inf: a random constant).  Each
frame's b then has exactly its own P_c and the correlation of successive frames' offsets is the states' (where the
offsets' source changes, ``Measurement.offset_regime``, the states are drawn anew from N(0, I): on this project's Moon
approach the limb-profile fit's fine albedo model takes over at 40 px, the texture's offsets change sign, and bias
states carried across had thrown the position 2–3σ the other way, filter NEES 5.5 against a one-run band to 5.0); a bias
state in pixels with one Σ_b for the pass would either under-state the early frames or keep the late ones' position
σ at the early frames' offset σ.  x = [r, v, g] (9,); the prior is g ~ N(0, I), correlated with the initial position
as in :mod:`filter.init`.  With ``limb_bias_constant_fraction`` f > 0 the offset is b_k = L_k (√f c + √(1 − f) g_k),
c ~ N(0, I) a random constant (the part of the scene's offset that persists over the whole pass): x = [r, v, c, g]
(12,), Φ_cc = I, Q_cc = 0.  The measurement is z = h(r) + J S b + w with J = ∂z/∂p
(:func:`filter.models.model_from_position_jacobian`, I for the position model), so ∂z/∂(c, g) = J S L_k (√f, √(1 − f)),
and the white R of :func:`filter.models.with_bias_states`.  With the option off the filter is the 6-state one above.

A frame without a (usable) measurement is a predict-only step.  Every step returns an immutable
:class:`FilterStep` with prior and posterior, innovation, S, NIS and the gate decision; the filter
keeps them (``keep_steps=True``, the default) for RTS smoothing (:func:`filter.smoother.rts_smooth`).
:meth:`NavFilter.summary` comes from running counts and sums, so it is the same with
``keep_steps=False`` (flat memory on long replays: about 2 KiB per step is not kept).  The
``keep_steps`` attribute may be switched off later (steps already kept stay).

Tuning: ``gate_probability`` 0.9973 (3σ-equivalent) rejects gross outliers while losing 0.27 % of
good frames; ``accel_psd_m2_s3`` per :mod:`filter.process_noise`; ``attitude_sigma_rad`` is the star
tracker's one-sigma per axis (R inflation, :mod:`filter.models`).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike, NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.frame import Frame, rotation_from_quat
from opnav.measure.measurement import Measurement
from opnav.stats import chi2_gate, mean_chi2_band

from filter.dynamics import DynamicsConfig, propagate
from filter.init import (
    InitConfig,
    InitMode,
    PositionFix,
    biased_state_from_fix_and_velocity,
    biased_state_from_two_fixes,
    position_fix,
    state_from_fix_and_velocity,
    state_from_two_fixes,
)
from filter.models import (
    GeometryError,
    ModelKind,
    ModelMeasurement,
    ViewGeometry,
    attitude_sigmas,
    measurement_jacobian,
    offset_covariance,
    predict_measurement,
    to_model_measurement,
    unit_bias_jacobians,
    with_bias_states,
)
from filter.process_noise import snc_process_noise

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class NavConfig:
    """Filter options.

    Attributes
    ----------
    model : ModelKind
        Measurement model: (a) ``LOS_DIAMETER``, (b) ``PIXEL_RADIUS`` or (c) ``POSITION``.
    accel_psd_m2_s3 : float
        SNC white-acceleration PSD, m²/s³ (velocity variance grows by q per second).
    gate_probability : float
        χ² probability of the NIS gate; an update with NIS above χ²_m(p) is rejected.  1.0 disables gating.
    attitude_sigma_rad : float or (3,) tuple
        One-sigma attitude knowledge error, rad, isotropic or about the camera x, y, z axes (roll
        about the boresight last), added to R (0: attitude taken as exact).  Set it from the star
        tracker's (or the dataset's) attitude error budget.
    use_j2 : bool
        Include the body's J₂ (about ``pole_inertial``) in the dynamics.
    pole_inertial : (3,) tuple
        Unit spin axis of the body, inertial frame.
    sun_position_m : (3,) tuple or None
        Body → Sun, inertial, m, for the third-body term; None leaves the Sun out.
    init : InitConfig
        Initialisation (see :mod:`filter.init`).
    max_consecutive_rejections : int
        After this many consecutive rejected updates the state is taken as lost (a diverged filter
        gates every frame and never recovers): the filter re-initialises from the rejected frame's
        position fix and the next usable one (two-frame, or fix + a-priori velocity in
        ``MEASUREMENT_PRIOR_VELOCITY`` mode).  0 disables the reset.
    limb_bias_states : bool
        Estimate the limb-offset biases as states (3 per part, in units of each frame's offset covariance: module
        notes); off: 6 states, the consider term stays in R.
    limb_bias_tau_s : float
        Gauss–Markov correlation time of g, s (> 0; inf: random constant).
    limb_bias_constant_fraction : float
        f in [0, 1): the fraction of each offset variance that is a random constant over the pass
        (module notes; 0: b is Gauss–Markov alone, 9 states).
    """

    model: ModelKind = ModelKind.LOS_DIAMETER
    accel_psd_m2_s3: float = 1e-14
    gate_probability: float = 0.9973
    attitude_sigma_rad: float | tuple[float, float, float] = 0.0
    use_j2: bool = False
    pole_inertial: tuple[float, float, float] = (0.0, 0.0, 1.0)
    sun_position_m: tuple[float, float, float] | None = None
    init: InitConfig = field(default_factory=InitConfig)
    max_consecutive_rejections: int = 5
    limb_bias_states: bool = False
    limb_bias_tau_s: float = float("inf")
    limb_bias_constant_fraction: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "model", ModelKind(self.model))
        if not 0.0 < self.gate_probability <= 1.0:
            raise ValueError(f"NavConfig.gate_probability must be in (0, 1], got {self.gate_probability!r}")
        if int(self.max_consecutive_rejections) != self.max_consecutive_rejections or self.max_consecutive_rejections < 0:
            raise ValueError(f"NavConfig.max_consecutive_rejections must be an integer ≥ 0, got {self.max_consecutive_rejections!r}")
        try:
            sig = attitude_sigmas(self.attitude_sigma_rad)
        except ValueError as exc:
            raise ValueError(f"NavConfig.{exc}") from None
        object.__setattr__(self, "attitude_sigma_rad", float(sig[0]) if np.ndim(self.attitude_sigma_rad) == 0 else tuple(sig.tolist()))
        if not (np.isfinite(self.accel_psd_m2_s3) and self.accel_psd_m2_s3 >= 0):
            raise ValueError(f"NavConfig.accel_psd_m2_s3 must be finite and ≥ 0, got {self.accel_psd_m2_s3!r}")
        if not self.limb_bias_tau_s > 0:
            raise ValueError(f"NavConfig.limb_bias_tau_s must be > 0 (inf: random constant), got {self.limb_bias_tau_s!r}")
        if not 0.0 <= self.limb_bias_constant_fraction < 1.0:
            raise ValueError(f"NavConfig.limb_bias_constant_fraction must be in [0, 1), got {self.limb_bias_constant_fraction!r}")

    @property
    def bias_blocks(self) -> int:
        """Number of 3-vectors of bias states: 0 (off), 1 (g Gauss–Markov) or 2 (c constant, g Gauss–Markov)."""
        return 0 if not self.limb_bias_states else 1 + (self.limb_bias_constant_fraction > 0)


@lru_cache(maxsize=64)
def nis_gate(probability: float, dof: int) -> float:
    """χ²_dof quantile at ``probability``: the NIS above which an update is rejected (inf for probability 1)."""
    return chi2_gate(dof, probability)


def _biased_h_and_H(x: F64, mm: ModelMeasurement, geom: ViewGeometry, JS: F64) -> tuple[F64, F64]:
    """h(x) = h(r) + J S b and H = [∂h/∂(r, v), J S] (m, n) for a state with k = JS.shape[1] bias
    states after (r, v) (k = 0: the 6-state model unchanged)."""
    return (predict_measurement(x[:6], mm, geom) + JS @ x[6:],
            np.hstack([measurement_jacobian(x[:6], mm, geom), JS]))


def _nan(*shape: int) -> F64:
    return np.full(shape, np.nan)


@dataclass(frozen=True)
class FilterStep:
    """One filter step (one frame).

    ``status`` is ``"waiting"`` (not initialised yet), ``"initialised"`` (also after a reset),
    ``"updated"``, ``"predicted"`` (no usable measurement) or ``"rejected"`` (gated; code
    ``"gated_nis_reset"`` when it triggered a re-initialisation); ``code`` is a short
    machine-readable reason (``""`` when updated), ``reason`` the human-readable one.
    States are (r m, v m/s), inertial, body-relative, followed by the unit limb-offset bias states (g, or c and g;
    dimensionless, module notes) when ``NavConfig.limb_bias_states`` is on (n = 9, or 12 with a constant part, else n = 6); arrays are NaN where a quantity does not
    exist for the step (e.g. the innovation of a predict-only step).
    """

    index: int
    t_ns: int
    status: str
    code: str
    reason: str
    model: str
    dt_s: float
    x_prior: F64  # (n,)
    P_prior: F64  # (n, n)
    x_post: F64  # (n,)
    P_post: F64  # (n, n)
    stm: F64  # (n, n) Φ from the previous step's posterior time to t_ns
    Q: F64  # (n, n)
    z: F64  # (m,)
    z_pred: F64  # (m,) h(x⁻)
    innovation: F64  # (m,) z − h(x⁻)
    S: F64  # (m, m)
    nis: float
    gate_threshold: float
    gated: bool

    @property
    def has_state(self) -> bool:
        return self.status != "waiting"

    @property
    def sigma_position_m(self) -> F64:
        """Posterior one-sigma per position axis (3,), m."""
        return np.sqrt(np.diag(self.P_post)[:3])


@dataclass(frozen=True)
class FilterSummary:
    """End-of-run statistics.

    ``counts`` maps step status to the number of steps; ``reasons`` maps each non-update code
    (``"no_measurement"``, ``"gated_nis"``, ``"measurement_<status>"``, ``"missing_<field>"``, …) to
    its count.  ``mean_nis`` is over updated steps (dimension ``nis_dof`` each) with its two-sided
    95 % χ² bounds ``mean_nis_bounds``.
    """

    n_steps: int
    counts: dict[str, int]
    reasons: dict[str, int]
    n_updates: int
    n_rejected: int
    mean_nis: float
    nis_dof: int
    mean_nis_bounds: tuple[float, float]
    final_t_ns: int
    final_x: F64
    final_P: F64


class NavFilter:
    """Frame-by-frame navigation filter around :class:`filterpy.kalman.ExtendedKalmanFilter`.

    Examples
    --------
    >>> nav = NavFilter(NavConfig(model=ModelKind.LOS_DIAMETER), get_body("Mars"))   # doctest: +SKIP
    >>> for frame, meas in zip(frames, measurements):                                  # doctest: +SKIP
    ...     step = nav.process_frame(frame, meas)
    >>> nav.summary()                                                                  # doctest: +SKIP
    """

    def __init__(self, config: NavConfig, body: Body, *, keep_steps: bool = True) -> None:
        self.config = config
        self.keep_steps = bool(keep_steps)
        self.body = body
        self.dynamics = DynamicsConfig.for_body(
            body, use_j2=config.use_j2, sun_position_m=config.sun_position_m, pole_inertial=config.pole_inertial
        )
        self._k = config.bias_blocks
        self._n = 6 + 3 * self._k
        self._ekf = ExtendedKalmanFilter(dim_x=self._n, dim_z=3)  # all three models are 3-vectors
        self._t_ns: int | None = None
        self._pending_fix: PositionFix | None = None
        self._n_rejected_in_row = 0
        self._offset_regime = ""  # the Measurement.offset_regime the bias states describe
        self._steps: list[FilterStep] = []
        self._n_steps = 0
        self._last_t_ns: int | None = None
        self._counts: Counter[str] = Counter()
        self._reasons: Counter[str] = Counter()
        self._nis_sum = 0.0
        self._nis_dof = 0
        self._last_with_state: FilterStep | None = None
        if config.init.mode is InitMode.PRIOR:
            prior = config.init.prior
            self._set_state(prior.t_ns, prior.x, prior.P)

    @property
    def steps(self) -> tuple[FilterStep, ...]:
        """Every step so far (empty when the filter was made with ``keep_steps=False``)."""
        return tuple(self._steps)

    @property
    def initialised(self) -> bool:
        return self._t_ns is not None

    def _set_state(self, t_ns: int, x: F64, P: F64) -> None:
        """Set the state; a 6-state ``x``, ``P`` gets zero bias states with their prior N(0, I) when bias states are on."""
        x = np.asarray(x, dtype=np.float64).ravel()
        P = np.asarray(P, dtype=np.float64)
        if x.shape[0] < self._n:
            k = self._n - x.shape[0]
            x = np.concatenate([x, np.zeros(k)])
            P = np.block([[P, np.zeros((P.shape[0], k))], [np.zeros((k, P.shape[0])), np.eye(k)]])
        self._t_ns = int(t_ns)
        self._ekf.x = x.reshape(self._n, 1).copy()
        self._ekf.P = P.copy()

    def process_frame(self, frame: Frame, measurement: Measurement | None) -> FilterStep:
        """:meth:`process` with the time, measured attitude, body orientation and camera of a Frame."""
        return self.process(frame.t_ns, measurement, frame.q_inertial_from_cam, frame.camera,
                            q_inertial_from_body=frame.q_inertial_from_body)

    def process(self, t_ns: int, measurement: Measurement | None, q_inertial_from_cam: ArrayLike, camera: Camera,
                *, q_inertial_from_body: ArrayLike | None = None) -> FilterStep:
        """Run one step at ``t_ns`` (ns) with an optional measurement.

        Parameters
        ----------
        t_ns : int
            Frame time, ns; must not decrease between calls (the first step may precede a prior).
        measurement : Measurement or None
            None (or a failed measurement) makes a predict-only step.
        q_inertial_from_cam : (4,) (x, y, z, w)
            The frame's measured attitude (the one the measurement is expressed in).
        camera : Camera
        q_inertial_from_body : (4,) or None
            Body orientation for the apparent-size models; None treats the body as a sphere of its mean radius.

        Raises
        ------
        ValueError
            If time goes backwards, or a quaternion is not a finite unit quaternion.
        """
        t_ns = int(t_ns)
        R_ci = rotation_from_quat(q_inertial_from_cam, what="q_inertial_from_cam").inv().as_matrix()
        R_bi = None
        if q_inertial_from_body is not None:
            R_bi = rotation_from_quat(q_inertial_from_body, what="q_inertial_from_body").inv().as_matrix()
        last_t = self._last_t_ns  # a prior may be later than the first frame
        if last_t is not None and t_ns < last_t:
            raise ValueError(f"NavFilter.process: time went backwards ({t_ns} ns after {last_t} ns)")
        if measurement is not None and int(measurement.t_ns) != t_ns:
            raise ValueError(f"NavFilter.process: measurement time {measurement.t_ns} ns differs from frame time {t_ns} ns")
        geom = ViewGeometry(R_ci, camera, np.asarray(self.body.radii_m), R_bi)
        if not self.initialised:
            step = self._try_initialise(t_ns, measurement, R_ci)
        else:
            step = self._predict_update(t_ns, measurement, geom)
        self._account(step)
        return step

    def _account(self, step: FilterStep) -> None:
        """Running statistics for :meth:`summary`; the step itself is kept only with ``keep_steps``."""
        self._n_steps += 1
        self._last_t_ns = step.t_ns
        self._counts[step.status] += 1
        if step.status in ("predicted", "rejected", "waiting"):
            self._reasons[step.code] += 1
        if step.status == "updated":
            if not self._nis_dof:
                self._nis_dof = int(step.innovation.shape[0])
            self._nis_sum += step.nis
        if step.has_state:
            self._last_with_state = step
        if self.keep_steps:
            self._steps.append(step)

    def _record(self, t_ns: int, status: str, code: str, reason: str, **kw) -> FilterStep:
        m, n = 3, self._n
        base = dict(
            dt_s=0.0, x_prior=_nan(n), P_prior=_nan(n, n), x_post=_nan(n), P_post=_nan(n, n), stm=_nan(n, n),
            Q=_nan(n, n), z=_nan(m), z_pred=_nan(m), innovation=_nan(m), S=_nan(m, m), nis=float("nan"),
            gate_threshold=float("nan"), gated=False,
        )
        base.update(kw)
        return FilterStep(self._n_steps, t_ns, status, code, reason, self.config.model.value, **base)

    def _try_initialise(self, t_ns: int, meas: Measurement | None, R_ci: F64) -> FilterStep:
        cfg = self.config
        if meas is None or not meas:
            why = "no measurement" if meas is None else f"measurement status {meas.status!r}: {meas.reason}"
            return self._record(t_ns, "waiting", "no_measurement" if meas is None else f"measurement_{meas.status}",
                                f"waiting for initialisation: {why}")
        fix = position_fix(meas, R_ci, self.body.mean_radius_m, attitude_sigma_rad=cfg.attitude_sigma_rad)
        if fix is None:
            return self._record(t_ns, "waiting", "no_position", "waiting for initialisation: measurement gives no position")
        if cfg.init.mode is InitMode.MEASUREMENT_PRIOR_VELOCITY:
            first = fix
            if cfg.limb_bias_states:
                x, P = biased_state_from_fix_and_velocity(fix, cfg.init, cfg.limb_bias_constant_fraction)
            else:
                prior = state_from_fix_and_velocity(fix, cfg.init)
                x, P = prior.x, prior.P
        elif self._pending_fix is None or fix.t_ns == self._pending_fix.t_ns:
            self._pending_fix = fix
            return self._record(t_ns, "waiting", "first_fix", "first position fix stored; velocity needs a second frame")
        else:
            first = self._pending_fix
            if cfg.limb_bias_states:
                x, P = biased_state_from_two_fixes(first, fix, self.dynamics, cfg.limb_bias_tau_s,
                                                   cfg.limb_bias_constant_fraction)
            else:
                prior = state_from_two_fixes(first, fix, self.dynamics)
                x, P = prior.x, prior.P
        self._set_state(t_ns, x, P)
        self._offset_regime = meas.offset_regime
        return self._record(t_ns, "initialised", "", f"initialised ({cfg.init.mode.value})",
                            x_post=np.array(x), P_post=np.array(P))

    def _predict(self, t_ns: int, fresh_bias: bool = False) -> tuple[float, F64, F64]:
        """Propagate to ``t_ns``; with ``fresh_bias`` the bias states are drawn anew from their prior N(0, I)."""
        ekf = self._ekf
        dt = (t_ns - self._t_ns) * 1e-9
        x = ekf.x.ravel()
        prop = propagate(x[:6], dt, self.dynamics)
        stm, Q = prop.stm, snc_process_noise(dt, self.config.accel_psd_m2_s3)
        x_new = prop.x
        if self._k:
            decay = 0.0 if fresh_bias else float(np.exp(-dt / self.config.limb_bias_tau_s))
            k = 3 * self._k
            keep = 0.0 if fresh_bias else 1.0
            phi_b = np.diag(np.r_[np.full(k - 3, keep), np.full(3, decay)])  # c constant, g (last) Gauss–Markov
            q_b = np.diag(np.r_[np.full(k - 3, 1.0 - keep), np.full(3, 1.0 - decay**2)])
            stm = np.block([[stm, np.zeros((6, k))], [np.zeros((k, 6)), phi_b]])
            Q = np.block([[Q, np.zeros((6, k))], [np.zeros((k, 6)), q_b]])
            x_new = np.concatenate([prop.x, phi_b @ x[6:]])
        ekf.F = stm
        ekf.Q = Q
        P = stm @ ekf.P @ stm.T + Q
        ekf.x = x_new.reshape(self._n, 1)
        ekf.P = 0.5 * (P + P.T)
        ekf.x_prior = ekf.x.copy()
        ekf.P_prior = ekf.P.copy()
        self._t_ns = t_ns
        return dt, stm, Q

    def _predict_update(self, t_ns: int, meas: Measurement | None, geom: ViewGeometry) -> FilterStep:
        ekf = self._ekf
        fresh = meas is not None and bool(meas) and meas.offset_regime != self._offset_regime
        dt, stm, Q = self._predict(t_ns, fresh_bias=fresh)
        if fresh:
            self._offset_regime = meas.offset_regime
        x_prior, P_prior = ekf.x.ravel().copy(), ekf.P.copy()
        common = dict(dt_s=dt, x_prior=x_prior, P_prior=P_prior, x_post=x_prior, P_post=P_prior, stm=stm, Q=Q)
        if meas is None:
            return self._record(t_ns, "predicted", "no_measurement", "no measurement in this frame", **common)
        mm = to_model_measurement(meas, self.config.model, geom, attitude_sigma_rad=self.config.attitude_sigma_rad)
        if not mm:
            return self._record(t_ns, "predicted", mm.code, mm.reason, **common)
        try:
            if self._k:
                mm, JS = with_bias_states(mm, meas, geom)
                dc, dg = unit_bias_jacobians(JS, offset_covariance(meas), self.config.limb_bias_constant_fraction)
                JS = dg if self._k == 1 else np.hstack([dc, dg])  # b = L (√f c + √(1 − f) g)
            else:
                JS = np.zeros((3, 0))
            z_pred, H = _biased_h_and_H(x_prior, mm, geom, JS)
        except GeometryError as exc:
            return self._record(t_ns, "rejected", "geometry", str(exc), **common)
        y = mm.z - z_pred
        S = H @ P_prior @ H.T + mm.R
        nis = float(y @ np.linalg.solve(S, y))
        gate = nis_gate(self.config.gate_probability, mm.dim)
        stats = dict(z=mm.z, z_pred=z_pred, innovation=y, S=S, nis=nis, gate_threshold=gate)
        if not nis <= gate:
            reason = f"NIS {nis:.4g} > χ²_{mm.dim}({self.config.gate_probability}) = {gate:.4g}"
            self._n_rejected_in_row += 1
            limit = self.config.max_consecutive_rejections
            if limit and self._n_rejected_in_row >= limit:
                self._reset(meas, geom)
                return self._record(t_ns, "rejected", "gated_nis_reset",
                                    f"{reason}; {limit} consecutive rejections: re-initialising from the measurements",
                                    gated=True, **common, **stats)
            return self._record(t_ns, "rejected", "gated_nis", reason, gated=True, **common, **stats)
        self._n_rejected_in_row = 0
        ekf.update(mm.z.reshape(-1, 1), lambda x: _biased_h_and_H(x.ravel(), mm, geom, JS)[1],
                   lambda x: _biased_h_and_H(x.ravel(), mm, geom, JS)[0].reshape(-1, 1), R=mm.R)
        x_post = ekf.x.ravel().copy()
        P_post = 0.5 * (ekf.P + ekf.P.T)
        ekf.P = P_post.copy()
        common.update(x_post=x_post, P_post=P_post)
        return self._record(t_ns, "updated", "", "", **common, **stats)

    def _reset(self, meas: Measurement, geom: ViewGeometry) -> None:
        """Drop the (lost) state; this frame's position fix becomes the first of a new initialisation."""
        self._t_ns = None
        self._n_rejected_in_row = 0
        self._pending_fix = position_fix(meas, geom.R_cam_from_inertial, self.body.mean_radius_m,
                                         attitude_sigma_rad=self.config.attitude_sigma_rad)

    def summary(self) -> FilterSummary:
        """Counts, reasons, mean NIS with its 95 % bounds, and the final state (from running sums: the
        same with or without ``keep_steps``)."""
        n_upd = self._counts.get("updated", 0)
        dof = self._nis_dof
        if n_upd:
            mean_nis = self._nis_sum / n_upd
            bounds = mean_chi2_band(dof, n_upd).bounds
        else:
            mean_nis, bounds = float("nan"), (float("nan"), float("nan"))
        last = self._last_with_state
        return FilterSummary(
            n_steps=self._n_steps,
            counts=dict(self._counts),
            reasons=dict(self._reasons),
            n_updates=n_upd,
            n_rejected=self._counts.get("rejected", 0),
            mean_nis=float(mean_nis),
            nis_dof=dof,
            mean_nis_bounds=bounds,
            final_t_ns=last.t_ns if last else -1,
            final_x=last.x_post if last else _nan(self._n),
            final_P=last.P_post if last else _nan(self._n, self._n),
        )
