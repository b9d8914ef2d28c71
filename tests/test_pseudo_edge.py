"""Pseudo-edge removal (eq. 10–11 + hull band + background probe) on rendered crescents and textured bodies."""

import numpy as np
import pytest

from opnav.ellipse_fit import sampson_distance
from opnav.extraction import ExtractionConfig, extract
from opnav.limb_scenarios import LimbScenario, build, noisy_image
from opnav.pseudo_edge import sun_direction_px
from opnav.render import SurfaceConfig


def small(name, **kw):
    return LimbScenario(name, size=256, focal_px=4000.0, radius_px=70.0, center_px=(128.4, 120.7), **kw)


@pytest.mark.parametrize(
    "scn",
    [
        small("crescent", phase_deg=120.0, sun_azimuth_deg=30.0),
        small("thin_crescent", phase_deg=150.0, sun_azimuth_deg=200.0),
        small("textured_gibbous", phase_deg=70.0, surface=SurfaceConfig(texture_amplitude=0.2, texture_seed=5)),
    ],
    ids=lambda s: s.name,
)
def test_no_terminator_or_texture_point_reaches_the_fit(scn):
    sc = build(scn)
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam)
    assert res.pseudo_edges.reason_counts["sun_side"] + res.pseudo_edges.reason_counts["off_blob"] > 0
    kept = res.edges.uv_px[res.pseudo_edges.kept]
    # every kept pixel is on the true limb (|distance| < 2 px); terminator pixels are ≥ several px away
    d = sampson_distance(sc.truth.conic, kept)
    assert np.all(np.abs(d) < 2.0), np.sort(np.abs(d))[-5:]
    assert kept.shape[0] > 50
    # and they face the Sun (eq. 11)
    n = res.limb_points.normal
    s = sun_direction_px(sc.camera, res.limb_points.uv_px, sc.sun_dir_cam)
    assert np.all(np.einsum("ij,ij->i", n, s) > 0)


def test_without_sun_direction_the_terminator_stays():
    sc = build(small("crescent_nosun", phase_deg=120.0))
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(msac_iterations=50), sun_dir_cam=None)
    assert res.pseudo_edges.sun_dir_px is None and res.pseudo_edges.reason_counts["sun_side"] == 0
