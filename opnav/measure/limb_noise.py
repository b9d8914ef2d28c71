"""Limb-point covariance model: edge-location noise from image noise, edge contrast and blur.

Maths
-----
Near the limb the image across the edge is a blurred step of contrast h (DN),
I(x) = b + h Φ((x₀ − x)/σ), with σ² = σ_b² + 1/12 (the Gaussian edge width σ_b plus the
variance of the pixel's box integration) and white pixel noise σ_n (DN).  The Fisher information
of the edge position x₀ from all pixels of a window that covers L px along the edge (and the
whole edge profile across it) is, with unit pixel density,

    F = L/σ_n² ∫ (∂I/∂x₀)² dx = L h² / σ_n² ∫ φ(t/σ)²/σ² dt = L h² / (2√π σ σ_n²),

so an efficient estimator reaches

    σ_edge = κ · (σ_n / h) · √(2√π σ / L)                                              (N1)

along the edge normal, with κ = 1 (Cramér–Rao).  Real sub-pixel operators (Zernike moments,
gradient interpolation) are not efficient: κ > 1 is their efficiency loss, calibrated against
Monte Carlo scatter with :func:`calibrate_efficiency` and documented with the pipeline's
numbers in ``docs/results/measurement.md``.  The error along the tangent does not move the
point off the limb to first order, so the model puts ``tangent_fraction`` · σ_edge there only
to keep the 2×2 covariance definite.

With shot noise the pixel variance at the edge is σ_n² = σ_bg² + (h/2)/g for a gain g (e⁻/DN)
and a signal h/2 above the background at the edge midpoint, see :func:`edge_noise_dn`.  The
image's background noise can be estimated robustly with :func:`estimate_noise_dn` (Immerkær
1996's Laplacian-difference mask, median statistic) and an unknown gain from the same frame by
photon transfer, :func:`estimate_gain_e_per_dn`.

Correlation along the limb.  A point's error has two parts: the image noise through eq. (N1)
(σ_n,i) and the operator's pixel-phase pattern (σ_p, ``pattern_sigma_px``: where the limb crosses
the pixel grid and which edge pixel the search starts from, plus the photometric offset's shape
beyond the first harmonic).  Neighbouring points are located from overlapping windows (the 5×5
Zernike patch and the profile fit share most of their pixels), and the pattern varies slowly
along the limb, so both parts are correlated between points d px apart.  Each is modelled with the
spherical correlation function (positive definite in the plane, so any point set gives a valid
matrix)

    ρ(d; a, L) = a (1 − 3d/(2L) + d³/(2L³))  for 0 < d < L,   0 for d ≥ L              (N2)

(amplitude a ≤ 1: 1 − a is the part of the error a point does not share; range L), and the
points' correlation is the mix

    Cᵢⱼ = (σ_n,i σ_n,j ρ(dᵢⱼ; a_n, L_n) + σ_p² ρ(dᵢⱼ; a_p, L_p)) / (σᵢ σⱼ),   σᵢ² = σ_n,i² + σ_p²   (N3)

see :func:`limb_point_correlation`.  Measured on rendered frames (``docs/results/measurement.md``)
the noise correlation falls from ≈ 0.7 at 1 px to 0 at ≈ 6 px; ignoring it makes the white part of
a limb solve ≈ 3–4× too confident in variance on a long arc.

Systematic offsets by photometric state.  The consider σ₀, σ₁ of the offsets b₀ + b₁ cos φ +
b₂ sin φ (eq. H4 of :mod:`opnav.measure.horizon`) depend on the phase angle α: the photometric offset of
the intensity edge from the geometric limb follows the local incidence at the limb,
μ₀ ≈ sin α cos(φ − φ_sun), so its first harmonic points at the Sun's image azimuth φ_sun and grows
with α.  :meth:`EdgeNoiseModel.offset_sigmas` interpolates a table σ₀(α), σ₁(α) (harmonic along
φ_sun) and σ₂(α) (across it) calibrated on rendered frames of the model's photometric state
(reflectance law, PSF, corrected or not), and falls back to the pooled isotropic constants when the
illumination is unknown; :class:`LimbIllumination` carries α, φ_sun and the apparent angular radius θ.
More exactly the incidence along the limb is cos i(φ) = sin θ cos α + cos θ sin α cos(φ − φ_sun): the
whole limb is lit iff α < θ, and near α ≈ θ (a full disk seen from far) the anti-Sun limb is grazing, so
the table may be two-dimensional, σ(θ, α) (:attr:`EdgeNoiseModel.angular_radius_deg`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.spatial import cKDTree

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class EdgeNoiseModel:
    """Parameters of eq. (N1).

    Attributes
    ----------
    window_px : float
        Length of limb the sub-pixel operator integrates over, px (≈ the mask size: 5 for the
        5×5 Zernike operator, 7 for 7×7).
    efficiency : float
        κ ≥ 1: ratio of the operator's edge-location σ to the Cramér–Rao bound (1 = efficient).
        Calibrate with :func:`calibrate_efficiency` for each sub-pixel method.
    tangent_fraction : float
        σ along the tangent as a fraction of σ_edge (keeps the covariance full rank; harmless).
    min_sigma_px : float
        Floor on σ_edge, px (model error of the edge operator, e.g. residual Zernike bias).
    bias_sigma_px : float
        One-sigma of an offset b₀ shared by all points along the normal, px: the photometric offset
        of the intensity edge from the geometric limb plus the operator's blur bias.  It does not
        average down, so it is carried as a consider parameter (eq. H4 of :mod:`opnav.measure.horizon`);
        set it from the benchmark's measured limb offsets for the scene type.
    harmonic_sigma_px : float
        One-sigma of the first-harmonic offsets b₁ cos φ + b₂ sin φ (φ the normal's angle), px: the
        part of the photometric offset that varies around the limb with the Sun direction and
        shifts the apparent centre.  Consider parameter like ``bias_sigma_px``.
    pattern_sigma_px : float
        Per-point error added in quadrature to eq. (N1), px: the operator's pixel-phase pattern
        (where the limb crosses the pixel grid) and the photometric offset's shape beyond the first
        harmonic.  Unlike ``min_sigma_px`` it adds to the noise instead of flooring it.
    correlation_amplitude, correlation_length_px : float
        a_n and L_n (px) of the along-limb correlation of the noise part (eq. N2, N3); L = 0: independent.
    pattern_correlation_amplitude, pattern_correlation_length_px : float
        a_p and L_p (px) of the pattern part's correlation (eq. N3).
    phase_deg, bias_sigma_by_phase_px, harmonic_sigma_by_phase_px, cross_harmonic_sigma_by_phase_px : tuple
        Table σ₀(α), σ₁(α), σ₂(α) of the offset one-sigmas against the phase angle (deg, increasing):
        b₀, the harmonic towards the Sun's image azimuth and the one across it; used by
        :meth:`offset_sigmas` when the illumination is known; empty: the pooled constants.  With
        ``angular_radius_deg`` each table is one row of floats per θ node (σ(θ, α)).
    bias_harmonic_correlation_by_phase : tuple
        Correlation ρ₀₁(α) of b₀ and b₁ on the lit arc (the table's phases, rows per θ node as above;
        empty: 0), see :meth:`offset_covariance`.
    angular_radius_deg : tuple of float
        θ nodes (deg, increasing) of a two-dimensional table σ(θ, α): the apparent angular radius sets
        the incidence along the limb, cos i(φ) = sin θ cos α + cos θ sin α cos(φ − φ_sun), so at the
        same phase a near body (large θ) shows another offset than a far one, most where α ≈ θ (the
        terminator reaches the limb) and at high phase.  Linear in ln θ between nodes, constant
        beyond; empty: σ(α) alone.
    persistent_pattern_sigma_px : float
        The part of ``pattern_sigma_px`` (in quadrature) that is the same scene from frame to frame (albedo texture at
        the limb), with the pattern's correlation.  Its exact share in the solve's offset modes
        (:func:`persistent_point_covariance`, ``opnav.measure.horizon.persistent_offset_covariance``) joins
        ``Measurement.offset_cov_px2``: the filter's limb-offset bias states carry it from frame to frame and take it
        out of the frame's R (where the pattern term already holds it).
    persistent_offset_sigma_px : tuple of float
        (σ₀, σ₁) px of the persistent mean and (each) first-harmonic limb offset the scene implies (albedo contrast at
        the limb, ``opnav.measure.pipeline.albedo_offset_sigma``, eq. C2): where the persistent pattern's share in a
        mode (eq. H6) falls short of it, the rest joins the frame's consider term (eq. H4) and
        ``Measurement.offset_cov_px2``.
    short_arc_factor : float
        Factor on the table's σs for arcs too short to resolve the harmonics (condition number of the
        mode matrix > :data:`SHORT_ARC_CONDITION`: bodies cut by the border, thin crescents), whose
        offsets the table (calibrated on resolved arcs) under-predicts.
    """

    window_px: float = 5.0
    efficiency: float = 1.0
    tangent_fraction: float = 1.0
    min_sigma_px: float = 0.0
    bias_sigma_px: float = 0.0
    harmonic_sigma_px: float = 0.0
    pattern_sigma_px: float = 0.0
    correlation_amplitude: float = 0.0
    correlation_length_px: float = 0.0
    pattern_correlation_amplitude: float = 0.0
    pattern_correlation_length_px: float = 0.0
    phase_deg: tuple[float, ...] = ()
    bias_sigma_by_phase_px: tuple = ()
    harmonic_sigma_by_phase_px: tuple = ()
    cross_harmonic_sigma_by_phase_px: tuple = ()
    bias_harmonic_correlation_by_phase: tuple = ()
    short_arc_factor: float = 1.0
    angular_radius_deg: tuple[float, ...] = ()
    persistent_pattern_sigma_px: float = 0.0
    persistent_offset_sigma_px: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("window_px", "efficiency", "short_arc_factor"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"EdgeNoiseModel.{name} must be positive, got {getattr(self, name)!r}")
        for name in ("tangent_fraction", "min_sigma_px", "bias_sigma_px", "harmonic_sigma_px", "pattern_sigma_px",
                     "correlation_length_px", "pattern_correlation_length_px", "persistent_pattern_sigma_px"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"EdgeNoiseModel.{name} must be >= 0, got {getattr(self, name)!r}")
        floor = np.asarray(self.persistent_offset_sigma_px, dtype=np.float64)
        if floor.shape != (2,) or not (np.all(np.isfinite(floor)) and np.all(floor >= 0)):
            raise ValueError(f"EdgeNoiseModel.persistent_offset_sigma_px must be two numbers >= 0, got {self.persistent_offset_sigma_px!r}")
        if self.persistent_pattern_sigma_px > self.pattern_sigma_px:
            raise ValueError(f"EdgeNoiseModel.persistent_pattern_sigma_px ({self.persistent_pattern_sigma_px!r}) must not "
                             f"exceed pattern_sigma_px ({self.pattern_sigma_px!r}): it is a part of the pattern")
        for name in ("correlation_amplitude", "pattern_correlation_amplitude"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"EdgeNoiseModel.{name} must be in [0, 1], got {getattr(self, name)!r}")
        rows = len(self.angular_radius_deg) or 1
        shape = (rows, len(self.phase_deg)) if self.angular_radius_deg else (len(self.phase_deg),)
        names = ("bias_sigma_by_phase_px", "harmonic_sigma_by_phase_px", "cross_harmonic_sigma_by_phase_px")
        for name in names:
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"EdgeNoiseModel.{name} must have shape {shape} (θ nodes × phase_deg), "
                                 f"got {np.shape(getattr(self, name))}")
        if self.phase_deg and (np.any(np.diff(self.phase_deg) <= 0) or min(np.min(getattr(self, n)) for n in names) < 0):
            raise ValueError("EdgeNoiseModel.phase_deg must increase and the σ tables must be >= 0")
        if self.angular_radius_deg and (not self.phase_deg or np.any(np.diff(self.angular_radius_deg) <= 0)
                                        or self.angular_radius_deg[0] <= 0):
            raise ValueError("EdgeNoiseModel.angular_radius_deg must be positive and increasing, with a phase table")
        rho = self.bias_harmonic_correlation_by_phase
        if rho and (np.shape(rho) != shape or np.any(np.abs(rho) >= 1)):
            raise ValueError(f"EdgeNoiseModel.bias_harmonic_correlation_by_phase must have shape {shape} and lie in (-1, 1)")

    def _at(self, table, phase_rad: float, angular_radius_rad: float | None) -> float:
        """``table`` interpolated at α (linear) and, for a θ table, at ln θ (linear; when θ is unknown, the
        value of largest magnitude over the θ nodes: the conservative σ)."""
        a = np.degrees(phase_rad)
        if not self.angular_radius_deg:
            return float(np.interp(a, self.phase_deg, table))
        per_row = np.array([np.interp(a, self.phase_deg, row) for row in table])
        if angular_radius_rad is None:
            return float(per_row[np.argmax(np.abs(per_row))])
        if not (np.isfinite(angular_radius_rad) and 0.0 < angular_radius_rad < np.pi / 2):
            raise ValueError(f"angular_radius_rad must be in (0, π/2), got {angular_radius_rad!r}")
        return float(np.interp(np.log(np.degrees(angular_radius_rad)), np.log(self.angular_radius_deg), per_row))

    @property
    def sun_aligned(self) -> bool:
        """True when the model has a phase table, i.e. its harmonics are taken about the Sun's azimuth."""
        return bool(self.phase_deg)

    def offset_sigmas(self, phase_rad: float | None = None, angular_radius_rad: float | None = None) -> tuple[float, float, float]:
        """(σ₀, σ₁, σ₂), px, of the systematic offsets at phase angle ``phase_rad`` and apparent angular
        radius ``angular_radius_rad`` (rad, used by a θ table; linear in the table, constant beyond its
        ends; σ₁ towards the Sun's image azimuth, σ₂ across it); the pooled isotropic
        (``bias_sigma_px``, ``harmonic_sigma_px``, ``harmonic_sigma_px``) without a phase or a table."""
        if phase_rad is None or not self.phase_deg:
            return self.bias_sigma_px, self.harmonic_sigma_px, self.harmonic_sigma_px
        if not (np.isfinite(phase_rad) and 0.0 <= phase_rad <= np.pi):
            raise ValueError(f"phase_rad must be in [0, π], got {phase_rad!r}")
        return tuple(self._at(t, phase_rad, angular_radius_rad) for t in (  # type: ignore[return-value]
            self.bias_sigma_by_phase_px, self.harmonic_sigma_by_phase_px, self.cross_harmonic_sigma_by_phase_px))

    def offset_covariance(self, phase_rad: float | None = None, angular_radius_rad: float | None = None, *,
                          short_arc: bool = False) -> F64:
        """Covariance (3, 3), px², of (b₀, b₁, b₂) at ``phase_rad`` and ``angular_radius_rad``: diag(σ₀², σ₁², σ₂²)
        of :meth:`offset_sigmas` with the correlation ρ₀₁ of b₀ and b₁ (0 without a table or phase);
        σs × ``short_arc_factor`` for a ``short_arc`` with a phase."""
        s = np.asarray(self.offset_sigmas(phase_rad, angular_radius_rad))
        if short_arc and phase_rad is not None and self.phase_deg:
            s = s * self.short_arc_factor
        P = np.diag(s**2)
        if phase_rad is not None and self.bias_harmonic_correlation_by_phase:
            rho = self._at(self.bias_harmonic_correlation_by_phase, phase_rad, angular_radius_rad)
            P[0, 1] = P[1, 0] = rho * s[0] * s[1]
        return P


SHORT_ARC_CONDITION = 10.0
"""Condition number of the offset mode matrix [1, cos φ, sin φ] above which an arc does not resolve
b₀ from the harmonics (on such arcs they are nearly collinear)."""


def is_short_arc(normal: ArrayLike) -> bool:
    """True when the points' unit normals (N, 2) span too little of the limb to separate b₀, b₁, b₂."""
    n = np.asarray(normal, dtype=np.float64)
    if n.ndim != 2 or n.shape[1] != 2 or n.shape[0] < 3:
        raise ValueError(f"normal must have shape (N >= 3, 2), got {n.shape}")
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return bool(np.linalg.cond(np.column_stack([np.ones(len(n)), n])) > SHORT_ARC_CONDITION)


def decorrelated_offsets(cov_px2: ArrayLike) -> tuple[F64, F64]:
    """Eigen-basis V (3, 3) and one-sigmas σ (3,) with cov = V diag(σ²) Vᵀ: independent offset coefficients
    c = Vᵀ b.  Column k is the eigenvector whose largest component is mode k where that assignment is
    unique (so c ≈ b for weak correlations), with that component positive."""
    P = np.asarray(cov_px2, dtype=np.float64)
    if P.shape != (3, 3) or not np.allclose(P, P.T):
        raise ValueError(f"cov_px2 must be a symmetric (3, 3) matrix, got shape {P.shape}")
    lam, V = np.linalg.eigh(P)
    order = np.argmax(np.abs(V), axis=0)
    if len(set(order.tolist())) == 3:
        perm = np.argsort(order)
        lam, V = lam[perm], V[:, perm]
    V = V * np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(3)])
    return V, np.sqrt(np.maximum(lam, 0.0))


@dataclass(frozen=True)
class LimbIllumination:
    """What the offset model needs to know about the illumination of one frame.

    Attributes
    ----------
    phase_rad : float
        Phase angle α between body → Sun and body → camera, rad, in [0, π].
    sun_azimuth_rad : float
        Image azimuth φ_sun = atan2(Δv, Δu) of the direction from the body's centre towards the Sun
        (the outward normal angle of the most lit limb point), rad.
    angular_radius_rad : float, optional
        Apparent angular radius θ of the body, rad, in (0, π/2) (for a θ table, see
        :attr:`EdgeNoiseModel.angular_radius_deg`); None when unknown.
    """

    phase_rad: float
    sun_azimuth_rad: float
    angular_radius_rad: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.phase_rad) and 0.0 <= self.phase_rad <= np.pi):
            raise ValueError(f"LimbIllumination.phase_rad must be in [0, π], got {self.phase_rad!r}")
        if not np.isfinite(self.sun_azimuth_rad):
            raise ValueError(f"LimbIllumination.sun_azimuth_rad must be finite, got {self.sun_azimuth_rad!r}")
        t = self.angular_radius_rad
        if t is not None and not (np.isfinite(t) and 0.0 < t < np.pi / 2):
            raise ValueError(f"LimbIllumination.angular_radius_rad must be in (0, π/2), got {t!r}")

    @classmethod
    def from_directions(cls, sun_dir_cam: ArrayLike, los_cam: ArrayLike, fx: float = 1.0, fy: float = 1.0,
                        angular_radius_rad: float | None = None) -> LimbIllumination:
        """From the unit body → Sun vector and the camera → body line of sight (camera frame): α = acos(−ŝ·l̂);
        φ_sun from the image motion of the centre point moved towards the Sun, d(u, v) ∝ (fx (s_x − s_z l_x/l_z),
        fy (s_y − s_z l_y/l_z)); θ passed through."""
        s = np.asarray(sun_dir_cam, dtype=np.float64)
        los = np.asarray(los_cam, dtype=np.float64)
        for name, v in (("sun_dir_cam", s), ("los_cam", los)):
            if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
                raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v.tolist()!r}")
        if los[2] <= 0:
            raise ValueError(f"los_cam must point in front of the camera (z > 0), got {los.tolist()!r}")
        s, los = s / np.linalg.norm(s), los / np.linalg.norm(los)
        phase = float(np.arccos(np.clip(-(s @ los), -1.0, 1.0)))
        du, dv = fx * (s[0] - s[2] * los[0] / los[2]), fy * (s[1] - s[2] * los[1] / los[2])
        return cls(phase, float(np.arctan2(dv, du)), angular_radius_rad)


PHASE_TABLE_DEG = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0, 105.0, 120.0, 135.0, 150.0)
"""Phase nodes of the calibrated σ(θ, α) tables, deg: dense up to 15°, where the terminator reaches the limb."""

ANGULAR_RADIUS_TABLE_DEG = (2.4, 4.82, 9.88)
"""θ nodes of the calibrated tables, deg: a 245 px body on 10°, 20° and 40° fields of view at 1024²."""

DU_ZERNIKE5 = EdgeNoiseModel(
    window_px=5.0, efficiency=1.485, bias_sigma_px=0.1078, harmonic_sigma_px=0.0801, pattern_sigma_px=0.0172,
    correlation_amplitude=0.848, correlation_length_px=6.27, pattern_correlation_amplitude=0.528,
    pattern_correlation_length_px=20.0, short_arc_factor=1.49, phase_deg=PHASE_TABLE_DEG, angular_radius_deg=ANGULAR_RADIUS_TABLE_DEG,
    bias_sigma_by_phase_px=(
        (0.1071, 0.0942, 0.094, 0.0988, 0.1073, 0.1054, 0.116, 0.117, 0.1118, 0.106, 0.1036, 0.1086, 0.1124, 0.0895, 0.1932, 0.3346, 0.4927),
        (0.1173, 0.1136, 0.1014, 0.1036, 0.1099, 0.1071, 0.1104, 0.1114, 0.1076, 0.1018, 0.1022, 0.1063, 0.1118, 0.0921, 0.1974, 0.3423, 0.4808),
        (0.1153, 0.1114, 0.1102, 0.1052, 0.101, 0.0993, 0.1021, 0.1028, 0.0974, 0.0946, 0.0972, 0.104, 0.1108, 0.1025, 0.2195, 0.4059, 0.4108),
    ),
    harmonic_sigma_by_phase_px=(
        (0.0105, 0.0353, 0.0341, 0.0235, 0.0044, 0.0057, 0.0205, 0.0296, 0.066, 0.0789, 0.0864, 0.0918, 0.0948, 0.0614, 0.1445, 0.2565, 0.3483),
        (0.0021, 0.0124, 0.0289, 0.0167, 0.0092, 0.01, 0.0203, 0.0316, 0.066, 0.0778, 0.0854, 0.0907, 0.0945, 0.0612, 0.1463, 0.257, 0.341),
        (0.0002, 0.0068, 0.0124, 0.0177, 0.0149, 0.0131, 0.0258, 0.0347, 0.0646, 0.0736, 0.0808, 0.0904, 0.094, 0.0665, 0.1618, 0.3072, 0.31),
    ),
    cross_harmonic_sigma_by_phase_px=(
        (0.0002, 0.0002, 0.0002, 0.001, 0.0005, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0026, 0.0002),
        (0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0009, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0014, 0.0002),
        (0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002, 0.0002),
    ),
    bias_harmonic_correlation_by_phase=(
        (0.394, 0.856, 0.977, 0.983, 0.999, 0.454, -0.999, -0.946, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999),
        (-0.084, 0.462, 0.756, 0.718, -0.772, -0.999, -0.999, -0.963, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999),
        (-0.999, -0.781, -0.586, -0.813, -0.626, -0.999, -0.995, -0.974, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999, -0.999),
    ),
)  # fmt: skip
"""The model calibrated for the ``du`` pipeline (5×5 Zernike + ML refinement) on rendered smooth
lunar-Lambert Moons and Jupiters (McEwen L(α), PSF σ 0.8 px, 1024², apparent radius 200–290 px): the
248 held-out calibration scenes of ``scripts/bench_measurement.py`` (10°, 20° and 40° fields of view,
two scenes at each of ten phases 0–12° and six at each of 15–150°; six border cuts, two oblate
bodies; seeds 2000–2001), not its evaluation scenes.  κ from the noise part of the per-point offsets
(offset minus the noise-free frame's), the noise and pattern correlations (eq. N2, N3) from their pair
products, σ₀, σ₁, σ₂, ρ₀₁ over (θ, α) from kernel averages of the least-squares offset harmonics about
the Sun's image azimuth of the scenes' noise-free frames (b bᵀ less the pattern's share,
:func:`pattern_mode_covariance`: the solve's per-point covariance carries the pattern), the
short-arc factor from the border cuts and the 150° crescents.  The pooled constants (used without a
Sun direction) are the RMS over all calibration scenes.  The fits are
:func:`opnav.measure.calibration.calibrate_state`; reproduce with ``python
scripts/bench_measurement.py --seeds 100 --cal-seeds 10 --mismatch-seeds 30 --random-scenes 100`` (its
"models (repr, ...)" lines); numbers in ``docs/results/measurement.md``."""

DU_ZERNIKE5_WIDE = EdgeNoiseModel(window_px=5.0, efficiency=2.34, min_sigma_px=0.134, bias_sigma_px=0.361, harmonic_sigma_px=0.361)
"""The ``du`` model for wide-field cameras, textured bodies and small-to-medium apparent sizes (what
replay uses, :data:`replay.stages.NOISE_MODEL`), calibrated on rendered Mars-like frames with
analytic truth: f = 3500 px, 1024², PSF σ 1.0 px, lunar-Lambert albedo 0.17 with 0.2 albedo
texture, hot pixels, apparent radius 20–300 px, phase 35° and 60°, Sun azimuth, centre and texture
varied (84 frames).  κ = 2.34: the pooled independent-point κ of the first ``DU_ZERNIKE5``
calibration (commit c902a12).  The floor σ_min = 0.134 px is the edge shift of the
albedo texture, which the shot-noise σ (≈ 0.01–0.03 px at these signal levels) does not cover; it
makes the median NIS 1, and without it the solve's outlier test rejects 40–65 % of the limb and
sometimes keeps a wrong subset (px-level errors).  σ₀ = σ₁ = 0.361 px makes the mean position NEES
3 over all frames; per radius it is 0.31–0.39 px with no significant size trend.  These offsets
come from the scene (photometry and texture at the limb), not the image noise, so they are
correlated from frame to frame (``Measurement.offset_sigma_px``).  The fits are
:func:`opnav.measure.calibration.calibrate_floor_and_consider`; reproduce with
``python scripts/calibrate_limb_offsets.py --seeds 6``; numbers in ``docs/results/flyby_nav.md``."""

DU_ZERNIKE5_CORRECTED = EdgeNoiseModel(
    window_px=5.0, efficiency=1.485, bias_sigma_px=0.0131, harmonic_sigma_px=0.0101, pattern_sigma_px=0.0139,
    correlation_amplitude=0.848, correlation_length_px=6.27, pattern_correlation_amplitude=0.565,
    pattern_correlation_length_px=4.57, short_arc_factor=3.07, phase_deg=PHASE_TABLE_DEG, angular_radius_deg=ANGULAR_RADIUS_TABLE_DEG,
    bias_sigma_by_phase_px=(
        (0.0016, 0.0009, 0.0015, 0.0015, 0.0034, 0.0009, 0.0005, 0.0052, 0.0048, 0.0043, 0.0029, 0.0027, 0.0034, 0.0007, 0.0096, 0.0271, 0.1007),
        (0.0028, 0.0024, 0.0019, 0.0011, 0.0022, 0.002, 0.002, 0.0027, 0.0032, 0.0044, 0.0047, 0.0033, 0.0024, 0.0028, 0.0074, 0.035, 0.0926),
        (0.0027, 0.0027, 0.0024, 0.0026, 0.0024, 0.0017, 0.0028, 0.0014, 0.0028, 0.0026, 0.0023, 0.0008, 0.0002, 0.0015, 0.0123, 0.0406, 0.0437),
    ),
    harmonic_sigma_by_phase_px=(
        (0.0002, 0.0002, 0.0014, 0.0002, 0.0041, 0.0011, 0.0002, 0.0059, 0.0062, 0.005, 0.0036, 0.0037, 0.0024, 0.0002, 0.0092, 0.0256, 0.0824),
        (0.0005, 0.0005, 0.0014, 0.0002, 0.0009, 0.0002, 0.0002, 0.002, 0.0042, 0.0048, 0.0058, 0.0039, 0.0016, 0.004, 0.0065, 0.0306, 0.0757),
        (0.0009, 0.001, 0.0009, 0.0006, 0.0002, 0.0016, 0.0014, 0.0014, 0.0037, 0.0026, 0.0025, 0.0002, 0.0014, 0.0012, 0.01, 0.0342, 0.0366),
    ),
    cross_harmonic_sigma_by_phase_px=(
        (0.0015, 0.0007, 0.001, 0.0012, 0.0015, 0.0017, 0.0002, 0.002, 0.0011, 0.0016, 0.0004, 0.0009, 0.0011, 0.0002, 0.0018, 0.0042, 0.0019),
        (0.0008, 0.0005, 0.001, 0.0008, 0.0014, 0.0016, 0.0006, 0.0018, 0.0016, 0.0015, 0.0013, 0.0004, 0.0006, 0.0002, 0.0015, 0.0023, 0.0005),
        (0.0011, 0.0009, 0.001, 0.0017, 0.0008, 0.0002, 0.0003, 0.001, 0.0017, 0.0008, 0.0003, 0.0006, 0.0002, 0.0002, 0.0011, 0.0031, 0.003),
    ),
    bias_harmonic_correlation_by_phase=(
        (0.115, 0.999, 0.999, 0.999, -0.824, 0.999, 0.999, -0.94, -0.999, -0.999, -0.999, -0.977, -0.999, 0.999, -0.987, -0.992, -0.999),
        (-0.999, -0.916, 0.741, 0.999, 0.368, 0.999, 0.999, -0.797, -0.999, -0.999, -0.999, -0.999, -0.976, -0.981, -0.994, -0.998, -0.999),
        (-0.999, -0.961, 0.038, -0.932, 0.999, 0.282, -0.999, -0.106, -0.999, -0.999, -0.969, 0.999, 0.999, -0.879, -0.999, -0.996, -0.997),
    ),
)  # fmt: skip
"""As ``DU_ZERNIKE5`` (same calibration scenes and seeds, κ and noise correlation), for points corrected
with the predicted photometric limb offset (:mod:`opnav.measure.limb_offset`, right reflectance law): the
pattern, its correlation and the σ(θ, α) tables are those of the offsets the correction leaves as run —
the noise-free offsets at each noisy frame's points minus the profile predicted at that frame's own raw
estimate (less the pattern's share, as for ``DU_ZERNIKE5``), so the correction's error from a noisy
first estimate (large on short arcs near the cusps) is in them, the pixel noise is not.  They do not cover an error in the photometric model itself (see the
"mismatched" rows of ``docs/results/measurement.md``): with an uncertain reflectance law use
``DU_ZERNIKE5``."""


def edge_sigma_px(
    noise_dn: ArrayLike, step_dn: ArrayLike, blur_px: ArrayLike, *, model: EdgeNoiseModel = EdgeNoiseModel()
) -> F64:
    """One-sigma edge-location error along the normal (N,), px, from eq. (N1).

    Parameters
    ----------
    noise_dn : float or (N,) — pixel noise at the edge, DN.
    step_dn : (N,) — edge contrast h, DN (positive).
    blur_px : float or (N,) — Gaussian edge width σ_b, px.
    model : EdgeNoiseModel
    """
    h = np.asarray(step_dn, dtype=np.float64)
    noise = np.asarray(noise_dn, dtype=np.float64)
    blur = np.asarray(blur_px, dtype=np.float64)
    if np.any(~np.isfinite(h)) or np.any(h <= 0):
        raise ValueError("step_dn must be positive and finite (edge contrast body − background, DN)")
    if np.any(~np.isfinite(noise)) or np.any(noise <= 0):
        raise ValueError("noise_dn must be positive and finite")
    if np.any(~np.isfinite(blur)) or np.any(blur < 0):
        raise ValueError("blur_px must be >= 0 and finite")
    sigma = np.sqrt(blur**2 + 1.0 / 12.0)
    s = model.efficiency * noise / h * np.sqrt(2.0 * np.sqrt(np.pi) * sigma / model.window_px)  # eq. (N1)
    return np.maximum(np.sqrt(s**2 + model.pattern_sigma_px**2), model.min_sigma_px)


def spherical_correlation(distance_px: ArrayLike, amplitude: float, length_px: float) -> F64:
    """ρ(d) of eq. (N2) for distances d > 0 (px): a (1 − 3d/2L + d³/2L³) inside L, 0 outside."""
    x = np.asarray(distance_px, dtype=np.float64) / length_px
    return np.where(x < 1.0, amplitude * (1.0 - x * (1.5 - 0.5 * x * x)), 0.0)  # x*x, not x**3: pow is slow


def limb_point_correlation(uv_px: ArrayLike, sigma_px: ArrayLike, *, model: EdgeNoiseModel) -> sparse.csr_matrix | None:
    """Correlation matrix (N, N, sparse) of the limb points' errors, eq. (N3) on their pixel distances.

    ``sigma_px`` (N,) are the points' total σ (eq. N1 with the pattern in quadrature, as
    :func:`edge_sigma_px` returns); their noise part is √(σᵢ² − σ_p²).  None when the model has no
    correlation (both ranges or amplitudes 0).
    """
    uv = np.asarray(uv_px, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv_px must have shape (N, 2), got {uv.shape}")
    sig = np.broadcast_to(np.asarray(sigma_px, dtype=np.float64), (uv.shape[0],))
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise ValueError("sigma_px must be positive and finite")
    parts = [(model.correlation_amplitude, model.correlation_length_px),
             (model.pattern_correlation_amplitude, model.pattern_correlation_length_px)]
    if all(a == 0 or L == 0 for a, L in parts):
        return None
    i, j, d = _close_pairs(uv, max(L for a, L in parts if a > 0 and L > 0))
    pat2 = min(model.pattern_sigma_px**2, float(np.min(sig**2)))
    sn = np.sqrt(sig**2 - pat2)
    cov = np.zeros(len(d))
    if parts[0][0] > 0 and parts[0][1] > 0:
        cov += sn[i] * sn[j] * spherical_correlation(d, *parts[0])
    if parts[1][0] > 0 and parts[1][1] > 0:
        cov += pat2 * spherical_correlation(d, *parts[1])
    return _unit_diagonal_matrix(uv.shape[0], i, j, cov / (sig[i] * sig[j]))  # eq. (N3)


def _close_pairs(uv: F64, reach_px: float) -> tuple[NDArray[np.intp], NDArray[np.intp], F64]:
    """Index pairs (i < j) of the points closer than ``reach_px`` and their distances, px."""
    pairs = cKDTree(uv).query_pairs(reach_px, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    return i, j, np.linalg.norm(uv[i] - uv[j], axis=1)


def _unit_diagonal_matrix(n: int, i: NDArray[np.intp], j: NDArray[np.intp], values: F64) -> sparse.csr_matrix:
    """Symmetric sparse (n, n) matrix with ``values`` at (i, j) and (j, i) and ones on the diagonal."""
    rows = np.concatenate([i, j, np.arange(n)])
    cols = np.concatenate([j, i, np.arange(n)])
    return sparse.csr_matrix((np.concatenate([values, values, np.ones(n)]), (rows, cols)), shape=(n, n))


def pattern_mode_covariance(uv_px: ArrayLike, modes: ArrayLike, *, model: EdgeNoiseModel) -> F64:
    """Covariance (k, k), px², that the pattern part of eq. (N3) alone puts into the least-squares
    coefficients c of offsets ≈ M c on these points: G C_p Gᵀ with G = (MᵀM)⁻¹Mᵀ and
    (C_p)ᵢⱼ = σ_p² ρ(dᵢⱼ; a_p, L_p) (1 on the diagonal).

    ``modes`` (N, k) is the mode matrix M of the points (:func:`opnav.measure.horizon.offset_modes`; a column of
    ones for the mean offset).  A solve already carries the pattern through its per-point covariance,
    which scales with the number of points; a calibration of the consider σs from a frame's scene-fixed
    offsets (pattern included) subtracts this so that the pattern is not counted twice, and what is left,
    the photometric offset, does not depend on the body's apparent size."""
    uv = np.asarray(uv_px, dtype=np.float64)
    M = np.asarray(modes, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or M.ndim != 2 or M.shape[0] != uv.shape[0] or not 0 < M.shape[1] < uv.shape[0]:
        raise ValueError(f"uv_px (N, 2) and modes (N, k < N) must match, got {uv.shape} and {M.shape}")
    G = np.linalg.solve(M.T @ M, M.T)
    return model.pattern_sigma_px**2 * (G @ (_pattern_correlation(uv, model) @ G.T))


def _pattern_correlation(uv: F64, model: EdgeNoiseModel) -> sparse.csr_matrix:
    """The pattern part's correlation (N, N, sparse) of eq. (N3) on the points' distances, 1 on the diagonal."""
    a, L = model.pattern_correlation_amplitude, model.pattern_correlation_length_px
    if not (a > 0 and L > 0):
        return sparse.identity(uv.shape[0], format="csr")
    i, j, d = _close_pairs(uv, L)
    return _unit_diagonal_matrix(uv.shape[0], i, j, spherical_correlation(d, a, L))


def persistent_point_covariance(uv_px: ArrayLike, sigma_px: ArrayLike, *, model: EdgeNoiseModel) -> sparse.csr_matrix | None:
    """Covariance (N, N, sparse), px², of the persistent part of the points' errors along their normals: σ_s² ρ_p(dᵢⱼ)
    with σ_s = ``persistent_pattern_sigma_px`` and the pattern's correlation (eq. N3), σ_s² capped as the pattern is
    in :func:`limb_point_correlation` (so it stays a part of what that correlation holds).  None when σ_s = 0.

    ``sigma_px`` (N,) are the points' total σ (as :func:`limb_point_correlation` takes them)."""
    if model.persistent_pattern_sigma_px == 0:
        return None
    uv = np.asarray(uv_px, dtype=np.float64)
    sig = np.broadcast_to(np.asarray(sigma_px, dtype=np.float64), (uv.shape[0],))
    share = min(model.persistent_pattern_sigma_px**2, model.pattern_sigma_px**2, float(np.min(sig**2)))
    return share * _pattern_correlation(uv, model)


def edge_noise_dn(background_noise_dn: float, level_dn: ArrayLike, gain_e_per_dn: float | None = None) -> F64:
    """Pixel noise at the edge, DN: √(σ_bg² + level/g) with shot noise, σ_bg alone when the gain is unknown.

    ``level_dn`` is the signal above the bias at the edge midpoint (background + h/2).
    """
    level = np.asarray(level_dn, dtype=np.float64)
    if gain_e_per_dn is None:
        return np.full(level.shape, float(background_noise_dn))
    if not gain_e_per_dn > 0:
        raise ValueError(f"gain_e_per_dn must be positive, got {gain_e_per_dn!r}")
    return np.sqrt(background_noise_dn**2 + np.maximum(level, 0.0) / gain_e_per_dn)


def limb_point_cov(normal: ArrayLike, sigma_px: ArrayLike, *, model: EdgeNoiseModel = EdgeNoiseModel()) -> F64:
    """Per-point covariance (N, 2, 2), px²: σ² n nᵀ + (f σ)² t tᵀ for unit normals n (N, 2)."""
    nrm = np.asarray(normal, dtype=np.float64)
    if nrm.ndim != 2 or nrm.shape[1] != 2:
        raise ValueError(f"normal must have shape (N, 2), got {nrm.shape}")
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    sigma = np.broadcast_to(np.asarray(sigma_px, dtype=np.float64), (nrm.shape[0],))
    tan = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
    nn = nrm[:, :, None] * nrm[:, None, :]
    tt = tan[:, :, None] * tan[:, None, :]
    return sigma[:, None, None] ** 2 * (nn + model.tangent_fraction**2 * tt)


def estimate_noise_dn(image: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Robust white-noise σ of an image (or of the pixels under a boolean ``mask``), DN.

    The Laplacian-difference mask N of Immerkær (1996) cancels smooth structure (planes and
    quadrics); its response to white noise has σ·‖N‖ = 6σ.  The median absolute response
    (× 1.4826, the Gaussian MAD factor) instead of Immerkær's mean keeps edges and stars out.
    """
    img = np.asarray(image)
    if img.ndim != 2 or min(img.shape) < 3:
        raise ValueError(f"image must be 2-D and at least 3×3, got shape {img.shape}")
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float64)
    resp = cv2.filter2D(img.astype(np.float64), cv2.CV_64F, kernel)[1:-1, 1:-1]
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != img.shape:
            raise ValueError(f"mask shape {m.shape} does not match the image shape {img.shape}")
        resp = resp[m[1:-1, 1:-1]]
        if resp.size < 100:
            raise ValueError(f"mask selects {resp.size} interior pixels, need at least 100 for a noise estimate")
    return float(1.4826 * np.median(np.abs(resp)) / 6.0)


def estimate_gain_e_per_dn(
    image: ArrayLike, body_mask: ArrayLike, background_dn: float, background_noise_dn: float, *, erode_px: int = 7
) -> float | None:
    """Conversion gain from one frame by photon transfer: g = (level − background) / (σ_body² − σ_bg²).

    ``body_mask`` (H, W) bool is the segmented body; it is eroded by ``erode_px`` so the limb is
    excluded, and σ_body is the Laplacian-difference noise of the remaining interior, which cancels
    smooth shading.  Albedo texture finer than the mask inflates σ_body, i.e. underestimates g and
    overestimates shot noise (the safe side).  Returns None when no shot noise is detectable
    (σ_body ≤ σ_bg, e.g. a dim body) or the interior is too small.
    """
    img = np.asarray(image, dtype=np.float64)
    kernel = np.ones((erode_px, erode_px), np.uint8)
    interior = cv2.erode(np.asarray(body_mask, dtype=np.uint8), kernel).astype(bool)
    if interior.sum() < 100:
        return None
    level = float(np.median(img[interior])) - background_dn
    excess = estimate_noise_dn(img, interior) ** 2 - background_noise_dn**2
    if level <= 0 or excess <= 0:
        return None
    return level / excess


def calibrate_efficiency(errors_px: ArrayLike, predicted_sigma_px: ArrayLike) -> float:
    """κ that makes eq. (N1) match observed errors along the normal: √(mean (e/σ_pred)²), with
    3.5-σ clipping (iterated) so gross extraction outliers do not inflate it."""
    e = np.asarray(errors_px, dtype=np.float64)
    s = np.asarray(predicted_sigma_px, dtype=np.float64)
    if e.shape != s.shape or e.size < 10:
        raise ValueError("errors_px and predicted_sigma_px must have the same shape and at least 10 values")
    z = e / s
    keep = np.isfinite(z)
    for _ in range(10):
        k = float(np.sqrt(np.mean(z[keep] ** 2)))
        new = np.isfinite(z) & (np.abs(z) < 3.5 * k)
        if np.array_equal(new, keep):
            break
        keep = new
    return k
