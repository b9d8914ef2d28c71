"""Patch gathering: flat-index gathers on contiguous arrays equal the 2-D index, borders clamped."""

import numpy as np

from opnav.image.patches import gather_patches


def test_gather_patches_equals_direct_indexing_for_any_layout_and_dtype():
    rng = np.random.default_rng(11)
    img = rng.integers(0, 4000, (30, 40)).astype(np.uint16)
    uv = np.stack([rng.integers(0, 40, 200), rng.integers(0, 30, 200)], axis=1).astype(np.float64)
    p, valid = gather_patches(img.astype(np.float64), uv, 5)
    for i, (u, v) in enumerate(uv.astype(int)):
        rows = np.clip(np.arange(v - 2, v + 3), 0, 29)
        cols = np.clip(np.arange(u - 2, u + 3), 0, 39)
        np.testing.assert_array_equal(p[i], img[np.ix_(rows, cols)])
        assert valid[i] == (2 <= u < 38 and 2 <= v < 28)
    for variant in (img, np.asfortranarray(img), np.pad(img, 3)[3:-3, 3:-3]):
        got, ok = gather_patches(variant, uv, 5)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, p)
        np.testing.assert_array_equal(ok, valid)
    assert gather_patches(img.astype(np.float32), uv, 3)[0].dtype == np.float32
