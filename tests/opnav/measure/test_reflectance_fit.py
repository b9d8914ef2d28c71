"""The reflectance law estimated from the lit disk (opnav.measure.reflectance_fit) recovers known laws."""

from __future__ import annotations

import numpy as np
import pytest

from opnav.limb import ExtractionConfig, extract
from opnav.measure.pipeline import Photometry, measure_image
from opnav.measure.reflectance_fit import estimate_law
from opnav.photometry import ReflectanceLaw
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
from opnav.sim.render import SurfaceConfig


def _estimate(surface: SurfaceConfig, phase_deg: float = 50.0, radius_px: float = 110.0):
    sc = build(LimbScenario(f"t_rf_{surface.reflectance}", size=320, focal_px=4000.0, radius_px=radius_px,
                            center_px=(160.3, 158.6), phase_deg=phase_deg, sun_azimuth_deg=-30.0, surface=surface))
    img = noisy_image(sc, 3)
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    return estimate_law(img, sc.camera, shape_matrix=sc.body.shape_matrix(sc.R_cam_from_body), r_cam_m=res.measurement.position_cam_m,
                        sun_dir_cam=sc.sun_dir_cam, background_dn=res.segmentation.background_dn,
                        radius_px=float(np.sqrt(np.prod(res.fit.ellipse.semi_axes_px))),
                        psf_sigma_px=float(np.median(res.limb_points.blur_px)), bbox=res.segmentation.bbox)


@pytest.mark.parametrize("surface, name, parameter, value", [
    (SurfaceConfig(reflectance="lunar_lambert", lunar_lambert_L=0.3), "lunar_lambert", "lunar_lambert_L", 0.3),
    (SurfaceConfig(reflectance="minnaert", minnaert_k=0.6), "minnaert", "minnaert_k", 0.6),
    (SurfaceConfig(reflectance="lommel_seeliger"), "lunar_lambert", "lunar_lambert_L", 1.0),
])
def test_estimate_recovers_the_rendered_law(surface, name, parameter, value):
    est = _estimate(surface)
    assert est, est
    assert est.law.name == name and est.parameter == parameter
    assert abs(getattr(est.law, parameter) - value) < 0.03, est
    assert 0 <= est.sigma < 0.05 and est.n_pixels > 500
    assert est.residual_by_law[name] == min(est.residual_by_law.values())


def test_a_tiny_disk_gives_no_estimate():
    est = _estimate(SurfaceConfig(), radius_px=8.0)
    assert not est and est.code == "too_few_points"


def test_law_fitted_with_the_corrected_position_on_a_lambert_full_disk():
    """At zero phase a Lambert limb fades as √depth and a small lunar-Lambert floor moves the edge: the law fitted
    with the raw limb's position (0.1 px small here) came out L = 0.0125 and the corrected radius 0.1 px off the
    law-given one; fitted again with the corrected position it is the given law's radius within 0.01 px."""
    sc = build(LimbScenario("t_lambert_full", size=640, radius_px=250.0, center_px=(320.3, 318.6), phase_deg=0.0,
                            surface=SurfaceConfig(reflectance="lambert")))
    img = noisy_image(sc, 0)
    radius = {}
    for name, ph in (("estimated", Photometry()), ("given", Photometry(law=ReflectanceLaw("lambert")))):
        fm = measure_image(0, img, sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                           sun_dir_cam=sc.sun_dir_cam, photometry=ph)
        assert fm.photometry == name, fm.photometry
        radius[name] = float(np.sqrt(np.prod(fm.extraction.fit.ellipse.semi_axes_px)))
    assert abs(radius["estimated"] - radius["given"]) < 0.01, radius


def test_a_zero_phase_disk_keeps_the_laws_it_cannot_tell_apart_and_the_covariance_spans_them():
    """At zero phase μ₀ ≈ μ over the disk: Lommel–Seeliger (lunar-Lambert L = 1) and Minnaert k = 0.5 both give a flat
    disk, but part at the limb, whose own phase is the body's angular radius.  The estimate keeps Minnaert as an
    alternative there (eq. F2) and the stated mean-offset σ₀ covers the two laws' offsets' difference; at 50° of phase
    the disk tells them apart (Δχ² in the thousands) and there is none.  Lambert (L = 0) and Minnaert k = 1 are one law:
    never an alternative of each other."""
    from opnav.limb.offset_model import predict_offsets
    from opnav.measure.pipeline import photometric_extract

    flat = _estimate(SurfaceConfig(reflectance="lommel_seeliger"), phase_deg=0.0)
    assert flat and {a.name for a in flat.alternatives} == {"minnaert" if flat.law.name == "lunar_lambert" else "lunar_lambert"}
    minnaert = next(law for law in (flat.law, *flat.alternatives) if law.name == "minnaert")
    assert abs(minnaert.minnaert_k - 0.5) < 0.05, minnaert
    assert not _estimate(SurfaceConfig(reflectance="lommel_seeliger")).alternatives
    lambert = _estimate(SurfaceConfig(reflectance="lambert"), phase_deg=0.0)
    assert lambert and not lambert.alternatives, lambert

    sc = build(LimbScenario("t_rf_zero", size=320, focal_px=4000.0, radius_px=110.0, center_px=(160.3, 158.6), phase_deg=0.0,
                            sun_azimuth_deg=-30.0, surface=SurfaceConfig(reflectance="lommel_seeliger")))
    fm = photometric_extract(noisy_image(sc, 3), sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                             sun_dir_cam=sc.sun_dir_cam, photometry=Photometry())
    e = fm.extraction
    assert fm.photometry == "estimated" and fm.law_estimate.alternatives
    normal = e.limb_offsets.normals(e.limb_points)
    mean = [np.mean(predict_offsets(e.limb_points, e.fit.ellipse, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam,
                                    radiance=law.radiance_factor, psf_sigma_px=e.limb_offsets.psf_sigma_px).at(normal))
            for law in (fm.law, *fm.law_estimate.alternatives)]
    assert abs(mean[1] - mean[0]) > 0.005  # the laws part at the limb
    assert e.limb_offsets.sigma_px[0] > 0.8 * abs(mean[1] - mean[0]), (e.limb_offsets.sigma_px, mean)
