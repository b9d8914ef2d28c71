"""Robust background level, noise σ and bright level of an image (Otsu split, median and MAD)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def _median(x: NDArray) -> np.floating:
    """Exactly ``np.median`` of a 1-D array (same value and dtype) with one single-k partition: the
    (n/2 − 1)-th order statistic of an even count is the maximum of the lower part.  ``np.median``
    partitions at two k at once, which is ~6× slower on 2.5·10⁵ values."""
    n = x.size
    k = n // 2
    part = np.partition(x, k)
    if n % 2:
        return part[k]
    return np.mean(np.array([part[:k].max(), part[k]], dtype=x.dtype))


def _bins(x: NDArray, bins: int, lo: float, hi: float) -> tuple[NDArray[np.int32], NDArray]:
    """Bin numbers and edges of ``np.histogram(x, bins, range=(lo, hi))`` for data within [lo, hi], lo < hi.

    numpy's own equal-bin rule (scaled offset, then a one-ULP correction against the edges, the last
    bin closed) with 32-bit indices and ``np.take`` gathers; numpy's 64-bit float → int cast is most
    of its time.
    """
    edges = np.linspace(lo, hi, bins + 1, endpoint=True, dtype=np.result_type(lo, hi, x))
    idx = ((x - lo) / (hi - lo) * bins).astype(np.int32)
    np.minimum(idx, bins - 1, out=idx)  # x = hi lands on bins exactly (never above): the closed last bin
    idx[x < np.take(edges, idx, mode="wrap")] -= 1  # indices are in range: "wrap" only skips the check
    idx[(x >= np.take(edges[1:], idx, mode="wrap")) & (idx != bins - 1)] += 1
    return idx, edges


def _histogram(x: NDArray, bins: int, lo: float, hi: float) -> tuple[NDArray[np.intp], NDArray]:
    """``np.histogram(x, bins, range=(lo, hi))`` of a 1-D or 2-D array with data within [lo, hi], lo < hi:
    same counts, same edges (:func:`_bins`, then an OpenCV count of the integer bin numbers)."""
    idx, edges = _bins(x, bins, lo, hi)
    counts = cv2.calcHist([idx.astype(np.uint16)], [0], None, [bins], [0, bins])
    return counts.ravel().astype(np.intp), edges


def _otsu_split(hist: NDArray, edges: NDArray):
    """Otsu's threshold (a bin centre) of a histogram with its edges."""
    p = hist.astype(np.float64) / hist.sum()
    centers = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    mu = np.cumsum(p * centers)
    with np.errstate(invalid="ignore", divide="ignore"):
        between = (mu[-1] * w0 - mu) ** 2 / (w0 * (1.0 - w0))
    return centers[int(np.nanargmax(between[:-1]))]


def _order_statistic(values: NDArray, counts: NDArray[np.intp], k) -> NDArray:
    """The k-th smallest (0-based) of the multiset of sorted distinct ``values`` with ``counts``."""
    return values[np.searchsorted(np.cumsum(counts), k, side="right")]


def _counted_median(values: NDArray, counts: NDArray[np.intp]) -> np.floating:
    """:func:`_median` of the multiset of sorted distinct ``values`` with ``counts`` (same value, same dtype)."""
    n = int(counts.sum())
    k = n // 2
    upper = _order_statistic(values, counts, k)
    if n % 2:
        return upper
    return np.mean(np.array([_order_statistic(values, counts, k - 1), upper], dtype=values.dtype))


def _counted_percentile(values: NDArray, counts: NDArray[np.intp], q: float) -> np.floating:
    """``np.percentile(x, q)`` (method "linear") of the multiset of sorted distinct ``values`` with
    ``counts``: numpy's virtual index, neighbours and two-sided interpolation, term by term."""
    n = int(counts.sum())
    qf = np.true_divide(q, 100)
    virtual = (n - 1) * qf  # numpy's virtual index of the linear method
    if virtual >= n - 1:  # numpy then interpolates the maximum with itself
        return values[-1]
    if virtual < 0:
        return values[0]
    below = np.floor(virtual)
    gamma = float(virtual - below)
    a = _order_statistic(values, counts, int(below))
    b = _order_statistic(values, counts, int(below) + 1)
    diff = b - a
    return b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma


_CV_DTYPES = tuple(np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.float32, np.float64))


def _level_counts(image: NDArray, quantum: float) -> tuple[NDArray[np.intp], NDArray[np.intp]] | None:
    """The distinct levels k (sorted, integers: image = k · quantum) and their counts; None when they span
    too wide a range to count.  Up to 2¹⁶ levels below 2²⁴ in size (exact in float32): one OpenCV pass
    to 16-bit keys and ``cv2.calcHist``; else ``np.bincount`` of 64-bit keys."""
    lo, hi = cv2.minMaxLoc(image)[:2] if image.dtype in _CV_DTYPES else (image.min(), image.max())
    k0, k1 = int(lo / quantum), int(hi / quantum)  # exact: quantum is a power of two
    n = k1 - k0 + 1
    if n <= 1 << 16 and max(abs(k0), abs(k1)) < 1 << 24 and image.dtype in _CV_DTYPES:
        keys = cv2.addWeighted(image, 1.0 / quantum, image, 0.0, -k0, dtype=cv2.CV_16U)
        counts = cv2.calcHist([keys], [0], None, [n], [0, n]).ravel().astype(np.intp)
    elif n <= max(4 * image.size, 1 << 16):
        keys = (image * (1.0 / quantum) if image.dtype.kind == "f" else image).astype(np.intp)
        keys -= k0
        counts = np.bincount(keys.ravel(), minlength=n)
    else:
        return None
    level = np.flatnonzero(counts)
    return level + k0, counts[level]


def _quantised_stats(image: NDArray, quantum: float) -> tuple[float, float, float] | None:
    """:func:`background_stats` of an array of integer multiples of ``quantum`` (a power of two) from one
    count of its integer levels; None when the levels span too wide a range to count."""
    levels = _level_counts(np.ascontiguousarray(image), quantum)
    if levels is None:
        return None
    keys, counts = levels
    if image.dtype.kind == "f":  # the values exactly as they are in the array
        values = keys.astype(image.dtype) * image.dtype.type(quantum)
    else:  # integer input: the general path computes in float64
        values = keys.astype(np.float64)
    lo, hi = float(values[0]), float(values[-1])
    if hi <= lo:
        return lo, 0.0, hi
    idx, edges = _bins(values, 1024, lo, hi)
    split = _otsu_split(np.bincount(idx, weights=counts, minlength=1024), edges)
    dark = values <= split
    bg = float(_counted_median(values[dark], counts[dark]))
    dev = np.abs(values[dark] - bg)
    order = np.argsort(dev, kind="stable")
    sigma = float(1.4826 * _counted_median(dev[order], counts[dark][order]))
    bright_level = float(_counted_percentile(values[~dark], counts[~dark], 90)) if (~dark).any() else hi
    return bg, sigma, bright_level


def background_stats(image: F64, *, max_samples: int = 1 << 18, quantum: float | None = None) -> tuple[float, float, float]:
    """Background level, background noise σ and bright level of an image (DN).

    Otsu's split on a 1024-bin histogram separates background from body; the background is the
    median of the dark class, σ = 1.4826·MAD of it, the bright level the 90th percentile of the
    bright class.  Statistics use a regular sub-grid of at most ``max_samples`` pixels (stride
    ⌈√(HW/max_samples)⌉ per axis), which keeps this stage ~10 ms on 2048² images.

    ``quantum``: the values are known to be integer multiples of this power of two (integer DN: 1;
    the mean of s×s integer pixels, s a power of two: 1/s²); then the same numbers come from one
    count of the integer levels (``np.bincount``) instead of a histogram, partitions and a percentile.
    """
    stride = max(1, int(np.ceil(np.sqrt(image.size / max_samples))))
    image = image[::stride, ::stride]
    if quantum is not None:
        if not (quantum > 0 and np.frexp(quantum)[0] == 0.5):
            raise ValueError(f"quantum must be a positive power of two, got {quantum!r}")
        stats = _quantised_stats(image, quantum)
        if stats is not None:
            return stats
    lo, hi = float(image.min()), float(image.max())
    if hi <= lo:
        return lo, 0.0, hi
    split = _otsu_split(*_histogram(image, 1024, lo, hi))
    dark = image[image <= split]
    bright = image[image > split]
    bg = float(_median(dark))
    sigma = float(1.4826 * _median(np.abs(dark - bg)))
    bright_level = float(np.percentile(bright, 90)) if bright.size else hi
    return bg, sigma, bright_level


__all__ = ["background_stats"]
