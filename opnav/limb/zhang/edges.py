"""Limb edge classification and sub-pixel edges of Zhang, Jiang, Zhang & Lu (2019) (§III-B-2 (b), §III-C-2).

An edge pixel P0 is a zero crossing of the ring-filtered image along the quantised gradient
(the four edge types of Fig. 4b) flanked by the response's extremes: SDD_min < 0 on the bright
side (P1), SDD_max > 0 on the dark side (P8), of about equal size, with P1 line-like (a star's
P1 is point-like).  It is a lit-limb (circular-arc) point when the original image is above τ_edge
at P9 on the bright side and below τ_bg at P10 on the dark side.  Its sub-pixel position is the
1-D energy deviation of the central differences (eq. 25–27) on three lines of an (N + 4) × 3
template, combined by the quadratic edge model (eq. 29–34).  Choices beyond the paper are named
in :class:`ZhangOptions` and the function notes; measured: ``docs/results/zhang.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.image.directional_derivative import sdd_extrema_in
from opnav.image.energy_deviation import edge_center, quadratic_edge
from opnav.image.gradient import bilinear, prewitt
from opnav.image.ring_filter import ring_filter, ring_kernel

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ZhangOptions:
    """Knobs of the limb part (§III-B-2 (b), §III-C-2) that ``ExtractionConfig`` has no field for.

    Attributes
    ----------
    extreme_px : float
        P1 / P8 are the bright- / dark-side points 0.5, 1, … ``extreme_px`` (≥ 0.5) px from the edge pixel P0
        along the gradient (bilinear samples of the SDD fields) with the most negative SDD_min / most
        positive SDD_max.  For N = 3 the response of a blurred step is ≈ −5 × its second difference at
        2 px spacing: it peaks ≈ 1 px from the edge and has its inflection at ≈ 2 px, so the paper's
        fixed T_c corner pixels (2 px, 2.8 px on a diagonal) often land on the inflection (on a 15-px
        disk, sharp coverage image, the strength and balance tests passed 10–18 % of the diagonal
        candidates with one fixed step).
    probe_px : int
        Distance along the gradient to P9 (bright side) and P10 (dark side), tested in the original
        image against τ_edge and τ_bg (3: just outside T_c).
    balance_max : float
        SDD_max(P8) / |SDD_min(P1)| must lie in [1 / balance_max, balance_max] (the paper's ≈).
    isotropy_min : float
        P1 is a star, not an edge, when SDD_max(P1) ≤ isotropy_min · SDD_min(P1) < 0 (point-like);
        such candidates are dropped.  On the rendered ``full_1024`` limb SDD_max/SDD_min at P1 is below
        0.26 for 95 % of the points (noise along the ridge); a star's is ≈ 0.5–1.
    sdd_k : float
        Noise floor of the SDD strength test in units of σ_SDD (the SDD of white pixel noise,
        38.9 σ for N = 3).  Second derivatives are noisy (the paper's §IV-C-3): at Du's standard
        circle (step 1, σ 0.1) the limb's strength is only ≈ 1–3 σ_SDD, so the noise gate is the
        Prewitt floor (``ExtractionConfig.gradient_noise_k``) and this test only drops the weakest.
    edge_level : float
        τ_edge = P5 + edge_level · (P95 − P5) of the candidate edge pixels' grey values; 0.5 is the
        paper's ½(max + min) with percentiles for robustness.  P9 > τ_edge drops the terminator (its
        bright side is dimly lit) and also limb points of dark albedo features.
    star_clearance_px : float
        Limb candidates closer than this to a star detected in the block are dropped.
    """

    extreme_px: float = 2.0
    probe_px: int = 3
    balance_max: float = 4.0
    isotropy_min: float = 0.5
    sdd_k: float = 0.5
    edge_level: float = 0.5
    star_clearance_px: float = 4.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.extreme_px) and self.extreme_px >= 0.5):
            raise ValueError(f"ZhangOptions.extreme_px must be >= 0.5 px (the first sample), got {self.extreme_px!r}")
        for name in ("balance_max", "star_clearance_px"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"ZhangOptions.{name} must be positive, got {getattr(self, name)!r}")
        if int(self.probe_px) != self.probe_px or self.probe_px < 1:
            raise ValueError(f"ZhangOptions.probe_px must be an integer >= 1, got {self.probe_px!r}")
        for name in ("isotropy_min", "edge_level"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"ZhangOptions.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if not (np.isfinite(self.sdd_k) and self.sdd_k >= 0):
            raise ValueError(f"ZhangOptions.sdd_k must be >= 0, got {self.sdd_k!r}")


_DIRS = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], dtype=np.intp)
"""The 8 quantised directions (du, dv) of the four edge types of Fig. 4(b), both senses."""


@cache
def _sdd_noise_gain(n: int = 3) -> float:
    """σ of SDD (I_xx of the ring-filtered image) per unit white pixel noise: ‖T_ring ⊛ [1 −2 1]‖."""
    from scipy.signal import convolve2d


    return float(np.linalg.norm(convolve2d(ring_kernel(n), np.array([[1.0, -2.0, 1.0]]))))


def limb_edge_pixels(block: F64, *, noise_dn: float, sky_dn: float, frac: float, noise_k: float,
                     search_mask: NDArray[np.bool_] | None = None, options: ZhangOptions = ZhangOptions()):
    """Pixel-level limb edge candidates of one image block by the SDD and specific-area rules (§III-B-2 (b)).

    A pixel P0 is an edge pixel when the ring response I_conv changes sign between P0 and its
    neighbour along the quantised gradient (eight directions, the four edge types of Fig. 4b) and
    |I_conv(P0)| is the smaller of the two; when at P1 (bright side, ≤ ``extreme_px`` along the
    gradient) SDD_min < −t and at P8 (dark side) SDD_max > t with SDD_max(P8) ≈ |SDD_min(P1)| (ratio within
    ``balance_max``); and when P1 is line-like, not a star.  It is a lit-limb (circular arc) point
    when P9 = P0 + 3·d in the image exceeds τ_edge and P10 = P0 − 3·d is below τ_bg.

    Thresholds (beyond the paper, which gives none for t): t = max(``sdd_k`` · σ_SDD,
    frac · P99.5 of the crossing pixels' strength min(−SDD_min(P1), SDD_max(P8))), σ_SDD the SDD
    noise of white pixel noise; τ_bg = sky + noise_k · noise; τ_edge = ½(P5 + P95) of the
    candidates' grey values at P0 (the paper's ½(max + min) of the edge grey values, with
    percentiles for robustness).

    ``search_mask`` (block shape, bool) restricts P0 to where a limb can be (the segmented body's
    hull band); None searches the whole block.

    Returns
    -------
    (uv (N, 2) float block pixels, direction (N,) rad dark → bright (Prewitt), strength (N,),
    threshold t)
    """

    o = options
    h, w = block.shape
    conv = ring_filter(block, 3)
    fh, fv = prewitt(block)
    mag = cv2.magnitude(fh, fv)
    m = o.probe_px + 1
    floor = noise_k * np.sqrt(6.0) * noise_dn  # Prewitt noise floor, as eq. 9's
    sel = np.zeros(block.shape, dtype=bool)
    sel[m:h - m, m:w - m] = mag[m:h - m, m:w - m] > floor
    if search_mask is not None:
        sel &= search_mask
    v, u = np.divmod(np.flatnonzero(sel), w)  # row-major, as np.nonzero, and faster on a sparse mask
    theta = np.arctan2(fv[v, u], fh[v, u]).astype(np.float64)  # dark → bright
    k = np.mod(np.rint(theta / (np.pi / 4)).astype(np.intp), 8)
    d = _DIRS[k]  # bright-side step of the quantised gradient
    c0 = conv[v, u]
    c_dark = conv[v - d[:, 1], u - d[:, 0]]
    c_bright = conv[v + d[:, 1], u + d[:, 0]]
    crossing = ((c0 >= 0) & (c_dark < 0) & (np.abs(c0) <= np.abs(c_dark))) | (
        (c0 < 0) & (c_bright >= 0) & (np.abs(c0) < np.abs(c_bright)))
    u, v, d, theta = u[crossing], v[crossing], d[crossing], theta[crossing]
    # P1 / P8: the bright- and dark-side extremes of the SDD along the gradient, sampled (bilinear) at
    # 0.5 … extreme_px px from P0: the response's extremes lie ≈ 1 px from the edge and its inflection at
    # ≈ 2 px, so the paper's fixed lattice pixels (2 px, or 2.8 px on a diagonal) often miss them
    # eq. 8–10 only where the samples' bilinear corners fall: within ⌈r_max⌉ + 1 px of a crossing
    radii = np.arange(0.5, o.extreme_px + 0.25, 0.5)
    reach = int(np.ceil(radii[-1])) + 1
    near = np.zeros(block.shape, dtype=np.uint8)
    near[v, u] = 1
    near = cv2.dilate(near, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)).astype(bool)
    smax_f, smin_f = sdd_extrema_in(conv, near)
    n_u, n_v = np.cos(theta), np.sin(theta)
    bu, bv = u + radii[:, None] * n_u, v + radii[:, None] * n_v  # (R, N) bright-side samples
    du, dv = u - radii[:, None] * n_u, v - radii[:, None] * n_v  # dark side
    mn = bilinear(smin_f, bu, bv)
    first = np.argmin(mn, axis=0)  # the nearest of equal minima
    cols = np.arange(u.size)
    smin1 = mn[first, cols]
    smax1 = bilinear(smax_f, bu[first, cols], bv[first, cols])
    smax8 = bilinear(smax_f, du, dv).max(axis=0)
    strength = np.minimum(-smin1, smax8)
    ok = strength > 0
    t_noise = o.sdd_k * _sdd_noise_gain(3) * noise_dn
    t_rel = 0.0
    if ok.any():
        s = strength[ok]
        t_rel = frac * float(np.percentile(s, 99.5))
    t = max(t_noise, t_rel)
    with np.errstate(divide="ignore", invalid="ignore"):
        balance = smax8 / -smin1
    ok &= (strength > t) & (balance > 1.0 / o.balance_max) & (balance < o.balance_max)
    ok &= ~((smax1 < 0) & (smax1 <= o.isotropy_min * smin1))  # P1 point-like: a star, not an edge
    u, v, d, theta, strength = u[ok], v[ok], d[ok], theta[ok], strength[ok]
    p9 = block[v + o.probe_px * d[:, 1], u + o.probe_px * d[:, 0]]
    p10 = block[v - o.probe_px * d[:, 1], u - o.probe_px * d[:, 0]]
    tau_bg = sky_dn + noise_k * noise_dn
    lo, hi = np.percentile(block[v, u], [5, 95]) if u.size else (np.inf, np.inf)
    tau_edge = lo + o.edge_level * (hi - lo)  # the paper's ½(max + min) of the edge pixels' grey values
    arc = (p9 > max(tau_edge, tau_bg)) & (p10 < tau_bg)
    uv = np.stack([u[arc], v[arc]], axis=1).astype(np.float64)
    return uv, theta[arc], strength[arc], float(t)


def subpixel_edges(image: F64, uv_int: F64, direction_rad: F64, *, max_offset_px: float) -> tuple[F64, F64, NDArray[np.bool_]]:
    """Sub-pixel edge points by the 1-D energy deviation on a (N + 4) × 3 template with the quadratic correction.

    The template runs along u when |cos θ| ≥ |sin θ| (gradient nearer the u axis), else along v
    (§III-C-2; the paper's angle ranges refer to its own axes).  Each of its three lines gives a
    position by :func:`opnav.image.energy_deviation.edge_center` (9 samples → 7 differences, eq. 25–27);
    eq. 29–34 turn them into the crossing of the middle line, c.

    Returns (uv (N, 2) sub-pixel points, blur σ_b (N,) px, valid (N,)).
    """

    h, w = image.shape
    u = uv_int[:, 0].astype(np.intp)
    v = uv_int[:, 1].astype(np.intp)
    along_u = np.abs(np.cos(direction_rad)) >= np.abs(np.sin(direction_rad))
    s = np.arange(-4, 5)
    lines = np.array([-1, 0, 1])
    # along u: rows v−1, v, v+1, samples u−4 … u+4; along v: columns u−1, u, u+1, samples v−4 … v+4
    uu = np.where(along_u[:, None, None], u[:, None, None] + s[None, None, :], u[:, None, None] + lines[None, :, None])
    vv = np.where(along_u[:, None, None], v[:, None, None] + lines[None, :, None], v[:, None, None] + s[None, None, :])
    inside = (uu.min(axis=(1, 2)) >= 0) & (vv.min(axis=(1, 2)) >= 0) & (uu.max(axis=(1, 2)) < w) & (vv.max(axis=(1, 2)) < h)
    prof = image[np.clip(vv, 0, h - 1), np.clip(uu, 0, w - 1)]  # (N, 3, 9)
    x1, sig, ok = edge_center(prof)  # eq. 25–27, 12–22 per line
    _, b, c = quadratic_edge(x1[:, 0], x1[:, 1], x1[:, 2])  # eq. 29–34
    valid = inside & ok.all(axis=1) & (np.abs(c) <= max_offset_px)
    c = np.where(valid, c, 0.0)
    out = uv_int.astype(np.float64).copy()
    out[:, 0] += np.where(along_u, c, 0.0)
    out[:, 1] += np.where(along_u, 0.0, c)
    # width: the difference profile is the edge spread ⊛ a 2-px box (variance 1/3) along the axis;
    # the axis is inclined to the normal by the edge slope b (eq. 33), which stretches it by √(1 + b²)
    sig_axis = np.sqrt(np.maximum(sig[:, 1] ** 2 - 1.0 / 3.0, 0.0))
    blur = np.where(valid, sig_axis / np.sqrt(1.0 + np.where(valid, b, 0.0) ** 2), np.nan)
    return out, blur, valid
