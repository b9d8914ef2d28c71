"""Prewitt gradient (Du et al. 2016, eq. 5–9) with non-maximum suppression along the gradient.

F_h, F_v are the 3×3 Prewitt differences (eq. 5, 6) along +u and +v; M = √(F_h² + F_v²) (eq. 7);
θ = atan2(F_v, F_h) (eq. 8, full quadrant, pointing dark → bright).  A pixel is a candidate when
M > t (eq. 9) and M is a local maximum along θ (linear interpolation between the two neighbours
on each side), which thins the edge to one pixel as Canny does.

t = max(frac · P99.5(M), k · σ_M) where σ_M = √6·σ_noise is the Prewitt response to white noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class EdgeCandidates:
    """Eq. 5–9 + NMS: pixel-level edge points (N, 2) (u, v) integer-valued, Prewitt magnitude (N,)
    and gradient direction θ (N,) rad (from +u toward +v, pointing dark → bright)."""

    uv_px: F64
    magnitude: F64
    direction_rad: F64
    threshold: float

PREWITT_H = np.array([[-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]])  # eq. 5 (correlation kernel)
PREWITT_V = PREWITT_H.T.copy()  # eq. 6


def prewitt(block: F64) -> tuple[F64, F64]:
    """Prewitt derivatives (F_h, F_v) of eq. 5–6, float32, same shape as ``block`` (borders replicated)."""
    src = np.ascontiguousarray(block, dtype=np.float32)  # float32: 2× faster, ample for DN ≤ 2¹⁶
    fh = cv2.filter2D(src, cv2.CV_32F, PREWITT_H, borderType=cv2.BORDER_REPLICATE)
    fv = cv2.filter2D(src, cv2.CV_32F, PREWITT_V, borderType=cv2.BORDER_REPLICATE)
    return fh, fv


def _bilinear(img: F64, u: F64, v: F64) -> F64:
    """Bilinear samples of ``img`` at float (u, v), clamped to the array (the four neighbours gathered by
    flat index when the array is contiguous)."""
    h, w = img.shape
    u = np.clip(u, 0.0, w - 1.000001)
    v = np.clip(v, 0.0, h - 1.000001)
    u0 = np.floor(u).astype(np.intp)
    v0 = np.floor(v).astype(np.intp)
    du, dv = u - u0, v - v0
    eu, ev = 1 - du, 1 - dv
    if img.flags.c_contiguous:
        flat, i = img.ravel(), v0 * w + u0
        p00, p01, p10, p11 = flat.take(i), flat.take(i + 1), flat.take(i + w), flat.take(i + (w + 1))
    else:
        p00, p01, p10, p11 = img[v0, u0], img[v0, u0 + 1], img[v0 + 1, u0], img[v0 + 1, u0 + 1]
    return p00 * eu * ev + p01 * du * ev + p10 * eu * dv + p11 * du * dv


def bilinear(img: F64, u: F64, v: F64) -> F64:
    """Bilinear interpolation (float64) of a 2-D real array of any dtype at pixel coordinates (u = column,
    v = row); only the four neighbours are read, the weights are float64, so the result equals that of the
    array's float64 copy."""
    return _bilinear(np.asarray(img), np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))


def edge_candidates(
    block: F64,
    *,
    noise_dn: float,
    frac: float = 0.15,
    noise_k: float = 4.0,
    offset_uv: tuple[int, int] = (0, 0),
    within: NDArray[np.bool_] | None = None,
) -> tuple[EdgeCandidates, F64, F64]:
    """Prewitt edge candidates with non-maximum suppression.

    Parameters
    ----------
    block : ndarray (h, w) float64, DN
        The image block (§3).
    noise_dn : float
        Background noise σ, DN (sets the noise floor of t).
    frac, noise_k : float
        t = max(frac · P99.5(M), noise_k · √6 · noise_dn), eq. 9.
    offset_uv : (int, int)
        Block origin in the full image; returned coordinates are full-image pixels.
    within : ndarray (h, w) bool, optional
        Candidates only where True (e.g. the band a later stage keeps): the threshold t still comes from the
        whole block, so the candidates are exactly those of the whole block that lie where ``within`` is True.

    Returns
    -------
    (EdgeCandidates, F_h, F_v) — the derivative arrays are returned for the later stages.
    """
    fh, fv = prewitt(block)
    mag = fh * fh  # eq. 7, in float32; not cv2.magnitude: repeated calls alternate between two results
    mag += fv * fv  # 1 ULP apart on ~10 % of the pixels (buffer alignment), so the edges differed between runs
    np.sqrt(mag, out=mag)
    sub = mag[::2, ::2].ravel()  # the percentile on a 2× sub-grid: same value, a quarter of the work
    p995 = float(np.partition(sub, int(0.995 * (sub.size - 1)))[int(0.995 * (sub.size - 1))])
    t = max(frac * p995, noise_k * np.sqrt(6.0) * noise_dn)
    above = mag[1:-1, 1:-1] > t  # eq. 9, inner pixels
    if within is not None:
        above &= within[1:-1, 1:-1]
    above = above.view(np.uint8)
    nz = cv2.findNonZero(above)  # row-major like np.nonzero, a fraction of its time
    nz = np.zeros((0, 2), dtype=np.intp) if nz is None else nz.reshape(-1, 2).astype(np.intp)
    u, v = nz[:, 0] + 1, nz[:, 1] + 1
    i = v * mag.shape[1] + u  # flat indices: the derivative arrays are contiguous, one gather each
    m0 = mag.ravel().take(i).astype(np.float64)
    h_i, v_i = fh.ravel().take(i), fv.ravel().take(i)
    gx = h_i / m0
    gy = v_i / m0
    fwd = _bilinear(mag, u + gx, v + gy)
    bwd = _bilinear(mag, u - gx, v - gy)
    keep = (m0 >= fwd) & (m0 > bwd)
    u, v, m0 = u[keep], v[keep], m0[keep]
    theta = np.arctan2(v_i[keep].astype(np.float64), h_i[keep].astype(np.float64))  # eq. 8
    uv = np.stack([u + offset_uv[0], v + offset_uv[1]], axis=1).astype(np.float64)
    return EdgeCandidates(uv_px=uv, magnitude=m0, direction_rad=theta, threshold=float(t)), fh, fv
