"""The saturation level: detected from a plateau on the body (ADC clip and full-well clip with read noise), absent on
unsaturated bodies, and the threshold of eq. S1."""

import numpy as np
import pytest
from saturation_fixtures import GAIN, LEVEL_DN, image, saturated_scene

from opnav.image.saturation import detect_saturation, near_saturation, saturation_of, saturation_threshold
from opnav.limb.segmentation import segment
from opnav.limb.types import ExtractionConfig


def _body_pixels(img):
    seg = segment(img, ExtractionConfig())
    return img[seg.mask], seg.noise_dn


@pytest.mark.parametrize("phase", [0.0, 60.0])
@pytest.mark.parametrize("over", [1.5, 4.0])
def test_a_full_well_clip_is_found_at_its_level_through_the_read_noise(phase, over):
    pixels, noise = _body_pixels(image(saturated_scene(phase, over)))
    assert pixels.max() > LEVEL_DN + 2  # the read noise scatters the clipped pixels: no single top value
    assert abs(detect_saturation(pixels, noise_dn=noise, integer_dn=True) - LEVEL_DN) <= 1.0


def test_an_adc_clip_is_found_at_the_top_code():
    sc = saturated_scene(0.0, 4.0, gain=2.0)  # full well 15,100 DN: the 12-bit ADC clips first, at exactly 4095
    pixels, noise = _body_pixels(image(sc))
    assert detect_saturation(pixels, noise_dn=noise, integer_dn=True) == 4095.0


@pytest.mark.parametrize("phase, over", [(0.0, 0.6), (60.0, 0.9), (0.0, 0.9)])
def test_an_unsaturated_body_has_no_plateau(phase, over):
    pixels, noise = _body_pixels(image(saturated_scene(phase, over)))
    assert detect_saturation(pixels, noise_dn=noise, integer_dn=True) is None


def test_a_given_level_and_the_threshold_take_the_read_noise_below_it():
    img = image(saturated_scene(0.0, 4.0))
    seg = segment(img, ExtractionConfig())
    (u0, v0, u1, v1), noise = seg.bbox, seg.noise_dn
    given = saturation_of(img, (slice(v0, v1), slice(u0, u1)), seg.mask, level_dn=LEVEL_DN, noise_dn=noise, integer_dn=True)
    found = saturation_of(img, (slice(v0, v1), slice(u0, u1)), seg.mask, level_dn=None, noise_dn=noise, integer_dn=True)
    assert (given.source, found.source) == ("given", "detected")
    assert given.threshold_dn == pytest.approx(LEVEL_DN - 4.0 * noise)
    clipped = img[v0:v1, u0:u1][seg.mask[v0:v1, u0:u1]]
    # nearly every body pixel is clipped at 4×; the threshold catches the clipped ones whose read noise put them below L
    assert given.n_pixels >= 0.99 * np.count_nonzero(np.abs(clipped.astype(float) - LEVEL_DN) <= 3.0 * 10.0 / GAIN)
    assert saturation_threshold(4095.0, 0.0, integer_dn=True) == 4094.5 and saturation_threshold(1.0, 0.0, integer_dn=False) == 1.0
    assert saturation_of(img, None, None, level_dn=None, noise_dn=noise, integer_dn=True).source == "detected"


def test_near_saturation_grows_the_saturated_pixels():
    block = np.zeros((9, 9))
    block[4, 4] = 10.0
    near = near_saturation(block, 10.0, grow_px=2)
    assert near.sum() == 25 and near[2:7, 2:7].all()
    assert not near_saturation(block, 11.0).any()
