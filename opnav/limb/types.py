"""Options of the limb extraction (:class:`ExtractionConfig`) and the prior on the target (:class:`ExpectedBody`).

Every knob of every method is a field here or in the method's own options object, reachable through
the config (``ExtractionConfig(method="mortari", mortari=MortariOptions(...))``); none is buried in a
function body.  Pixel convention: (u, v) = (column, row), centre of the top-left pixel at (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from opnav.limb.mortari.options import MortariOptions
from opnav.limb.zhang.edges import ZhangOptions

F64 = NDArray[np.float64]

METHODS = ("du", "du-poly", "du-gauss", "canny", "mortari", "zhang")
"""The extraction methods :func:`opnav.limb.extraction.extract` dispatches to."""


SATURATED_POINTS = ("keep", "drop", "ignore")
"""What :func:`opnav.limb.extraction.extract` does with limb points that touch saturated pixels."""

MAX_EDGE_BLUR_PX = 100.0
"""Widest edge blur σ a configuration may state, px (an edge wider than that is no edge)."""

@dataclass(frozen=True)
class ExtractionConfig:
    """Options of the extraction pipeline; every knob is here, none is buried in a function body.

    Attributes
    ----------
    method : str
        One of :data:`METHODS`: ``du``, ``du-poly``, ``du-gauss`` (``opnav.limb.du``), ``mortari``,
        ``zhang`` and the ``canny`` baseline (see ``opnav.limb.extraction``).
    threshold_dn : float or None
        Segmentation threshold τ (DN). None: automatic, ``background + threshold_k·σ_bg`` raised
        to at least ``threshold_frac`` of the robust bright level (Otsu-like split between
        background and body).
    threshold_k : float
        Background-noise multiple for the automatic threshold; 6 keeps false blobs out at σ_bg.
    threshold_frac : float
        Lower bound on the automatic threshold as a fraction of (bright − background); 0.1 keeps
        dark albedo features at the limb inside the blob (so its hull reaches the true limb).
    opening_px : int
        Side of the square structuring element S of the opening (eq. 4); removes stars and hot pixels
        smaller than it. 5 px removes PSF-sized stars; raise it for bright, bloated stars.
    min_area_px : int
        Blobs smaller than this (full-resolution px) after opening are not bodies.
    segmentation_scale : int or None
        Blob search on an image area-averaged by this factor (speed); None: min(H, W) // 512.
    block_margin_px : int
        Margin added around the chosen blob's bounding box (must exceed the Zernike mask half-size
        plus the edge width).
    expected_weight : float
        When ``expected`` is given, blob score = area-likeness + this × distance cost.
    gradient_threshold : float
        Prewitt magnitude threshold t (eq. 9) as a fraction of the block's 99.5th-percentile magnitude.
    gradient_noise_k : float
        Lower bound on t in units of the Prewitt noise response √6·σ_bg; 4 keeps noise maxima out.
    sun_cos_min : float
        Keep edge points whose outward normal (bright → dark) makes cos > this with the projected Sun
        direction (eq. 11 with a margin). 0 is the paper's rule. 0.2 drops the cusps, where grazing
        illumination moves the photometric edge outward (lunar-Lambert, σ = 0.8 px: +0.02 px at
        cos 0.9, +0.12–0.20 px at cos 0.1) and the terminator meets the limb. Larger values remove
        more of that bias (0.5: gibbous/crescent centre bias 0.002/0.05 px) but leave an arc too
        short for a 5-parameter ellipse on small, cut or textured bodies (see docs/results/extraction.md).
    dark_probe_px : float
        Distance along the outward normal where a limb point must see background (below τ), and along
        the inward normal where it must see the lit body (above τ); texture edges fail one of them.
    zernike_size : int
        5 (paper, Figs 8–9) or 7.
    edge_blur_px : float or None
        Gaussian edge width σ (px) for the Zernike bias correction. None: estimated from the data
        (median of the per-point estimates); 0: pure step model (the paper).
    max_offset_px : float
        Sub-pixel relocations longer than this are rejected (a point far from its pixel is not an edge).
    shape_constrained_fit : bool
        With a ``body``: after MSAC, refit the inliers as the exact limb conic of the known ellipsoid
        at an unknown position (3 parameters instead of the ellipse's 5; ``conic_los.fit_position``).
        False keeps the paper's free ellipse.
    profile_refine : bool
        ``du`` only: after the Zernike step, refine each point by least squares on its patch with a
        pixel-integrated blurred-step model (``opnav.limb.edge_profile``); False is Zernike alone.
    msac_iterations : int
        Number of random 5-point samples.
    msac_threshold_px : float
        MSAC inlier threshold on the Sampson (approximately geometric) distance, px.
    circle_threshold_px : float
        With a ``body``, when the general conic is not an ellipse (short arcs): inlier threshold of the
        RANSAC circle that seeds the constrained fit instead, px (covers the limb's departure from a circle).
    seed : int
        Seed of MSAC's sampler (same seed, same result).
    canny_low, canny_high : float
        Hysteresis thresholds of the Canny baseline as multiples of the Otsu threshold of the
        8-bit-scaled, 5×5 Gaussian-smoothed image (the common recipe: high = Otsu, low = high/2).
    saturation_dn : float or None
        The sensor's saturation level, DN: min(full well / gain + bias, 2^bits − 1) (dataset metadata
        ``saturation_dn``, ``--saturation-dn``).  None: detected from the image (a plateau at the body's brightest
        value, ``opnav.image.saturation``).
    saturated_points : str
        Limb points whose operator window touches a saturated pixel: ``"keep"`` (flagged; the photometric
        correction then models the clipped edge) or ``"drop"`` (left out of the fit when enough others remain,
        ``opnav.limb.saturated_points``); ``"ignore"``: no level sought, nothing flagged (the behaviour before
        saturation was handled, for comparisons).
    mortari : MortariOptions
        The ``mortari`` method's own knobs (``opnav.limb.mortari.options``).
    zhang : ZhangOptions
        The ``zhang`` method's own limb knobs (``opnav.limb.zhang.edges``).
    """

    method: str = "du"
    threshold_dn: float | None = None
    threshold_k: float = 6.0
    threshold_frac: float = 0.1
    opening_px: int = 5
    min_area_px: int = 30
    segmentation_scale: int | None = None
    block_margin_px: int = 8
    expected_weight: float = 1.0
    gradient_threshold: float = 0.15
    gradient_noise_k: float = 4.0
    sun_cos_min: float = 0.2
    dark_probe_px: float = 4.0
    zernike_size: int = 5
    edge_blur_px: float | None = None
    max_offset_px: float = 1.5
    profile_refine: bool = True
    shape_constrained_fit: bool = True
    msac_iterations: int = 200
    msac_threshold_px: float = 0.5
    circle_threshold_px: float = 2.0
    seed: int = 0
    canny_low: float = 0.5
    canny_high: float = 1.0
    saturation_dn: float | None = None
    saturated_points: str = "keep"
    mortari: MortariOptions = field(default_factory=MortariOptions)
    zhang: ZhangOptions = field(default_factory=ZhangOptions)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"ExtractionConfig.method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.zernike_size not in (5, 7):
            raise ValueError(f"ExtractionConfig.zernike_size must be 5 or 7, got {self.zernike_size!r}")
        if self.opening_px < 1:
            raise ValueError(f"ExtractionConfig.opening_px must be >= 1, got {self.opening_px!r}")
        if not (np.isfinite(self.circle_threshold_px) and self.circle_threshold_px > 0):
            raise ValueError(f"ExtractionConfig.circle_threshold_px must be > 0, got {self.circle_threshold_px!r}")
        if not isinstance(self.mortari, MortariOptions):
            raise ValueError(f"ExtractionConfig.mortari must be a MortariOptions, got {type(self.mortari).__name__}")
        if not isinstance(self.zhang, ZhangOptions):
            raise ValueError(f"ExtractionConfig.zhang must be a ZhangOptions, got {type(self.zhang).__name__}")
        if self.saturation_dn is not None and not np.isfinite(self.saturation_dn):
            raise ValueError(f"ExtractionConfig.saturation_dn must be None or a finite DN level, got {self.saturation_dn!r}")
        if self.saturated_points not in SATURATED_POINTS:
            raise ValueError(f"ExtractionConfig.saturated_points must be one of {', '.join(SATURATED_POINTS)}, got {self.saturated_points!r}")
        if self.msac_iterations < 1:
            raise ValueError(f"ExtractionConfig.msac_iterations must be >= 1, got {self.msac_iterations!r}")
        if self.edge_blur_px is not None and not (np.isfinite(self.edge_blur_px) and 0 <= self.edge_blur_px <= MAX_EDGE_BLUR_PX):
            raise ValueError(f"ExtractionConfig.edge_blur_px must be None or in [0, {MAX_EDGE_BLUR_PX:g}] px, got {self.edge_blur_px!r}")


@dataclass(frozen=True)
class ExpectedBody:
    """Prior on where the target is: projected centre (u, v) px and apparent radius px (either may be None)."""

    center_px: F64 | None = None
    radius_px: float | None = None


__all__ = ["METHODS", "SATURATED_POINTS", "ExpectedBody", "ExtractionConfig"]
