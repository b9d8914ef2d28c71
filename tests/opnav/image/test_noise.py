"""Background statistics: the counting path (quantised input) gives exactly the numbers of the general one."""

import cv2
import numpy as np
import pytest

from opnav.image.noise import _counted_median, _counted_percentile, _median, background_stats
from opnav.limb import ExtractionConfig
from opnav.limb.segmentation import segment


def _samples(rng):
    yield (rng.integers(-8, 40, 1001) * 0.25).astype(np.float32)  # odd count, ties, negative levels
    yield (rng.integers(0, 6, 1000) * 0.25).astype(np.float32)  # even count, few levels
    yield rng.integers(0, 3, 2).astype(np.float64)  # two values
    yield np.array([7.5], dtype=np.float32)  # one value
    yield rng.normal(size=999).astype(np.float32)  # not quantised: every value distinct
    yield rng.normal(size=1000)  # float64, even


def test_counted_median_and_percentile_equal_numpy():
    rng = np.random.default_rng(0)
    for _ in range(30):
        for x in _samples(rng):
            values, counts = np.unique(x, return_counts=True)
            m = _counted_median(values, counts)
            assert m == np.median(x) == _median(x) and m.dtype == np.median(x).dtype
            for q in (0, 10, 50, 90, 99.5, 100):
                p = _counted_percentile(values, counts, q)
                assert p == np.percentile(x, q) and p.dtype == np.percentile(x, q).dtype


def _scene(rng, shape, dtype, bias=100):
    img = bias + rng.poisson(20.0, shape)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    img = img + 900 * ((xx - 0.6 * shape[1]) ** 2 + (yy - 0.4 * shape[0]) ** 2 < (0.25 * shape[0]) ** 2)
    return img.astype(dtype)


def test_quantised_background_stats_equal_the_general_path():
    rng = np.random.default_rng(1)
    for shape in ((64, 64), (63, 81), (90, 50)):
        img = _scene(rng, shape, np.uint16)
        ref = background_stats(img.astype(np.float64))
        assert background_stats(img, quantum=1.0) == ref
        assert background_stats(img.astype(np.float64), quantum=1.0) == ref
        assert background_stats(img.astype(np.int16) - 150, quantum=1.0) == background_stats(img.astype(np.float64) - 150)
        means = (img.astype(np.float32) * np.float32(0.25))  # multiples of 1/4 in float32
        assert background_stats(means, quantum=0.25) == background_stats(means)
        # the sub-grid of max_samples applies to both paths alike
        assert background_stats(img, quantum=1.0, max_samples=500) == background_stats(img.astype(np.float64), max_samples=500)
    spread = (np.random.default_rng(5).integers(0, 100_000, (200, 200)) * 0.25).astype(np.float32)  # > 2¹⁶ levels
    assert background_stats(spread, quantum=0.25) == background_stats(spread)
    flat = np.full((10, 10), 7, dtype=np.uint16)
    assert background_stats(flat, quantum=1.0) == background_stats(flat.astype(np.float64)) == (7.0, 0.0, 7.0)
    wide = _scene(rng, (40, 40), np.int32) * 40_000  # levels too far apart to count: the general path
    assert background_stats(wide, quantum=1.0) == background_stats(wide.astype(np.float64))
    with pytest.raises(ValueError, match="power of two"):
        background_stats(flat, quantum=0.3)


@pytest.mark.parametrize("scale", [2, 4])
def test_area_means_of_integer_images_are_exact_multiples(scale):
    """The premise of the segmentation's quantum: OpenCV's area average of s×s 16-bit pixels (s a power of
    two, the image a multiple of s) is the exact block sum × 1/s² in float32."""
    img = np.random.default_rng(2).integers(0, 65536, (8 * scale, 12 * scale)).astype(np.uint16)
    small = cv2.resize(img.astype(np.float32), (12, 8), interpolation=cv2.INTER_AREA)
    sums = img.astype(np.int64).reshape(8, scale, 12, scale).sum(axis=(1, 3))
    np.testing.assert_array_equal(small, sums.astype(np.float32) * np.float32(1.0 / scale**2))


@pytest.mark.parametrize("shape,scale", [((128, 128), 2), ((128, 128), 4), ((127, 130), 2), ((96, 96), 1)])
def test_segment_integer_image_equals_its_float64_copy(shape, scale):
    img = _scene(np.random.default_rng(3), shape, np.uint16)
    cfg = ExtractionConfig(segmentation_scale=scale, min_area_px=20, opening_px=3)
    a, b = segment(img, cfg), segment(img.astype(np.float64), cfg)
    assert (a.threshold_dn, a.background_dn, a.noise_dn, a.bbox) == (b.threshold_dn, b.background_dn, b.noise_dn, b.bbox)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_array_equal(a.hull, b.hull)
