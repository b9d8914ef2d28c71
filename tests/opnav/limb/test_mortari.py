"""The Mortari pipeline (method ``mortari``): each algorithm against analytic truth, then end to end."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.special import ndtr

from opnav.limb.mortari.box_outliers import box_filter
from opnav.camera import Camera
from opnav.limb.circle_fit import Circle, pyramid_triads, ransac_circle, taubin_circle
from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb import extract, ExtractionConfig
from opnav.geometry import Ellipse
from opnav.limb.mortari.illumination import illumination
from opnav.image.image_derivative import image_gradient
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
from opnav.measure.measurement import measure_extraction
from opnav.measure.noise_models import MORTARI_NOISE
from opnav.limb import MortariOptions
from opnav.limb.mortari.pipeline import _band_pixels, mortari_stages
from opnav.limb.mortari.sigmoid_fit import fit_sigmoid


def _camel(x, y):
    """Six-hump camel-back function (eq. 21) and its analytic gradient."""
    f = x * x / 4 * (4 - 21 / 40 * x * x + x**4 / 8) + x * y / 4 + y * y * (y * y / 4 - 1)
    fx = 2 * x - 21 / 40 * x**3 + 3 / 16 * x**5 + y / 4
    fy = x / 4 + y**3 - 2 * y
    return f, fx, fy


@pytest.mark.parametrize("h", [0.05, 0.1])
def test_richardson_derivative_is_exact_on_the_camel_function(h):
    yy, xx = np.mgrid[0:60, 0:70] * h
    x, y = xx - 1.7, yy - 1.4
    f, fx, fy = _camel(x, y)
    inner = (slice(4, -4), slice(4, -4))
    g = image_gradient(f, h=h)
    # degree-6 polynomial: eq. 20 removes the h⁴ term and the h⁶ term vanishes (f⁽⁷⁾ = 0)
    np.testing.assert_allclose(g.d_du[inner], fx[inner], atol=1e-9)
    np.testing.assert_allclose(g.d_dv[inner], fy[inner], atol=1e-9)
    np.testing.assert_allclose(g.magnitude[inner], np.hypot(fx, fy)[inner], atol=1e-9)
    assert g.reach_px == 4 and np.all(g.d_du[:4] == 0)


def test_four_point_derivative_error_is_fourth_order():
    errs = []
    for h in (0.1, 0.05):
        yy, xx = np.mgrid[0:80, 0:80] * h
        x, y = xx - 1.0, yy - 1.0
        f, fx, _ = _camel(x, y)
        g = image_gradient(f, h=h, richardson=False)
        i, j = int(round(1.0 / h)), int(round(1.0 / h)) + int(round(0.8 / h))  # the point (x, y) = (0.8, 0)
        errs.append(abs(g.d_du[i, j] - fx[i, j]))
    assert errs[0] > 1e-6 and 12.0 < errs[0] / errs[1] < 20.0  # eq. 16: error ∝ h⁴ (ratio 16)


def test_derivative_rejects_bad_input():
    with pytest.raises(ValueError, match="2-D"):
        image_gradient(np.zeros(30))
    with pytest.raises(ValueError, match="smaller"):
        image_gradient(np.zeros((5, 40)))
    with pytest.raises(ValueError, match="NaN"):
        image_gradient(np.full((20, 20), np.nan))


def test_taubin_is_exact_on_noise_free_circle_points():
    t = np.linspace(0.3, 2.1, 40)  # a 100° arc
    c, r = np.array([321.7, -45.2]), 812.3
    uv = c + r * np.column_stack([np.cos(t), np.sin(t)])
    fit = taubin_circle(uv)
    np.testing.assert_allclose(fit.center_px, c, atol=1e-6)
    assert abs(fit.radius_px - r) < 1e-6
    assert not taubin_circle(uv[:2]) and "3" in taubin_circle(uv[:2]).reason
    assert not taubin_circle(np.column_stack([np.arange(10.0), 2 * np.arange(10.0)]))  # collinear


def test_pyramid_triads_never_repeat():
    tri = list(pyramid_triads(12))
    assert len(tri) == len(set(tri)) == 12 * 11 * 10 // 6
    assert all(i < j < k for i, j, k in tri)
    sweep = tri[:10]  # dj = dk = 1: within a sweep every index changes from one triad to the next
    assert all(a[p] != b[p] for a, b in zip(sweep, sweep[1:]) for p in range(3))


def test_ransac_rejects_injected_outliers():
    rng = np.random.default_rng(7)
    c, r = np.array([200.0, 150.0]), 90.0
    t = rng.uniform(0, 2 * np.pi, 300)
    good = c + (r + rng.normal(0, 0.3, t.size))[:, None] * np.column_stack([np.cos(t), np.sin(t)])
    bad = rng.uniform(50, 350, (120, 2))
    bad = bad[np.abs(np.hypot(*(bad - c).T) - r) > 8.0]  # outliers well off the circle
    pts = np.concatenate([bad[:30], good, bad[30:]])  # outliers first: the first triads are all bad
    res = ransac_circle(pts, n_tests=100, d_min_px=4.0)
    truth = np.r_[np.zeros(30, bool), np.ones(len(good), bool), np.zeros(len(bad) - 30, bool)]
    np.testing.assert_array_equal(res.inliers, truth)
    fit = taubin_circle(pts[res.inliers])
    assert np.linalg.norm(fit.center_px - c) < 0.1 and abs(fit.radius_px - r) < 0.1
    assert not ransac_circle(pts[:2])


def test_illumination_classes_and_lit_extent():
    los = np.array([0.0, 0.0, 1.0])
    f = 1000.0
    assert illumination(los, -los, 100.0, f).phase == "full"  # Sun behind the camera
    assert illumination(los, los, 100.0, f).phase == "new"
    a_m = np.arctan(100.0 / f)
    sun = lambda th: -np.array([np.sin(th), 0.0, np.cos(th)])  # r̂_s · r̂_o = cos ϑ  # noqa: E731
    edge = illumination(los, sun(a_m * 1.000001), 100.0, f)
    assert edge.phase == "gibbous" and abs(edge.lit_extent_px - 200.0) < 1e-3  # continuous with full
    far = illumination(los, sun(np.radians(60.0)), 1e-3, 1e6)
    assert abs(far.lit_extent_px / 1e-3 - 1.5) < 1e-6  # p_r (1 + cos ϑ) far away
    cres = illumination(los, sun(np.radians(120.0)), 1e-3, 1e6)
    assert cres.phase == "crescent" and abs(cres.lit_extent_px / 1e-3 - 0.5) < 1e-6


def test_box_filter_rejects_a_star_and_keeps_the_limb():
    yy, xx = np.mgrid[0:160, 0:160].astype(float)
    disk = 1000.0 / (1.0 + np.exp((np.hypot(xx - 60.0, yy - 80.0) - 40.0) / 0.5))
    star = 3000.0 * np.exp(-((xx - 130.0) ** 2 + (yy - 40.0) ** 2) / (2 * 0.8**2))
    img = 10.0 + disk + star
    g = image_gradient(img)
    limb = np.array([[100.0, 80.0], [60.0, 40.0], [20.0, 80.0]])
    ring = np.array([[131.0, 40.0], [130.0, 39.0], [129.0, 41.0]])
    uv = np.concatenate([limb, ring])
    gi = np.column_stack([g.d_du[uv[:, 1].astype(int), uv[:, 0].astype(int)], g.d_dv[uv[:, 1].astype(int), uv[:, 0].astype(int)]])
    res = box_filter(img, g.magnitude, gi, uv, background_dn=10.0, noise_sigma=0.1)
    np.testing.assert_array_equal(res.kept, [True, True, True, False, False, False])
    assert res.reason_counts["not_a_line"] == 3
    np.testing.assert_allclose(res.normal[:3], [[1, 0], [0, -1], [-1, 0]], atol=0.02)  # outward


@pytest.fixture(scope="module")
def du_circle():
    """Du's standard circle: exact pixel coverage of a radius-100 px disk (unit step)."""
    return build("du_circle")


@pytest.mark.parametrize("profile", ["gauss", "logistic"])
def test_csf_ls_recovers_the_blurred_disk(du_circle, profile):
    sc = du_circle
    # blurred by a σ = 1 px Gaussian (moves the half-level inward by σ²/2R = 0.005 px), noise variance 0.01
    img = gaussian_filter(sc.signal_e, 1.0) + np.random.default_rng(3).normal(0.0, 0.1, sc.signal_e.shape)
    ell = sc.truth.ellipse
    r_true = float(np.sqrt(np.prod(ell.semi_axes_px)))
    start = Circle(ell.center_px + [0.6, -0.4], r_true + 0.5)
    vv, uu = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    uv = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    near = np.abs(start.distance(uv)) < 5.0
    fit = fit_sigmoid(uv[near], img.ravel()[near], start, profile=profile, harmonics=0)
    assert np.linalg.norm(fit.shape.center_px - ell.center_px) < 0.02
    assert abs(fit.shape.radius_px - r_true) < 0.02
    assert abs(fit.step_dn - 1.0) < 0.02 and abs(fit.background_dn) < 0.01
    if profile == "gauss":  # the logistic's equal-variance σ is 0.1 px wider on this Gaussian edge
        assert abs(fit.edge_sigma_px - np.sqrt(1.0 + 1 / 12)) < 0.05  # PSF ⊕ pixel box
    assert np.all(np.sqrt(np.diag(fit.cov)) < 0.02)  # its own precision: ≈ 0.01 px at this noise


def test_csf_ls_ellipse_form_recovers_an_ellipse():
    yy, xx = np.mgrid[0:200, 0:220].astype(float)
    truth = Ellipse(np.array([110.3, 95.6]), np.array([80.0, 72.0]), 0.4)
    d = sampson_distance(truth.to_conic(), np.column_stack([xx.ravel(), yy.ravel()])).reshape(xx.shape)
    img = 5.0 + 100.0 * ndtr(-d / 1.1) + np.random.default_rng(2).normal(0, 0.5, d.shape)
    start = Ellipse(truth.center_px + [0.5, 0.5], truth.semi_axes_px * 1.005, truth.angle_rad)
    near = np.abs(d.ravel()) < 4.0
    fit = fit_sigmoid(np.column_stack([xx.ravel(), yy.ravel()])[near], img.ravel()[near], start)
    np.testing.assert_allclose(fit.shape.center_px, truth.center_px, atol=0.02)
    np.testing.assert_allclose(fit.shape.semi_axes_px, truth.semi_axes_px, atol=0.02)


@pytest.fixture(scope="module")
def small_full_disk():
    return build(LimbScenario("t_mfull", size=320, focal_px=4000.0, radius_px=90.0, center_px=(170.3, 150.6)))


@pytest.mark.parametrize("shape", [Circle(np.array([20.3, 61.7]), 35.2),  # partly outside the image
                                   Ellipse(np.array([70.4, 50.9]), np.array([40.5, 31.2]), 0.6)])
def test_band_pixels_are_every_pixel_near_the_curve_in_row_major_order(shape):
    h, w = 100, 130
    vv, uu = np.mgrid[0:h, 0:w]
    grid = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)  # row-major, as cv2.findNonZero
    d = shape.distance(grid) if isinstance(shape, Circle) else sampson_distance(shape.to_conic(), grid)
    np.testing.assert_array_equal(_band_pixels(shape, 4.0, (h, w)), grid[np.abs(d) < 4.0])


def test_end_to_end_full_disk(small_full_disk):
    sc = small_full_disk
    errs = []
    for seed in range(3):
        res = extract(noisy_image(sc, seed), sc.camera, ExtractionConfig(method="mortari"), sun_dir_cam=sc.sun_dir_cam,
                      body=sc.body, R_cam_from_body=sc.R_cam_from_body)
        assert res.status == "ok" and res.method == "mortari"
        errs.append(res.measurement.center_px - sc.truth.center_px)
        d = sampson_distance(sc.truth.conic, res.limb_points.uv_ideal_px[res.fit.inliers])
        assert abs(np.median(d)) < 0.15 and np.std(d) < 0.1  # points on the true limb (+ the photometric rim)
        assert set(res.timings_ms) >= {"gradient", "edges", "box_filter", "ransac", "csf_ls", "subpixel", "fit", "measure"}
    # measured: |e| ≤ 0.006 px on these seeds (docs/results/mortari.md); bound with margin
    assert np.max(np.linalg.norm(errs, axis=1)) < 0.02
    meas = measure_extraction(0, sc.camera, res, radii_m=sc.body.radii_m, R_cam_from_body=sc.R_cam_from_body,
                              noise_model=MORTARI_NOISE, gain_e_per_dn=sc.sensor.gain_e_per_dn)
    assert meas and np.linalg.norm(meas.position_cam_m - sc.r_cam_m) / np.linalg.norm(sc.r_cam_m) < 1e-3


def test_stages_record_the_paper_quantities(small_full_disk):
    sc = small_full_disk
    img = noisy_image(sc, 0)
    st = mortari_stages(img.astype(float), sc.camera, ExtractionConfig(method="mortari"), sun_dir_cam=sc.sun_dir_cam,
                        integer_dn=True)
    assert st.illumination.phase == "full" and abs(st.radius_guess_px - 90.0) < 3.0
    assert st.ransac.n_tests == 100 and st.ransac.inliers.sum() > 0.9 * st.box.kept.sum()
    assert np.linalg.norm(st.sigmoid.shape.center_px - sc.truth.ellipse.center_px) < 0.02


CAM = Camera(500.0, 500.0, 63.5, 47.5, 128, 96)


@pytest.mark.parametrize(
    "image, status",
    [
        (np.zeros((96, 128)), "no_body"),
        (100.0 + np.random.default_rng(0).normal(0, 2, (96, 128)), "no_body"),
        (np.where(np.arange(128)[None, :] < 64, 2000.0, 100.0) * np.ones((96, 1)), "not_a_circle"),  # a straight edge
        (np.zeros((96, 100)), "invalid_image"),
    ],
    ids=["blank", "noise", "straight_edge", "shape"],
)
def test_bad_input_returns_status_and_reason(image, status):
    res = extract(image, CAM, ExtractionConfig(method="mortari"))
    assert not res and res.status == status and res.reason


def test_new_phase_and_misuse():
    yy, xx = np.mgrid[0:96, 0:128]
    img = 100.0 + 2000.0 * ((xx - 64.0) ** 2 + (yy - 48.0) ** 2 <= 30.0**2)
    res = extract(img, CAM, ExtractionConfig(method="mortari"), sun_dir_cam=[0.0, 0.0, 1.0])  # Sun behind the body
    assert res.status == "no_body" and "new" in res.reason
    with pytest.raises(ValueError, match="profile"):
        MortariOptions(profile="tanh")


def test_end_to_end_oblate_body_uses_the_ellipse_form():
    sc = build(LimbScenario("t_mobl", size=320, focal_px=4000.0, body="Jupiter", radius_px=90.0, center_px=(160.2, 150.7),
                            phase_deg=30.0, euler_deg=(70.0, 20.0, 30.0)))
    img = noisy_image(sc, 0)
    st = mortari_stages(img.astype(float), sc.camera, ExtractionConfig(method="mortari"), sun_dir_cam=sc.sun_dir_cam,
                        body=sc.body, R_cam_from_body=sc.R_cam_from_body, integer_dn=True)
    assert isinstance(st.sigmoid.shape, Ellipse) and st.illumination.phase == "gibbous"
    true_axes = sc.truth.ellipse.semi_axes_px
    assert true_axes[0] - true_axes[1] > 3.0  # 6.5 % flattening: a circle would be off by px
    res = extract(img, sc.camera, ExtractionConfig(method="mortari"), sun_dir_cam=sc.sun_dir_cam, body=sc.body,
                  R_cam_from_body=sc.R_cam_from_body)
    # measured 0.048–0.062 px on seeds 0–4 (du: 0.052–0.065): the lunar-Lambert rim offset on a partial arc
    assert res and np.linalg.norm(res.measurement.center_px - sc.truth.center_px) < 0.1
