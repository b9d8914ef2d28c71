"""The lit disk's albedo contrast and the limb-offset consider terms it gives (eq. C1, C2)."""

import dataclasses

import numpy as np
import pytest
from render_fixtures import noise_free

from opnav.limb import ExtractionConfig
from opnav.limb.ellipse_fit import sampson_distance
from opnav.measure import pipeline
from opnav.measure.albedo_contrast import correlation_length_px
from opnav.measure.measurement import measure_extraction
from opnav.measure.pipeline import (
    Photometry,
    albedo_offset_sigma,
    corrected_noise_model,
    measure_image,
    photometric_extract,
)
from opnav.photometry import ReflectanceLaw
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
from opnav.sim.render import OpticsConfig, SurfaceConfig


def _scene(amplitude: float, radius_px: float, seed: int):
    sc = build(LimbScenario("albedo", radius_px=radius_px, center_px=(512.3, 500.6), phase_deg=35.0, sun_azimuth_deg=40.0,
                            surface=SurfaceConfig(texture_amplitude=amplitude, texture_seed=seed), optics=OpticsConfig(psf_sigma_px=1.0)))
    return sc, noisy_image(sc, seed)


def _frame(amplitude: float, *, radius_px: float = 100.0, seed: int = 3, profile_fit: bool = True):
    sc, img = _scene(amplitude, radius_px, seed)
    fe = photometric_extract(img, sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                             sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law, profile_fit=profile_fit))
    return sc, fe.extraction


def _measured(amplitude: float, seed: int):
    """(scene, corrected extraction, its measurement, the measurement without the albedo term)."""
    sc, img = _scene(amplitude, 100.0, seed)
    fm = measure_image(0, img, sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                       sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law))
    e = fm.extraction
    unmeasured = dataclasses.replace(e, limb_offsets=dataclasses.replace(e.limb_offsets, albedo_contrast=float("nan")))
    without = measure_extraction(0, sc.camera, e, image=img, radii_m=sc.body.radii_m, R_cam_from_body=sc.R_cam_from_body,
                                 noise_model=corrected_noise_model(unmeasured), sun_dir_cam=sc.sun_dir_cam)
    return sc, e, fm.measurement, without


@pytest.mark.parametrize("amplitude", [0.1, 0.3])
def test_the_measured_contrast_is_the_rendered_albedo_contrast(amplitude):
    _, smooth = _frame(0.0)
    _, textured = _frame(amplitude)
    assert smooth.limb_offsets.albedo_contrast < 0.02  # image noise (box-averaged) and nothing else
    assert 0.6 * amplitude < textured.limb_offsets.albedo_contrast < 1.3 * amplitude


def test_a_disk_too_small_for_the_margins_has_no_contrast():
    _, tiny = _frame(0.2, radius_px=6.0)
    assert tiny.limb_offsets is None or np.isnan(tiny.limb_offsets.albedo_contrast)


@pytest.mark.parametrize("placement", ["offset model", "profile fit, full", "profile fit, rich"])
def test_the_offset_sigma_is_the_gain_times_the_contrast_scaled_by_radius_and_correlation_length(placement):
    """Eq. C2 with the constants of the placement that put the limb: the limb-profile fit's ``PROFILE_RICH_`` ones where it
    kept its fine albedo model (as the data choose on this textured frame), its ``PROFILE_`` ones for its other models,
    else the offset model's."""
    profile_fit = placement != "offset model"
    _, e = _frame(0.2, profile_fit=profile_fit)
    assert (e.limb_offsets.fit is not None) == profile_fit
    if profile_fit:
        assert e.limb_offsets.fit.model == "rich"
        fit = dataclasses.replace(e.limb_offsets.fit, model=placement.rsplit(" ", 1)[-1])
        e = dataclasses.replace(e, limb_offsets=dataclasses.replace(e.limb_offsets, fit=fit))
    c, lam = e.limb_offsets.albedo_contrast, e.limb_offsets.albedo_correlation_px
    radius = float(np.sqrt(np.prod(e.fit.ellipse.semi_axes_px)))
    prefix = {"offset model": "", "profile fit, full": "PROFILE_", "profile fit, rich": "PROFILE_RICH_"}[placement]
    (g0, g1), (beta0, beta1) = getattr(pipeline, f"{prefix}ALBEDO_OFFSET_GAIN"), getattr(pipeline, f"{prefix}ALBEDO_RADIUS_EXPONENT")
    delta0, delta1 = getattr(pipeline, f"{prefix}ALBEDO_LENGTH_EXPONENT")
    r = radius / pipeline.ALBEDO_REFERENCE_RADIUS_PX
    ell = lam / np.sqrt(6.0 * radius) / pipeline.ALBEDO_REFERENCE_LENGTH
    assert pipeline.ALBEDO_LENGTH_RANGE[0] < ell < pipeline.ALBEDO_LENGTH_RANGE[1]
    assert albedo_offset_sigma(e) == pytest.approx((g0 * c * r**-beta0 * ell**delta0, g1 * c * r**-beta1 * ell**delta1), rel=1e-12)
    unmeasured = dataclasses.replace(e, limb_offsets=dataclasses.replace(e.limb_offsets, albedo_contrast=float("nan")))
    assert albedo_offset_sigma(unmeasured) == (0.0, 0.0)
    no_length = dataclasses.replace(e, limb_offsets=dataclasses.replace(e.limb_offsets, albedo_correlation_px=float("nan")))
    assert albedo_offset_sigma(no_length) == pytest.approx((g0 * c * r**-beta0, g1 * c * r**-beta1), rel=1e-12)
    coarse = dataclasses.replace(e, limb_offsets=dataclasses.replace(e.limb_offsets, albedo_correlation_px=1e3))
    assert albedo_offset_sigma(coarse)[0] == pytest.approx(g0 * c * r**-beta0 * pipeline.ALBEDO_LENGTH_RANGE[1] ** delta0, rel=1e-12)


def _smooth_field(shape, sigma_px: float, seed: int) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    f = gaussian_filter(np.random.default_rng(seed).standard_normal(shape), sigma_px, mode="wrap")
    return f / f.std()


@pytest.mark.parametrize("sigma_px", [2.0, 4.0, 8.0])
def test_the_correlation_length_of_a_gaussian_field_is_twice_its_smoothing(sigma_px):
    """White noise smoothed by a Gaussian of σ has the autocorrelation exp(−d²/4σ²), 1/e at d = 2σ (eq. C3); on a disk
    mask, with a grid step of 1 or 2 px."""
    yy, xx = np.mgrid[0:240, 0:240]
    mask = (np.hypot(xx - 119.5, yy - 119.5) < 110).astype(np.float64)
    field = _smooth_field(mask.shape, sigma_px, 1)
    assert correlation_length_px(field * mask, mask, 1, 0.0) == pytest.approx(2.0 * sigma_px, rel=0.1)
    assert correlation_length_px((field * mask)[::2, ::2], mask[::2, ::2], 2, 0.0) == pytest.approx(2.0 * sigma_px, rel=0.12)


def test_the_correlation_length_discounts_the_box_averaged_image_noise():
    """A 3×3 box average of the pattern plus white noise of σ_n: with the noise's own autocorrelation (σ_n/3)² ×
    (3 − |Δu|)(3 − |Δv|)/9 taken out the length is the noise-free image's; left in, the noise's short correlation
    drags it far down."""
    import cv2

    yy, xx = np.mgrid[0:240, 0:240]
    mask = (np.hypot(xx - 119.5, yy - 119.5) < 110).astype(np.float64)
    field = 0.1 * _smooth_field(mask.shape, 3.0, 2)
    sigma_n = 0.3
    noisy = field + np.random.default_rng(3).normal(0.0, sigma_n, field.shape)
    clean = correlation_length_px(cv2.blur(field, (3, 3)) * mask, mask, 1, 0.0)
    with_noise = cv2.blur(noisy, (3, 3)) * mask
    assert correlation_length_px(with_noise, mask, 1, sigma_n / 3.0) == pytest.approx(clean, rel=0.15)
    assert correlation_length_px(with_noise, mask, 1, 0.0) < 0.6 * clean


def test_a_coarser_albedo_pattern_has_a_longer_measured_correlation_length():
    """On rendered textured disks (radius 100 px) the measured length grows with the texture scale (7 / 11 / 15 px at
    0.025 / 0.05 / 0.12 R), and with it the albedo term at a like contrast: the fine pattern averages out along the
    strip and the arc (``ALBEDO_LENGTH_EXPONENT``)."""
    lengths = []
    for scale in (0.025, 0.05, 0.12):
        sc = build(LimbScenario("albedo", radius_px=100.0, center_px=(512.3, 500.1), phase_deg=30.0, sun_azimuth_deg=40.0,
                                surface=SurfaceConfig(texture_amplitude=0.15, texture_seed=7, texture_scale=scale),
                                optics=OpticsConfig(psf_sigma_px=0.8)))
        e = photometric_extract(noisy_image(sc, 3), sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law)).extraction
        lengths.append(e.limb_offsets.albedo_correlation_px)
    assert lengths[0] < 0.8 * lengths[1] and lengths[1] < 0.85 * lengths[2], lengths
    assert 4.0 < lengths[0] and lengths[2] < 25.0, lengths


def test_the_stated_offset_sigma_covers_the_albedo_offsets_and_the_floor_never_lowers_it():
    """On textured frames (seeds the calibration did not draw) the stated σ₀ (the persistent pattern's share, eq. H6,
    and the albedo floor, eq. C2) covers the corrected limb's mean offset (RMS z 0.67 here with the Gaussian gains, 0.92 with
    the former Student-t scales; the share alone gives 0.99); the floor only ever raises a σ, and a smooth frame is left as it was."""
    z_with, z_without = [], []
    for seed in range(20, 26):
        sc, e, with_albedo, without = _measured(0.25, seed)
        inl = e.fit.inliers
        d = sampson_distance(sc.truth.conic, e.limb_points.uv_ideal_px[inl])
        n = e.limb_points.normal[inl]
        b0 = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n[:, 0], n[:, 1]]), d, rcond=None)[0][0]
        z_with.append(b0 / with_albedo.offset_sigma_px[0])
        z_without.append(b0 / without.offset_sigma_px[0])
        assert np.all(with_albedo.offset_sigma_px >= without.offset_sigma_px - 1e-12)
    rms_with, rms_without = np.sqrt(np.mean(np.square(z_with))), np.sqrt(np.mean(np.square(z_without)))
    assert rms_without >= rms_with and 0.5 < rms_with < 1.4, (rms_with, rms_without)
    _, smooth = _frame(0.0)
    plain = corrected_noise_model(dataclasses.replace(smooth, limb_offsets=dataclasses.replace(smooth.limb_offsets, albedo_contrast=float("nan"))))
    assert corrected_noise_model(smooth).bias_sigma_px == pytest.approx(plain.bias_sigma_px, abs=0.005)


def test_the_consider_terms_compare_profiles_on_the_same_tiles(monkeypatch):
    """A zero perturbation of the PSF gives a zero PSF term: the perturbed profile is compared with the unperturbed one
    on the same tiles, not with the correction's own denser profile (whose different pixel phases and smoothing would
    count as a PSF error); so with the law given the σ are the model floor alone."""
    sc, e = _frame(0.0)
    monkeypatch.setattr(pipeline, "PSF_RELATIVE_SIGMA", 0.0)
    sigma = pipeline.offset_uncertainty(e, sc.camera, ExtractionConfig(), sc.scenario.surface.law, None, sc.sun_dir_cam, "given")
    assert sigma == pytest.approx(pipeline.model_floor(e, sc.sun_dir_cam), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("law", ["lommel_seeliger", "hapke"])
def test_the_model_floor_covers_a_rimmed_crescents_residual_offsets(law):
    """Past 120° of phase the fast model leaves 0.001–0.004 px of mean offset on a bright-rimmed limb (noise-free
    crescents of this renderer at 128°; 0.03–0.07 px before session 12 read the profile at the fitted limb's normal with a
    tile at each end of the arc, 0.07–0.11 px before the tiles' offsets were trimmed means); the stated σ₀, σ₁ (model
    floor, PSF term) cover them within 2σ.  The floor's single 100–180° bin (0.026 / 0.071 px, from five frames below
    120°) left b₀ at 3–4σ."""
    largest = 0.0
    for azimuth in (150.0, 260.0):
        sc = build(LimbScenario("crescent_floor", size=420, radius_px=150.0, center_px=(210.3, 209.6), phase_deg=128.0,
                                sun_azimuth_deg=azimuth, surface=SurfaceConfig(reflectance=law), optics=OpticsConfig(psf_sigma_px=1.0)))
        img = noise_free(sc)
        e = photometric_extract(img, sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law)).extraction
        d = sampson_distance(sc.truth.conic, e.limb_points.uv_ideal_px)
        n = e.limb_points.normal
        b = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n[:, 0], n[:, 1]]), d, rcond=None)[0]
        s0, s1 = e.limb_offsets.sigma_px
        largest = max(largest, abs(b[0]))
        assert abs(b[0]) < 2.0 * s0 and np.hypot(b[1], b[2]) < 2.0 * s1, (azimuth, b, s0, s1)
    assert largest < 0.012  # what the model leaves on these crescents


def test_a_large_limb_gets_its_laws_model_floor_and_it_covers_the_residual_offsets():
    """The offset model (``Photometry(profile_fit=False)``).  Near zero phase the model leaves a lunar-Lambert limb −0.001 to −0.002 px of mean offset and a Lambert one
    +0.008–0.013 px (noise-free 150 px disks of this renderer, PSF known): the floor is the pooled radius law times the
    law's ``MODEL_FLOOR_LAW_SCALE`` (0.50× for lunar-Lambert, 1.87× for Lambert to 60°), the stated σ₀, σ₁ at least that
    and covering each disk's residual mean and first-harmonic offsets within 2σ (lunar-Lambert σ₀ 0.0024–0.0027 px, the
    pooled law's 0.0049 px; Lambert 0.015–0.016 px, mostly its PSF term)."""
    for law in ("lambert", "lunar_lambert"):
        k0, k1 = pipeline.MODEL_FLOOR_LAW_SCALE[law][0][1:]
        for k, (phase, centre) in enumerate([(2.0, (210.3, 209.6)), (15.0, (210.6, 210.1))]):
            sc = build(LimbScenario(f"large_{k}", size=420, radius_px=150.0, center_px=centre, phase_deg=phase,
                                    sun_azimuth_deg=70.0 * k, surface=SurfaceConfig(reflectance=law),
                                    optics=OpticsConfig(psf_sigma_px=1.0)))
            img = noise_free(sc)
            e = photometric_extract(img, sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                    sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law,
                                                                                      psf_sigma_px=1.0, profile_fit=False)).extraction
            radius = float(np.sqrt(np.prod(e.fit.ellipse.semi_axes_px)))
            p0, p1 = pipeline.radius_law_px(pipeline.MODEL_FLOOR_PX, phase, radius)
            assert pipeline.model_floor(e, sc.sun_dir_cam) == pytest.approx((k0 * p0, k1 * p1), rel=0.01), (law, phase)
            d = sampson_distance(sc.truth.conic, e.limb_points.uv_ideal_px)
            n = e.limb_points.normal
            b = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n[:, 0], n[:, 1]]), d, rcond=None)[0]
            s0, s1 = e.limb_offsets.sigma_px
            assert s0 >= k0 * p0 * 0.99 and s1 >= k1 * p1 * 0.99
            assert abs(b[0]) < 2.0 * s0 and np.hypot(b[1], b[2]) / np.sqrt(2.0) < 2.0 * s1, (law, phase, b, s0, s1)


def test_small_disks_get_the_model_floor_of_their_radius():
    """The offset model's (``Photometry(profile_fit=False)``) 1-D profiles lose accuracy as the limb's curvature over the operator window grows: on
    noise-free small disks of this renderer (radius 14–30 px, five laws, phase 20–118°; not the calibration's frames)
    the residual mean and first-harmonic offsets are, in RMS over the frames, 0.4–1.6 of the stated σ₀, σ₁ (the floor at
    their radius and the consider terms: 0.71 / 0.78); the floor of their law at the knee (40 px) and the same phases
    would leave them at 1.8 / 2.3σ (before session 14 the large-limb floor of their law: 2.0 / 1.4σ, and 3.3 / 2.3σ
    before session 13 fitted the profile to the tiles' points at their own azimuths)."""
    laws = ("lunar_lambert", "lommel_seeliger", "lambert", "minnaert", "hapke")
    z, z_large = [], []
    for k, (radius, phase) in enumerate([(14.0, 20.0), (18.0, 45.0), (22.0, 70.0), (26.0, 95.0), (30.0, 110.0),
                                         (24.0, 118.0), (20.0, 30.0), (24.0, 85.0), (28.0, 60.0), (17.0, 105.0)]):
        sc = build(LimbScenario(f"small_{k}", size=160, radius_px=radius, center_px=(80.3 + 0.1 * k, 79.6), phase_deg=phase,
                                sun_azimuth_deg=37.0 * k, surface=SurfaceConfig(reflectance=laws[k % 5]),
                                optics=OpticsConfig(psf_sigma_px=0.6 + 0.1 * (k % 6))))
        img = noise_free(sc)
        e = photometric_extract(img, sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                sun_dir_cam=sc.sun_dir_cam,
                                photometry=Photometry(law=sc.scenario.surface.law, profile_fit=False)).extraction
        assert e.limb_offsets is not None
        d = sampson_distance(sc.truth.conic, e.limb_points.uv_ideal_px)
        n = e.limb_points.normal
        b = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n[:, 0], n[:, 1]]), d, rcond=None)[0]
        s0, s1 = e.limb_offsets.sigma_px
        assert (s0, s1) >= pipeline.model_floor(e, sc.sun_dir_cam)
        z.append((b[0] / s0, np.hypot(b[1], b[2]) / np.sqrt(2.0) / s1))
        f0, f1 = pipeline.model_floor_px(phase, pipeline.FLOOR_KNEE_PX, laws[k % 5])
        z_large.append((b[0] / f0, np.hypot(b[1], b[2]) / np.sqrt(2.0) / f1))
    rms, rms_large = np.sqrt(np.mean(np.square(z), axis=0)), np.sqrt(np.mean(np.square(z_large), axis=0))
    assert np.all((rms > 0.4) & (rms < 1.6)), (rms, z)
    assert np.all(rms_large > 1.3), rms_large


def test_the_model_floor_takes_its_small_limb_slope_below_the_knee(monkeypatch):
    """``model_floor_px`` follows a (R/40)^(−γ) from the knee up and a (R/40)^(−γₛ) below it (one power law over 12–300 px
    left the 12–25 px frames of two other seeds at RMS z 1.3–1.9), continuous at the knee, scaled per law and phase bin by
    ``MODEL_FLOOR_LAW_SCALE`` (unscaled for a law it does not list)."""
    monkeypatch.setattr(pipeline, "MODEL_FLOOR_PX", ((180.0, 0.02, 0.5, 1.5, 0.01, 0.25, 2.0),))
    monkeypatch.setattr(pipeline, "MODEL_FLOOR_LAW_SCALE", {"lambert": ((60.0, 2.0, 0.5), (180.0, 3.0, 1.5))})
    knee = pipeline.FLOOR_KNEE_PX
    for radius, (s0, s1) in ((knee, (0.02, 0.01)), (2.0 * knee, (0.02 * 2.0**-0.5, 0.01 * 2.0**-0.25)),
                             (0.5 * knee, (0.02 * 2.0**1.5, 0.01 * 2.0**2.0)), (0.999999 * knee, (0.02, 0.01))):
        assert pipeline.model_floor_px(50.0, radius) == pytest.approx((s0, s1), rel=1e-5), radius
        assert pipeline.model_floor_px(50.0, radius, "lommel_seeliger") == pytest.approx((s0, s1), rel=1e-5), radius
        assert pipeline.model_floor_px(50.0, radius, "lambert") == pytest.approx((2.0 * s0, 0.5 * s1), rel=1e-5), radius
        assert pipeline.model_floor_px(100.0, radius, "lambert") == pytest.approx((3.0 * s0, 1.5 * s1), rel=1e-5), radius


def test_the_limb_profile_fits_floor_scales_with_the_psf_it_fitted(monkeypatch):
    """The limb-profile fit's floor rows carry κ₀, κ₁: σᵢ × (σ_PSF / 1 px)^κᵢ at the PSF σ the fit solved (its model error
    grows with the blur: on noise-free frames of this renderer the same scenes' first-harmonic offset 2–7× larger at 1.5
    px than at 0.5 px), the reference σ where none is given; the offset model's rows, with no such columns, do not
    scale."""
    monkeypatch.setattr(pipeline, "PROFILE_FLOOR_PX", ((180.0, 0.02, 0.5, 1.5, 0.01, 0.25, 2.0, 0.5, 1.5),))
    monkeypatch.setattr(pipeline, "PROFILE_FLOOR_LAW_SCALE", {})
    monkeypatch.setattr(pipeline, "MODEL_FLOOR_PX", ((180.0, 0.02, 0.5, 1.5, 0.01, 0.25, 2.0),))
    monkeypatch.setattr(pipeline, "MODEL_FLOOR_LAW_SCALE", {})
    knee = pipeline.FLOOR_KNEE_PX
    assert pipeline.model_floor_px(50.0, knee, profile_fit=True) == pytest.approx((0.02, 0.01))
    assert pipeline.model_floor_px(50.0, knee, profile_fit=True, psf_sigma_px=1.0) == pytest.approx((0.02, 0.01))
    for psf in (0.5, 1.5, 2.0):
        assert pipeline.model_floor_px(50.0, 2.0 * knee, profile_fit=True, psf_sigma_px=psf) == pytest.approx(
            (0.02 * 2.0**-0.5 * psf**0.5, 0.01 * 2.0**-0.25 * psf**1.5), rel=1e-9), psf
        assert pipeline.model_floor_px(50.0, 2.0 * knee, psf_sigma_px=psf) == pytest.approx((0.02 * 2.0**-0.5, 0.01 * 2.0**-0.25))


def test_the_limb_profile_fits_floor_covers_its_residual_offsets_small_and_large():
    """The limb-profile fit (the default) on noise-free disks of this renderer, 14–150 px, five laws, phase 20–118° (not
    the calibration's frames): its floor is ``PROFILE_FLOOR_PX`` × ``PROFILE_FLOOR_LAW_SCALE``, the stated σ₀, σ₁ at least
    that, and the residual mean and first-harmonic offsets in RMS over the frames within 0.3–1.6 of them (1.11 / 0.74 here);
    the offset model's floor, which the fit does not need, would state them 1.5 / 2.6× wider (0.74 / 0.29)."""
    laws = ("lunar_lambert", "lommel_seeliger", "lambert", "minnaert", "hapke")
    z, z_model = [], []
    for k, (radius, phase) in enumerate([(14.0, 20.0), (18.0, 45.0), (22.0, 70.0), (26.0, 95.0), (30.0, 110.0),
                                         (60.0, 118.0), (90.0, 30.0), (120.0, 85.0), (150.0, 60.0), (40.0, 105.0)]):
        size = int(2 * radius + 60)
        sc = build(LimbScenario(f"pf_floor_{k}", size=size, radius_px=radius, center_px=(size / 2 + 0.3 + 0.1 * k, size / 2 - 0.4),
                                phase_deg=phase, sun_azimuth_deg=37.0 * k, surface=SurfaceConfig(reflectance=laws[k % 5]),
                                optics=OpticsConfig(psf_sigma_px=0.6 + 0.1 * (k % 6))))
        e = photometric_extract(noise_free(sc), sc.camera, ExtractionConfig(), body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                                sun_dir_cam=sc.sun_dir_cam, photometry=Photometry(law=sc.scenario.surface.law)).extraction
        assert e.limb_offsets is not None and e.limb_offsets.fit_cov_px2 is not None, k
        radius_fit = float(np.sqrt(np.prod(e.fit.ellipse.semi_axes_px)))
        floor = pipeline.model_floor_px(phase, radius_fit, laws[k % 5], profile_fit=True, plain=e.limb_offsets.fit.model == "plain",
                                        psf_sigma_px=e.limb_offsets.psf_sigma_px)
        assert pipeline.model_floor(e, sc.sun_dir_cam) == pytest.approx(floor, rel=0.01)
        d = sampson_distance(sc.truth.conic, e.limb_points.uv_ideal_px)
        n = e.limb_points.normal
        b = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n[:, 0], n[:, 1]]), d, rcond=None)[0]
        s0, s1 = e.limb_offsets.sigma_px
        assert s0 >= 0.99 * floor[0] and s1 >= 0.99 * floor[1]
        z.append((b[0] / s0, np.hypot(b[1], b[2]) / np.sqrt(2.0) / s1))
        f0, f1 = pipeline.model_floor_px(phase, radius_fit, laws[k % 5])
        z_model.append((b[0] / f0, np.hypot(b[1], b[2]) / np.sqrt(2.0) / f1))
    rms, rms_model = np.sqrt(np.mean(np.square(z), axis=0)), np.sqrt(np.mean(np.square(z_model), axis=0))
    assert np.all((rms > 0.3) & (rms < 1.6)), (rms, z)
    assert np.all(rms_model < 0.8 * rms), (rms, rms_model)


def test_a_law_at_a_parameter_where_it_is_another_law_gets_that_laws_floor():
    """Lunar-Lambert with L = 0 and Minnaert with k = 1 are Lambert, lunar-Lambert with L = 1 Lommel–Seeliger: an
    estimated law at its range's end gets the floor scale of the law it is (the held-out Lambert full disk was fitted as
    lunar-Lambert L = 0, and its NEES went 1.3 → 4.2 on the lunar-Lambert scale); elsewhere its own."""
    cases = [(ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.0), "lambert"),
             (ReflectanceLaw("minnaert", minnaert_k=1.0), "lambert"),
             (ReflectanceLaw("lunar_lambert", lunar_lambert_L=1.0), "lommel_seeliger"),
             (ReflectanceLaw("lunar_lambert", lunar_lambert_L=0.4), "lunar_lambert"),
             (ReflectanceLaw("lunar_lambert"), "lunar_lambert"), (ReflectanceLaw("minnaert", minnaert_k=0.6), "minnaert"),
             (None, None)]
    for law, name in cases:
        assert pipeline.floor_law_name(law) == name, law
    mu0, mu = np.linspace(0.05, 1.0, 20), np.linspace(1.0, 0.05, 20)
    alpha = np.full(20, 0.3)
    lam = ReflectanceLaw("lambert").radiance_factor(mu0, mu, alpha)
    for law in (cases[0][0], cases[1][0]):  # the same shape as Lambert's, up to its scale
        r = law.radiance_factor(mu0, mu, alpha)
        np.testing.assert_allclose(r / r[0], lam / lam[0], rtol=1e-12)
    assert pipeline.model_floor_px(30.0, 150.0, "lambert", profile_fit=True) != pipeline.model_floor_px(
        30.0, 150.0, "lunar_lambert", profile_fit=True)


def test_a_small_crescents_band_contrast_tells_its_texture_and_its_term_covers_the_offsets(monkeypatch):
    """25 px Lommel–Seeliger crescents at 110° (PSF 1 px, this renderer, noisy), 12 % texture of 0.06 R, six texture
    draws: the lit disk gives no albedo contrast and the profile fit takes no gradient, so the texture's offsets are
    carried by eq. C4 on the band contrast c_b (eq. F3 of ``opnav.limb.profile_fit``).  c_b is 0.040–0.065 on the
    textured crescents and 0 on five of the same smooth ones (0.0023 on the sixth: one standard error is taken off), the term is eq. C4 exactly, its σ₀ covers the mean offsets (RMS z
    0.4–1.5; 0.48 here), and without it the mean centre NEES is 19.8 against 0.57 with it."""
    textured, smooth, z, nees_with, nees_without = [], [], [], [], []
    for k in range(6):
        for amp in (0.12, 0.0):
            sc = build(LimbScenario(f"t_band_{k}_{amp}", size=160, radius_px=25.0, center_px=(80.3, 79.6), phase_deg=110.0,
                                    sun_azimuth_deg=40.0 * k, optics=OpticsConfig(psf_sigma_px=1.0),
                                    surface=SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=amp, texture_seed=k,
                                                          texture_scale=0.06)))
            img = noisy_image(sc, k)
            args = {"body": sc.body, "R_cam_from_body": sc.R_cam_from_body, "sun_dir_cam": sc.sun_dir_cam,
                    "photometry": Photometry(law=sc.scenario.surface.law)}
            fm = measure_image(0, img, sc.camera, ExtractionConfig(), **args)
            e, fit = fm.extraction, fm.extraction.limb_offsets.fit
            assert fit is not None and not fit.gradient and np.isnan(e.limb_offsets.albedo_contrast)
            if amp == 0.0:
                smooth.append(fit.band_contrast)
                continue
            textured.append(fit.band_contrast)
            r = np.sqrt(np.prod(e.fit.ellipse.semi_axes_px)) / pipeline.ALBEDO_REFERENCE_RADIUS_PX
            s0, s1 = pipeline.albedo_offset_sigma(e)
            lit = pipeline.band_phase_factor(fit.phase_deg)
            g, beta, delta = (pipeline.PROFILE_BAND_ALBEDO_OFFSET_GAIN, pipeline.PROFILE_BAND_ALBEDO_RADIUS_EXPONENT,
                              pipeline.PROFILE_BAND_ALBEDO_PHASE_EXPONENT)
            assert fit.phase_deg == pytest.approx(110.0, abs=0.5)
            assert (s0, s1) == pytest.approx([g[i] * fit.band_contrast * r ** -beta[i] * lit ** delta[i] for i in (0, 1)], rel=1e-12)
            inl = e.fit.inliers
            n = e.limb_points.normal[inl]
            b = np.linalg.lstsq(np.column_stack([np.ones(len(n)), n]), sampson_distance(sc.truth.conic, e.limb_points.uv_ideal_px[inl]),
                                rcond=None)[0]
            z.append(b[0] / s0)
            for out, gain in ((nees_with, g), (nees_without, (0.0, 0.0))):
                with monkeypatch.context() as m:
                    m.setattr(pipeline, "PROFILE_BAND_ALBEDO_OFFSET_GAIN", gain)
                    meas = measure_image(0, img, sc.camera, ExtractionConfig(), **args).measurement
                err = meas.center_px - sc.truth.center_px
                out.append(float(err @ np.linalg.solve(meas.center_cov_px2, err)))
    assert min(textured) > 0.02 and max(smooth) < 0.1 * min(textured), (textured, smooth)  # eq. F3 less one standard error
    assert 0.4 < np.sqrt(np.mean(np.square(z))) < 1.5, z
    assert np.mean(nees_without) > 5.0 * np.mean(nees_with), (nees_with, nees_without)
