"""The whole pipeline on rendered images (truth from opnav.geometry.limb_truth) and on bad input."""

import numpy as np
import pytest

from opnav.failure import FailureCode
from opnav.bodies import get_body
from opnav.camera import Camera
from opnav.limb.ellipse_fit import msac_ellipse, sampson_distance
from opnav.limb import extract, ExtractionConfig, LimbExtractor, METHODS
from opnav.measure.limb_offset import PhotometricModel, extract_corrected
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
from opnav.measure.measurement import measure_extraction
from opnav.sim.render import SurfaceConfig


@pytest.fixture(scope="module")
def full_disk():
    return build(LimbScenario("t_full", size=320, focal_px=4000.0, radius_px=90.0, center_px=(170.3, 150.6)))


@pytest.fixture(scope="module")
def gibbous():
    return build(LimbScenario("t_gib", size=320, focal_px=4000.0, radius_px=90.0, center_px=(150.3, 170.6), phase_deg=50.0))


@pytest.mark.parametrize("method", METHODS)
def test_full_disk_centre_radius_and_position(full_disk, method):
    sc = full_disk
    res = extract(noisy_image(sc, 1), sc.camera, ExtractionConfig(method=method), sun_dir_cam=sc.sun_dir_cam,
                  body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert res.status == "ok" and res.reason == ""
    tol = 0.05 if method != "canny" else 0.2
    np.testing.assert_allclose(res.measurement.center_px, sc.truth.center_px, atol=tol)
    r_err_px = (res.measurement.apparent_radius_rad - sc.truth.apparent_radius_rad) * sc.camera.fx
    assert abs(r_err_px) < (0.2 if method != "canny" else 0.6)
    rng_err = res.measurement.range_m / np.linalg.norm(sc.r_cam_m) - 1.0
    assert abs(rng_err) < 0.003
    assert np.all(np.isfinite(res.limb_points.uv_px)) and res.limb_points.normal.shape == res.limb_points.uv_px.shape
    assert set(res.timings_ms) >= {"edges", "fit", "measure"}
    assert np.allclose(np.linalg.norm(res.limb_points.normal, axis=1), 1.0)


def test_du_points_lie_on_the_true_limb(full_disk):
    sc = full_disk
    res = extract(noisy_image(sc, 2), sc.camera, ExtractionConfig())
    d = sampson_distance(sc.truth.conic, res.limb_points.uv_ideal_px)
    assert abs(np.median(d)) < 0.12 and np.sqrt(np.mean((d - np.median(d)) ** 2)) < 0.08
    assert abs(res.limb_points.blur_px[0] - 0.8) < 0.15  # the renderer's PSF σ
    step = np.median(res.limb_points.step_dn)
    assert 0.5 * noisy_image(sc, 2).max() < step + 100 < 1.2 * noisy_image(sc, 2).max()


def test_gibbous_with_sun_beats_the_canny_baseline(gibbous):
    sc = gibbous
    img = noisy_image(sc, 3)
    du = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam)
    cn = extract(img, sc.camera, ExtractionConfig(method="canny"), sun_dir_cam=sc.sun_dir_cam)
    e_du = np.linalg.norm(du.measurement.center_px - sc.truth.center_px)
    e_cn = np.linalg.norm(cn.measurement.center_px - sc.truth.center_px)
    assert e_du < 0.3 < e_cn
    assert du.pseudo_edges.reason_counts["sun_side"] > 0


def test_pipeline_object_is_deterministic(full_disk):
    sc = full_disk
    run = LimbExtractor(ExtractionConfig(seed=4))
    a = run(noisy_image(sc, 5), sc.camera)
    b = run(noisy_image(sc, 5), sc.camera)
    np.testing.assert_array_equal(a.fit.conic, b.fit.conic)


CAM = Camera(500.0, 500.0, 63.5, 47.5, 128, 96)


def _disk(r, c=(64.0, 48.0), level=2000.0):
    yy, xx = np.mgrid[0:96, 0:128]
    return 100.0 + level * ((xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= r * r)


TINY = _disk(1.2)


@pytest.mark.parametrize(
    "image, status",
    [
        (np.zeros((96, 128)), "no_body"),  # blank
        (np.full((96, 128), 4095, dtype=np.uint16), "no_body"),  # saturated
        (np.where(_disk(30) > 0, np.nan, 0.0), "invalid_image"),  # NaN
        (_disk(30).astype(np.complex128), "invalid_image"),  # wrong dtype
        (np.array([["a"] * 128] * 96), "invalid_image"),  # strings
        (np.dstack([_disk(30)] * 3), "invalid_image"),  # colour / wrong ndim
        (_disk(30)[:, :100], "invalid_image"),  # does not match the camera
        (100.0 + np.random.default_rng(0).normal(0, 2, (96, 128)), "no_body"),  # noise only
        (_disk(400), "no_body"),  # body larger than the image: uniform
        (TINY, "no_body"),  # a few pixels: below the blob area
    ],
    ids=["blank", "saturated", "nan", "complex", "strings", "rgb", "shape", "noise", "huge", "tiny"],
)
def test_bad_images_give_status_and_reason(image, status):
    # the Canny baseline has no blob-size test: a 1-px-radius speck is a body to it
    for method in METHODS[:3] if image is TINY else METHODS:
        res = extract(image, CAM, ExtractionConfig(method=method))
        assert not res and res.reason
        assert res.status == status or (method == "canny" and res.status in ("no_body", "too_few_points", "invalid_image"))


def test_body_exceeding_the_image_and_too_few_points():
    img = _disk(400)
    img[40:50, 60:70] = 100.0  # a dark spot: not uniform any more, still no limb
    res = extract(img, CAM)
    assert res.status in ("body_exceeds_image", "too_few_points") and res.reason
    res = extract(_disk(1.5), CAM, ExtractionConfig(min_area_px=5, opening_px=1))
    assert res.status == "too_few_points" and "points" in res.reason


def test_misuse_raises():
    with pytest.raises(ValueError, match="method"):
        ExtractionConfig(method="sobel")
    with pytest.raises(ValueError, match="circle_threshold_px"):
        ExtractionConfig(circle_threshold_px=0.0)
    with pytest.raises(ValueError, match="sun_dir_cam"):
        extract(_disk(30), CAM, sun_dir_cam=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="camera"):
        extract(_disk(30), "not a camera")


def test_triaxial_body_position_is_exact_under_perspective():
    s = LimbScenario("t_tri", size=320, focal_px=400.0, radius_px=50.0, center_px=(250.2, 70.4), body="Enceladus",
                     euler_deg=(30.0, 50.0, 10.0))
    sc = build(s)
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(), body=get_body("Enceladus"),
                  R_cam_from_body=sc.R_cam_from_body)
    offset = np.linalg.norm(sc.truth.ellipse.center_px - sc.truth.center_px)
    err = np.linalg.norm(res.measurement.center_px - sc.truth.center_px)
    assert offset > 2.0 and err < 0.05  # the ellipse centre is the wrong answer, the cone axis is right
    los_err = np.arccos(np.clip(res.measurement.los_cam @ sc.r_cam_m / np.linalg.norm(sc.r_cam_m), -1, 1))
    assert los_err < 0.05 / 400.0


def test_fit_position_recovers_the_pose_from_exact_limb_points():
    from opnav.limb.conic_los import fit_position

    s = LimbScenario("t_fp", size=320, focal_px=400.0, radius_px=50.0, center_px=(250.2, 70.4), body="Enceladus",
                     euler_deg=(30.0, 50.0, 10.0))
    sc = build(s)
    pts = sc.truth.ellipse.points(60, t=np.linspace(0.3, 2.0, 60))  # a short arc
    r = fit_position(pts, sc.camera, sc.body.radii_m, sc.R_cam_from_body, sc.r_cam_m * 1.02 + 1e3)
    np.testing.assert_allclose(r, sc.r_cam_m, rtol=1e-7)


def test_shape_constrained_fit_on_a_cut_body():
    s = LimbScenario("t_cut", size=320, focal_px=4000.0, radius_px=90.0, center_px=(260.3, 150.6), phase_deg=30.0,
                     sun_azimuth_deg=0.0)
    sc = build(s)
    img = noisy_image(sc, 0)
    kw = dict(sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    free = extract(img, sc.camera, ExtractionConfig(shape_constrained_fit=False), **kw)
    shaped = extract(img, sc.camera, ExtractionConfig(), **kw)
    e_free = np.linalg.norm(free.measurement.center_px - sc.truth.center_px)
    e_shaped = np.linalg.norm(shaped.measurement.center_px - sc.truth.center_px)
    assert e_shaped < 0.1 and e_shaped < e_free
    d = sampson_distance(shaped.fit.conic, shaped.limb_points.uv_ideal_px[shaped.fit.inliers])
    assert np.sqrt(np.mean(d**2)) < 0.1


@pytest.mark.parametrize("seed", [2, 14])
def test_short_arc_without_an_ellipse_falls_back_to_the_known_shape(seed):
    # one ~35 px lit arc of a 250 px Moon cut by the right border (a scene of bench_measurement's
    # "cut by border" type): the general conic is a hyperbola (with 11 of noise seeds 0–39, these among them; the
    # rest fit an ellipse), the known shape still gives the limb
    s = LimbScenario("t_short_arc", focal_px=5852.2, radius_px=250.0, center_px=(965.0, 566.0), phase_deg=34.4,
                     sun_azimuth_deg=-4.4)
    sc = build(s)
    img = noisy_image(sc, seed)
    free = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam)
    assert free.status == "not_an_ellipse"
    assert msac_ellipse(free.limb_points.uv_ideal_px).code is FailureCode.NOT_AN_ELLIPSE
    kw = dict(sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert extract(img, sc.camera, ExtractionConfig(shape_constrained_fit=False), **kw).status == "not_an_ellipse"
    res = extract(img, sc.camera, ExtractionConfig(), **kw)
    assert res.status == "ok" and res.fit.inliers.sum() >= 30
    m = measure_extraction(0, sc.camera, res, image=img, radii_m=sc.body.radii_m, R_cam_from_body=sc.R_cam_from_body,
                           gain_e_per_dn=sc.sensor.gain_e_per_dn)
    e = res.measurement.center_px - sc.truth.center_px
    # the limb's σ: ~1 px across, ~7 px along the arc (seed 2: 9.0 px off, 1.4σ; seed 14: 1.6 px, 0.8σ)
    assert np.sqrt(e @ np.linalg.solve(m.center_cov_px2, e)) < 3.0
    assert np.linalg.norm(e) < 3.0 * np.sqrt(np.linalg.eigvalsh(m.center_cov_px2)[-1])
    assert abs(res.measurement.range_m - np.linalg.norm(sc.r_cam_m)) < 3.0 * m.range_sigma_m


def test_constrained_fit_without_an_elliptic_limb_is_a_failure_not_an_exception(monkeypatch):
    # the short-arc fallback's position fit can converge where the limb conic is not definite
    # (conic_to_ellipse raises, as it did on a random border cut of bench_measurement): that must end
    # as the conic's not_an_ellipse failure, as without the fallback, not as an exception
    import opnav.limb.fit

    def not_definite(conic):
        raise ValueError("conic is not an ellipse (its 2×2 block is not definite)")

    s = LimbScenario("t_short_arc", focal_px=5852.2, radius_px=250.0, center_px=(965.0, 566.0), phase_deg=34.4,
                     sun_azimuth_deg=-4.4)
    sc = build(s)
    img = noisy_image(sc, 2)  # a seed whose general conic is a hyperbola (above)
    monkeypatch.setattr(opnav.limb.fit, "conic_to_ellipse", not_definite)
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                  R_cam_from_body=sc.R_cam_from_body)
    assert res.status == "not_an_ellipse" and res.measurement is None


@pytest.fixture(scope="module")
def crescent():
    return build(LimbScenario("t_cres", size=320, focal_px=4000.0, radius_px=90.0, center_px=(150.3, 170.6),
                              phase_deg=120.0))


def _centre_and_radius_errors(sc, config, seed, photometric=None):
    if photometric is None:
        res = extract(noisy_image(sc, seed), sc.camera, config, sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                      R_cam_from_body=sc.R_cam_from_body)
    else:
        res = extract_corrected(noisy_image(sc, seed), sc.camera, config, photometric, sun_dir_cam=sc.sun_dir_cam,
                                body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert res.status == "ok", res.reason
    e = np.linalg.norm(res.measurement.center_px - sc.truth.center_px)
    dr = (res.measurement.apparent_radius_rad - sc.truth.apparent_radius_rad) * sc.camera.fx
    return e, dr, res


@pytest.mark.parametrize("seed", [1, 2])
def test_photometric_correction_recovers_the_gibbous_limb(gibbous, seed):
    # phase 50°: the bright lunar-Lambert rim pulls the raw edge ~0.1 px outward, unevenly along the arc (centre
    # 0.060 / 0.063 px off, radius +0.095 / +0.099 px at seeds 1 / 2; 0.079 / 0.086 and +0.109 / +0.114 on the renderer
    # before its exact PSF response, whose blur error added to the offset); render-and-extract leaves 0.018 / 0.015 px
    e_raw, dr_raw, _ = _centre_and_radius_errors(gibbous, ExtractionConfig(), seed)
    e_fix, dr_fix, res = _centre_and_radius_errors(gibbous, ExtractionConfig(), seed, PhotometricModel())
    assert e_raw > 0.05 and dr_raw > 0.08
    assert e_fix < 0.025 and e_fix < e_raw / 3
    assert abs(dr_fix) < 0.02
    # the stored points are the raw ones moved inward by the stored profile
    _, _, raw = _centre_and_radius_errors(gibbous, ExtractionConfig(), seed)
    normal = res.limb_offsets.normals(raw.limb_points)
    delta = res.limb_offsets.at(normal)
    assert np.median(delta) > 0.04 and np.allclose(res.limb_points.uv_px + delta[:, None] * normal, raw.limb_points.uv_px)
    # a wrong reflectance law (Lambert darkens towards the limb) predicts the wrong offsets: worse than none
    e_lam, _, _ = _centre_and_radius_errors(
        gibbous, ExtractionConfig(), seed, PhotometricModel(surface=SurfaceConfig(reflectance="lambert")))
    assert e_lam > e_raw


def test_photometric_correction_on_a_crescent(crescent):
    e_raw, dr_raw, _ = _centre_and_radius_errors(crescent, ExtractionConfig(), 1)
    e_fix, dr_fix, _ = _centre_and_radius_errors(crescent, ExtractionConfig(), 1, PhotometricModel())
    assert e_raw > 0.2 and dr_raw > 0.25
    assert e_fix < 0.07 and e_fix < e_raw / 4 and abs(dr_fix) < 0.07


def test_photometric_option_misuse_raises(gibbous):
    sc = gibbous
    with pytest.raises(ValueError, match="body and sun_dir_cam"):
        extract_corrected(noisy_image(sc, 1), sc.camera, ExtractionConfig(), PhotometricModel(), sun_dir_cam=sc.sun_dir_cam,
                          body=None)
    for method in ("canny", "mortari", "zhang"):
        with pytest.raises(ValueError, match=f"not available for method '{method}'"):
            extract_corrected(noisy_image(sc, 1), sc.camera, ExtractionConfig(method=method), PhotometricModel(),
                              sun_dir_cam=sc.sun_dir_cam, body=sc.body)
    with pytest.raises(ValueError, match="psf_sigma_px"):
        PhotometricModel(psf_sigma_px=-1.0)


def _tiny_moon():
    return build(LimbScenario("tiny", size=96, focal_px=1200.0, radius_px=25.0, center_px=(50.3, 44.8), phase_deg=40.0))


def test_canny_fitted_to_more_than_the_limb_is_inconsistent_not_ok():
    """Bright specks all over the frame put their edges into canny's single fitEllipse: a fit RMS of many px is
    reported as ``inconsistent`` (with the fit, for a look), never as ``ok``; the clean disk stays ``ok``."""
    scene = _tiny_moon()
    img = noisy_image(scene, 1)
    clean = extract(img, scene.camera, ExtractionConfig(method="canny"))
    assert clean.status == "ok" and clean.fit.rms_residual_px < 2.0 and clean.noise_dn > 0
    specks = img.copy()
    rng = np.random.default_rng(3)
    for u, v in rng.integers(2, 94, size=(40, 2)):
        if np.hypot(u - 50.3, v - 44.8) > 32:
            specks[v - 1 : v + 2, u - 1 : u + 2] = img.max()
    result = extract(specks, scene.camera, ExtractionConfig(method="canny"))
    assert result.status == str(FailureCode.INCONSISTENT), (result.status, result.reason)
    assert result.fit is not None and result.fit.rms_residual_px > 2.0 and "RMS" in result.reason


def test_a_zero_floor_integer_image_without_a_noise_level_still_gives_a_range():
    """The measurement's fallback noise estimate (median |Laplacian| = 0 on an exactly-zero quantised sky)
    is floored at the rounding noise 1/√12 DN, so the range is measured; a flat float sky stays unknown."""
    import dataclasses

    scene = _tiny_moon()
    img = noisy_image(scene, 0).astype(float)
    zero = np.clip((img - np.median(img) - 5) / 16.0, 0, 255).astype(np.uint8)
    result = dataclasses.replace(extract(zero, scene.camera, ExtractionConfig()), noise_dn=float("nan"))
    radii = get_body("Moon").radii_m
    meas = measure_extraction(0, scene.camera, result, image=zero, radii_m=radii, R_cam_from_body=np.eye(3))
    assert meas.status == "ok" and meas.range_m == pytest.approx(np.linalg.norm(scene.r_cam_m), rel=0.01)
    flat = measure_extraction(0, scene.camera, result, image=zero.astype(np.float64), radii_m=radii, R_cam_from_body=np.eye(3))
    assert flat.status == str(FailureCode.NO_NOISE_ESTIMATE) and "exactly flat" in flat.reason
