"""The albedo contrast of the lit disk: how far the body departs from the uniform albedo the limb-offset model assumes.

The fast limb-offset model (``opnav.limb.offset_model``) predicts the edge operators' offsets for a body of
uniform albedo.  An albedo pattern moves the limb as a whole: near the limb a pixel's footprint stretches
√(2R·t) px across the surface at depth t px inside it, so the operators' 5-px windows read the albedo of a strip
reaching far into the disk, and every operator puts the edge where the pattern's strip tips the profile.  On
rendered textured bodies (this project's renderer and the independent one of ``scripts/independent_render.py``
alike, and ``du``, ``mortari`` and ``zhang`` alike) the arc's mean and first-harmonic offsets move by
≈ 0.6–1 px per unit relative albedo contrast, in the very modes the limb fit absorbs, so the fit residuals do
not show it (``docs/results/photometric.md``, "Albedo patterns at the limb").

What the image does show is the contrast itself: with the law and a position, each lit-disk pixel's radiance
factor f(μ₀, μ, α) is known, and the pixel values over A·f — A the disk's albedo scale, the median ratio —
scatter by the relative albedo contrast.  Only the pattern at the scales a strip reads moves the limb (a pattern
much larger than the strip tilts the whole profile alike: the independent renderer's ±30 % large-scale Mars
pattern leaves 0.006 px), so c is taken after the pattern's local mean over a box of twice the strip length
2√(6R) px is removed (eq. C1: c = 1.4826·MAD(q − ⟨q⟩_box), q = y / (A f) − 1, on a 3×3 box average), less
the image noise left in that average, measured from each pixel less its 3×3 mean (eq. C1').  How far the pattern
moves the limb per unit c depends on its scale: a pattern fine against the strip averages out along the strip and
along the arc, a coarse one tips every point's profile alike (on this project's renderer, at like contrast, textures
of 0.025 R leave 0.44 of the pooled σ, 0.12 R 1.1 of it).  So the pattern's correlation length λ is measured too: the
lag at which its masked autocorrelation over the grid, less the box-averaged noise's own, falls to 1/e (eq. C3).
``opnav.measure.pipeline.corrected_noise_model`` turns c and λ into consider terms of the mean and first-harmonic
limb offsets (eq. C2 of ``opnav.measure.pipeline.albedo_offset_sigma``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.fft import irfftn, next_fast_len, rfftn

from opnav.camera import Camera
from opnav.image.saturation import NEAR_SATURATION_PX, near_saturation
from opnav.measure.reflectance_fit import MAX_PIXELS, MIN_PIXELS, clear_of_limb_and_terminator, disk_geometry
from opnav.photometry import ReflectanceLaw


@dataclass(frozen=True)
class AlbedoContrast:
    """The lit disk's relative albedo contrast c (eq. C1) and the correlation length of its pattern, px (eq. C3)."""

    contrast: float
    correlation_px: float


def albedo_contrast(image: ArrayLike, camera: Camera, *, law: ReflectanceLaw, shape_matrix: ArrayLike, r_cam_m: ArrayLike,
                    sun_dir_cam: ArrayLike, background_dn: float | None, radius_px: float, psf_sigma_px: float,
                    bbox: tuple[int, int, int, int], centre_px: ArrayLike | None = None, saturated_dn: float = np.inf) -> AlbedoContrast | None:
    """Relative albedo contrast c of the lit disk (eq. C1 of the module note), None with fewer than
    ``MIN_PIXELS`` lit pixels clear of the limb and the terminator (the margins of
    ``opnav.measure.reflectance_fit.estimate_law``).

    Parameters
    ----------
    image : (H, W) DN; camera : Camera
    law : ReflectanceLaw — the law the correction used.
    shape_matrix, r_cam_m, sun_dir_cam : the body's A in the camera frame, its centre (m) and the Sun direction.
    background_dn : float or None — sky level; None: the median of the block's pixels farther than the margin
        outside the limb circle of ``centre_px`` and ``radius_px``.
    radius_px, psf_sigma_px : float — apparent radius and edge width, px (set the margins).
    bbox : (u0, v0, u1, v1) — the body's image block.
    centre_px : (2,), optional — the limb's centre (needed when ``background_dn`` is None).
    saturated_dn : float — saturated pixels (at or above it) and their neighbours are left out
        (``opnav.image.saturation.near_saturation``; default: none are).
    """
    u0, v0, u1, v1 = bbox
    raw = np.asarray(image)[v0:v1, u0:u1].astype(np.float64)
    block = cv2.blur(raw, (3, 3), borderType=cv2.BORDER_REPLICATE)
    step = max(1, int(np.sqrt(max(block.size, 1) / MAX_PIXELS)))  # ≈ MAX_PIXELS samples of the block
    vv, uu = np.mgrid[0:block.shape[0]:step, 0:block.shape[1]:step]
    uv = np.column_stack([uu.ravel() + u0, vv.ravel() + v0]).astype(np.float64)
    mu0, mu, alpha, hit = disk_geometry(camera, uv, np.asarray(shape_matrix, dtype=np.float64),
                                        np.asarray(r_cam_m, dtype=np.float64), np.asarray(sun_dir_cam, dtype=np.float64))
    margin_px = 3.0 * psf_sigma_px + 2.5  # the box average reaches one pixel further
    use = hit & clear_of_limb_and_terminator(mu0, mu, radius_px=radius_px, margin_px=margin_px)
    f = np.zeros(use.size)
    f[use] = law.radiance_factor(mu0[use], mu[use], alpha[use])
    use &= f > 0
    if np.isfinite(saturated_dn):
        use &= ~near_saturation(raw, saturated_dn, grow_px=NEAR_SATURATION_PX + 1)[::step, ::step].ravel()  # + the 3×3 box
    if use.sum() < MIN_PIXELS:
        return None
    if background_dn is None:
        sky = ~hit & (np.hypot(*(uv - np.asarray(centre_px, dtype=np.float64)).T) > radius_px + margin_px)
        if not sky.any():
            return None
        background_dn = float(np.median(block[vv.ravel()[sky], uu.ravel()[sky]]))
    ratio = np.full(use.size, np.nan)
    ratio[use] = (block[vv.ravel()[use], uu.ravel()[use]] - background_dn) / f[use]
    scale = float(np.median(ratio[use]))
    if not scale > 0:
        return None
    # the pattern at the scales an operator's strip reads: its mean over a box of twice the strip's √(6R) px removed
    inside = use.reshape(vv.shape).astype(np.float64)
    rel = np.where(inside > 0, ratio.reshape(vv.shape) / scale - 1.0, 0.0)
    k = max(3, round(2.0 * np.sqrt(6.0 * max(radius_px, 1.0)) / step) | 1)
    local = cv2.blur(rel, (k, k), borderType=cv2.BORDER_CONSTANT) / np.maximum(
        cv2.blur(inside, (k, k), borderType=cv2.BORDER_CONSTANT), 1e-12)
    pattern = np.where(inside > 0, rel - local, 0.0)
    high = pattern[inside > 0]
    c = 1.4826 * float(np.median(np.abs(high - np.median(high))))
    # the image noise left in the 3×3 average: a pixel less its 3×3 mean has 8/9 of its white-noise variance, and
    # the PSF leaves the pattern little at that scale (eq. C1')
    g = vv.ravel()[use], uu.ravel()[use]
    hf = (raw[g] - block[g]) / (scale * f[use])
    noise = 1.4826 * float(np.median(np.abs(hf - np.median(hf)))) * np.sqrt(9.0 / 8.0) / 3.0
    contrast = float(np.sqrt(max(c * c - noise * noise, 0.0)))
    return AlbedoContrast(contrast, correlation_length_px(pattern, inside, step, noise))


def _autocorrelation(x: np.ndarray) -> np.ndarray:
    """The full 2-D autocorrelation of ``x`` (2h − 1, 2w − 1), zero lag at (h − 1, w − 1), by FFT: ``scipy.signal.fftconvolve``
    of ``x`` with ``x`` reversed, the same doubles, without importing ``scipy.signal`` (≈ 0.2 s of start-up)."""
    shape = [2 * n - 1 for n in x.shape]
    fast = [next_fast_len(n, real=True) for n in shape]
    return irfftn(rfftn(x, fast) * rfftn(x[::-1, ::-1], fast), fast)[:shape[0], :shape[1]]


def correlation_length_px(pattern: np.ndarray, mask: np.ndarray, step: int, noise: float) -> float:
    """Lag, px, at which the pattern's autocorrelation over the disk's grid falls to 1/e (eq. C3): the masked
    autocorrelation Σ m m' q q' / Σ m m' (by FFT), less the 3×3-averaged image noise's own, (3 − |Δu|)(3 − |Δv|)/9 of
    ``noise``² within 3 px, normalised at zero lag, averaged over rings of one grid step and interpolated linearly
    between the rings about 1/e; the longest lag with enough pairs when it never falls that far, NaN without a pattern.

    Parameters
    ----------
    pattern : (h, w) — the relative albedo less its local mean on the grid, 0 off ``mask``.
    mask : (h, w) of 0/1 — grid samples on the lit disk.  step : int — grid spacing, px.
    noise : float — the image noise left in a 3×3-averaged sample, relative units.
    """
    q = np.where(mask > 0, pattern - pattern[mask > 0].mean(), 0.0)
    pairs = _autocorrelation(mask)
    covariance = _autocorrelation(q) / np.maximum(pairs, 1.0)
    h, w = mask.shape
    dv, du = np.mgrid[1 - h:h, 1 - w:w] * step
    tent = np.clip(3.0 - np.abs(du), 0.0, None) * np.clip(3.0 - np.abs(dv), 0.0, None) / 9.0
    covariance -= noise * noise * tent
    variance = covariance[h - 1, w - 1]
    if not variance > 0:
        return float("nan")
    ring = np.rint(np.hypot(du, dv) / step).astype(int)
    keep = pairs > 0.25 * pairs[h - 1, w - 1]
    sums = np.bincount(ring[keep], weights=covariance[keep] / variance)
    counts = np.bincount(ring[keep])
    rho = sums[counts > 0] / counts[counts > 0]
    lags = np.flatnonzero(counts > 0) * float(step)
    below = np.flatnonzero(rho < np.exp(-1.0))
    if below.size == 0:
        return float(lags[-1])
    k = int(below[0])
    return float(np.interp(np.exp(-1.0), [rho[k], rho[k - 1]], [lags[k], lags[k - 1]]))


__all__ = ["AlbedoContrast", "albedo_contrast", "correlation_length_px"]
