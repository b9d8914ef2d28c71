"""The maximum-likelihood limb-profile fit (opnav.limb.profile_fit) against the exact limb conic of this project's
renderer, noise-free and noisy, and its place in the product path (``Photometry(profile_fit=True)``)."""

from __future__ import annotations

import numpy as np
import pytest
from render_fixtures import noise_free

from opnav.camera import Camera
from opnav.geometry import Ellipse
from opnav.limb import ExtractionConfig, extract
from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb.offset_model import body_view, correct, limb_azimuths
from opnav.limb.profile_fit import (
    band_pixels,
    correct_by_profile,
    fit_limb_profile,
    lit_arc,
    onto_limb,
    signed_distance,
    terminator_distance,
)
from opnav.measure.pipeline import Photometry, measure_image
from opnav.photometry import ReflectanceLaw
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
from opnav.sim.render import OpticsConfig, SurfaceConfig


def _modes(result, conic):
    """(b₀, |b₁, b₂|) of the limb points' distances from the exact limb conic: the radius and centre errors, px."""
    pts = result.limb_points
    d = sampson_distance(conic, pts.uv_ideal_px)
    n = pts.normal
    b = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n]), d, rcond=None)[0]
    return float(b[0]), float(np.hypot(b[1], b[2]))


@pytest.fixture(scope="module")
def gibbous():
    sc = build(LimbScenario("t_pf_gibbous", size=512, radius_px=150.0, center_px=(250.4, 262.7), phase_deg=50.0,
                            sun_azimuth_deg=30.0, surface=SurfaceConfig(reflectance="lommel_seeliger"),
                            optics=OpticsConfig(psf_sigma_px=0.9)))
    img = noise_free(sc)
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert res, res.reason
    return sc, img, res


def test_signed_distance_is_exact_on_a_circle_and_points_along_the_normal():
    circle = Ellipse(np.array([10.0, -4.0]), np.array([50.0, 50.0]), 0.3)
    phi = np.linspace(-3.0, 3.0, 13)
    depth = np.linspace(-6.0, 6.0, 13)
    uv = np.array([10.0, -4.0]) + (50.0 + depth)[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    d, normal = signed_distance(circle, uv)
    np.testing.assert_allclose(d, depth, atol=1e-12)
    np.testing.assert_allclose(normal, phi, atol=1e-12)


def test_the_band_holds_the_pixels_near_the_arc_and_no_others():
    camera = Camera(fx=1000.0, fy=1000.0, cx=100.0, cy=100.0, width=200, height=200)
    circle = Ellipse(np.array([100.2, 99.7]), np.array([60.0, 60.0]), 0.0)
    flat = band_pixels(circle, (-0.5, 0.5), 3.0, 4.0, camera, (200, 200))
    uv = np.column_stack([flat % 200, flat // 200]).astype(float)
    d, phi = signed_distance(circle, uv)
    reach = 1.0 + np.sqrt(0.5)  # the sampled normals run 1 px beyond the band; a sample's pixel is up to √½ px off
    assert np.all((d > -3.0 - reach) & (d < 4.0 + reach)) and np.all(np.abs(phi) < 0.5 + reach / 60.0)
    vv, uu = np.mgrid[0:200, 0:200]
    r = np.hypot(uu - 100.2, vv - 99.7) - 60.0
    inner = (r > -2.9) & (r < 3.9) & (np.abs(np.arctan2(vv - 99.7, uu - 100.2)) < 0.49)
    assert set(np.flatnonzero(inner.ravel())) <= set(flat)  # every pixel of the band's core is there


def test_the_tables_read_the_profile_at_any_sigma_and_their_slopes_are_its_derivatives(gibbous):
    """``_Tables.read`` between its σ nodes against the profile tabulated at that σ itself (eq. F1), and its slopes
    against finite differences of what it reads."""
    from opnav.limb.offset_model import EXTENT_PX, _box_kernels, _box_profiles, blurred_profiles, limb_geometry
    from opnav.limb.profile_fit import _Tables

    sc, _, res = gibbous
    phi_k = np.linspace(-1.0, 1.0, 41)
    geom = limb_geometry(phi_k, res.fit.ellipse, sc.camera, sc.sun_dir_cam)
    rng = np.random.default_rng(3)
    f = rng.uniform(0.0, len(phi_k) - 1.0, 500)
    k0 = np.minimum(f.astype(np.intp), len(phi_k) - 2)
    d = rng.uniform(-5.0, 5.0, 500)
    law = ReflectanceLaw("lommel_seeliger").radiance_factor
    tables = _Tables(geom, law, phi_k, k0, f - k0, d, gradient=True)
    s, sigma = rng.uniform(-0.3, 0.3, 500), 0.832  # between the nodes 0.80 and 0.85 (a σ blurred_profiles keeps as it is)
    value, slope, dsigma = tables.read(s, sigma)
    t, B = blurred_profiles(geom, law, sigma, extent_px=EXTENT_PX, times_mu=True)
    E = _box_profiles(B, _box_kernels(float(t[1] - t[0]), np.abs(np.cos(phi_k)), np.abs(np.sin(phi_k))))
    at = d - s + sigma**2 / (2.0 * geom.radius_px[np.stack([k0, k0 + 1])])
    for p in range(2):
        rows = [np.array([np.interp(at[j, i], t, E[p * len(phi_k) + k0[i] + j]) for i in range(500)]) for j in (0, 1)]
        direct = (1.0 - (f - k0)) * rows[0] + (f - k0) * rows[1]
        np.testing.assert_allclose(value[p], direct, atol=2e-5 * np.max(np.abs(E)))
    eps = 1e-4
    ahead, back = tables.read(s - eps, sigma)[0], tables.read(s + eps, sigma)[0]
    inside = np.abs((ahead - back) / (2.0 * eps) - slope) < 1e-3 * np.max(np.abs(slope))  # not across a grid node
    assert inside.mean() > 0.9
    up, down = tables.read(s, sigma + eps)[0], tables.read(s, sigma - eps)[0]
    np.testing.assert_allclose((up - down) / (2.0 * eps), dsigma, atol=1e-3 * np.max(np.abs(dsigma)))


def test_the_fit_finds_the_exact_limb_and_the_psf_on_a_noise_free_gibbous_limb(gibbous):
    sc, img, res = gibbous
    law = sc.scenario.surface.law
    raw0, raw1 = _modes(res, sc.truth.conic)
    assert abs(raw0) > 0.05 or raw1 > 0.05  # the raw edge is off: there is something to find
    phi = limb_azimuths(res.limb_points, res.fit.ellipse)
    fit = fit_limb_profile(img.astype(float), res.fit.ellipse, (phi[0], phi[-1]), sc.camera, sc.sun_dir_cam,
                           law.radiance_factor, 1.2, noise_dn=1.0)
    assert fit, fit
    assert abs(fit.psf_sigma_px - 0.9) < 0.01  # started 0.3 px off
    out = correct_by_profile(res, img, sc.camera, ExtractionConfig(), law, sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                             R_cam_from_body=sc.R_cam_from_body)
    b0, b1 = _modes(out, sc.truth.conic)
    assert abs(b0) < 0.003 and b1 < 0.0015
    tiles = correct(res, img, sc.camera, ExtractionConfig(), law, sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                    R_cam_from_body=sc.R_cam_from_body)
    _, t1 = _modes(tiles, sc.truth.conic)
    assert b1 < t1  # nearer than the offset model's correction of the operator's points
    assert out.limb_offsets.psf_sigma_px == pytest.approx(0.9, abs=0.01) and "photometric" in out.timings_ms


def _noisy_limb(sc, seed: int):
    """(image, extraction, limb azimuths of its points) of noise draw ``seed`` of scene ``sc``."""
    img = noisy_image(sc, seed).astype(float)
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    return img, res, limb_azimuths(res.limb_points, res.fit.ellipse)


def test_on_noisy_frames_the_centre_scatters_as_the_fits_covariance_says():
    sc = build(LimbScenario("t_pf_noisy", size=400, radius_px=100.0, center_px=(200.6, 195.2), phase_deg=30.0,
                            sun_azimuth_deg=200.0, surface=SurfaceConfig(reflectance="lunar_lambert"), peak_e=3000.0))
    law = sc.scenario.surface.law
    err, sd = [], []
    for seed in range(12):
        img, res, phi = _noisy_limb(sc, seed)
        fit = fit_limb_profile(img, res.fit.ellipse, (phi[0], phi[-1]), sc.camera, sc.sun_dir_cam, law.radiance_factor,
                               float(np.median(res.limb_points.blur_px)), noise_dn=res.noise_dn, gain_e_per_dn=None)
        assert fit, fit
        out = correct_by_profile(res, img, sc.camera, ExtractionConfig(), law, sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                                 R_cam_from_body=sc.R_cam_from_body)
        pts = out.limb_points
        d = sampson_distance(sc.truth.conic, pts.uv_ideal_px)
        b = np.linalg.lstsq(np.column_stack([np.ones(len(d)), pts.normal]), d, rcond=None)[0]
        err.append(b[1:])
        sd.append(np.sqrt(np.diag(fit.cov_px2)[1:]))
    rms = np.sqrt(np.mean(np.square(err)))
    ratio = rms / np.sqrt(np.mean(np.square(sd)))
    assert 0.5 < ratio < 2.0, (rms, ratio)
    assert rms < 0.01


def test_gauss_newton_stops_within_a_small_part_of_the_modes_sigma_of_where_it_converges(monkeypatch):
    """The fit stops once no mode moves by more than ``TOLERANCE_SD`` of its σ (``opnav.limb.profile_fit``): on noisy
    textured frames its modes are then within a tenth of their σ of the fit run to 1e-7 px, in fewer iterations."""
    import opnav.limb.profile_fit as pf

    sc = build(LimbScenario("t_pf_stop", size=300, radius_px=80.0, center_px=(150.3, 148.8), phase_deg=40.0,
                            sun_azimuth_deg=120.0, surface=SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.1,
                                                                         texture_scale=0.05), peak_e=3000.0))
    law = sc.scenario.surface.law
    gaps, saved = [], []
    for seed in range(4):
        img, res, phi = _noisy_limb(sc, seed)
        fits = []
        for tolerance in ((pf.TOLERANCE_PX, pf.TOLERANCE_SD), (1e-7, 0.0)):
            with monkeypatch.context() as m:
                m.setattr(pf, "TOLERANCE_PX", tolerance[0])
                m.setattr(pf, "TOLERANCE_SD", tolerance[1])
                fits.append(fit_limb_profile(img, res.fit.ellipse, (phi[0], phi[-1]), sc.camera, sc.sun_dir_cam,
                                             law.radiance_factor, float(np.median(res.limb_points.blur_px)),
                                             noise_dn=res.noise_dn, gain_e_per_dn=None))
        early, late = fits
        assert early and late and early.model == late.model
        gaps.append(np.max(np.abs(early.modes_px - late.modes_px) / np.sqrt(np.diag(late.cov_px2))))
        saved.append(late.iterations - early.iterations)
    assert max(gaps) < 0.1, gaps
    assert sum(saved) > 0, saved


def test_the_product_path_takes_the_profile_fit_on_request_and_the_offset_model_otherwise(gibbous, monkeypatch):
    sc, img, _ = gibbous
    law = sc.scenario.surface.law
    args = {"body": sc.body, "R_cam_from_body": sc.R_cam_from_body, "sun_dir_cam": sc.sun_dir_cam}
    plain = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=law, profile_fit=False), **args)
    fitted = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=law, profile_fit=True), **args)
    assert plain.measurement and fitted.measurement
    e_plain = np.linalg.norm(plain.measurement.center_px - sc.truth.center_px)
    e_fit = np.linalg.norm(fitted.measurement.center_px - sc.truth.center_px)
    assert e_fit < 0.003 and e_fit < e_plain
    # a known PSF is held: the profile keeps it
    held = measure_image(0, img, sc.camera, ExtractionConfig(),
                         photometry=Photometry(law=law, psf_sigma_px=0.95, profile_fit=True), **args)
    assert held.extraction.limb_offsets.psf_sigma_px == 0.95
    # where the fit cannot be made the offset model corrects the frame, and the note says so
    from opnav.failure import Failure, FailureCode
    from opnav.limb import profile_fit

    monkeypatch.setattr(profile_fit, "fit_limb_profile", lambda *a, **k: Failure(FailureCode.TOO_FEW_POINTS, "none"))
    fallback = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=law), **args)
    assert fallback.extraction.limb_offsets is not None and fallback.extraction.limb_offsets.fit_cov_px2 is None
    assert "the limb-profile fit could not be made: offset model" in fallback.photometry
    np.testing.assert_allclose(fallback.measurement.center_px, plain.measurement.center_px, atol=1e-12)


def test_a_fit_that_has_too_few_pixels_or_runs_away_fails_cleanly(gibbous):
    sc, img, res = gibbous
    law = ReflectanceLaw("lommel_seeliger")
    tiny = fit_limb_profile(img.astype(float), res.fit.ellipse, (0.0, 1e-4), sc.camera, sc.sun_dir_cam,
                            law.radiance_factor, 0.9, noise_dn=1.0)
    assert not tiny and "too few" in tiny.reason
    blank = fit_limb_profile(np.full(img.shape, 100.0), res.fit.ellipse, (-1.0, 1.0), sc.camera, sc.sun_dir_cam,
                             law.radiance_factor, 0.9, noise_dn=1.0)
    assert not blank


def test_the_points_are_moved_onto_the_fitted_limb_and_keep_no_scatter_of_their_own(gibbous):
    sc, img, res = gibbous
    law = sc.scenario.surface.law
    phi = limb_azimuths(res.limb_points, res.fit.ellipse)
    fit = fit_limb_profile(img.astype(float), res.fit.ellipse, (phi[0], phi[-1]), sc.camera, sc.sun_dir_cam,
                           law.radiance_factor, 0.9, noise_dn=1.0)
    before, _ = signed_distance(res.fit.ellipse, res.limb_points.uv_ideal_px)
    assert np.std(before) > 0.01  # the operator's points scatter about their fit
    moved = onto_limb(res.limb_points, res.fit.ellipse, fit, sc.camera)
    d, normal = signed_distance(res.fit.ellipse, moved.uv_ideal_px)
    np.testing.assert_allclose(d, fit.shift_px(normal), atol=1e-5)
    np.testing.assert_array_equal(moved.normal, res.limb_points.normal)


@pytest.mark.parametrize("phase_deg", [40.0, 125.0])
def test_the_terminator_distance_is_zero_on_the_projected_terminator_and_grows_off_it(phase_deg):
    camera = Camera(fx=20000.0, fy=20000.0, cx=500.0, cy=500.0, width=1000, height=1000)
    r = np.array([0.01, -0.005, 1.0]) * 2.0e7  # a 100 km sphere at 20,000 km: 100 px, near the boresight
    radius_m = 1.0e5
    to_camera = -r / np.linalg.norm(r)
    a = np.radians(phase_deg)
    e1 = np.cross(to_camera, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    sun = np.cos(a) * to_camera + np.sin(a) * e1  # body → Sun at the phase angle
    e2 = np.cross(sun, e1)
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(sun, e2)
    t = np.linspace(0.05, np.pi - 0.05, 60)  # the visible half of the great circle ⊥ the Sun
    ring = np.outer(np.cos(t), e2) + np.outer(np.sin(t), e3)
    ring = np.where((ring @ to_camera)[:, None] >= 0.0, ring, -ring)
    uv = camera.project(r + radius_m * ring)
    R_px = camera.fx * radius_m / np.linalg.norm(r)
    c = camera.project(r[None, :])[0]
    limb = Ellipse(c, np.array([R_px, R_px]), 0.0)
    on = terminator_distance(uv, limb, camera, sun)
    assert np.max(on) < 0.3  # the orthographic model of a 0.005 rad body
    inward = c + 0.7 * (uv - c)  # well off the terminator, towards the centre
    assert np.all(terminator_distance(inward, limb, camera, sun) > 2.0)


def test_the_lit_arc_stops_at_the_cusps(gibbous):
    sc, _, res = gibbous
    phi = limb_azimuths(res.limb_points, res.fit.ellipse)
    lo, hi = lit_arc(phi[0] - 0.5, phi[-1] + 0.5, res.fit.ellipse, sc.camera, sc.sun_dir_cam)
    # a sphere's sunlit limb is half its limb, and a degree or two beyond each cusp the lit surface is within 0.05 px
    assert np.pi <= hi - lo <= np.pi + 0.06
    dark = lit_arc(phi[0], phi[-1], res.fit.ellipse, sc.camera, -np.asarray(sc.sun_dir_cam))
    assert dark is None or dark[1] - dark[0] < 0.1  # the Sun behind: the points' arc is the dark limb


def test_under_a_sky_clipped_at_zero_electrons_the_radius_is_unbiased(monkeypatch):
    """A faint limb (400 e⁻ peak, 15 e⁻ read noise) on a detector that clips its electrons at 0 before the bias: the
    fit models the clipped floor (``opnav.image.clipped_sky``); taken for a Gaussian sky, the same frames' radius falls
    short by ≈ 0.02 px (the independent renderer's low-SNR scene: −0.024 px)."""
    from opnav.limb import profile_fit

    sc = build(LimbScenario("t_pf_floor", size=320, radius_px=100.0, center_px=(160.3, 158.6), phase_deg=50.0,
                            sun_azimuth_deg=120.0, surface=SurfaceConfig(reflectance="lommel_seeliger")))
    law = sc.scenario.surface.law
    signal = sc.signal_e * (400.0 / sc.signal_e.max())
    sun = np.arctan2(sc.sun_dir_cam[1], sc.sun_dir_cam[0])
    frames = []
    for seed in range(24):
        rng = np.random.default_rng(seed)
        frames.append(np.rint(np.maximum(rng.poisson(signal) + rng.normal(0.0, 15.0, signal.shape), 0.0) / 4.0 + 100.0))

    def radius_errors():
        c0 = []
        for img in frames:
            fit = fit_limb_profile(img, sc.truth.ellipse, (sun - 1.4, sun + 1.4), sc.camera, sc.sun_dir_cam,
                                   law.radiance_factor, 1.0, noise_dn=float(np.std(img[:20, :20])), gain_e_per_dn=4.0)
            assert fit, fit
            c0.append(fit.modes_px[0])
        return np.mean(c0), np.std(c0) / np.sqrt(len(c0))

    mean, se = radius_errors()
    assert abs(mean) < 3.0 * se, (mean, se)
    monkeypatch.setattr(profile_fit, "GRADIENT_MIN_RADIUS_PX", np.inf)  # the uniform-albedo model of eq. F1 alone
    mean, se = radius_errors()
    assert abs(mean) < 3.0 * se, (mean, se)
    monkeypatch.setattr(profile_fit, "sky_floor", lambda values: None)
    mean, se = radius_errors()
    assert mean < -4.0 * se, (mean, se)  # (with eq. F2's gradient, which takes part of the bend, −0.009 px)


def test_an_albedo_that_changes_away_from_the_limb_does_not_move_it(monkeypatch):
    """A smooth albedo pattern, 30 % brighter towards the viewer than at the limb (the foreshortened band reads it as a
    profile tilted inward): the fit's albedo gradient (eq. F2) keeps the radius and the PSF; the uniform-albedo model of
    eq. F1 alone moves the limb inward by 0.04 px and widens the PSF."""
    from opnav.limb import profile_fit
    from opnav.sim import render

    def towards_viewer(scene, rx, ry, rz):  # 1 + 0.3 (r̂ · −ẑ): the camera looks along +z
        return scene.surface.albedo * (1.0 - 0.3 * rz / np.sqrt(rx * rx + ry * ry + rz * rz))

    monkeypatch.setattr(render, "_albedo", towards_viewer)
    sc = build(LimbScenario("t_pf_albedo_gradient", size=400, radius_px=150.0, center_px=(200.3, 198.6), phase_deg=30.0,
                            sun_azimuth_deg=200.0, optics=OpticsConfig(psf_sigma_px=0.8),
                            surface=SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.1, texture_scale=0.5)))
    img = noise_free(sc).astype(float)
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    phi = limb_azimuths(res.limb_points, res.fit.ellipse)
    truth = float(np.sqrt(np.prod(sc.truth.ellipse.semi_axes_px)))

    def radius_error_and_psf():
        fit = fit_limb_profile(img, res.fit.ellipse, (phi[0], phi[-1]), sc.camera, sc.sun_dir_cam,
                               sc.scenario.surface.law.radiance_factor, 1.0, noise_dn=1.0)
        assert fit, fit
        return float(np.sqrt(np.prod(res.fit.ellipse.semi_axes_px))) + fit.modes_px[0] - truth, fit.psf_sigma_px

    dr, psf = radius_error_and_psf()
    assert abs(dr) < 0.005 and abs(psf - 0.8) < 0.005, (dr, psf)
    monkeypatch.setattr(profile_fit, "GRADIENT_MIN_RADIUS_PX", np.inf)
    dr, psf = radius_error_and_psf()
    assert dr < -0.02 and psf > 0.81, (dr, psf)


def test_the_data_choose_the_uniform_albedo_model_on_a_smooth_limb_and_the_full_one_under_a_pattern(monkeypatch):
    """Schwarz's criterion (``MODEL_CHOICE = "select"``): on noisy frames of a smooth limb the full model's arc brightness
    and gradient buy no fit and the uniform-albedo model is kept, whose centre scatters less (the full model's brightness
    trades with the centre modes); under a 30 % albedo pattern towards the viewer the full model is kept and holds the
    radius."""
    from opnav.limb import profile_fit
    from opnav.sim import render

    def frames(sc, peak_e, n):
        rng = np.random.default_rng(7)
        signal = sc.signal_e * (peak_e / sc.signal_e.max())
        return [np.rint(rng.poisson(signal) / 2.0 + rng.normal(100.0, 3.0, signal.shape)) for _ in range(n)]

    def fits(sc, imgs):
        res = extract(imgs[0], sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                      R_cam_from_body=sc.R_cam_from_body)
        phi = limb_azimuths(res.limb_points, res.fit.ellipse)
        out = [fit_limb_profile(img, sc.truth.ellipse, (phi[0], phi[-1]), sc.camera, sc.sun_dir_cam,
                                sc.scenario.surface.law.radiance_factor, 1.0, noise_dn=3.0, gain_e_per_dn=2.0) for img in imgs]
        assert all(out), out
        return out

    smooth = build(LimbScenario("t_pf_select", size=400, radius_px=150.0, center_px=(200.3, 198.6), phase_deg=40.0,
                                sun_azimuth_deg=200.0, surface=SurfaceConfig(reflectance="lommel_seeliger")))
    imgs = frames(smooth, 6000.0, 8)
    chosen = fits(smooth, imgs)
    assert all(f.model == "plain" for f in chosen)
    monkeypatch.setattr(profile_fit, "MODEL_CHOICE", "full")
    full = fits(smooth, imgs)
    assert all(f.model == "full" for f in full)
    rms = [np.sqrt(np.mean([np.sum(f.modes_px[1:] ** 2) for f in x])) for x in (chosen, full)]
    assert rms[0] < rms[1], rms  # 0.0043 against 0.0050 px over these 8 frames
    ratio = np.array([np.diag(f.cov_px2)[1:] / np.diag(g.cov_px2)[1:] for f, g in zip(chosen, full)])
    assert np.all(ratio < 0.9) and np.min(ratio) < 0.7, ratio  # the centre's variance 0.83 / 0.56 of the full model's here
    monkeypatch.setattr(profile_fit, "MODEL_CHOICE", "select")

    def towards_viewer(scene, rx, ry, rz):
        return scene.surface.albedo * (1.0 - 0.3 * rz / np.sqrt(rx * rx + ry * ry + rz * rz))

    monkeypatch.setattr(render, "_albedo", towards_viewer)
    pattern = build(LimbScenario("t_pf_select_pattern", size=400, radius_px=150.0, center_px=(200.3, 198.6), phase_deg=40.0,
                                 sun_azimuth_deg=200.0,
                                 surface=SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.1, texture_scale=0.5)))
    chosen = fits(pattern, frames(pattern, 6000.0, 3))
    assert not any(f.model == "plain" for f in chosen)
    assert abs(np.mean([f.modes_px[0] for f in chosen])) < 0.01


def test_the_data_choose_the_fine_albedo_model_under_a_surface_pattern_and_it_holds_the_limb(monkeypatch):
    """A textured limb (30 % contrast at 0.05 R, this project's renderer, 8 textures, the gain fitted as in the product
    path): Schwarz's criterion keeps the fine albedo model (``RICH_BRIGHTNESS_DEGREE``) on every frame, whose limb modes
    are nearer the truth than the full model's forced on the same frames (the full model's degrees 4 and 1 cannot follow
    a pattern that changes many times along the arc and across the band): RMS 0.128 against 0.173 px here."""
    from opnav.limb import profile_fit

    errors = {"select": [], "full": []}
    for seed in range(3, 11):
        sc = build(LimbScenario(f"t_pf_rich_{seed}", size=400, radius_px=150.0, center_px=(200.3, 198.6), phase_deg=40.0,
                                sun_azimuth_deg=200.0, surface=SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.3,
                                                                             texture_scale=0.05, texture_seed=seed)))
        rng = np.random.default_rng(seed)
        signal = sc.signal_e * (6000.0 / sc.signal_e.max())
        img = np.rint(rng.poisson(signal) / 2.0 + rng.normal(100.0, 3.0, signal.shape))
        res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
        phi = limb_azimuths(res.limb_points, res.fit.ellipse)
        for choice, modes in errors.items():
            monkeypatch.setattr(profile_fit, "MODEL_CHOICE", choice)
            f = fit_limb_profile(img, sc.truth.ellipse, (phi[0], phi[-1]), sc.camera, sc.sun_dir_cam,
                                 sc.scenario.surface.law.radiance_factor, 1.0, noise_dn=3.0)
            assert f and f.model == ("rich" if choice == "select" else "full"), (seed, choice, f)
            modes.append(f.modes_px)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errors.items()}
    assert rms["select"] < 0.85 * rms["full"], rms


@pytest.mark.parametrize("reflectance", ["lambert", "lommel_seeliger"])
def test_where_the_law_would_default_the_limb_profile_chooses_it(reflectance):
    """A 12 px disk (PSF 1.5 px, this project's renderer, 3 noise draws): no lit-disk pixel is clear of the limb, so no
    law can be fitted to the disk and it would default to lunar-Lambert; the limb-profile fit of each candidate law keeps
    the true one with no other within ``PROFILE_LAW_MARGIN`` (so no law spread in the covariance), and the centre is
    within 0.06 px (the default law left the Lambert disk 0.43–0.47 px off; the independent renderer's 12 px Lambert
    disk: 0.232 → 0.025 px)."""
    from opnav.measure import pipeline

    sc = build(LimbScenario(f"t_pf_law_{reflectance}", size=200, radius_px=12.0, center_px=(100.3, 99.6), phase_deg=30.0,
                            sun_azimuth_deg=200.0, surface=SurfaceConfig(reflectance=reflectance), optics=OpticsConfig(psf_sigma_px=1.5)))
    args = {"body": sc.body, "R_cam_from_body": sc.R_cam_from_body, "sun_dir_cam": sc.sun_dir_cam}
    for seed in (3, 4, 5):
        img = noisy_image(sc, seed)
        unknown = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(), **args)
        assert unknown.photometry.startswith("default") and f"{reflectance} chosen by the limb profile" in unknown.photometry
        assert unknown.law.name == reflectance and unknown.extraction.limb_offsets.fit is not None
        error = np.linalg.norm(unknown.measurement.center_px - sc.truth.center_px)
        assert error < 0.06, (seed, error)
        if reflectance == "lambert":
            default = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=pipeline.DEFAULT_LAW), **args)
            assert error < 0.25 * np.linalg.norm(default.measurement.center_px - sc.truth.center_px)
        kw = {"psf_fitted": True, "view": body_view(unknown.raw, sc.body, sc.R_cam_from_body)}
        alone = pipeline.offset_uncertainty(unknown.extraction, sc.camera, ExtractionConfig(), unknown.law, None, sc.sun_dir_cam,
                                            unknown.photometry, default_spread=(), **kw)
        spread = pipeline.offset_uncertainty(unknown.extraction, sc.camera, ExtractionConfig(), unknown.law, None, sc.sun_dir_cam,
                                             unknown.photometry, default_spread=(pipeline.DEFAULT_LAW,), **kw)
        np.testing.assert_allclose(unknown.extraction.limb_offsets.sigma_px, alone, rtol=1e-12)
        assert spread[0] > alone[0]


def test_the_hapke_form_the_law_leaves_open_is_a_consider_term_of_its_own_direction(monkeypatch):
    """A Hapke limb (w = 0.6, 120 px, 100° of phase, PSF 1 px) rendered noise-free with the H function of eq. 7 of
    ``opnav.photometry`` (Hapke 1981) and measured with the law "hapke" given without its H function, which is then
    evaluated with eq. 7′ (Hapke 2002): fitted from the true limb, that form leaves the modes ε ≈ 3.4 mpx off and
    the true one 0.7 mpx; the fit's form covariance is rank one with the size and direction of the change between the
    two (so it states that error, not an isotropic σ), it widens the position covariance, and a law whose H function
    is stated, or a law given in closed form, has none."""
    surface = SurfaceConfig(reflectance="hapke", single_scattering_albedo=0.6, h_function="1981")
    law = ReflectanceLaw("hapke", single_scattering_albedo=0.6)
    (form,) = law.variants()
    sc = build(LimbScenario("t_pf_hapke_form", size=360, radius_px=120.0, center_px=(180.3, 179.6), phase_deg=100.0,
                            sun_azimuth_deg=120.0, surface=surface, optics=OpticsConfig(psf_sigma_px=1.0)))
    img = noise_free(sc)
    args = {"body": sc.body, "R_cam_from_body": sc.R_cam_from_body, "sun_dir_cam": sc.sun_dir_cam}
    fm = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=law), **args)
    phi = limb_azimuths(fm.raw.limb_points, sc.truth.ellipse)
    arc = (float(phi[0]), float(phi[-1]))
    wrong = fit_limb_profile(img, sc.truth.ellipse, arc, sc.camera, sc.sun_dir_cam, law.radiance_factor, 1.0, noise_dn=1.0)
    right = fit_limb_profile(img, sc.truth.ellipse, arc, sc.camera, sc.sun_dir_cam, form, 1.0, noise_dn=1.0, model=wrong.model)
    eps, floor = wrong.modes_px, right.modes_px  # against the true limb
    assert np.linalg.norm(eps) > 3e-3 and np.linalg.norm(floor) < 0.35 * np.linalg.norm(eps), (eps, floor)
    fit = fm.extraction.limb_offsets.fit
    lam, V = np.linalg.eigh(fit.form_cov_px2)
    change = floor - eps
    assert lam[1] < 1e-12 * lam[2] and np.sqrt(lam[2]) == pytest.approx(np.linalg.norm(change), rel=0.15), (lam, change)
    assert abs(V[:, 2] @ change) > 0.97 * np.linalg.norm(change)
    np.testing.assert_allclose(fm.extraction.limb_offsets.fit_cov_px2, fit.cov_px2 + fit.form_cov_px2, rtol=1e-12)
    with monkeypatch.context() as m:
        m.setattr(ReflectanceLaw, "variants", lambda self: ())
        bare = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=law), **args)
    assert bare.extraction.limb_offsets.fit.form_cov_px2 is None
    stated = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=surface.law), **args)
    assert surface.law.h_function == "1981" and stated.extraction.limb_offsets.fit.form_cov_px2 is None
    grown = fm.measurement.position_cov_cam_m2 - bare.measurement.position_cov_cam_m2
    assert np.all(np.linalg.eigvalsh(grown) > -1e-9 * np.trace(bare.measurement.position_cov_cam_m2))
    assert np.trace(grown) > 2.0 * np.trace(bare.measurement.position_cov_cam_m2)  # 3.6× here: the range mode
    lambertian = measure_image(0, img, sc.camera, ExtractionConfig(), photometry=Photometry(law=ReflectanceLaw("lambert")), **args)
    assert lambertian.extraction.limb_offsets.fit.form_cov_px2 is None
