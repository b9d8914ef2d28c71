"""Limb points that see saturated pixels: flagged exactly where their operator window holds one, counted in the result,
and with ``saturated_points="drop"`` left out of the fit when enough others remain."""

import numpy as np
import pytest
from saturation_fixtures import LEVEL_DN, image, saturated_scene

from opnav.limb import ExtractionConfig, extract
from opnav.limb.saturated_points import window_half_px


def _extract(sc, img, **knobs):
    return extract(img, sc.camera, ExtractionConfig(**knobs), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                   R_cam_from_body=sc.R_cam_from_body)


@pytest.mark.parametrize("method", ["du", "zhang"])
def test_the_points_of_a_clipped_limb_are_flagged_where_their_window_holds_a_saturated_pixel(method):
    sc = saturated_scene(60.0, 1.5)
    img = image(sc)
    res = _extract(sc, img, method=method)
    sat, pts = res.saturation, res.limb_points
    assert res and sat.source == "detected" and abs(sat.level_dn - LEVEL_DN) <= 1.0
    h = window_half_px(ExtractionConfig(method=method))
    ij = np.rint(pts.uv_px).astype(int)
    brute = np.array([(img[v - h:v + h + 1, u - h:u + h + 1] >= sat.threshold_dn).any() for u, v in ij])
    assert np.array_equal(pts.saturated, brute)
    assert sat.n_points == brute.sum() and 0.5 * len(brute) < brute.sum() < len(brute)  # the cusps stay below the level
    assert sat.n_pixels > 500 and sat.n_dropped == 0


def test_an_unsaturated_limb_has_no_flag_and_a_given_level_is_used_as_given():
    sc = saturated_scene(60.0, 0.6)
    img = image(sc)
    res = _extract(sc, img)
    assert res.saturation.source == "none" and res.saturation.level_dn is None and not res.limb_points.saturated.any()
    given = _extract(sc, img, saturation_dn=float(img.max()) - 200.0)  # a level the body reaches: flagged as told
    assert given.saturation.source == "given" and given.saturation.n_points > 0
    assert _extract(sc, img, saturated_points="ignore").saturation is None


def test_drop_leaves_the_saturated_points_out_when_enough_others_remain():
    sc = saturated_scene(60.0, 1.2)
    img = image(sc)
    kept, dropped = _extract(sc, img), _extract(sc, img, saturated_points="drop")
    n = kept.saturation.n_points
    assert 0 < n < 0.7 * len(kept.limb_points.uv_px)
    assert dropped and dropped.saturation.n_dropped == n
    assert len(dropped.limb_points.uv_px) == len(kept.limb_points.uv_px) - n and not dropped.limb_points.saturated.any()
    every = _extract(saturated_scene(0.0, 4.0), image(saturated_scene(0.0, 4.0)), saturated_points="drop")
    assert every.saturation.n_points == len(every.limb_points.uv_px) and every.saturation.n_dropped == 0  # nothing would remain
