"""A clipped limb through the product path (``measure_image``): the clipped edge modelled where the image gives its
brightness scale (the unsaturated lit disk, or the edge's profile with the PSF known), else the correction skipped with
the reason and the covariance widened; the law fit leaves saturated pixels out.  Bounds against the analytic limb,
each failed by the behaviour before saturation was handled (``saturated_points="ignore"``, measured alongside)."""

import numpy as np
import pytest
from saturation_fixtures import GAIN, PSF_PX, image, saturated_scene

from opnav.limb import ExtractionConfig, extract
from opnav.measure.pipeline import Photometry, measure_image
from opnav.measure.reflectance_fit import estimate_law
from opnav.photometry import ReflectanceLaw


def _errors(sc, img, photometry=None, **knobs):
    photometry = Photometry() if photometry is None else photometry
    fm = measure_image(0, img, sc.camera, ExtractionConfig(**knobs), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                       sun_dir_cam=sc.sun_dir_cam, photometry=photometry, gain_e_per_dn=GAIN)
    m = fm.measurement
    assert m, m.reason
    return (float(np.linalg.norm(m.center_px - sc.truth.center_px)),
            float((m.apparent_radius_rad - sc.truth.apparent_radius_rad) * sc.camera.fx),
            float(m.apparent_radius_sigma_rad * sc.camera.fx), fm)


def test_a_gibbous_limb_over_the_level_is_corrected_with_the_clipped_model():
    sc = saturated_scene(60.0, 1.5)
    img = image(sc)
    e, dr, _, fm = _errors(sc, img)
    assert "clipped edge modelled" in fm.photometry and "lit disk" in fm.photometry
    assert e < 0.05 and abs(dr) < 0.05, (e, dr)
    assert abs(fm.extraction.limb_offsets.psf_sigma_px - PSF_PX) < 0.08  # the clipped model's PSF solve
    # before (the offset model with the clipped points ignored): 0.65 px, the PSF solved 0.66 px
    e0, dr0, _, old = _errors(sc, img, Photometry(profile_fit=False), saturated_points="ignore")
    assert e0 > 0.3 and abs(old.extraction.limb_offsets.psf_sigma_px - PSF_PX) > 0.1, (e0, dr0)


def test_a_disk_saturated_throughout_is_corrected_from_its_edge_profile_with_the_psf_known():
    sc = saturated_scene(0.0, 4.0)
    img = image(sc)
    _, dr, _, fm = _errors(sc, img, Photometry(psf_sigma_px=PSF_PX))
    assert "edge profile" in fm.photometry and abs(dr) < 0.12, (dr, fm.photometry)
    _, dr0, _, _ = _errors(sc, img, Photometry(psf_sigma_px=PSF_PX, profile_fit=False), saturated_points="ignore")
    assert dr0 > 0.9, dr0  # before: the clipped edge 1.0 px outside the limb


def test_without_a_brightness_scale_or_a_psf_the_clipped_limb_stays_raw_with_a_covariance_that_covers_it():
    sc = saturated_scene(0.0, 4.0)
    img = image(sc)
    _, dr, sigma, fm = _errors(sc, img)
    assert fm.extraction.limb_offsets is None and fm.photometry.startswith("none: the limb is clipped")
    assert dr > 0.9 and dr < 2.0 * sigma, (dr, sigma)
    _, dr0, sigma0, _ = _errors(sc, img, saturated_points="ignore")
    assert dr0 > 0.9 and dr0 > 20.0 * sigma0, (dr0, sigma0)  # before: a 1 px error at 100σ


def test_the_law_fit_leaves_saturated_pixels_out():
    sc = saturated_scene(60.0, 1.5)
    img = image(sc)
    raw = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    kw = {"shape_matrix": sc.body.shape_matrix(sc.R_cam_from_body), "r_cam_m": sc.r_cam_m, "sun_dir_cam": sc.sun_dir_cam,
          "background_dn": raw.segmentation.background_dn, "radius_px": 30.0, "psf_sigma_px": PSF_PX, "bbox": raw.segmentation.bbox,
          "candidates": (ReflectanceLaw("lunar_lambert"),)}
    truth = estimate_law(sc.signal_e / GAIN + raw.segmentation.background_dn, sc.camera, **kw).albedo_dn  # noise-free, unclipped
    kept = estimate_law(img, sc.camera, saturated_dn=raw.saturation.threshold_dn, **kw)
    assert kept.albedo_dn == pytest.approx(truth, rel=0.02)
    assert estimate_law(img, sc.camera, **kw).albedo_dn < 0.9 * truth  # the clipped pixels pull the scale down
