"""End-to-end navigation on the simulated Mars flyby: three EKF measurement models, raw or
photometrically corrected limbs, filtered and (optionally) RTS-smoothed.

Usage::

    opnav simulate datasets/mars_flyby.toml -o out/mars_flyby.mcap      # once
    python scripts/flyby_nav.py out/mars_flyby.mcap --out docs/results/flyby_nav \\
        [--photometric lunar_lambert] [--noise-model corrected-wide] [--smooth]

Per frame: Du extraction, optionally with the photometric limb-offset correction
(``ExtractionConfig.photometric``; ``--photometric LAW`` is the reflectance law the correction
*assumes* — an input, the dataset's truth is not read; the PSF σ is the extraction's own estimate).
Extraction is the slow part (0.05 s raw, 0.2–0.8 s corrected per frame on a quiet core), so the
limb points are cached under ``--cache`` (one pickle per dataset, method and law); the measurements
are then recomputed from them with ``--noise-model`` in seconds:

- (c) ``horizon``: the horizon solve with the body's shape (``opnav.measurement.measure_limb_points``
  with the radii), body-centre vector with covariance;
- (a) ``los-diameter`` and (b) ``pixel``: the circular-cone solve *without* the shape
  (``measure_limb_points`` without radii, eq. A1 of ``opnav.apparent_size``): LOS, projected centre
  and apparent radius measured from the limb alone, so they are not reparametrisations of (c).

Each model runs through a ``filter.ekf.NavFilter`` configured as replay does (dataset attitude σ,
limb-offset bias states, ``--tau``), scored frame by frame against the truth channel by the replay
harness (``replay.harness.run_replay``).  Writes under ``--out`` one report directory per model
(``report.md``, ``metrics.json``, ``frames.csv``, plots with ±3σ) and ``comparison.png``, and prints a
markdown table per model at the last image before closest approach (the last frame); with
``--smooth`` also the RTS-smoothed track's error and NEES against the truth (``filter.smoother``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import replace
import pickle
import time
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import brentq  # noqa: E402
from scipy.stats import chi2  # noqa: E402

from filter.ekf import NavConfig, NavFilter  # noqa: E402
from filter.smoother import rts_smooth  # noqa: E402
from opnav.extraction import ExtractionConfig, PhotometricModel, extract  # noqa: E402
from opnav.limb_noise import DU_ZERNIKE5_CORRECTED, DU_ZERNIKE5_WIDE, EdgeNoiseModel  # noqa: E402
from opnav.mcap_format import DatasetReader  # noqa: E402
from opnav.measurement import Measurement, measure_limb_points  # noqa: E402
from opnav.render import SurfaceConfig  # noqa: E402
from replay.harness import Pipeline, run_replay  # noqa: E402
from replay.report import write_report  # noqa: E402
from replay.stages import MODEL_KINDS, attitude_sigma, dataset_body, sensor_model, summary_dict  # noqa: E402

MODELS = ("los-diameter", "pixel", "horizon")
LAWS = ("none", "lunar_lambert", "lommel_seeliger", "lambert")

NOISE_MODELS: dict[str, EdgeNoiseModel] = {
    "wide": DU_ZERNIKE5_WIDE,
    "corrected": DU_ZERNIKE5_CORRECTED,
}


def f(v, spec: str = ".3g") -> str:
    return "—" if v is None or not np.isfinite(v) else format(v, spec)


def extract_all(path: Path, method: str, law: str, cache_dir: Path) -> dict:
    """Frames without images and the extraction of each (limb points kept, image-sized stages
    dropped), from the cache when it exists; one pass over the file otherwise."""
    cache = cache_dir / f"{path.stem}_{method}_{law}.pkl"
    if cache.exists() and cache.stat().st_mtime > path.stat().st_mtime:
        with cache.open("rb") as fh:
            return pickle.load(fh)
    photometric = None if law == "none" else PhotometricModel(surface=SurfaceConfig(reflectance=law))
    config = ExtractionConfig(method=method, photometric=photometric)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        body = dataset_body(reader.info)
        frames, extractions, sky_dn = [], {}, {}
        for frame in reader:
            t0 = time.perf_counter()
            ext = extract(frame.image, frame.camera, config, sun_dir_cam=frame.sun_dir_cam, body=body,
                          R_cam_from_body=frame.R_cam_from_body)  # fmt: skip
            timings = {**ext.timings_ms, "total": 1e3 * (time.perf_counter() - t0)}
            seg = ext.segmentation
            sky_dn[frame.index] = None if seg is None else float(seg.background_dn)
            extractions[frame.index] = dataclasses.replace(
                ext, segmentation=None, edges=None, pseudo_edges=None, fit=None, limb_offsets=None, timings_ms=timings
            )
            frames.append(dataclasses.replace(frame, image=np.zeros((0, 0), dtype=np.uint16)))
            print(f"\r  extracted frame {frame.index} ({timings['total']:.0f} ms)", end="", flush=True)
    print()
    data = dict(info=reader.info, summary=reader.summary(), skipped=list(reader.skipped), frames=frames,
                extractions=extractions, sky_dn=sky_dn)  # fmt: skip
    cache_dir.mkdir(parents=True, exist_ok=True)
    with cache.open("wb") as fh:
        pickle.dump(data, fh)
    return data


def measure_all(data: dict, noise_model: EdgeNoiseModel, *, with_shape: bool) -> dict[int, Measurement]:
    """Measurements of every frame from the cached limb points: horizon solve (``with_shape``) or
    the shape-free circular-cone solve, as replay's measurement stage does otherwise."""
    info = data["info"]
    body = dataset_body(info)
    gain, bias = sensor_model(info)
    out = {}
    for frame in data["frames"]:
        ext = data["extractions"][frame.index]
        if not ext or ext.limb_points is None:
            out[frame.index] = Measurement.failure(frame.t_ns, ext.method, ext.status or "failed", ext.reason or "extraction failed")
            continue
        sky = data["sky_dn"][frame.index]
        out[frame.index] = measure_limb_points(
            frame.t_ns, frame.camera, ext.limb_points, noise_dn=ext.noise_dn,
            radii_m=body.radii_m if with_shape else None, R_cam_from_body=frame.R_cam_from_body if with_shape else None,
            noise_model=noise_model, gain_e_per_dn=gain, background_dn=0.0 if sky is None else max(sky - bias, 0.0),
        )  # fmt: skip
    return out


def lag1(x: np.ndarray) -> float:
    """Lag-1 autocorrelation of a series (consecutive frames)."""
    x = x - x.mean()
    return float(np.sum(x[1:] * x[:-1]) / np.sum(x * x))


def measurement_errors(data: dict, model: EdgeNoiseModel, *, with_shape: bool = True) -> dict[str, np.ndarray]:
    """Per measured frame, against the truth: centre error (px, 2) and its NEES (2 dof), the size
    error as a px-equivalent radius offset and its z.  Horizon measurement (``with_shape``): range
    error Δρ, offset −(Δρ/ρ) R_px, z = Δρ/σ_ρ; shape-free: apparent-radius error Δα, offset
    f Δα / cos²α, z = Δα/σ_α.  Image-plane and size quantities only: the attitude knowledge error
    does not enter."""
    meas = measure_all(data, model, with_shape=with_shape)
    rows = []
    for fr in data["frames"]:
        m = meas[fr.index]
        if not m or fr.truth is None:
            continue
        de = m.center_px - fr.truth.center_px
        alpha = fr.truth.apparent_radius_rad
        if with_shape:
            rng = float(np.linalg.norm(fr.truth.body_center_cam_m))
            offset, z = -(m.range_m - rng) / rng * fr.camera.fx * np.tan(alpha), (m.range_m - rng) / m.range_sigma_m
        else:
            d_alpha = m.apparent_radius_rad - alpha
            offset, z = fr.camera.fx * d_alpha / np.cos(alpha) ** 2, d_alpha / m.apparent_radius_sigma_rad
        rows.append([*de, float(de @ np.linalg.solve(m.center_cov_px2, de)), offset, z])
    a = np.array(rows)
    return dict(center=a[:, :2], center_nees=a[:, 2], offset=a[:, 3], size_z=a[:, 4])


def calibrate_offsets(sets: list[dict], base: EdgeNoiseModel, *, with_shape: bool = True) -> tuple[EdgeNoiseModel, float, float, dict]:
    """σ₀, σ₁ of the limb-offset consider terms, the constant fraction f and the Gauss–Markov τ of
    the bias states, from *calibration* flybys' truth (sibling scenarios, never the flyby being
    navigated; pooled over ``sets``).

    σ₁ makes the mean centre NEES (2 dof) 2, then σ₀ the mean size z² 1 (range for the horizon
    measurement, apparent radius shape-free, ``with_shape``; one pass: σ₀ moves the centre NEES a
    little, the result reports both at the end).  For the time structure each error series (centre u, v and the
    range as a radius offset, one per flyby) is split into its mean over the pass and the rest:
    f = Σ mean² / Σ mean square (the part that persists over a pass: the constant c), and
    τ = −Δt / ln ρ₁ with ρ₁ the pooled lag-1 autocorrelation of the de-meaned series at the cadence
    Δt (first-order Gauss–Markov g, ρ₁ = e^{−Δt/τ}).
    """
    s0, s1 = base.bias_sigma_px, base.harmonic_sigma_px

    def pooled(model, key):
        return np.concatenate([measurement_errors(d, model, with_shape=with_shape)[key] for d in sets])

    def root(fn, target):
        g = lambda s: fn(s) - target  # noqa: E731
        return 0.0 if g(1e-4) <= 0 else brentq(g, 1e-4, 1.5, xtol=3e-3)

    s1 = root(lambda s: pooled(replace(base, bias_sigma_px=s0, harmonic_sigma_px=s), "center_nees").mean(), 2.0)
    s0 = root(lambda s: np.mean(pooled(replace(base, bias_sigma_px=s, harmonic_sigma_px=s1), "size_z") ** 2), 1.0)
    model = replace(base, bias_sigma_px=s0, harmonic_sigma_px=s1)
    errs = [measurement_errors(d, model, with_shape=with_shape) for d in sets]
    series = [x for e in errs for x in (e["center"][:, 0], e["center"][:, 1], e["offset"])]
    f = float(sum(x.mean() ** 2 * len(x) for x in series) / sum(np.sum(x**2) for x in series))
    num = sum(np.sum((x[1:] - x.mean()) * (x[:-1] - x.mean())) for x in series)
    rho = float(num / sum(np.sum((x - x.mean()) ** 2) for x in series))
    dt = float(np.median(np.diff([fr.t_ns for fr in sets[0]["frames"]]))) * 1e-9
    tau = -dt / np.log(rho) if 0.0 < rho < 1.0 else (float("inf") if rho >= 1.0 else dt)
    stats = dict(sigma0=s0, sigma1=s1, f=f, rho=rho, dt=dt, tau=tau, n=sum(len(e["offset"]) for e in errs),
                 center_nees=float(np.concatenate([e["center_nees"] for e in errs]).mean()),
                 size_z2=float(np.mean(np.concatenate([e["size_z"] for e in errs]) ** 2)))  # fmt: skip
    return model, f, tau, stats


def run_model(data: dict, measurements: dict, model: str, tau_s: float, bias_states: bool, constant_fraction: float):
    """Replay the cached extractions and ``measurements`` through a fresh filter; (result, filter)."""
    info = data["info"]
    nav = NavFilter(
        NavConfig(model=MODEL_KINDS[model], attitude_sigma_rad=attitude_sigma(info), limb_bias_states=bias_states,
                  limb_bias_tau_s=tau_s, limb_bias_constant_fraction=constant_fraction),
        dataset_body(info),
    )  # fmt: skip
    ext = data["extractions"]
    pipeline = Pipeline(extract=lambda fr: ext[fr.index], measure=lambda fr, e: measurements[fr.index],
                        step=nav.process_frame, summary=lambda: summary_dict(nav.summary()))  # fmt: skip
    return run_replay(info, data["frames"], pipeline, skipped=lambda: data["skipped"]), nav


def smoothed_scores(nav: NavFilter, frames) -> dict:
    """RTS-smoothed position error and NEES against the truth, with the filtered ones on the same steps."""
    track = rts_smooth(nav.steps)
    truth = {fr.t_ns: fr.truth.position_m for fr in frames if fr.truth is not None}
    steps = nav.steps
    rows = []
    for k, idx in enumerate(track.index):
        r_true = truth.get(int(track.t_ns[k]))
        if r_true is None:
            continue
        rng = float(np.linalg.norm(r_true))
        scores = []
        for x, P in ((track.x[k], track.P[k]), (steps[idx].x_post, steps[idx].P_post)):
            e = x[:3] - r_true
            scores += [float(np.linalg.norm(e)) / rng, float(e @ np.linalg.solve(P[:3, :3], e)),
                       float(np.sqrt(np.trace(P[:3, :3]))) / rng]  # fmt: skip
        rows.append(scores)
    a = np.array(rows)
    n = len(a)
    return dict(
        n=n, rms_err_smooth=float(np.sqrt(np.mean(a[:, 0] ** 2))), rms_err_filter=float(np.sqrt(np.mean(a[:, 3] ** 2))),
        nees_smooth=float(a[:, 1].mean()), nees_filter=float(a[:, 4].mean()),
        sigma_smooth_med=float(np.median(a[:, 2])), sigma_filter_med=float(np.median(a[:, 5])),
        bounds=(float(chi2.ppf(0.025, 3 * n) / n), float(chi2.ppf(0.975, 3 * n) / n)),
        final_err_smooth=float(a[-1, 0]), final_sigma_smooth=float(a[-1, 2]),
    )  # fmt: skip


def comparison_plot(results: dict, out: Path, title: str) -> None:
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for k, (model, result) in enumerate(results.items()):
        rows = [r for r in result.rows if np.all(np.isfinite(r.position_error_m))]
        if not rows:
            continue
        t_h = np.array([r.t_ns for r in rows]) * 1e-9 / 3600.0
        t_h -= t_h[-1]
        rng = np.array([r.range_true_m for r in rows])
        err = np.linalg.norm([r.position_error_m for r in rows], axis=1) / rng
        sig = np.linalg.norm([r.position_sigma_m for r in rows], axis=1) / rng
        along = np.array([r.position_error_rtn_m[0] for r in rows]) / rng
        s_along = np.array([r.position_sigma_rtn_m[0] for r in rows]) / rng
        axes[0].semilogy(t_h, err, "-", color=f"C{k}", label=f"{model}: ‖error‖/range")
        axes[0].semilogy(t_h, sig, "--", color=f"C{k}", label=f"{model}: 1σ/range")
        axes[1].plot(t_h, along, "-", color=f"C{k}", label=f"{model} along-range")
        axes[1].fill_between(t_h, -3 * s_along, 3 * s_along, color=f"C{k}", alpha=0.15)
    axes[0].axhline(5e-4, color="k", lw=0.8, ls=":", label="target 0.05 %")
    axes[0].set_ylabel("fraction of range")
    axes[0].legend(fontsize=7, ncol=2)
    axes[1].set_ylabel("along-range error / range (±3σ shaded)")
    axes[1].set_xlabel("hours relative to the last image")
    axes[1].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out / "comparison.png", dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/results/flyby_nav"))
    parser.add_argument("--method", default="du")
    parser.add_argument("--photometric", choices=LAWS, default="none",
                        help="reflectance law the photometric limb-offset correction assumes (none: no correction)")
    parser.add_argument("--noise-model", choices=sorted(NOISE_MODELS), default="wide")
    parser.add_argument("--models", nargs="+", choices=MODELS, default=list(MODELS))
    parser.add_argument("--tau", type=float, help="Gauss–Markov time constant of the bias states, s (default 7,000 or calibrated)")
    parser.add_argument("--no-bias-states", action="store_true", help="6-state filter (consider term in R)")
    parser.add_argument("--smooth", action="store_true", help="also RTS-smooth each run and score it")
    parser.add_argument("--constant-fraction", type=float, help="constant part f of the bias states (default 0 or calibrated)")
    parser.add_argument("--calibrate-on", type=Path, nargs="+", metavar="DATASET",
                        help="calibrate σ₀, σ₁ (over --noise-model), f and τ on these sibling flybys' truth and use them")
    parser.add_argument("--cache", type=Path, default=Path("out/flyby_cache"))
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = extract_all(args.dataset, args.method, args.photometric, args.cache)
    t_extract = time.perf_counter() - t0
    shapes = sorted({m == "horizon" for m in args.models})
    setup = {shape: (NOISE_MODELS[args.noise_model], 0.0, 7000.0, args.noise_model) for shape in shapes}
    if args.calibrate_on is not None:
        sets = [extract_all(p, args.method, args.photometric, args.cache) for p in args.calibrate_on]
        for shape in shapes:
            key = f"{'_'.join(p.stem for p in args.calibrate_on)}_{args.method}_{args.photometric}_{args.noise_model}_{shape}"
            cache = args.cache / f"calibration_{key}.json"
            if cache.exists():
                cal = json.loads(cache.read_text())
                noise = replace(NOISE_MODELS[args.noise_model], bias_sigma_px=cal["sigma0"], harmonic_sigma_px=cal["sigma1"])
                f_const, tau = cal["f"], cal["tau"]
            else:
                noise, f_const, tau, cal = calibrate_offsets(sets, NOISE_MODELS[args.noise_model], with_shape=shape)
                cache.write_text(json.dumps(cal))
            setup[shape] = (noise, f_const, tau, f"{args.noise_model} σ₀ {cal['sigma0']:.3f} σ₁ {cal['sigma1']:.3f} px (calibrated)")
            print(f"calibration ({'horizon' if shape else 'shape-free'}) on {len(sets)} sibling flybys ({cal['n']} frames): "
                  f"σ₀ = {cal['sigma0']:.3f} px, σ₁ = {cal['sigma1']:.3f} px (centre NEES {cal['center_nees']:.2f} / 2, size z² "
                  f"{cal['size_z2']:.2f} / 1); constant fraction f = {cal['f']:.2f}; lag-1 autocorrelation of the rest "
                  f"{cal['rho']:.2f} at {cal['dt']:.0f} s → τ = {cal['tau']:.0f} s")  # fmt: skip
    for shape, (noise, f_const, tau, label) in setup.items():  # explicit --constant-fraction / --tau win (sensitivity runs)
        setup[shape] = (noise, f_const if args.constant_fraction is None else args.constant_fraction,
                        tau if args.tau is None else args.tau, label)
    meas = {shape: measure_all(data, setup[shape][0], with_shape=shape) for shape in shapes}
    results, metrics, smooth = {}, {}, {}
    for model in args.models:
        _, f_const, tau, label = setup[model == "horizon"]
        results[model], nav = run_model(data, meas[model == "horizon"], model, tau, not args.no_bias_states, f_const)
        options = {"method": args.method, "measurement": model, "photometric": args.photometric, "noise_model": label,
                   "tau_s": tau, "constant_fraction": f_const, "bias_states": not args.no_bias_states}  # fmt: skip
        metrics[model] = write_report(results[model], args.out / model, title=f"{args.dataset} — {model}", options=options,
                                      reader_summary=data["summary"], plots=not args.no_plots)  # fmt: skip
        if args.smooth:
            smooth[model] = smoothed_scores(nav, data["frames"])
    if not args.no_plots:
        comparison_plot(results, args.out, f"Mars flyby: EKF position error by model (photometric {args.photometric}, "
                                           f"noise {args.noise_model}{', calibrated' if args.calibrate_on else ''})")  # fmt: skip
    last = data["frames"][-1]
    ms = [e.timings_ms["total"] for e in data["extractions"].values()]
    print(f"\n{len(data['frames'])} frames; extraction (or cache load) {t_extract:.0f} s, median {np.median(ms):.0f} ms/frame "
          f"when run; photometric {args.photometric}, noise model {args.noise_model}{' (calibrated)' if args.calibrate_on else ''}; "
          f"last image at range "
          f"{np.linalg.norm(last.truth.position_m) / 1e3:.0f} km\n")  # fmt: skip
    print("| model | measured / gated / no meas. | final ‖error‖ / range | final 1σ / range | final along-range error / 1σ "
          "| mean NEES (95% bounds) | mean NIS (95% bounds) | meas. centre NEES (2 dof) | meas. centre RMS px |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for model, m in metrics.items():
        fr, p = m["frames"], m["position_error_m"]
        along = None if p["final_sigma_along"] in (None, 0) else p["final_along"] / p["final_sigma_along"]
        mc = m["measurement_consistency"]
        print(
            f"| {model} | {fr['measured']} / {fr['gated']} / {fr['no_measurement']} | "
            f"{f(100 * m['position_error_frac_range']['final'])} % | {f(100 * m['position_sigma_frac_range']['final'])} % | "
            f"{f(along)} | {f(m['nees']['mean'])} ({f(m['nees']['lower95'])}–{f(m['nees']['upper95'])}) | "
            f"{f(m['nis']['mean'])} ({f(m['nis']['lower95'])}–{f(m['nis']['upper95'])}) | "
            f"{f(mc['center_nees']['mean'])} | {f(m['center_error_px']['rms'])} |"
        )
    if "horizon" in metrics:
        c = metrics["horizon"]
        mc = c["measurement_consistency"]
        print(f"\nhorizon measurements: position RMS {f(100 * c['measurement_position_error_frac_range']['rms'])} % of range, "
              f"position NEES {f(mc['position_nees']['mean'])} (3 dof, 95% {f(mc['position_nees']['lower95'])}–"
              f"{f(mc['position_nees']['upper95'])})")  # fmt: skip
    if smooth:
        print("\n| model | steps | RMS ‖error‖/range filtered → smoothed | median 1σ/range filtered → smoothed "
              "| mean NEES filtered → smoothed (95% bounds) | final ‖error‖/range smoothed, 1σ |")  # fmt: skip
        print("|---|---|---|---|---|---|")
        for model, s in smooth.items():
            print(f"| {model} | {s['n']} | {100 * s['rms_err_filter']:.4f} → {100 * s['rms_err_smooth']:.4f} % | "
                  f"{100 * s['sigma_filter_med']:.4f} → {100 * s['sigma_smooth_med']:.4f} % | {s['nees_filter']:.2f} → "
                  f"{s['nees_smooth']:.2f} ({s['bounds'][0]:.2f}–{s['bounds'][1]:.2f}) | "
                  f"{100 * s['final_err_smooth']:.4f} %, {100 * s['final_sigma_smooth']:.4f} % |")  # fmt: skip


if __name__ == "__main__":
    main()
