"""Per-point maximum-likelihood refinement of sub-pixel edges with a pixel-integrated blurred-step model.

The Zernike operator (``opnav.limb.du.zernike``) locates an edge from two moments of a 5×5 patch; its
noise floor on Du's standard circle is ≈ 0.14 px (the paper's own figure), because A₂₀ weights
the patch's ring with large coefficients.  Starting from the Zernike point and normal, we fit the
same patch's pixels by least squares (ML under white Gaussian noise) with the model

    I_k = b + κ · F(t_k),    t_k = |x_k − c| − R_c  (signed distance of pixel k's centre outside the
                             edge, an arc of radius R_c centred at c = p + (d − R_c) n̂)          (1)

    F(t) = 1 − E[Φ((t + U)/σ)],  U = n̂_x u₁ + n̂_y u₂,  u₁, u₂ ~ U(−½, ½)                    (2)

(eq. 2 is the exact pixel integral of a Gaussian-blurred straight step: the box projected on
the normal is a trapezoid; with Ψ₂(w) = ((w² + 1)Φ(w) + wφ(w))/2, the second antiderivative
of Φ, E[Φ((t + U)/σ)] = σ²/(ac) Σ± Ψ₂((t ± a/2 ± c/2)/σ), a = |n̂_x|, c = |n̂_y|).  The unknowns per
point are the background b, the step κ and the offset d along the outward normal n̂; σ is the
image's edge width (``opnav.limb.du.zernike.estimate_blur_px``) and R_c the body's apparent radius
(curvature of the limb; ∞ for a straight edge).  A few batched Gauss–Newton steps converge.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

F64 = NDArray[np.float64]

_SQRT2PI = np.sqrt(2.0 * np.pi)
MIN_SIGMA_PX = 0.05
"""Blur floor: a perfectly sharp step is evaluated as σ = 0.05 px (the formula needs σ > 0)."""
GAUSS_APPROX_SIGMA_PX = 0.5
"""From this edge width on, eq. 2 is evaluated as a Gaussian of equal variance (see ``step_profile``)."""
MIN_SIDE = 1e-3
"""Floor on the projected box sides a, c (axis-aligned edges), keeps eq. 2's differences finite."""


def _psi12(w: F64) -> tuple[F64, F64]:
    """First and second antiderivatives of Φ at w: Ψ₁ = wΦ + φ, Ψ₂ = ((w² + 1)Φ + wφ)/2."""
    cdf = ndtr(w)
    pdf = np.exp(-0.5 * w * w) / _SQRT2PI
    return w * cdf + pdf, 0.5 * ((w * w + 1.0) * cdf + w * pdf)


def step_profile(t: F64, a: F64, c: F64, sigma: float, *, slope: bool = True) -> tuple[F64, F64 | None]:
    """F(t) of eq. 2 and dF/dt (None unless ``slope``) for projected box sides a, c (broadcasting arrays).

    For σ ≥ ``GAUSS_APPROX_SIGMA_PX`` the trapezoid ⊗ Gaussian is replaced by a Gaussian of the same
    variance σ² + (a² + c²)/12 (largest difference 2e-3 of the step at σ = 0.5, 4e-4 at 0.8; four
    times cheaper).
    """
    if sigma >= GAUSS_APPROX_SIGMA_PX:
        s_eff = np.sqrt(sigma * sigma + (a * a + c * c) / 12.0)
        w = t / s_eff
        return 1.0 - ndtr(w), (-np.exp(-0.5 * w * w) / (_SQRT2PI * s_eff) if slope else None)
    s = max(float(sigma), MIN_SIGMA_PX)
    a = np.maximum(a, MIN_SIDE)
    c = np.maximum(c, MIN_SIDE)
    corners = ((0.5, 0.5, 1.0), (0.5, -0.5, -1.0), (-0.5, 0.5, -1.0), (-0.5, -0.5, 1.0))
    g2 = 0.0
    g1 = 0.0
    for sa, sc, sign in corners:
        p1, p2 = _psi12((t + sa * a + sc * c) / s)
        g2 = g2 + sign * p2
        g1 = g1 + sign * p1
    mean_phi = s * s * g2 / (a * c)  # E[Φ((t+U)/σ)]
    return 1.0 - mean_phi, (-(s * g1 / (a * c)) if slope else None)


def _solve_sym3(m: tuple, rhs: tuple) -> tuple[F64, F64, F64]:
    """Solutions (x₀, x₁, x₂) of the symmetric 3×3 systems M x = rhs, M = ((m₀ m₁ m₂) (m₁ m₃ m₄) (m₂ m₄ m₅)),
    one per element of the (N,) arrays, by the adjugate: a dozen array operations where a batched
    LAPACK solve pays a call per system (the normal equations here are positive definite)."""
    a00, a01, a02, a11, a12, a22 = m
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    r0, r1, r2 = rhs
    with np.errstate(divide="ignore", invalid="ignore"):  # a singular system gives a non-finite step: invalid
        inv_det = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
        return ((c00 * r0 + c01 * r1 + c02 * r2) * inv_det, (c01 * r0 + c11 * r1 + c12 * r2) * inv_det,
                (c02 * r0 + c12 * r1 + c22 * r2) * inv_det)


def refine_edges(
    patches: F64,
    center_uv: F64,
    normal: F64,
    d0_px: F64,
    *,
    sigma_px: float,
    radius_px: float = np.inf,
    iterations: int = 3,
    max_shift_px: float = 1.0,
) -> tuple[F64, F64, F64, NDArray[np.bool_]]:
    """Fit eq. 1 to each patch; returns (offset d px, step κ, background b, valid).

    Parameters
    ----------
    patches : ndarray (N, n, n)
        Pixel values around the integer centres ``center_uv`` (N, 2) (u, v).
    normal : ndarray (N, 2)
        Unit outward normals (bright → dark).
    d0_px : ndarray (N,)
        Initial offsets of the edge from the centre pixel along ``normal`` (px).
    sigma_px : float
        Edge width σ (Gaussian PSF), px.
    radius_px : float
        Limb radius of curvature, px (np.inf for straight edges).
    iterations : int
        Gauss–Newton steps.
    max_shift_px : float
        Points whose refined offset moves more than this from ``d0_px`` are flagged invalid.
    """
    n_pts, n, _ = patches.shape
    h = n // 2
    off = np.arange(-h, h + 1, dtype=np.float64)
    dx = np.broadcast_to(off[None, None, :], (1, n, n)).reshape(1, -1)  # columns → u
    dy = np.broadcast_to(off[None, :, None], (1, n, n)).reshape(1, -1)  # rows → v
    y = patches.reshape(n_pts, -1)
    nx, ny = normal[:, 0:1], normal[:, 1:2]
    a, c = np.abs(nx), np.abs(ny)
    d = d0_px.astype(np.float64).copy()
    finite_r = np.isfinite(radius_px) and radius_px > 0
    b = np.zeros(n_pts)
    kappa = np.zeros(n_pts)
    for it in range(iterations + 1):
        if finite_r:
            cx = (d[:, None] - radius_px) * nx  # curvature centre relative to the centre pixel
            cy = (d[:, None] - radius_px) * ny
            rx, ry = dx - cx, dy - cy
            dist = np.sqrt(rx * rx + ry * ry)  # |x_k − c| ≫ 1 px: no over/underflow for hypot to guard against
            t = dist - radius_px
        else:
            t = dx * nx + dy * ny - d[:, None]
        F, dF = step_profile(t, a, c, sigma_px, slope=it > 0)
        if it == 0:  # linear least squares for (b, κ) at the initial offset (no slope needed)
            s1, sF, sFF = F.shape[1], F.sum(1), (F * F).sum(1)
            sy, syF = y.sum(1), (y * F).sum(1)
            det = s1 * sFF - sF * sF
            kappa = (s1 * syF - sF * sy) / det
            b = (sy - kappa * sF) / s1
            continue
        dt_dd = -(rx * nx + ry * ny) / dist if finite_r else -np.ones_like(t)
        r = y - (b[:, None] + kappa[:, None] * F)
        g = kappa[:, None] * dF * dt_dd  # ∂I/∂d; the other Jacobian columns are 1 and F
        normal_eq = (F.shape[1], F.sum(1), g.sum(1), (F * F).sum(1), (F * g).sum(1), (g * g).sum(1) + 1e-12)
        db, dkappa, dd = _solve_sym3(normal_eq, (r.sum(1), (r * F).sum(1), (r * g).sum(1)))
        b, kappa = b + db, kappa + dkappa
        d = d + np.clip(dd, -0.5, 0.5)
    valid = np.isfinite(d) & (kappa > 0) & (np.abs(d - d0_px) <= max_shift_px)
    return d, kappa, b, valid
