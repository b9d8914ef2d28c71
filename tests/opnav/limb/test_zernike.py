"""Zernike masks against the paper's Figures 8–9 and sub-pixel edges against analytic edges."""

import numpy as np
import pytest
from scipy.special import ndtr

from opnav.limb.du.zernike import correct_offsets, step_model, zernike_masks, zernike_subpixel

# Du et al. 2016, Fig. 8 (real part of A11) and Fig. 9 (A20), 4 decimals as printed.
FIG8_REAL = np.array(
    [
        [-0.0147, -0.0469, 0.0, 0.0469, 0.0147],
        [-0.0933, -0.0640, 0.0, 0.0640, 0.0933],
        [-0.1253, -0.0640, 0.0, 0.0640, 0.1253],
        [-0.0933, -0.0640, 0.0, 0.0640, 0.0933],
        [-0.0147, -0.0469, 0.0, 0.0469, 0.0147],
    ]
)
FIG9 = np.array(
    [
        [0.0177, 0.0595, 0.0507, 0.0595, 0.0177],
        [0.0595, -0.0492, -0.1004, -0.0492, 0.0595],
        [0.0507, -0.1004, -0.1516, -0.1004, 0.0507],
        [0.0595, -0.0492, -0.1004, -0.0492, 0.0595],
        [0.0177, 0.0595, 0.0507, 0.0595, 0.0177],
    ]
)


def test_5x5_masks_match_paper_figures():
    m_re, m_im, m_20 = zernike_masks(5)
    np.testing.assert_allclose(m_re, FIG8_REAL, atol=1.5e-4)
    np.testing.assert_allclose(m_20, FIG9, atol=1.5e-4)
    np.testing.assert_allclose(m_im, m_re.T, atol=1e-6)  # ∫y over the transposed cell


@pytest.mark.parametrize("size", [5, 7])
def test_masks_integrate_the_polynomials_over_the_unit_circle(size):
    m_re, _, m_20 = zernike_masks(size)
    # ∫ V20 over the disk is 0; ∫ x² over the disk is π/4 (from x·x-weighted mask: Σ x_c m_re ≈ π/4)
    assert abs(m_20.sum()) < 1e-6
    xc = (np.arange(size) - size // 2) * 2.0 / size
    assert abs((m_re * xc[None, :]).sum() - np.pi / 4) < 0.02  # cell-centre rule on x·x


def edge_image(d_px, angle, sigma, size=15, n_sub=24):
    """Pixel-integrated unit step, bright on the side of (cos a, sin a), edge at signed distance d
    from the centre pixel (supersampled n_sub² per pixel; truth from geometry)."""
    c = size // 2
    sub = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    yy, xx = np.mgrid[0:size, 0:size]
    x = (xx - c)[:, :, None, None] + sub[None, None, None, :]
    y = (yy - c)[:, :, None, None] + sub[None, None, :, None]
    s = x * np.cos(angle) + y * np.sin(angle) - d_px
    v = (s > 0).astype(float) if sigma == 0 else ndtr(s / sigma)
    return v.mean(axis=(2, 3))


@pytest.mark.parametrize("size", [5, 7])
@pytest.mark.parametrize("sigma", [0.0, 0.8])
def test_straight_edge_subpixel_position(size, sigma):
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(12):
        d, a = rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi)
        img = 50.0 + 200.0 * edge_image(d, a, sigma)
        uv, normal, k, sig_used, valid = zernike_subpixel(img, np.array([[7.0, 7.0]]), size=size, blur_px=sigma)
        assert valid[0]
        true_pt = np.array([7.0, 7.0]) + d * np.array([np.cos(a), np.sin(a)])
        # error along the normal; the normal is outward (towards dark), i.e. −(cos a, sin a)
        np.testing.assert_allclose(normal[0], -np.array([np.cos(a), np.sin(a)]), atol=0.02)
        errs.append((uv[0] - true_pt) @ normal[0])
        assert abs(k[0] - 200.0) < 40.0
    errs = np.abs(errs)
    assert errs.max() < 0.02, errs


def test_blur_correction_removes_step_model_bias():
    img = 200.0 * edge_image(0.45, 0.0, 1.0)
    raw = step_model(img[None, 5:10, 5:10], 5).offset_px[0]
    assert abs(raw - 0.45) > 0.1  # the pure step model is biased on a blurred edge
    assert abs(correct_offsets(np.array([raw]), 1.0, 5, np.array([[1.0, 0.0]]))[0] - 0.45) < 0.01


def test_curved_edge_and_blur_estimate():
    # disk of radius 40 px (the step model's curvature bias grows as (N/2)²/R; see docs/results/extraction.md), centre off-grid, Gaussian blur σ = 0.7 (supersampled truth)
    n, r0, c0, sig = 100, 40.0, np.array([49.3, 50.6]), 0.7
    sub = (np.arange(10) + 0.5) / 10 - 0.5
    yy, xx = np.mgrid[0:n, 0:n]
    x = xx[:, :, None, None] + sub[None, None, None, :]
    y = yy[:, :, None, None] + sub[None, None, :, None]
    rad = np.hypot(x - c0[0], y - c0[1])
    img = 100.0 * ndtr((r0 - rad) / sig).mean(axis=(2, 3))
    ang = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    px = np.unique(np.round(c0 + r0 * np.c_[np.cos(ang), np.sin(ang)]), axis=0)
    uv, _, _, sig_est, valid = zernike_subpixel(img, px, size=5, blur_px=None)
    assert abs(sig_est - sig) < 0.15
    radial = np.hypot(*(uv[valid] - c0).T) - r0
    assert abs(radial.mean()) < 0.04 and radial.std() < 0.03


@pytest.mark.parametrize("sigma", [0.0, 0.8])
def test_profile_refinement_is_exact_and_beats_zernike_noise(sigma):
    from opnav.limb.edge_profile import refine_edges
    from opnav.image.patches import gather_patches

    rng = np.random.default_rng(11)
    err_z, err_r = [], []
    for i in range(40):
        d, a = rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi)
        clean = 20.0 + 100.0 * edge_image(d, a, sigma)
        img = clean + (rng.normal(0, 10.0, clean.shape) if i else 0.0)  # first case noise-free
        px = np.array([[7.0, 7.0]])
        uv, normal, _, _, _ = zernike_subpixel(img, px, blur_px=sigma)
        d0 = (uv - px) @ normal[0]
        dr, kappa, b, ok = refine_edges(gather_patches(img, px, 5)[0], px, normal, d0, sigma_px=sigma)
        true_d = -d  # along the outward normal −(cos a, sin a)
        if i == 0:
            assert ok[0] and abs(dr[0] - true_d) < 0.01 and abs(kappa[0] - 100) < 1 and abs(b[0] - 20) < 1
            continue
        err_z.append(d0[0] - true_d)
        err_r.append(dr[0] - true_d)
    rms_z, rms_r = np.sqrt(np.mean(np.square(err_z))), np.sqrt(np.mean(np.square(err_r)))
    # Cramér–Rao bound of d for (b, κ, d) on a 5×5 patch, noise 10, κ = 100, edge through the centre, 30°
    from opnav.limb.edge_profile import step_profile

    off = np.arange(-2, 3.0)
    dx, dy = np.meshgrid(off, off)
    n = np.array([np.cos(0.5), np.sin(0.5)])
    F, dF = step_profile((dx * n[0] + dy * n[1]).ravel(), abs(n[0]), abs(n[1]), max(sigma, 0.05))
    J = np.stack([np.ones_like(F), F, -100.0 * dF], axis=1)
    crlb = np.sqrt(np.linalg.inv(J.T @ J / 10.0**2)[2, 2])
    assert rms_r < 0.7 * rms_z and rms_r < 1.6 * crlb, (rms_z, rms_r, crlb)


def test_closed_form_symmetric_3x3_solve_matches_lapack():
    from opnav.limb.edge_profile import _solve_sym3

    rng = np.random.default_rng(12)
    J = rng.normal(size=(500, 25, 3)) * np.array([1.0, 0.5, 300.0])  # columns of very different scale, as here
    M = np.einsum("nki,nkj->nij", J, J)
    rhs = rng.normal(size=(500, 3))
    want = np.linalg.solve(M, rhs[..., None])[..., 0]
    m = (M[:, 0, 0], M[:, 0, 1], M[:, 0, 2], M[:, 1, 1], M[:, 1, 2], M[:, 2, 2])
    got = np.stack(_solve_sym3(m, tuple(rhs.T)), axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    singular = (np.ones(2), np.ones(2), np.ones(2), np.ones(2), np.ones(2), np.ones(2))
    assert not np.isfinite(np.stack(_solve_sym3(singular, (np.ones(2),) * 3))).any()  # flagged, not raised


@pytest.mark.parametrize("sigma", [0.3, 0.8])
def test_step_profile_without_slope_gives_the_same_profile(sigma):
    """``slope=False`` (the refinement's linear start) skips dF/dt only: F is bitwise the same, in both branches."""
    from opnav.limb.edge_profile import step_profile

    t = np.linspace(-3.0, 3.0, 41)[:, None]
    a, c = np.array([[0.9], [0.2]])[:, None]
    F, dF = step_profile(t, a, c, sigma)
    F0, none = step_profile(t, a, c, sigma, slope=False)
    assert none is None and dF.shape == F.shape and dF.min() < -0.1
    np.testing.assert_array_equal(F0, F)
