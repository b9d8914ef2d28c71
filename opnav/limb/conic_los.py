"""Line of sight, apparent size and position of the body from the fitted limb conic — exact under perspective.

With ideal pixels x = K d, the fitted image conic C gives the camera-frame limb cone
M = Kᵀ C K (dᵀ M d = 0; ``opnav.geometry`` eq. 1).  For an ellipsoid (x − r)ᵀ A (x − r) = 1 with
A = Tᵀ T, T = diag(1/a, 1/b, 1/c) R_cam_from_bodyᵀ, the whitened cone (Christian & Robinson 2016;
Christian 2017, "tutorial on horizon-based optical navigation")

    M_w = T⁻ᵀ M T⁻¹ ∝ r' r'ᵀ − (|r'|² − 1) I,     r' = T r

is circular: its distinct eigenvalue λ_d belongs to the axis r̂', the repeated one λ_p to the plane
orthogonal to it, and λ_d/λ_p = −1/(|r'|² − 1), so |r'|² = 1 − λ_p/λ_d and r = T⁻¹ r'.  A noisy
conic gives two slightly different λ_p; their mean is used.  Without a body shape the body is
treated as a sphere: the LOS is the axis of the cone (exact for a sphere), the range unknown.

The apparent radius is the geometric mean of the cone's principal half-angles
(``opnav.geometry.cone_half_angles``), as in ``opnav.geometry.LimbTruth``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.camera import Camera
from opnav.geometry import cone_half_angles, limb_cone, limb_conic
from opnav.limb.ellipse_fit import sampson_distance_xy, sampson_jacobian_xy

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ConicMeasurement:
    """What the conic says about the body (camera frame).

    ``los_cam``: unit vector camera → body centre. ``center_px``: its projection (the projected
    centre, not the ellipse centre). ``apparent_radius_rad``: geometric mean of the limb cone's
    half-angles. ``position_cam_m``/``range_m``: body centre, when the body shape is known.
    """

    los_cam: F64
    center_px: F64
    apparent_radius_rad: float
    apparent_half_angles_rad: F64
    position_cam_m: F64 | None = None
    range_m: float | None = None


def _whitened_axis(M_w: F64) -> tuple[F64, float]:
    """Axis (unit) and λ_d/λ_p of a nearly circular cone matrix."""
    lam, vec = np.linalg.eigh(0.5 * (M_w + M_w.T))
    if np.sum(lam > 0) > 1:  # make the distinct eigenvalue the positive one
        lam = -lam
    k = int(np.argmax(lam))
    others = [i for i in range(3) if i != k]
    return vec[:, k], float(lam[k] / np.mean(lam[others]))


def measure_from_conic(
    conic: ArrayLike,
    camera: Camera,
    *,
    radii_m: ArrayLike | None = None,
    R_cam_from_body: ArrayLike | None = None,
) -> ConicMeasurement:
    """LOS, projected centre, apparent radius and (with a body shape) position from an ideal-pixel conic.

    Parameters
    ----------
    conic : ndarray (3, 3)
        Limb conic on homogeneous ideal pixels (u, v, 1).
    camera : Camera
    radii_m : (3,) float, optional
        Body semi-axes a, b, c (m) along the body's x, y, z.
    R_cam_from_body : ndarray (3, 3), optional
        Body orientation (v_cam = R v_body); identity when omitted.

    Returns
    -------
    ConicMeasurement; ``position_cam_m``/``range_m`` are None without ``radii_m``.
    """
    K = camera.K
    M = K.T @ np.asarray(conic, dtype=np.float64) @ K
    M = M / np.linalg.norm(M)
    half, _ = cone_half_angles(M)
    R = np.eye(3) if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
    radii = np.ones(3) if radii_m is None else np.asarray(radii_m, dtype=np.float64)
    T_inv = R @ np.diag(radii)  # T⁻¹ = R diag(a, b, c)
    M_w = T_inv.T @ M @ T_inv  # T⁻ᵀ M T⁻¹
    axis, ratio = _whitened_axis(M_w)
    rho2 = 1.0 - 1.0 / ratio  # |r'|² = 1 − λ_p/λ_d
    r = T_inv @ (np.sqrt(max(rho2, 1.0)) * axis)
    if r[2] < 0:
        r = -r
    los = r / np.linalg.norm(r)
    center = camera.K @ (los / los[2])
    return ConicMeasurement(
        los_cam=los,
        center_px=center[:2],
        apparent_radius_rad=float(np.sqrt(half[0] * half[1])),
        apparent_half_angles_rad=half,
        position_cam_m=None if radii_m is None else r,
        range_m=None if radii_m is None else float(np.linalg.norm(r)),
    )


def fit_position(
    uv: ArrayLike,
    camera: Camera,
    radii_m: ArrayLike,
    R_cam_from_body: ArrayLike | None,
    r0_m: ArrayLike,
) -> F64:
    """Body position r (camera frame, m) whose exact limb conic best fits ideal-pixel limb points.

    Minimises Σ dᵢ² of the Sampson distances (px) of the points to C(r) = K⁻ᵀ M(r) K⁻¹
    (``opnav.geometry.limb_conic``) over the 3 components of r, from ``r0_m`` (e.g. the cone solution
    of :func:`measure_from_conic`).  With the body's shape known, the limb has 3 unknowns instead
    of the general ellipse's 5, which matters on short arcs (crescents, cut or textured limbs).
    """
    from scipy.optimize import leastsq


    uv = np.asarray(uv, dtype=np.float64)
    R = np.eye(3) if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
    A = R @ np.diag(1.0 / np.square(np.asarray(radii_m, dtype=np.float64))) @ R.T
    r0 = np.asarray(r0_m, dtype=np.float64)
    scale = float(np.linalg.norm(r0))
    Kinv = camera.K_inv
    pu, pv = np.ascontiguousarray(uv.T)

    def resid(x: F64) -> F64:
        C = limb_conic(camera, A, x * scale)
        return sampson_distance_xy(C[0, 0], C[0, 1], C[1, 1], C[0, 2], C[1, 2], C[2, 2], pu, pv)  # sampson_distance(C, uv)

    def jac(x: F64) -> F64:
        # d is invariant to the conic's positive scale, so differentiate the unnormalised K⁻ᵀ M K⁻¹ and
        # carry the sign normalize_conic picks; ∂M/∂r_k = a_k (Ar)ᵀ + (Ar) a_kᵀ − 2 (Ar)_k A (eq. 1)
        r = x * scale
        C = Kinv.T @ limb_cone(A, r) @ Kinv
        sign = 1.0 if np.trace(C[:2, :2]) >= 0 else -1.0
        Ar = A @ r
        dM = A[:, :, None] * Ar[None, None, :]
        dM = dM.transpose(1, 0, 2) + dM.transpose(1, 2, 0) - 2.0 * Ar[:, None, None] * A[None, :, :]  # (k, 3, 3)
        dC = Kinv.T @ dM @ Kinv
        dcoef = np.stack([dC[:, 0, 0], 2 * dC[:, 0, 1], dC[:, 1, 1], 2 * dC[:, 0, 2], 2 * dC[:, 1, 2], dC[:, 2, 2]], axis=0)
        J = np.ascontiguousarray(sampson_jacobian_xy(C[0, 0], C[0, 1], C[1, 1], C[0, 2], C[1, 2], C[2, 2], pu, pv).T)
        return sign * scale * (J @ dcoef)  # sampson_jacobian(C, uv) @ dcoef

    # MINPACK's LM directly (least_squares(method="lm", x_scale="jac") bit for bit, less overhead)
    x = leastsq(resid, r0 / scale, Dfun=jac, full_output=True, ftol=1e-12, xtol=1e-12, gtol=1e-8, maxfev=200)[0]
    return x * scale
