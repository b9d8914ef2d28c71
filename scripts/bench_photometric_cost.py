"""Cost of the photometric limb-offset correction against the extraction alone, per frame of a dataset.

    opnav simulate datasets/default.toml -o /tmp/default8.mcap --frames 8
    python scripts/bench_photometric_cost.py /tmp/default8.mcap --repeats 3 [--methods du mortari zhang]

For each method, interleaved over repeats × frames (so that machine load hits every variant alike): the
process CPU time of ``photometric_extract`` with the correction off, with the dataset's law given, and with
the law estimated from the image — each with the PSF solved on the frame and with the sequence's PSF solved once
(``replay.stages.calibrate_psf``, what replay does; its one-time cost is printed apart), the limb placed by the offset
model and by the limb-profile fit (``Photometry.profile_fit``); medians over frames × repeats, and the ratio to the
extraction alone.  The
"stages" columns split the law-given run by the times ``ExtractionResult.timings_ms`` records (wall ms).
CPU time is less sensitive than wall time to other jobs; the load average is printed with the table.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from opnav.mcap_format import DatasetReader
from opnav.mcap_format.body_photometry import law_from_metadata
from opnav.measure.pipeline import Photometry, photometric_extract
from opnav.limb import ExtractionConfig
from replay.replay_cmd import ReplayOptions
from replay.stages import calibrate_psf, dataset_body

STAGES = ("photometric", "photometric_sigma", "law_fit")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", nargs="+", default=["du", "mortari", "zhang"])
    a = ap.parse_args()
    reader = DatasetReader(a.dataset)
    frames = [f for f in reader if hasattr(f, "image")]
    body = dataset_body(reader.info)
    law = law_from_metadata(reader.info.extra, source="dataset metadata")
    variants = {m: {"off": Photometry(enabled=False), "law given": Photometry(law=law, profile_fit=False),
                    "law estimated": Photometry(profile_fit=False)} for m in a.methods}
    calibration_ms = {}
    for m in a.methods:  # replay's sequence PSF, once per method (law as replay takes it: the dataset's), warm
        photometric_extract(frames[0].image, frames[0].camera, ExtractionConfig(method=m), body=body,
                            R_cam_from_body=frames[0].R_cam_from_body, sun_dir_cam=frames[0].sun_dir_cam, photometry=Photometry())
        c = time.process_time()
        psf = calibrate_psf(iter(frames), reader.info, ReplayOptions(method=m, profile_fit=False))  # the offset model's
        calibration_ms[m] = 1e3 * (time.process_time() - c)
        variants[m]["law given, sequence PSF"] = Photometry(law=law, solved_psf_px=psf.sigma_px, profile_fit=False)
        variants[m]["law estimated, sequence PSF"] = Photometry(solved_psf_px=psf.sigma_px, profile_fit=False)
        for v in ("law given", "law given, sequence PSF", "law estimated", "law estimated, sequence PSF"):
            variants[m][f"{v}, profile fit"] = replace(variants[m][v], profile_fit=True)
    cpu = {(m, v): [] for m in a.methods for v in variants[m]}
    stage = {(m, s, v): [] for m in a.methods for s in STAGES for v in ("law given", "law given, profile fit")}
    load0 = os.getloadavg()[0]
    for rep in range(a.repeats + 1):  # the first pass warms the caches and is not counted
        for f in frames:
            for m in a.methods:
                config = ExtractionConfig(method=m)
                for v, photometry in variants[m].items():
                    c = time.process_time()
                    fe = photometric_extract(f.image, f.camera, config, body=body, R_cam_from_body=f.R_cam_from_body,
                                             sun_dir_cam=f.sun_dir_cam, photometry=photometry)
                    if rep:
                        cpu[m, v].append(1e3 * (time.process_time() - c))
                        if v in ("law given", "law given, profile fit"):
                            for s in STAGES:
                                stage[m, s, v].append(fe.extraction.timings_ms.get(s, 0.0))
    print(f"{len(frames)} frames of {a.dataset} × {a.repeats} repeats; load average {load0:.1f} → {os.getloadavg()[0]:.1f}\n")
    print("| method | limb placed by | extraction alone, CPU ms | law given, CPU ms (×) | law given, sequence PSF (×) | "
          "law estimated (×) | law estimated, sequence PSF (×) | law given: correction / consider terms, wall ms | "
          "sequence PSF once, CPU ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for m in a.methods:
        base = np.median(cpu[m, "off"])
        for label, suffix in (("offset model", ""), ("profile fit", ", profile fit")):
            cells = " | ".join(f"{np.median(cpu[m, v + suffix]):.1f} ({np.median(cpu[m, v + suffix]) / base:.2f}×)" for v in
                               ("law given", "law given, sequence PSF", "law estimated", "law estimated, sequence PSF"))
            given = "law given" + suffix
            print(f"| {m} | {label} | {base:.1f} | {cells} | {np.median(stage[m, 'photometric', given]):.1f} / "
                  f"{np.median(stage[m, 'photometric_sigma', given]):.1f} | {calibration_ms[m]:.0f} |")


if __name__ == "__main__":
    main()
