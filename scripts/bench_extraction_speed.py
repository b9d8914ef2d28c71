"""Speed benchmark: per-stage wall time of each extraction method at 1024² and 2048², against the
Canny + cv2.fitEllipse baseline timed in the same run (medians over repeats, interleaved).

    python scripts/bench_extraction_speed.py --repeats 15 > /tmp/speed.md

Stages: validate (dtype/NaN checks, float64 copy), segmentation (§3), edges (Prewitt + NMS on the
image block; for Canny the whole Canny call), pseudo_edges (eq. 10–11 and the band/probe tests),
subpixel (Zernike / polynomial / Gaussian; for Canny the normals and step probes), fit (MSAC +
Halir–Flusser + refinement; ``cv2.fitEllipse``), measure (cone → LOS/position, and for the ``du*``
methods the shape-constrained refit of the known body).  Every method gets the Sun direction and
the body, as replay passes them.  The one-time
construction of the Zernike edge-width tables is reported separately (it is cached per process).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from opnav.extraction import METHODS, ExtractionConfig, extract
from opnav.limb_scenarios import LimbScenario, build, noisy_image
from opnav.zernike import blur_tables

STAGES = ("validate", "segmentation", "edges", "pseudo_edges", "subpixel", "fit", "measure")


def scenes():
    # the same apparent size relative to the field at both sizes (radius 0.3 × width), gibbous 40°
    for size in (1024, 2048):
        yield size, build(LimbScenario(f"speed_{size}", size=size, focal_px=16.37 * size, radius_px=0.3 * size,
                                       center_px=(0.55 * size + 0.3, 0.47 * size + 0.7), phase_deg=40.0))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--methods", nargs="*", default=list(METHODS))
    a = p.parse_args(argv)
    t = time.perf_counter()
    blur_tables(5)
    t_tables = time.perf_counter() - t
    print(f"One-time Zernike 5×5 edge-width table construction: {1e3 * t_tables:.0f} ms (cached per process).\n")
    print("| image | method | " + " | ".join(STAGES) + " | total (ms) | ratio to canny |")
    print("|---|---|" + "---|" * len(STAGES) + "---|---|")
    for size, sc in scenes():
        img = noisy_image(sc, 0)
        times = {m: {s: [] for s in STAGES + ("total",)} for m in a.methods}
        for _ in range(a.repeats):
            for m in a.methods:  # interleaved so that machine load hits all methods alike
                cfg = ExtractionConfig(method=m)
                t = time.perf_counter()
                res = extract(img, sc.camera, cfg, sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
                total = time.perf_counter() - t
                if not res:
                    raise RuntimeError(f"{m} failed on the {size}² scene: {res.status}: {res.reason}")
                for s in STAGES:
                    times[m][s].append(res.timings_ms.get(s, 0.0))
                times[m]["total"].append(1e3 * total)
        base = float(np.median(times["canny"]["total"])) if "canny" in times else float("nan")
        for m in a.methods:
            med = {s: float(np.median(v)) for s, v in times[m].items()}
            cells = " | ".join(f"{med[s]:.1f}" for s in STAGES)
            print(f"| {size}² | {m} | {cells} | {med['total']:.1f} | {med['total'] / base:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
