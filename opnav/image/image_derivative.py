"""Image derivative by four-point central differences with one Richardson extrapolation
(Mortari, de Dilectis & Zanetti, *Position Estimation Using Image Derivative*, eq. 16–20).

Maths
-----
The four-point central difference of step h along an axis (eq. 16),

    g'_h(x) = (8 [I(x + h) − I(x − h)] − [I(x + 2h) − I(x − 2h)]) / (12 h),

has a truncation error c h⁴ f⁽⁵⁾ + O(h⁶).  Evaluating it once more with step 2h and eliminating
the h⁴ term (eq. 18–19) gives eq. 20,

    g' = g'_h + (g'_h − g'_2h) / (2⁴ − 1),

whose error is O(h⁶): exact (to rounding) on polynomials of degree ≤ 6 such as the paper's
six-hump camel-back test function (eq. 21).  The paper applies eq. 20 to the gradient magnitude
of eq. 17; here it is applied to each partial derivative, which is the same to leading order
(the magnitude's h⁴ error is linear in the components' errors) but keeps the whole operator a
single linear 9-tap kernel per axis (one ``cv2.filter2D`` call each), and the magnitude (eq. 17)
is taken afterwards.  Pixels closer than ``reach_px`` (4 px with the extrapolation, 2 without) to
the border have no complete stencil and get a zero derivative.

Pixel convention: (u, v) = (column, row); ``d_du`` is the derivative along +u (columns, the
paper's g'_c), ``d_dv`` along +v (rows, g'_r).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def four_point_kernel(step: int = 1) -> F64:
    """Correlation taps (4·step + 1,) of eq. 16 with step ``step`` pixels (h = 1 px)."""
    k = np.zeros(4 * step + 1)
    c = 2 * step
    k[c - 2 * step], k[c - step], k[c + step], k[c + 2 * step] = 1.0, -8.0, 8.0, -1.0
    return k / (12.0 * step)


def richardson_kernel() -> F64:
    """Taps (9,) of eq. 20 on eq. 16: (16 g'_h − g'_2h)/15, offsets −4 … +4 px."""
    k_h = np.zeros(9)
    k_h[2:7] = four_point_kernel(1)
    return (16.0 * k_h - four_point_kernel(2)) / 15.0  # eq. 19–20 with 2⁴ − 1 = 15


@dataclass(frozen=True)
class ImageGradient:
    """Partial derivatives and magnitude (H, W) of an image, DN per px (DN per unit of ``h`` when given).

    ``reach_px``: half-width of the stencil; the outer ``reach_px`` rows/columns are zero.
    ``noise_gain``: ‖kernel‖₂, the standard deviation of each partial derivative per unit of white
    pixel noise (σ_∂ = noise_gain · σ_n / h).
    """

    d_du: F64
    d_dv: F64
    magnitude: F64
    reach_px: int
    noise_gain: float


def image_gradient(image: ArrayLike, *, h: float = 1.0, richardson: bool = True) -> ImageGradient:
    """Gradient of an image by eq. 16 (four-point central differences), with eq. 20 when ``richardson``.

    Parameters
    ----------
    image : array_like (H, W), DN
        Samples I(v, u) on a regular grid of spacing ``h``; H, W ≥ 2·reach + 1.
    h : float
        Grid spacing (the pixel dimension; 1 for derivatives per pixel).
    richardson : bool
        One Richardson extrapolation (eq. 18–20), error O(h⁶); False: eq. 16 alone, O(h⁴).

    Returns
    -------
    ImageGradient (float64), eq. 17 magnitude included.

    Raises
    ------
    ValueError
        If the image is not 2-D, too small for the stencil, not finite, or h is not positive.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image_gradient: image must be 2-D, got shape {img.shape}")
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"image_gradient: h must be positive, got {h!r}")
    taps = richardson_kernel() if richardson else four_point_kernel(1)
    reach = taps.size // 2
    if min(img.shape) < 2 * reach + 1:
        raise ValueError(f"image_gradient: image {img.shape} is smaller than the {taps.size}-tap stencil")
    src = np.asarray(img, dtype=np.float64)  # no copy of a float64 image (filter2D only reads it)
    if not np.all(np.isfinite(src)):
        raise ValueError("image_gradient: image contains NaN or infinite values")
    kx = (taps / h)[None, :]
    du = cv2.filter2D(src, cv2.CV_64F, kx, borderType=cv2.BORDER_CONSTANT)  # eq. 16 along columns (g'_c)
    dv = cv2.filter2D(src, cv2.CV_64F, kx.T.copy(), borderType=cv2.BORDER_CONSTANT)  # along rows (g'_r)
    for d in (du, dv):
        d[:reach], d[-reach:], d[:, :reach], d[:, -reach:] = 0.0, 0.0, 0.0, 0.0
    mag = cv2.magnitude(du, dv)  # eq. 17
    return ImageGradient(d_du=du, d_dv=dv, magnitude=mag, reach_px=reach, noise_gain=float(np.linalg.norm(taps)))
