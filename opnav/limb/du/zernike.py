"""Zernike-moment sub-pixel edge relocation (Du et al. 2016, eq. 12–25; Ghosal & Mehrotra 1993).

An N×N pixel neighbourhood is mapped onto the unit circle (pixel side 2/N, so one unit of the
circle is N/2 px).  The masks are the integrals of V₁₁* = x − jy and V₂₀ = 2x² + 2y² − 1 (eq. 17)
over each pixel square ∩ unit circle (the paper's Fig. 7), computed here numerically (exact in y,
fine midpoint rule in x) — for N = 5 they reproduce the paper's Figures 8–9 (no (n+1)/π factor).
We keep the real and imaginary parts of A₁₁ as two real masks with y along +v (image rows).

For a step of height k at signed distance l from the centre, with the bright side along the unit
vector (cos φ, sin φ):

    A₁₁' = 2k(1 − l²)^{3/2}/3  (eq. 20),   A₂₀ = 2kl(1 − l²)^{3/2}/3  (eq. 21)
    φ = atan2(Im A₁₁, Re A₁₁)  (eq. 22–23),   l = A₂₀ / A₁₁'  (eq. 24)
    (u_s, v_s) = (u, v) + (N/2) · l · (cos φ, sin φ)          (eq. 25, with the N/2 scale to px)

Edge-width correction: a blurred edge is not a step, and the step formula (24) is biased towards
the centre pixel for |l| > 0 (and a pixelated step is slightly biased too).  We tabulate, by exact
rendering of pixel-integrated Gaussian-blurred straight edges, the step-model estimate d̂ against
the true offset d for a grid of widths σ (px) and edge angles 0–45° (the rest follow by symmetry),
and invert d̂ → d by interpolation at the image's σ and the point's edge angle.  σ is estimated from the ratio
of the Prewitt magnitude to the Zernike step height, which falls monotonically with the width.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from opnav.image.gradient import PREWITT_H, PREWITT_V
from opnav.image.patches import gather_patches

F64 = NDArray[np.float64]

SIGMA_GRID_PX = np.round(np.arange(0.0, 2.01, 0.1), 3)
OFFSET_GRID_PX = np.linspace(-1.2, 1.2, 49)
ANGLE_GRID_RAD = np.radians([0.0, 15.0, 30.0, 45.0])


@lru_cache(maxsize=4)
def zernike_masks(size: int = 5, *, n_sub: int = 4000) -> tuple[F64, F64, F64]:
    """Masks (Re A₁₁, Im A₁₁, A₂₀) of shape (size, size), rows along +v, columns along +u.

    ``Re`` integrates x, ``Im`` integrates y (y along +v, so this is −Im of the paper's x − jy with y
    up, i.e. the same mask), ``A₂₀`` integrates 2ρ² − 1, each over pixel square ∩ unit circle.
    """
    if size < 3 or size % 2 == 0:
        raise ValueError(f"Zernike mask size must be odd and >= 3, got {size}")
    side = 2.0 / size
    edges = -1.0 + side * np.arange(size + 1)
    m_re = np.zeros((size, size))
    m_im = np.zeros((size, size))
    m_20 = np.zeros((size, size))
    for j in range(size):  # column → x
        x = edges[j] + (np.arange(n_sub) + 0.5) * side / n_sub
        dx = side / n_sub
        half = np.sqrt(np.clip(1.0 - x * x, 0.0, None))
        for i in range(size):  # row → y
            ya = np.clip(edges[i], -half, half)
            yb = np.clip(edges[i + 1], -half, half)
            length = yb - ya
            m_re[i, j] = np.sum(x * length) * dx
            m_im[i, j] = np.sum(0.5 * (yb**2 - ya**2)) * dx
            m_20[i, j] = np.sum((2 * x * x - 1) * length + (2.0 / 3.0) * (yb**3 - ya**3)) * dx
    return m_re, m_im, m_20


@dataclass(frozen=True)
class ZernikeEdges:
    """Per-point step-model results. ``offset_px``: signed step-model distance from the pixel centre
    along ``bright_dir`` (N, 2) (towards the bright side); ``step_dn``: k; ``prewitt_ratio``: Prewitt
    magnitude at the centre pixel / k (a width indicator)."""

    offset_px: F64
    bright_dir: F64
    step_dn: F64
    prewitt_ratio: F64


def step_model(patches: F64, size: int) -> ZernikeEdges:
    """Eq. 20–24 on patches (N, size, size) centred on the candidate pixels."""
    m_re, m_im, m_20 = zernike_masks(size)
    a_re = np.einsum("nij,ij->n", patches, m_re)
    a_im = np.einsum("nij,ij->n", patches, m_im)
    a_20 = np.einsum("nij,ij->n", patches, m_20)
    phi = np.arctan2(a_im, a_re)  # eq. 23
    a11r = np.hypot(a_re, a_im)  # A₁₁' = A₁₁ e^{-jφ} (eq. 18, 22)
    with np.errstate(invalid="ignore", divide="ignore"):
        l = a_20 / a11r  # eq. 24
        k = 1.5 * a11r / np.power(np.clip(1.0 - l * l, 1e-6, None), 1.5)  # eq. 20 solved for k
    c = size // 2
    win = patches[:, c - 1 : c + 2, c - 1 : c + 2]
    g = np.hypot(np.einsum("nij,ij->n", win, PREWITT_H), np.einsum("nij,ij->n", win, PREWITT_V))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = g / k
    return ZernikeEdges(
        offset_px=l * size / 2.0,  # unit circle → px (N/2 factor)
        bright_dir=np.stack([np.cos(phi), np.sin(phi)], axis=1),
        step_dn=k,
        prewitt_ratio=ratio,
    )


def _edge_patches(size: int, sigma_px: float, d_px: F64, angle: float, n_sub: int = 20) -> F64:
    """Exact pixel-integrated patches (len(d), size, size) of a unit step blurred by a Gaussian σ,
    bright side along (cos angle, sin angle), edge at signed distance d from the centre pixel."""
    c = size // 2
    sub = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    px = np.arange(size) - c
    # sample coordinates, axes (row, column, sub-row, sub-column)
    x = px[None, :, None, None] + sub[None, None, None, :] + np.zeros((size, 1, n_sub, 1))
    y = px[:, None, None, None] + sub[None, None, :, None] + np.zeros((1, size, 1, n_sub))
    s = x * np.cos(angle) + y * np.sin(angle)  # (size, size, n_sub, n_sub)
    t = s[None] - d_px[:, None, None, None, None]
    vals = (t > 0).astype(np.float64) + 0.5 * (t == 0) if sigma_px == 0 else ndtr(t / sigma_px)
    return vals.mean(axis=(3, 4))


@lru_cache(maxsize=4)
def blur_tables(size: int = 5) -> tuple[F64, F64]:
    """Tables over (SIGMA_GRID_PX, ANGLE_GRID_RAD, OFFSET_GRID_PX): the step-model offset estimate d̂
    and the Prewitt ratio of exactly rendered blurred edges (angles 0–45°; the rest by symmetry)."""
    shape = (SIGMA_GRID_PX.size, ANGLE_GRID_RAD.size, OFFSET_GRID_PX.size)
    dhat = np.zeros(shape)
    ratio = np.zeros(shape)
    for i, sig in enumerate(SIGMA_GRID_PX):
        for j, ang in enumerate(ANGLE_GRID_RAD):
            z = step_model(_edge_patches(size, float(sig), OFFSET_GRID_PX, float(ang)), size)
            dhat[i, j] = z.offset_px
            ratio[i, j] = z.prewitt_ratio
    return dhat, ratio


def estimate_blur_px(z: ZernikeEdges, size: int = 5) -> float:
    """Image edge width σ (px): median Prewitt/step ratio of near-centred points, inverted on the table."""
    _, ratio = blur_tables(size)
    near = np.abs(z.offset_px) < 0.3
    sel = z.prewitt_ratio[near & np.isfinite(z.prewitt_ratio)]
    if sel.size == 0:
        return 0.0
    q = float(np.median(sel))
    centre = np.abs(OFFSET_GRID_PX) < 0.3
    q_of_sigma = ratio[:, :, centre].mean(axis=(1, 2))  # decreasing in σ
    return float(np.interp(q, q_of_sigma[::-1], SIGMA_GRID_PX[::-1]))


def _folded_angle(bright_dir: F64) -> F64:
    """Edge-normal angle folded into [0, π/4] by the square grid's symmetries."""
    a = np.abs(bright_dir)
    return np.arctan2(np.minimum(a[:, 0], a[:, 1]), np.maximum(a[:, 0], a[:, 1]))


def correct_offsets(dhat_px: F64, sigma_px: float, size: int = 5, bright_dir: F64 | None = None) -> F64:
    """Invert the tabulated step-model bias d̂(d; σ, angle): linear in σ between grid rows, and linear
    in the folded edge angle between the inverses at the tabulated angles (angle-averaged table
    when ``bright_dir`` is None)."""
    dhat_tab, _ = blur_tables(size)
    s = float(np.clip(sigma_px, SIGMA_GRID_PX[0], SIGMA_GRID_PX[-1]))
    i = min(int(np.searchsorted(SIGMA_GRID_PX, s, side="right")) - 1, SIGMA_GRID_PX.size - 2)
    w = (s - SIGMA_GRID_PX[i]) / (SIGMA_GRID_PX[i + 1] - SIGMA_GRID_PX[i])
    rows = (1 - w) * dhat_tab[i] + w * dhat_tab[i + 1]  # (n_angles, n_offsets)
    inv = []
    for row in rows:
        order = np.argsort(row)
        inv.append(np.interp(dhat_px, row[order], OFFSET_GRID_PX[order], left=np.nan, right=np.nan))
    inv = np.asarray(inv)
    if bright_dir is None:
        return inv.mean(axis=0)
    a = _folded_angle(bright_dir)
    weights = np.clip(1.0 - np.abs(a[None, :] - ANGLE_GRID_RAD[:, None]) / np.diff(ANGLE_GRID_RAD)[0], 0.0, None)
    return np.sum(weights * inv, axis=0)


def zernike_subpixel(
    image: F64,
    uv_int: F64,
    *,
    size: int = 5,
    blur_px: float | None = None,
    max_offset_px: float = 1.5,
    patches: tuple[F64, NDArray[np.bool_]] | None = None,
) -> tuple[F64, F64, F64, float, NDArray[np.bool_]]:
    """Relocate integer edge pixels to sub-pixel edge points (eq. 25) with the edge-width correction.

    Parameters
    ----------
    image : ndarray (H, W) float64, DN
    uv_int : ndarray (N, 2)
        Integer-valued candidate pixels (u, v).
    size : int
        Mask size, 5 (paper) or 7.
    blur_px : float or None
        Gaussian edge width σ, px; None: estimated (``estimate_blur_px``).
    max_offset_px : float
        Relocations longer than this are flagged invalid.
    patches : (ndarray (N, size, size), ndarray (N,) bool), optional
        ``gather_patches(image, uv_int, size)``, when the caller has gathered them already.

    Returns
    -------
    uv_sub (N, 2), outward normal (N, 2) (bright → dark), step k (N,) DN, σ used (px), valid (N,).
    """
    patches, valid = gather_patches(image, uv_int, size) if patches is None else patches
    z = step_model(patches, size)
    sigma = estimate_blur_px(z, size) if blur_px is None else float(blur_px)
    d = correct_offsets(z.offset_px, sigma, size, z.bright_dir)
    valid = valid & np.isfinite(d) & (np.abs(d) <= max_offset_px) & (z.step_dn > 0)
    d = np.where(np.isfinite(d), d, 0.0)
    uv = uv_int + d[:, None] * z.bright_dir  # eq. 25
    return uv, -z.bright_dir, z.step_dn, sigma, valid
