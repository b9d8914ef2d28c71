"""Zhang et al. 2019 synchronous star + limb extraction: energy deviation, star detection, limb method ``zhang``.

Truth is analytic: pixel-integrated Gaussians and blurred steps from erf, stars drawn by
``opnav.sim.starfield.draw_stars`` at known centres, limbs from ``opnav.geometry.limb_truth``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.special import erf

from opnav.image.directional_derivative import hessian, hessian_at, sdd, sdd_extrema, sdd_extrema_in
from opnav.image.energy_deviation import edge_center, energy_center, energy_center_gradient, quadratic_edge
from opnav.sim.limb_scenarios import SCENARIOS, build, noisy_image
from opnav.measure.limb_noise import estimate_noise_dn
from opnav.image.ring_filter import ring_filter, ring_kernel, ring_noise_gain
from opnav.sim.starfield import draw_stars
from opnav.stars.detect import detect_stars, StarOptions


def _gauss_pixels(k, x0, sigma):
    s = np.sqrt(2.0) * sigma
    return 0.5 * (erf((k + 0.5 - x0) / s) - erf((k - 0.5 - x0) / s))


def _blurred_step(k, x0, sigma, n_sub=400):
    """Pixel-integrated erf step rising at x0 (exact to the sub-sampling, 1/n_sub² of a px)."""
    t = k[..., None] + (np.arange(n_sub) + 0.5) / n_sub - 0.5
    return (0.5 * (1.0 + erf((t - x0[..., None, None] if np.ndim(x0) else t - x0) / (np.sqrt(2.0) * sigma)))).mean(axis=-1)


# ---------------------------------------------------------------- building blocks


def test_ring_filter_removes_planes_and_keeps_stars():
    k = ring_kernel(3)
    assert k.shape == (5, 5) and k.sum() == 0 and k[2, 2] == 16
    assert ring_noise_gain(3) == pytest.approx(np.sqrt(16**2 + 16))
    vv, uu = np.mgrid[0:40, 0:40].astype(float)
    plane = 100.0 + 0.7 * uu - 1.3 * vv
    assert np.abs(ring_filter(plane)[3:-3, 3:-3]).max() < 1e-9
    img = plane.copy()
    draw_stars(img, [[20.3, 19.6]], [1000.0], 0.7)
    conv = ring_filter(img)
    assert np.unravel_index(np.argmax(conv), conv.shape) == (20, 20)


def test_sdd_extrema_are_the_directional_extremes():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 30))
    ixx, iyy, ixy = hessian(a)
    assert all(np.allclose(x[[5, 9], [7, 3]], y) for x, y in zip((ixx, iyy, ixy), hessian_at(a, np.array([7, 3]), np.array([5, 9]))))
    theta = np.linspace(0, np.pi, 721)[:, None, None]
    d = sdd(ixx, iyy, ixy, theta)
    smax, smin = sdd_extrema(ixx, iyy, ixy)
    assert np.allclose(d.max(axis=0), smax, atol=1e-4 * np.abs(smax).max())
    assert np.allclose(d.min(axis=0), smin, atol=1e-4 * np.abs(smin).max())


@pytest.mark.parametrize("border", [True, False])
def test_sdd_extrema_in_a_mask_are_bitwise_the_full_image_ones(border):
    rng = np.random.default_rng(1)
    a = ring_filter(rng.normal(1000.0, 30.0, (41, 37)) + 500.0 * (rng.random((41, 37)) > 0.5))
    mask = rng.random(a.shape) > 0.6
    mask[0], mask[-1], mask[:, 0], mask[:, -1] = border, border, border, border  # the replicated border too
    smax, smin = sdd_extrema(*hessian(a))
    bmax, bmin = sdd_extrema_in(a, mask)
    assert np.array_equal(bmax[mask], smax[mask]) and np.array_equal(bmin[mask], smin[mask])
    assert not bmax[~mask].any() and not bmin[~mask].any()
    with pytest.raises(ValueError, match="mask"):
        sdd_extrema_in(a, mask[1:])


@pytest.mark.parametrize("sigma", [0.5, 0.671, 0.8])
def test_energy_center_exact_on_pixel_integrated_gaussian(sigma):
    k = np.arange(-3, 4)
    x0 = np.linspace(-0.5, 0.5, 41)
    x1, s, ok = energy_center(_gauss_pixels(k[None], x0[:, None], sigma) * 1234.0)
    assert ok.all()
    assert np.abs(x1 - x0).max() < 2e-4  # exact up to the tail lost beyond ±3.5 px: measured 6e-10 (σ 0.5), 9e-5 (0.8)
    assert np.allclose(s, sigma, atol=1e-4)


@pytest.mark.parametrize("sigma", [0.5, 0.8, 1.0])
def test_edge_center_unbiased_on_blurred_step(sigma):
    k = np.arange(-4, 5)
    x0 = np.linspace(-0.5, 0.5, 21)
    prof = np.stack([_blurred_step(k, x, sigma) for x in x0]) * 3000.0 + 50.0
    x1, _, ok = edge_center(prof)
    assert ok.all()
    assert np.abs(x1 - x0).max() < 0.008  # measured 0.0070 (σ 0.5), 0.0023 (0.8), 0.0059 (1.0)
    x1r, _, _ = edge_center(prof[:, ::-1])  # falling step: mirrored position
    assert np.allclose(x1r, -x1, atol=1e-12)


def test_energy_center_tail_floor_keeps_boundary_stars():
    p = _gauss_pixels(np.arange(-3, 4), 0.45, 0.671) * 1000.0
    p[:3] = [-3.0, -2.0, -1.0]  # noise has driven the far tail below zero
    x1, _, ok = energy_center(p)
    assert not ok  # the paper's eq. 19–22 have no solution
    x1, _, ok = energy_center(p, tail_floor=0.01)
    assert ok and 0.4 < x1 < 0.6  # bounded near the boundary (measured 0.515; truth 0.45)
    assert np.all(np.isfinite(energy_center_gradient(p, tail_floor=0.01)))
    x_ok, _, _ = energy_center(_gauss_pixels(np.arange(-3, 4), 0.2, 0.671), tail_floor=0.01)
    assert x_ok == pytest.approx(0.2, abs=1e-4)  # the floor does not touch a star with both tails


def test_energy_center_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    p = _gauss_pixels(np.arange(-3, 4), 0.27, 0.8) * 1000.0 + rng.normal(0, 2, 7)
    g = energy_center_gradient(p)
    eye = np.eye(7) * 1e-4
    num = (energy_center(p + eye)[0] - energy_center(p - eye)[0]) / 2e-4
    assert np.allclose(g, num, rtol=1e-5, atol=1e-9)


def test_quadratic_edge_recovers_the_curve():
    a, b, c = 0.03, -0.4, 0.21
    # pixel averages of y = a x² + b x + c over the three columns (eq. 29–31)
    avg = [a * (x1**3 - x0**3) / 3 + b * (x1**2 - x0**2) / 2 + c for x0, x1 in ((-1.5, -0.5), (-0.5, 0.5), (0.5, 1.5))]
    assert np.allclose(quadratic_edge(*avg), (a, b, c), atol=1e-12)


def test_energy_center_rejects_bad_shapes_and_flags_no_signal():
    with pytest.raises(ValueError, match="odd last axis"):
        energy_center(np.ones((3, 6)))
    x1, s, ok = energy_center(np.zeros((2, 7)))
    assert not ok.any() and np.isnan(x1).all()


# ---------------------------------------------------------------- stars


def _star_field(seed, flux, sigma, noise, n=150, size=400):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(8, size - 8, (n, 2))
    img = np.full((size, size), 200.0)
    draw_stars(img, uv, np.full(n, flux), sigma)
    img += rng.normal(0.0, noise, img.shape)
    d, _ = cKDTree(uv).query(uv, 2)
    return img, uv, d[:, 1] > 9.0  # isolated truth stars (no neighbour in the template)


@pytest.mark.parametrize("sigma, bound", [(0.671, 0.022), (1.0, 0.032)])
def test_star_centroids_against_drawn_truth(sigma, bound):
    noise, flux = 5.0, 2000.0
    errs, nees, found, isolated, false = [], [], 0, 0, 0
    for seed in range(3):
        img, uv, iso = _star_field(seed, flux, sigma, noise)
        det = detect_stars(img, noise_dn=noise)
        dist, idx = cKDTree(uv).query(det.uv_px)
        match = dist < 1.5
        false += int((~match).sum())
        good = match & iso[idx]
        e = det.uv_px[good] - uv[idx[good]]
        errs.append(e)
        nees.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(det.cov_px2[good]), e))
        found += len(set(idx[good]))
        isolated += int(iso.sum())
        assert det.uv_px.shape == (len(det), 2) and det.cov_px2.shape == (len(det), 2, 2)
        assert np.all(np.diff(det.flux_dn) <= 0)
    e = np.concatenate(errs)
    rms = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    assert false == 0
    assert found == isolated  # flux 2000 DN at σ_n 5 DN: every isolated star
    assert rms < bound  # measured 0.017 (σ 0.671) and 0.027 (σ 1.0); the paper's plain mean (eq. 23): 0.032, 0.031
    assert np.abs(e.mean(axis=0)).max() < 0.006
    assert 0.8 < np.mean(np.concatenate(nees)) / 2 < 1.25  # propagated covariance is consistent (measured 0.97–1.02)


def test_star_flux_and_snr():
    img, uv, iso = _star_field(7, 5000.0, 0.8, 3.0)
    det = detect_stars(img, noise_dn=3.0)
    assert np.median(det.flux_dn) == pytest.approx(5000.0, rel=0.01)
    assert np.median(det.snr) == pytest.approx(5000.0 / (3.0 * np.sqrt(49 + 49**2 / 32)), rel=0.01)


def test_no_stars_on_a_starless_disk_with_hot_pixels():
    s = replace(SCENARIOS["stars_hot_pixels"], size=384, radius_px=90.0, center_px=(190.3, 200.8), n_stars=0,
                hot_pixel_fraction=3e-3)
    sc = build(s)
    for seed in range(2):
        img = noisy_image(sc, seed)
        det = detect_stars(img, noise_dn=estimate_noise_dn(img), gain_e_per_dn=sc.sensor.gain_e_per_dn)
        assert len(det) == 0, det.uv_px


def test_stars_next_to_the_disk_are_found_and_not_limb():
    s = replace(SCENARIOS["stars_hot_pixels"], size=384, radius_px=90.0, center_px=(190.3, 200.8), n_stars=30)
    sc = build(s)
    img = noisy_image(sc, 0)
    uv = sc.camera.project(sc.stars_dir_cam)
    det = detect_stars(img, noise_dn=estimate_noise_dn(img), gain_e_per_dn=sc.sensor.gain_e_per_dn,
                       saturation_dn=4095)
    dist, idx = cKDTree(uv).query(det.uv_px)
    assert np.all(dist < 0.2)  # every detection is a rendered star (none on the limb or the disk)
    r_limb = np.linalg.norm(uv - sc.truth.center_px, axis=1) - s.radius_px
    nearest, _ = cKDTree(uv).query(uv, 2)
    visible = (r_limb > 6.0) & (nearest[:, 1] > 9.0)  # off the disk, no other star in the 9 × 9 window
    assert len(set(idx[visible[idx]])) >= visible.sum() - 1  # measured 21 of 22: a hot pixel on one star's wing
    ok = ~det.saturated
    e = det.uv_px[ok] - uv[idx[ok]]
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.03


def test_exclude_mask_and_bad_input():
    img, uv, _ = _star_field(1, 3000.0, 0.8, 4.0)
    mask = np.zeros(img.shape, dtype=bool)
    mask[:, :200] = True
    det = detect_stars(img, noise_dn=4.0, exclude_mask=mask)
    assert len(det) > 0 and np.all(det.peak_px[:, 0] >= 200)
    with pytest.raises(ValueError, match="noise_dn"):
        detect_stars(img, noise_dn=0.0)
    with pytest.raises(ValueError, match="exclude_mask shape"):
        detect_stars(img, noise_dn=4.0, exclude_mask=mask[:10])
    with pytest.raises(ValueError, match="2-D"):
        detect_stars(img[None], noise_dn=4.0)
    bad = img.copy()
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        detect_stars(bad, noise_dn=4.0)
    with pytest.raises(ValueError, match="min_pixels"):
        StarOptions(min_pixels=10)
    assert len(detect_stars(np.zeros((5, 5)), noise_dn=1.0)) == 0


# ---------------------------------------------------------------- limb (method "zhang")

from opnav.limb import extract, ExtractionConfig, METHODS  # noqa: E402

from opnav.measure.noise_models import ZHANG_NOISE  # noqa: E402
from opnav.limb.ellipse_fit import sampson_distance  # noqa: E402
from opnav.measure.limb_noise import EdgeNoiseModel  # noqa: E402


def _small(name, **kw):
    return build(replace(SCENARIOS[name], size=384, radius_px=120.0, center_px=(190.3, 200.7), **kw))


def test_zhang_limb_centre_on_rendered_full_disk():
    sc = _small("full_1024")
    errs = []
    for seed in range(3):
        res = extract(noisy_image(sc, seed), sc.camera, ExtractionConfig(method="zhang"), sun_dir_cam=sc.sun_dir_cam,
                      body=sc.body, R_cam_from_body=sc.R_cam_from_body)
        assert res, res.reason
        assert res.method == "zhang" and res.limb_points.method == "zhang"
        assert {"segmentation", "edges", "subpixel", "fit", "measure"} <= set(res.timings_ms)
        lp = res.limb_points
        assert lp.uv_px.shape[0] > 0.9 * 2 * np.pi * 120  # the whole limb (measured 1.16 points per px of arc)
        d = sampson_distance(sc.truth.conic, lp.uv_ideal_px[res.fit.inliers])
        assert 0.0 < np.median(d) < 0.06  # the lunar-Lambert bright rim puts the edge outside: measured 0.027 px
        assert np.all(np.abs(lp.blur_px - 0.8) < 0.1)  # PSF σ 0.8 px
        assert np.allclose(np.linalg.norm(lp.normal, axis=1), 1.0)
        errs.append(res.measurement.center_px - sc.truth.center_px)
    assert np.sqrt(np.mean(np.sum(np.square(errs), axis=1))) < 0.006  # measured 0.0016 px (du: 0.0021)


def test_zhang_crescent_keeps_the_lit_limb_only():
    sc = _small("crescent_120")
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(method="zhang"), sun_dir_cam=sc.sun_dir_cam,
                  body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert res, res.reason
    d = sampson_distance(sc.truth.conic, res.limb_points.uv_ideal_px)
    assert np.mean(np.abs(d) < 0.5) > 0.97  # no terminator points
    assert np.linalg.norm(res.measurement.center_px - sc.truth.center_px) < 0.03  # measured 0.008 (du: ≈ 0.13 at 1024²)


def test_zhang_stars_next_to_the_limb_are_not_limb_points():
    sc = _small("stars_hot_pixels", n_stars=60)
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(method="zhang"), sun_dir_cam=sc.sun_dir_cam,
                  body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    assert res, res.reason
    stars = sc.camera.project(sc.stars_dir_cam)
    r_star = np.linalg.norm(stars - sc.truth.center_px, axis=1) - 120.0
    near = stars[(r_star > 1.0) & (r_star < 8.0)]  # stars just outside the disk
    assert near.shape[0] >= 1
    dist, _ = cKDTree(near).query(res.limb_points.uv_px)
    assert np.all(dist > 2.0)  # measured: nearest limb point 4.7 px from such a star
    d = sampson_distance(sc.truth.conic, res.limb_points.uv_ideal_px[res.fit.inliers])
    assert np.abs(d).max() < 0.5


def test_star_search_only_near_the_limb_finds_the_same_stars_there():
    from opnav.limb.zhang.pipeline import _far_from

    s = replace(SCENARIOS["stars_hot_pixels"], size=384, radius_px=90.0, center_px=(190.3, 200.8), n_stars=60)
    sc = build(s)
    img = noisy_image(sc, 0).astype(np.float64)
    noise = estimate_noise_dn(img)
    every = detect_stars(img, noise_dn=noise)
    limb = np.rint(every.uv_px[::2]) + np.array([3.0, 1.0])  # candidate pixels 3.2 px from every other star
    some = detect_stars(img, noise_dn=noise, exclude_mask=_far_from(limb, img.shape, 4.0))

    def near(det):
        d, _ = cKDTree(limb).query(det.uv_px)
        return det.uv_px[d < 4.0]

    assert near(every).shape[0] >= 1  # the case is exercised: stars within 4 px of the limb
    assert len(some) < len(every)  # and the far ones were not searched
    np.testing.assert_array_equal(near(some), near(every))


def test_zhang_repairs_hot_pixels_without_touching_the_callers_image():
    sc = _small("stars_hot_pixels", hot_pixel_fraction=5e-3)
    img = noisy_image(sc, 0).astype(np.float64)  # float64 input: extract's validated copy must still be a copy
    before = img.copy()
    res = extract(img, sc.camera, ExtractionConfig(method="zhang"), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                  R_cam_from_body=sc.R_cam_from_body)
    assert res, res.reason
    np.testing.assert_array_equal(img, before)


def test_zhang_bad_input_is_a_failure_value():
    sc = _small("full_1024")
    cfg = ExtractionConfig(method="zhang")
    assert "zhang" in METHODS
    res = extract(np.zeros((sc.camera.height, sc.camera.width), np.uint16), sc.camera, cfg)
    assert not res and res.status == "no_body"
    res = extract(np.zeros((10, 10)), sc.camera, cfg)
    assert not res and res.status == "invalid_image" and "shape" in res.reason
    img = noisy_image(sc, 0).astype(np.float64)
    img[5, 5] = np.nan
    res = extract(img, sc.camera, cfg)
    assert not res and res.status == "invalid_image" and "NaN" in res.reason
    flat_sky = np.full((sc.camera.height, sc.camera.width), 100.0) + np.random.default_rng(0).normal(0, 2, (384, 384))
    res = extract(flat_sky, sc.camera, cfg)
    assert not res and res.status == "no_body"


def test_limb_options_reject_bad_values():
    from opnav.limb import ZhangOptions

    with pytest.raises(ValueError, match="edge_level"):
        ZhangOptions(edge_level=1.5)
    with pytest.raises(ValueError, match="probe_px"):
        ZhangOptions(probe_px=0)
    with pytest.raises(ValueError, match="extreme_px"):
        ZhangOptions(extreme_px=0.4)


def test_zhang_noise_model_is_calibrated():
    assert isinstance(ZHANG_NOISE, EdgeNoiseModel)
    assert ZHANG_NOISE.window_px == 3.0 and ZHANG_NOISE.efficiency > 1.0 and ZHANG_NOISE.bias_sigma_px > 0
