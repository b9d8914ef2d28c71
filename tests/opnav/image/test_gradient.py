"""Prewitt (eq. 5–9) and non-maximum suppression on analytic images."""

import numpy as np
from scipy.special import ndtr

from opnav.image.gradient import edge_candidates, prewitt


def test_prewitt_on_a_ramp_is_six_times_the_slope():
    yy, xx = np.mgrid[0:20, 0:30].astype(float)
    fh, fv = prewitt(2.0 * xx - 0.5 * yy)
    np.testing.assert_allclose(fh[1:-1, 1:-1], 6 * 2.0)  # eq. 5: 3 rows × (f(x+1) − f(x−1))
    np.testing.assert_allclose(fv[1:-1, 1:-1], 6 * -0.5)  # eq. 6


def test_nms_thins_a_blurred_edge_to_one_pixel_per_row():
    yy, xx = np.mgrid[0:40, 0:40].astype(float)
    edge_u = 18.3 + 0.2 * yy  # slanted edge, bright on the left
    img = 1000.0 * ndtr((edge_u - xx) / 1.0) + 10.0
    cand, _, _ = edge_candidates(img, noise_dn=1.0)
    inner = (cand.uv_px[:, 1] > 2) & (cand.uv_px[:, 1] < 37)
    rows, counts = np.unique(cand.uv_px[inner, 1], return_counts=True)
    assert rows.size == 34
    # one pixel per row, two only where the edge passes midway between two pixels (a tie)
    frac = np.mod(18.3 + 0.2 * rows, 1.0)
    assert np.all(counts[np.abs(frac - 0.5) > 0.15] == 1) and counts.max() <= 2
    u = cand.uv_px[inner, 0]
    assert np.all(np.abs(u - (18.3 + 0.2 * cand.uv_px[inner, 1])) <= 0.5 + 1e-9)
    # eq. 8: the gradient points dark → bright, i.e. towards −u (and slightly +v... along the normal)
    normal = np.array([-1.0, 0.2]) / np.hypot(1.0, 0.2)
    d = np.c_[np.cos(cand.direction_rad[inner]), np.sin(cand.direction_rad[inner])]
    assert np.all(d @ normal > 0.99)


def test_threshold_keeps_noise_out():
    rng = np.random.default_rng(0)
    img = 100.0 + rng.normal(0, 2.0, (64, 64))
    cand, _, _ = edge_candidates(img, noise_dn=2.0)
    assert cand.uv_px.shape[0] < 5


def test_bilinear_of_any_dtype_or_layout_equals_the_float64_copy():
    from opnav.image.gradient import bilinear

    rng = np.random.default_rng(9)
    img = rng.integers(0, 4000, (40, 50)).astype(np.uint16)
    u, v = rng.uniform(-2, 52, 500), rng.uniform(-2, 42, 500)  # some outside: clamped
    want = bilinear(img.astype(np.float64), u, v)
    uu, vv = np.clip(u, 0, 49 - 1e-6), np.clip(v, 0, 39 - 1e-6)
    u0, v0 = np.floor(uu).astype(int), np.floor(vv).astype(int)
    f = img.astype(np.float64)
    direct = (f[v0, u0] * (1 - (uu - u0)) * (1 - (vv - v0)) + f[v0, u0 + 1] * (uu - u0) * (1 - (vv - v0))
              + f[v0 + 1, u0] * (1 - (uu - u0)) * (vv - v0) + f[v0 + 1, u0 + 1] * (uu - u0) * (vv - v0))
    np.testing.assert_allclose(want, direct, rtol=1e-12)
    for variant in (img, img.astype(np.float32), np.asfortranarray(img), img.astype(np.float64)[:, :]):
        got = bilinear(variant, u, v)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, want)
    big = np.zeros((60, 70), dtype=np.uint16)
    big[5:45, 7:57] = img
    np.testing.assert_array_equal(bilinear(big[5:45, 7:57], u, v), want)  # a non-contiguous view




def test_edge_magnitude_is_the_float32_ieee_formula():
    """M = √(F_h² + F_v²) in IEEE float32 operations, so the same in every run (cv2.magnitude's SIMD path
    differs by 1 ULP on ~10 % of the pixels depending on the output buffer's alignment)."""
    rng = np.random.default_rng(13)
    yy, xx = np.mgrid[0:200, 0:240]
    img = np.round(100.0 + 2000.0 * ((xx - 120.3) ** 2 + (yy - 101.7) ** 2 < 70.0**2) + rng.normal(0, 3.0, (200, 240)))
    cand, fh, fv = edge_candidates(img, noise_dn=3.0)
    u, v = cand.uv_px[:, 0].astype(int), cand.uv_px[:, 1].astype(int)
    want = np.sqrt(fh * fh + fv * fv)[v, u]
    assert cand.uv_px.shape[0] > 100
    np.testing.assert_array_equal(cand.magnitude, want.astype(np.float64))
