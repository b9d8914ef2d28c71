"""Planet segmentation (Du et al. 2016, §3): threshold, morphological opening, image block.

Beyond the paper:

- the threshold τ is automatic by default: the image is split once with Otsu's rule, the
  background level and noise are the median and 1.4826·MAD of the dark class, and
  τ = max(bg + k·σ_bg, bg + frac·(bright − bg)), so it adapts to exposure and noise;
- stars and hot pixels are removed by the opening (eq. 4) with a square element larger than
  a star's PSF core, then by a minimum blob area;
- several blobs are labelled (8-connectivity); the target is the largest one, or, when an
  expected centre/radius is given, the one closest in position and size;
- a blob touching the image border is flagged so the pseudo-edge stage drops the cut.

Tuning: raise ``opening_px`` for bloated stars, lower it for bodies only a few px across
(``min_area_px`` must stay below the smallest body's area).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.extraction import ExpectedBody, ExtractionConfig, Segmentation

F64 = NDArray[np.float64]


def background_stats(image: F64) -> tuple[float, float, float]:
    """Background level, background noise σ and bright level of a float image (DN).

    Otsu's split on a 1024-bin histogram separates background from body; the background is the
    median of the dark class, σ = 1.4826·MAD of it, the bright level the 90th percentile of the
    bright class.
    """
    lo, hi = float(image.min()), float(image.max())
    if hi <= lo:
        return lo, 0.0, hi
    hist, edges = np.histogram(image, bins=1024, range=(lo, hi))
    p = hist.astype(np.float64) / hist.sum()
    centers = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    mu = np.cumsum(p * centers)
    with np.errstate(invalid="ignore", divide="ignore"):
        between = (mu[-1] * w0 - mu) ** 2 / (w0 * (1.0 - w0))
    split = centers[int(np.nanargmax(between[:-1]))]
    dark = image[image <= split]
    bright = image[image > split]
    bg = float(np.median(dark))
    sigma = float(1.4826 * np.median(np.abs(dark - bg)))
    bright_level = float(np.percentile(bright, 90)) if bright.size else hi
    return bg, sigma, bright_level


def segment(image: F64, config: ExtractionConfig, *, expected: ExpectedBody | None = None) -> Segmentation | str:
    """Segment the target body.

    Parameters
    ----------
    image : ndarray (H, W) float64, DN
    config : ExtractionConfig
        Uses ``threshold_dn``, ``threshold_k``, ``threshold_frac``, ``opening_px``, ``min_area_px``,
        ``block_margin_px``, ``expected_weight``.
    expected : ExpectedBody, optional
        Prior centre (px) and radius (px) of the target, to choose among several blobs.

    Returns
    -------
    Segmentation, or a string ``"code: reason"`` for the expected failures (no body, body larger
    than the image).
    """
    h, w = image.shape
    bg, sigma, bright = background_stats(image)
    if config.threshold_dn is not None:
        tau = float(config.threshold_dn)
    else:
        if bright - bg <= max(config.threshold_k * sigma, 1e-12):
            return f"no_body: no contrast above the background (background {bg:.6g} DN, noise {sigma:.3g} DN, bright {bright:.6g} DN)"
        tau = max(bg + config.threshold_k * sigma, bg + config.threshold_frac * (bright - bg))
    binary = (image > tau).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (config.opening_px, config.opening_px))
    opened = cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel)  # eq. 4: (A ⊖ S) ⊕ S
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(opened, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    good = np.flatnonzero(areas >= config.min_area_px) + 1
    if good.size == 0:
        return f"no_body: no blob of at least {config.min_area_px} px above the threshold {tau:.6g} DN after opening"
    if expected is not None and (expected.center_px is not None or expected.radius_px is not None):
        score = np.zeros(good.size)
        scale = float(expected.radius_px) if expected.radius_px else float(np.sqrt(h * w))
        if expected.radius_px:
            score += np.abs(np.log(stats[good, cv2.CC_STAT_AREA] / (np.pi * expected.radius_px**2)))
        if expected.center_px is not None:
            d = np.linalg.norm(centroids[good] - np.asarray(expected.center_px, dtype=np.float64), axis=1)
            score += config.expected_weight * d / scale
        chosen = int(good[np.argmin(score)])
    else:
        chosen = int(good[np.argmax(stats[good, cv2.CC_STAT_AREA])])
    x0, y0, bw, bh = (int(s) for s in stats[chosen, :4])
    if bw >= w and bh >= h:
        return f"body_exceeds_image: the bright region spans the whole {w}x{h} image, no limb to fit"
    m = config.block_margin_px
    bbox = (max(x0 - m, 0), max(y0 - m, 0), min(x0 + bw + m, w), min(y0 + bh + m, h))
    touches = x0 == 0 or y0 == 0 or x0 + bw == w or y0 + bh == h
    return Segmentation(
        mask=labels == chosen,
        bbox=bbox,
        threshold_dn=tau,
        background_dn=bg,
        noise_dn=sigma,
        n_blobs=int(good.size),
        chosen=chosen,
        blob_area_px=int(stats[chosen, cv2.CC_STAT_AREA]),
        blob_centroid_px=np.asarray(centroids[chosen], dtype=np.float64),
        touches_border=bool(touches),
    )
