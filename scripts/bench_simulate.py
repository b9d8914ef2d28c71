"""Simulator benchmarks: render throughput and render accuracy versus sampling.

Render section (``render``): frames/s of ``opnav.render.render_frame`` at 1024² and 2048²
for a full disk (diameter about half the field, 20° phase) and a crescent (140° phase), with a
textured lunar-Lambert Moon, 0.8 px PSF, the sensor model and a 4000-star sky; median of
``--repeats`` runs.  Baselines timed in the same run: the sensor model alone (the per-pixel
floor every frame pays) and, at 1024², brute-force tracing of every pixel of the image at the
limb sampling rate (what the bounding box and the adaptive sampling avoid).

Accuracy section (``accuracy``): for the same scenes at 1024², the largest limb-pixel coverage
error against dense sampling of the exact conic, and the pixel-signal and centroid errors of
the default and the scenario sampling against a finely sampled reference.

Run ``python scripts/bench_simulate.py`` (add ``--quick`` for one repeat at 1024² only).
Other sections (end-to-end simulation) may be added as further functions called from ``main``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace

import numpy as np

from opnav.bodies import get_body
from opnav.camera import Camera
from opnav.geometry import conic_residual, limb_truth
from opnav.render import AU_M, OpticsConfig, SurfaceConfig, _accumulate, _scene, render_coverage, render_frame, render_signal
from opnav.sensor import SensorConfig, apply_sensor
from opnav.starfield import random_catalog

BODY = get_body("moon")
SURFACE = SurfaceConfig(reflectance="lunar_lambert", albedo=0.12, texture_amplitude=0.15, texture_seed=4)
OPTICS = OpticsConfig(psf_sigma_px=0.8)
SENSOR = SensorConfig(exposure_s=5e-5, hot_pixel_fraction=1e-5, cosmic_rays_per_frame=2.0)
SCENES = {"full disk (20° phase)": 20.0, "crescent (140° phase)": 140.0}


def scene(width: int, phase_deg: float):
    """Camera, attitude, body centre and Sun direction: the disk spans half the field, slightly off-axis."""
    cam = Camera.from_fov(np.radians(10.0), width)
    half_angle = 0.25 * np.radians(10.0)  # limb radius = a quarter of the field width
    rho = BODY.radii_m[0] / np.sin(half_angle)
    direction = np.array([0.01, -0.006, 1.0])
    r = rho * direction / np.linalg.norm(direction)
    a = np.radians(phase_deg)
    to_cam = -r / rho
    sun = np.cos(a) * to_cam + np.sin(a) * np.array([1.0, 0.0, 0.0])
    sun /= np.linalg.norm(sun)
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # pole along +v
    return cam, R, r, sun


def _median_time(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and median CPU (process) time of ``repeats`` calls, s.  On a shared machine
    the CPU time is the steadier of the two (single-threaded code: CPU ≤ wall)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def render_section(sizes: list[int], repeats: int) -> None:
    dirs, mags = random_catalog(4000, seed=1, mag_min=-7.0, mag_max=-3.0)
    print("## Render throughput (render_frame: trace + PSF + stars + sensor)\n")
    print(f"median of {repeats} runs; optics supersample={OPTICS.supersample}, "
          f"limb_supersample={OPTICS.limb_supersample}; textured lunar-Lambert; 4000-star sky\n")
    print("| image | scene | render_frame wall s | frames/s (wall) | CPU s | frames/s (CPU) | sensor-only CPU s |"
          " render / sensor (CPU) |")
    print("|---|---|---|---|---|---|---|---|")
    for w in sizes:
        for label, phase in SCENES.items():
            cam, R, r, sun = scene(w, phase)

            def frame():
                return render_frame(cam, BODY, R, r, sun, AU_M, surface=SURFACE, optics=OPTICS, sensor=SENSOR,
                                    rng=np.random.default_rng(0), stars_dir_cam=dirs, stars_mag=mags)

            frame()  # warm caches
            t, c = _median_time(frame, repeats)
            sig = np.full((w, w), 5000.0)
            _, cs = _median_time(lambda: apply_sensor(sig, SENSOR, np.random.default_rng(0)), repeats)
            print(f"| {w}² | {label} | {t:.3f} | {1.0 / t:.2f} | {c:.3f} | {1.0 / c:.2f} | {cs:.3f} | {c / cs:.1f} |")
    cam, R, r, sun = scene(1024, 20.0)
    sc = _scene(cam, BODY, R, r, sun, AU_M, SURFACE, OPTICS, SENSOR.exposure_s, SENSOR.quantum_efficiency)
    cols, rows = np.meshgrid(np.arange(1024), np.arange(1024))
    n = OPTICS.limb_supersample
    _, brute = _median_time(lambda: _accumulate(cam, sc, cols.ravel(), rows.ravel(), n, coverage_only=False), 1)
    _, adaptive = _median_time(lambda: render_signal(cam, BODY, R, r, sun, AU_M, surface=SURFACE, optics=OPTICS,
                                                     exposure_s=SENSOR.exposure_s), 1)
    print(f"\nBrute force, 1024² full disk, every pixel at {n}×{n} samples (1 run, CPU): {brute:.2f} s; "
          f"box + adaptive sampling (render_signal, 1 run, CPU): {adaptive:.3f} s — {brute / adaptive:.0f}× less.\n")


def _dense_coverage(conic, cols, rows, n=256):
    g = (np.arange(n) + 0.5) / n - 0.5
    gu, gv = np.meshgrid(g, g)
    out = np.empty(cols.size)
    for i, (c, rr) in enumerate(zip(cols, rows)):
        out[i] = np.mean(conic_residual(conic, np.stack([c + gu.ravel(), rr + gv.ravel()], -1)) < 0)
    return out


def accuracy_section() -> None:
    print("## Render accuracy versus sampling (1024², full disk scene)\n")
    cam, R, r, sun = scene(1024, 20.0)
    truth = limb_truth(cam, BODY.radii_m, R, r)
    print("Limb-pixel coverage vs dense 256×256 sampling of the exact conic (every 7th fractional pixel):\n")
    print("| limb_supersample | max abs coverage error | mean abs |")
    print("|---|---|---|")
    for n in (1, 2, 4, 8):
        cov = render_coverage(cam, BODY, R, r, optics=replace(OPTICS, limb_supersample=n))
        rows, cols = np.nonzero((cov > 0) & (cov < 1))
        rows, cols = rows[::7], cols[::7]
        err = np.abs(cov[rows, cols] - _dense_coverage(truth.conic, cols, rows))
        print(f"| {n} | {err.max():.2e} | {err.mean():.2e} |")
    print("\nSignal vs a reference rendered at supersample=8, limb_supersample=32 (no PSF, untextured"
          " lunar-Lambert; the centroid is the intensity-weighted image centroid):\n")
    print("| scene | sampling | max rel. error, limb band | max rel. error, interior | centroid shift px |")
    print("|---|---|---|---|---|")
    surface = SurfaceConfig(reflectance="lunar_lambert", albedo=0.12)
    base = replace(OPTICS, psf_sigma_px=0.0)
    vv, uu = np.mgrid[0:1024, 0:1024]
    for label, phase in SCENES.items():
        cam, R, r, sun = scene(1024, phase)

        def sig(optics):
            return render_signal(cam, BODY, R, r, sun, AU_M, surface=surface, optics=optics, exposure_s=5e-5)[0]

        ref = sig(replace(base, supersample=8, limb_supersample=32))
        cov = render_coverage(cam, BODY, R, r)
        band = (cov > 0) & (cov < 1)
        near = np.zeros_like(band)
        near[1:-1, 1:-1] = band[1:-1, 1:-1] | band[2:, 1:-1] | band[:-2, 1:-1] | band[1:-1, 2:] | band[1:-1, :-2]
        lit = ref > 1e-3 * ref.max()
        for name, (ss, ls) in {"default (2, 8)": (2, 8), "scenario (1, 4)": (1, 4)}.items():
            img = sig(replace(base, supersample=ss, limb_supersample=ls))
            rel = np.abs(img - ref) / ref.max()
            c_ref = np.array([(ref * uu).sum(), (ref * vv).sum()]) / ref.sum()
            c_img = np.array([(img * uu).sum(), (img * vv).sum()]) / img.sum()
            print(f"| {label} | {name} | {rel[near & lit].max():.1e} | {rel[~near & lit].max():.1e} | "
                  f"{np.hypot(*(c_img - c_ref)):.1e} |")
    print()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048], help="image widths (square images)")
    p.add_argument("--repeats", type=int, default=5, help="runs per timing (median reported)")
    p.add_argument("--quick", action="store_true", help="one repeat at 1024² only, no accuracy section")
    p.add_argument("--sections", nargs="+", default=["render", "accuracy"], choices=["render", "accuracy"])
    args = p.parse_args(argv)
    if args.quick:
        args.sizes, args.repeats, args.sections = [1024], 1, ["render"]
    if "render" in args.sections:
        render_section(args.sizes, args.repeats)
    if "accuracy" in args.sections:
        accuracy_section()
    return 0


if __name__ == "__main__":
    sys.exit(main())
