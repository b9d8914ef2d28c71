"""Saturated limbs: the product path (``opnav.measure.pipeline.measure_image``, what ``opnav measure`` and
``opnav replay`` run) on this project's renders (``opnav.sim.limb_scenarios``) from unsaturated to 16× over full
well, full disk and gibbous, against the analytic limb (``LimbTruth.center_px`` and apparent radius).

    python scripts/bench_saturation.py [--seeds 5] [--size 256] [--radius 60] [--method du]

Sensor: gain 8 e⁻/DN, full well 30,000 e⁻ (saturation 3,850 DN, below the 12-bit clip: the read noise scatters the
clipped pixels, as in ``datasets/default.toml``), read noise 10 e⁻; lunar-Lambert body, Gaussian PSF σ 0.8 px.
Variants: ``main`` — saturation ignored (``ExtractionConfig(saturated_points="ignore")``, the behaviour before it was
handled); ``keep`` — the default: level detected, saturated limb points flagged and the clipped edge modelled (or the
correction skipped with the reason); ``drop`` — saturated points left out when enough others remain; ``keep, PSF
given`` — the default with the PSF σ known (``--psf-sigma``, or replay's sequence PSF).  Prints per scene and variant:
centre error RMS and radius error mean (px), the radius error over its stated σ (RMS), the PSF σ the correction used
(median), the mean share of limb points
that saw saturated pixels, the level found, and the photometric note of the first seed.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from opnav.limb import ExtractionConfig
from opnav.measure.pipeline import Photometry, measure_image
from opnav.sim import limb_scenarios as ls
from opnav.sim.render import OpticsConfig, SurfaceConfig
from opnav.sim.sensor import apply_sensor

FULL_WELL_E = 30000.0
GAIN = 8.0
PSF_PX = 0.8
EXPOSURES = (0.6, 1.2, 1.5, 4.0, 16.0)
"""Brightest pixel's expected charge over the full well."""
PHASES = {"full": 0.0, "gibbous 60°": 60.0}
VARIANTS = {
    "main": ({"saturated_points": "ignore"}, Photometry()),
    "keep": ({}, Photometry()),
    "drop": ({"saturated_points": "drop"}, Photometry()),
    "keep, PSF given": ({}, Photometry(psf_sigma_px=PSF_PX)),
}


def scene(phase_deg: float, over: float, *, size: int, radius_px: float) -> ls.Scene:
    """A lunar-Lambert body of ``radius_px`` whose brightest pixel collects ``over`` × the full well."""
    c = (size - 1) / 2.0
    s = ls.LimbScenario("saturation", size=size, focal_px=50.0 * size, radius_px=radius_px, center_px=(c + 0.3, c + 1.6),
                        phase_deg=phase_deg, sun_azimuth_deg=200.0, surface=SurfaceConfig(reflectance="lunar_lambert"),
                        optics=OpticsConfig(psf_sigma_px=PSF_PX), peak_e=over * FULL_WELL_E)
    sc = ls.build(s)
    return replace(sc, sensor=replace(sc.sensor, gain_e_per_dn=GAIN, full_well_e=FULL_WELL_E))


def run(sc: ls.Scene, seeds: int, method: str) -> dict[str, dict]:
    out = {}
    for name, (knobs, photometry) in VARIANTS.items():
        config = ExtractionConfig(method=method, **knobs)
        e, dr, z, psf, share, level, notes, t = [], [], [], [], [], set(), [], []
        for seed in range(seeds):
            img = apply_sensor(sc.signal_e, sc.sensor, np.random.default_rng(seed))
            t0 = time.perf_counter()
            fm = measure_image(0, img, sc.camera, config, body=sc.body, R_cam_from_body=sc.R_cam_from_body,
                               sun_dir_cam=sc.sun_dir_cam, photometry=photometry, gain_e_per_dn=GAIN)
            t.append(time.perf_counter() - t0)
            m = fm.measurement
            notes.append(fm.photometry)
            if not m:
                continue
            e.append(np.linalg.norm(m.center_px - sc.truth.center_px))
            dr.append((m.apparent_radius_rad - sc.truth.apparent_radius_rad) * sc.camera.fx)
            z.append(abs(m.apparent_radius_rad - sc.truth.apparent_radius_rad) / m.apparent_radius_sigma_rad)
            prof = fm.extraction.limb_offsets
            psf.append(np.nan if prof is None else prof.psf_sigma_px)
            sat = fm.raw.saturation
            share.append(0.0 if sat is None else sat.n_points / (len(fm.raw.limb_points.uv_px) + sat.n_dropped))
            level.add("—" if sat is None or sat.level_dn is None else f"{sat.level_dn:.0f} {sat.source}")
        out[name] = {"e": np.sqrt(np.mean(np.square(e))) if e else np.nan, "dr": np.mean(dr) if dr else np.nan,
                     "z": np.sqrt(np.mean(np.square(z))) if z else np.nan,
                     "psf": np.nanmedian(psf) if np.any(np.isfinite(psf)) else np.nan, "share": np.mean(share) if share else np.nan,
                     "level": ", ".join(sorted(level)), "note": notes[0], "fails": seeds - len(e), "s": float(np.median(t))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--size", type=int, default=256, help="image side, px")
    ap.add_argument("--radius", type=float, default=60.0, help="apparent radius, px")
    ap.add_argument("--method", default="du")
    args = ap.parse_args(argv)
    print(f"method {args.method}, {args.size}² px, radius {args.radius:g} px, PSF σ {PSF_PX} px, {args.seeds} noise seeds, "
          f"saturation {FULL_WELL_E / GAIN + 100.0:.0f} DN (full well)\n")
    print("| scene | × full well | variant | centre RMS px | radius error px | radius error / σ, RMS | PSF σ used px | "
          "saturated points | level | fails | s/frame | photometric note (seed 0) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, phase in PHASES.items():
        for over in EXPOSURES:
            sc = scene(phase, over, size=args.size, radius_px=args.radius)
            for name, r in run(sc, args.seeds, args.method).items():
                note = r["note"] if len(r["note"]) < 90 else r["note"][:87] + "…"
                print(f"| {label} | {over:g} | {name} | {r['e']:.3f} | {r['dr']:+.3f} | {r['z']:.2f} | {r['psf']:.3f} | "
                      f"{100 * r['share']:.0f} % | "
                      f"{r['level']} | {r['fails']} | {r['s']:.2f} | {note} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
