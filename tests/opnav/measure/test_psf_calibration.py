"""The sequence PSF: the weighted median of per-frame solves."""

import numpy as np
import pytest

from opnav.measure.psf_calibration import combine_psf


def test_the_weighted_median_follows_the_weights_not_the_order():
    # a small disk's low solve (few points) does not outweigh two large disks
    cal = combine_psf([0, 1, 2], [0.91, 1.02, 0.99], [60, 400, 300])
    assert cal.sigma_px == 1.02
    assert combine_psf([2, 1, 0], [0.99, 1.02, 0.91], [300, 400, 60]).sigma_px == 1.02
    assert cal.frames == (0, 1, 2) and cal.per_frame_px == (0.91, 1.02, 0.99) and cal.points == (60, 400, 300)


@pytest.mark.parametrize("sigma, points, expected", [
    ([0.8], [10], 0.8),                        # one frame: its own solve
    ([0.7, 0.8, 0.9], [1, 1, 1], 0.8),         # equal weights: the median
    ([0.7, 0.8, 0.9], [1, 1, 5], 0.9),         # most of the weight on one solve
    ([0.7, 0.9], [1, 1], 0.7),                 # a tie: the lower (half the weight reached)
    ([0.7, 0.8, 5.0], [100, 100, 100], 0.8),   # one wild solve moves nothing
])
def test_weighted_median_values(sigma, points, expected):
    assert combine_psf(list(range(len(sigma))), sigma, points).sigma_px == expected


def test_the_weighted_median_is_np_median_for_equal_weights_of_an_odd_count():
    rng = np.random.default_rng(3)
    s = rng.uniform(0.5, 1.5, 9)
    assert combine_psf(list(range(9)), s, [7] * 9).sigma_px == np.median(s)


@pytest.mark.parametrize("frames, sigma, points, message", [
    ([], [], [], "one σ and one point count per frame"),
    ([0, 1], [0.8], [10], "one σ and one point count per frame"),
    ([0], [float("nan")], [10], "finite and > 0"),
    ([0], [0.0], [10], "finite and > 0"),
    ([0], [0.8], [0], "point count must be >= 1"),
])
def test_bad_input_is_refused_with_the_reason(frames, sigma, points, message):
    with pytest.raises(ValueError, match=message):
        combine_psf(frames, sigma, points)
