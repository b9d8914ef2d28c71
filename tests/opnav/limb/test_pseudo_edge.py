"""Pseudo-edge removal (eq. 10–11 + hull band + background probe) on rendered crescents and textured bodies."""

import cv2
import numpy as np
import pytest

from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb import extract, ExtractionConfig
from opnav.sim.limb_scenarios import LimbScenario, build, noisy_image
from opnav.limb.pseudo_edge import sun_direction_px
from opnav.sim.render import SurfaceConfig


def small(name, **kw):
    return LimbScenario(name, **{"size": 256, "focal_px": 4000.0, "radius_px": 70.0, "center_px": (128.4, 120.7), **kw})


@pytest.mark.parametrize(
    "scn",
    [
        small("crescent", phase_deg=120.0, sun_azimuth_deg=30.0),
        small("thin_crescent", phase_deg=150.0, sun_azimuth_deg=200.0),
        small("textured_gibbous", phase_deg=70.0, surface=SurfaceConfig(texture_amplitude=0.2, texture_seed=5)),
    ],
    ids=lambda s: s.name,
)
def test_no_terminator_or_texture_point_reaches_the_fit(scn):
    sc = build(scn)
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam)
    assert res.pseudo_edges.reason_counts["sun_side"] + res.pseudo_edges.reason_counts["off_blob"] > 0
    kept = res.edges.uv_px[res.pseudo_edges.kept]
    # every kept pixel is on the true limb (|distance| < 2 px); terminator pixels are ≥ several px away
    d = sampson_distance(sc.truth.conic, kept)
    assert np.all(np.abs(d) < 2.0), np.sort(np.abs(d))[-5:]
    assert kept.shape[0] > 50
    # and they face the Sun (eq. 11)
    n = res.limb_points.normal
    s = sun_direction_px(sc.camera, res.limb_points.uv_px, sc.sun_dir_cam)
    assert np.all(np.einsum("ij,ij->i", n, s) > 0)


def test_without_sun_direction_the_terminator_stays():
    sc = build(small("crescent_nosun", phase_deg=120.0))
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(msac_iterations=50), sun_dir_cam=None)
    assert res.pseudo_edges.sun_dir_px is None and res.pseudo_edges.reason_counts["sun_side"] == 0


def _limb_harmonics(sc, res):
    """Fit-centre error (px) and b₀, b₁, b₂ (px) of the kept limb points' signed distances to the analytic
    limb conic, b₁ along the Sun's azimuth."""
    lp = res.limb_points
    d = sampson_distance(sc.truth.conic, lp.uv_ideal_px)
    psi = np.radians(sc.scenario.sun_azimuth_deg)
    phi = np.arctan2(lp.normal[:, 1], lp.normal[:, 0]) - psi
    b = np.linalg.lstsq(np.stack([np.ones_like(phi), np.cos(phi), np.sin(phi)], axis=1), d, rcond=None)[0]
    return float(np.linalg.norm(res.fit.ellipse.center_px - sc.truth.ellipse.center_px)), b


@pytest.mark.parametrize("phase_deg", [6.0, 9.0])
def test_near_full_disk_above_the_angular_radius_drops_the_terminator(phase_deg):
    # θ = atan(100/4000) = 1.43° < α < 10°: the anti-Sun side of the outline is terminator, up to
    # r (1 − cos(α − θ)) = 0.3 / 0.9 px inside the limb; the old fixed-10° rule kept it (centre 0.39 / 0.77 px off)
    sc = build(small("near_full", phase_deg=phase_deg, sun_azimuth_deg=30.0, radius_px=100.0))
    assert np.degrees(sc.truth.apparent_radius_rad) < phase_deg
    for seed in range(3):
        res = extract(noisy_image(sc, seed), sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam)
        centre_err, b = _limb_harmonics(sc, res)
        assert centre_err < 0.2 and abs(b[1]) < 0.15, (seed, centre_err, b)
        assert res.pseudo_edges.reason_counts["sun_side"] > 100


@pytest.mark.parametrize(("focal_px", "phase_deg"), [(4000.0, 0.8), (400.0, 8.0)])
def test_phase_below_the_angular_radius_keeps_the_whole_limb(focal_px, phase_deg):
    # α < θ (1.43° at f = 4000 px, 14° at f = 400 px): every limb point is lit and passes eq. 11
    sc = build(small("full", focal_px=focal_px, radius_px=100.0, phase_deg=phase_deg, sun_azimuth_deg=30.0))
    assert phase_deg < np.degrees(sc.truth.apparent_radius_rad)
    res = extract(noisy_image(sc, 0), sc.camera, ExtractionConfig(), sun_dir_cam=sc.sun_dir_cam)
    assert res.pseudo_edges.reason_counts["sun_side"] == 0
    phi = np.sort(np.arctan2(res.limb_points.normal[:, 1], res.limb_points.normal[:, 0]))
    assert np.max(np.diff(np.r_[phi, phi[0] + 2 * np.pi])) < np.radians(5.0)  # normals all round the limb
    centre_err, b = _limb_harmonics(sc, res)
    assert centre_err < 0.2 and abs(b[1]) < 0.15, (centre_err, b)


@pytest.mark.parametrize("ratio", [0.0, 0.5, 0.9, 0.99, 1.05, 1.5])
def test_sun_side_test_passes_the_whole_limb_iff_phase_below_angular_radius(ratio):
    # analytic limb conic of a sphere, θ = 1.43°: min over the limb of n̂ · ŝ_img = √(1 − (α/θ)²) for α < θ
    # (the antisolar point inside the disk); for α > θ part of the outline faces away from the Sun
    sc = build(small("geom", phase_deg=ratio * np.degrees(np.arctan(100.0 / 4000.0)), sun_azimuth_deg=30.0, radius_px=100.0))
    p = sc.truth.ellipse.points(3600)
    n = (np.c_[p, np.ones(len(p))] @ sc.truth.conic.T)[:, :2]
    n /= np.linalg.norm(n, axis=1, keepdims=True) * np.sign(np.einsum("ij,ij->i", n, p - sc.truth.ellipse.center_px))[:, None]
    c = np.einsum("ij,ij->i", n, sun_direction_px(sc.camera, p, sc.sun_dir_cam)).min()
    rho = np.radians(sc.scenario.phase_deg) / sc.truth.apparent_radius_rad
    if rho < 1.0:
        assert abs(c - np.sqrt(1.0 - rho**2)) < 0.01, (c, rho)
    else:
        assert c < -0.9, (c, rho)


def test_band_limited_candidates_are_the_whole_block_ones_in_the_band():
    """``du`` finds edge candidates only in the hull band: exactly the whole block's candidates there (same threshold,
    magnitudes, directions, order), and the pseudo-edge stage keeps the same points from either set."""
    from opnav.image.gradient import edge_candidates
    from opnav.limb.pseudo_edge import hull_band, remove_pseudo_edges
    from opnav.limb.segmentation import segment

    sc = build(small("textured_gibbous_band", phase_deg=70.0, n_stars=10,
                     surface=SurfaceConfig(texture_amplitude=0.3, texture_seed=5)))
    img, cfg = noisy_image(sc, 0), ExtractionConfig()
    seg = segment(img, cfg)
    u0, v0, u1, v1 = seg.bbox
    band = hull_band(seg, 2 + seg.scale)
    hull8, k = seg.hull[v0:v1, u0:u1].view(np.uint8), np.ones((2 * (2 + seg.scale) + 1,) * 2, np.uint8)
    np.testing.assert_array_equal(band, cv2.dilate(hull8, k).astype(bool) & ~cv2.erode(hull8, k).astype(bool))
    kw = {"noise_dn": seg.noise_dn, "frac": cfg.gradient_threshold, "noise_k": cfg.gradient_noise_k, "offset_uv": (u0, v0)}
    full, _, _ = edge_candidates(img[v0:v1, u0:u1], **kw)
    part, _, _ = edge_candidates(img[v0:v1, u0:u1], within=band, **kw)
    in_band = band[full.uv_px[:, 1].astype(int) - v0, full.uv_px[:, 0].astype(int) - u0]
    assert (~in_band).sum() > 100 and in_band.sum() > 100  # interior texture and stars off the band, the limb on it
    assert part.threshold == full.threshold
    for f in ("uv_px", "magnitude", "direction_rad"):
        np.testing.assert_array_equal(getattr(part, f), getattr(full, f)[in_band])
    pk = {"sun_dir_cam": sc.sun_dir_cam, "cos_min": cfg.sun_cos_min, "probe_px": cfg.dark_probe_px, "band_px": 2 + seg.scale,
          "border_px": 4}
    kept_full = full.uv_px[remove_pseudo_edges(img, sc.camera, seg, full, **pk).kept]
    kept_part = part.uv_px[remove_pseudo_edges(img, sc.camera, seg, part, band=band, **pk).kept]
    np.testing.assert_array_equal(kept_part, kept_full)
    assert kept_full.shape[0] > 50
