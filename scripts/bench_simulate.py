"""Simulator benchmarks: render throughput and render accuracy versus sampling.

Render section (``render``): frames/s of ``opnav.sim.render.render_frame`` at 1024² and 2048²
for a full disk (diameter about half the field, 20° phase) and a crescent (140° phase), with a
textured lunar-Lambert Moon, 0.8 px PSF, the sensor model and a 4000-star sky; median of
``--repeats`` runs.  Baselines timed in the same run: the sensor model alone (the per-pixel
floor every frame pays) and, at 1024², brute-force tracing of every pixel of the image at the
limb sampling rate (what the bounding box and the adaptive sampling avoid).

Accuracy section (``accuracy``): for the same scenes at 1024², the largest limb-pixel coverage
error against dense sampling of the exact conic, and the pixel-signal and centroid errors of
the default and the scenario sampling against a finely sampled reference.

Profile section (``profile``): where a 1024² frame's CPU time goes, in the same run — the render's
sampling tiers (pixels, samples, CPU and ns per sample of each ``_accumulate`` call), the stages of
``render_frame`` (classification, tracing, PSF, stars, sensor), the sensor's random draws, and a
cProfile table (CPU clock, ranked by own time); every row also as a ratio to one plain numpy pass
over a 1024² float64 image (``a * 1.0001``), a yardstick that scales with the machine's load.

End-to-end section (``simulate``): ``datasets/default.toml`` (or ``--scenario``) through
``opnav.sim.simulator.simulate`` and ``opnav.mcap_format.write_dataset`` into a temporary file, as
``opnav simulate`` does; median of ``--sim-repeats`` runs, with the per-frame render cost, the
part of it spent on the Cramér–Rao bound of the body (``opnav.sim.simulator.frame_bound``), the
MCAP write cost and the sensor-model floor timed in the same run.

``--against REV`` adds, to the render rows and the end-to-end run, the renderer and sensor model of git revision REV (loaded
from ``git show``), timed interleaved with the current ones, with the largest signal difference in DN
and whether the images are byte-identical.

Run ``python scripts/bench_simulate.py`` (add ``--quick`` for one repeat at 1024² only).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types
from dataclasses import fields, replace
from pathlib import Path
from unittest import mock

import numpy as np
from profile_table import print_profile_table

from opnav.bodies import get_body
from opnav.camera import Camera
from opnav.geometry import conic_residual, limb_truth
from opnav.mcap_format import write_dataset
from opnav.sim import render, simulator
from opnav.sim.render import (
    AU_M,
    OpticsConfig,
    SurfaceConfig,
    _accumulate,
    _scene,
    render_coverage,
    render_frame,
    render_signal,
)
from opnav.sim.scenario import load_scenario
from opnav.sim.sensor import POISSON_NORMAL_THRESHOLD_E, SensorConfig, apply_sensor
from opnav.sim.simulator import dataset_info, plan_simulation, simulate, simulate_frame
from opnav.sim.starfield import random_catalog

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


def _module_at(rev: str, path: str, name: str) -> types.ModuleType:
    """Module ``path`` of this repository as of git revision ``rev``, loaded under ``name`` (the reference
    renderer that the ``--against`` rows time and compare with)."""
    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "-C", str(root), "show", f"{rev}:{path}"], check=True, capture_output=True,
                         text=True).stdout
    mod = types.ModuleType(name)
    sys.modules[name] = mod
    exec(compile(src, f"{rev}:{path}", "exec"), mod.__dict__)
    return mod


def reference_render(rev: str) -> tuple[types.ModuleType, dict]:
    """render.py of revision ``rev`` taking this tree's configs, and the optics defaults it had that differ."""
    old_render = _module_at(rev, "opnav/sim/render.py", "_reference_render")
    old_defaults = {f.name: f.default for f in fields(old_render.OpticsConfig)}
    changed = {f.name: old_defaults[f.name] for f in fields(OpticsConfig)
               if f.name in old_defaults and old_defaults[f.name] != f.default}
    old_render.SurfaceConfig, old_render.OpticsConfig = SurfaceConfig, OpticsConfig
    return old_render, changed


def reference_render_frame(rev: str, *, own_defaults: bool = False):
    """``render_frame`` of revision ``rev`` (its render.py with its sensor.py), taking this tree's configs;
    with ``own_defaults`` an optics field left at this tree's default takes revision ``rev``'s default
    (e.g. ``supersample``, 2 before issue 17's interior rule), so each renderer runs at its own defaults."""
    old_render, changed = reference_render(rev)
    old_sensor = _module_at(rev, "opnav/sim/sensor.py", "_reference_sensor")
    old_render.apply_sensor = old_sensor.apply_sensor

    def render_frame_at_its_defaults(*args, optics, **kwargs):
        own = {k: v for k, v in changed.items() if getattr(optics, k) == OpticsConfig.__dataclass_fields__[k].default}
        return old_render.render_frame(*args, optics=replace(optics, **own), **kwargs)

    return render_frame_at_its_defaults if own_defaults else old_render.render_frame


def render_section(sizes: list[int], repeats: int, against: str | None) -> None:
    dirs, mags = random_catalog(4000, seed=1, mag_min=-7.0, mag_max=-3.0)
    reference = None if against is None else reference_render_frame(against, own_defaults=True)
    print(f"## Render throughput (render_frame: trace + PSF + stars + sensor; load average {_load()})\n")
    print(f"median of {repeats} runs; optics supersample={OPTICS.supersample}, "
          f"limb_supersample={OPTICS.limb_supersample}; textured lunar-Lambert; 4000-star sky. "
          "numpy passes: CPU per frame over the CPU of one `a * 1.0001` pass over a float64 image of the same size"
          + ("" if against is None else f"; reference: `render_frame` of revision {against}, timed interleaved") + "\n")
    head = "| image | scene | wall s | frames/s (wall) | CPU s | frames/s (CPU) | numpy passes | sensor-only CPU s |"
    rule = "|---|---|---|---|---|---|---|---|"
    if reference is not None:
        head += f" {against} CPU s | speed-up (CPU) | max signal difference DN | image bytes equal |"
        rule += "---|---|---|---|"
    print(head)
    print(rule)
    for w in sizes:
        a = np.random.default_rng(0).random((w, w))
        _, yard = _median_time(lambda: a * 1.0001, 20)
        for label, phase in SCENES.items():
            cam, R, r, sun = scene(w, phase)

            def frame(fn=render_frame):
                return fn(cam, BODY, R, r, sun, AU_M, surface=SURFACE, optics=OPTICS, sensor=SENSOR,
                          rng=np.random.default_rng(0), stars_dir_cam=dirs, stars_mag=mags)

            now = frame()  # warm caches
            wall, cpu, ref_cpu = [], [], []
            for _ in range(repeats):
                t, c = _median_time(frame, 1)
                wall.append(t)
                cpu.append(c)
                if reference is not None:
                    ref_cpu.append(_median_time(lambda: frame(reference), 1)[1])
            t, c = statistics.median(wall), statistics.median(cpu)
            sig = np.full((w, w), 5000.0)
            _, cs = _median_time(lambda: apply_sensor(sig, SENSOR, np.random.default_rng(0)), repeats)
            row = (f"| {w}² | {label} | {t:.3f} | {1.0 / t:.2f} | {c:.3f} | {1.0 / c:.2f} | {c / yard:.0f} |"
                   f" {cs:.3f} |")
            if reference is not None:
                old = frame(reference)
                diff = np.abs(now.signal_e - old.signal_e).max() / SENSOR.gain_e_per_dn
                rc = statistics.median(ref_cpu)
                row += f" {rc:.3f} | {rc / c:.2f}× | {diff:.1e} | {'yes' if now.image.tobytes() == old.image.tobytes() else 'no'} |"
            print(row)
    cam, R, r, sun = scene(1024, 20.0)
    sc = _scene(cam, BODY, R, r, sun, AU_M, SURFACE, OPTICS, SENSOR.exposure_s, SENSOR.quantum_efficiency)
    cols, rows = np.meshgrid(np.arange(1024), np.arange(1024))
    n = OPTICS.limb_supersample
    _, brute = _median_time(lambda: _accumulate(cam, sc, cols.ravel(), rows.ravel(), n, coverage_only=False), 1)
    _, adaptive = _median_time(lambda: render_signal(cam, BODY, R, r, sun, AU_M, surface=SURFACE, optics=OPTICS,
                                                     exposure_s=SENSOR.exposure_s), 1)
    print(f"\nBrute force, 1024² full disk, every pixel at {n}×{n} samples (1 run, CPU): {brute:.2f} s; "
          f"box + adaptive sampling (render_signal, 1 run, CPU): {adaptive:.3f} s — {brute / adaptive:.0f}× less.\n")


def _load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def _numpy_pass_cpu(repeats: int = 20) -> float:
    """CPU s of one plain numpy pass over a 1024² float64 image (the yardstick of the profile)."""
    a = np.random.default_rng(0).random((1024, 1024))
    return _median_time(lambda: a * 1.0001, repeats)[1]


def _tier_name(n: int, interior: bool) -> str:
    """The sampling tier of ``render._render_body`` that an ``_accumulate`` call with n samples per side is."""
    if not interior:
        return "limb band"
    names = {OPTICS.limb_supersample: "terminator",
             max(OPTICS.supersample, OPTICS.limb_supersample // 2): "near-limb band next to the limb band",
             max(OPTICS.supersample, 2, OPTICS.limb_supersample // 4): "near-limb band, eq. 5 (with its neighbours)",
             OPTICS.supersample: "interior, eq. 5 (with its neighbours)"}
    return names.get(n, f"n={n}")


def profile_section(repeats: int) -> None:
    """Per-tier and per-stage CPU of a 1024² full-disk frame and a cProfile table, with the numpy yardstick."""
    dirs, mags = random_catalog(4000, seed=1, mag_min=-7.0, mag_max=-3.0)
    yard = _numpy_pass_cpu()
    print(f"## CPU profile of one 1024² frame (load average {_load()})\n")
    print(f"Yardstick: one numpy pass over a 1024² float64 image = {1e3 * yard:.2f} ms CPU (median of 20).\n")
    for label, phase in SCENES.items():
        cam, R, r, sun = scene(1024, phase)
        tiers: list[tuple[int, bool, int, float]] = []
        accumulate = render._accumulate

        def timed_accumulate(camera, sc, cols, rows, n, **kw):
            c0 = time.process_time()
            out = accumulate(camera, sc, cols, rows, n, **kw)
            tiers.append((n, kw.get("interior", False), cols.size, time.process_time() - c0))
            return out

        def frame():
            return render_frame(cam, BODY, R, r, sun, AU_M, surface=SURFACE, optics=OPTICS, sensor=SENSOR,
                                rng=np.random.default_rng(0), stars_dir_cam=dirs, stars_mag=mags)

        signal = frame().signal_e  # also warms the caches (texture lattice, hot-pixel map)
        runs = []
        with mock.patch.object(render, "_accumulate", timed_accumulate):
            for _ in range(repeats):
                tiers.clear()
                _, total = _median_time(frame, 1)
                runs.append((total, list(tiers)))
        total, tier_rows = sorted(runs, key=lambda x: x[0])[len(runs) // 2]
        _, sensor = _median_time(lambda: apply_sensor(signal, SENSOR, np.random.default_rng(0)), repeats)
        rng = np.random.default_rng(0)
        lit = signal[signal != 0]
        faint, bright = lit[lit < POISSON_NORMAL_THRESHOLD_E], lit[lit >= POISSON_NORMAL_THRESHOLD_E]
        _, poisson = _median_time(lambda: (rng.poisson(faint), rng.standard_normal(bright.size)), repeats)
        _, normal = _median_time(lambda: rng.standard_normal(signal.shape, dtype=np.float32), repeats)
        traced = sum(t for *_, t in tier_rows)
        print(f"### {label}: render_frame {1e3 * total:.0f} ms CPU (median of {repeats}) = "
              f"{total / yard:.0f} numpy passes\n")
        print("| stage / tier | pixels | samples | CPU ms | ns per sample | share of frame | numpy passes |")
        print("|---|---|---|---|---|---|---|")
        for n, interior, px, t in tier_rows:
            name = _tier_name(n, interior)
            print(f"| trace: {name} ({n}×{n}) | {px} | {px * n * n} | {1e3 * t:.1f} | {1e9 * t / (px * n * n):.0f} |"
                  f" {t / total:.1%} | {t / yard:.0f} |")
        rest = total - traced - sensor
        print(f"| classification, PSF blur, stars (rest of render_signal) | | | {1e3 * rest:.1f} | | {rest / total:.1%} |"
              f" {rest / yard:.0f} |")
        print(f"| sensor model (apply_sensor) | {signal.size} | | {1e3 * sensor:.1f} | | {sensor / total:.1%} |"
              f" {sensor / yard:.0f} |")
        print(f"| of which shot-noise draws ({faint.size} Poisson, {bright.size} normal) / read-noise draws | | |"
              f" {1e3 * poisson:.1f} / {1e3 * normal:.1f} | | "
              f"{poisson / total:.1%} / {normal / total:.1%} | {poisson / yard:.0f} / {normal / yard:.0f} |\n")
    cam, R, r, sun = scene(1024, 20.0)
    prof = cProfile.Profile(time.process_time)
    prof.enable()
    for _ in range(repeats):
        render_frame(cam, BODY, R, r, sun, AU_M, surface=SURFACE, optics=OPTICS, sensor=SENSOR,
                     rng=np.random.default_rng(0), stars_dir_cam=dirs, stars_mag=mags)
    prof.disable()
    print(f"### cProfile, full disk, {repeats} frames (CPU clock, own time per frame)\n")
    print_profile_table(prof, repeats, top=14)
    print()


def _dense_coverage(conic, cols, rows, n=256):
    g = (np.arange(n) + 0.5) / n - 0.5
    gu, gv = np.meshgrid(g, g)
    out = np.empty(cols.size)
    for i, (c, rr) in enumerate(zip(cols, rows)):
        out[i] = np.mean(conic_residual(conic, np.stack([c + gu.ravel(), rr + gv.ravel()], -1)) < 0)
    return out


def accuracy_section(against: str | None = None) -> None:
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
    print("\nSignal vs a reference rendered at supersample=8, limb_supersample=32 by the current renderer (no PSF;"
          " errors relative to the peak; limb band = within 1 px of a fractional-coverage pixel; the centroid is"
          " the intensity-weighted image centroid)" + ("" if against is None else f"; {against}: its renderer") + ":\n")
    print("| scene | surface | renderer (supersample, limb_supersample) | limb band: max | limb band: 99th pct |"
          " interior: max | interior: 99th pct | centroid shift px |")
    print("|---|---|---|---|---|---|---|---|")
    old = None if against is None else reference_render(against)[0]
    samplings = {"default (1, 8)": (1, 8), "(2, 8)": (2, 8), "scenario (1, 4)": (1, 4)}
    runs = [("current", render_signal, samplings)]
    if old is not None:
        runs.append((against, old.render_signal, {"its default (2, 8)": (2, 8), "scenario (1, 4)": (1, 4)}))
    base = replace(OPTICS, psf_sigma_px=0.0)
    vv, uu = np.mgrid[0:1024, 0:1024]
    for label, phase in SCENES.items():
        cam, R, r, sun = scene(1024, phase)
        cov = render_coverage(cam, BODY, R, r)
        band = (cov > 0) & (cov < 1)
        near = np.zeros_like(band)
        near[1:-1, 1:-1] = band[1:-1, 1:-1] | band[2:, 1:-1] | band[:-2, 1:-1] | band[1:-1, 2:] | band[1:-1, :-2]
        for surface_name, surface in (("untextured", SurfaceConfig(reflectance="lunar_lambert", albedo=0.12)),
                                      ("textured", SURFACE)):
            def sig(fn, ss, ls):
                return fn(cam, BODY, R, r, sun, AU_M, surface=surface, optics=replace(base, supersample=ss,
                          limb_supersample=ls), exposure_s=5e-5)[0]

            ref = sig(render_signal, 8, 32)
            lit = ref > 1e-3 * ref.max()
            c_ref = np.array([(ref * uu).sum(), (ref * vv).sum()]) / ref.sum()
            for who, fn, table in runs:
                for name, (ss, ls) in table.items():
                    img = sig(fn, ss, ls)
                    rel = np.abs(img - ref) / ref.max()
                    c_img = np.array([(img * uu).sum(), (img * vv).sum()]) / img.sum()
                    band_err, inner_err = rel[near & lit], rel[~near & lit]
                    print(f"| {label} | {surface_name} | {who} {name} | {band_err.max():.1e} | "
                          f"{np.percentile(band_err, 99):.1e} | {inner_err.max():.1e} | "
                          f"{np.percentile(inner_err, 99):.1e} | {np.hypot(*(c_img - c_ref)):.1e} |")
    print()


DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "datasets" / "default.toml"


def simulate_section(scenario_path: Path, repeats: int, against: str | None) -> None:
    """End-to-end simulate + MCAP write of a scenario file, with its parts timed separately."""
    sc = load_scenario(scenario_path)
    n = sc.time.n_frames
    print(f"## End-to-end simulation ({scenario_path.name}: {n} frames, "
          f"{sc.camera.width}×{sc.camera.height}, stars {'on' if sc.stars.enabled else 'off'})\n")
    _, plan_cpu = _median_time(lambda: plan_simulation(sc), repeats)
    plan = plan_simulation(sc)
    frame_cpu = []
    bound_cpu = []
    frames = []

    def timed_bound(*args):
        c0 = time.process_time()
        bound = frame_bound(*args)
        bound_cpu.append(time.process_time() - c0)
        return bound

    frame_bound = simulator.frame_bound
    with mock.patch.object(simulator, "frame_bound", timed_bound):  # the CRLB's share of each simulate_frame
        for i in range(n):
            c0 = time.process_time()
            frames.append(simulate_frame(plan, i))
            frame_cpu.append(time.process_time() - c0)
    sig = np.full((sc.camera.height, sc.camera.width), 5000.0)
    _, sensor_cpu = _median_time(lambda: apply_sensor(sig, sc.sensor, np.random.default_rng(0)), 5)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mcap"
        write_wall, write_cpu = _median_time(lambda: write_dataset(out, dataset_info(sc), frames), repeats)
        size_mb = out.stat().st_size / 2**20

        def end_to_end():
            info, it = simulate(sc)
            write_dataset(out, info, it)

        reference = None if against is None else reference_render_frame(against)
        runs, ref_runs = [], []
        for _ in range(repeats):  # interleaved with the reference, so both see the same load
            runs.append(_median_time(end_to_end, 1))
            if reference is not None:
                with mock.patch.object(simulator, "render_frame", reference):
                    ref_runs.append(_median_time(end_to_end, 1))
        wall, cpu = (statistics.median(x) for x in zip(*runs))
        if reference is not None:
            ref_wall, ref_cpu = (statistics.median(x) for x in zip(*ref_runs))
    print(f"median of {repeats} runs (wall and CPU); per-frame numbers from one pass over all frames"
          f" (load average {_load()})\n")
    print("| part | CPU s | per frame CPU ms | share of end-to-end CPU |")
    print("|---|---|---|---|")
    print(f"| plan (trajectory, ephemeris, attitude, truth for all frames) | {plan_cpu:.3f} | {1e3 * plan_cpu / n:.1f} |"
          f" {plan_cpu / cpu:.1%} |")
    print(f"| render + sensor (simulate_frame), sum | {sum(frame_cpu):.2f} | median {1e3 * statistics.median(frame_cpu):.0f},"
          f" first {1e3 * frame_cpu[0]:.0f}, last {1e3 * frame_cpu[-1]:.0f} | {sum(frame_cpu) / cpu:.1%} |")
    rest = sum(frame_cpu) - sum(bound_cpu)
    print(f"| of which the Cramér–Rao bound of the body (frame_bound), sum | {sum(bound_cpu):.2f} | median "
          f"{1e3 * statistics.median(bound_cpu):.1f} | {sum(bound_cpu) / cpu:.1%} (+{sum(bound_cpu) / rest:.1%} on the rest of simulate_frame) |")
    print(f"| MCAP write of the rendered frames (zstd, {size_mb:.1f} MiB) | {write_cpu:.2f} | {1e3 * write_cpu / n:.1f} |"
          f" {write_cpu / cpu:.1%} |")
    print(f"| baseline: sensor model alone, one frame | {sensor_cpu:.3f} | {1e3 * sensor_cpu:.0f} |"
          f" ×{n}: {n * sensor_cpu / cpu:.1%} |")
    print(f"\n**End to end** (simulate + write_dataset, as `opnav simulate`): wall {wall:.1f} s "
          f"({n / wall:.2f} frames/s), CPU {cpu:.1f} s ({n / cpu:.2f} frames/s); "
          f"end-to-end CPU / sensor-only floor = {cpu / (n * sensor_cpu):.1f}.\n")
    if against is not None:
        print(f"With the renderer and sensor of {against} (same run, interleaved): wall {ref_wall:.1f} s, CPU {ref_cpu:.1f} s"
              f" — the current code takes {cpu / ref_cpu:.2f}× its CPU.\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048], help="image widths (square images)")
    p.add_argument("--repeats", type=int, default=5, help="runs per timing (median reported)")
    p.add_argument("--quick", action="store_true", help="one repeat at 1024² only, no accuracy section")
    p.add_argument("--sections", nargs="+", default=["render", "profile", "accuracy", "simulate"],
                   choices=["render", "profile", "accuracy", "simulate"])
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario of the simulate section")
    p.add_argument("--sim-repeats", type=int, default=3, help="end-to-end runs of the simulate section (median)")
    p.add_argument("--against", metavar="REV", default=None,
                   help="also time the renderer and sensor of git revision REV (e.g. db97e98, before issue 17) "
                        "interleaved with the current ones, and compare their output")
    args = p.parse_args(argv)
    if args.quick:
        args.sizes, args.repeats, args.sections = [1024], 1, ["render"]
    if "render" in args.sections:
        render_section(args.sizes, args.repeats, args.against)
    if "profile" in args.sections:
        profile_section(args.repeats)
    if "accuracy" in args.sections:
        accuracy_section(args.against)
    if "simulate" in args.sections:
        simulate_section(args.scenario, args.sim_repeats, args.against)
    return 0


if __name__ == "__main__":
    sys.exit(main())
