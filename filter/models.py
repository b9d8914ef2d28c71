"""Measurement models for the navigation filter, with analytic Jacobians.

The state is x = (r, v): spacecraft position relative to the body centre and velocity, inertial
frame, SI.  A frame contributes its measured attitude R_ci = R_cam_from_inertial, so the body
centre in the camera frame is

    p = −R_ci r                                                            (1)

Three models are selectable (:class:`ModelKind`):

(a) ``LOS_DIAMETER`` — line of sight as two gnomonic angles in the tangent plane of the measured
    unit LOS m, with an orthonormal basis (e₁, e₂) ⟂ m:
        ξ = e₁·p / m·p,   η = e₂·p / m·p                                    (2)
    (the measured value is (0, 0), so the 3×3 rank-2 LOS covariance becomes the regular 2×2
    Eᵀ Σ_los E, E = [e₁ e₂]), plus the apparent angular diameter d = 2α(r) (3).
(b) ``PIXEL_RADIUS`` — the ideal-pixel centroid u = f_x p_x/p_z + c_x, v = f_y p_y/p_z + c_y
    (Du et al. 2016, eq. 2 inverted) and the apparent radius in pixels ρ_px = f tan α,
    f = √(f_x f_y) (Mortari et al., eq. 39: r = (f/d) R / √(D² − R²)).
(c) ``POSITION`` — the horizon-based body-centre vector p itself, eq. (1), with its 3×3 covariance.

Apparent radius (3).  For the triaxial body (shape matrix A in body axes) the limb cone seen
from the spacecraft is M = A s sᵀ A − (sᵀ A s − 1) A, s = R_bi r (``opnav.geometry`` eq. 1;
Christian & Robinson 2016, eq. 10).  It has one positive eigenvalue λ₊ and two negative ones
λ₁, λ₂; the principal half-angles are θᵢ = atan √(λ₊/−λᵢ) and α = √(θ₁ θ₂) — exactly the
definition of ``Measurement.apparent_radius_rad`` (asin(R/|r|) for a sphere).  Its gradient uses
first-order eigenvalue perturbation, ∂λᵢ/∂s = 2 (vᵢ·A s) A vᵢ − 2 (vᵢᵀ A vᵢ) A s, which is well
defined for a sphere too because α is symmetric in (λ₁, λ₂).

Attitude knowledge.  If the attitude is known to σ = (σ_x, σ_y, σ_z) about the camera axes (small
rotation δθ ~ N(0, Σ_θ), Σ_θ = diag σ²), a camera-frame vector p moves by δθ × p = −[p]× δθ, adding
A(p) = [p]× Σ_θ [p]×ᵀ to its covariance: Eᵀ A(m) E to the LOS angles, J A(m) Jᵀ to the pixel
centroid, A(p) to the position (for an isotropic σ, A(p) = σ² (|p|² I − p pᵀ)).  The apparent size is
rotation-invariant.  This optional R inflation (``attitude_sigma_rad``, a scalar or one value per
camera axis, roll about +z last) is how a star-tracker error budget enters; it is zero by default.

Measurement noise always comes from the frame's own ``Measurement`` covariances.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.camera import Camera
from opnav.measure.measurement import Measurement

F64 = NDArray[np.float64]


class GeometryError(ValueError):
    """The state puts the body where the model is undefined (behind the camera, camera inside the body)."""


class ModelKind(str, Enum):
    """Which observables of a :class:`~opnav.measure.measurement.Measurement` the filter uses."""

    LOS_DIAMETER = "los_diameter"  # (a) two LOS angles + apparent angular diameter, rad
    PIXEL_RADIUS = "pixel_radius"  # (b) centroid (u, v) + apparent radius, px
    POSITION = "position"  # (c) horizon body-centre vector, camera frame, m


@dataclass(frozen=True)
class ViewGeometry:
    """Per-frame context that maps a state to a measurement.

    Attributes
    ----------
    R_cam_from_inertial : (3, 3)
        From the frame's *measured* attitude, v_cam = R v_inertial.
    camera : Camera
        Intrinsics; only the ideal pinhole part (K) is used, measurements are in ideal pixels.
    radii_m : (3,)
        Body semi-axes a, b, c (body x, y, z), m.
    R_body_from_inertial : (3, 3) or None
        Body orientation, v_body = R v_inertial; None treats the body as a sphere of its mean radius.
    """

    R_cam_from_inertial: F64
    camera: Camera
    radii_m: F64
    R_body_from_inertial: F64 | None = None


@dataclass(frozen=True)
class ModelMeasurement:
    """A measurement reduced to the vector the filter uses: ``z`` (m,), ``R`` (m, m), and for the LOS
    model the tangent basis ``basis`` (3, 3) = [e₁ e₂ m] of the measured LOS."""

    kind: ModelKind
    z: F64
    R: F64
    basis: F64 | None = None

    @property
    def dim(self) -> int:
        return int(self.z.shape[0])


@dataclass(frozen=True)
class Unusable:
    """A measurement the chosen model cannot use; falsy, with a short ``code`` and a ``reason``."""

    code: str
    reason: str

    def __bool__(self) -> bool:
        return False


_FIELDS = {
    ModelKind.LOS_DIAMETER: ("los_cam", "los_cov", "apparent_radius_rad", "apparent_radius_sigma_rad"),
    ModelKind.PIXEL_RADIUS: ("center_px", "center_cov_px2", "los_cam", "apparent_radius_rad", "apparent_radius_sigma_rad"),
    ModelKind.POSITION: ("position_cam_m", "position_cov_cam_m2"),
}


def tangent_basis(m: ArrayLike) -> F64:
    """Orthonormal right-handed basis (3, 3) = [e₁ e₂ m] with m the normalised input direction."""
    m = np.asarray(m, dtype=np.float64)
    m = m / np.linalg.norm(m)
    helper = np.array([1.0, 0.0, 0.0]) if abs(m[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, m)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(m, e1)
    return np.stack([e1, e2, m], axis=1)


def attitude_sigmas(attitude_sigma_rad: float | ArrayLike) -> F64:
    """One-sigma attitude error (3,) about the camera x, y, z axes from a scalar or 3 values, rad.

    Raises
    ------
    ValueError
        If the values are negative, not finite, or not 1 or 3 of them.
    """
    s = np.broadcast_to(np.asarray(attitude_sigma_rad, dtype=np.float64), (3,)) if np.ndim(attitude_sigma_rad) == 0 \
        else np.asarray(attitude_sigma_rad, dtype=np.float64)
    if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"attitude_sigma_rad must be one or three finite values ≥ 0, got {attitude_sigma_rad!r}")
    return np.array(s)


def attitude_covariance(p: ArrayLike, attitude_sigma_rad: float | ArrayLike) -> F64:
    """A(p) = [p]× diag(σ²) [p]×ᵀ (3, 3): covariance a camera attitude error adds to camera-frame vector ``p``."""
    p = np.asarray(p, dtype=np.float64)
    px = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    return px @ np.diag(attitude_sigmas(attitude_sigma_rad) ** 2) @ px.T


def _pixel_jacobian(camera: Camera, p: F64) -> F64:
    """∂(u, v)/∂p (2, 3) of the ideal pinhole at camera-frame point p."""
    x, y, z = p
    return np.array([
        [camera.fx / z, 0.0, -camera.fx * x / z**2],
        [0.0, camera.fy / z, -camera.fy * y / z**2],
    ])


def to_model_measurement(meas: Measurement, kind: ModelKind, geom: ViewGeometry, *,
                         attitude_sigma_rad: float | ArrayLike = 0.0) -> ModelMeasurement | Unusable:
    """Reduce ``meas`` to the model's vector and noise; a falsy :class:`Unusable` if it cannot be used.

    Parameters
    ----------
    meas : Measurement
        Camera frame of the measured attitude, SI; failed measurements (``status != "ok"``) are unusable.
    kind : ModelKind
    geom : ViewGeometry
    attitude_sigma_rad : float or (3,), optional
        One-sigma attitude knowledge error, rad, isotropic or about camera x, y, z; inflates R as in
        the module notes.
    """
    if not meas:
        return Unusable(f"measurement_{meas.status}", f"measurement status {meas.status!r}: {meas.reason}")
    for name in _FIELDS[kind]:
        if not np.all(np.isfinite(getattr(meas, name))):
            return Unusable("missing_" + name, f"model {kind.value} needs finite {name}, got NaN/inf")
    if kind is ModelKind.LOS_DIAMETER:
        basis = tangent_basis(meas.los_cam)
        E = basis[:, :2]
        R = np.zeros((3, 3))
        R[:2, :2] = E.T @ (np.asarray(meas.los_cov) + attitude_covariance(basis[:, 2], attitude_sigma_rad)) @ E
        R[2, 2] = (2.0 * meas.apparent_radius_sigma_rad) ** 2
        z = np.array([0.0, 0.0, 2.0 * meas.apparent_radius_rad])
        return ModelMeasurement(kind, z, R, basis)
    if kind is ModelKind.PIXEL_RADIUS:
        cam = geom.camera
        f = np.sqrt(cam.fx * cam.fy)
        alpha = meas.apparent_radius_rad
        m = np.asarray(meas.los_cam) / np.linalg.norm(meas.los_cam)
        J = _pixel_jacobian(cam, m)
        R = np.zeros((3, 3))
        R[:2, :2] = np.asarray(meas.center_cov_px2) + J @ attitude_covariance(m, attitude_sigma_rad) @ J.T
        R[2, 2] = (f / np.cos(alpha) ** 2 * meas.apparent_radius_sigma_rad) ** 2  # d(f tan α)/dα
        z = np.array([meas.center_px[0], meas.center_px[1], f * np.tan(alpha)])
        return ModelMeasurement(kind, z, R)
    p = np.asarray(meas.position_cam_m, dtype=np.float64)
    R = np.asarray(meas.position_cov_cam_m2, dtype=np.float64) + attitude_covariance(p, attitude_sigma_rad)
    return ModelMeasurement(kind, p.copy(), R)


def apparent_radius(r: ArrayLike, geom: ViewGeometry) -> tuple[float, F64]:
    """Apparent angular radius α (rad) of the body from inertial position ``r`` (3,), m, and ∂α/∂r (3,).

    Raises
    ------
    GeometryError
        If ``r`` is inside the body ellipsoid (the limb cone is not defined).
    """
    r = np.asarray(r, dtype=np.float64)
    radii = np.asarray(geom.radii_m, dtype=np.float64)
    if geom.R_body_from_inertial is None:
        R_bi = np.eye(3)
        radii = np.full(3, np.cbrt(np.prod(radii)))
    else:
        R_bi = np.asarray(geom.R_body_from_inertial, dtype=np.float64)
    scale = float(radii.max())  # work in units of the largest radius: M is then O(1)
    s = R_bi @ r / scale
    A = np.diag((scale / radii) ** 2)
    As = A @ s
    k = float(s @ As) - 1.0
    if k <= 0:
        raise GeometryError(f"apparent_radius: position {r.tolist()} m is inside the body ellipsoid")
    M = np.outer(As, As) - k * A  # limb cone, module eq. (3)
    lam, V = np.linalg.eigh(M)  # ascending: λ₁, λ₂ < 0 < λ₊
    lp = lam[2]
    grads = [2.0 * (V[:, i] @ As) * (A @ V[:, i]) - 2.0 * (V[:, i] @ A @ V[:, i]) * As for i in range(3)]
    theta = np.empty(2)
    dtheta = np.empty((2, 3))
    for i in range(2):
        t = lp / -lam[i]
        dt = grads[2] / -lam[i] + lp / lam[i] ** 2 * grads[i]
        theta[i] = np.arctan(np.sqrt(t))
        dtheta[i] = dt / (2.0 * np.sqrt(t) * (1.0 + t))
    alpha = float(np.sqrt(theta[0] * theta[1]))
    dalpha_ds = 0.5 * alpha * (dtheta[0] / theta[0] + dtheta[1] / theta[1])
    return alpha, dalpha_ds @ R_bi / scale


def predict_measurement(x: ArrayLike, mm: ModelMeasurement, geom: ViewGeometry) -> F64:
    """Predicted measurement h(x) (m,) for state ``x`` (6,) under the model of ``mm``."""
    return _h_and_H(x, mm, geom)[0]


def measurement_jacobian(x: ArrayLike, mm: ModelMeasurement, geom: ViewGeometry) -> F64:
    """Analytic Jacobian H = ∂h/∂x (m, 6) at state ``x`` (6,)."""
    return _h_and_H(x, mm, geom)[1]


def _h_and_H(x: ArrayLike, mm: ModelMeasurement, geom: ViewGeometry) -> tuple[F64, F64]:
    x = np.asarray(x, dtype=np.float64).reshape(6)
    r = x[:3]
    Rci = np.asarray(geom.R_cam_from_inertial, dtype=np.float64)
    p = -Rci @ r  # eq. (1)
    dp_dr = -Rci
    H = np.zeros((mm.dim, 6))
    if mm.kind is ModelKind.POSITION:
        H[:, :3] = dp_dr
        return p, H
    alpha, dalpha_dr = apparent_radius(r, geom)
    if mm.kind is ModelKind.LOS_DIAMETER:
        e1, e2, m = mm.basis.T
        mp = float(m @ p)
        if mp <= 0:
            raise GeometryError("LOS model: predicted body centre is behind the measured line of sight")
        h = np.array([e1 @ p / mp, e2 @ p / mp, 2.0 * alpha])  # eq. (2), (3)
        for i, e in enumerate((e1, e2)):
            H[i, :3] = ((e * mp - (e @ p) * m) / mp**2) @ dp_dr
        H[2, :3] = 2.0 * dalpha_dr
        return h, H
    cam = geom.camera
    if p[2] <= 0:
        raise GeometryError("pixel model: predicted body centre is behind the camera")
    f = np.sqrt(cam.fx * cam.fy)
    h = np.array([cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy, f * np.tan(alpha)])
    H[:2, :3] = _pixel_jacobian(cam, p) @ dp_dr
    H[2, :3] = f / np.cos(alpha) ** 2 * dalpha_dr
    return h, H


def white_position_covariance(meas: Measurement) -> F64:
    """White part R_w = Σ_p − S P_c Sᵀ (3, 3) of the horizon position covariance, m².

    ``Measurement.position_cov_cam_m2`` holds the limb offsets' share S P_c Sᵀ (:func:`offset_covariance`: the
    consider term of ``opnav.measure.horizon`` eq. H4 and the persistent pattern's share, eq. H6); a filter that
    estimates the offsets as bias states must not count it twice.  The difference is symmetrised and its
    eigenvalues clipped at zero (round-off).
    """
    return psd_difference(meas.position_cov_cam_m2, consider_term(bias_sensitivity(meas), offset_covariance(meas)))


def offset_covariance(meas: Measurement) -> F64:
    """P_c (3, 3), px²: the covariance of the limb-offset coefficients (``Measurement.offset_cov_px2``, all of it inside
    the measurement's covariance), or diag(``offset_sigma_px``²) when the measurement does not give it."""
    P = np.asarray(meas.offset_cov_px2, dtype=np.float64)
    return P.copy() if np.isfinite(P).all() else np.diag(np.asarray(meas.offset_sigma_px, dtype=np.float64) ** 2)


def covariance_square_root(P: ArrayLike) -> F64:
    """L = P^½, the symmetric square root of a covariance (eigenvalues clipped at zero): b = L u with u ~ N(0, I) has
    covariance P.  The filter's bias states are such u for the limb offsets (:mod:`filter.ekf`)."""
    lam, V = np.linalg.eigh(np.asarray(P, dtype=np.float64))
    return (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T


def unit_bias_jacobians(A: ArrayLike, offset_cov_px2: ArrayLike, constant_fraction: float) -> tuple[F64, F64]:
    """The Jacobians (3, 3) of a quantity that depends on the limb offsets b through A (3, 3) with respect to the unit
    bias states c and g of :mod:`filter.ekf`, b = L (√f c + √(1 − f) g), L = P_c^½ (:func:`covariance_square_root` of
    ``offset_cov_px2``), f = ``constant_fraction``: (√f A L, √(1 − f) A L)."""
    AL = np.asarray(A, dtype=np.float64) @ covariance_square_root(offset_cov_px2)
    return np.sqrt(constant_fraction) * AL, np.sqrt(1.0 - constant_fraction) * AL


def consider_term(G: ArrayLike, P: ArrayLike) -> F64:
    """G P Gᵀ: the covariance the limb offsets b ~ N(0, P) (P (3, 3)) add through the sensitivity G."""
    G = np.asarray(G, dtype=np.float64)
    return G @ np.asarray(P, dtype=np.float64) @ G.T


def psd_difference(C: ArrayLike, consider: ArrayLike) -> F64:
    """C − consider, symmetrised, eigenvalues clipped at zero (the white part of a covariance C that
    contains a consider term; round-off can make the difference slightly indefinite)."""
    W = np.asarray(C, dtype=np.float64) - np.asarray(consider, dtype=np.float64)
    lam, V = np.linalg.eigh(0.5 * (W + W.T))
    return (V * np.clip(lam, 0.0, None)) @ V.T


def bias_sensitivity(meas: Measurement) -> F64:
    """S = ∂position_cam/∂b (3, 3), m/px, zeros where the measurement has none (no consider term)."""
    S = np.asarray(meas.position_bias_sensitivity_m_per_px, dtype=np.float64)
    return S if np.isfinite(S).all() else np.zeros((3, 3))


def model_from_position_jacobian(mm: ModelMeasurement, meas: Measurement, geom: ViewGeometry) -> F64:
    """J = ∂z/∂p (m, 3) of the model's measured vector z with respect to the horizon position p.

    The LOS, apparent radius and centroid of a horizon measurement are functions of its position p,
    so a limb-offset bias δp = S b moves z by J S b (chain rule through the Jacobians of
    :func:`measurement_jacobian`, evaluated at the measured p): J = I for (c); for (a) the gnomonic
    angles (2) give ∂(ξ, η)/∂p = [e₁ e₂]ᵀ / (m·p) and ∂(2α)/∂p = −2 ∂α/∂r R_ciᵀ; for (b) the pinhole
    Jacobian and ∂(f tan α)/∂p = −f/cos²α ∂α/∂r R_ciᵀ.
    """
    if mm.kind is ModelKind.POSITION:
        return np.eye(3)
    p = np.asarray(meas.position_cam_m, dtype=np.float64)
    Rci = np.asarray(geom.R_cam_from_inertial, dtype=np.float64)
    alpha, dalpha_dr = apparent_radius(-Rci.T @ p, geom)
    dalpha_dp = -dalpha_dr @ Rci.T
    J = np.empty((3, 3))
    if mm.kind is ModelKind.LOS_DIAMETER:
        e1, e2, m = mm.basis.T
        mp = float(m @ p)
        for i, e in enumerate((e1, e2)):
            J[i] = (e * mp - (e @ p) * m) / mp**2
        J[2] = 2.0 * dalpha_dp
        return J
    cam = geom.camera
    f = np.sqrt(cam.fx * cam.fy)
    J[:2] = _pixel_jacobian(cam, p)
    J[2] = f / np.cos(alpha) ** 2 * dalpha_dp
    return J


def shape_free_bias_jacobian(mm: ModelMeasurement, meas: Measurement, geom: ViewGeometry) -> F64:
    """∂z/∂b (3, 3) of a measurement made without the body shape (circular-cone solve), from its
    ``los_bias_sensitivity_per_px`` L = ∂m/∂b and ``radius_bias_sensitivity_rad_per_px`` ρ = ∂α/∂b.

    (a) at the measured LOS (ξ = η = 0) ∂(ξ, η)/∂m = [e₁ e₂]ᵀ, ∂(2α)/∂b = 2ρ; (b) the pinhole Jacobian
    at m, ∂(f tan α)/∂b = f/cos²α ρ.  Zeros when the measurement carries no sensitivities.
    """
    L = np.asarray(meas.los_bias_sensitivity_per_px, dtype=np.float64)
    rho = np.asarray(meas.radius_bias_sensitivity_rad_per_px, dtype=np.float64)
    if mm.kind is ModelKind.POSITION or not (np.isfinite(L).all() and np.isfinite(rho).all()):
        return np.zeros((mm.dim, 3))
    JS = np.empty((3, 3))
    if mm.kind is ModelKind.LOS_DIAMETER:
        JS[:2] = mm.basis[:, :2].T @ L
        JS[2] = 2.0 * rho
        return JS
    cam = geom.camera
    m = np.asarray(meas.los_cam, dtype=np.float64)
    JS[:2] = _pixel_jacobian(cam, m / np.linalg.norm(m)) @ L
    JS[2] = np.sqrt(cam.fx * cam.fy) / np.cos(meas.apparent_radius_rad) ** 2 * rho
    return JS


def with_bias_states(mm: ModelMeasurement, meas: Measurement, geom: ViewGeometry) -> tuple[ModelMeasurement, F64]:
    """The model measurement with white noise only, and its bias Jacobian ∂z/∂b (m, 3).

    ∂z/∂b = J S for a horizon measurement (J of :func:`model_from_position_jacobian`, S its position
    sensitivity) and :func:`shape_free_bias_jacobian` for one without a position (circular-cone
    solve).  R_w,z = R_z − (∂z/∂b) P_c (∂z/∂b)ᵀ (:func:`psd_difference`, :func:`offset_covariance`), the white part of the
    model's R.  The R of (a) and (b) carries no LOS–size correlation (:func:`to_model_measurement`:
    the Measurement has none), so there the consider term is removed block by block (LOS or centre,
    size); the bias states carry its cross terms through ∂z/∂b.
    """
    if np.isfinite(meas.position_cam_m).all():
        JS = model_from_position_jacobian(mm, meas, geom) @ bias_sensitivity(meas)
    else:
        JS = shape_free_bias_jacobian(mm, meas, geom)
    C = consider_term(JS, offset_covariance(meas))
    if mm.kind is not ModelKind.POSITION:
        C[:2, 2] = C[2, :2] = 0.0
    return ModelMeasurement(mm.kind, mm.z, psd_difference(mm.R, C), mm.basis), JS
