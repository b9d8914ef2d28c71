"""Square pixel patches around integer pixels, gathered in one vectorised index (no per-point loop)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def gather_patches(image: F64, uv_int: F64, size: int) -> tuple[F64, NDArray[np.bool_]]:
    """Patches (N, size, size) around integer pixels (float64 for an integer image, else its dtype);
    ``valid`` is False where a patch leaves the image."""
    h, w = image.shape
    c = size // 2
    u = uv_int[:, 0].astype(np.intp)
    v = uv_int[:, 1].astype(np.intp)
    valid = (u >= c) & (v >= c) & (u < w - c) & (v < h - c)
    off = np.arange(-c, c + 1)
    uu = np.clip(u[:, None, None] + off[None, None, :], 0, w - 1)
    vv = np.clip(v[:, None, None] + off[None, :, None], 0, h - 1)
    patches = image.ravel().take(vv * w + uu) if image.flags.c_contiguous else image[vv, uu]
    return (patches.astype(np.float64) if patches.dtype.kind in "ui" else patches), valid


__all__ = ["gather_patches"]
