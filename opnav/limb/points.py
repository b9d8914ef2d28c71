"""Sub-pixel limb points (:class:`LimbPoints`), the helpers every method builds them with, and the
photometric offset profile that moves them (:class:`LimbOffsetProfile`).

Pixel convention: (u, v) = (column, row), centre of the top-left pixel at (0, 0); the outward normal
points from the body into space (bright → dark).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.camera import Camera
from opnav.geometry import Ellipse
from opnav.image.gradient import PREWITT_H, PREWITT_V, bilinear
from opnav.image.patches import gather_patches
from opnav.photometry import ReflectanceLaw

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class LimbPoints:
    """Sub-pixel limb points.

    ``uv_px``: (N, 2) image pixels (u, v) as measured (distorted if the camera has distortion).
    ``uv_ideal_px``: (N, 2) the same points in ideal pinhole pixels (what the fit uses).
    ``normal``: (N, 2) unit outward normal (from the body into space, bright → dark).
    ``step_dn``: (N,) edge contrast (body − background) DN. ``blur_px``: (N,) Gaussian edge width σ, px.
    ``method``: name of the sub-pixel method.  ``saturated``: (N,) bool, the point's operator window touches a
    saturated pixel (``opnav.limb.saturated_points``; None when not assessed).
    """

    uv_px: F64
    uv_ideal_px: F64
    normal: F64
    step_dn: F64
    blur_px: F64
    method: str
    saturated: NDArray[np.bool_] | None = None


def limb_points(camera: Camera, image: F64, uv: F64, normal: F64, *, blur_px: float, method: str,
                probe_px: float) -> LimbPoints:
    """:class:`LimbPoints` at measured pixels ``uv`` (N, 2) with outward ``normal`` (N, 2): ideal pixels from
    the camera, contrast from :func:`step_dn` at ``probe_px``, one edge width ``blur_px`` for all."""
    return LimbPoints(
        uv_px=uv,
        uv_ideal_px=ideal_pixels(camera, uv),
        normal=normal,
        step_dn=step_dn(image, uv, normal, probe_px),
        blur_px=np.full(uv.shape[0], blur_px),
        method=method,
    )


def outward_normals(img: F64, uv_int: F64) -> F64:
    """Unit outward (bright → dark) normals at integer pixels from 3×3 Prewitt patches."""
    patches, _ = gather_patches(img, uv_int, 3)
    g = np.stack([np.einsum("nij,ij->n", patches, PREWITT_H), np.einsum("nij,ij->n", patches, PREWITT_V)], axis=1)
    return -g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)


def step_dn(img: F64, uv: F64, normal: F64, probe_px: float) -> F64:
    """Edge contrast: image inside minus outside at ``probe_px`` along the normal (bilinear)."""
    inside = bilinear(img, uv[:, 0] - probe_px * normal[:, 0], uv[:, 1] - probe_px * normal[:, 1])
    outside = bilinear(img, uv[:, 0] + probe_px * normal[:, 0], uv[:, 1] + probe_px * normal[:, 1])
    return inside - outside


def distorted_pixels(camera: Camera, uv_ideal: F64) -> F64:
    """Ideal pinhole pixels (N, 2) → the camera's measured (distorted) pixels (N, 2), the inverse of :func:`ideal_pixels`
    (a copy when there is no distortion)."""
    if not camera.has_distortion:
        return np.array(uv_ideal, dtype=np.float64)
    rays = np.column_stack([(uv_ideal[:, 0] - camera.cx) / camera.fx, (uv_ideal[:, 1] - camera.cy) / camera.fy,
                            np.ones(len(uv_ideal))])
    return camera.project(rays)


def ideal_pixels(camera: Camera, uv: F64) -> F64:
    """Measured (distorted) pixels (N, 2) → ideal pinhole pixels (N, 2) (a copy when there is no distortion)."""
    if not camera.has_distortion:
        return uv.copy()
    xd = np.stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy], axis=1)
    xn = camera.undistort(xd)
    return np.stack([camera.fx * xn[:, 0] + camera.cx, camera.fy * xn[:, 1] + camera.cy], axis=1)


ALBEDO_MODELS = ("plain", "full", "rich")
"""The limb-profile fit's albedo models, fewest terms first (``LimbProfileFit.model``; Rerun logs the index)."""


@dataclass(frozen=True)
class LimbProfileFit:
    """The fitted limb displacement s(φ) = c₀ + c₁ cos φ + c₂ sin φ (eq. F1; px, + outward, ideal pixels) from the
    starting limb, its covariance ``cov_px2`` (3, 3) ((JᵀWJ)⁻¹ scaled by the reduced χ² where that exceeds 1), the
    fitted PSF σ and its σ (px), the pixels used and dropped, the reduced χ², the iterations, the DN of the clipped
    sky floor it modelled (``opnav.image.clipped_sky``; NaN: the sky was not clipped), the albedo model the data
    chose (``opnav.limb.profile_fit.MODEL_CHOICE``): "full" (eq. F2), "plain" (a constant brightness along the arc, no
    gradient) or "rich" (finer albedo terms), −2 ln L of that fit up to a constant, Σ (r²/var + ln var) over the
    pixels used (what fits of one band with other laws compare by), and ``form_cov_px2`` (3, 3) px²: the mean of
    Δₖ Δₖᵀ over the changes Δₖ of the modes when the same band is fitted with each of the law's other published forms
    (``ReflectanceLaw.variants``), a consider covariance of known direction (None for a law with none);
    ``band_contrast`` the relative albedo contrast the fit leaves in its band (eq. F3 of ``opnav.limb.profile_fit``;
    NaN: too few pixels), ``gradient`` whether the albedo's gradient away from the limb was a candidate (limbs of at
    least ``opnav.limb.profile_fit.GRADIENT_MIN_RADIUS_PX``) and ``phase_deg`` the phase angle at the body's centre."""

    modes_px: F64
    cov_px2: F64
    psf_sigma_px: float
    psf_sigma_sd_px: float
    n_pixels: int
    n_rejected: int
    chi2_per_dof: float
    iterations: int
    sky_floor_dn: float = float("nan")
    model: str = "full"
    neg2_log_likelihood: float = float("nan")
    form_cov_px2: F64 | None = None
    band_contrast: float = float("nan")
    gradient: bool = False
    phase_deg: float = float("nan")

    def __post_init__(self) -> None:
        if self.model not in ALBEDO_MODELS:
            raise ValueError(f"LimbProfileFit.model must be one of {', '.join(ALBEDO_MODELS)}, got {self.model!r}")

    def shift_px(self, phi_rad: F64) -> F64:
        """s(φ) at outward normal angles ``phi_rad`` (px, + outward)."""
        phi = np.asarray(phi_rad, dtype=np.float64)
        return self.modes_px[0] + self.modes_px[1] * np.cos(phi) + self.modes_px[2] * np.sin(phi)


@dataclass(frozen=True)
class LimbOffsetProfile:
    """Predicted offset (px, + outward) of the extracted limb points from the geometric limb,
    tabulated against the outward normal angle φ = atan2(n_v, n_u) (sorted, rad) of ``ellipse``, the fitted limb (ideal
    pixels) the prediction was made on, at each point (:func:`ellipse_normals`; None: of the points' own normals,
    :meth:`normals`); ``law`` and
    ``psf_sigma_px`` are what it was predicted from (None / NaN when not recorded); ``sigma_px`` the 1σ
    (σ₀, σ₁) of the mean and first-harmonic offsets it leaves (NaN when not assessed); ``albedo_contrast``
    the lit disk's relative albedo contrast, which the uniform-albedo model does not see
    (``opnav.measure.albedo_contrast``; NaN when not measured) and ``albedo_correlation_px`` the correlation length
    of its pattern, px (eq. C3 there; NaN when not measured); ``fit`` the limb-profile fit (``opnav.limb.profile_fit``)
    when the profile was measured from the image rather than predicted (None), whose ``cov_px2`` (3, 3) px² is the
    covariance of the profile's modes (b₀, b₁, b₂) of [1, cos φ, sin φ] (with its ``form_cov_px2``: :attr:`fit_cov_px2`)."""

    phi_rad: F64
    offset_px: F64
    law: ReflectanceLaw | None = None
    psf_sigma_px: float = float("nan")
    sigma_px: tuple[float, float] = (float("nan"), float("nan"))
    albedo_contrast: float = float("nan")
    albedo_correlation_px: float = float("nan")
    ellipse: Ellipse | None = None
    fit: LimbProfileFit | None = None

    @property
    def fit_cov_px2(self) -> F64 | None:
        """The covariance (3, 3) px² of the modes of a profile measured by the limb-profile fit (None: predicted): the
        fit's own plus its law-form consider term (``LimbProfileFit.form_cov_px2``)."""
        if self.fit is None:
            return None
        return self.fit.cov_px2 if self.fit.form_cov_px2 is None else self.fit.cov_px2 + self.fit.form_cov_px2

    def at(self, normal: ArrayLike) -> F64:
        """Offsets (N,) at unit normals (N, 2), periodic linear interpolation in φ."""
        n = np.asarray(normal, dtype=np.float64)
        return np.interp(np.arctan2(n[:, 1], n[:, 0]), self.phi_rad, self.offset_px, period=2.0 * np.pi)

    def normals(self, points: LimbPoints) -> F64:
        """The unit normals (N, 2) whose angle φ the profile is read at for ``points``: those of :attr:`ellipse` at
        the points (ideal pixels), else the points' own.

        Not the operator's normal: where the brightness varies along the limb (a Lambert limb towards the
        terminator) the edge operator's normal tilts towards the brighter side, by up to 4° on a 40 px disk at
        40° phase, and the offset there changes by 0.02 px per degree; read at the tilted angle, the profile
        over-corrected those points by 0.06 px (docs/results/photometric.md, session 12)."""
        return points.normal if self.ellipse is None else ellipse_normals(self.ellipse, points.uv_ideal_px)

    def offsets(self, points: LimbPoints) -> F64:
        """The predicted offsets (N,) of ``points``, px (+ outward): :meth:`at` their :meth:`normals`."""
        return self.at(self.normals(points))


def ellipse_normals(ellipse: Ellipse, uv: ArrayLike) -> F64:
    """Unit outward normals (N, 2) of the level curves of ``ellipse``'s conic through the points ``uv`` (N, 2): its
    gradient direction 2 (C x)₁,₂ there (interior negative, ``opnav.geometry.normalize_conic``), the ellipse's own
    normal for a point on it."""
    C = ellipse.to_conic()
    uv = np.asarray(uv, dtype=np.float64)
    g = uv @ C[:2, :2] + C[2, :2]
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def unwrap_arc(phi: F64) -> F64:
    """Angles (rad) shifted by multiples of 2π so that the largest empty gap of the circle lies at the ends.

    A partial limb arc whose middle faces φ = ±π (Sun towards −u) would otherwise be split by the
    atan2 cut, and a median group of :func:`smooth_profile` would straddle the arc's two far ends.
    """
    s = np.sort(np.mod(phi, 2.0 * np.pi))
    gaps = np.diff(np.append(s, s[0] + 2.0 * np.pi))
    start = s[(int(np.argmax(gaps)) + 1) % s.size]
    return start + np.mod(phi - start, 2.0 * np.pi)


def correct_limb_points(points: LimbPoints, profile: LimbOffsetProfile) -> LimbPoints:
    """Limb points moved inward by the predicted offset at their normal angle: uv − δ(φ) n, n the profile's
    :meth:`~LimbOffsetProfile.normals` (the normal its offsets are measured along)."""
    normal = profile.normals(points)
    shift = profile.at(normal)[:, None] * normal
    return replace(points, uv_px=points.uv_px - shift, uv_ideal_px=points.uv_ideal_px - shift)


__all__ = [
    "ALBEDO_MODELS",
    "LimbOffsetProfile",
    "LimbPoints",
    "LimbProfileFit",
    "correct_limb_points",
    "distorted_pixels",
    "ellipse_normals",
    "ideal_pixels",
    "limb_points",
    "outward_normals",
    "step_dn",
    "unwrap_arc",
]
