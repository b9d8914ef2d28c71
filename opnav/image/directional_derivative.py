"""Second-order directional derivative (SDD) of Zhang et al. 2019 (§III-B-1, eq. 8–10).

With the Hessian entries I_xx, I_yy, I_xy of the ring-filtered image, the second derivative along
the direction θ is (eq. 8; the OCR drops the minus of the cos 2θ term)

    d²I/dθ² = ½(I_xx + I_yy) + ½(I_xx − I_yy) cos 2θ + I_xy sin 2θ,

whose extremes over θ are the Hessian eigenvalues (eq. 9–10)

    SDD_max/min = ½(I_xx + I_yy) ± ½ √((I_xx − I_yy)² + 4 I_xy²).

A point-like peak (star, noise spike) has SDD_max < 0: every direction curves down (rule a).
A line-like structure (the response on either side of an edge, texture ridges) has one SDD
near 0 (along the line) and one large.  The derivatives are the 3-point central second
differences (x = u = column, y = v = row).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

_DXX = np.array([[1.0, -2.0, 1.0]])
_DXY = np.array([[0.25, 0.0, -0.25], [0.0, 0.0, 0.0], [-0.25, 0.0, 0.25]])


def hessian(image: F64) -> tuple[F64, F64, F64]:
    """(I_xx, I_yy, I_xy) of a 2-D array by central second differences (borders replicated)."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"hessian: image must be 2-D, got shape {img.shape}")
    b = cv2.BORDER_REPLICATE
    ixx = cv2.filter2D(img, cv2.CV_64F, _DXX, borderType=b)
    iyy = cv2.filter2D(img, cv2.CV_64F, _DXX.T, borderType=b)
    ixy = cv2.filter2D(img, cv2.CV_64F, _DXY, borderType=b)
    return ixx, iyy, ixy


def sdd(ixx: F64, iyy: F64, ixy: F64, theta_rad: F64) -> F64:
    """Second derivative along the direction θ (from +u toward +v), eq. 8."""
    return 0.5 * (ixx + iyy) + 0.5 * (ixx - iyy) * np.cos(2 * theta_rad) + ixy * np.sin(2 * theta_rad)


def sdd_extrema(ixx: F64, iyy: F64, ixy: F64) -> tuple[F64, F64]:
    """(SDD_max, SDD_min) over all directions, eq. 9–10 (the Hessian eigenvalues)."""
    mean = 0.5 * (ixx + iyy)
    rad = 0.5 * np.sqrt((ixx - iyy) ** 2 + 4.0 * ixy**2)
    return mean + rad, mean - rad


def sdd_extrema_in(image: F64, mask: NDArray[np.bool_]) -> tuple[F64, F64]:
    """(SDD_max, SDD_min) of :func:`sdd_extrema` ∘ :func:`hessian` where ``mask`` is set, 0 elsewhere.

    Only the masked pixels are computed (a limb band instead of the whole block); their values are
    bitwise those of the full-image pair: the same taps summed in ``cv2.filter2D``'s order (kernel
    rows, then columns), on the image with its border replicated when the mask touches the border.
    """
    img = np.asarray(image, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if img.ndim != 2 or mask.shape != img.shape:
        raise ValueError(f"sdd_extrema_in: image must be 2-D and mask of its shape, got {img.shape} and {mask.shape}")
    h, w = img.shape
    i = np.flatnonzero(mask)
    src, row, j = img.ravel(), w, i
    if mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any():
        src, row = cv2.copyMakeBorder(img, 1, 1, 1, 1, cv2.BORDER_REPLICATE).ravel(), w + 2
        j = i + 2 * (i // w) + row + 1  # the same pixels in the padded image

    def at(dv: int, du: int) -> F64:
        return src.take(j + (dv * row + du))

    c = src.take(j)
    ixx = (at(0, -1) + -2.0 * c) + at(0, 1)
    iyy = (at(-1, 0) + -2.0 * c) + at(1, 0)
    ixy = ((0.25 * at(-1, -1) + -0.25 * at(-1, 1)) + -0.25 * at(1, -1)) + 0.25 * at(1, 1)
    smax, smin = np.zeros(h * w), np.zeros(h * w)
    smax[i], smin[i] = sdd_extrema(ixx, iyy, ixy)
    return smax.reshape(h, w), smin.reshape(h, w)


def hessian_at(image: F64, u: NDArray[np.intp], v: NDArray[np.intp]) -> tuple[F64, F64, F64]:
    """(I_xx, I_yy, I_xy) of :func:`hessian` at interior integer pixels (u, v) only (no full-image pass), float64."""
    img = np.asarray(image)

    def at(dv: int, du: int) -> F64:
        return img[v + dv, u + du].astype(np.float64)

    c = at(0, 0)
    ixx = at(0, 1) - 2.0 * c + at(0, -1)
    iyy = at(1, 0) - 2.0 * c + at(-1, 0)
    ixy = 0.25 * (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1))
    return ixx, iyy, ixy
