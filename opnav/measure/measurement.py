"""The measurement record handed from the limb stages to the filter.

Everything is in the camera frame of the frame's *measured* attitude, SI units (m, rad) and
ideal (distortion-free) pixels, (u, v) = (column, row).  A failed measurement is the same type
with ``status != "ok"``, a ``reason`` and NaN-filled numbers; it is falsy, so callers write
``if not meas:``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.geometry import cone_half_angles, limb_cone
from opnav.limb.points import LimbOffsetProfile, LimbPoints, correct_limb_points
from opnav.limb.result import ExtractionResult
from opnav.measure.apparent_size import fit_circular_cone
from opnav.measure.horizon import (
    HorizonOptions,
    PointNoise,
    bias_sensitivity,
    harmonic_basis,
    rays_and_jacobians,
    solve_horizon,
)
from opnav.measure.limb_noise import (
    DU_ZERNIKE5,
    EdgeNoiseModel,
    LimbIllumination,
    decorrelated_offsets,
    edge_noise_dn,
    edge_sigma_px,
    estimate_gain_e_per_dn,
    estimate_noise_dn,
    is_short_arc,
    limb_point_correlation,
    limb_point_cov,
    persistent_point_covariance,
)
from opnav.measure.noise_models import default_noise_model

F64 = NDArray[np.float64]

FINE_ALBEDO_REGIME = "fine albedo model"
"""``Measurement.offset_regime`` of a limb the limb-profile fit placed with its fine albedo model."""


def _nan(*shape: int) -> F64:
    return np.full(shape, np.nan)


@dataclass(frozen=True)
class Measurement:
    """Line of sight, apparent size, range and horizon position of one body in one frame.

    Attributes
    ----------
    t_ns : int
        Mid-exposure time, ns since the Unix epoch.
    method : str
        Extraction method that produced the limb points (e.g. ``"du"``).
    status, reason : str
        ``"ok"`` and ``""``, or a failure code and a human-readable reason.
    center_px : ndarray (2,), px
        Projection of the estimated body centre, ideal pixels.
    center_cov_px2 : ndarray (2, 2), px²
    los_cam : ndarray (3,)
        Unit vector camera → body centre, camera frame.
    los_cov : ndarray (3, 3)
        Covariance of ``los_cam``; rank 2 (in the plane orthogonal to ``los_cam``).
    apparent_radius_rad, apparent_radius_sigma_rad : float, rad
        Apparent angular radius of the body (geometric mean of the limb cone's principal
        half-angles; asin(R/ρ) for a sphere) and its one-sigma.
    range_m, range_sigma_m : float, m
        Camera-to-centre distance and its one-sigma; NaN if no body shape was given.
    position_cam_m : ndarray (3,), m
        Body centre in the camera frame (horizon solve); NaNs if no body shape was given.
    position_cov_cam_m2 : ndarray (3, 3), m²
    n_points : int
        Limb points given to the solver.
    n_rejected : int
        Limb points rejected by the residual test.
    inliers : ndarray (n_points,) of bool
        Mask of the points kept (empty if not applicable).
    nis : float
        Normalised residual statistic of the kept points, Σ r²/σ² / (n − dof); ≈ 1 when the
        limb-point covariance model is right.  NaN if not computed.
    position_bias_sensitivity_m_per_px : ndarray (3, 3), m/px
        Columns ∂position/∂c for systematic limb offsets [1, cos φ, sin φ] B c along the outward normals
        (eq. H4 of :mod:`opnav.measure.horizon`; B = ``offset_basis``, with B = I: c = (b₀, b₁, b₂) of
        b₀ + b₁ cos φ + b₂ sin φ); NaN when no normals or no body shape were given.
    offset_basis : ndarray (3, 3)
        B: identity for the pooled isotropic model; with a sun-aligned model and the illumination
        (:class:`opnav.measure.limb_noise.LimbIllumination`) the rotation to the Sun's image azimuth times
        the eigenvectors of the calibrated offset covariance, so the coefficients c are independent.
    offset_sigma_px : ndarray (3,), px
        One-sigmas of the coefficients c, √diag of ``offset_cov_px2`` (σ₀, σ₁, σ₁ for the pooled model without
        persistent offsets).  Zeros when no consider term was applied.
    offset_cov_px2 : ndarray (3, 3), px²
        Covariance P_c of the coefficients c, all of it already inside ``position_cov_cam_m2`` as S P_c Sᵀ (or, without
        a body shape, inside ``los_cov`` and ``apparent_radius_sigma_rad``): diag(σ²) of the eq. (H4) consider term
        plus the exact share of the persistent pattern (albedo texture at the limb, eq. H6 of
        :mod:`opnav.measure.horizon`).  The offsets come from the scene (photometry, albedo texture), not from the
        image noise, so they are correlated from frame to frame: a filter that estimates them as bias states takes
        S P_c Sᵀ out of the measurement's covariance (what is left is its white part) and gives the states P_c.
        NaN when not known (a Measurement built by hand): diag(``offset_sigma_px``²) then.
    los_bias_sensitivity_per_px : ndarray (3, 3), 1/px
        Without a body shape (circular-cone solve): columns ∂los_cam/∂b₀, ∂b₁, ∂b₂; NaN otherwise
        (a horizon measurement's LOS moves through ``position_bias_sensitivity_m_per_px``).
    radius_bias_sensitivity_rad_per_px : ndarray (3,), rad/px
        Without a body shape: ∂apparent_radius_rad/∂(b₀, b₁, b₂); NaN otherwise.
    offset_regime : str
        What the persistent offsets come from: :data:`FINE_ALBEDO_REGIME` where the limb-profile fit placed the limb
        with its fine albedo model (``opnav.limb.profile_fit.MODEL_CHOICE``), whose texture error is another
        realisation than the coarser models' on the same terrain; "" otherwise.  A filter that keeps the offsets as bias
        states starts them afresh where it changes (``filter.ekf``).
    """

    t_ns: int
    method: str
    status: str
    reason: str
    center_px: F64
    center_cov_px2: F64
    los_cam: F64
    los_cov: F64
    apparent_radius_rad: float
    apparent_radius_sigma_rad: float
    range_m: float
    range_sigma_m: float
    position_cam_m: F64
    position_cov_cam_m2: F64
    n_points: int
    n_rejected: int
    inliers: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    nis: float = float("nan")
    position_bias_sensitivity_m_per_px: F64 = field(default_factory=lambda: _nan(3, 3))
    offset_sigma_px: F64 = field(default_factory=lambda: np.zeros(3))
    offset_basis: F64 = field(default_factory=lambda: np.eye(3))
    offset_cov_px2: F64 = field(default_factory=lambda: _nan(3, 3))
    los_bias_sensitivity_per_px: F64 = field(default_factory=lambda: _nan(3, 3))
    radius_bias_sensitivity_rad_per_px: F64 = field(default_factory=lambda: _nan(3))
    offset_regime: str = ""

    def __bool__(self) -> bool:
        return self.status == "ok"

    @classmethod
    def failure(cls, t_ns: int, method: str, failure: Failure, *, n_points: int = 0) -> Measurement:
        """A failed measurement: ``status`` is the failure's code (e.g. ``"too_few_points"``), numbers are NaN."""
        if not isinstance(failure, Failure):
            raise ValueError(f"Measurement.failure needs an opnav.failure.Failure, got {type(failure).__name__}")
        return cls(
            t_ns=int(t_ns),
            method=method,
            status=str(failure.code),
            reason=failure.reason,
            center_px=_nan(2),
            center_cov_px2=_nan(2, 2),
            los_cam=_nan(3),
            los_cov=_nan(3, 3),
            apparent_radius_rad=float("nan"),
            apparent_radius_sigma_rad=float("nan"),
            range_m=float("nan"),
            range_sigma_m=float("nan"),
            position_cam_m=_nan(3),
            position_cov_cam_m2=_nan(3, 3),
            n_points=int(n_points),
            n_rejected=0,
        )

    def to_dict(self) -> dict:
        """Plain-Python (JSON-ready) view; arrays become nested lists, NaN stays NaN."""
        out: dict = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            out[name] = value.tolist() if isinstance(value, np.ndarray) else value
        return out


def _apparent_radius(A: F64, r: F64) -> float:
    half, _ = cone_half_angles(limb_cone(A, r))
    return float(np.sqrt(half[0] * half[1]))


def _cone_bias_sensitivity(camera: Camera, uv: F64, size, noise: PointNoise) -> tuple[F64, F64]:
    """∂los/∂b (3, 3) and ∂θ/∂b (3,) of a circular-cone solve ``size`` for limb offsets b along the
    normals: ∂m/∂b of eq. H4 (:func:`opnav.measure.horizon.bias_sensitivity`) through eq. A2 of
    :mod:`opnav.measure.apparent_size`, ∂e/∂m = (I − e eᵀ)/‖m‖, ∂θ/∂m = mᵀ/(‖m‖³ sin θ)."""
    s, ds = rays_and_jacobians(camera, uv)
    S = bias_sensitivity(size.cone, s, ds, noise.covariances(uv), noise.normal, noise.offset_basis)
    m = size.cone.n
    norm = float(np.linalg.norm(m))
    e = m / norm
    return ((np.eye(3) - np.outer(e, e)) / norm) @ S, (m / (norm**3 * np.sin(size.radius_rad))) @ S


def _center_px(camera: Camera, v: F64, v_cov: F64) -> tuple[F64, F64]:
    """Ideal-pixel projection K v / v_z of a camera-frame vector and its covariance."""
    x, y, z = v
    J = np.array([[camera.fx / z, 0.0, -camera.fx * x / z**2], [0.0, camera.fy / z, -camera.fy * y / z**2]])
    uv = np.array([camera.fx * x / z + camera.cx, camera.fy * y / z + camera.cy])
    P = J @ v_cov @ J.T
    return uv, 0.5 * (P + P.T)


def measure_limb(
    t_ns: int,
    method: str,
    camera: Camera,
    uv_px: ArrayLike,
    *,
    noise: PointNoise,
    radii_m: ArrayLike | None = None,
    R_cam_from_body: ArrayLike | None = None,
    options: HorizonOptions = HorizonOptions(),
) -> Measurement:
    """Turn limb points into a :class:`Measurement` with covariances.

    With ``radii_m`` the body centre comes from the horizon solve (:func:`opnav.measure.horizon.solve_horizon`);
    LOS, range, apparent radius (geometric mean of the limb cone's half-angles, eq. 1 of
    :mod:`opnav.geometry`) and projected centre are functions of it, their covariances first-order
    from its covariance (apparent radius through a central-difference Jacobian).  Without a shape,
    LOS and apparent radius come from the circular-cone solve (:func:`opnav.measure.apparent_size.fit_circular_cone`)
    and range/position are NaN.

    Parameters
    ----------
    t_ns : int — frame time, ns.  method : str — extraction method name, copied to the record.
    camera : Camera — ``uv_px`` are in its (possibly distorted) pixels.
    uv_px : (N, 2), px — limb points.
    noise : PointNoise — the points' noise (per-point σ or covariance, see :mod:`opnav.measure.limb_noise`), their
        correlation (eq. H5 of :mod:`opnav.measure.horizon`) and, with normals, the systematic offsets along them
        added to the covariances as consider parameters (eq. H4 of :mod:`opnav.measure.horizon`); its offset σs
        and basis are copied to ``offset_sigma_px`` and ``offset_basis``.
    radii_m : (3,), m, optional — body semi-axes.  R_cam_from_body : (3, 3), optional — v_cam = R v_body.
    options : HorizonOptions

    Returns
    -------
    Measurement; falsy (``status`` ≠ "ok") on an expected failure (too few points, degenerate rays).
    """
    uv = np.asarray(uv_px, dtype=np.float64)
    offset_sigma = noise.offset_sigmas_px
    basis = noise.basis
    if radii_m is None:
        size = fit_circular_cone(camera, uv, noise=noise, options=options)
        if not size:
            return Measurement.failure(t_ns, method, size, n_points=len(uv))
        center, center_cov = _center_px(camera, size.los_cam, size.los_cov)
        cone = size.cone
        if noise.normal is None:
            los_S, radius_S = _nan(3, 3), _nan(3)
        else:
            los_S, radius_S = _cone_bias_sensitivity(camera, uv, size, noise)
        return Measurement(
            t_ns=int(t_ns),
            method=method,
            status="ok",
            reason="",
            center_px=center,
            center_cov_px2=center_cov,
            los_cam=size.los_cam,
            los_cov=size.los_cov,
            apparent_radius_rad=size.radius_rad,
            apparent_radius_sigma_rad=size.radius_sigma_rad,
            range_m=float("nan"),
            range_sigma_m=float("nan"),
            position_cam_m=_nan(3),
            position_cov_cam_m2=_nan(3, 3),
            n_points=len(uv),
            n_rejected=int(np.count_nonzero(~cone.inliers)),
            inliers=cone.inliers,
            nis=cone.nis,
            offset_basis=basis,
            **_offsets(offset_sigma, size.persistent_offset_cov_px2),
            los_bias_sensitivity_per_px=los_S,
            radius_bias_sensitivity_rad_per_px=radius_S,
        )
    fit = solve_horizon(camera, uv, radii_m, R_cam_from_body, noise=noise, options=options)
    if not fit:
        return Measurement.failure(t_ns, method, fit, n_points=len(uv))
    r, P = fit.position_cam_m, fit.position_cov_cam_m2
    rng = float(np.linalg.norm(r))
    los = r / rng
    Jl = (np.eye(3) - np.outer(los, los)) / rng
    los_cov = Jl @ P @ Jl.T
    A = fit.T.T @ fit.T
    theta = _apparent_radius(A, r)
    h = 1e-6 * rng
    Jt = np.array([(_apparent_radius(A, r + h * e) - _apparent_radius(A, r - h * e)) / (2 * h) for e in np.eye(3)])
    center, center_cov = _center_px(camera, r, P)
    return Measurement(
        t_ns=int(t_ns),
        method=method,
        status="ok",
        reason="",
        center_px=center,
        center_cov_px2=center_cov,
        los_cam=los,
        los_cov=0.5 * (los_cov + los_cov.T),
        apparent_radius_rad=theta,
        apparent_radius_sigma_rad=float(np.sqrt(Jt @ P @ Jt)),
        range_m=rng,
        range_sigma_m=float(np.sqrt(los @ P @ los)),
        position_cam_m=r,
        position_cov_cam_m2=P,
        n_points=len(uv),
        n_rejected=fit.n_rejected,
        inliers=fit.cone.inliers,
        nis=fit.cone.nis,
        position_bias_sensitivity_m_per_px=fit.bias_sensitivity_m_per_px,
        offset_basis=basis,
        **_offsets(offset_sigma, fit.persistent_offset_cov_px2),
    )


def _persistent_sigmas(model: EdgeNoiseModel) -> F64 | None:
    """(σ₀, σ₁, σ₁) of the model's ``persistent_offset_sigma_px``, or None when it has none."""
    s0, s1 = model.persistent_offset_sigma_px
    return np.array([s0, s1, s1]) if s0 > 0 or s1 > 0 else None


def _offsets(consider_sigma: F64, persistent_cov: F64) -> dict[str, F64]:
    """``offset_cov_px2`` = diag(σ²) of the consider term + the persistent share, and ``offset_sigma_px`` its √diag."""
    P = np.diag(np.asarray(consider_sigma, dtype=np.float64) ** 2) + persistent_cov
    return {"offset_cov_px2": P, "offset_sigma_px": np.sqrt(np.diag(P))}


def measure_limb_points(
    t_ns: int,
    camera: Camera,
    limb_points: LimbPoints,
    *,
    noise_dn: float,
    radii_m: ArrayLike | None = None,
    R_cam_from_body: ArrayLike | None = None,
    noise_model: EdgeNoiseModel = DU_ZERNIKE5,
    gain_e_per_dn: float | None = None,
    background_dn: float = 0.0,
    illumination: LimbIllumination | None = None,
    options: HorizonOptions = HorizonOptions(),
    mode_cov_px2: ArrayLike | None = None,
) -> Measurement:
    """:func:`measure_limb` on an extraction's ``LimbPoints``, with per-point covariances from the
    edge-noise model (:mod:`opnav.measure.limb_noise`, eq. N1) evaluated on each point's contrast and blur,
    their along-limb correlation (eq. N3), and the model's systematic limb offsets as consider
    parameters: with ``illumination`` and a model with a phase table, σ₀, σ₁, σ₂ at its phase angle and
    apparent angular radius with the harmonics about the Sun's image azimuth
    (:meth:`EdgeNoiseModel.offset_sigmas`), else the pooled isotropic ``bias_sigma_px``,
    ``harmonic_sigma_px`` about φ = 0.  The model's persistent pattern (``persistent_pattern_sigma_px``: albedo
    texture at the limb) is a part of the pattern term; its exact share in the offset modes joins
    ``offset_cov_px2`` (eq. H6 of :mod:`opnav.measure.horizon`), and where ``persistent_offset_sigma_px`` exceeds
    that share the rest is added to the consider term.

    ``noise_dn`` is the image's background noise (DN); with ``gain_e_per_dn`` the shot noise at the
    edge midpoint (``background_dn`` + step/2, DN above the bias) is added.  Pixel-level points
    (``blur_px`` NaN, e.g. the Canny baseline) get the model σ at zero blur plus the 1/12 px²
    variance of integer quantisation.  Points whose contrast is not positive (``step_dn`` ≤ 0: not
    a bright-to-dark edge) are dropped and counted as rejected.  ``mode_cov_px2`` (3, 3), px²: the covariance of the
    limb's offset modes when the points were placed by another estimate of them (the limb-profile fit; eq. H7 of
    :mod:`opnav.measure.horizon`, ``PointNoise.mode_cov_px2``).
    """
    step = np.asarray(limb_points.step_dn, dtype=np.float64)
    good = np.isfinite(step) & (step > 0)
    if good.sum() == 0:
        return Measurement.failure(t_ns, limb_points.method, Failure(FailureCode.TOO_FEW_POINTS, "no limb points with positive contrast"))
    step = step[good]
    blur = np.asarray(limb_points.blur_px, dtype=np.float64)[good]
    pixel_level = ~np.isfinite(blur)
    noise = edge_noise_dn(noise_dn, background_dn + 0.5 * step, gain_e_per_dn)
    sigma = edge_sigma_px(noise, step, np.where(pixel_level, 0.0, blur), model=noise_model)
    sigma = np.where(pixel_level, np.sqrt(sigma**2 + 1.0 / 12.0), sigma)
    normal = np.asarray(limb_points.normal, dtype=np.float64)[good]
    cov = limb_point_cov(normal, sigma, model=noise_model)
    uv = np.asarray(limb_points.uv_px, dtype=np.float64)[good]
    if illumination is not None and noise_model.sun_aligned:
        short = len(normal) >= 3 and is_short_arc(normal)
        P_b = noise_model.offset_covariance(illumination.phase_rad, illumination.angular_radius_rad, short_arc=short)
        V, (sigma0, sigma1, sigma2) = decorrelated_offsets(P_b)
        basis = harmonic_basis(illumination.sun_azimuth_rad) @ V
    else:
        (sigma0, sigma1, sigma2), basis = noise_model.offset_sigmas(), np.eye(3)
    point_noise = PointNoise(
        cov_px2=cov,
        normal=normal,
        bias_sigma_px=sigma0,
        harmonic_sigma_px=sigma1,
        cross_harmonic_sigma_px=sigma2,
        offset_basis=basis,
        point_corr=limb_point_correlation(uv, sigma, model=noise_model),
        persistent_cov=persistent_point_covariance(uv, sigma, model=noise_model),
        persistent_sigma_px=_persistent_sigmas(noise_model),
        mode_cov_px2=mode_cov_px2,
    )
    meas = measure_limb(t_ns, limb_points.method, camera, uv, noise=point_noise, radii_m=radii_m,
                        R_cam_from_body=R_cam_from_body, options=options)
    if not meas or good.all():
        return meas
    inliers = np.zeros(len(good), dtype=bool)
    inliers[good] = meas.inliers
    return replace(meas, n_points=len(good), n_rejected=int(np.count_nonzero(~inliers)), inliers=inliers)


def measure_extraction(
    t_ns: int,
    camera: Camera,
    result: ExtractionResult,
    *,
    image: ArrayLike | None = None,
    radii_m: ArrayLike | None = None,
    R_cam_from_body: ArrayLike | None = None,
    noise_model: EdgeNoiseModel | None = None,
    gain_e_per_dn: float | None = None,
    bias_dn: float | None = None,
    limb_offsets: LimbOffsetProfile | None = None,
    sun_dir_cam: ArrayLike | None = None,
    options: HorizonOptions = HorizonOptions(),
) -> Measurement:
    """The measurement of one :func:`opnav.limb.extraction.extract` result (what replay and ``opnav measure`` call).

    A failed extraction gives a failed Measurement with its status and reason.  The pixel noise is
    the extraction's background noise (or, when it has none, :func:`opnav.measure.limb_noise.estimate_noise_dn`
    of ``image``, at least the rounding noise 1/√12 DN of an integer image) plus shot noise with ``gain_e_per_dn`` (e⁻/DN); when the gain is not given it is
    estimated from ``image`` by photon transfer (:func:`opnav.measure.limb_noise.estimate_gain_e_per_dn`),
    and without an image shot noise is left out (σ too small on bright bodies: check ``nis``).  With
    ``bias_dn`` the shot noise also counts the sky off the body (the segmentation's background minus
    the bias, :func:`measure_limb_points`' ``background_dn``); without it the sky is left out.
    A clipped limb left uncorrected (``result.saturation``, no ``limb_offsets``) gets the wider consider σs of
    :func:`saturated_noise_model`.

    Parameters
    ----------
    t_ns : int — frame time, ns.  camera : Camera.  result : ExtractionResult.
    image : (H, W), DN, optional — the image the extraction ran on.
    radii_m : (3,), m, optional — body semi-axes (position, range).  R_cam_from_body : (3, 3), optional.
    noise_model : EdgeNoiseModel, optional — default :func:`default_noise_model` of the extraction's
        method (corrected when ``limb_offsets`` is given or the extraction ran with
        ``ExtractionConfig.photometric``).
    gain_e_per_dn : float, optional.
    bias_dn : float, optional — the sensor's bias level, DN.
    limb_offsets : LimbOffsetProfile, optional — predicted photometric limb offsets
        (:func:`opnav.measure.limb_offset.predict_limb_offsets` at a first estimate); the points are moved
        inward by them before the solve (:func:`opnav.measure.limb_offset.correct_limb_points`).
    sun_dir_cam : (3,), optional — unit vector body → Sun, camera frame; with it the consider σs
        are taken at the phase angle and Sun azimuth of the extraction's line of sight (eq. H4,
        :class:`opnav.measure.limb_noise.LimbIllumination`, :meth:`opnav.measure.limb_noise.EdgeNoiseModel.offset_sigmas`).
    options : HorizonOptions.

    When ``result.limb_offsets`` was measured by the limb-profile fit (its ``fit_cov_px2``), that covariance of the
    limb's modes stands for the points' own noise in the horizon solve's covariance (eq. H7 of
    :mod:`opnav.measure.horizon`); the circular-cone solve (no body shape) keeps the points' noise model, wider.
    """
    if not result or result.limb_points is None:
        return Measurement.failure(t_ns, result.method, result.failure)
    seg = result.segmentation
    noise = float(result.noise_dn)
    if not (np.isfinite(noise) and noise > 0) and image is not None:
        noise = estimate_noise_dn(image)
        if not noise > 0 and np.asarray(image).dtype.kind in "ui":  # a flat or zero-floor quantised sky: the rounding noise
            noise = 1.0 / np.sqrt(12.0)
    if not (np.isfinite(noise) and noise > 0):
        why = ("the extraction gave no background noise and no image was given to estimate it" if image is None else
               "the image's background is exactly flat (noise 0) and not integer-valued, so not even its rounding noise is known")
        return Measurement.failure(t_ns, result.method, Failure(FailureCode.NO_NOISE_ESTIMATE, f"no image noise level: {why}"))
    if gain_e_per_dn is None and image is not None and seg is not None:
        gain_e_per_dn = estimate_gain_e_per_dn(image, seg.mask, seg.background_dn, noise)
    points = result.limb_points if limb_offsets is None else correct_limb_points(result.limb_points, limb_offsets)
    if noise_model is None:
        noise_model = default_noise_model(result.method, corrected=limb_offsets is not None or result.limb_offsets is not None)
    if limb_offsets is None and result.limb_offsets is None:
        noise_model = saturated_noise_model(noise_model, result)
    sky_dn = 0.0 if bias_dn is None or seg is None else max(seg.background_dn - bias_dn, 0.0)  # signal above the bias off the body
    fit = None if result.limb_offsets is None or limb_offsets is not None else result.limb_offsets.fit
    meas = measure_limb_points(
        t_ns,
        camera,
        points,
        noise_dn=noise,
        radii_m=radii_m,
        R_cam_from_body=R_cam_from_body,
        noise_model=noise_model,
        gain_e_per_dn=gain_e_per_dn,
        background_dn=sky_dn,
        illumination=extraction_illumination(camera, result, sun_dir_cam),
        options=options,
        mode_cov_px2=None if fit is None else result.limb_offsets.fit_cov_px2,
    )
    return replace(meas, offset_regime=FINE_ALBEDO_REGIME) if meas and fit is not None and fit.model == "rich" else meas


SATURATED_LIMB_SIGMA_PX = (1.6, 0.3)
"""(σ₀, σ₁) px of the mean and first-harmonic offsets of a clipped limb left uncorrected (every point saturated):
its edge sits where the blurred radiance crosses a fraction of the clip level, outward of the limb by
≈ σ_PSF Φ⁻¹(1 − 1/2r) at r times over the saturation level — radius +0.2 to +1.6 px and centre 0 to 0.2 px
from 1.2× to 16× over full well at σ_PSF = 0.8 px (``scripts/bench_saturation.py``, raw limb): σ₀ covers 16×, the
over-exposure itself being unknown when the limb is left raw."""


def saturated_noise_model(model: EdgeNoiseModel, result: ExtractionResult) -> EdgeNoiseModel:
    """``model`` with the consider σs of an uncorrected clipped limb (:data:`SATURATED_LIMB_SIGMA_PX`, scaled by the
    fraction f of the limb points that see saturated pixels) added in quadrature to its largest tabulated ones;
    ``model`` itself when no point is saturated."""
    sat, pts = result.saturation, result.limb_points
    if sat is None or not sat.n_points or pts is None or not len(pts.uv_px):
        return model
    f = sat.n_points / len(pts.uv_px)
    s0 = max([model.bias_sigma_px, *np.ravel(model.bias_sigma_by_phase_px)])
    s1 = max([model.harmonic_sigma_px, *np.ravel(model.harmonic_sigma_by_phase_px), *np.ravel(model.cross_harmonic_sigma_by_phase_px)])
    return replace(model, bias_sigma_px=float(np.hypot(s0, f * SATURATED_LIMB_SIGMA_PX[0])),
                   harmonic_sigma_px=float(np.hypot(s1, f * SATURATED_LIMB_SIGMA_PX[1])), phase_deg=(),
                   bias_sigma_by_phase_px=(), harmonic_sigma_by_phase_px=(), cross_harmonic_sigma_by_phase_px=(),
                   bias_harmonic_correlation_by_phase=(), angular_radius_deg=())


def extraction_illumination(camera: Camera, result: ExtractionResult, sun_dir_cam: ArrayLike | None) -> LimbIllumination | None:
    """Phase angle, Sun image azimuth and apparent angular radius at the extraction's line of sight and
    conic; None without a Sun direction or a line of sight."""
    if sun_dir_cam is None or result.measurement is None:
        return None
    los = np.asarray(result.measurement.los_cam, dtype=np.float64)
    if not (np.all(np.isfinite(los)) and los[2] > 0):
        return None
    theta = float(result.measurement.apparent_radius_rad)
    return LimbIllumination.from_directions(sun_dir_cam, los, camera.fx, camera.fy,
                                            theta if np.isfinite(theta) and 0.0 < theta < np.pi / 2 else None)
