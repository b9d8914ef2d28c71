"""Monte Carlo of the measurement stage on rendered frames: Du extraction → horizon solve.

For each scenario the noise-free signal is rendered once (``opnav.render.render_signal``) and
each seed adds sensor noise (``opnav.sensor.apply_sensor``), then runs the ``du`` extraction
(``opnav.extraction.extract``) and, on the same limb points,

- the horizon solve with covariance (``opnav.measurement.measure_limb_points``),
- the naive ellipse-centre-and-size conversion (``opnav.apparent_size.naive_from_ellipse``),
- the extraction's own conic-based position (``ExtractionResult.measurement``), for reference.

The edge-noise model is calibrated first on separate seeds (``--cal-seeds``, seeds from 1000):
the signed distances of the extracted points to the exact limb conic are fitted per frame with
b₀ + b₁ cos φ + b₂ sin φ (φ the normal angle); κ comes from the per-point scatter about that fit
and the consider σ₀, σ₁ of eq. H4 (``opnav.horizon``) from the RMS of the harmonics over all
calibration frames of all scenarios.  The evaluation seeds 0…N−1 then use that one model.

Prints markdown tables: position error as a fraction of range (mean along-LOS bias, RMS), NEES
against the 95% χ² bounds, horizon vs naive vs conic, limb offsets and timings.

    python scripts/bench_measurement.py --seeds 100 --cal-seeds 10
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from opnav.apparent_size import naive_from_ellipse
from opnav.bodies import Body, get_body
from opnav.camera import Camera
from opnav.ellipse_fit import sampson_distance
from opnav.extraction import ExtractionConfig, extract
from opnav.geometry import limb_truth
from opnav.horizon import offset_modes
from opnav.limb_noise import EdgeNoiseModel, calibrate_efficiency, edge_noise_dn, edge_sigma_px
from opnav.measurement import measure_limb_points
from opnav.render import AU_M, OpticsConfig, SurfaceConfig, render_signal
from opnav.sensor import SensorConfig, apply_sensor

PEAK_E = 4800.0  # body peak signal, electrons: ~60% of the 12-bit range at gain 2 e⁻/DN
NARROW = Camera.from_fov(np.radians(10.0), 1024)
WIDE = Camera.from_fov(np.radians(40.0), 1024)


@dataclass(frozen=True)
class Scenario:
    name: str
    camera: Camera
    body: Body
    R_cam_from_body: np.ndarray
    r_cam_m: np.ndarray
    phase_deg: float


def _direction(camera: Camera, u: float, v: float) -> np.ndarray:
    d = camera.K_inv @ np.array([u, v, 1.0])
    return d / np.linalg.norm(d)


def _range_for_radius(body: Body, radius_px: float, camera: Camera) -> float:
    return body.mean_radius_m / np.sin(np.arctan(radius_px / camera.fx))


def scenarios() -> list[Scenario]:
    moon, jupiter = get_body("Moon"), get_body("Jupiter")
    tilt = Rotation.from_euler("xz", [60.0, 25.0], degrees=True).as_matrix()  # pole well inside the image plane
    c = NARROW.cx
    out = [
        Scenario("full", NARROW, moon, np.eye(3), _direction(NARROW, c, c) * _range_for_radius(moon, 250, NARROW), 2.0),
        Scenario("gibbous", NARROW, moon, np.eye(3), _direction(NARROW, c - 40, c + 30) * _range_for_radius(moon, 250, NARROW), 50.0),
        Scenario("crescent", NARROW, moon, np.eye(3), _direction(NARROW, c + 60, c - 20) * _range_for_radius(moon, 250, NARROW), 125.0),
        Scenario("cut by border", NARROW, moon, np.eye(3), _direction(NARROW, c + 450, c + 40) * _range_for_radius(moon, 250, NARROW), 30.0),
        Scenario("oblate off-axis", WIDE, jupiter, tilt, _direction(WIDE, 723.0, 652.0) * _range_for_radius(jupiter, 240, WIDE), 20.0),
        Scenario("sphere off-axis (wide)", WIDE, moon, np.eye(3), _direction(WIDE, 723.0, 652.0) * _range_for_radius(moon, 240, WIDE), 20.0),
    ]
    return out


def sun_direction(r_cam_m: np.ndarray, phase_deg: float) -> np.ndarray:
    """Unit body → Sun vector at phase angle α from the body → camera direction, lit side towards +u."""
    to_cam = -r_cam_m / np.linalg.norm(r_cam_m)
    side = np.array([1.0, 0.0, 0.0]) - to_cam[0] * to_cam
    side /= np.linalg.norm(side)
    a = np.radians(phase_deg)
    return np.cos(a) * to_cam + np.sin(a) * side


def render(sc: Scenario) -> tuple[np.ndarray, SensorConfig, np.ndarray]:
    sun = sun_direction(sc.r_cam_m, sc.phase_deg)
    ref_exposure = 1e-6
    signal, _ = render_signal(
        sc.camera, sc.body, sc.R_cam_from_body, sc.r_cam_m, sun, AU_M,
        surface=SurfaceConfig(), optics=OpticsConfig(), exposure_s=ref_exposure, quantum_efficiency=0.6,
    )
    scale = PEAK_E / signal.max()  # signal is linear in exposure (no dark current here)
    return signal * scale, SensorConfig(exposure_s=ref_exposure * scale), sun


def systematic_offsets(sc: Scenario, signal, sensor, sun):
    """Limb offsets (px, + outward) of the extraction on the noise-free frame, sorted by normal angle:
    the deterministic photometric + operator offset, without pixel noise."""
    quiet = replace(sensor, shot_noise=False, read_noise_e=0.0)
    img = apply_sensor(signal, quiet, np.random.default_rng(0))
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sun, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    truth = limb_truth(sc.camera, sc.body.radii_m, sc.R_cam_from_body, sc.r_cam_m)
    off = sampson_distance(truth.conic, res.limb_points.uv_ideal_px)
    phi = np.arctan2(res.limb_points.normal[:, 1], res.limb_points.normal[:, 0])
    order = np.argsort(phi)
    return phi[order], off[order]


@dataclass
class Run:
    """Per-seed results of one scenario."""

    err: list
    cov: list
    naive_err: list
    conic_err: list
    offsets_mean: list
    nis: list
    rejected: list
    n_points: list
    dr_db: list
    oracle_err: list
    oracle_cov: list
    t_extract: list
    t_horizon: list
    t_naive: list
    failures: int = 0


def run_seed(sc, signal, sensor, sun, seed, model, systematic):
    img = apply_sensor(signal, sensor, np.random.default_rng(seed))
    t0 = time.perf_counter()
    res = extract(img, sc.camera, ExtractionConfig(), sun_dir_cam=sun, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
    t_ext = time.perf_counter() - t0
    if not res:
        return None, res.status
    lp = res.limb_points
    bg = res.segmentation.background_dn - sensor.bias_dn
    t0 = time.perf_counter()
    meas = measure_limb_points(
        0, sc.camera, lp, noise_dn=res.noise_dn, radii_m=sc.body.radii_m, R_cam_from_body=sc.R_cam_from_body,
        noise_model=model, gain_e_per_dn=sensor.gain_e_per_dn, background_dn=bg,
    )
    t_hor = time.perf_counter() - t0
    t0 = time.perf_counter()
    naive = naive_from_ellipse(sc.camera, res.fit.ellipse, sc.body.mean_radius_m)
    t_nai = time.perf_counter() - t0
    truth = limb_truth(sc.camera, sc.body.radii_m, sc.R_cam_from_body, sc.r_cam_m)
    offsets = sampson_distance(truth.conic, lp.uv_ideal_px)  # + outward, px
    noise = edge_noise_dn(res.noise_dn, bg + 0.5 * lp.step_dn, sensor.gain_e_per_dn)
    sigma1 = edge_sigma_px(noise, lp.step_dn, lp.blur_px, model=EdgeNoiseModel(window_px=model.window_px))
    # oracle: the systematic offset of the noise-free frame at each point's normal angle removed,
    # random-noise model only
    phi_sys, off_sys = systematic
    phi = np.arctan2(lp.normal[:, 1], lp.normal[:, 0])
    shift = np.interp(phi, phi_sys, off_sys, period=2 * np.pi)[:, None] * lp.normal
    oracle_pts = replace(lp, uv_px=lp.uv_px - shift, uv_ideal_px=lp.uv_ideal_px - shift)
    oracle = measure_limb_points(
        0, sc.camera, oracle_pts, noise_dn=res.noise_dn, radii_m=sc.body.radii_m, R_cam_from_body=sc.R_cam_from_body,
        noise_model=replace(model, bias_sigma_px=0.0, harmonic_sigma_px=0.0), gain_e_per_dn=sensor.gain_e_per_dn,
        background_dn=bg,
    )
    return dict(res=res, meas=meas, naive=naive, oracle=oracle, offsets=offsets, sigma1=sigma1,
                t=(t_ext, t_hor, t_nai)), "ok"


def offset_harmonics(offsets, normal):
    """Least-squares b₀ + b₁ cos φ + b₂ sin φ of limb offsets (px) against the normal angle, with
    points more than 1 px from the median left out (gross extraction outliers go to the MSAC)."""
    keep = np.abs(offsets - np.median(offsets)) < 1.0
    modes = offset_modes(normal, len(offsets))
    b, *_ = np.linalg.lstsq(modes[keep], offsets[keep], rcond=None)
    return b, keep, offsets - modes @ b


def calibrate(scs, cache, cache_sys, n_seeds) -> tuple[EdgeNoiseModel, list]:
    """κ from the per-point scatter about each frame's fitted offset harmonics; σ₀, σ₁ from the RMS of
    the harmonics over all calibration frames of all scenarios (one scene-agnostic model)."""
    z_all, bs, rows = [], [], []
    for sc in scs:
        signal, sensor, sun = cache[sc.name]
        frame_b = []
        for k in range(n_seeds):
            out, status = run_seed(sc, signal, sensor, sun, 1000 + k, EdgeNoiseModel(), cache_sys[sc.name])
            if out is None:
                continue
            b, keep, resid = offset_harmonics(out["offsets"], out["res"].limb_points.normal)
            frame_b.append(b)
            z_all.append(resid[keep] / out["sigma1"][keep])
        frame_b = np.asarray(frame_b)
        bs.append(frame_b)
        rows.append((sc.name, frame_b.mean(axis=0), frame_b.std(axis=0)))
    bs = np.concatenate(bs)
    z = np.concatenate(z_all)
    kappa = calibrate_efficiency(z, np.ones_like(z))
    sigma0 = float(np.sqrt(np.mean(bs[:, 0] ** 2)))
    sigma1 = float(np.sqrt(np.mean(bs[:, 1:] ** 2)))
    return EdgeNoiseModel(efficiency=kappa, bias_sigma_px=sigma0, harmonic_sigma_px=sigma1), rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100, help="evaluation seeds per scenario (0..N-1)")
    ap.add_argument("--cal-seeds", type=int, default=10, help="calibration seeds per scenario (1000..)")
    ap.add_argument("--only", nargs="*", default=None, help="scenario names to run (default: all)")
    args = ap.parse_args(argv)
    scs = [s for s in scenarios() if args.only is None or s.name in args.only]
    t0 = time.perf_counter()
    cache = {sc.name: render(sc) for sc in scs}
    cache_sys = {sc.name: systematic_offsets(sc, *cache[sc.name]) for sc in scs}
    t_render = time.perf_counter() - t0
    for sc in scs:
        lt = limb_truth(sc.camera, sc.body.radii_m, sc.R_cam_from_body, sc.r_cam_m)
        print(f"- {sc.name}: {sc.body.name}, fx = {sc.camera.fx:.0f} px, apparent radius {lt.apparent_radius_rad / sc.camera.ifov_rad:.0f} px, "
              f"centre ({lt.center_px[0]:.0f}, {lt.center_px[1]:.0f}), ellipse centre offset "
              f"{np.linalg.norm(lt.ellipse.center_px - lt.center_px):.2f} px, phase {sc.phase_deg:.0f}°, range {np.linalg.norm(sc.r_cam_m) / 1e3:.0f} km")
    print(f"\nrendered {len(scs)} noise-free signals in {t_render:.1f} s\n")

    model, cal_rows = calibrate(scs, cache, cache_sys, args.cal_seeds)
    print(f"## Calibration ({args.cal_seeds} seeds per scenario, seeds 1000+)\n")
    print("| scenario | limb offset b₀, px (+ outward) | b₁ (cos φ), px | b₂ (sin φ), px | frame-to-frame std of b₀, b₁, b₂, px |")
    print("|---|---|---|---|---|")
    for name, m, sd in cal_rows:
        print(f"| {name} | {m[0]:+.4f} | {m[1]:+.4f} | {m[2]:+.4f} | {sd[0]:.4f}, {sd[1]:.4f}, {sd[2]:.4f} |")
    print(f"\nedge-noise efficiency κ = {model.efficiency:.2f} (eq. N1 × κ matches the per-point scatter about the harmonics); "
          f"consider σ₀ = {model.bias_sigma_px:.4f} px, σ₁ = {model.harmonic_sigma_px:.4f} px (RMS of the harmonics, all scenarios)\n")

    lo3, hi3 = chi2.ppf([0.025, 0.975], 3 * args.seeds) / args.seeds
    runs = {}
    for sc in scs:
        signal, sensor, sun = cache[sc.name]
        run = Run(*[[] for _ in range(14)])
        for seed in range(args.seeds):
            out, status = run_seed(sc, signal, sensor, sun, seed, model, cache_sys[sc.name])
            if out is None or not out["meas"]:
                run.failures += 1
                continue
            m = out["meas"]
            run.err.append(m.position_cam_m - sc.r_cam_m)
            run.cov.append(m.position_cov_cam_m2)
            run.naive_err.append(out["naive"].position_cam_m - sc.r_cam_m)
            cm = out["res"].measurement
            run.conic_err.append(cm.position_cam_m - sc.r_cam_m)
            run.offsets_mean.append(float(np.median(out["offsets"])))
            run.nis.append(m.nis)
            run.rejected.append(m.n_rejected)
            run.n_points.append(m.n_points)
            run.dr_db.append(m.position_bias_sensitivity_m_per_px)
            run.oracle_err.append(out["oracle"].position_cam_m - sc.r_cam_m)
            run.oracle_cov.append(out["oracle"].position_cov_cam_m2)
            run.t_extract.append(out["t"][0])
            run.t_horizon.append(out["t"][1])
            run.t_naive.append(out["t"][2])
        runs[sc.name] = run

    def stats(err, rng, los):
        e = np.asarray(err) / rng
        along = e @ los
        return 100 * np.mean(along), 100 * np.sqrt(np.mean(np.sum(e * e, axis=1))), 100 * np.sqrt(np.mean(along**2))

    print(f"## Horizon solve ({args.seeds} seeds per scenario)\n")
    print("| scenario | ok | mean along-LOS error, % range | RMS ‖error‖, % range | RMS along-LOS, % | reported 1σ along LOS, % | "
          f"mean NEES (95%: {lo3:.2f}–{hi3:.2f}) | NEES, random part only | frac NEES < 7.81 | median NIS | median rejected / points |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for sc in scs:
        run = runs[sc.name]
        if not run.err:
            print(f"| {sc.name} | 0 | — | — | — | — | — | — | — | — | — |")
            continue
        rng = np.linalg.norm(sc.r_cam_m)
        los = sc.r_cam_m / rng
        mean_a, rms, rms_a = stats(run.err, rng, los)
        err, cov = np.asarray(run.err), np.asarray(run.cov)
        nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
        sig_los = 100 * np.sqrt(np.median(np.einsum("i,nij,j->n", los, cov, los))) / rng
        S = np.asarray(run.dr_db)  # the same errors against the random part only (no consider terms)
        var = np.array([model.bias_sigma_px, model.harmonic_sigma_px, model.harmonic_sigma_px]) ** 2
        cov_random = cov - np.einsum("nik,k,njk->nij", S, var, S)
        nees_random = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov_random), err)
        print(f"| {sc.name} | {len(run.err)} | {mean_a:+.4f} | {rms:.4f} | {rms_a:.4f} | {sig_los:.4f} | {nees.mean():.2f} | "
              f"{nees_random.mean():.1f} | {np.mean(nees < 7.81):.2f} | {np.median(run.nis):.2f} | "
              f"{np.median(run.rejected):.0f} / {np.median(run.n_points):.0f} |")

    print("\n## Limiting factor: the same points with the noise-free frame's limb offsets (at their normal angle) removed (oracle)\n")
    print(f"| scenario | mean along-LOS error, % | RMS ‖error‖, % range | reported 1σ along LOS, % | mean NEES, random model (95%: {lo3:.2f}–{hi3:.2f}) |")
    print("|---|---|---|---|---|")
    for sc in scs:
        run = runs[sc.name]
        if not run.err:
            continue
        rng = np.linalg.norm(sc.r_cam_m)
        los = sc.r_cam_m / rng
        mean_a, rms, _ = stats(run.oracle_err, rng, los)
        err, cov = np.asarray(run.oracle_err), np.asarray(run.oracle_cov)
        nees = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cov), err)
        sig_los = 100 * np.sqrt(np.median(np.einsum("i,nij,j->n", los, cov, los))) / rng
        print(f"| {sc.name} | {mean_a:+.5f} | {rms:.5f} | {sig_los:.5f} | {nees.mean():.2f} |")

    print("\n## Horizon vs naive ellipse centre-and-size vs extraction's conic position (same limb points)\n")
    print("| scenario | horizon: mean along-LOS, % | horizon: RMS cross-LOS, px | naive: mean along-LOS, % | naive: RMS cross-LOS, px | "
          "conic: mean along-LOS, % | conic: RMS cross-LOS, px |")
    print("|---|---|---|---|---|---|---|")
    for sc in scs:
        run = runs[sc.name]
        if not run.err:
            continue
        rng = np.linalg.norm(sc.r_cam_m)
        los = sc.r_cam_m / rng
        cells = []
        for errs in (run.err, run.naive_err, run.conic_err):
            e = np.asarray(errs)
            along = e @ los
            cross = e - along[:, None] * los[None]
            cross_px = np.linalg.norm(cross, axis=1) / rng / sc.camera.ifov_rad
            cells += [f"{100 * np.mean(along) / rng:+.4f}", f"{np.sqrt(np.mean(cross_px**2)):.3f}"]
        print(f"| {sc.name} | " + " | ".join(cells) + " |")

    print("\n## Timings (median per frame, same run)\n")
    print("| scenario | extraction (du), ms | horizon solve + covariance, ms | naive conversion, ms | horizon / extraction |")
    print("|---|---|---|---|---|")
    for sc in scs:
        run = runs[sc.name]
        if not run.err:
            continue
        te, th, tn = (1e3 * np.median(x) for x in (run.t_extract, run.t_horizon, run.t_naive))
        print(f"| {sc.name} | {te:.0f} | {th:.1f} | {tn:.3f} | {th / te:.3f} |")
    print(f"\nfailures: " + ", ".join(f"{sc.name}: {runs[sc.name].failures}" for sc in scs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
