"""Exact limb geometry of a triaxial ellipsoid seen by a pinhole camera.

The body is {x : (x - r)ᵀ A (x - r) = 1} in the camera frame, with A = R diag(a⁻², b⁻², c⁻²) Rᵀ
for R = R_cam_from_body and r the body centre.  A ray t·d from the camera grazes the body
when the quadratic t² dᵀAd − 2t dᵀAr + rᵀAr − 1 = 0 has a double root, i.e. on the cone

    dᵀ M d = 0,    M = A r rᵀ A − (rᵀ A r − 1) A                                  (1)

and, with pixels x = K d (homogeneous), the limb is the image conic C = K⁻ᵀ M K⁻¹
(Christian & Robinson 2016, eq. 10; Hartley & Zisserman §8.3).  The projected body centre
K r is *not* the centre of that conic under perspective: the offset grows with the body's
angular size and its distance from the boresight.

Conics are 3×3 symmetric matrices on homogeneous pixels (u, v, 1), scaled to unit Frobenius
norm with the sign chosen so that points inside the limb give xᵀCx < 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.camera import Camera

F64 = NDArray[np.float64]


def phase_angle_deg(los_cam: ArrayLike, sun_dir_cam: ArrayLike) -> float:
    """Phase angle (deg) at a body seen along the unit line of sight ``los_cam`` (camera → body) with the Sun in the
    direction ``sun_dir_cam`` (body → Sun, any length): the angle between the directions to the Sun and to the camera."""
    los = np.asarray(los_cam, dtype=np.float64)
    sun = np.asarray(sun_dir_cam, dtype=np.float64) / np.linalg.norm(sun_dir_cam)
    return float(np.degrees(np.arccos(np.clip(-los @ sun, -1.0, 1.0))))


def limb_cone(A: ArrayLike, r: ArrayLike) -> F64:
    """Cone matrix M of eq. (1): rays d with dᵀ M d = 0 graze the ellipsoid (camera frame)."""
    A = np.asarray(A, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    Ar = A @ r
    M = np.outer(Ar, Ar) - (r @ Ar - 1.0) * A
    return M


def normalize_conic(C: ArrayLike) -> F64:
    """Scale a conic to unit Frobenius norm, sign chosen so that its 2×2 block is positive definite
    for an ellipse (interior points give xᵀCx < 0)."""
    C = np.asarray(C, dtype=np.float64)
    C = 0.5 * (C + C.T)
    C = C / np.linalg.norm(C)
    if np.trace(C[:2, :2]) < 0:
        C = -C
    return C


def limb_conic(camera: Camera, A: ArrayLike, r: ArrayLike) -> F64:
    """Image conic C = K⁻ᵀ M K⁻¹ of the limb (distortion-free pixels), normalised."""
    Kinv = camera.K_inv
    return normalize_conic(Kinv.T @ limb_cone(A, r) @ Kinv)


@dataclass(frozen=True)
class Ellipse:
    """Ellipse in pixels: centre (u, v), semi-axes (major, minor), angle of the major axis from +u toward +v."""

    center_px: F64
    semi_axes_px: F64
    angle_rad: float

    def points(self, n: int = 360, *, t: ArrayLike | None = None) -> F64:
        """Points on the ellipse (n, 2) at parameters t (default: n evenly spaced)."""
        t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False) if t is None else np.asarray(t, dtype=np.float64)
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        a, b = self.semi_axes_px
        x, y = a * np.cos(t), b * np.sin(t)
        return np.stack([self.center_px[0] + c * x - s * y, self.center_px[1] + s * x + c * y], axis=-1)

    def to_conic(self) -> F64:
        return ellipse_to_conic(self)


def conic_to_ellipse(C: ArrayLike) -> Ellipse:
    """Centre, semi-axes and angle of an ellipse conic; raises ValueError if C is not a real ellipse."""
    C = normalize_conic(C)
    Q = C[:2, :2]
    if np.linalg.det(Q) <= 0:
        raise ValueError("conic is not an ellipse (its 2×2 block is not definite)")
    center = -np.linalg.solve(Q, C[:2, 2])
    f0 = C[2, 2] + C[:2, 2] @ center
    if f0 >= 0:
        raise ValueError("conic is an imaginary ellipse")
    lam, vec = np.linalg.eigh(Q)  # ascending: smallest eigenvalue ↔ major axis
    axes = np.sqrt(-f0 / lam)
    major = vec[:, 0]
    angle = float(np.mod(np.arctan2(major[1], major[0]), np.pi))
    return Ellipse(center, axes, angle)


def ellipse_to_conic(e: Ellipse) -> F64:
    """Normalised conic of an ellipse."""
    c, s = np.cos(e.angle_rad), np.sin(e.angle_rad)
    a, b = e.semi_axes_px
    R = np.array([[c, -s], [s, c]])
    Q = R @ np.diag([1.0 / a**2, 1.0 / b**2]) @ R.T
    x0 = np.asarray(e.center_px, dtype=np.float64)
    C = np.zeros((3, 3))
    C[:2, :2] = Q
    C[:2, 2] = C[2, :2] = -Q @ x0
    C[2, 2] = x0 @ Q @ x0 - 1.0
    return normalize_conic(C)


def conic_residual(C: ArrayLike, uv: ArrayLike) -> F64:
    """Algebraic residual xᵀCx of pixels (N, 2) on a conic."""
    uv = np.asarray(uv, dtype=np.float64)
    x = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1)
    return np.einsum("...i,ij,...j->...", x, np.asarray(C, dtype=np.float64), x)


def ray_ellipsoid(rays: ArrayLike, A: ArrayLike, r: ArrayLike) -> tuple[F64, F64]:
    """Intersect rays t·d from the camera with the ellipsoid (x - r)ᵀA(x - r) = 1.

    Returns ``(t_near, disc)``: the near root (NaN where the ray misses) and the reduced
    discriminant (dᵀAr)² − dᵀAd (rᵀAr − 1), which is zero on the limb.
    """
    d = np.asarray(rays, dtype=np.float64)
    A = np.asarray(A, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    Ar = A @ r
    a = np.einsum("...i,ij,...j->...", d, A, d)
    b = d @ Ar
    c = r @ Ar - 1.0
    disc = b * b - a * c
    with np.errstate(invalid="ignore"):
        t = (b - np.sqrt(disc)) / a
    return np.where(disc >= 0, t, np.nan), disc


def cone_half_angles(M: ArrayLike) -> tuple[F64, F64]:
    """Principal half-angles (2,) of an elliptic cone dᵀMd = 0 and its axis (3,), unit, pointing forward (+z)."""
    M = np.asarray(M, dtype=np.float64)
    lam, vec = np.linalg.eigh(M)
    # one eigenvalue has the opposite sign to the other two; make it the positive one
    if np.sum(lam > 0) > 1:
        lam, vec = -lam[::-1], vec[:, ::-1]
    k = int(np.argmax(lam))
    others = [i for i in range(3) if i != k]
    half = np.arctan(np.sqrt(lam[k] / -lam[others]))
    axis = vec[:, k] * np.sign(vec[2, k] or 1.0)
    return np.sort(half)[::-1], axis


@dataclass(frozen=True)
class LimbTruth:
    """Analytic image truth for one body in one frame (distortion-free pixels).

    ``center_px`` is the projection of the body centre; ``conic`` the exact limb conic;
    ``ellipse`` its centre/axes/angle; ``apparent_radius_rad`` the geometric mean of the limb
    cone's principal half-angles (asin(R/ρ) for a sphere).
    """

    body_center_cam_m: F64
    center_px: F64
    conic: F64
    ellipse: Ellipse
    apparent_half_angles_rad: F64
    apparent_radius_rad: float


def limb_truth(camera: Camera, radii_m: ArrayLike, R_cam_from_body: ArrayLike, r_cam_m: ArrayLike) -> LimbTruth:
    """Exact limb conic, projected centre and apparent size of an ellipsoid centred at ``r_cam_m``."""
    r = np.asarray(r_cam_m, dtype=np.float64)
    R = np.asarray(R_cam_from_body, dtype=np.float64)
    A = R @ np.diag(1.0 / np.square(np.asarray(radii_m, dtype=np.float64))) @ R.T
    if r @ A @ r <= 1.0:
        raise ValueError("camera is inside the body ellipsoid")
    if r[2] <= 0:
        raise ValueError(f"body centre is behind the camera (z = {r[2]:.6g} m)")
    M = limb_cone(A, r)
    C = limb_conic(camera, A, r)
    half, _ = cone_half_angles(M)
    return LimbTruth(
        body_center_cam_m=r,
        center_px=(camera.K @ (r / r[2]))[:2],
        conic=C,
        ellipse=conic_to_ellipse(C),
        apparent_half_angles_rad=half,
        apparent_radius_rad=float(np.sqrt(half[0] * half[1])),
    )
