"""Box-based outlier identification of candidate limb pixels (Mortari et al., § "Box-based outliers
identification", Fig. 8; the paper's tuning: box 21×21, derivative ratio > 0.6, corner ratio < 0.3,
eigenvalue ratio < 0.3).

Maths
-----
Around a candidate pixel c the gradient magnitudes of a (2k+1)² box are taken as lumped masses
m_j = max(|∇I|_j − floor, 0) (the floor, a few σ of the derivative's noise response, keeps the
background's noise from acting as an isotropic mass).  Their second-moment matrix about the mass
centre,

    Σ = Σ_j m_j (x_j − x̄)(x_j − x̄)ᵀ / Σ_j m_j,

is the inertia matrix up to I = tr(Σ)·1 − Σ, so Σ's major eigenvector is the inertia matrix's
minimum-eigenvalue axis (the paper's red line at angle γ): the edge tangent t.  A limb pixel is
kept when

1. the box's mass is a thin line: λ_min/λ_max < ``eigen_ratio_max`` (a star or hot pixel is a
   round blob, λ_min/λ_max ≈ 1);
2. the edge continues to both ends of the box along t (the paper's green pixels): the gradient
   ridge at c ± k·t is > ``derivative_ratio_min`` of the ridge at c (ridge = the largest magnitude
   within ± ``ridge_search_px`` along the normal, which absorbs the limb's sagitta k²/2R);
3. the edge separates body from space (the paper's red pixels, across the edge at c ∓ k·n):
   (I_out − b)/(I_in − b) < ``contrast_ratio_max`` with b the background level — the OCR text
   calls this the "corner ratio" and shows the pixels only in the missing figure; read here as
   the grey-tone ratio of the two pixels across the edge, which removes albedo edges inside the
   disk (their dark side is still lit body).

Every test is a vectorised array operation over all candidates (box sums by ``cv2.boxFilter``
for the moments, bilinear sampling for the probes).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from opnav.image.gradient import bilinear

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class BoxFilterOptions:
    """Thresholds of the box test (defaults: the paper's values).

    Attributes
    ----------
    half_size_px : int
        k, the box is (2k+1)²; the paper's 21×21 is k = 10.  Smaller bodies need smaller boxes
        (the limb bends away by k²/2R within the box); the pipeline sets k from the expected radius.
    eigen_ratio_max : float
        Upper bound on λ_min/λ_max of the mass distribution (test 1).
    derivative_ratio_min : float
        Lower bound on the gradient ridge at the box ends relative to the centre (test 2).
    contrast_ratio_max : float
        Upper bound on (outside − background)/(inside − background) grey tones (test 3).
    floor_sigma : float
        Mass floor in units of the derivative's noise σ.
    ridge_search_px : float
        Half-length of the search along the normal for the gradient ridge, px.
    """

    half_size_px: int = 10
    eigen_ratio_max: float = 0.3
    derivative_ratio_min: float = 0.6
    contrast_ratio_max: float = 0.3
    floor_sigma: float = 3.0
    ridge_search_px: float = 2.0

    def __post_init__(self) -> None:
        if self.half_size_px < 1:
            raise ValueError(f"BoxFilterOptions.half_size_px must be >= 1, got {self.half_size_px!r}")
        for name in ("eigen_ratio_max", "derivative_ratio_min", "contrast_ratio_max"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"BoxFilterOptions.{name} must be in (0, 1], got {getattr(self, name)!r}")


@dataclass(frozen=True)
class BoxFilterResult:
    """Per-candidate outcome (N,): ``kept`` mask, the three test statistics, the unit outward normal
    (N, 2) from the box's mass distribution, and removed counts per test."""

    kept: NDArray[np.bool_]
    eigen_ratio: F64
    derivative_ratio: F64
    contrast_ratio: F64
    normal: F64
    reason_counts: dict[str, int]


def _ridge(mag: F64, uv: F64, normal: F64, search_px: float) -> F64:
    """Largest gradient magnitude within ± search_px along the normal through each point (bilinear)."""
    steps = np.linspace(-search_px, search_px, int(2 * search_px / 0.5) + 1)
    u = uv[:, 0, None] + steps[None, :] * normal[:, 0, None]
    v = uv[:, 1, None] + steps[None, :] * normal[:, 1, None]
    return bilinear(mag, u, v).max(axis=1)


def box_filter(
    image: F64,
    magnitude: F64,
    grad_uv: F64,
    uv_int: F64,
    *,
    background_dn: float,
    noise_sigma: float,
    options: BoxFilterOptions = BoxFilterOptions(),
) -> BoxFilterResult:
    """Box-based outlier test of candidate pixels (module note).

    Parameters
    ----------
    image : (H, W) float64, DN.
    magnitude : (H, W) gradient magnitude (eq. 17), DN/px.
    grad_uv : (N, 2) image gradient (∂I/∂u, ∂I/∂v) at the candidates (orients the normal bright → dark).
    uv_int : (N, 2) integer candidate pixels (u, v).
    background_dn : float — background level b, DN.
    noise_sigma : float — noise σ of the gradient magnitude's components, DN/px (sets the mass floor).
    options : BoxFilterOptions.
    """
    if uv_int.ndim != 2 or uv_int.shape[1] != 2 or grad_uv.shape != uv_int.shape:
        raise ValueError(f"box_filter: uv_int and grad_uv must both be (N, 2), got {uv_int.shape} and {grad_uv.shape}")
    k = options.half_size_px
    h_img, w_img = magnitude.shape
    ui, vi = uv_int[:, 0].astype(np.intp), uv_int[:, 1].astype(np.intp)
    inside = (ui >= k) & (vi >= k) & (ui < w_img - k) & (vi < h_img - k)
    # box sums of m, m·x, m·y, m·x², m·y², m·xy over the candidates' bounding region (cv2.boxFilter, O(1) per
    # pixel); central moments from them, with coordinates relative to the region for conditioning
    u0, v0 = max(int(ui.min()) - k, 0), max(int(vi.min()) - k, 0)
    u1, v1 = min(int(ui.max()) + k + 1, w_img), min(int(vi.max()) + k + 1, h_img)
    m = np.maximum(np.asarray(magnitude[v0:v1, u0:u1], dtype=np.float32) - np.float32(options.floor_sigma * noise_sigma), 0)
    yy, xx = np.arange(v1 - v0, dtype=np.float32)[:, None], np.arange(u1 - u0, dtype=np.float32)[None, :]
    # float32 sums: the central moments (≈ k²) lose at most 1e-3 of their value to cancellation, ample for the ratios
    sums = [cv2.boxFilter(f, cv2.CV_32F, (2 * k + 1, 2 * k + 1), normalize=False, borderType=cv2.BORDER_CONSTANT)
            for f in (m, m * xx, m * yy, m * xx * xx, m * yy * yy, m * xx * yy)]
    s0, sx, sy, sxx, syy, sxy = (a[vi - v0, ui - u0].astype(np.float64) for a in sums)
    w = s0
    ws = np.maximum(w, 1e-300)
    mx, my = sx / ws, sy / ws
    sxx = sxx / ws - mx * mx
    syy = syy / ws - my * my
    sxy = sxy / ws - mx * my
    half_tr, half_diff = 0.5 * (sxx + syy), np.hypot(0.5 * (sxx - syy), sxy)
    lam_max, lam_min = half_tr + half_diff, np.maximum(half_tr - half_diff, 0.0)
    eig_ratio = np.where(lam_max > 0, lam_min / np.maximum(lam_max, 1e-300), 1.0)  # test 1
    gamma = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # major axis of Σ = the edge tangent
    t = np.column_stack([np.cos(gamma), np.sin(gamma)])
    normal = np.column_stack([-t[:, 1], t[:, 0]])
    flip = np.einsum("ij,ij->i", normal, -grad_uv) < 0  # outward = bright → dark = −∇I
    normal[flip] *= -1.0
    n = len(uv_int)
    ridges = _ridge(magnitude, np.concatenate([uv_int, uv_int + k * t, uv_int - k * t]), np.tile(normal, (3, 1)),
                    options.ridge_search_px)  # at the centre and both box ends, one sampling call
    centre, ends = ridges[:n], np.minimum(ridges[n : 2 * n], ridges[2 * n :])
    deriv_ratio = ends / np.maximum(centre, 1e-300)  # test 2 (green pixels)
    i_in = bilinear(image, uv_int[:, 0] - k * normal[:, 0], uv_int[:, 1] - k * normal[:, 1]) - background_dn
    i_out = bilinear(image, uv_int[:, 0] + k * normal[:, 0], uv_int[:, 1] + k * normal[:, 1]) - background_dn
    contrast = np.where(i_in > 0, i_out / np.maximum(i_in, 1e-300), np.inf)  # test 3 (red pixels)
    tests = {
        "box_outside_image": ~inside,
        "no_mass": w <= 0,
        "not_a_line": eig_ratio >= options.eigen_ratio_max,
        "edge_does_not_continue": deriv_ratio <= options.derivative_ratio_min,
        "not_body_to_space": contrast >= options.contrast_ratio_max,
    }
    kept = np.ones(len(uv_int), dtype=bool)
    counts = {}
    for name, bad in tests.items():
        counts[name] = int(np.count_nonzero(kept & bad))
        kept &= ~bad
    return BoxFilterResult(kept, eig_ratio, deriv_ratio, contrast, normal, counts)
