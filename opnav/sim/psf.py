"""The pixel response of a Gaussian PSF to radiance that is constant over square cells (``opnav.sim.render`` eq. 6).

A pixel n collects ∫ L(y) K(n − y) dy with K = G_σ ⊗ box₁, the Gaussian PSF convolved with the unit pixel.  For a
radiance constant over the cell [y₀, y₁] (one axis; the 2-D weights are the product of two), the cell's weight in
pixel n is

    w = Q(n − y₀) − Q(n − y₁),   Q(x) = σ [ψ((x + ½)/σ) − ψ((x − ½)/σ)],   ψ(t) = t Φ(t) + φ(t)      (6)

(Q′ = K, ψ′ = Φ).  Blurring pixel-averaged values with the sampled Gaussian instead treats the pixel integral as a
smooth function sampled once per pixel: across a sharp limb that quadrature errs by up to 9 % of the step at
σ = 0.5 px and 1.6 % at 1 px (``scripts/bench_render_psf.py``).  With eq. (6) the renderer's pixel-sized cells (the
smooth interior) and its limb pixels' sub-cells (``limb_supersample`` per side) are blurred alike and exactly.
A pixel-sized cell is taken linear, not constant, L = P + g·(y − m) with g the limited difference to its
neighbours (minmod; one-sided next to a limb pixel, whose value holds the step): the slope adds g times the first-moment
weights ∫ (y − m) K(n − y) dy over the cell (eq. 6′, by 64-point Gauss–Legendre), so a ramp that meets the limb's
cells is blurred exactly too (a constant cell would misplace its centroid by g/12 px).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

F64 = NDArray[np.float64]


def _antiderivative(x: F64, sigma: float) -> F64:
    """Q(x) of eq. (6): the integral of the Gaussian ⊗ unit-pixel response up to x."""
    def psi(t):
        return t * ndtr(t) + np.exp(-0.5 * t * t) / np.sqrt(2.0 * np.pi)
    return sigma * (psi((x + 0.5) / sigma) - psi((x - 0.5) / sigma))


@lru_cache(maxsize=64)
def cell_weights(sigma: float, half: int, n: int) -> F64:
    """(2·half + 1, n) weights of eq. (6): row d is the pixel at offset d ∈ [−half, half] from a pixel whose n cells
    per axis (column a: [−½ + a/n, −½ + (a + 1)/n]) each hold a unit radiance; normalised so that the n cells of one
    pixel sum to one over the truncated support.  Read-only (cached)."""
    d = np.arange(-half, half + 1, dtype=np.float64)[:, None]
    edges = -0.5 + np.arange(n + 1) / n
    w = _antiderivative(d - edges[None, :-1], sigma) - _antiderivative(d - edges[None, 1:], sigma)
    w /= w.sum()
    w.setflags(write=False)
    return w


@lru_cache(maxsize=64)
def slope_weights(sigma: float, half: int) -> F64:
    """(2·half + 1,) weights of eq. (6′): pixel d ∈ [−half, half]'s share of a unit slope across the pixel at 0,
    ∫_{−½}^{½} s K(d − s) ds (antisymmetric), with :func:`cell_weights`' normalisation.  Read-only (cached)."""
    nodes, weights = np.polynomial.legendre.leggauss(64)
    s = 0.5 * nodes
    d = np.arange(-half, half + 1, dtype=np.float64)[:, None]
    x = d - s[None, :]
    response = ndtr((x + 0.5) / sigma) - ndtr((x - 0.5) / sigma)
    total = float(np.sum(_antiderivative(d + 0.5, sigma) - _antiderivative(d - 0.5, sigma)))  # cell_weights' sum
    m1 = (response * s[None, :]) @ (0.5 * weights) / total
    m1.setflags(write=False)
    return m1


def _slopes(canvas: F64, whole: NDArray[np.bool_], axis: int) -> F64:
    """Per-pixel slope of ``canvas`` along ``axis`` (px⁻¹) for the ``whole`` (pixel-sized) cells: the minmod of the
    differences to the two neighbours (the smaller when they agree in sign, else 0; van Leer 1979, J. Comput. Phys. 32,
    101), only those to ``whole`` neighbours counted (a limb pixel's value holds the step): the one left when the other
    is not, 0 with neither.  Exact on a ramp."""
    def part(a, b):  # the slice a:b along ``axis``
        return (slice(None),) * axis + (slice(a, b),)

    d = np.diff(canvas, axis=axis)
    back, ahead = d[part(None, -1)], d[part(1, None)]  # of the pixels 1 … n − 2
    has_back, has_ahead = whole[part(None, -2)], whole[part(2, None)]
    a = np.where(has_back, back, ahead)
    b = np.where(has_ahead, ahead, back)
    g = np.zeros_like(canvas)
    agree = (a * b > 0) & (has_back | has_ahead) & whole[part(1, -1)]
    np.copyto(g[part(1, -1)], np.where(np.abs(a) < np.abs(b), a, b), where=agree)
    g[part(0, 1)] = np.where(whole[part(0, 1)] & whole[part(1, 2)], d[part(0, 1)], 0)
    g[part(-1, None)] = np.where(whole[part(-1, None)] & whole[part(-2, -1)], d[part(-1, None)], 0)
    return g


def slopes(canvas: F64, whole: NDArray[np.bool_]) -> tuple[F64, F64]:
    """(g_u, g_v) px⁻¹ of the ``whole`` pixel cells (:func:`_slopes` along each axis), scaled together where
    |g_u| + |g_v| > 2P, so that the cell's linear radiance stays ≥ 0 to its corners, P ± g_u/2 ± g_v/2, and so does
    the blurred image (the terminator's kink, the sky's zeros)."""
    gu, gv = np.zeros_like(canvas), np.zeros_like(canvas)
    rows, cols = np.flatnonzero(canvas.any(axis=1)), np.flatnonzero(canvas.any(axis=0))
    if rows.size == 0:
        return gu, gv
    # a zero pixel's slope is 0 (the scaling below), so only the lit block and its one-pixel rim are computed
    box = slice(max(rows[0] - 1, 0), rows[-1] + 2), slice(max(cols[0] - 1, 0), cols[-1] + 2)
    sub, ok = canvas[box], whole[box]
    gu[box], gv[box] = _slopes(sub, ok, 1), _slopes(sub, ok, 0)
    total = np.abs(gu)
    total += np.abs(gv)
    over = np.flatnonzero(total > 2 * canvas)
    scale = 2 * canvas.flat[over] / total.flat[over]
    gu.flat[over] *= scale
    gv.flat[over] *= scale
    return gu, gv


def blur(canvas: F64, sigma: float, half: int, cells: tuple[NDArray, NDArray, F64] | None = None) -> F64:
    """``canvas`` (pixel integrals, zero beyond it) blurred by eq. (6), truncated at ``half`` px.

    Every pixel is a cell of linear radiance (its limited slopes, :func:`slopes`, eq. 6′), except those in ``cells`` =
    (rows, cols, w): pixels of ``canvas`` (M,) and the weights (M, n, n) of their n × n sub-cells, [v, u] order, each
    pixel's summing to its value, which are blurred cell by cell (constant over each).  They must lie at least ``half``
    px inside ``canvas``.
    """
    k = cell_weights(sigma, half, 1)[:, 0]
    m1 = slope_weights(sigma, half)[::-1].copy()  # cv2 correlates: the reversed kernel convolves
    out = cv2.sepFilter2D(canvas, -1, k, k, borderType=cv2.BORDER_CONSTANT)
    whole = np.ones(canvas.shape, bool)
    if cells is not None:
        whole[cells[0], cells[1]] = False
    # the slopes' share is ≈ 4 % of a pixel's difference to its neighbour: float32 keeps it to 1e-8 of the signal
    gu, gv = slopes(canvas.astype(np.float32), whole)
    m1, k32 = m1.astype(np.float32), k.astype(np.float32)
    out += cv2.sepFilter2D(gu, -1, m1, k32, borderType=cv2.BORDER_CONSTANT)
    out += cv2.sepFilter2D(gv, -1, k32, m1, borderType=cv2.BORDER_CONSTANT)
    if cells is None or len(cells[0]) == 0:
        return np.maximum(out, 0.0, out=out)
    rows, cols, w = cells
    n = w.shape[1]
    excess = w - w.sum(axis=(1, 2), keepdims=True) / (n * n)  # what the pixel-sized cell misses
    sub = cell_weights(sigma, half, n)
    patches = np.einsum("da,mab,eb->mde", sub, excess * (n * n), sub, optimize=True)
    offsets = np.arange(-half, half + 1)
    at = (rows[:, None, None] + offsets[None, :, None]) * canvas.shape[1] + (cols[:, None, None] + offsets[None, None, :])
    out += np.bincount(at.ravel(), weights=patches.ravel(), minlength=out.size).reshape(out.shape)
    return np.maximum(out, 0.0, out=out)  # rounding: the cells' zero-sum excess leaves ≈ −1e-12 of the peak on the sky


__all__ = ["blur", "cell_weights", "slope_weights", "slopes"]
