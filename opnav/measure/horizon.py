"""Non-iterative horizon-based position of a triaxial ellipsoid (Christian & Robinson 2016).

Maths
-----
The body is {x : (x − r)ᵀ A (x − r) = 1} in the camera frame, A = R D⁻² Rᵀ with D = diag(a, b, c)
and R = R_cam_from_body.  With the whitening T = D⁻¹ Rᵀ (so A = TᵀT) the body becomes the unit
sphere centred at r' = T r.  A limb ray s (unit, camera frame) maps to the whitened unit ray
s' = T s / ‖T s‖, and every whitened limb ray grazes the unit sphere, so it makes the same
angle with r':  s'ᵀ r' = ‖r'‖ cos θ = √(r'ᵀr' − 1).  Dividing by √(r'ᵀr' − 1),

    s'ᵢᵀ n = 1,   n = r' / √(r'ᵀr' − 1)                                               (H1)

is *linear* in n: stack the rows H = [s'ᵢᵀ] and solve H n = 1 by (weighted) least squares.  Then
r'ᵀr' = nᵀn / (nᵀn − 1), hence

    r' = n / √(nᵀn − 1),    r = T⁻¹ r' = R D r'                                        (H2)

(Christian & Robinson 2016; the paper is not in the project's seeds, so this is derived here from
the tangency condition and checked against ``opnav.geometry.limb_truth`` to 1e-9; the sign is
fixed by s'ᵢᵀ n = +1 > 0, i.e. the body is in front of the camera.)  For a sphere of radius ρ,
T = I/ρ, s' = s and ‖n‖ = 1/cos θ, so ‖r‖ = ρ ‖n‖/√(nᵀn − 1) = ρ / sin θ: the classical range
from apparent size (Mortari et al., eq. 39).

Covariance
----------
With limb-point covariance Σᵢ (2×2, px²), the residual yᵢ = s'ᵢᵀ n − 1 has, to first order,
σᵢ² = jᵢ Σᵢ jᵢᵀ with jᵢ = nᵀ ∂s'ᵢ/∂(u, v),  ∂s'/∂(u, v) = (I − s's'ᵀ) T ∂s/∂(u, v) / ‖T s‖
(Christian 2017, first-order limb propagation).  The weighted solve gives
P_n = (Hᵀ W H)⁻¹, W = diag(σᵢ⁻²), and P_r = J P_n Jᵀ with

    J = ∂r/∂n = T⁻¹ (nᵀn − 1)^(−1/2) [I − n nᵀ / (nᵀn − 1)].                          (H3)

Robustness and tuning
---------------------
Outlier limb points (terminator pseudo-edges, stars, border artefacts) are removed by MSAC on
minimal 3-point solutions of (H1), scored by the normalised residual zᵢ = yᵢ/σᵢ, followed by
re-weighted least squares that drops |zᵢ| > ``inlier_sigma`` until the inlier set is stable.
``inlier_sigma`` (default 4) trades a 6e-5 false-rejection rate of good points against the
smallest outlier it removes; it is only meaningful if the limb-point covariance is honest
(check ``nis`` ≈ 1).

Systematic limb offsets (consider parameters)
---------------------------------------------
Random limb-point noise averages down as 1/√N; an offset shared by the points along their
outward normals does not: the photometric offset of the intensity edge from the geometric limb
(limb brightening or darkening, which varies with the local incidence angle and hence around the
limb) and an edge operator's blur bias.  It is modelled as the first three Fourier modes of the
normal angle φᵢ = atan2(nᵢ,v, nᵢ,u): δᵢ = b₀ + b₁ cos φᵢ + b₂ sin φᵢ.  b₀ mimics a range change
and b₁, b₂ a centre shift, so they are invisible in the residuals.  To first order
δyᵢ = jᵢ·nᵢ δᵢ, δn = −P_n Hᵀ W δy and δr = J δn (eq. H3); with one-sigmas
(``bias_sigma_px``, ``harmonic_sigma_px``, ``harmonic_sigma_px`` of :class:`PointNoise`) the covariance adds

    P_r += S diag(σ₀², σ₁², σ₂²) Sᵀ,   S = ∂r/∂(b₀, b₁, b₂)  (3 × 3, m/px)              (H4)

and S is returned as ``bias_sensitivity_m_per_px`` whenever normals are given.  The offsets may
be expressed in another basis B (3 × 3), δᵢ = [1, cos φᵢ, sin φᵢ] B c with independent
coefficients c ~ N(0, diag σ²): with B = M(ψ) (:func:`harmonic_basis`) the modes are
1, cos(φᵢ − ψ), sin(φᵢ − ψ), i.e. for ψ the Sun's azimuth in the image the photometric offset's
harmonic towards the Sun and the much smaller one across it (``docs/results/measurement.md``);
B = M(ψ) V with V the eigenvectors of a calibrated offset covariance decorrelates b₀ from b₁.
B = I (default) and σ₂ = σ₁ is the isotropic case.

Correlated limb-point errors
----------------------------
Neighbouring points share pixels of their operator windows, so their errors are correlated
(ρᵢⱼ, eq. N2 of :mod:`opnav.measure.limb_noise`).  The weighted solve keeps its weights W = diag(σᵢ⁻²)
(the residual test and MSAC only need σᵢ), and its covariance becomes the sandwich

    P_n = (HᵀWH)⁻¹ (HᵀW Σ_y W H) (HᵀWH)⁻¹,   (Σ_y)ᵢⱼ = σᵢ σⱼ ρᵢⱼ                          (H5)

which reduces to (HᵀWH)⁻¹ for independent points; the offset sensitivities of eq. (H4) use the
gain (HᵀWH)⁻¹ Hᵀ W of the estimator, not P_n.

Persistent errors
-----------------
Part Σ_s of the correlated errors may be the same scene from frame to frame (albedo texture at the limb).  The
solve has three unknowns and the offset modes are three, so that part moves n exactly as offsets c with covariance

    P_c = B⁺ K Σ_y,s Kᵀ B⁺ᵀ,   K = (HᵀWH)⁻¹ Hᵀ W,   B = ∂n/∂c                                 (H6)

would (:func:`persistent_offset_covariance`); S P_c Sᵀ is its share of eq. (H5), which a filter with limb-offset
bias states carries in the states instead of the white noise.

Modes measured otherwise
------------------------
When the limb's position in the three modes comes from another estimate with covariance P_b (the limb-profile fit of
``opnav.limb.profile_fit``, which places the points on its own limb: their own noise has left them), the per-point part
of the covariance is that estimate's, and the persistent share stays:

    P_r = S (B⁻¹ P_b B⁻ᵀ + P_c) Sᵀ  (+ eq. H4's consider term)                                    (H7)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from opnav.camera import Camera
from opnav.failure import Failure, FailureCode
from opnav.robust import Scoring, hypothesise_and_verify

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class HorizonOptions:
    """Knobs of the horizon solve.

    Attributes
    ----------
    ransac_iterations : int
        Number of random 3-point hypotheses for MSAC; 0 disables the robust start (use when the
        points are known clean).  256 draws contain a clean triad with ≥ 99.9% probability up to
        70% outliers (1 − (1 − 0.3³)²⁵⁶).
    inlier_sigma : float
        Normalised-residual threshold |yᵢ/σᵢ| for MSAC scoring and final rejection.
    score_points : int
        MSAC scores each hypothesis on this many randomly chosen points (all if fewer).
    max_refinements : int
        Maximum re-weight/re-reject passes after MSAC.
    min_points : int
        Fewer inliers than this gives a ``too_few_points`` failure (3 determine n; 5 leave a
        residual to check).
    seed : int
        Seed of the MSAC sampler (same seed, same result).
    """

    ransac_iterations: int = 256
    inlier_sigma: float = 4.0
    score_points: int = 200
    max_refinements: int = 10
    min_points: int = 5
    seed: int = 0


@dataclass(frozen=True)
class PointNoise:
    """Noise of one frame's limb points as the limb solves take it (horizon, circular cone): the random
    per-point part, its correlation along the limb and the systematic offsets carried as consider parameters.

    Built per frame by :func:`opnav.measure.measurement.measure_limb_points` from an
    :class:`opnav.measure.limb_noise.EdgeNoiseModel`, or by hand for analytic points.  Give the random part as
    ``sigma_px`` or ``cov_px2`` (``cov_px2`` wins when both are given).  Arrays are per point, in the order of
    the points (N of them), pixels with (u, v) = (column, row).

    Attributes
    ----------
    sigma_px : float or ndarray (N,), px, optional
        Isotropic one-sigma location error of each point (a scalar applies to all points).
    cov_px2 : ndarray (N, 2, 2), px², optional
        Full per-point covariance, e.g. σ² n nᵀ + (f σ)² t tᵀ from :func:`opnav.measure.limb_noise.limb_point_cov`.
    normal : ndarray (N, 2), optional
        Unit outward limb normals; needed for the systematic-offset terms (eq. H4) and the offset
        sensitivities (``bias_sensitivity_m_per_px``); None: no offset terms.
    bias_sigma_px : float, px
        One-sigma σ₀ of the first offset coefficient (with the identity basis the common offset b₀ of all
        points along their normals, which mimics a range change); 0 adds nothing.  Tune from the measured
        limb offsets of the scene type (:meth:`opnav.measure.limb_noise.EdgeNoiseModel.offset_sigmas`).
    harmonic_sigma_px : float, px
        One-sigma σ₁ of the second coefficient (identity basis: b₁ of b₁ cos φ + b₂ sin φ, which shifts the
        apparent centre); 0 adds nothing.
    cross_harmonic_sigma_px : float, px, optional
        One-sigma σ₂ of the third coefficient; None: ``harmonic_sigma_px`` (the isotropic case).
    offset_basis : ndarray (3, 3), optional
        Basis B of the offset modes [1, cos φ, sin φ] B whose coefficients c have the one-sigmas (σ₀, σ₁, σ₂)
        (:func:`harmonic_basis` for modes about the Sun's image azimuth); None: the identity.
    point_corr : (N, N) scipy.sparse matrix, optional
        Correlation of the points' errors (:func:`opnav.measure.limb_noise.limb_point_correlation`, eq. N3); the
        solve's covariance is then the sandwich of eq. (H5).  None: independent points.
    persistent_cov : (N, N) scipy.sparse matrix, px², optional
        Covariance of the part of the points' errors along their normals that persists from frame to frame (albedo
        texture at the limb: :func:`opnav.measure.limb_noise.persistent_point_covariance`), already a part of the
        random noise above; its share in the offset modes is :func:`persistent_offset_covariance`.  None: nothing
        persists.
    persistent_sigma_px : ndarray (3,), px, optional
        One-sigmas of the persistent offset coefficients c the scene implies (albedo contrast at the limb): where the
        persistent errors' share falls short of one, the rest is added to the consider term (eq. H4).
    mode_cov_px2 : ndarray (3, 3), px², optional
        Covariance of the limb's offset modes b = (b₀, b₁, b₂) of [1, cos φ, sin φ] (identity basis) when the points'
        position in those modes was measured otherwise (the limb-profile fit, ``opnav.limb.profile_fit``, places the
        points on its own limb, so their own noise has left them): the solve's covariance is then
        S (B⁻¹ P_b B⁻ᵀ + persistent share) Sᵀ (eq. H7) instead of eq. (H3)'s, the per-point noise only weighting the
        points and scoring outliers.  Needs ``normal``.

    Raises
    ------
    ValueError
        Without ``sigma_px`` and ``cov_px2``, on a negative or non-finite offset σ, or an offset σ > 0 without
        ``normal``.  The shapes against the points are checked by the solve.
    """

    sigma_px: ArrayLike | None = None
    cov_px2: ArrayLike | None = None
    normal: ArrayLike | None = None
    bias_sigma_px: float = 0.0
    harmonic_sigma_px: float = 0.0
    cross_harmonic_sigma_px: float | None = None
    offset_basis: ArrayLike | None = None
    point_corr: sparse.spmatrix | None = None
    persistent_cov: sparse.spmatrix | None = None
    persistent_sigma_px: ArrayLike | None = None
    mode_cov_px2: ArrayLike | None = None

    def __post_init__(self) -> None:
        if self.sigma_px is None and self.cov_px2 is None:
            raise ValueError("give the limb-point noise: sigma_px (scalar or (N,)) or cov_px2 (N, 2, 2)")
        self.offset_variances()
        if self.mode_cov_px2 is not None:
            P = np.asarray(self.mode_cov_px2, dtype=np.float64)
            if P.shape != (3, 3) or not np.all(np.isfinite(P)) or not np.allclose(P, P.T):
                raise ValueError(f"mode_cov_px2 must be a finite symmetric (3, 3) matrix, got {P.tolist()!r}")
            if self.normal is None:
                raise ValueError("mode_cov_px2 needs the limb normals (normal=...)")

    @property
    def offset_sigmas_px(self) -> F64:
        """(σ₀, σ₁, σ₂) (3,), px, of the offset coefficients; σ₂ = σ₁ when ``cross_harmonic_sigma_px`` is None."""
        sigma2 = self.harmonic_sigma_px if self.cross_harmonic_sigma_px is None else self.cross_harmonic_sigma_px
        return np.array([self.bias_sigma_px, self.harmonic_sigma_px, sigma2])

    @property
    def basis(self) -> F64:
        """B (3, 3) of the offset modes: ``offset_basis``, or the identity."""
        return np.eye(3) if self.offset_basis is None else np.asarray(self.offset_basis, dtype=np.float64)

    def offset_variances(self) -> F64:
        """diag(σ₀², σ₁², σ₂²) (3,) of eq. (H4), px², checked."""
        sigmas = self.offset_sigmas_px
        for name, v in zip(("bias_sigma_px", "harmonic_sigma_px", "cross_harmonic_sigma_px"), sigmas):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        if np.any(sigmas > 0) and self.normal is None:
            raise ValueError("bias_sigma_px / harmonic_sigma_px > 0 need the limb normals (normal=...)")
        return sigmas**2

    def covariances(self, uv_px: ArrayLike) -> F64:
        """Per-point covariance (N, 2, 2), px², of the points ``uv_px`` (N, 2) (:func:`point_covariances`)."""
        return point_covariances(uv_px, self.sigma_px, self.cov_px2)


@dataclass(frozen=True)
class ConeFit:
    """Solution of sᵢ'ᵀ n = 1 (eq. H1) on whitened limb rays.

    ``n`` (3,) and ``n_cov`` (3, 3) in the whitened frame (eq. H5 when the points are correlated);
    ``inliers`` (N,) mask; ``z`` (N,) normalised residuals of all points at the final n;
    ``nis`` = Σ_inliers z² / (n_inliers − 3); ``wls_cov`` (3, 3) = (HᵀWH)⁻¹, the estimator's gain
    matrix (equal to ``n_cov`` for independent points).
    """

    n: F64
    n_cov: F64
    inliers: NDArray[np.bool_]
    z: F64
    nis: float
    wls_cov: F64

    def __bool__(self) -> bool:
        return True


@dataclass(frozen=True)
class HorizonFit:
    """Body centre in the camera frame from the horizon solve.

    ``position_cam_m`` (3,), m; ``position_cov_cam_m2`` (3, 3), m², first-order from the
    limb-point covariance (eq. H3) plus the systematic-offset terms (eq. H4); ``cone`` the
    underlying whitened solve; ``T`` the whitening; ``bias_sensitivity_m_per_px`` (3, 3) the
    columns ∂r/∂b₀, ∂r/∂b₁, ∂r/∂b₂ of eq. (H4) (NaN without normals); ``persistent_offset_cov_px2`` (3, 3) the
    persistent offsets' covariance (eq. H6 and the rest up to ``PointNoise.persistent_sigma_px``; zeros without them),
    all of it inside ``position_cov_cam_m2``.
    """

    position_cam_m: F64
    position_cov_cam_m2: F64
    cone: ConeFit
    T: F64
    bias_sensitivity_m_per_px: F64
    persistent_offset_cov_px2: F64 = field(default_factory=lambda: np.zeros((3, 3)))

    def __bool__(self) -> bool:
        return True

    @property
    def n_rejected(self) -> int:
        return int(np.count_nonzero(~self.cone.inliers))


def whitening(radii_m: ArrayLike, R_cam_from_body: ArrayLike | None = None) -> F64:
    """T = D⁻¹ Rᵀ (3, 3): camera-frame vectors → frame where the body is the unit sphere (A = TᵀT)."""
    radii = np.asarray(radii_m, dtype=np.float64)
    if radii.shape != (3,) or not np.all(np.isfinite(radii)) or np.any(radii <= 0):
        raise ValueError(f"radii_m must be three positive finite numbers, got {np.asarray(radii_m).tolist()!r}")
    R = np.eye(3) if R_cam_from_body is None else np.asarray(R_cam_from_body, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9):
        raise ValueError("R_cam_from_body must be a finite 3×3 rotation matrix (R Rᵀ = I)")
    if np.linalg.det(R) < 0:
        raise ValueError("R_cam_from_body must be a proper rotation (det = +1), got a reflection")
    return (R / radii).T  # rows of Rᵀ divided by a, b, c: D⁻¹ Rᵀ


def point_covariances(uv_px: ArrayLike, sigma_px: ArrayLike | None = None, cov_px2: ArrayLike | None = None) -> F64:
    """Per-point covariance (N, 2, 2), px², from an isotropic ``sigma_px`` (scalar or (N,)) or explicit ``cov_px2``."""
    n = np.asarray(uv_px).shape[0]
    if cov_px2 is not None:
        cov = np.asarray(cov_px2, dtype=np.float64)
        if cov.shape != (n, 2, 2) or not np.all(np.isfinite(cov)):
            raise ValueError(f"cov_px2 must be finite with shape ({n}, 2, 2), got {cov.shape}")
        return cov
    if sigma_px is None:
        raise ValueError("give the limb-point noise: sigma_px (scalar or (N,)) or cov_px2 (N, 2, 2)")
    sigma = np.broadcast_to(np.asarray(sigma_px, dtype=np.float64), (n,))
    if not np.all(np.isfinite(sigma)) or np.any(sigma <= 0):
        raise ValueError("sigma_px must be positive and finite")
    return sigma[:, None, None] ** 2 * np.eye(2)


def rays_and_jacobians(camera: Camera, uv_px: ArrayLike) -> tuple[F64, F64]:
    """Unit rays (N, 3) through pixels (N, 2) and their Jacobians ∂s/∂(u, v) (N, 3, 2).

    Pinhole: s = d/‖d‖, d = ((u − cx)/fx, (v − cy)/fy, 1), ∂s/∂(u, v) = (I − s sᵀ) diag(1/fx, 1/fy, 0)/‖d‖.
    With distortion the Jacobian is a central difference of :meth:`Camera.pixel_to_ray` (h = 1e-3 px,
    truncation error ~h² relative, far below any edge noise).
    """
    uv = np.asarray(uv_px, dtype=np.float64)
    s = camera.pixel_to_ray(uv)
    if camera.has_distortion:
        h = 1e-3
        du = (camera.pixel_to_ray(uv + [h, 0.0]) - camera.pixel_to_ray(uv - [h, 0.0])) / (2 * h)
        dv = (camera.pixel_to_ray(uv + [0.0, h]) - camera.pixel_to_ray(uv - [0.0, h])) / (2 * h)
        return s, np.stack([du, dv], axis=-1)
    dnorm = 1.0 / s[:, 2]  # ‖d‖ with d_z = 1
    proj = np.eye(3)[None] - s[:, :, None] * s[:, None, :]
    jac = proj[:, :, :2] * np.array([1.0 / camera.fx, 1.0 / camera.fy]) / dnorm[:, None, None]
    return s, jac


def whiten_rays(T: F64, s: F64, ds: F64) -> tuple[F64, F64]:
    """Whitened unit rays s' = T s/‖T s‖ (N, 3) and ∂s'/∂(u, v) = (I − s's'ᵀ) T ∂s/∂(u, v)/‖T s‖ (N, 3, 2)."""
    g = s @ T.T
    gn = np.linalg.norm(g, axis=1)
    sw = g / gn[:, None]
    proj = np.eye(3)[None] - sw[:, :, None] * sw[:, None, :]
    dsw = proj @ (T[None] @ ds) / gn[:, None, None]
    return sw, dsw


def _residual_sigma(n: F64, dsw: F64, cov: F64) -> F64:
    """σ of yᵢ = s'ᵢᵀn − 1 for hypotheses n (..., 3): jᵢ = nᵀ ∂s'ᵢ/∂(u, v), σᵢ² = jᵢ Σᵢ jᵢᵀ."""
    j = np.tensordot(n, dsw, axes=([-1], [1]))  # (..., N, 2)
    j0, j1 = j[..., 0], j[..., 1]
    return np.sqrt(j0 * j0 * cov[:, 0, 0] + 2.0 * j0 * j1 * cov[:, 0, 1] + j1 * j1 * cov[:, 1, 1])


def _wls(sw: F64, w: F64) -> tuple[F64, F64]:
    """Weighted least squares of sw n = 1 with weights w = σ⁻²: n and (HᵀWH)⁻¹."""
    sq = np.sqrt(w)
    n, *_ = np.linalg.lstsq(sw * sq[:, None], sq, rcond=None)  # QR-based: avoids squaring cond(H)
    info = sw.T @ (sw * w[:, None])
    return n, np.linalg.inv(info)


def _msac(sw: F64, dsw: F64, cov: F64, options: HorizonOptions) -> NDArray[np.bool_]:
    """MSAC (eq. R1/R3 of :mod:`opnav.robust`, Torr & Zisserman 2000) over random minimal triads of eq. (H1),
    scored by the normalised residual zᵢ = yᵢ/σᵢ on a random subset of ``score_points`` points (cost ∝
    hypotheses × subset, not × N); returns the best hypothesis' inlier mask |zᵢ| < ``inlier_sigma`` over all
    points (all points when no triad determines n)."""
    N = sw.shape[0]
    rng = np.random.default_rng(options.seed)
    idx = rng.integers(0, N, size=(options.ransac_iterations, 3))
    sub = rng.choice(N, size=min(N, options.score_points), replace=False)

    def solve_triads(t: NDArray[np.intp]) -> tuple[F64, NDArray[np.bool_]]:
        Hk = sw[t]  # (K, 3, 3)
        ok = np.abs(np.linalg.det(Hk)) > 1e-14  # drops repeated or collinear triads
        if not np.any(ok):
            return np.empty((0, 3)), ok
        return np.linalg.solve(Hk[ok], np.ones((int(ok.sum()), 3, 1)))[..., 0], ok  # eq. H1 through 3 rays

    def z_sub(nk: F64) -> F64:
        with np.errstate(divide="ignore", invalid="ignore"):
            return (nk @ sw[sub].T - 1.0) / _residual_sigma(nk, dsw[sub], cov[sub])

    def z_all(n: F64) -> F64:
        with np.errstate(divide="ignore", invalid="ignore"):
            return (sw @ n - 1.0) / _residual_sigma(n, dsw, cov)

    best = hypothesise_and_verify(
        idx, solve_triads, z_sub, threshold=options.inlier_sigma, scoring=Scoring.MSAC, inlier_residuals=z_all
    )
    return best.inliers if best else np.ones(N, dtype=bool)


def fit_cone(
    sw: F64, dsw: F64, cov: F64, *, corr: sparse.spmatrix | None = None, options: HorizonOptions = HorizonOptions()
) -> ConeFit | Failure:
    """Robust weighted solve of s'ᵢᵀ n = 1 (eq. H1) on whitened rays with first-order weights.

    Parameters
    ----------
    sw : (N, 3) whitened unit rays; dsw : (N, 3, 2) their pixel Jacobians; cov : (N, 2, 2) px².
    corr : (N, N) sparse, optional — correlation of the points' errors (eq. N2 of
        :mod:`opnav.measure.limb_noise`); the covariance is then the sandwich of eq. (H5).

    Returns
    -------
    ConeFit, or a falsy Failure (``too_few_points``, ``degenerate``).
    """
    N = sw.shape[0]
    if N < options.min_points:
        return Failure(FailureCode.TOO_FEW_POINTS, f"{N} limb points, need at least {options.min_points}")
    inl = _msac(sw, dsw, cov, options) if options.ransac_iterations > 0 else np.ones(N, dtype=bool)
    if inl.sum() < 3:
        return Failure(FailureCode.TOO_FEW_POINTS, f"only {int(inl.sum())} of {N} limb points are consistent")
    n, _ = _wls(sw[inl], np.ones(int(inl.sum())))
    for _ in range(options.max_refinements + 1):
        sigma = _residual_sigma(n, dsw, cov)
        if not np.all(sigma[inl] > 0):
            return Failure(FailureCode.DEGENERATE, "zero predicted residual variance (limb-point covariance singular)")
        n, n_cov = _wls(sw[inl], sigma[inl] ** -2)
        z = (sw @ n - 1.0) / _residual_sigma(n, dsw, cov)
        new = np.abs(z) < options.inlier_sigma
        if new.sum() < options.min_points:
            return Failure(FailureCode.TOO_FEW_POINTS, f"only {int(new.sum())} of {N} limb points pass the residual test")
        if np.array_equal(new, inl):
            break
        inl = new
    if n @ n <= 1.0:
        return Failure(FailureCode.DEGENERATE, f"rays do not form a limb cone (nᵀn = {n @ n:.6g} ≤ 1)")
    dof = max(int(inl.sum()) - 3, 1)
    wls_cov = n_cov
    if corr is not None:
        if corr.shape != (N, N):
            raise ValueError(f"corr must have shape ({N}, {N}), got {corr.shape}")
        G = sw[inl] / sigma[inl][:, None]  # W^½ H
        M = G.T @ (sparse.csr_matrix(corr)[inl][:, inl] @ G)  # Hᵀ W Σ_y W H
        n_cov = wls_cov @ M @ wls_cov  # eq. (H5)
        n_cov = 0.5 * (n_cov + n_cov.T)
    return ConeFit(n=n, n_cov=n_cov, inliers=inl, z=z, nis=float(np.sum(z[inl] ** 2) / dof), wls_cov=wls_cov)


def harmonic_basis(reference_rad: float) -> F64:
    """M(ψ) (3, 3) with [1, cos φ, sin φ] M = [1, cos(φ − ψ), sin(φ − ψ)]."""
    if not np.isfinite(reference_rad):
        raise ValueError(f"reference_rad must be finite, got {reference_rad!r}")
    c, s = np.cos(reference_rad), np.sin(reference_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def offset_modes(normal: ArrayLike, n_points: int, basis: ArrayLike | None = None) -> F64:
    """Systematic-offset modes (N, 3) [1, cos φ, sin φ] B of unit outward normals (N, 2), φ = atan2(n_v, n_u),
    B = ``basis`` (3, 3; identity when None)."""
    nrm = np.asarray(normal, dtype=np.float64)
    if nrm.shape != (n_points, 2) or not np.all(np.isfinite(nrm)):
        raise ValueError(f"normal must be finite with shape ({n_points}, 2), got {nrm.shape}")
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    modes = np.column_stack([np.ones(n_points), nrm[:, 0], nrm[:, 1]])
    if basis is None:
        return modes
    B = np.asarray(basis, dtype=np.float64)
    if B.shape != (3, 3) or not np.all(np.isfinite(B)):
        raise ValueError(f"offset basis must be a finite (3, 3) matrix, got shape {B.shape}")
    return modes @ B


def bias_sensitivity(cone: ConeFit, sw: F64, dsw: F64, cov: F64, normal: ArrayLike, basis: ArrayLike | None = None) -> F64:
    """∂n/∂c (3, 3) of the cone solve for offsets δᵢ = [1, cos φᵢ, sin φᵢ] B c (px; B = ``basis``, identity:
    c = (b₀, b₁, b₂)) of the points along their unit outward ``normal`` (N, 2), first order:
    δyᵢ = jᵢ·nᵢ δᵢ, δn = −(HᵀWH)⁻¹ Hᵀ W δy (eq. H4)."""
    modes = offset_modes(normal, sw.shape[0], basis)
    jn, w = _normal_weights(cone, dsw, cov, normal)
    dy = jn[:, None] * modes[cone.inliers]  # (N_inl, 3)
    return -cone.wls_cov @ (sw[cone.inliers].T @ (w[:, None] * dy))


def _normal_weights(cone: ConeFit, dsw: F64, cov: F64, normal: ArrayLike) -> tuple[F64, F64]:
    """On the inliers: jᵢ·nᵢ, the change of the residual yᵢ per px along the unit outward normal (jᵢ = ∂yᵢ/∂(u, v)),
    and the solve's weights wᵢ = 1/(jᵢᵀ Σᵢ jᵢ)."""
    nrm = np.asarray(normal, dtype=np.float64)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    inl = cone.inliers
    j = np.einsum("c,ncd->nd", cone.n, dsw[inl])
    return np.einsum("nd,nd->n", j, nrm[inl]), 1.0 / np.einsum("nd,nde,ne->n", j, cov[inl], j)


def persistent_offset_covariance(cone: ConeFit, sw: F64, dsw: F64, cov: F64, noise: PointNoise,
                                 B: F64 | None) -> tuple[F64, F64]:
    """The persistent offsets of a solve: the share P_c (3, 3), px², that the persistent part of the points' errors
    (``noise.persistent_cov`` Σ_s) is in the offset coefficients c as the solve sees them, and the variances (3,) px²
    by which ``noise.persistent_sigma_px`` σ_p exceeds that share (added to the consider term) (eq. H6):

        P_n,s = K Σ_y,s Kᵀ,   K = (HᵀWH)⁻¹ Hᵀ W,   (Σ_y,s)ᵢⱼ = (jᵢ·nᵢ)(jⱼ·nⱼ) (Σ_s)ᵢⱼ,   P_c = B⁺ P_n,s B⁺ᵀ,
        rest = max(σ_p² − diag P_c, 0)

    with B = ∂n/∂c (:func:`bias_sensitivity`, given by the caller; None without normals).  The solve has three unknowns and the modes are three, so where B is
    regular every error pattern moves n as some offset c does, and S P_c Sᵀ is exactly the share of eq. (H5)'s
    covariance that Σ_s causes: a filter that carries these offsets as bias states takes S (P_c + diag rest) Sᵀ
    (not a diagonal estimate of it) out of the frame's covariance, which leaves the white part positive
    semi-definite.  Zeros without normals; P_c zero without ``persistent_cov``, rest zero without σ_p.
    """
    share, rest = np.zeros((3, 3)), np.zeros(3)
    if noise.normal is None:
        return share, rest
    n_pts = sw.shape[0]
    if noise.persistent_cov is not None:
        if noise.persistent_cov.shape != (n_pts, n_pts):
            raise ValueError(f"persistent_cov must have shape ({n_pts}, {n_pts}), got {noise.persistent_cov.shape}")
        inl = cone.inliers
        jn, w = _normal_weights(cone, dsw, cov, noise.normal)
        A = sw[inl] * (w * jn)[:, None]  # Hᵀ W diag(j·n), transposed
        Pn = cone.wls_cov @ (A.T @ (sparse.csr_matrix(noise.persistent_cov)[inl][:, inl] @ A)) @ cone.wls_cov
        Binv = np.linalg.pinv(B)
        share = Binv @ Pn @ Binv.T
        share = 0.5 * (share + share.T)
    if noise.persistent_sigma_px is not None:
        floor = np.asarray(noise.persistent_sigma_px, dtype=np.float64)
        if floor.shape != (3,) or not (np.all(np.isfinite(floor)) and np.all(floor >= 0)):
            raise ValueError(f"persistent_sigma_px must be 3 numbers >= 0, got {noise.persistent_sigma_px!r}")
        rest = np.maximum(floor**2 - np.diag(share), 0.0)
    return share, rest


def check_points(uv_px: ArrayLike) -> F64:
    """Limb points as float64 (N, 2); raises ValueError on a wrong shape or non-finite values."""
    uv = np.asarray(uv_px, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv_px must have shape (N, 2), got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise ValueError("uv_px contains non-finite values")
    return uv


def solve_horizon(
    camera: Camera,
    uv_px: ArrayLike,
    radii_m: ArrayLike,
    R_cam_from_body: ArrayLike | None = None,
    *,
    noise: PointNoise,
    options: HorizonOptions = HorizonOptions(),
) -> HorizonFit | Failure:
    """Body centre in the camera frame from limb points, in closed form, with its covariance.

    Parameters
    ----------
    camera : Camera
        Intrinsics; ``uv_px`` are in its (possibly distorted) pixels.
    uv_px : ndarray (N, 2), px
        Sub-pixel limb points, (u, v) = (column, row); any arc of the limb (partial limbs work).
    radii_m : (3,), m
        Body semi-axes a, b, c along the body x, y, z axes.
    R_cam_from_body : (3, 3), optional
        v_cam = R v_body, identity when omitted.
    noise : PointNoise
        The points' noise: per-point σ or covariance, their correlation (eq. H5), and the systematic offsets
        along the normals added to the covariance as consider parameters (eq. H4).
    options : HorizonOptions

    Returns
    -------
    HorizonFit, or a falsy Failure with ``status`` and ``reason``.

    References
    ----------
    Christian & Robinson 2016, "Noniterative horizon-based optical navigation by Cholesky
    factorization", JGCD (whitened tangency and the linear solve); Christian 2017 (first-order limb
    covariance).  Derivation and equation labels (H1)–(H4) in the module docstring.
    """
    uv = check_points(uv_px)
    cov = noise.covariances(uv)
    offset_var = noise.offset_variances()
    T = whitening(radii_m, R_cam_from_body)
    s, ds = rays_and_jacobians(camera, uv)
    sw, dsw = whiten_rays(T, s, ds)
    cone = fit_cone(sw, dsw, cov, corr=noise.point_corr, options=options)
    if not cone:
        return cone
    n = cone.n
    k = n @ n - 1.0
    r_w = n / np.sqrt(k)  # eq. (H2)
    Tinv = np.linalg.inv(T)
    r = Tinv @ r_w
    J = Tinv @ (np.eye(3) - np.outer(n, n) / k) / np.sqrt(k)  # eq. (H3)
    P = J @ cone.n_cov @ J.T
    S, B = np.full((3, 3), np.nan), None
    if noise.normal is not None:
        B = bias_sensitivity(cone, sw, dsw, cov, noise.normal, noise.offset_basis)
        S = J @ B
    share, rest = persistent_offset_covariance(cone, sw, dsw, cov, noise, B)
    if noise.mode_cov_px2 is not None:  # eq. (H7): the modes were measured by other means, with this covariance
        Binv = np.linalg.inv(noise.basis)
        P = S @ (Binv @ np.asarray(noise.mode_cov_px2, dtype=np.float64) @ Binv.T + share) @ S.T
    offset_var = offset_var + rest
    if np.any(offset_var > 0):
        P = P + (S * offset_var) @ S.T  # eq. (H4)
    return HorizonFit(r, 0.5 * (P + P.T), cone, T, S, share + np.diag(rest))
