"""Camera attitude from the stars in the image: identification against a prior, then weighted Wahba.

The body's line of sight is only as good as the attitude that rotates it into the inertial
frame; measuring it against the star field in the same image (Zhang et al. 2019, §I: a combined
star tracker and navigation camera, "the star can determine the attitude of the spacecraft")
removes the separate star tracker's alignment and knowledge error from the LOS.

Identification (recursive, the prior makes it a tracking problem, not a lost-in-space one).
With the prior attitude R (stored attitude) and its covariance Σ₀ (rad², camera frame) the
catalogue stars brighter than a limit are projected, b̂ᵢ = Rᵀ aᵢ, ûᵢ = π(b̂ᵢ).  A camera-frame
rotation error δθ moves b̂ by [b̂]× δθ, so the predicted pixel has covariance

    Pᵢ = Jᵢ [b̂ᵢ]× Σ₀ [b̂ᵢ]×ᵀ Jᵢᵀ,   Jᵢ = ∂π/∂b at b̂ᵢ                                    (1)

and a detection j at uⱼ with centroid covariance Cⱼ is a candidate for star i when

    d²ᵢⱼ = (uⱼ − ûᵢ)ᵀ (Pᵢ + Cⱼ + s²I)⁻¹ (uⱼ − ûᵢ) ≤ g²                                  (2)

(s: a floor for unmodelled centroid error).  A pair is kept only when it is the sole candidate
of both its star and its detection (ambiguous pairs are dropped, never guessed).  After the
first solve, (1)–(2) run once more with the solved attitude and its covariance (3) as the prior,
which picks up the stars the wide first gate made ambiguous and drops the ones that no longer fit.

Attitude (Wahba's problem; Shuster & Oh 1981).  With camera-frame unit rays bⱼ through the
matched centroids and σⱼ² = ½ tr(∂b/∂u Cⱼ ∂b/∂uᵀ) (rad²), R_inertial_from_cam minimises
½ Σ wⱼ ‖aᵢ − R bⱼ‖², wⱼ = 1/σⱼ² (``scipy.spatial.transform.Rotation.align_vectors``), and the
error δθ of R = R_true exp([δθ]×), a rotation vector in the camera frame, has the QUEST covariance

    Σ_θ = (Σⱼ wⱼ (I − bⱼ bⱼᵀ))⁻¹.                                                        (3)

Consistency: the matched residuals must pass χ²(2K − 3) at ``OPTIONS.consistency_probability``
with the covariance of (2) without the prior term; otherwise the solve is rejected (a false
match or a wrong prior), never returned.

References
----------
Zhang, Jiang, Zhang, Lu (2019), IEEE Access 7 (§I: synchronous star / body extraction);
Shuster, M. D., Oh, S. D. (1981), "Three-axis attitude determination from vector observations",
J. Guidance Control 4(1), 70–77 (QUEST covariance, eq. 3);
Wahba, G. (1965), SIAM Review 7(3), 409 (the loss minimised).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.frame import rotation_from_quat
from opnav.measure.horizon import rays_and_jacobians
from opnav.measure.measurement import Measurement
from opnav.stars.catalog import StarCatalog
from opnav.stats import chi2_quantile

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class StarIdOptions:
    """Knobs of the identification and solve.

    Attributes
    ----------
    mag_limit : float
        Catalogue stars fainter than this V magnitude are not projected (inf: all).  Set it near the
        detector's limiting magnitude so faint catalogue stars cannot claim a noise detection.
    gate_probability : float
        Probability mass of the 2-dof Mahalanobis gate of eq. (2); 1 − 1e-6 gives g ≈ 5.3σ.
    floor_px : float
        s of eq. (2), px: centroid error the detector's covariance does not describe (PSF
        asymmetry, blending).  Only widens gates and the consistency test, never the weights.
    min_stars : int
        Fewest matched stars for a solve (3: two fix the attitude, the third checks it).
    consistency_probability : float
        χ²(2K − 3) level of the post-fit residual test.
    """

    mag_limit: float = np.inf
    gate_probability: float = 1.0 - 1e-6
    floor_px: float = 0.1
    min_stars: int = 3
    consistency_probability: float = 1.0 - 1e-6

    def __post_init__(self) -> None:
        if np.isnan(self.mag_limit):
            raise ValueError("StarIdOptions.mag_limit must be a number (inf for all stars), got nan")
        for name in ("gate_probability", "consistency_probability"):
            p = getattr(self, name)
            if not 0.0 < p < 1.0:
                raise ValueError(f"StarIdOptions.{name} must be in (0, 1), got {p!r}")
        if not (np.isfinite(self.floor_px) and self.floor_px >= 0.0):
            raise ValueError(f"StarIdOptions.floor_px must be ≥ 0, got {self.floor_px!r}")
        if int(self.min_stars) != self.min_stars or self.min_stars < 2:
            raise ValueError(f"StarIdOptions.min_stars must be an integer ≥ 2, got {self.min_stars!r}")


OPTIONS = StarIdOptions()


@dataclass(frozen=True)
class StarAttitude:
    """Attitude of one frame from its stars.

    Attributes
    ----------
    status, reason : str
        ``"ok"`` and ``""``, or a failure code (``too_few_stars``, ``too_few_matches``,
        ``inconsistent``) and why.  Falsy on failure.
    q_inertial_from_cam : ndarray (4,)
        (x, y, z, w); NaN on failure.
    cov_rad2 : ndarray (3, 3), rad²
        Covariance of the rotation-vector error δθ in the camera frame (R = R_true exp([δθ]×)),
        eq. (3); NaN on failure.
    catalog_index, detection_index : ndarray (K,) int
        Matched pairs: catalogue row and detection row (of the last identification pass).
    residuals_px : ndarray (K, 2), px
        Detected minus predicted centroid with the solved attitude (image pixels); with the prior
        on failure.
    n_detected, n_predicted, n_matched : int
        Detections given, catalogue stars projected into the image, pairs kept.
    chi2 : float
        Post-fit Σ rᵀ (C + s²I)⁻¹ r of the matched stars (NaN when not solved).
    """

    status: str
    reason: str
    q_inertial_from_cam: F64
    cov_rad2: F64
    catalog_index: I64
    detection_index: I64
    residuals_px: F64
    n_detected: int
    n_predicted: int
    n_matched: int
    chi2: float = float("nan")

    def __bool__(self) -> bool:
        return self.status == "ok"

    @property
    def matched(self) -> NDArray[np.bool_]:
        """Mask over the detections (n_detected,): True for those matched to a catalogue star."""
        mask = np.zeros(self.n_detected, dtype=bool)
        mask[self.detection_index] = True
        return mask


@dataclass(frozen=True)
class _Matches:
    catalog_index: I64
    detection_index: I64
    n_predicted: int


def _skew(v: F64) -> F64:
    """[v]× for rows of v (N, 3) → (N, 3, 3)."""
    z = np.zeros(v.shape[0])
    x, y, w = v[:, 0], v[:, 1], v[:, 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], axis=1)


def _pixel_jacobian(camera: Camera, b: F64) -> F64:
    """∂(u, v)/∂b (N, 2, 3) of the ideal pinhole at camera-frame directions b (N, 3)."""
    x, y, z = b[:, 0], b[:, 1], b[:, 2]
    zero = np.zeros_like(z)
    row_u = np.stack([camera.fx / z, zero, -camera.fx * x / z**2], axis=-1)
    row_v = np.stack([zero, camera.fy / z, -camera.fy * y / z**2], axis=-1)
    return np.stack([row_u, row_v], axis=1)


def _identify(
    camera: Camera, catalog: StarCatalog, R_inertial_from_cam: Rotation, prior_cov_rad2: F64,
    uv: F64, cov_px2: F64, options: StarIdOptions,
) -> _Matches:  # fmt: skip
    """Unambiguous catalogue–detection pairs inside the gate of eq. (2)."""
    bright = catalog.magnitude <= options.mag_limit
    idx = np.flatnonzero(bright)
    b = R_inertial_from_cam.inv().apply(catalog.dir_inertial[idx])
    front = b[:, 2] > 0
    idx, b = idx[front], b[front]
    pred = camera.project(b)
    inside = camera.in_image(pred)
    idx, b, pred = idx[inside], b[inside], pred[inside]
    empty = np.zeros(0, dtype=np.int64)
    if len(idx) == 0 or len(uv) == 0:
        return _Matches(empty, empty, len(idx))
    J = _pixel_jacobian(camera, b)
    S = _skew(b)
    P = J @ S @ prior_cov_rad2 @ np.swapaxes(S, 1, 2) @ np.swapaxes(J, 1, 2)  # eq. (1)
    C = P[:, None] + cov_px2[None] + options.floor_px**2 * np.eye(2)  # (M, N, 2, 2)
    r = uv[None] - pred[:, None]  # (M, N, 2)
    d2 = np.einsum("mni,mni->mn", r, np.linalg.solve(C, r[..., None])[..., 0])  # eq. (2)
    cand = d2 <= chi2_quantile(options.gate_probability, 2)
    unique = cand & (cand.sum(axis=1, keepdims=True) == 1) & (cand.sum(axis=0, keepdims=True) == 1)
    rows, cols = np.nonzero(unique)
    return _Matches(idx[rows].astype(np.int64), cols.astype(np.int64), len(idx))


def _solve(camera: Camera, a: F64, uv: F64, cov_px2: F64) -> tuple[Rotation, F64]:
    """Weighted Wahba solution R_inertial_from_cam and its camera-frame covariance, eq. (3)."""
    b, db = rays_and_jacobians(camera, uv)
    ray_cov = db @ cov_px2 @ np.swapaxes(db, 1, 2)
    w = 2.0 / np.trace(ray_cov, axis1=1, axis2=2)  # 1/σ², σ² = ½ tr (isotropic in the tangent plane)
    rot, _ = Rotation.align_vectors(a, b, weights=w)
    info = np.einsum("n,nij->ij", w, np.eye(3)[None] - b[:, :, None] * b[:, None, :])
    return rot, np.linalg.inv(info)  # eq. (3); 3×3 and SPD when ≥ 2 rays are not parallel


def _residuals(camera: Camera, rot: Rotation, a: F64, uv: F64) -> F64:
    return uv - camera.project(rot.inv().apply(a))


def _failure(failure: Failure, matches: _Matches | None, residuals: F64, n_detected: int, n_predicted: int) -> StarAttitude:
    empty = np.zeros(0, dtype=np.int64)
    cat = empty if matches is None else matches.catalog_index
    det = empty if matches is None else matches.detection_index
    return StarAttitude(str(failure.code), failure.reason, np.full(4, np.nan), np.full((3, 3), np.nan), cat, det, residuals,
                        n_detected, n_predicted, len(cat))  # fmt: skip


def _check_inputs(uv_px, cov_px2, prior_cov_rad2) -> tuple[F64, F64, F64]:
    uv = np.asarray(uv_px, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or not np.all(np.isfinite(uv)):
        raise ValueError(f"uv_px must be a finite (N, 2) array of detected centroids, got shape {uv.shape}")
    cov = np.asarray(cov_px2, dtype=np.float64)
    if cov.shape != (uv.shape[0], 2, 2) or not np.all(np.isfinite(cov)):
        raise ValueError(f"cov_px2 must be finite (N, 2, 2) = ({uv.shape[0]}, 2, 2), got shape {cov.shape}")
    if uv.shape[0] and np.any(np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, 1, 2))) <= 0):
        raise ValueError("cov_px2: every centroid covariance must be positive definite")
    prior = np.asarray(prior_cov_rad2, dtype=np.float64)
    if prior.shape != (3, 3) or not np.all(np.isfinite(prior)) or np.any(np.linalg.eigvalsh(0.5 * (prior + prior.T)) < 0):
        raise ValueError(f"prior_cov_rad2 must be a finite positive semi-definite (3, 3) matrix, got {prior.tolist()!r}")
    return uv, cov, prior


def _match_failure(camera: Camera, catalog: StarCatalog, m: _Matches, rot: Rotation, uv: F64,
                   options: StarIdOptions) -> StarAttitude | None:
    """The failure of an identification pass with too few projected stars or pairs, else None."""
    n_det, k_min = uv.shape[0], int(options.min_stars)
    if m.n_predicted < k_min:
        return _failure(Failure(FailureCode.TOO_FEW_STARS, f"{m.n_predicted} catalogue stars (V ≤ {options.mag_limit:g}) in the field, "
                        f"need {k_min}"), m, np.zeros((0, 2)), n_det, m.n_predicted)  # fmt: skip
    if len(m.catalog_index) < k_min:
        res = _residuals(camera, rot, catalog.dir_inertial[m.catalog_index], uv[m.detection_index])
        return _failure(Failure(FailureCode.TOO_FEW_MATCHES, f"{len(m.catalog_index)} of {n_det} detections matched unambiguously "
                        f"({m.n_predicted} catalogue stars in the field), need {k_min}"), m, res, n_det, m.n_predicted)  # fmt: skip
    return None


def star_attitude(
    camera: Camera,
    catalog: StarCatalog,
    uv_px: ArrayLike,
    cov_px2: ArrayLike,
    q_prior_inertial_from_cam: ArrayLike,
    prior_cov_rad2: ArrayLike,
    *,
    options: StarIdOptions = OPTIONS,
) -> StarAttitude:
    """Identify detected stars against the catalogue with a prior attitude and solve for the attitude.

    Parameters
    ----------
    camera : Camera
    catalog : StarCatalog
    uv_px : array_like (N, 2), px
        Detected centroids in image pixels (u, v) = (column, row), as on the raw image.
    cov_px2 : array_like (N, 2, 2), px²
        Their covariances (positive definite).
    q_prior_inertial_from_cam : array_like (4,)
        Prior attitude (x, y, z, w), e.g. the frame's stored attitude.
    prior_cov_rad2 : array_like (3, 3), rad²
        Covariance of the prior's rotation-vector error, camera frame (diag σ² for per-axis σ).
    options : StarIdOptions

    Returns
    -------
    StarAttitude
        Falsy with ``too_few_stars`` (fewer detections or projected catalogue stars than
        ``min_stars``), ``too_few_matches`` or ``inconsistent`` (residual test failed).

    Raises
    ------
    ValueError
        Malformed centroids, covariances, prior quaternion or prior covariance.
    """
    uv, cov, prior = _check_inputs(uv_px, cov_px2, prior_cov_rad2)
    rot = rotation_from_quat(np.asarray(q_prior_inertial_from_cam, dtype=np.float64), what="q_prior_inertial_from_cam")
    n_det, k_min = uv.shape[0], int(options.min_stars)
    none = np.zeros((0, 2))
    if n_det < k_min:
        return _failure(Failure(FailureCode.TOO_FEW_STARS, f"{n_det} stars detected, need {k_min}"), None, none, n_det, 0)
    m = _identify(camera, catalog, rot, prior, uv, cov, options)
    failure = _match_failure(camera, catalog, m, rot, uv, options)
    if failure is not None:
        return failure
    est, cov_rad2 = _solve(camera, catalog.dir_inertial[m.catalog_index], uv[m.detection_index], cov[m.detection_index])
    m = _identify(camera, catalog, est, cov_rad2, uv, cov, options)  # second pass: the first solution as prior
    failure = _match_failure(camera, catalog, m, est, uv, options)
    if failure is not None:
        return failure
    a = catalog.dir_inertial[m.catalog_index]
    est, cov_rad2 = _solve(camera, a, uv[m.detection_index], cov[m.detection_index])
    res = _residuals(camera, est, a, uv[m.detection_index])
    c = cov[m.detection_index] + options.floor_px**2 * np.eye(2)
    stat = float(np.einsum("ni,ni->", res, np.linalg.solve(c, res[..., None])[..., 0]))
    dof = 2 * len(a) - 3
    limit = float(chi2_quantile(options.consistency_probability, dof))
    if not stat <= limit:
        return _failure(Failure(FailureCode.INCONSISTENT, f"post-fit residual χ² {stat:.4g} > χ²_{dof} limit {limit:.4g} "
                        f"({len(a)} matched stars)"), m, res, n_det, m.n_predicted)  # fmt: skip
    return StarAttitude("ok", "", est.as_quat(), 0.5 * (cov_rad2 + cov_rad2.T), m.catalog_index, m.detection_index,
                        res, n_det, m.n_predicted, len(a), stat)  # fmt: skip


def attitude_error_rad(q_estimate: ArrayLike, q_true: ArrayLike) -> F64:
    """Rotation-vector error δθ (3,), rad, camera frame, of an (x, y, z, w) estimate: R_est = R_true exp([δθ]×)."""
    return (Rotation.from_quat(q_true).inv() * Rotation.from_quat(q_estimate)).as_rotvec()


def with_attitude_covariance(measurement: Measurement, cov_rad2: ArrayLike, camera: Camera) -> Measurement:
    """The measurement as seen through an uncertain attitude: its camera-frame covariances plus the
    attitude term, for a filter that maps it to the inertial frame with that attitude.

    A rotation-vector error δθ ~ N(0, Σ_θ) of the camera attitude moves a camera-frame vector p by
    [p]× δθ (``filter.models`` module notes, there for a diagonal Σ_θ), adding
    A(p) = [p]× Σ_θ [p]×ᵀ to ``position_cov_cam_m2`` (p = ``position_cam_m``), A(m) to ``los_cov``
    (m = ``los_cam``) and J A(m) Jᵀ to ``center_cov_px2`` (J = ∂(u, v)/∂m of the ideal pinhole).

    Parameters
    ----------
    measurement : Measurement
        An ``ok`` measurement (a failed one is returned unchanged).
    cov_rad2 : array_like (3, 3), rad²
        Σ_θ, camera frame (e.g. ``StarAttitude.cov_rad2``).
    camera : Camera
    """
    if not measurement:
        return measurement
    sigma = np.asarray(cov_rad2, dtype=np.float64)
    m = np.asarray(measurement.los_cam, dtype=np.float64)[None]
    p = np.asarray(measurement.position_cam_m, dtype=np.float64)[None]
    Sm, Sp = _skew(m), _skew(p)
    A_m = (Sm @ sigma @ np.swapaxes(Sm, 1, 2))[0]
    J = _pixel_jacobian(camera, m)[0]
    return replace(
        measurement,
        los_cov=np.asarray(measurement.los_cov) + A_m,
        center_cov_px2=np.asarray(measurement.center_cov_px2) + J @ A_m @ J.T,
        position_cov_cam_m2=np.asarray(measurement.position_cov_cam_m2) + (Sp @ sigma @ np.swapaxes(Sp, 1, 2))[0],
    )
