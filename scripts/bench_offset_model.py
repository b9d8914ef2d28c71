"""The fast limb-offset model (``opnav.limb.offset_model``) against the real operators and against
render-and-extract (``opnav.measure.limb_offset``), on noise-free frames of this project's renderer.

    python scripts/bench_offset_model.py [--scenes gibbous_60 crescent_120 full_1024] [--methods du mortari zhang]

For each method and scene: the operator's real offsets (its noise-free points' Sampson distances to the exact
limb conic) against the model's, as the mean, RMS and largest difference over 12 azimuth bins of the arc;
for ``du`` also the corrected centre with the fast profile and with render-and-extract's, against the truth,
and the time of each prediction.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from opnav.limb import ExtractionConfig, extract
from opnav.limb.ellipse_fit import sampson_distance
from opnav.limb.fit import fit_limb
from opnav.limb.offset_model import predict_offsets
from opnav.limb.points import correct_limb_points
from opnav.measure.limb_offset import predict_limb_offsets
from opnav.sim.limb_scenarios import build
from opnav.sim.sensor import SensorConfig, apply_sensor

QUIET = SensorConfig(gain_e_per_dn=1.0, read_noise_e=0.0, shot_noise=False, bias_dn=100.0, bits=16, full_well_e=1e9,
                     quantum_efficiency=1.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="*", default=["gibbous_60", "crescent_120", "full_1024"])
    ap.add_argument("--methods", nargs="*", default=["du", "mortari", "zhang"])
    args = ap.parse_args(argv)
    print("| method | scene | model − real, mean px | RMS over bins | max | fast / render-and-extract corrected centre "
          "error px | fast / render-and-extract ms |")
    print("|---|---|---|---|---|---|---|")
    for name in args.scenes:
        sc = build(name)
        img = apply_sensor(sc.signal_e * (20000.0 / sc.signal_e.max()), QUIET, np.random.default_rng(0))
        law = sc.scenario.surface.law
        for method in args.methods:
            cfg = ExtractionConfig(method=method)
            res = extract(img, sc.camera, cfg, sun_dir_cam=sc.sun_dir_cam, body=sc.body, R_cam_from_body=sc.R_cam_from_body)
            pts = res.limb_points
            psf = float(np.median(pts.blur_px))
            radius = float(np.sqrt(res.segmentation.blob_area_px / np.pi)) if method == "du" else None
            t0 = time.perf_counter()
            fast = predict_offsets(pts, res.fit.ellipse, sc.camera, cfg, sun_dir_cam=sc.sun_dir_cam,
                                   radiance=law.radiance_factor, psf_sigma_px=psf, radius_px=radius)
            t_fast = 1e3 * (time.perf_counter() - t0)
            real = sampson_distance(sc.truth.conic, pts.uv_ideal_px)
            model = fast.offsets(pts)
            phi = np.arctan2(pts.normal[:, 1], pts.normal[:, 0])
            order = np.argsort(np.mod(phi - np.median(phi) + np.pi, 2 * np.pi))
            d = np.array([np.median(model[c]) - np.median(real[c]) for c in np.array_split(order, 12)])
            extra = "— | —"
            if method == "du":
                t0 = time.perf_counter()
                slow = predict_limb_offsets(sc.camera, sc.body, sc.R_cam_from_body, res.measurement.position_cam_m,
                                            sc.sun_dir_cam, surface=sc.scenario.surface, psf_sigma_px=psf, config=cfg, group=10)
                t_slow = 1e3 * (time.perf_counter() - t0)
                errs = []
                for prof in (fast, slow):
                    r = fit_limb(method, sc.camera, cfg, sc.body, sc.R_cam_from_body, correct_limb_points(pts, prof), {}, {})
                    errs.append(np.linalg.norm(r.measurement.center_px - sc.truth.center_px))
                extra = f"{errs[0]:.4f} / {errs[1]:.4f} | {t_fast:.0f} / {t_slow:.0f}"
            print(f"| {method} | {name} | {d.mean():+.4f} | {np.sqrt(np.mean(d * d)):.4f} | {np.abs(d).max():.4f} | {extra} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
