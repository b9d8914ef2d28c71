"""Accuracy that transfers: the product path (``opnav.measure.pipeline.measure_image``, what ``opnav measure``
and ``opnav replay`` run) on images of the independent renderer (``scripts/independent_render.py``, never
used for calibration), with the photometric correction off, with the law given and with the law
estimated from the image.

    python scripts/bench_transfer.py [--seeds 30] [--scenes NAME ...] [--method du] [--cache DIR] [--offset-model]
                                     [--variants NAME ...]

Prints, per scene and variant: centre error RMS (px) and its ratio to the image's Cramér–Rao bound,
apparent-radius bias (px), single-image position error RMS (% of range), mean position NEES (3 dof) with
its 95 % band and verdict, and the median time of the correction against the extraction's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import independent_render as ir  # noqa: E402

from opnav.bodies import body_from_radii  # noqa: E402
from opnav.limb import ExtractionConfig  # noqa: E402
from opnav.measure.pipeline import Photometry, measure_image  # noqa: E402
from opnav.photometry import ReflectanceLaw  # noqa: E402
from opnav.stats import mean_chi2_band  # noqa: E402

VARIANTS = ("raw", "law given", "law estimated")
OFFSET_MODEL_VARIANTS = ("offset model, law given", "offset model, law estimated")
"""With ``--offset-model``: the same two with the limb placed by the offset model (``Photometry(profile_fit=False)``)
instead of the limb-profile fit (``opnav.limb.profile_fit``, the default)."""


def scene_law(sc) -> ReflectanceLaw:
    """The law the scene is rendered with, stated in full (Hapke's with the renderer's H function)."""
    return ReflectanceLaw(sc.law, **sc.law_params, h_function=sc.hapke_H if sc.law == "hapke" else None)


def run_scene(sc, seeds: int, method: str, variants=VARIANTS) -> dict[str, dict]:
    camera = sc.camera()
    body = body_from_radii(sc.radii_m)
    tr = ir.truth(sc)
    options = {"raw": Photometry(enabled=False), "law given": Photometry(law=scene_law(sc)), "law estimated": Photometry(),
               "offset model, law given": Photometry(law=scene_law(sc), profile_fit=False),
               "offset model, law estimated": Photometry(profile_fit=False)}
    out = {v: {"e": [], "dr": [], "pos": [], "nees": [], "t_ext": [], "t_cor": [], "fail": 0, "notes": set()} for v in variants}
    config = ExtractionConfig(method=method)
    for seed in range(seeds):
        img = ir.noisy_image(sc, seed)
        for v in variants:
            fm = measure_image(0, img, camera, config, body=body, R_cam_from_body=sc.R, sun_dir_cam=sc.sun,
                               photometry=options[v], gain_e_per_dn=sc.sensor.gain_e_per_dn)
            s = out[v]
            s["notes"].add(fm.photometry)
            m = fm.measurement
            if not m:
                s["fail"] += 1
                continue
            t = fm.extraction.timings_ms
            s["t_cor"].append(t.get("photometric", 0.0) + t.get("law_fit", 0.0))
            s["t_ext"].append(sum(x for k, x in fm.raw.timings_ms.items() if k not in ("photometric", "law_fit")))
            s["e"].append(m.center_px - tr.centre_px)
            s["dr"].append(m.apparent_radius_rad * camera.fx - tr.apparent_radius_rad * camera.fx)
            e = m.position_cam_m - sc.r
            s["pos"].append(100.0 * np.linalg.norm(e) / sc.range_m)
            P = m.position_cov_cam_m2
            s["nees"].append(float(e @ np.linalg.solve(P, e)) if np.all(np.isfinite(P)) else np.nan)
    return {"truth": tr, **out}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--scenes", nargs="*", default=None, help="scene names (default: all of independent_render.scenes())")
    ap.add_argument("--method", default="du")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/opnav_independent_cache"),
                    help="cache of the noise-free renders (default %(default)s)")
    ap.add_argument("--offset-model", action="store_true",
                    help="also the law given and estimated with the limb placed by the offset model (Photometry(profile_fit=False))")
    ap.add_argument("--variants", nargs="*", default=None, help="only these variants (names as printed)")
    args = ap.parse_args(argv)
    variants = VARIANTS + (OFFSET_MODEL_VARIANTS if args.offset_model else ())
    if args.variants:
        variants = tuple(v for v in variants if v in args.variants)
    ir.set_cache_dir(args.cache)
    names = args.scenes or list(ir.scenes())
    print(f"method {args.method}, {args.seeds} noise seeds per scene, scenes from scripts/independent_render.py\n")
    print("| scene | variant | centre RMS px | / CRLB | radius bias px | position RMS % range | mean NEES (95 % band) | "
          "inside | correction / extraction ms | fails | law |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        sc = ir.scene(name)
        t0 = time.perf_counter()
        res = run_scene(sc, args.seeds, args.method, variants)
        crlb = res["truth"].crlb_sigma_px
        for v in variants:
            s = res[v]
            if not s["e"]:
                print(f"| {name} | {v} | — | — | — | — | — | — | — | {s['fail']} | |")
                continue
            e = np.array(s["e"])
            rms = float(np.sqrt(np.mean(np.sum(e * e, axis=1)) / 2))  # per axis, like the CRLB σ
            nees = np.array(s["nees"])
            nees = nees[np.isfinite(nees)]
            band = mean_chi2_band(3, max(len(nees), 1))
            mean_nees = float(np.mean(nees)) if len(nees) else np.nan
            inside = "yes" if band.contains(mean_nees) else "no"
            print(f"| {name} | {v} | {rms:.4f} | {rms / crlb:.1f} | {np.mean(s['dr']):+.4f} | {np.sqrt(np.mean(np.square(s['pos']))):.4f} | "
                  f"{mean_nees:.2f} ({band.lower:.2f}–{band.upper:.2f}) | {inside} | "
                  f"{np.median(s['t_cor']):.1f} / {np.median(s['t_ext']):.1f} | {s['fail']} | {', '.join(sorted(s['notes']))} |",
                  flush=True)
        print(f"[{name}: {time.perf_counter() - t0:.0f} s]", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
