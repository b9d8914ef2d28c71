"""The fast photometric limb-offset model (opnav.limb.offset_model) against render-and-extract and against
the exact limb conic, on noise-free frames of this project's renderer."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from render_fixtures import noise_free

from opnav.limb import ExtractionConfig, extract
from opnav.limb import offset_model as om
from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb.fit import fit_limb
from opnav.limb.offset_model import _consistent, correct, estimate_psf, predict_offsets
from opnav.limb.points import correct_limb_points, ellipse_normals
from opnav.measure.limb_offset import predict_limb_offsets
from opnav.photometry import ReflectanceLaw, lommel_seeliger
from opnav.sim.limb_scenarios import LimbScenario, build
from opnav.sim.render import OpticsConfig, SurfaceConfig


@pytest.fixture(scope="module")
def gibbous():
    sc = build(LimbScenario("t_om_gibbous", size=640, radius_px=250.0, center_px=(320.3, 318.6), phase_deg=55.0,
                            sun_azimuth_deg=20.0))
    img = noise_free(sc)
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert res, res.reason
    return sc, img, res


def test_fast_model_agrees_with_render_and_extract_and_with_the_true_offsets(gibbous):
    sc, img, res = gibbous
    pts = res.limb_points
    law = ReflectanceLaw("lunar_lambert")
    radius = float(np.sqrt(res.segmentation.blob_area_px / np.pi))
    psf = float(np.median(pts.blur_px))
    fast = predict_offsets(pts, res.fit.ellipse, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam,
                           radiance=law.radiance_factor, psf_sigma_px=psf, radius_px=radius)
    slow = predict_limb_offsets(sc.camera, sc.body, sc.R_cam_from_body, res.measurement.position_cam_m, sc.sun_dir_cam,
                                surface=SurfaceConfig(), psf_sigma_px=psf, group=10)
    true = sampson_distance(sc.truth.conic, pts.uv_ideal_px)  # the operator's real offsets from the exact limb
    assert np.median(true) > 0.03  # the rim moves the raw edge outward: there is something to model
    assert np.sqrt(np.mean((fast.offsets(pts) - slow.offsets(pts)) ** 2)) < 0.015  # slow: groups of 10 points, pattern noise
    # point by point the rest is the operator's pixel-phase pattern (σ ≈ 0.014–0.017 px, DU_ZERNIKE5*.pattern_sigma_px)
    assert np.sqrt(np.mean((fast.offsets(pts) - true) ** 2)) < 0.025
    # what the offsets do to the measurement: centre and radius of the limb refitted with each profile
    config = ExtractionConfig()

    def refit(profile):
        r = fit_limb("du", sc.camera, config, sc.body, sc.R_cam_from_body, correct_limb_points(pts, profile), {}, {})
        return r.measurement.center_px, r.measurement.apparent_radius_rad * sc.camera.fx

    (cf, rf), (cs, rs) = refit(fast), refit(slow)
    # measured here: 0.020 px in the centre, 0.018 px in radius, from the last tile at the arc's end near the
    # cusp (docs/results/photometric.md); both are within 0.02 px of the truth, the raw limb 0.078 px off
    assert np.linalg.norm(cf - cs) < 0.025 and abs(rf - rs) < 0.025, (cf - cs, rf - rs)
    truth = sc.truth.center_px
    assert np.linalg.norm(cf - truth) < 0.02 and np.linalg.norm(res.measurement.center_px - truth) > 0.05
    assert fast.psf_sigma_px == psf


def test_correction_removes_the_centre_bias_and_keeps_the_profile(gibbous):
    sc, img, res = gibbous
    law = ReflectanceLaw("lunar_lambert")
    cor = correct(res, img, sc.camera, ExtractionConfig(), law, sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                  R_cam_from_body=sc.R_cam_from_body)
    e_raw = np.linalg.norm(res.measurement.center_px - sc.truth.center_px)
    e_cor = np.linalg.norm(cor.measurement.center_px - sc.truth.center_px)
    assert e_raw > 0.05 and e_cor < 0.02 and e_cor < e_raw / 3, (e_raw, e_cor)
    assert cor.limb_offsets is not None and cor.limb_offsets.law == law and "photometric" in cor.timings_ms
    # each raw point moved inward along the fitted limb's normal there, by the profile read at that normal's angle
    assert cor.limb_offsets.ellipse is res.fit.ellipse
    normal = cor.limb_offsets.normals(res.limb_points)
    assert np.allclose(normal, ellipse_normals(res.fit.ellipse, res.limb_points.uv_ideal_px))
    delta = cor.limb_offsets.at(normal)
    assert np.allclose(cor.limb_points.uv_px + delta[:, None] * normal, res.limb_points.uv_px)
    # a failed extraction passes through unchanged
    failed = extract(np.zeros_like(img), sc.camera, ExtractionConfig())
    assert correct(failed, img, sc.camera, ExtractionConfig(), law, sun_dir_cam=sc.sun_dir_cam, body=sc.body) is failed


def test_psf_is_solved_from_the_edge_width_a_limb_darkened_limb_shows():
    """At zero phase a Lambert limb fades to zero: the Zernike edge width is far wider than the PSF; the
    solve through the model recovers the PSF, and with it the correction recovers the radius."""
    sc = build(LimbScenario("t_om_lambert", size=320, focal_px=4000.0, radius_px=110.0, center_px=(160.3, 158.6),
                            phase_deg=0.0, surface=SurfaceConfig(reflectance="lambert")))
    img = noise_free(sc)
    config = ExtractionConfig()
    res = extract(img, sc.camera, config, sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    law = ReflectanceLaw("lambert")
    blur = float(np.median(res.limb_points.blur_px))
    psf = estimate_psf(img, res.limb_points, res.fit.ellipse, sc.camera, config, sun_dir_cam=sc.sun_dir_cam,
                       radiance=law.radiance_factor)
    true_psf = sc.scenario.optics.psf_sigma_px
    assert blur > 1.3 * true_psf and abs(psf - true_psf) < 0.1 * true_psf, (blur, psf)
    cor = correct(res, img, sc.camera, config, law, sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    dr = lambda r: (r.measurement.apparent_radius_rad - sc.truth.apparent_radius_rad) * sc.camera.fx  # noqa: E731
    assert dr(res) < -0.3 and abs(dr(cor)) < 0.05, (dr(res), dr(cor))


@pytest.mark.parametrize("centre_u", [160.3, 160.55, 160.8])
def test_the_psf_solve_of_a_lambert_disk_at_zero_phase_is_unbiased(centre_u):
    """A 150 px Lambert disk at zero phase shows a 1.68 px edge width for a 1.0 px PSF.  Session 11's solve started at
    1.68 and 1.34 px, where the model's width is at the end of the width estimate's table (2.0 px), and stopped at
    1.34 px; with the model's width read at the pixels of its own limb points (as the image's is, not at its candidate
    pixels, which gave 1.04–1.05 px) and 16 tiles it solves within 0.015 px (measured 0.988–1.002 px)."""
    sc = build(LimbScenario("t_om_lambert0", size=360, radius_px=150.0, center_px=(centre_u, 178.7), phase_deg=0.0,
                            surface=SurfaceConfig(reflectance="lambert"), optics=OpticsConfig(psf_sigma_px=1.0)))
    img = noise_free(sc)
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                  R_cam_from_body=sc.R_cam_from_body)
    psf = estimate_psf(np.asarray(img, dtype=np.float64), res.limb_points, res.fit.ellipse, sc.camera, ExtractionConfig(),
                       sun_dir_cam=sc.sun_dir_cam, radiance=ReflectanceLaw("lambert").radiance_factor)
    assert abs(psf - 1.0) < 0.015, psf


@pytest.mark.parametrize("method", ["mortari", "zhang"])
def test_model_follows_a_soft_limb_darkened_edge(method):
    """A zero-phase Lambert limb puts the edge ≈ 1 px inside the true limb.  Mortari's tiles must find it
    beyond its 1 px refinement window from the true circle (the image's points start on the fitted curve),
    Zhang's classification must take the PSF tail 3 px outside as sky and ignore the tiles' seams; then
    the correction recovers the radius (before: Mortari no profile, Zhang −0.13 px left)."""
    sc = build(LimbScenario(f"t_om_lambert_{method}", size=320, focal_px=4000.0, radius_px=110.0, center_px=(160.3, 158.6),
                            phase_deg=0.0, surface=SurfaceConfig(reflectance="lambert")))
    img = noise_free(sc)
    config = ExtractionConfig(method=method)
    res = extract(img, sc.camera, config, sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert res, res.reason
    law = ReflectanceLaw("lambert")
    cor = correct(res, img, sc.camera, config, law, sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                  R_cam_from_body=sc.R_cam_from_body, psf_sigma_px=sc.scenario.optics.psf_sigma_px)
    assert cor.limb_offsets is not None
    dr = lambda r: (r.measurement.apparent_radius_rad - sc.truth.apparent_radius_rad) * sc.camera.fx  # noqa: E731
    assert dr(res) < -0.3 and abs(dr(cor)) < 0.05, (dr(res), dr(cor))


def test_small_lambert_disks_are_corrected():
    """Lambert disks of radius 12–25 px (PSF 1.2 px): the raw limb's centre is 0.58–0.64 px off; the corrected one
    within 0.25 px RMS and at most half the raw error on each (measured 0.10–0.16 px).  With one tile per 6 points,
    at least 4, the short arcs' tiles were too few for the steep cusp offsets: two of the four were left as they
    were and the RMS was 0.49 px."""
    errors = []
    for radius, phase, azimuth in ((12.0, 30.0, 40.0), (18.0, 60.0, 220.0), (25.0, 30.0, 220.0), (18.0, 30.0, 40.0)):
        sc = build(LimbScenario("t_om_small", size=128, radius_px=radius, center_px=(64.3, 63.6), phase_deg=phase,
                                sun_azimuth_deg=azimuth, surface=SurfaceConfig(reflectance="lambert"),
                                optics=OpticsConfig(psf_sigma_px=1.2)))
        res = extract(noise_free(sc), sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                      R_cam_from_body=sc.R_cam_from_body)
        assert res, res.reason
        prof = predict_offsets(res.limb_points, res.fit.ellipse, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam,
                               radiance=ReflectanceLaw("lambert").radiance_factor, psf_sigma_px=1.2,
                               radius_px=float(np.sqrt(np.prod(res.fit.ellipse.semi_axes_px))))
        assert prof, prof.reason
        cor = fit_limb("du", sc.camera, ExtractionConfig(), sc.body, sc.R_cam_from_body,
                       correct_limb_points(res.limb_points, prof), {}, {})
        raw_error = np.linalg.norm(res.measurement.center_px - sc.truth.center_px)
        errors.append(np.linalg.norm(cor.measurement.center_px - sc.truth.center_px))
        assert raw_error > 0.5 and errors[-1] < 0.5 * raw_error, (radius, raw_error, errors[-1])
    assert np.sqrt(np.mean(np.square(errors))) < 0.25, errors


def test_the_profile_is_read_at_the_fitted_limbs_normal_not_the_operators():
    """Towards the terminator a Lambert limb dims along the arc and the edge operator's normal tilts towards the brighter
    side, here by up to 7° (40 px disk, 60° phase, PSF 1 px, noise-free), where the offset changes by 0.02 px per
    degree.  The tiles' offsets are measured along their arcs' normals, so the profile is read at, and moves each point
    along, the fitted limb's normal: the corrected centre is 0.011 px off (raw 0.30 px).  Read at the operator's
    normals (session 11) the same tiles over-corrected the arc's ends and left 0.063 px."""
    sc = build(LimbScenario("t_om_tilt", size=160, radius_px=40.0, center_px=(80.3, 79.6), phase_deg=60.0,
                            sun_azimuth_deg=30.0, surface=SurfaceConfig(reflectance="lambert"),
                            optics=OpticsConfig(psf_sigma_px=1.0)))
    res = extract(noise_free(sc), sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                  R_cam_from_body=sc.R_cam_from_body)
    pts = res.limb_points
    prof = predict_offsets(pts, res.fit.ellipse, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam,
                           radiance=ReflectanceLaw("lambert").radiance_factor, psf_sigma_px=1.0,
                           radius_px=om.step_fit_radius(res, ExtractionConfig()))
    geometric = prof.normals(pts)
    tilt = np.abs(np.angle((pts.normal[:, 0] + 1j * pts.normal[:, 1]) / (geometric[:, 0] + 1j * geometric[:, 1])))
    assert np.degrees(tilt.max()) > 5.0

    def centre_error(profile):
        fit = fit_limb("du", sc.camera, ExtractionConfig(), sc.body, sc.R_cam_from_body,
                       correct_limb_points(pts, profile), {}, {})
        return np.linalg.norm(fit.measurement.center_px - sc.truth.center_px)

    assert np.linalg.norm(res.measurement.center_px - sc.truth.center_px) > 0.25
    assert centre_error(prof) < 0.02
    assert centre_error(replace(prof, ellipse=None)) > 0.05


def test_the_section_radius_follows_koenderinks_theorem():
    """An ellipsoid (a, b, c) seen from far along its c axis: at the end of its a axis the section along the line of sight
    has curvature radius c²/a, the apparent contour b²/a, so R_s / R = c²/b² (c²/a² at the end of the b axis); on a
    sphere 1 wherever the ray touches it."""
    a, b, c = 3.0, 2.0, 1.5
    far = 1e6
    view = om.BodyView(np.diag([a**-2.0, b**-2.0, c**-2.0]), np.array([0.0, 0.0, far]))
    los = np.array([[a, 0.0, far], [0.0, b, far]])
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    assert np.allclose(om.section_radius_ratio(los, view), [c**2 / b**2, c**2 / a**2], rtol=1e-5)
    sphere = om.BodyView(np.eye(3) / 4.0, np.array([0.3, -0.2, 50.0]))
    rays = np.array([[2.0, 0.0, 50.0], [0.3, 2.0, 50.0]]) - [0.0, 0.0, 0.0]
    assert np.allclose(om.section_radius_ratio(rays / np.linalg.norm(rays, axis=1, keepdims=True), sphere), 1.0)


def test_a_tiles_offset_is_the_mean_of_its_points_near_its_median():
    """Two pixel-phase modes 0.1 px apart and a point on the tile's seam: the tile's offset is the mean of the modes'
    points (the fit of the real arc averages them), not their median, and the seam point is left out."""
    values = np.array([0.30, 0.40, 0.30, 0.40, 0.41, -1.3, 0.12, 0.14, 0.16])
    tile = np.array([0, 0, 0, 0, 0, 0, 2, 2, 2])
    means, kept = om._tile_means(values, tile, 3)
    assert means[0] == pytest.approx(np.mean([0.30, 0.40, 0.30, 0.40, 0.41]), abs=1e-12)
    assert means[2] == pytest.approx(0.14, abs=1e-12) and np.isnan(means[1])
    assert om._tile_medians(values, tile, 3)[0] == pytest.approx(0.35)
    assert not kept[5] and kept.sum() == 8  # the seam point, and only it, left out


def test_the_profile_is_fitted_to_the_tiles_points_at_their_own_azimuths():
    """Where the offset curves along the limb a tile's points (±CORE_PX/R about its centre) average to more than the
    offset at the centre; the polynomial through the points themselves gives the centre's value, and an end tile's
    parabola in its points' azimuths its own (but not from points on one side of it only: extrapolated, it took
    ``zhang``'s 12 px Lambert disk 0.36 → 0.86 px off).  δ(φ) = 0.3 + 0.8 φ² on 12 tiles, points at ±0.15 rad."""
    phi_k = np.linspace(-1.0, 1.0, 12)
    spread = np.linspace(-0.15, 0.15, 7)
    point_phi = (phi_k[:, None] + spread[None, :]).ravel()
    def truth(p):
        return 0.3 + 0.8 * p * p
    means = truth(point_phi).reshape(12, 7).mean(axis=1)
    assert np.max(means - truth(phi_k)) > 0.005  # what the tiles' means at their centres were off by
    assert np.allclose(om._smooth(phi_k, means, point_phi, truth(point_phi)), truth(phi_k), atol=1e-12)
    assert om._end_value(spread, truth(1.2 + spread), 0.0) == pytest.approx(truth(1.2), abs=1e-12)
    assert om._end_value(spread[:4], truth(1.2 + spread[:4]), 0.77) == 0.77  # too few points: the tile's mean
    one_side = np.linspace(0.01, 0.15, 6)
    assert om._end_value(one_side, truth(1.2 + one_side), 0.77) == 0.77  # no extrapolation from one side of the centre


def test_a_faint_limb_darkened_end_is_not_over_corrected():
    """A noise-free 30 px Lambert disk at 30° of phase, law and PSF known: the limb fades to nothing 90° from the Sun's
    azimuth and the offset steepens towards there; fitted to the tiles' points at their own azimuths the corrected
    centre is within 0.035 px of the truth (0.042 px from the tiles' means at their centres)."""
    sc = build(LimbScenario("faint_ends", size=160, radius_px=30.0, center_px=(80.3, 79.6), phase_deg=30.0, sun_azimuth_deg=20.0,
                            surface=SurfaceConfig(reflectance="lambert"), optics=OpticsConfig(psf_sigma_px=1.0)))
    img = noise_free(sc)
    raw = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    out = correct(raw, img.astype(np.float64), sc.camera, ExtractionConfig(), sc.scenario.surface.law, sun_dir_cam=sc.sun_dir_cam,
                  body=sc.body, R_cam_from_body=sc.R_cam_from_body, psf_sigma_px=1.0)
    assert out.limb_offsets is not None
    assert np.hypot(*(out.fit.ellipse.center_px - sc.truth.center_px)) < 0.035


@pytest.mark.parametrize("law", ["lommel_seeliger", "hapke"])
def test_the_model_follows_a_rimmed_crescents_cusps(law):
    """Towards a crescent's cusps the bright rim narrows and the offset rises steeply (0.03 px per degree); the tiles'
    trimmed means of their candidates near the arc, read at the fitted limb's normal, with a tile at each end of the arc
    follow the real points there (noise-free 125° crescents of this renderer, PSF known, points more than 55° from the
    subsolar azimuth; measured 0.000–0.008 px).  Read at the operator's normal with the profile held flat beyond the
    last tile (session 11) it was 0.009–0.016 px, and with the tiles' medians of all their candidates (the
    code before session 10) 0.044–0.060 px (docs/results/photometric.md)."""
    for azimuth in (45.0, 200.0):
        sc = build(LimbScenario("t_om_cusps", size=420, radius_px=150.0, center_px=(210.3, 209.6), phase_deg=125.0,
                                sun_azimuth_deg=azimuth, surface=SurfaceConfig(reflectance=law),
                                optics=OpticsConfig(psf_sigma_px=1.0)))
        res = extract(noise_free(sc), sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                      R_cam_from_body=sc.R_cam_from_body)
        pts = res.limb_points
        profile = predict_offsets(pts, res.fit.ellipse, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam,
                                  radiance=ReflectanceLaw(law).radiance_factor, psf_sigma_px=1.0,
                                  radius_px=om.step_fit_radius(res, ExtractionConfig()))
        sun = np.arctan2(sc.sun_dir_cam[1], sc.sun_dir_cam[0])
        normal = profile.normals(pts)
        cusps = np.abs(np.angle(np.exp(1j * (np.arctan2(normal[:, 1], normal[:, 0]) - sun)))) > np.radians(55.0)
        true = sampson_distance(sc.truth.conic, pts.uv_ideal_px)
        assert np.mean(true[cusps]) > 0.25  # the rim puts the cusps' edge far outward: there is something to follow
        error = np.mean(profile.offsets(pts)[cusps] - true[cusps])
        assert abs(error) < 0.01, azimuth


def test_a_tiles_candidates_are_those_near_its_arc():
    """A tile keeps the candidate pixels within CORE_PX of its centre and within the reach of its arc: a crescent's
    terminator 4 px inside the limb is another edge, not the limb."""
    T = om.TILE_PX
    R = np.array([50.0, 50.0])
    centre = np.array([[T // 2, T // 2 + 50.0], [T + T // 2, T // 2 + 50.0]])  # arcs through each tile's centre
    uv = np.array([[T // 2, T // 2], [T // 2, T // 2 + 4.0], [T // 2 + 3.0, T // 2 + 0.2], [T + T // 2, T // 2 + 1.0],
                   [T // 2 + 8.0, T // 2 + 0.7]])
    tile, near = om._tile_core(uv, centre, R, ExtractionConfig().max_offset_px)  # arc reach 1.5 + 1 px
    assert tile.tolist() == [0, 0, 0, 1, 0]
    assert near.tolist() == [True, False, True, True, False]  # 4 px inside: the terminator; 8 px along: the border


def test_tiles_that_disagree_with_their_neighbours_are_dropped():
    off = np.array([0.10, 0.11, -1.2, 0.12, np.nan, 0.13, 0.9, 0.14])
    assert _consistent(off, 1.5).tolist() == [True, True, False, True, False, True, False, True]


def test_methods_without_a_model_and_misuse(gibbous):
    sc, img, res = gibbous
    law = ReflectanceLaw("lambert")
    with pytest.raises(ValueError, match="canny"):
        predict_offsets(res.limb_points, res.fit.ellipse, sc.camera, ExtractionConfig(method="canny"),
                        sun_dir_cam=sc.sun_dir_cam, radiance=law.radiance_factor)
    few = replace(res.limb_points, uv_px=res.limb_points.uv_px[:1], normal=res.limb_points.normal[:1],
                  blur_px=res.limb_points.blur_px[:1], uv_ideal_px=res.limb_points.uv_ideal_px[:1], step_dn=res.limb_points.step_dn[:1])
    assert not predict_offsets(few, res.fit.ellipse, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam,
                               radiance=law.radiance_factor)


@pytest.mark.parametrize("sigma", [0.5, 1.0])
def test_pixel_box_average_of_the_profiles_matches_a_dense_average(sigma):
    """The mosaic's pixel values (a profile averaged over the pixel box projected on the normal) against a
    300 × 300 sub-sample average of the same piecewise-linear profile: < 2e-4 of the peak at any direction
    (the linear interpolation of C₁/C₂ this replaced erred by 6–7e-4)."""
    K = 6
    geom = om.LimbGeometry(np.zeros(K), np.full(K, 0.3), np.full(K, 0.6), np.full(K, 300.0), np.full(K, 300.0))
    t, B = om.blurred_profiles(geom, lambda m0, m, a: lommel_seeliger(m0, m, a, albedo=1.0), sigma, extent_px=om.EXTENT_PX)
    ang = np.array([0.0, 0.02, np.pi / 4, 0.7, 1.2, np.pi / 2])
    a, c = np.abs(np.cos(ang)), np.abs(np.sin(ang))
    d = np.random.default_rng(1).uniform(-4.0, 3.0, (K, 60))
    u = (np.arange(300) + 0.5) / 300 - 0.5
    box = (a[:, None, None] * u[None, :, None] + c[:, None, None] * u[None, None, :]).reshape(K, -1)
    dense = np.array([[np.interp(x + box[k], t, B[k]).mean() for x in d[k]] for k in range(K)])
    E = om._box_profiles(B, om._box_kernels(float(t[1] - t[0]), a, c))
    (fast,) = om._interp_rows(t, E, (np.repeat(np.arange(K)[:, None], d.shape[1], axis=1),), d)
    assert np.max(np.abs(fast - dense)) < 2e-4 * B.max()


def test_a_small_crescent_whose_cusp_tile_outshines_the_rest_is_still_modelled():
    """Frames 7 and 11 of ``datasets/enceladus_crescent.toml`` (a 20 px Lommel–Seeliger crescent at 120°): near the cusp
    the limb is dim and the disk brightens far inside.  With the tiles placed at the operator's normals (session 11) the
    cusp tile, scaled by its centre's brightness alone, peaked 22× the others and the candidates' threshold (a fraction of
    the mosaic's largest gradient) left the middle tiles without a point — no profile, the frame measured raw with its
    +0.84 px radius bias; the tiles' contrast cap (``MAX_TILE_CONTRAST``) mended it.  At the fitted limb's azimuths every
    tile gets points with or without the cap, and the correction leaves +0.15 px (the model floor of a 20 px
    crescent)."""
    import re
    from pathlib import Path

    from opnav.bodies import get_body
    from opnav.measure.pipeline import Photometry, photometric_extract
    from opnav.sim.scenario import parse_scenario
    from opnav.sim.simulator import simulate

    text = (Path(__file__).resolve().parents[3] / "datasets" / "enceladus_crescent.toml").read_text(encoding="utf-8")
    _, frames = simulate(parse_scenario(re.sub(r"(?m)^n_frames = .*$", "n_frames = 12", text), source="enceladus"))
    frames = list(frames)
    law, body = ReflectanceLaw("lommel_seeliger"), get_body("Enceladus")
    for frame in (frames[7], frames[11]):
        e = photometric_extract(frame.image, frame.camera, ExtractionConfig(), body=body,
                                R_cam_from_body=frame.R_cam_from_body, sun_dir_cam=frame.sun_dir_cam,
                                photometry=Photometry(law=law, psf_sigma_px=0.69, profile_fit=False)).extraction
        assert e.limb_offsets is not None
        raw = extract(frame.image, frame.camera, ExtractionConfig(), sun_dir_cam=frame.sun_dir_cam)
        radius_error = [np.sqrt(np.prod(r.fit.ellipse.semi_axes_px)) - frame.truth.apparent_radius_rad * frame.camera.fx
                        for r in (e, raw)]
        assert abs(radius_error[0]) < 0.6 * abs(radius_error[1]), radius_error


def test_the_tiles_take_the_limbs_pixel_phases_drawn_from_their_share_of_the_arc():
    """``_limb_phases``: tile k's phase is the sub-pixel position, in the image's own (distorted) pixels, of the geometric
    limb at φ_k + u_k s_k (u_k the golden-ratio sequence in [−½, ½), s_k the tile's share of the arc, kept on the arc);
    ``_tiles`` then passes each arc through its tile's centre pixel offset by it."""
    from opnav.camera import Camera
    from opnav.geometry import Ellipse
    from opnav.limb.offset_model import GOLDEN, _ellipse_points, _limb_phases, _tiles, blurred_profiles, tile_geometry

    limb = Ellipse(np.array([300.37, 280.81]), np.array([120.0, 110.0]), 0.3)
    phi = np.linspace(-1.0, 1.5, 9)
    plain = Camera(fx=2000.0, fy=2000.0, cx=320.0, cy=300.0, width=640, height=600)
    u = np.mod(np.arange(9) * GOLDEN, 1.0) - 0.5
    at = np.clip(phi + u * np.gradient(phi), phi[0], phi[-1])
    p, _ = _ellipse_points(at, limb)
    phase = _limb_phases(phi, limb, plain)
    np.testing.assert_allclose(phase, p - np.round(p), atol=1e-12)
    assert np.all((phase >= -0.5) & (phase <= 0.5))
    local = (p - limb.center_px) @ np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    np.testing.assert_allclose(np.sum(local**2 / np.array([120.0, 110.0]) ** 2, axis=1), 1.0)  # on the limb
    np.testing.assert_allclose(ellipse_normals(limb, p), np.stack([np.cos(at), np.sin(at)], axis=1), atol=1e-9)
    bent = replace(plain, dist=(-0.2, 0.05, 0.0, 0.0, 0.0))
    xd = bent.distort(np.stack([(p[:, 0] - 320.0) / 2000.0, (p[:, 1] - 300.0) / 2000.0], axis=1))
    q = np.stack([2000.0 * xd[:, 0] + 320.0, 2000.0 * xd[:, 1] + 300.0], axis=1)
    np.testing.assert_allclose(_limb_phases(phi, limb, bent), q - np.round(q), atol=1e-12)
    geom = tile_geometry(phi, limb, plain, np.array([0.0, 0.0, -1.0]))
    t, B = blurred_profiles(geom, ReflectanceLaw("lommel_seeliger").radiance_factor, 1.0, extent_px=om.EXTENT_PX)
    _, centre, R = _tiles(geom, t, B, 1.0, None, phase)
    origin = np.stack([np.arange(9) * om.TILE_PX + om.TILE_PX // 2, np.full(9, om.TILE_PX // 2)], axis=1)
    through = centre + R[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)  # each arc's point at its tile's normal
    np.testing.assert_allclose(through, origin + phase, atol=1e-9)


def test_tiles_at_the_limbs_pixel_phases_remove_most_of_the_pixel_phase_error_of_a_large_gibbous_limb():
    """The operators' sub-pixel error depends on where the edge lies in its pixel; where a large limb's normal runs along
    a pixel axis the phase hardly moves and a stretch of real points keeps one sign.  On noise-free 150 px
    Lommel–Seeliger (45°) and Hapke (60°) gibbous disks at three sub-pixel centres each (law and PSF known) the corrected
    centre's RMS error is 0.0065 px with the tiles at golden-ratio phases and 0.0038 px at the limb's own phases
    (``correct(match_phases=True)``, the default for ``du`` and ``zhang``); the tiles at their centres' phases alone took
    a 300 px border-cut disk of the independent renderer 0.0018 → 0.0049 px off, drawn from their share of the arc
    0.0018 px."""
    errors = {False: [], True: []}
    for law, phase, azimuth in (("lommel_seeliger", 45.0, 30.0), ("hapke", 60.0, 100.0)):
        for centre in ((210.3, 209.6), (209.85, 210.2), (210.45, 210.05)):
            sc = build(LimbScenario("gibbous_phase", size=420, radius_px=150.0, center_px=centre, phase_deg=phase,
                                    sun_azimuth_deg=azimuth, surface=SurfaceConfig(reflectance=law),
                                    optics=OpticsConfig(psf_sigma_px=1.0)))
            img = noise_free(sc)
            raw = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                          R_cam_from_body=sc.R_cam_from_body)
            for matched in (False, True):
                e = correct(raw, img, sc.camera, ExtractionConfig(), ReflectanceLaw(law), sun_dir_cam=sc.sun_dir_cam,
                            body=sc.body, R_cam_from_body=sc.R_cam_from_body, psf_sigma_px=1.0, match_phases=matched)
                errors[matched].append(np.hypot(*(e.fit.ellipse.center_px - sc.truth.ellipse.center_px)))
    golden, matched = (float(np.sqrt(np.mean(np.square(errors[k])))) for k in (False, True))
    assert matched < 0.005 and matched < 0.75 * golden, (golden, matched, errors)


@pytest.mark.parametrize("method, calls", [("du", 2), ("zhang", 2), ("mortari", 1)])
def test_only_the_phase_matched_methods_correct_twice_by_default(monkeypatch, method, calls):
    """``correct`` predicts twice (8 tiles at golden-ratio phases, then the tiles at that limb's pixel phases) for
    ``PHASE_MATCHED_METHODS`` and once for ``mortari``, whose points are samples of its fitted curve (the phases took
    its median centre error on the independent renderer 4.3 → 5.6× the CRLB)."""
    sc = build(LimbScenario("calls", size=200, radius_px=60.0, center_px=(100.3, 99.6), phase_deg=40.0))
    img = noise_free(sc)
    config = ExtractionConfig(method=method)
    raw = extract(img, sc.camera, config, sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    seen = []
    original = om.predict_offsets

    def counted(*args, **kwargs):
        seen.append(kwargs.get("phase_from") is not None)
        return original(*args, **kwargs)

    monkeypatch.setattr(om, "predict_offsets", counted)
    e = correct(raw, img, sc.camera, config, ReflectanceLaw("lunar_lambert"), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                R_cam_from_body=sc.R_cam_from_body, psf_sigma_px=0.8)
    assert e.limb_offsets is not None
    assert seen == [False, True][:calls]
