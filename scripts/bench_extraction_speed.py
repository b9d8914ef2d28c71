"""Speed benchmark: per-stage wall time of each extraction method at 1024² and 2048², against the plain OpenCV
baseline (8-bit image, 5×5 Gaussian, Canny, fitEllipse on all edge pixels: :func:`opencv_baseline`) timed in the
same run (medians over repeats, interleaved).

    python scripts/bench_extraction_speed.py --repeats 15 > /tmp/speed.md
    opnav simulate datasets/default.toml -o /tmp/default.mcap --frames 8
    python scripts/bench_extraction_speed.py --repeats 5 --dataset /tmp/default.mcap --methods du canny
    python scripts/bench_extraction_speed.py --repeats 7 --dataset /tmp/default.mcap --methods du --profile du
    python scripts/bench_extraction_speed.py --repeats 7 --methods du --scenarios full_1024 gibbous_60 crescent_120 \
        small_r15 border_cut textured_oblate_corner low_snr stars_hot_pixels

With ``--scenarios`` the named scenes of ``opnav.sim.limb_scenarios`` are timed one by one (noise seed 0), and
each method's median and largest ratio to the baseline over them is printed: issue 17's "every scene type".
With ``--dataset`` the frames of an opnav MCAP dataset are timed instead of the synthetic scenes
(every frame, every repeat, methods interleaved; medians over frames × repeats), each frame with its
Sun direction, body orientation and the dataset's body radii, as replay passes them.

Stages: validate (dtype/NaN checks, float64 copy), segmentation (§3), edges (the hull band, Prewitt on
the image block, NMS in the band; for Canny the whole Canny call), pseudo_edges (eq. 10–11 and the probe tests),
subpixel (Zernike / polynomial / Gaussian; for Canny the normals and step probes), fit (MSAC +
Halir–Flusser + refinement; ``cv2.fitEllipse``), measure (cone → LOS/position, and for the ``du*``
methods the shape-constrained refit of the known body), saturation (the saturation level and flagged points).  Every method gets the Sun direction and
the body, as replay passes them.  "CPU time" is the process CPU time of the whole call (all threads),
less sensitive than wall time to other jobs on a saturated machine.  The one-time
construction of the Zernike edge-width tables is reported separately (it is cached per process).
"""

from __future__ import annotations

import argparse
import cProfile
import sys
import time

import cv2
import numpy as np

from opnav.bodies import body_from_radii
from opnav.limb import extract, ExtractionConfig, METHODS
from opnav.sim.limb_scenarios import SCENARIOS, LimbScenario, build, noisy_image
from opnav.limb.du.zernike import blur_tables
from profile_table import print_profile_table

STAGES = ("validate", "segmentation", "edges", "pseudo_edges", "subpixel", "fit", "measure", "saturation")


def scenes():
    # the same apparent size relative to the field at both sizes (radius 0.3 × width), gibbous 40°
    for size in (1024, 2048):
        yield size, build(LimbScenario(f"speed_{size}", size=size, focal_px=16.37 * size, radius_px=0.3 * size,
                                       center_px=(0.55 * size + 0.3, 0.47 * size + 0.7), phase_deg=40.0))


BASELINE = "opencv-baseline"


def opencv_baseline(img: np.ndarray):
    """What a user tries first (issue 17's yardstick): the image scaled to 8 bits, a 5×5 Gaussian, ``cv2.Canny``
    with Otsu's level and half of it as thresholds, ``cv2.fitEllipse`` on all edge pixels."""
    lo, hi = float(img.min()), float(img.max())
    u8 = cv2.convertScaleAbs(img, alpha=255.0 / (hi - lo), beta=-255.0 * lo / (hi - lo))
    blur = cv2.GaussianBlur(u8, (5, 5), 0)
    otsu, _ = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return cv2.fitEllipse(cv2.findNonZero(cv2.Canny(blur, 0.5 * otsu, otsu)))


def time_methods(cases, methods, repeats):
    """Per-stage times (ms) per method over ``cases`` (label, image, camera, extract keywords), and the
    :func:`opencv_baseline`'s total."""
    times = {m: {s: [] for s in STAGES + ("total", "cpu")} for m in (BASELINE, *methods)}
    for _ in range(repeats):
        for label, img, camera, kw in cases:
            t, c = time.perf_counter(), time.process_time()
            opencv_baseline(img)
            times[BASELINE]["total"].append(1e3 * (time.perf_counter() - t))
            times[BASELINE]["cpu"].append(1e3 * (time.process_time() - c))
            for m in methods:  # interleaved so that machine load hits all methods alike
                t, c = time.perf_counter(), time.process_time()
                res = extract(img, camera, ExtractionConfig(method=m), **kw)
                total, cpu = time.perf_counter() - t, time.process_time() - c
                if not res:
                    raise RuntimeError(f"{m} failed on {label}: {res.status}: {res.reason}")
                for s in STAGES:
                    times[m][s].append(res.timings_ms.get(s, 0.0))
                times[m]["total"].append(1e3 * total)
                times[m]["cpu"].append(1e3 * cpu)
    return times


def print_rows(label, times) -> dict[str, float]:
    """One table row per method; returns each method's ratio of median totals to the baseline's."""
    base = float(np.median(times[BASELINE]["total"]))
    ratios = {}
    for m, t in times.items():
        med = {s: float(np.median(v)) if v else float("nan") for s, v in t.items()}
        cells = " | ".join("—" if np.isnan(med[s]) else f"{med[s]:.1f}" for s in STAGES)
        ratios[m] = med["total"] / base
        print(f"| {label} | {m} | {cells} | {med['total']:.1f} | {ratios[m]:.2f} | {med['cpu']:.1f} |")
    return ratios


def dataset_cases(path):
    from opnav.mcap_format import DatasetReader

    reader = DatasetReader(path)
    body = body_from_radii(reader.info.radii_m, name=reader.info.body or "custom")
    for i, f in enumerate(reader):
        kw = {"sun_dir_cam": f.sun_dir_cam, "body": body, "R_cam_from_body": f.R_cam_from_body}
        yield f"frame {i}", np.asarray(f.image), f.camera, kw


def print_profile(cases, method, repeats, top=15):
    """cProfile of ``extract`` with ``method`` over ``cases``: the ``top`` functions by own time, per frame."""
    profile = cProfile.Profile()
    for label, img, camera, kw in cases * repeats:
        profile.runcall(extract, img, camera, ExtractionConfig(method=method), **kw)
    n = len(cases) * repeats
    print(f"\ncProfile of `{method}`, {n} calls: top {top} functions by own time (ms per frame; profiler overhead included)\n")
    print_profile_table(profile, n, top=top)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--methods", nargs="*", default=list(METHODS))
    p.add_argument("--dataset", help="time the frames of this opnav MCAP dataset instead of the synthetic scenes")
    p.add_argument("--scenarios", nargs="+", metavar="NAME", choices=sorted(SCENARIOS),
                   help="time these opnav.sim.limb_scenarios scenes (noise seed 0) instead, one row each, "
                        "then each method's median and largest ratio over them")
    p.add_argument("--profile", metavar="METHOD", help="also print a cProfile table (top 15 by own time) of this method")
    a = p.parse_args(argv)
    t = time.perf_counter()
    blur_tables(5)
    t_tables = time.perf_counter() - t
    print(f"One-time Zernike 5×5 edge-width table construction: {1e3 * t_tables:.0f} ms (cached per process).\n")
    print("| image | method | " + " | ".join(STAGES) + " | total (ms) | ratio to the OpenCV baseline | CPU time (ms) |")
    print("|---|---|" + "---|" * len(STAGES) + "---|---|---|")
    if a.scenarios:
        cases, ratios = [], []
        for name in a.scenarios:
            sc = build(name)
            kw = {"sun_dir_cam": sc.sun_dir_cam, "body": sc.body, "R_cam_from_body": sc.R_cam_from_body}
            cases.append((name, noisy_image(sc, 0), sc.camera, kw))
            ratios.append(print_rows(name, time_methods(cases[-1:], a.methods, a.repeats)))
        print("\n| method | median ratio over the scenes | largest ratio |\n|---|---|---|")
        for m in a.methods:
            r = [x[m] for x in ratios]
            print(f"| {m} | {np.median(r):.2f} | {max(r):.2f} ({a.scenarios[int(np.argmax(r))]}) |")
    elif a.dataset:
        cases = list(dataset_cases(a.dataset))
        h, w = cases[0][1].shape
        print_rows(f"{a.dataset} ({len(cases)} frames, {w}×{h})", time_methods(cases, a.methods, a.repeats))
    else:
        cases = []
        for size, sc in scenes():
            kw = {"sun_dir_cam": sc.sun_dir_cam, "body": sc.body, "R_cam_from_body": sc.R_cam_from_body}
            cases.append((f"the {size}² scene", noisy_image(sc, 0), sc.camera, kw))
            print_rows(f"{size}²", time_methods(cases[-1:], a.methods, a.repeats))
    if a.profile:
        print_profile(cases, a.profile, a.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
