"""Segmentation (§3) beyond the paper: stars, hot pixels, several blobs, border cuts, blank images."""

import numpy as np

from opnav.failure import FailureCode
from opnav.limb import ExpectedBody, ExtractionConfig
from opnav.limb.segmentation import segment


def disk(shape, c, r, level=1000.0):
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    return level * ((xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= r * r)


def base(shape=(200, 240), seed=0):
    return 100.0 + np.random.default_rng(seed).normal(0, 3.0, shape)


def test_stars_and_hot_pixels_are_removed():
    img = base() + disk((200, 240), (120, 90), 40)
    rng = np.random.default_rng(1)
    for u, v in rng.integers(5, 190, (30, 2)):
        if (u - 120) ** 2 + (v - 90) ** 2 > 60**2:
            img[v : v + 2, u : u + 2] += 3000.0  # stars 2×2 px
    img[rng.integers(0, 200, 50), rng.integers(0, 240, 50)] = 4000.0  # hot pixels
    seg = segment(img, ExtractionConfig())
    assert seg.n_blobs == 1
    np.testing.assert_allclose(seg.blob_centroid_px, (120, 90), atol=0.5)
    assert abs(seg.blob_area_px - np.pi * 40**2) < 0.03 * np.pi * 40**2
    u0, v0, u1, v1 = seg.bbox
    assert u0 <= 80 and u1 >= 161 and v0 <= 50 and v1 >= 131
    assert not seg.touches_border
    assert 100 + 6 * 3 < seg.threshold_dn < 1100 and abs(seg.noise_dn - 3.0) < 0.5


def test_expected_position_and_size_pick_the_target():
    img = base() + disk((200, 240), (60, 60), 30) + disk((200, 240), (180, 140), 15)
    assert np.allclose(segment(img, ExtractionConfig()).blob_centroid_px, (60, 60), atol=0.5)  # largest
    seg = segment(img, ExtractionConfig(), expected=ExpectedBody(center_px=np.array([170.0, 150.0]), radius_px=15.0))
    np.testing.assert_allclose(seg.blob_centroid_px, (180, 140), atol=0.5)
    assert seg.n_blobs == 2


def test_border_cut_body_is_flagged_and_hull_covers_dark_notches():
    img = base() + disk((200, 240), (230, 100), 50)
    seg = segment(img, ExtractionConfig())
    assert seg.touches_border and seg.bbox[2] == 240
    img = base() + disk((200, 240), (120, 100), 50)
    img[95:105, 60:90] = 100.0  # a dark notch reaching in from the limb
    seg = segment(img, ExtractionConfig())
    assert not seg.mask[100, 80] and seg.hull[100, 80]


def test_blank_and_large_bodies_are_failures_not_exceptions():
    assert segment(base(), ExtractionConfig()).code is FailureCode.NO_BODY
    assert segment(np.full((100, 100), 7.0), ExtractionConfig()).code is FailureCode.NO_BODY
    img = base((100, 100)) + disk((100, 100), (50, 50), 200)
    img[0, 0] = 100.0
    assert segment(img, ExtractionConfig()).code in (FailureCode.BODY_EXCEEDS_IMAGE, FailureCode.NO_BODY)


def test_downsampled_search_matches_full_resolution():
    img = base((1024, 1024)) + disk((1024, 1024), (400.0, 610.0), 120)
    a = segment(img, ExtractionConfig(segmentation_scale=1))
    b = segment(img, ExtractionConfig())
    assert b.scale == 2
    np.testing.assert_allclose(a.blob_centroid_px, b.blob_centroid_px, atol=1.0)
    assert np.mean(a.mask != b.mask) < 0.002


def test_fast_histogram_and_median_equal_numpy():
    from opnav.image.noise import _histogram, _median

    rng = np.random.default_rng(3)
    cases = [
        rng.integers(0, 1025, 70001).astype(np.float32),  # integers on the bin edges of [0, 1024]
        (np.round((100 + 3 * rng.standard_normal(65536)) * 4) / 4).astype(np.float32),  # ties, 2×2 means of DN
        rng.uniform(-5.0, 7.0, 40000),  # float64
        np.r_[100 + 3 * rng.standard_normal(9999), 4000.0].astype(np.float32),  # odd count, one far value
    ]
    for x in cases:
        lo, hi = float(x.min()), float(x.max())
        counts, edges = _histogram(x, 1024, lo, hi)
        want, want_edges = np.histogram(x, bins=1024, range=(lo, hi))
        np.testing.assert_array_equal(counts, want)
        np.testing.assert_array_equal(edges, want_edges)
        assert edges.dtype == want_edges.dtype
        for y in (x, x[1:], np.abs(x - np.float32(101.3))):
            m = _median(y)
            assert m == np.median(y) and m.dtype == np.median(y).dtype


def test_fill_holes_equals_scipy():
    from scipy.ndimage import binary_fill_holes

    from opnav.limb.segmentation import _fill_holes

    rng = np.random.default_rng(4)
    for _ in range(20):
        blob = rng.random((int(rng.integers(3, 40)), int(rng.integers(3, 40)))) < rng.uniform(0.3, 0.8)
        np.testing.assert_array_equal(_fill_holes(blob), binary_fill_holes(blob))
    ring = np.ones((5, 5), dtype=bool)
    ring[2, 2] = False  # one hole; a notch open to the array edge is not a hole
    ring[0, 2] = ring[1, 2] = False
    ring[3, 3] = False
    assert _fill_holes(ring)[3, 3] and not _fill_holes(ring)[1, 2]


def test_components_on_the_bounding_box_equal_the_whole_array():
    import cv2

    from opnav.limb.segmentation import _components

    rng = np.random.default_rng(6)
    for i in range(60):
        h, w = (int(v) for v in rng.integers(5, 90, 2))
        binary = np.zeros((h, w), dtype=np.uint8)
        y, x = int(rng.integers(0, h)), int(rng.integers(0, w))
        binary[y:y + int(rng.integers(1, h)), x:x + int(rng.integers(1, w))] = rng.random() < 0.5  # a box or nothing
        binary |= (rng.random((h, w)) < rng.uniform(0.0, 0.2)) & (rng.random() < 0.8)  # specks, several blobs
        n, want_labels, want_stats, want_centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
        labels, (ly, lx), stats, centroids = _components(binary)
        np.testing.assert_array_equal(labels, want_labels[ly:ly + labels.shape[0], lx:lx + labels.shape[1]])
        assert (want_labels[binary > 0] > 0).all() and stats.shape[0] == n
        np.testing.assert_array_equal(stats[1:], want_stats[1:])
        np.testing.assert_array_equal(centroids[1:], want_centroids[1:])
