"""Limb extraction pipeline (Du et al. 2016, §3–5) with typed stage results.

Stages, each a pure function in its own module, each returning a frozen dataclass kept here
so that replay can log every stage to Rerun:

    segmentation (§3)  →  Prewitt + NMS (eq. 5–9)  →  sun-side pseudo-edge removal (eq. 10–11)
    →  sub-pixel relocation (Zernike eq. 12–25, or a baseline)  →  Halir–Flusser + MSAC (eq. 26–36)
    →  perspective-exact LOS / position from the conic and the body shape (``opnav.conic_los``)

Methods (``ExtractionConfig.method``):

- ``du``: the paper's pipeline with the 5×5 (or 7×7) Zernike operator and an edge-width correction;
- ``du-poly`` / ``du-gauss``: the same pipeline with Du's comparison sub-pixel methods
  (quadratic interpolation of the gradient magnitude along the gradient; Gaussian surface fit);
- ``canny``: the baseline a user tries first — ``cv2.Canny`` on the whole image and ``cv2.fitEllipse``
  on all edge pixels (no segmentation, no pseudo-edge removal, pixel-level points).

Pixel convention: (u, v) = (column, row), centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from opnav.geometry import Ellipse

F64 = NDArray[np.float64]

METHODS = ("du", "du-poly", "du-gauss", "canny")


@dataclass(frozen=True)
class ExtractionConfig:
    """Options of the extraction pipeline; every knob is here, none is buried in a function body.

    Attributes
    ----------
    method : str
        One of ``du``, ``du-poly``, ``du-gauss``, ``canny`` (see the module note).
    threshold_dn : float or None
        Segmentation threshold τ (DN). None: automatic, ``background + threshold_k·σ_bg`` raised
        to at least ``threshold_frac`` of the robust bright level (Otsu-like split between
        background and body).
    threshold_k : float
        Background-noise multiple for the automatic threshold; 6 keeps false blobs out at σ_bg.
    threshold_frac : float
        Lower bound on the automatic threshold as a fraction of (bright − background); 0.25 keeps
        dim texture inside the blob while staying above the night side of a soft terminator.
    opening_px : int
        Side of the square structuring element S of the opening (eq. 4); removes stars and hot pixels
        smaller than it. 5 px removes PSF-sized stars; raise it for bright, bloated stars.
    min_area_px : int
        Blobs smaller than this after opening are not bodies.
    block_margin_px : int
        Margin added around the chosen blob's bounding box (must exceed the Zernike mask half-size
        plus the edge width).
    expected_weight : float
        When ``expected`` is given, blob score = area-likeness + this × distance cost.
    gradient_threshold : float
        Prewitt magnitude threshold t (eq. 9) as a fraction of the block's 99th-percentile magnitude.
    sun_cos_min : float
        Keep edge points whose outward normal (bright → dark) makes cos > this with the projected Sun
        direction (eq. 11 with a margin). 0 is the paper's rule; a small margin drops the cusps.
    dark_probe_px : float
        Distance along the outward normal where a limb point must see background (below τ), and along
        the inward normal where it must see the lit body; texture edges fail the first test.
    zernike_size : int
        5 (paper, Figs 8–9) or 7.
    edge_blur_px : float or None
        Gaussian edge width σ (px) for the Zernike bias correction. None: estimated from the data
        (median of the per-point estimates); 0: pure step model (the paper).
    max_offset_px : float
        Sub-pixel relocations longer than this are rejected (a point far from its pixel is not an edge).
    msac_iterations : int
        Number of random 5-point samples.
    msac_threshold_px : float
        MSAC inlier threshold on the Sampson (approximately geometric) distance, px.
    seed : int
        Seed of MSAC's sampler (same seed, same result).
    canny_low, canny_high : float
        Hysteresis thresholds of the Canny baseline, as fractions of the 8-bit-scaled image maximum.
    """

    method: str = "du"
    threshold_dn: float | None = None
    threshold_k: float = 6.0
    threshold_frac: float = 0.25
    opening_px: int = 5
    min_area_px: int = 30
    block_margin_px: int = 8
    expected_weight: float = 1.0
    gradient_threshold: float = 0.15
    sun_cos_min: float = 0.05
    dark_probe_px: float = 4.0
    zernike_size: int = 5
    edge_blur_px: float | None = None
    max_offset_px: float = 1.5
    msac_iterations: int = 200
    msac_threshold_px: float = 0.5
    seed: int = 0
    canny_low: float = 0.1
    canny_high: float = 0.3

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"ExtractionConfig.method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.zernike_size not in (5, 7):
            raise ValueError(f"ExtractionConfig.zernike_size must be 5 or 7, got {self.zernike_size!r}")
        if self.opening_px < 1:
            raise ValueError(f"ExtractionConfig.opening_px must be >= 1, got {self.opening_px!r}")
        if self.msac_iterations < 1:
            raise ValueError(f"ExtractionConfig.msac_iterations must be >= 1, got {self.msac_iterations!r}")
        if self.edge_blur_px is not None and not (np.isfinite(self.edge_blur_px) and self.edge_blur_px >= 0):
            raise ValueError(f"ExtractionConfig.edge_blur_px must be None or >= 0, got {self.edge_blur_px!r}")


@dataclass(frozen=True)
class ExpectedBody:
    """Prior on where the target is: projected centre (u, v) px and apparent radius px (either may be None)."""

    center_px: F64 | None = None
    radius_px: float | None = None


@dataclass(frozen=True)
class Segmentation:
    """§3: threshold, opening (eq. 4) and the image block of the chosen blob.

    ``mask``: (H, W) bool, the chosen blob after opening (full image). ``bbox``: (u0, v0, u1, v1)
    inclusive-exclusive pixel bounds of the image block (with margin, clipped). ``threshold_dn``: τ.
    ``background_dn``/``noise_dn``: robust background level and its standard deviation.
    ``n_blobs``: blobs left after opening and the area cut. ``chosen``: label of the chosen blob.
    ``touches_border``: the blob reaches the image edge (its cut part must not be fitted).
    """

    mask: NDArray[np.bool_]
    bbox: tuple[int, int, int, int]
    threshold_dn: float
    background_dn: float
    noise_dn: float
    n_blobs: int
    chosen: int
    blob_area_px: int
    blob_centroid_px: F64
    touches_border: bool


@dataclass(frozen=True)
class EdgeCandidates:
    """Eq. 5–9 + NMS: pixel-level edge points (N, 2) (u, v) integer-valued, Prewitt magnitude (N,)
    and gradient direction θ (N,) rad (from +u toward +v, pointing dark → bright)."""

    uv_px: F64
    magnitude: F64
    direction_rad: F64
    threshold: float


@dataclass(frozen=True)
class PseudoEdgeRemoval:
    """Eq. 10–11: edge candidates kept (limb) and removed (terminator, texture, border cut).

    ``kept``/``removed``: (N,) bool masks over the candidates. ``sun_dir_px``: unit Sun direction
    projected into the image at the body (None when no Sun direction was given: then only the
    background/border tests apply). ``reason_counts``: removed points per cause.
    """

    kept: NDArray[np.bool_]
    removed: NDArray[np.bool_]
    sun_dir_px: F64 | None
    reason_counts: dict[str, int]


@dataclass(frozen=True)
class LimbPoints:
    """Sub-pixel limb points.

    ``uv_px``: (N, 2) image pixels (u, v) as measured (distorted if the camera has distortion).
    ``uv_ideal_px``: (N, 2) the same points in ideal pinhole pixels (what the fit uses).
    ``normal``: (N, 2) unit outward normal (from the body into space, bright → dark).
    ``step_dn``: (N,) edge contrast (body − background) DN. ``blur_px``: (N,) Gaussian edge width σ, px.
    ``method``: name of the sub-pixel method.
    """

    uv_px: F64
    uv_ideal_px: F64
    normal: F64
    step_dn: F64
    blur_px: F64
    method: str


@dataclass(frozen=True)
class LimbFit:
    """Ellipse fitted to the limb points (ideal pixels).

    ``conic``: 3×3, normalised like ``opnav.geometry.normalize_conic`` (interior negative).
    ``ellipse``: centre/axes/angle of that conic (eq. 33–36). ``inliers``: (N,) bool over LimbPoints.
    ``rms_residual_px``: RMS Sampson distance of the inliers, px. ``n_iterations``: MSAC samples drawn.
    """

    conic: F64
    ellipse: Ellipse
    inliers: NDArray[np.bool_]
    rms_residual_px: float
    n_iterations: int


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


@dataclass(frozen=True)
class ExtractionResult:
    """All stage results of one image. ``status`` is "ok" or a failure code; ``reason`` explains it.

    Stages that did not run are None. ``timings_ms`` maps stage name → wall time, ms.
    Falsy when the extraction failed, so callers can write ``if not result:``.
    """

    method: str
    status: str
    reason: str
    segmentation: Segmentation | None = None
    edges: EdgeCandidates | None = None
    pseudo_edges: PseudoEdgeRemoval | None = None
    limb_points: LimbPoints | None = None
    fit: LimbFit | None = None
    measurement: ConicMeasurement | None = None
    noise_dn: float = float("nan")
    timings_ms: dict[str, float] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return self.status == "ok"
