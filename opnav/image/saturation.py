"""Saturated pixels: the sensor's clip level, given or detected from the image, and which pixels reached it.

A pixel saturates when its charge reaches the full well or its DN the ADC's top code (2^bits − 1).  An ADC clip
puts every saturated pixel at exactly one value; a full-well clip happens before the read-out, so the read noise
σ_r scatters the clipped pixels around the level L = full_well/gain + bias by σ_r (the sky's own noise: the sky
carries no shot noise), and a pixel is taken as saturated when

    DN ≥ L − k σ_r,      k = SATURATION_MARGIN_SIGMA                                              (S1)

(at least ½ DN below L in an integer image, where σ_r includes the rounding).

Detection when the level is not given: a clipped body has a plateau — many pixels in the top band
[m − 2b, m] of its brightest value m (b = k σ_r) and few in the band just below, [m − 4b, m − 2b) (only the thin
ring where the unclipped signal crosses L).  An unsaturated body's brightest pixels are the shot-noise tail of its
smooth brightness, sparse in the top band and denser below it (eq. S2: plateau iff top ≥ PLATEAU_MIN_PIXELS and
top ≥ PLATEAU_RATIO · below).  L is then the median of the top band.  A flat-topped body with additive noise only
(no shot noise: a synthetic unit step) looks the same and is reported as saturated.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

SATURATION_MARGIN_SIGMA = 4.0
"""k of eq. S1: pixels within k read-noise σ below the level count as saturated (a full-well clip's read noise)."""
PLATEAU_MIN_PIXELS = 20
"""Fewest pixels in the top band that make a plateau (eq. S2): fewer is a star core or a cosmic-ray hit."""
PLATEAU_RATIO = 3.0
"""The top band must hold this many times the pixels of the band below it (eq. S2)."""
NEAR_SATURATION_PX = 2
"""Pixels within this many px of a saturated one are left out of brightness fits (:func:`near_saturation`)."""


@dataclass(frozen=True)
class Saturation:
    """The saturation of one image.

    ``level_dn``: the clip level L, DN (None: no level given and no plateau found).  ``source``: "given" (the
    dataset metadata or the command line), "detected" (eq. S2) or "none".  ``threshold_dn``: pixels at or above it
    are saturated (eq. S1; +inf without a level).  ``n_pixels``: saturated pixels in the region searched (the
    body's block).  ``n_points``: limb points whose operator window touches a saturated pixel; ``n_dropped``: of
    those, left out of the limb fit.
    """

    level_dn: float | None
    source: str
    threshold_dn: float
    n_pixels: int = 0
    n_points: int = 0
    n_dropped: int = 0

    def as_dict(self) -> dict:
        """JSON-ready fields (``opnav measure --json``, replay's report)."""
        return {"level_dn": self.level_dn, "source": self.source, "threshold_dn": None if self.level_dn is None else self.threshold_dn,
                "n_pixels": self.n_pixels, "n_points": self.n_points, "n_dropped": self.n_dropped}


def saturation_threshold(level_dn: float, noise_dn: float, *, integer_dn: bool) -> float:
    """The DN at and above which a pixel is saturated (eq. S1) for clip level ``level_dn`` and read noise ``noise_dn``."""
    band = SATURATION_MARGIN_SIGMA * (noise_dn if np.isfinite(noise_dn) and noise_dn > 0 else 0.0)
    return float(level_dn) - max(band, 0.5 if integer_dn else 0.0)


def detect_saturation(values: ArrayLike, *, noise_dn: float, integer_dn: bool) -> float | None:
    """The clip level L (DN) of a plateau at the top of ``values`` (the body's pixels, any shape), None without one
    (eq. S2 of the module note)."""
    v = np.asarray(values).ravel()
    if v.size < PLATEAU_MIN_PIXELS:
        return None
    m = float(v.max())
    b = m - saturation_threshold(m, noise_dn, integer_dn=integer_dn)  # the band half-width kσ (≥ ½ DN for integers)
    if not b > 0:  # no noise and no rounding: only exact ties make a plateau
        top_mask = v == m
        below = 0
    else:
        top_mask = v >= m - 2.0 * b
        below = int(np.count_nonzero((v >= m - 4.0 * b) & ~top_mask))
    top = int(np.count_nonzero(top_mask))
    if top < PLATEAU_MIN_PIXELS or top < PLATEAU_RATIO * below:
        return None
    return float(np.median(v[top_mask]))


def near_saturation(block: NDArray, threshold_dn: float, *, grow_px: int = NEAR_SATURATION_PX) -> NDArray[np.bool_]:
    """Pixels of ``block`` at or above ``threshold_dn`` and those within ``grow_px`` of one: what brightness fits
    leave out (a pixel just below the clip had its upper noise tail cut, so its value is biased low)."""
    hot = (np.asarray(block) >= threshold_dn).astype(np.uint8)
    if not hot.any():
        return hot.astype(bool)
    return cv2.dilate(hot, np.ones((2 * grow_px + 1, 2 * grow_px + 1), np.uint8)).astype(bool)


def saturation_of(image: NDArray, region: tuple[slice, slice] | None, mask: NDArray[np.bool_] | None, *, level_dn: float | None,
                  noise_dn: float, integer_dn: bool) -> Saturation:
    """The :class:`Saturation` of ``image``: the ``level_dn`` given, else detected on the pixels of ``mask``
    (the body) within ``region`` (rows, columns; the whole image when None); ``n_pixels`` counted in ``region``."""
    block = image if region is None else image[region]
    source = "given"
    if level_dn is None:
        body = block if mask is None else block[mask if region is None else mask[region]]
        level_dn = detect_saturation(body, noise_dn=noise_dn, integer_dn=integer_dn)
        source = "none" if level_dn is None else "detected"
    if level_dn is None:
        return Saturation(None, source, float("inf"))
    threshold = saturation_threshold(level_dn, noise_dn, integer_dn=integer_dn)
    return Saturation(float(level_dn), source, threshold, int(np.count_nonzero(block >= threshold)))


__all__ = ["NEAR_SATURATION_PX", "PLATEAU_MIN_PIXELS", "PLATEAU_RATIO", "SATURATION_MARGIN_SIGMA", "Saturation", "detect_saturation", "near_saturation",
           "saturation_of", "saturation_threshold"]
