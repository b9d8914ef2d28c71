"""The EKF on a simulated image dataset: extraction → measurement (replay's stages) → NavFilter.

For each measurement model and attitude-σ setting, prints the filter's consistency and accuracy
against the dataset's truth channel, and the normalised errors of the measurements themselves
(which tell whether an inconsistency comes from the filter or from its input).

    opnav simulate datasets/mars_flyby.toml -o /tmp/mars40.mcap --frames 40 --no-progress
    python scripts/bench_filter_dataset.py /tmp/mars40.mcap --attitude-sigma 0 3e-5,3e-5,1e-4
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
from scipy.spatial.transform import Rotation

from filter import ModelKind, NavConfig, NavFilter
from opnav.mcap_format import DatasetReader
from replay.stages import build_pipeline


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--method", default="du")
    ap.add_argument("--attitude-sigma", nargs="+", default=["0", "3e-5,3e-5,1e-4"],
                    help="attitude 1σ settings for the filter, rad: one value or x,y,z")
    args = ap.parse_args()
    reader = DatasetReader(args.dataset)
    pipe, body = build_pipeline(reader.info, SimpleNamespace(method=args.method, measurement="horizon", attitude="stored"))
    frames = list(reader)
    meas = [pipe.measure(f, pipe.extract(f)) for f in frames]
    ok = [(f, m) for f, m in zip(frames, meas) if m]
    z_rad = np.array([(m.apparent_radius_rad - f.truth.apparent_radius_rad) / m.apparent_radius_sigma_rad for f, m in ok])
    z_pos = []
    for f, m in ok:
        p = Rotation.from_quat(f.truth.q_inertial_from_cam).inv().apply(-f.truth.position_m)  # true camera frame
        d = m.position_cam_m - p
        z_pos.append(d @ np.linalg.solve(m.position_cov_cam_m2, d))
    rho = [np.linalg.norm(f.truth.position_m) for f in frames]
    print(f"{args.dataset}: {len(frames)} frames, {len(ok)} measured, range {rho[0] / 1e3:,.0f} → {rho[-1] / 1e3:,.0f} km\n")
    print("| measurement check | value |\n|---|---|")
    print(f"| apparent radius error / stated σ: mean, RMS | {z_rad.mean():.2f}, {np.sqrt(np.mean(z_rad**2)):.2f} |")
    print(f"| same, lag-1 autocorrelation between frames | {np.corrcoef(z_rad[:-1], z_rad[1:])[0, 1]:.2f} |")
    print(f"| horizon vector χ² in the true camera frame (3 dof, expected 3): mean | {np.mean(z_pos):.2f} |\n")
    print("| attitude σ (rad) | model | updated / rejected / resets | mean NIS [95 % band] | mean NEES (6 dof) | final err / range | final 1σ / range |")
    print("|---|---|---|---|---|---|---|")
    for text in args.attitude_sigma:
        vals = tuple(float(v) for v in text.split(","))
        att = vals[0] if len(vals) == 1 else vals
        for kind in ModelKind:
            nav = NavFilter(NavConfig(model=kind, attitude_sigma_rad=att), body)
            nees = []
            for f, m in zip(frames, meas):
                s = nav.process_frame(f, m)
                if s.has_state:
                    e = s.x_post - np.r_[f.truth.position_m, f.truth.velocity_mps]
                    nees.append(e @ np.linalg.solve(s.P_post, e))
            sm = nav.summary()
            e = s.x_post[:3] - frames[-1].truth.position_m
            print(f"| {text} | {kind.value} | {sm.n_updates} / {sm.n_rejected} / {sm.reasons.get('gated_nis_reset', 0)} "
                  f"| {sm.mean_nis:.2f} [{sm.mean_nis_bounds[0]:.2f}, {sm.mean_nis_bounds[1]:.2f}] | {np.mean(nees):.1f} "
                  f"| {np.linalg.norm(e) / rho[-1]:.2e} | {np.sqrt(np.trace(s.P_post[:3, :3])) / rho[-1]:.2e} |")


if __name__ == "__main__":
    main()
