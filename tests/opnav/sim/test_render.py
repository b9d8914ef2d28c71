import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from opnav.bodies import body_from_radii, get_body
from opnav.camera import Camera
from opnav.geometry import conic_residual, limb_truth, ray_ellipsoid
from opnav.sim.render import (
    OpticsConfig,
    SurfaceConfig,
    _limb_distance,
    _scene,
    render_coverage,
    render_frame,
    render_signal,
)
from opnav.sim.sensor import SensorConfig

SUN_1AU = 1.495978707e11


def _analytic_coverage(conic, cols, rows, n=200):
    """Covered fraction of each pixel by dense n×n sampling of xᵀCx < 0 (the exact limb conic)."""
    g = (np.arange(n) + 0.5) / n - 0.5
    gu, gv = np.meshgrid(g, g)
    out = np.empty(cols.size)
    for i, (c, r) in enumerate(zip(cols, rows)):
        uv = np.stack([c + gu.ravel(), r + gv.ravel()], axis=-1)
        out[i] = np.mean(conic_residual(conic, uv) < 0)
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_limb_pixel_coverage_matches_exact_conic(seed):
    rng = np.random.default_rng(seed)
    cam = Camera(900.0, 930.0, 80.3, 77.9, 170, 160)
    body = get_body("jupiter")  # 6.5 % oblate
    R = Rotation.random(random_state=seed).as_matrix()
    direction = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), 1.0])
    rho = body.radii_m[0] / np.sin(rng.uniform(35.0, 55.0) / cam.fx)
    r = rho * direction / np.linalg.norm(direction)
    cov = render_coverage(cam, body, R, r)
    truth = limb_truth(cam, body.radii_m, R, r)
    rows, cols = np.nonzero((cov > 0) & (cov < 1))
    assert cols.size > 200
    exact = _analytic_coverage(truth.conic, cols, rows)
    assert np.abs(cov[rows, cols] - exact).max() < 0.01
    # pixels the renderer calls full or empty really are
    inside = conic_residual(truth.conic, np.stack(np.meshgrid(np.arange(cam.width), np.arange(cam.height)), -1)) < 0
    assert np.all(cov[inside & (cov < 1)] > 0)
    assert np.isclose(cov.sum(), np.pi * np.prod(truth.ellipse.semi_axes_px), rtol=1e-4)


def test_fast_discriminant_equals_ray_ellipsoid():
    cam = Camera(500.0, 520.0, 64.0, 60.0, 128, 120, dist=(-0.05, 0.01, 1e-4, -2e-4, 0.0))
    body = get_body("mars")
    R = Rotation.random(random_state=3).as_matrix()
    r = np.array([2e5, -1e5, 3e7])
    scene = _scene(cam, body, R, r, np.array([0.0, 0.0, -1.0]), SUN_1AU, SurfaceConfig(), OpticsConfig(), 1.0, 1.0)
    uv = np.random.default_rng(0).uniform(0, 128, size=(500, 2))
    x, y, _, f, b, _, _, _ = _limb_distance(cam, scene, uv[:, 0], uv[:, 1])
    d = np.stack([x, y, np.ones_like(x)], axis=-1)
    assert np.allclose(d / np.linalg.norm(d, axis=1, keepdims=True), cam.pixel_to_ray(uv), atol=1e-12)
    _, disc = ray_ellipsoid(d, body.shape_matrix(R), r)
    assert np.allclose(f, disc, rtol=1e-9, atol=1e-12 * np.abs(disc).max())


def test_border_and_box_do_not_change_the_result():
    """A body cut by the image border renders the same as in a wider image (PSF padding)."""
    body = get_body("moon")
    R = Rotation.from_euler("zyx", [20, 10, 5], degrees=True).as_matrix()
    sun = np.array([0.6, 0.0, -0.8])
    small = Camera(800.0, 800.0, 60.0, 50.0, 100, 100)
    wide = Camera(800.0, 800.0, 60.0, 50.0, 180, 100)
    r = np.array([0.06, 0.0, 1.0]) * (body.radii_m[0] / np.sin(30.0 / 800.0))  # centre near u = 108
    kw = dict(surface=SurfaceConfig(), optics=OpticsConfig(psf_sigma_px=1.5), exposure_s=1e-4)
    a, _ = render_signal(small, body, R, r, sun, SUN_1AU, **kw)
    b, _ = render_signal(wide, body, R, r, sun, SUN_1AU, **kw)
    assert a[:, -1].max() > 0.5 * a.max()  # the border really cuts the disk
    np.testing.assert_allclose(a, b[:, :100], rtol=1e-12, atol=1e-9 * a.max())


def test_body_larger_than_image_and_outside_image():
    cam = Camera(400.0, 400.0, 31.5, 31.5, 64, 64)
    body = get_body("moon")
    r_close = np.array([0.0, 0.0, 4.0 * body.radii_m[0]])  # apparent radius ~100 px > image
    sig, _ = render_signal(cam, body, np.eye(3), r_close, np.array([0.0, 0.0, -1.0]), SUN_1AU,
                           surface=SurfaceConfig(), optics=OpticsConfig(), exposure_s=1e-5)
    assert sig.min() > 0.5 * sig.max()
    r_away = np.array([5.0, 0.0, 1.0]) * 50 * body.radii_m[0]
    sig, _ = render_signal(cam, body, np.eye(3), r_away, np.array([0.0, 0.0, -1.0]), SUN_1AU,
                           surface=SurfaceConfig(), optics=OpticsConfig(), exposure_s=1e-5)
    assert not sig.any()


def _star_scene():
    cam = Camera(600.0, 600.0, 99.5, 89.5, 200, 180)
    body = get_body("europa")
    r = np.array([0.0, 0.0, body.radii_m[0] / np.sin(25.0 / 600.0)])
    rng = np.random.default_rng(7)
    gu, gv = np.meshgrid(np.arange(20.0, 190.0, 25.0), np.arange(20.0, 170.0, 25.0))  # well separated
    uv = np.column_stack([gu.ravel(), gv.ravel()]) + rng.uniform(-2.0, 2.0, size=(gu.size, 2))
    uv = uv[np.hypot(uv[:, 0] - 99.5, uv[:, 1] - 89.5) > 45]  # clear of the disk and its PSF
    uv = np.vstack([uv, [[99.5, 89.5], [104.0, 92.0]]])  # two stars behind the body
    dirs = cam.pixel_to_ray(uv)
    mags = rng.uniform(3.0, 7.0, len(uv))
    return cam, body, r, uv, dirs, mags


def test_stars_centroid_flux_and_occultation():
    cam, body, r, uv, dirs, mags = _star_scene()
    optics = OpticsConfig(psf_sigma_px=0.9)
    sun = np.array([0.0, 0.0, -1.0])
    sig, stars = render_signal(cam, body, np.eye(3), r, sun, SUN_1AU, surface=SurfaceConfig(), optics=optics,
                               exposure_s=0.01, quantum_efficiency=0.7, stars_dir_cam=dirs, stars_mag=mags,
                               stars_dir_inertial=dirs)
    body_only, none = render_signal(cam, body, np.eye(3), r, sun, SUN_1AU, surface=SurfaceConfig(), optics=optics,
                                    exposure_s=0.01, quantum_efficiency=0.7)
    assert none is None
    assert len(stars.flux_e) == len(uv) - 2  # the two occulted ones are absent
    np.testing.assert_allclose(stars.uv_px, uv[:-2], atol=1e-9)
    expected = 8.8e9 * 10 ** (-0.4 * mags[:-2]) * optics.aperture_area_m2 * 0.8 * 0.7 * 0.01
    np.testing.assert_allclose(stars.flux_e, expected, rtol=1e-12)
    star_img = sig - body_only
    assert np.abs(star_img[80:100, 90:110]).max() < 1e-9 * sig.max()  # nothing drawn behind the body
    for (u0, v0), flux in zip(stars.uv_px, stars.flux_e):
        c, rr = int(round(u0)), int(round(v0))
        w = star_img[rr - 8:rr + 9, c - 8:c + 9]
        vv, uu = np.mgrid[rr - 8:rr + 9, c - 8:c + 9]
        assert abs((w * uu).sum() / w.sum() - u0) < 0.01
        assert abs((w * vv).sum() / w.sum() - v0) < 0.01
        assert w.sum() == pytest.approx(flux, rel=1e-5)


def test_render_frame_is_deterministic_by_seed():
    cam, body, r, uv, dirs, mags = _star_scene()
    kw = dict(surface=SurfaceConfig(texture_amplitude=0.3, texture_seed=4), optics=OpticsConfig(),
              sensor=SensorConfig(exposure_s=1e-3, hot_pixel_fraction=1e-3, cosmic_rays_per_frame=3.0),
              stars_dir_cam=dirs, stars_mag=mags)
    sun = np.array([0.5, 0.0, -np.sqrt(0.75)])
    R = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    a = render_frame(cam, body, R, r, sun, SUN_1AU, rng=np.random.default_rng(11), **kw)
    b = render_frame(cam, body, R, r, sun, SUN_1AU, rng=np.random.default_rng(11), **kw)
    c = render_frame(cam, body, R, r, sun, SUN_1AU, rng=np.random.default_rng(12), **kw)
    assert a.image.dtype == np.uint16 and a.image.shape == (cam.height, cam.width)
    assert a.image.tobytes() == b.image.tobytes()
    assert a.signal_e.tobytes() == b.signal_e.tobytes()
    assert a.image.tobytes() != c.image.tobytes()
    assert np.array_equal(a.signal_e, c.signal_e)  # the noise-free signal does not depend on the rng


def test_texture_is_seeded_and_fixed_to_the_body():
    cam = Camera(600.0, 600.0, 49.5, 49.5, 100, 100)
    body = body_from_radii([1e6, 1e6, 1e6])
    r = np.array([0.0, 0.0, 1e6 / np.sin(40.0 / 600.0)])
    sun = np.array([0.0, 0.0, -1.0])
    optics = OpticsConfig(psf_sigma_px=0.0)

    def img(surface, R=np.eye(3)):
        return render_signal(cam, body, R, r, sun, SUN_1AU, surface=surface, optics=optics, exposure_s=1e-4)[0]

    flat = img(SurfaceConfig(reflectance="lommel_seeliger"))
    t1 = img(SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.2, texture_seed=1))
    t1b = img(SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.2, texture_seed=1))
    t2 = img(SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.2, texture_seed=2))
    core = np.hypot(*np.mgrid[-49.5:50.5, -49.5:50.5]) < 25
    rel = t1[core] / flat[core] - 1.0
    assert np.array_equal(t1, t1b) and not np.allclose(t1, t2)
    assert 0.03 < rel.std() < 0.4
    # a half turn of the body about the line of sight turns the image of its texture by 180°
    half = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    spun = img(SurfaceConfig(reflectance="lommel_seeliger", texture_amplitude=0.2, texture_seed=1), half)
    np.testing.assert_allclose(spun[core], t1[::-1, ::-1][core], rtol=1e-9)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(exposure_s=-1.0), "exposure_s"),
        (dict(surface=None), "reflectance"),
        (dict(sun_dir_cam=np.array([0.0, 0.0, 2.0])), "sun_dir_cam"),
        (dict(r_cam_m=np.array([0.0, 0.0, 1e5])), "r_cam_m"),
    ],
)
def test_bad_parameters_raise_value_error_naming_them(kwargs, name):
    cam = Camera(100.0, 100.0, 15.5, 15.5, 32, 32)
    body = get_body("moon")
    args = dict(camera=cam, body=body, R_cam_from_body=np.eye(3), r_cam_m=np.array([0.0, 0.0, 1e8]),
                sun_dir_cam=np.array([0.0, 0.0, -1.0]), sun_distance_m=SUN_1AU, optics=OpticsConfig(),
                exposure_s=1e-3)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        if args.pop("surface", SurfaceConfig()) is None:
            SurfaceConfig(reflectance="phong")
        render_signal(surface=SurfaceConfig(), **args)


def test_bad_config_values_name_the_field():
    with pytest.raises(ValueError, match="bits"):
        SensorConfig(bits=14)
    with pytest.raises(ValueError, match="exposure_s"):
        SensorConfig(exposure_s=0.0)
    with pytest.raises(ValueError, match="psf_sigma_px"):
        OpticsConfig(psf_sigma_px=-1.0)
    with pytest.raises(ValueError, match="supersample"):
        OpticsConfig(supersample=0)


def test_limb_pixel_coverage_with_lens_distortion():
    """With Brown–Conrady distortion the covered fraction follows the exact conic in ideal pixels:
    dense samples of each distorted pixel are undistorted (camera.pixel_to_ray) and tested on it."""
    cam = Camera(700.0, 700.0, 80.0, 75.0, 160, 150, dist=(-0.2, 0.05, 5e-4, -3e-4, 0.0))
    body = get_body("mars")
    R = Rotation.random(random_state=5).as_matrix()
    r = np.array([0.05, -0.03, 1.0]) * (body.radii_m[0] / np.sin(45.0 / 700.0))
    cov = render_coverage(cam, body, R, r)
    truth = limb_truth(cam, body.radii_m, R, r)
    rows, cols = np.nonzero((cov > 0.02) & (cov < 0.98))
    pick = np.random.default_rng(0).choice(cols.size, 40, replace=False)
    n = 128
    g = (np.arange(n) + 0.5) / n - 0.5
    gu, gv = (a.ravel() for a in np.meshgrid(g, g))
    for c, rr in zip(cols[pick], rows[pick]):
        rays = cam.pixel_to_ray(np.stack([c + gu, rr + gv], axis=-1))
        ideal = (rays / rays[:, 2:3]) @ cam.K.T
        exact = np.mean(conic_residual(truth.conic, ideal[:, :2]) < 0)
        assert abs(cov[rr, c] - exact) < 0.01


def test_night_side_skipping_drops_no_lit_pixel():
    """Interior pixels skipped as unlit are dark when traced finely: at equal sampling the render equals
    brute-force tracing of every pixel (up to eq. 5's correction of the midpoint rule), none of whose
    lit pixels is dark in the render."""
    from opnav.sim.render import _accumulate

    cam = Camera(700.0, 700.0, 59.5, 59.5, 120, 120)
    body = get_body("enceladus")
    R = Rotation.from_euler("xyz", [15, -30, 70], degrees=True).as_matrix()
    r = np.array([0.02, 0.01, 1.0]) * (body.radii_m[0] / np.sin(45.0 / 700.0))
    to_cam = -r / np.linalg.norm(r)
    a = np.radians(145.0)
    sun = np.cos(a) * to_cam + np.sin(a) * np.array([0.0, 1.0, 0.0])
    sun /= np.linalg.norm(sun)
    optics = OpticsConfig(psf_sigma_px=0.0, supersample=8, limb_supersample=8)
    sig, _ = render_signal(cam, body, R, r, sun, SUN_1AU, surface=SurfaceConfig(), optics=optics, exposure_s=1e-3)
    scene = _scene(cam, body, R, r, sun, SUN_1AU, SurfaceConfig(), optics, 1e-3, 1.0)
    cols, rows = (g.ravel() for g in np.meshgrid(np.arange(120), np.arange(120)))
    fine = _accumulate(cam, scene, cols, rows, 8, coverage_only=False).reshape(120, 120)
    cov = render_coverage(cam, body, R, r)
    assert np.count_nonzero((cov == 1) & (fine == 0)) > 2000  # a crescent: mostly night side
    assert not np.any((sig == 0) & (fine > 0))
    # equal but for eq. (5)'s correction of the plain 8×8 midpoint rule (measured ≤ 3.9e-5 of the peak)
    np.testing.assert_allclose(sig, fine, rtol=0, atol=1e-4 * sig.max())


def test_cut_cell_shading_depth_is_the_mean_sqrt_depth():
    """Eq. (4) in closed form: against the mean of √depth over 2000² points of the covered part for
    random normals (cells 10–90 % covered; the Gauss–Legendre rule used before missed by up to 6e-3),
    and exactly (4/9)(s + p) for an axis-aligned normal, where the covered depth is uniform on [0, s + p]."""
    from opnav.sim.render import _cut_cell_depth

    rng = np.random.default_rng(3)
    h = 0.25
    g = ((np.arange(2000) + 0.5) / 2000 - 0.5) * h
    X, Y = np.meshgrid(g, g)
    angle = rng.uniform(0, 2 * np.pi, 12)
    s = rng.uniform(-0.1, 0.1, 12)
    got = _cut_cell_depth(s, np.cos(angle), np.sin(angle), h)
    checked = 0
    for k in range(angle.size):
        depth = s[k] + X * np.cos(angle[k]) + Y * np.sin(angle[k])
        if 0.1 < np.mean(depth > 0) < 0.9:
            assert got[k] == pytest.approx(np.sqrt(depth[depth > 0]).mean() ** 2, rel=1e-4)
            checked += 1
    assert checked >= 8
    s_axis = np.array([-0.1, 0.0, 0.07])
    np.testing.assert_allclose(_cut_cell_depth(s_axis, np.ones(3), np.zeros(3), h), 4.0 / 9.0 * (s_axis + h / 2),
                               rtol=1e-12)


@pytest.mark.parametrize("radius_px", [0.4, 2.0])
def test_tiny_body_keeps_its_area(radius_px):
    cam = Camera(500.0, 500.0, 31.5, 31.5, 64, 64)
    moon = get_body("moon")
    r = np.array([0.013, -0.007, 1.0]) * moon.radii_m[0] / np.sin(radius_px / 500.0)
    cov = render_coverage(cam, moon, np.eye(3), r)
    area = np.pi * np.prod(limb_truth(cam, moon.radii_m, np.eye(3), r).ellipse.semi_axes_px)
    assert cov.sum() == pytest.approx(area, rel=3e-3)


def test_horizon_view_with_the_body_centre_behind_the_camera():
    """Camera 2 km above the Moon looking along the horizon: the limb conic is not an ellipse, the
    whole image is traced, and the horizon sits where the tangent cone puts it."""
    cam = Camera(500.0, 500.0, 63.5, 63.5, 128, 128)
    moon = body_from_radii([1738.0e3] * 3)  # a sphere, so the horizon angle is asin(R/|r|)
    r = np.array([0.0, -(moon.radii_m[0] + 2e3), -2e4])
    cov = render_coverage(cam, moon, np.eye(3), r)
    # the horizon is the cone's edge: angle asin(R/|r|) from the centre direction
    centre_angle = np.arctan2(np.hypot(r[0], r[1]), r[2])  # from +z
    horizon = centre_angle - np.arcsin(moon.radii_m[0] / np.linalg.norm(r))  # from +z toward −y
    v_horizon = 63.5 - 500.0 * np.tan(horizon)
    column = cov[:, 64]
    assert column[: int(v_horizon) - 1].min() == 1.0 and column[int(v_horizon) + 2:].max() == 0.0
    assert column.sum() - 0.5 == pytest.approx(v_horizon, abs=0.02)


def test_interior_rule_is_second_order(monkeypatch):
    """Interior pixels: the centre sample corrected by the 5-point Laplacian (eq. 5) matches a finely
    sampled reference to < 1e-5 of the peak on a smooth lunar-Lambert disk (measured 2e-6; the plain centre
    sample of the same pixels, its correction dropped, is ≥ 20× worse: 2e-4); the limb band is untouched by the rule."""
    from scipy.ndimage import binary_erosion

    from opnav.sim import render

    cam = Camera.from_fov(np.radians(10.0), 200)
    moon = get_body("moon")
    r = np.array([0.01, -0.006, 1.0]) * moon.radii_m[0] / np.sin(np.radians(10.0) * 0.3)
    to_cam = -r / np.linalg.norm(r)
    sun = np.cos(0.35) * to_cam + np.sin(0.35) * np.array([1.0, 0.0, 0.0])
    sun /= np.linalg.norm(sun)
    surface = SurfaceConfig(reflectance="lunar_lambert", albedo=0.12)

    def sig(n):
        optics = OpticsConfig(psf_sigma_px=0.0, supersample=n)
        return render_signal(cam, moon, np.eye(3), r, sun / np.linalg.norm(sun), SUN_1AU, surface=surface,
                             optics=optics, exposure_s=5e-5)[0]

    ref, fast = sig(8), sig(1)
    cov = render_coverage(cam, moon, np.eye(3), r)
    interior = binary_erosion(cov == 1, iterations=8)
    assert np.count_nonzero(interior) > 5000
    err = np.abs(fast - ref)[interior].max() / ref.max()
    assert err < 1e-5
    monkeypatch.setattr(render, "_interior", lambda camera, scene, inner, u0, v0, n: render._accumulate(
        camera, scene, np.nonzero(inner)[1] + u0, np.nonzero(inner)[0] + v0, n, coverage_only=False, interior=True))
    plain = sig(1)
    assert np.abs(plain - ref)[interior].max() / ref.max() > 20.0 * err
    np.testing.assert_array_equal(plain[cov < 1], fast[cov < 1])


@pytest.mark.parametrize("case", ["oblate", "distorted", "small_elongated"])
def test_limb_band_subcell_classification_changes_nothing(case, monkeypatch):
    """Limb-band sub-cells predicted from their pixel to be outside (not traced) or whole (eq. 2 skipped)
    really are: the signal and the coverage equal tracing every sub-cell in full, on an oblate rotated
    Jupiter, a Brown–Conrady lens (k1 = −0.2) and a 3:1 body whose limb's minor semi-axis is 5 px."""
    from opnav.sim import render

    cam = Camera(700.0, 700.0, 80.0, 75.0, 160, 150)
    body, radius_px = get_body("jupiter"), 45.0
    if case == "distorted":
        cam = Camera(700.0, 700.0, 80.0, 75.0, 160, 150, dist=(-0.2, 0.05, 5e-4, -3e-4, 0.0))
        body = get_body("mars")
    elif case == "small_elongated":
        body, radius_px = body_from_radii([3.0e5, 1.0e5, 1.0e5]), 15.0
    R = Rotation.random(random_state=7).as_matrix()
    r = np.array([0.05, -0.03, 1.0]) * (max(body.radii_m) / np.sin(radius_px / 700.0))
    sun = np.array([0.6, 0.0, -0.8])
    surface = SurfaceConfig(texture_amplitude=0.2, texture_seed=1)
    optics = OpticsConfig(psf_sigma_px=0.0)

    def both():
        sig = render_signal(cam, body, R, r, sun, SUN_1AU, surface=surface, optics=optics, exposure_s=1e-3)[0]
        return sig, render_coverage(cam, body, R, r)

    margins = []
    accumulate = render._accumulate

    def spy(*args, margin=None, **kwargs):
        margins.append(margin)
        return accumulate(*args, margin=margin, **kwargs)

    monkeypatch.setattr(render, "_accumulate", spy)
    sig, cov = both()
    assert any(m is not None for m in margins) and np.count_nonzero((cov > 0) & (cov < 1)) > 60
    monkeypatch.setattr(render, "_accumulate", lambda *args, margin=None, **kwargs: accumulate(*args, **kwargs))
    full_sig, full_cov = both()
    np.testing.assert_allclose(sig, full_sig, rtol=1e-12, atol=1e-12 * sig.max())
    np.testing.assert_allclose(cov, full_cov, rtol=0, atol=1e-14)


def _terminator_scene():
    """A 120² lunar-Lambert Moon at 90° phase (the terminator across the disk), textured, and its _Scene."""
    cam = Camera.from_fov(np.radians(10.0), 120)
    moon = get_body("moon")
    r = np.array([0.01, -0.006, 1.0]) * moon.radii_m[0] / np.sin(np.radians(10.0) * 0.3)
    sun = np.cross(r, [0.0, 1.0, 0.0])
    sun /= np.linalg.norm(sun)
    surface = SurfaceConfig(texture_amplitude=0.2, texture_seed=2)
    return cam, moon, r, sun, _scene(cam, moon, np.eye(3), r, sun, SUN_1AU, surface, OpticsConfig(), 5e-5, 0.6)


def test_sunlit_only_shading_equals_shading_every_sample(monkeypatch):
    """_trace shades only the sunlit samples of a batch that is a quarter or more dark (the others weigh
    exactly 0): bit for bit what shading every sample gives, on batches across the terminator, whole
    (interior) and cut by the limb; for whole cells also what shading each sample alone gives."""
    from opnav.sim import render

    cam, _, _, _, scene = _terminator_scene()
    u, v = (g.ravel().astype(np.float64) for g in np.meshgrid(np.arange(20, 100, 0.37), np.arange(40, 80, 2.3)))
    inside = render._limb_distance(cam, scene, u, v)[5] > 1.0
    for interior, (uu, vv) in ((True, (u[inside], v[inside])), (False, (u, v))):
        batch = render._trace(cam, scene, uu, vv, 0.25, coverage_only=False, interior=interior)
        assert 0.25 * uu.size <= np.count_nonzero(batch == 0) <= 0.75 * uu.size  # the gathered branch
        with monkeypatch.context() as m:
            m.setattr(render, "SUNLIT_GATHER_FRACTION", -1.0)  # never gather: shade every sample
            np.testing.assert_array_equal(batch, render._trace(cam, scene, uu, vv, 0.25, coverage_only=False,
                                                               interior=interior))
        if interior:
            one = [render._trace(cam, scene, uu[i:i + 1], vv[i:i + 1], 0.25, coverage_only=False, interior=True)[0]
                   for i in range(uu.size)]
            np.testing.assert_array_equal(batch, one)


def test_interior_stencil_by_slicing_equals_the_gathered_stencil():
    """_interior's eq. 5 by slicing the padded box (the interior fills ≥ a quarter of it) equals the
    gathered stencil (the same pixels in a box 4× wider, so sparse) bit for bit."""
    from opnav.sim import render

    cam, _, _, _, scene = _terminator_scene()
    dist = render._limb_distance(cam, scene, *(g.ravel().astype(np.float64) for g in np.meshgrid(
        np.arange(cam.width), np.arange(cam.height))))[5].reshape(cam.height, cam.width)
    inner = (dist > 8.0)[20:100, 20:100]
    assert 4 * np.count_nonzero(inner) >= (inner.shape[0] + 2) * (inner.shape[1] + 2)
    dense = render._interior(cam, scene, inner, 20, 20, 1)
    sparse_mask = np.pad(inner, 20)
    assert 4 * np.count_nonzero(sparse_mask) < (sparse_mask.shape[0] + 2) * (sparse_mask.shape[1] + 2)
    np.testing.assert_array_equal(render._interior(cam, scene, sparse_mask, 0, 0, 1), dense)


def test_dot_sums_left_to_right_like_the_written_expression():
    from opnav.sim.render import _dot

    a, b, c = np.random.default_rng(4).normal(size=(3, 1000)) * [[1e3], [1.0], [1e-3]]
    np.testing.assert_array_equal(_dot((0.3, -1.7, 2.9), (a, b, c), 0.123), 0.3 * a + -1.7 * b + 2.9 * c + 0.123)
    np.testing.assert_array_equal(_dot((a, b), (b, c)), a * b + b * c)
