"""The PSF's pixel response to piecewise-constant cells (``opnav.sim.psf``, render.py eq. 6)."""

import cv2
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import ndtr

from opnav.sim.psf import blur, cell_weights

SIGMA, HALF, N = 0.6, 4, 4
LEFT = 5.5
"""The radiance's other end, on a pixel boundary."""


def _exact(n: float, edge: float, slope: float) -> float:
    """Pixel n's value of the radiance (1 + slope·x) for x < edge (0 beyond), blurred by the Gaussian and integrated
    over the pixel: ∫ L(x) [Φ((n + ½ − x)/σ) − Φ((n − ½ − x)/σ)] dx."""
    def f(x):
        return (1.0 + slope * x) * (ndtr((n + 0.5 - x) / SIGMA) - ndtr((n - 0.5 - x) / SIGMA))
    return quad(f, LEFT, edge, limit=200)[0]


def _scene(edge: float, slope: float):
    """A band along v of radiance 1 + slope·u from u = ``LEFT`` to ``edge``, rows 2·``HALF`` to the canvas' last but
    2·``HALF`` (zero around it): pixel integrals, the cells of the columns either end is within 1.5 px of, n per axis
    (constant along v: each cell holds 1/n of its column's share), and the rows whose blur sees no end of the band."""
    width, height = 40, 8 * HALF + 1
    cols = np.arange(width, dtype=np.float64)

    def integral(a, b):  # ∫ of 1 + slope u over [a, b] ∩ [LEFT, edge]
        a, b = np.maximum(a, LEFT), np.minimum(b, edge)
        return np.where(b > a, (b - a) + 0.5 * slope * (b * b - a * a), 0.0)

    band = np.arange(2 * HALF, height - 2 * HALF)
    canvas = np.zeros((height, width))
    canvas[band] = integral(cols - 0.5, cols + 0.5)
    near = np.flatnonzero((np.abs(cols - edge) < 1.5) | (np.abs(cols - LEFT) < 1.5))
    lo = cols[near, None] - 0.5 + np.arange(N)[None, :] / N
    share = integral(lo, lo + 1.0 / N) / N  # (M, n) per column of cells
    rr, cc = np.repeat(band, near.size), np.tile(near, band.size)
    w = np.repeat(np.tile(share, (band.size, 1))[:, None, :], N, axis=1)
    return canvas, (rr, cc, w), np.array([4 * HALF])


@pytest.mark.parametrize("edge", [20.0, 20.25, 19.5])
@pytest.mark.parametrize("slope", [0.0, 0.05])
@pytest.mark.parametrize("along_v", [False, True])
def test_a_sharp_edge_on_a_shaded_disk_is_blurred_exactly(edge, slope, along_v):
    """A step at a cell boundary, on a flat or a sloped band: the steps' pixels cell by cell and the rest as pixel-sized
    cells, linear with their neighbours' slope (eq. 6′), give the exact pixel integral of the blurred radiance, within
    the kernel's truncation (1e-7) when flat and 3e-4 of the step at a slope of 0.05 px⁻¹ (a sub-cell held constant
    misplaces its centroid by g h²/12); the sampled
    Gaussian on the pixel values errs by ≈ 5 %, and without the steps' cells the edge alone errs by ≈ 1 %; pixel cells
    held constant next to the cells would misplace a slope's centroid by g/12 px."""
    canvas, cells, rows = _scene(edge, slope)
    exact = np.array([_exact(n, edge, slope) for n in range(canvas.shape[1])])
    if along_v:  # the same scene transposed: the slope and the cells along the other axis
        rr, cc, w = cells
        out = blur(np.ascontiguousarray(canvas.T), SIGMA, HALF, (cc, rr, np.ascontiguousarray(w.transpose(0, 2, 1)))).T[rows]
        assert np.abs(out - exact).max() < (1e-7 if slope == 0 else 3e-4)
        return
    out = blur(canvas, SIGMA, HALF, cells)[rows]
    assert np.abs(out - exact).max() < (1e-7 if slope == 0 else 3e-4)
    k = 2 * HALF + 1
    sampled = cv2.GaussianBlur(canvas, (k, k), sigmaX=SIGMA, sigmaY=SIGMA, borderType=cv2.BORDER_CONSTANT)[rows]
    assert np.abs(sampled - exact).max() > 0.02
    if edge != 19.5:  # an edge on a pixel boundary is a pixel-constant step
        right = slice(int(LEFT) + HALF + 2, None)  # clear of the other end
        assert np.abs(blur(canvas, SIGMA, HALF)[rows] - exact)[:, right].max() > 2e-3
    if slope:
        pixel_k = cell_weights(SIGMA, HALF, 1)[:, 0]
        constant = cv2.sepFilter2D(canvas, -1, pixel_k, pixel_k, borderType=cv2.BORDER_CONSTANT)
        rr, cc, w = cells
        n = w.shape[1]
        sub = cell_weights(SIGMA, HALF, n)
        excess = np.einsum("da,mab,eb->mde", sub, (w - w.sum(axis=(1, 2), keepdims=True) / n**2) * n**2, sub)
        offsets = np.arange(-HALF, HALF + 1)
        for (r, c), patch in zip(zip(rr, cc), excess):
            constant[np.ix_(r + offsets, c + offsets)] += patch
        assert np.abs(constant[rows] - exact).max() > 5.0 * np.abs(out - exact).max()


def test_the_cells_weights_sum_to_their_pixels_and_conserve_flux():
    pixel = cell_weights(SIGMA, HALF, 1)[:, 0]
    sub = cell_weights(SIGMA, HALF, N)
    np.testing.assert_allclose(sub.sum(axis=1), pixel, atol=1e-15)
    assert pixel.sum() == pytest.approx(1.0, abs=1e-15) and np.allclose(pixel, pixel[::-1])
    canvas, cells, _ = _scene(20.25, slope=0.0)
    assert blur(canvas, SIGMA, HALF, cells).sum() == pytest.approx(canvas.sum(), rel=1e-12)


def test_a_pixel_cells_slope_never_takes_it_below_zero():
    """The limited slopes keep every pixel cell's linear radiance P ± g/2 ≥ 0 along each axis, and its corners
    P ± g_u/2 ± g_v/2 too, on non-negative images with zeros (sky, night side) and excluded limb pixels; so the
    blurred image is non-negative."""
    from opnav.sim.psf import slopes

    rng = np.random.default_rng(4)
    canvas = np.where(rng.random((60, 60)) < 0.3, 0.0, rng.exponential(100.0, (60, 60)))
    whole = rng.random((60, 60)) > 0.2
    gu, gv = slopes(canvas, whole)
    assert np.any(gu != 0) and np.any(gv != 0)
    for su in (-0.5, 0.5):
        assert np.all(canvas + su * gu >= -1e-12) and np.all(canvas + su * gv >= -1e-12)
        for sv in (-0.5, 0.5):
            assert np.all(canvas + su * gu + sv * gv >= -1e-9)
    ramp = np.tile(np.arange(10.0), (5, 1))
    np.testing.assert_allclose(slopes(ramp, np.ones(ramp.shape, bool))[0][:, 1:-1], 1.0)
