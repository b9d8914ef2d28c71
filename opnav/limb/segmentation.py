"""Planet segmentation (Du et al. 2016, §3): threshold, morphological opening, image block.

Beyond the paper:

- the threshold τ is automatic by default: the image is split once with Otsu's rule, the
  background level and noise are the median and 1.4826·MAD of the dark class, and
  τ = max(bg + k·σ_bg, bg + frac·(bright − bg)), so it adapts to exposure and noise;
- stars and hot pixels are removed by the opening (eq. 4) with a square element larger than
  a star's PSF core, then by a minimum blob area;
- several blobs are labelled (8-connectivity); the target is the largest one, or, when an
  expected centre/radius is given, the one closest in position and size;
- holes in the chosen blob (dark albedo features) are filled and its convex hull is kept: the
  limb of a convex body lies on the hull's outline, while dark notches of texture and the
  concave terminator of a crescent lie inside it;
- a blob touching the image border is flagged so the pseudo-edge stage drops the cut.

Speed: on large images the blob search runs on an area-averaged copy ``segmentation_scale``
times smaller (auto: min(H, W) // 512), so the labelling costs the same at 1024² and 2048²;
the mask is then accurate to ``scale`` px, which is all the pseudo-edge band test needs.

Tuning: raise ``opening_px`` for bloated stars, lower it for bodies only a few px across
(``min_area_px`` must stay below the smallest body's area).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.failure import Failure, FailureCode
from opnav.image.noise import background_stats
from opnav.limb.types import ExpectedBody, ExtractionConfig

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Segmentation:
    """§3: threshold, opening (eq. 4) and the image block of the chosen blob.

    ``mask``: (H, W) bool, the chosen blob after opening, holes filled (full image). ``hull``: (H, W)
    bool, its convex hull (the limb lies on the hull's outline). ``bbox``: (u0, v0, u1, v1)
    inclusive-exclusive pixel bounds of the image block (with margin, clipped). ``threshold_dn``: τ.
    ``background_dn``/``noise_dn``: robust background level and its standard deviation.
    ``n_blobs``: blobs left after opening and the area cut. ``chosen``: label of the chosen blob.
    ``touches_border``: the blob reaches the image edge (its cut part must not be fitted).
    ``scale``: down-sampling factor the blob search ran at (the mask is accurate to this many px).
    """

    mask: NDArray[np.bool_]
    hull: NDArray[np.bool_]
    bbox: tuple[int, int, int, int]
    threshold_dn: float
    background_dn: float
    noise_dn: float
    n_blobs: int
    chosen: int
    blob_area_px: int
    blob_centroid_px: F64
    touches_border: bool
    scale: int = 1


def _upsample(small: NDArray[np.uint8], scale: int, shape: tuple[int, int], box: tuple[slice, slice]) -> NDArray[np.bool_]:
    """Nearest-neighbour up-sampling of a low-resolution mask that is zero outside ``box`` (row, column
    slices of ``small``) to the full image; only the box is resized (edge rows/cols stay False)."""
    if scale == 1:
        return small.astype(bool)
    out = np.zeros(shape, dtype=np.uint8)
    ys, xs = box
    part = small[ys, xs]
    y0, x0 = ys.start * scale, xs.start * scale
    out[y0:y0 + part.shape[0] * scale, x0:x0 + part.shape[1] * scale] = cv2.resize(
        part, (part.shape[1] * scale, part.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    return out.view(bool)  # the mask holds 0 and 1 only


def _components(binary: NDArray[np.uint8]) -> tuple[NDArray[np.int32], tuple[int, int], NDArray[np.int32], F64]:
    """``cv2.connectedComponentsWithStats(binary, connectivity=8)`` on the bounding box of the set pixels
    grown by 1 px (its origin rounded down to even rows and columns, so that OpenCV's 2×2-block scan
    numbers the blobs in the same order as on the whole array).

    Returns the labels of that box, its origin (row, column), and the blobs' stats and centroids in
    whole-array coordinates, the same numbers as on the whole array (centroids from the exact integer
    coordinate sums); row 0, the background, describes the box only.
    """
    x, y, bw, bh = cv2.boundingRect(binary)
    if bw == 0:
        _, labels, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
        return labels, (0, 0), stats, centroids
    x0, y0 = max(x - 1, 0), max(y - 1, 0)
    x0, y0 = x0 - x0 % 2, y0 - y0 % 2
    _, labels, stats, centroids = cv2.connectedComponentsWithStats(binary[y0:y + bh + 1, x0:x + bw + 1], connectivity=8)
    stats[1:, cv2.CC_STAT_LEFT] += x0
    stats[1:, cv2.CC_STAT_TOP] += y0
    area = stats[:, cv2.CC_STAT_AREA, None].astype(np.float64)
    centroids = (np.rint(centroids * area) + area * np.array([x0, y0])) / area  # integer sums over the whole array / area
    return labels, (y0, x0), stats, centroids


def _fill_holes(blob: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``scipy.ndimage.binary_fill_holes`` (background 4-connected, the array edge counts as outside)
    by one OpenCV flood fill of the background from a 1-px frame of sky around the array."""
    framed = np.pad(blob.astype(np.uint8), 1)
    cv2.floodFill(framed, None, (0, 0), 2, flags=4)
    return framed[1:-1, 1:-1] != 2


def _quantum(image: NDArray, scale: int) -> float | None:
    """The step 1/scale² of the area-averaged copy of an integer image when its values are exactly the
    block sums over scale² (a power of two, at most 16² for 16-bit data so that float32 sums are exact,
    the image an exact multiple of the block), else None."""
    exact = scale == 1 or (scale & (scale - 1) == 0 and scale <= 16 and image.dtype.itemsize <= 2
                           and image.shape[0] % scale == 0 and image.shape[1] % scale == 0)
    return 1.0 / scale**2 if image.dtype.kind in "ui" and exact else None


def segment(image: F64, config: ExtractionConfig, *, expected: ExpectedBody | None = None) -> Segmentation | Failure:
    """Segment the target body.

    Parameters
    ----------
    image : ndarray (H, W), DN (float, or the integer input: then the statistics count its exact levels)
    config : ExtractionConfig
        Uses ``threshold_dn``, ``threshold_k``, ``threshold_frac``, ``opening_px``, ``min_area_px``,
        ``block_margin_px``, ``expected_weight``.
    expected : ExpectedBody, optional
        Prior centre (px) and radius (px) of the target, to choose among several blobs.

    Returns
    -------
    Segmentation, or a falsy :class:`opnav.failure.Failure` for the expected failures (no body, body larger
    than the image).
    """
    h, w = image.shape
    scale = config.segmentation_scale or max(1, min(h, w) // 512)
    if scale > 1:  # area-average down: stars and hot pixels fade, the body keeps its shape
        single = cv2.add(image, 0.0, dtype=cv2.CV_32F) if image.dtype.kind in "ui" else np.asarray(image, dtype=np.float32)
        small = cv2.resize(single, (w // scale, h // scale), interpolation=cv2.INTER_AREA)
    else:
        small = np.asarray(image, dtype=np.float64)
    bg, sigma_small, bright = background_stats(small, quantum=_quantum(image, scale))
    sigma = sigma_small * scale  # white noise averaged over scale² pixels
    if config.threshold_dn is not None:
        tau = tau_small = float(config.threshold_dn)
    else:
        if bright - bg <= max(config.threshold_k * sigma_small, 1e-12):
            return Failure(FailureCode.NO_BODY, f"nothing stands out from the background (dark level {bg:.6g} DN, noise "
                           f"{sigma:.3g} DN, bright level {bright:.6g} DN): a blank or uniform image, or a body filling the whole field")
        floor = bg + config.threshold_frac * (bright - bg)
        tau = max(bg + config.threshold_k * sigma, floor)
        tau_small = max(bg + config.threshold_k * sigma_small, floor)
    binary = (small > tau_small).astype(np.uint8)
    side = max(1, int(np.ceil(config.opening_px / scale)))
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (side, side))
    opened = cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel)  # eq. 4: (A ⊖ S) ⊕ S
    labels, (ly, lx), stats, centroids = _components(opened)
    areas = stats[1:, cv2.CC_STAT_AREA] * scale**2
    centroids = (centroids + 0.5) * scale - 0.5  # low-res pixel centres → full-res (u, v)
    good = np.flatnonzero(areas >= config.min_area_px) + 1
    if good.size == 0:
        return Failure(FailureCode.NO_BODY, f"no blob of at least {config.min_area_px} px above the threshold {tau:.6g} DN after opening")
    area = stats[:, cv2.CC_STAT_AREA] * scale**2
    if expected is not None and (expected.center_px is not None or expected.radius_px is not None):
        score = np.zeros(good.size)
        norm = float(expected.radius_px) if expected.radius_px else float(np.sqrt(h * w))
        if expected.radius_px:
            score += np.abs(np.log(area[good] / (np.pi * expected.radius_px**2)))
        if expected.center_px is not None:
            d = np.linalg.norm(centroids[good] - np.asarray(expected.center_px, dtype=np.float64), axis=1)
            score += config.expected_weight * d / norm
        chosen = int(good[np.argmin(score)])
    else:
        chosen = int(good[np.argmax(area[good])])
    x0, y0, bw, bh = (int(v) * scale for v in stats[chosen, :4])
    sw, sh = small.shape[1] * scale, small.shape[0] * scale
    if bw >= sw and bh >= sh:
        return Failure(FailureCode.BODY_EXCEEDS_IMAGE, f"the bright region spans the whole {w}x{h} image, no limb to fit")
    m = config.block_margin_px + scale
    bbox = (max(x0 - m, 0), max(y0 - m, 0), min(x0 + bw + m, w), min(y0 + bh + m, h))
    touches = x0 == 0 or y0 == 0 or x0 + bw >= sw or y0 + bh >= sh
    # dark texture inside is still body; holes are filled on the blob's box only (1 px of sky around it)
    sx, sy, sbw, sbh = (int(v) for v in stats[chosen, :4])
    ys = slice(max(sy - 1, 0), sy + sbh + 1)
    xs = slice(max(sx - 1, 0), sx + sbw + 1)
    mask_small = np.zeros(small.shape, dtype=np.uint8)
    mask_small[ys, xs] = _fill_holes(labels[ys.start - ly:ys.stop - ly, xs.start - lx:xs.stop - lx] == chosen)
    contours, _ = cv2.findContours(mask_small, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull_small = np.zeros_like(mask_small)
    cv2.fillConvexPoly(hull_small, cv2.convexHull(np.vstack(contours)), 1)
    box = (slice(ys.start, min(ys.stop, small.shape[0])), slice(xs.start, min(xs.stop, small.shape[1])))
    mask = _upsample(mask_small, scale, (h, w), box)
    hull = _upsample(hull_small, scale, (h, w), box)
    return Segmentation(
        mask=mask,
        hull=hull,
        bbox=bbox,
        threshold_dn=tau,
        background_dn=bg,
        noise_dn=sigma,
        n_blobs=int(good.size),
        chosen=chosen,
        blob_area_px=int(area[chosen]),
        blob_centroid_px=np.asarray(centroids[chosen], dtype=np.float64),
        touches_border=bool(touches),
        scale=int(scale),
    )
