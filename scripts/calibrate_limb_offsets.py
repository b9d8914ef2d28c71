"""Calibrate the size-dependent systematic limb-offset σ of the ``du`` measurement on rendered frames.

Usage::

    python scripts/calibrate_limb_offsets.py [--seeds 6]

Rendered Mars-like frames with analytic truth (``opnav.limb_scenarios``, truth from
``opnav.geometry.limb_truth``): f = 3500 px, 1024², PSF σ 1.0 px, lunar-Lambert albedo 0.17 with
0.2 albedo texture, hot pixels, apparent radius 20–300 px, phase 35° and 60°, Sun azimuth and
texture seed varied per seed.  Per frame the horizon solve runs with the random (eq. N1) term only;
its position error e, random covariance P and offset sensitivity S (eq. H4) are kept.  Per radius
the consider σ (σ₀ = σ₁ = σ_sys) that makes the mean 3-dof NEES eᵀ(P + σ² S Sᵀ)⁻¹e equal 3 is
found by bisection, and κ from the per-point scatter about the true limb.  Prints the table, the
power-law fit σ_sys(R) = σ₁₀₀ (100 px / R)^p (to test for a size trend) and the medians used by
``opnav.limb_noise.DU_ZERNIKE5_WIDE``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from opnav.extraction import ExtractionConfig, extract
from opnav.geometry import conic_residual
from opnav.limb_noise import DU_ZERNIKE5, edge_noise_dn, edge_sigma_px
from opnav.limb_scenarios import LimbScenario, build, noisy_image
from opnav.measurement import measure_limb_points
from opnav.render import OpticsConfig, SurfaceConfig

RADII = (20.0, 30.0, 45.0, 70.0, 110.0, 170.0, 300.0)
PHASES = (35.0, 60.0)


def scenario(radius_px: float, phase_deg: float, seed: int) -> LimbScenario:
    rng = np.random.default_rng(seed)
    return LimbScenario(
        f"mars_r{radius_px:g}_p{phase_deg:g}_s{seed}", focal_px=3500.0, radius_px=radius_px,
        center_px=(float(rng.uniform(380, 640)), float(rng.uniform(380, 640))), phase_deg=phase_deg,
        sun_azimuth_deg=float(rng.uniform(0, 360)), body="Mars",
        surface=SurfaceConfig(albedo=0.17, texture_amplitude=0.2, texture_seed=int(rng.integers(1000))),
        optics=OpticsConfig(aperture_diameter_m=0.005, psf_sigma_px=1.0, limb_supersample=4),
        peak_e=20000.0, read_noise_e=8.0, hot_pixel_fraction=2e-5,
    )  # fmt: skip


def sampson_px(C: np.ndarray, uv: np.ndarray) -> np.ndarray:
    x = np.column_stack([uv, np.ones(len(uv))])
    return conic_residual(C, uv) / np.linalg.norm(2.0 * (x @ C)[:, :2], axis=1)


def frame_terms(radius_px: float, phase_deg: float, seed: int, model) -> dict | None:
    scene = build(scenario(radius_px, phase_deg, seed))
    img = noisy_image(scene, seed)
    ext = extract(img, scene.camera, ExtractionConfig(method="du"), sun_dir_cam=scene.sun_dir_cam, body=scene.body,
                  R_cam_from_body=scene.R_cam_from_body)  # fmt: skip
    if not ext or ext.limb_points is None:
        return None
    sky = max(ext.segmentation.background_dn - scene.sensor.bias_dn, 0.0)
    gain = scene.sensor.gain_e_per_dn
    meas = measure_limb_points(0, scene.camera, ext.limb_points, noise_dn=ext.noise_dn, radii_m=scene.body.radii_m,
                               R_cam_from_body=scene.R_cam_from_body, noise_model=model, gain_e_per_dn=gain,
                               background_dn=sky)  # fmt: skip
    if not meas:
        return None
    lp = ext.limb_points
    keep = meas.inliers
    C = scene.truth.conic if conic_residual(scene.truth.conic, scene.truth.center_px[None])[0] < 0 else -scene.truth.conic
    d = sampson_px(C, lp.uv_ideal_px[keep])
    modes = np.column_stack([np.ones(keep.sum()), lp.normal[keep]])
    b, *_ = np.linalg.lstsq(modes, d, rcond=None)
    step = lp.step_dn[keep]
    sig = edge_sigma_px(edge_noise_dn(ext.noise_dn, sky + 0.5 * step, gain), step, lp.blur_px[keep], model=model)
    return dict(
        e=meas.position_cam_m - scene.r_cam_m, P=meas.position_cov_cam_m2, S=meas.position_bias_sensitivity_m_per_px,
        z2=float(np.mean(((d - modes @ b) / sig) ** 2)), z=(d - modes @ b) / sig,
    )  # fmt: skip


def mean_nees(rows: list[dict], sigma: float) -> float:
    return float(np.mean([r["e"] @ np.linalg.solve(r["P"] + sigma**2 * r["S"] @ r["S"].T, r["e"]) for r in rows]))


def solve_sigma(rows: list[dict], dof: int = 3) -> float:
    lo, hi = 0.0, 5.0
    if mean_nees(rows, 0.0) <= dof:
        return 0.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mean_nees(rows, mid) > dof else (lo, mid)
    return 0.5 * (lo + hi)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=6)
    args = ap.parse_args()
    model = replace(DU_ZERNIKE5, efficiency=1.0, bias_sigma_px=0.0, harmonic_sigma_px=0.0)
    t0 = time.perf_counter()
    print("| apparent radius px | frames | κ (point scatter / CRB) | NEES (random only, κ=1) | σ_sys px for NEES 3 (κ applied) |")
    print("|---|---|---|---|---|")
    fit_r, fit_s, kappas = [], [], []
    for radius in RADII:
        rows = [r for phase in PHASES for seed in range(args.seeds) if (r := frame_terms(radius, phase, 100 * int(radius) + seed + int(phase), model))]
        z = np.concatenate([r["z"] for r in rows])
        z = z[np.abs(z) < 3.5 * np.sqrt(np.median(z**2) / 0.455)]
        kappa = float(np.sqrt(np.mean(z**2)))
        kappas.append(kappa)
        scaled = [dict(r, P=r["P"] * kappa**2) for r in rows]
        s = solve_sigma(scaled)
        fit_r.append(radius)
        fit_s.append(s)
        print(f"| {radius:g} | {len(rows)} | {kappa:.2f} | {mean_nees(rows, 0.0):.1f} | {s:.3f} |")
    r, s = np.array(fit_r), np.array(fit_s)
    ok = s > 0
    p, lna = np.polyfit(np.log(100.0 / r[ok]), np.log(s[ok]), 1)
    print(f"\nκ median {np.median(kappas):.2f}; σ_sys median {np.median(s):.3f} px; fit σ_sys(R) = {np.exp(lna):.4f} px · (100 px / R)^{p:.3f}  ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
