"""Line of sight, apparent angular radius and range from apparent size, with covariances.

Maths
-----
*Circular limb cone from limb points.*  A sphere seen from outside is bounded by a circular cone
of half-angle θ about the line of sight e: every limb ray obeys sᵢᵀ e = cos θ, i.e.

    sᵢᵀ m = 1,   m = e / cos θ,                                                        (A1)

the horizon equation (H1 in :mod:`opnav.measure.horizon`) with the identity whitening.  It needs no body
size: e = m/‖m‖, θ = arccos(1/‖m‖), with the first-order Jacobians

    ∂e/∂m = (I − e eᵀ)/‖m‖,    ∂θ/∂m = mᵀ / (‖m‖³ sin θ).                             (A2)

For a non-spherical body it gives the best circular cone (a mean line of sight and radius).

*Range from apparent size* (Mortari, de Dilectis & Zanetti, eq. 39–41).  Eq. 39 reads
r_px = (f/d) R/√(D² − R²) = (f/d) tan θ, i.e. D = R / sin θ, and its first-order error

    σ_D = R cos θ / sin² θ · σ_θ                                                       (A3)

equals eq. 41, σ_D = d (D² − R²)^{3/2} / (f D R) · σ_r, once σ_r = (f/d) sec² θ σ_θ.

*From a fitted conic.*  An image ellipse C (homogeneous pixels) back-projects to the cone
M = Kᵀ C K; its axis and principal half-angles (:func:`opnav.geometry.cone_half_angles`) give
the line of sight and the apparent radius with no perspective bias for a sphere.  The *naive*
conversion — line of sight through the ellipse centre, θ from the mean semi-axis — is what many
pipelines do; it is biased for large off-axis bodies because under perspective the projected
centre is not the ellipse centre (see :mod:`opnav.geometry`).  It is kept here as the baseline
the benchmark compares against.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.camera import Camera
from opnav.failure import Failure
from opnav.geometry import Ellipse, cone_half_angles, ellipse_to_conic
from opnav.measure.horizon import (
    ConeFit,
    HorizonOptions,
    PointNoise,
    bias_sensitivity,
    check_points,
    fit_cone,
    persistent_offset_covariance,
    rays_and_jacobians,
)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ApparentSize:
    """Line of sight and apparent radius of a body, camera frame.

    ``los_cam`` (3,) unit; ``los_cov`` (3, 3) rank 2; ``radius_rad``/``radius_sigma_rad``;
    ``cone`` the underlying fit when it came from limb points (else None); ``persistent_offset_cov_px2`` (3, 3) the
    persistent offsets' covariance (:func:`opnav.measure.horizon.persistent_offset_covariance`), inside ``los_cov``
    and ``radius_sigma_rad``.
    """

    los_cam: F64
    los_cov: F64
    radius_rad: float
    radius_sigma_rad: float
    cone: ConeFit | None = None
    persistent_offset_cov_px2: F64 = field(default_factory=lambda: np.zeros((3, 3)))

    def __bool__(self) -> bool:
        return True


def los_and_radius_from_m(m: F64, m_cov: F64) -> tuple[F64, F64, float, float]:
    """e = m/‖m‖, θ = arccos(1/‖m‖) and their covariances (eqs. A1–A2)."""
    norm = float(np.linalg.norm(m))
    e = m / norm
    theta = float(np.arccos(1.0 / norm))
    Je = (np.eye(3) - np.outer(e, e)) / norm
    Jt = m / (norm**3 * np.sin(theta))
    los_cov = Je @ m_cov @ Je.T
    return e, 0.5 * (los_cov + los_cov.T), theta, float(np.sqrt(Jt @ m_cov @ Jt))


def fit_circular_cone(
    camera: Camera,
    uv_px: ArrayLike,
    *,
    noise: PointNoise,
    options: HorizonOptions = HorizonOptions(),
) -> ApparentSize | Failure:
    """Line of sight and apparent radius from limb points by the circular-cone solve (eq. A1).

    Parameters
    ----------
    camera : Camera
    uv_px : (N, 2), px — limb points in the camera's pixels, any arc.
    noise : PointNoise — the points' noise, their correlation (eq. H5 of :mod:`opnav.measure.horizon`) and
        the systematic offsets along the normals added as consider parameters (eq. H4 of :mod:`opnav.measure.horizon`).
    options : HorizonOptions — robust-rejection knobs (shared with the horizon solve).

    Returns
    -------
    ApparentSize, or a falsy Failure.
    """
    uv = check_points(uv_px)
    cov = noise.covariances(uv)
    offset_var = noise.offset_variances()
    s, ds = rays_and_jacobians(camera, uv)
    cone = fit_cone(s, ds, cov, corr=noise.point_corr, options=options)
    if not cone:
        return cone
    m_cov = cone.n_cov
    S = None if noise.normal is None else bias_sensitivity(cone, s, ds, cov, noise.normal, noise.offset_basis)
    share, rest = persistent_offset_covariance(cone, s, ds, cov, noise, S)
    offset_var = offset_var + rest
    if np.any(offset_var > 0):  # (offset σs need the normals: PointNoise checks)
        m_cov = m_cov + (S * offset_var) @ S.T  # eq. (H4) of opnav.measure.horizon
    e, e_cov, theta, sigma_theta = los_and_radius_from_m(cone.n, m_cov)
    return ApparentSize(e, e_cov, theta, sigma_theta, cone, share + np.diag(rest))


def range_from_apparent_radius(radius_m: float, theta_rad: float, sigma_theta_rad: float) -> tuple[float, float]:
    """Range D = R / sin θ (Mortari eq. 39) and its one-sigma R cos θ / sin² θ · σ_θ (eq. 41, A3), m."""
    if not radius_m > 0:
        raise ValueError(f"radius_m must be positive, got {radius_m!r}")
    s = np.sin(theta_rad)
    return float(radius_m / s), float(radius_m * np.cos(theta_rad) / s**2 * sigma_theta_rad)


def _cone_from_ellipse(camera: Camera, p: F64) -> tuple[F64, float]:
    C = ellipse_to_conic(Ellipse(p[:2], p[2:4], float(p[4])))
    K = camera.K
    half, axis = cone_half_angles(K.T @ C @ K)
    return axis, float(np.sqrt(half[0] * half[1]))


def apparent_size_from_ellipse(camera: Camera, ellipse: Ellipse, cov5: ArrayLike | None = None) -> ApparentSize:
    """Line of sight (cone axis) and apparent radius from a fitted limb ellipse in ideal pixels.

    Parameters
    ----------
    camera : Camera — pinhole; the ellipse must be in ideal (undistorted) pixels.
    ellipse : Ellipse
    cov5 : (5, 5), optional — covariance of (cx, cy, a, b, angle) in px, px, px, px, rad; the
        result's covariances are propagated through a central-difference Jacobian (NaN if omitted).
    """
    p = np.r_[ellipse.center_px, ellipse.semi_axes_px, ellipse.angle_rad].astype(np.float64)
    axis, theta = _cone_from_ellipse(camera, p)
    if cov5 is None:
        return ApparentSize(axis, np.full((3, 3), np.nan), theta, float("nan"))
    cov5 = np.asarray(cov5, dtype=np.float64)
    if cov5.shape != (5, 5) or not np.all(np.isfinite(cov5)):
        raise ValueError(f"cov5 must be a finite (5, 5) covariance of (cx, cy, a, b, angle), got shape {cov5.shape}")
    steps = np.array([1e-4, 1e-4, 1e-4, 1e-4, 1e-7])
    J = np.zeros((4, 5))
    for k in range(5):
        dp = np.zeros(5)
        dp[k] = steps[k]
        a1, t1 = _cone_from_ellipse(camera, p + dp)
        a0, t0 = _cone_from_ellipse(camera, p - dp)
        J[:3, k] = (a1 * np.sign(a1 @ axis) - a0 * np.sign(a0 @ axis)) / (2 * steps[k])
        J[3, k] = (t1 - t0) / (2 * steps[k])
    P = J @ cov5 @ J.T
    return ApparentSize(axis, 0.5 * (P[:3, :3] + P[:3, :3].T), theta, float(np.sqrt(P[3, 3])))


@dataclass(frozen=True)
class NaiveEstimate:
    """Ellipse-centre-and-size conversion: LOS through the ellipse centre, θ = atan(mean semi-axis / f)."""

    los_cam: F64
    radius_rad: float
    range_m: float
    position_cam_m: F64


def naive_from_ellipse(camera: Camera, ellipse: Ellipse, radius_m: float) -> NaiveEstimate:
    """The naive baseline: body centre on the ray through the ellipse centre at range R / sin θ."""
    d = camera.K_inv @ np.r_[ellipse.center_px, 1.0]  # ideal pixels: no undistortion
    los = d / np.linalg.norm(d)
    theta = float(np.arctan(np.mean(ellipse.semi_axes_px) * camera.ifov_rad))
    rng, _ = range_from_apparent_radius(radius_m, theta, 0.0)
    return NaiveEstimate(los, theta, rng, los * rng)
