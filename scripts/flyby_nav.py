"""End-to-end navigation on the simulated Mars flyby, comparing the three EKF measurement models.

Usage::

    opnav simulate datasets/mars_flyby.toml -o out/mars_flyby.mcap      # once
    python scripts/flyby_nav.py out/mars_flyby.mcap --out docs/results/flyby_nav

Images → Du extraction → measurement (horizon solve with covariance) → EKF with (a) ``los-diameter``,
(b) ``pixel`` and (c) ``horizon``.  Extraction and measurement do not depend on the filter model,
so they run once per frame; the three filters then replay the same measurements through the
harness (:func:`replay.harness.run_replay`), which scores every frame against the truth channel.

Writes, under ``--out``: one report directory per model (``report.md``, ``metrics.json``,
``frames.csv``, plots with ±3σ) and ``comparison.png`` (position error and 1σ as fractions of
range against time, all models), and prints a markdown table with, per model, the position error
and 1σ at the last image before closest approach (the last frame), as a fraction of range, and the
NEES consistency.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from opnav.mcap_format import DatasetReader  # noqa: E402
from replay.harness import Pipeline, run_replay  # noqa: E402
from replay.replay_cmd import ReplayOptions  # noqa: E402
from replay.report import write_report  # noqa: E402
from replay.stages import build_pipeline  # noqa: E402

MODELS = ("los-diameter", "pixel", "horizon")


def f(v, spec: str = ".3g") -> str:
    return "—" if v is None else format(v, spec)


def measure_all(path: Path, method: str) -> tuple[object, list, dict, dict]:
    """One pass over the file: frames without their images, extraction summaries and measurements by index."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        pipeline, _ = build_pipeline(reader.info, ReplayOptions(method=method))
        frames, extractions, measurements = [], {}, {}
        for frame in reader:
            t0 = time.perf_counter()
            ext = pipeline.extract(frame)
            t1 = time.perf_counter()
            meas = pipeline.measure(frame, ext)
            t2 = time.perf_counter()
            # keep the status and stage times only (the stage arrays are for logging, not needed here)
            timings = {**ext.timings_ms, "total": 1e3 * (t1 - t0), "measurement": 1e3 * (t2 - t1)}
            extractions[frame.index] = dataclasses.replace(
                ext, segmentation=None, edges=None, pseudo_edges=None, limb_points=None, fit=None, timings_ms=timings
            )
            measurements[frame.index] = meas
            frames.append(dataclasses.replace(frame, image=np.zeros((0, 0), dtype=np.uint16)))
            print(f"\r  measured frame {frame.index} ({timings['total']:.0f} ms)", end="", flush=True)
    print()
    return reader, frames, extractions, measurements


def run_model(reader, frames, extractions, measurements, model: str, method: str):
    """Replay the cached measurements through a fresh filter with ``model``."""
    stages, _ = build_pipeline(reader.info, ReplayOptions(method=method, measurement=model))
    pipeline = Pipeline(
        extract=lambda f: extractions[f.index], measure=lambda f, e: measurements[f.index], step=stages.step, summary=stages.summary
    )
    return run_replay(reader.info, frames, pipeline, skipped=lambda: reader.skipped)


def comparison_plot(results: dict, out: Path) -> None:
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
    fig.suptitle("Mars flyby: EKF position error by measurement model")
    fig.tight_layout()
    fig.savefig(out / "comparison.png", dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/results/flyby_nav"))
    parser.add_argument("--method", default="du")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    reader, frames, extractions, measurements = measure_all(args.dataset, args.method)
    t_measure = time.perf_counter() - t0
    results, metrics = {}, {}
    for model in MODELS:
        results[model] = run_model(reader, frames, extractions, measurements, model, args.method)
        metrics[model] = write_report(
            results[model], args.out / model, title=f"{args.dataset} — {model}",
            options={"method": args.method, "measurement": model}, reader_summary=reader.summary(),
        )  # fmt: skip
    comparison_plot(results, args.out)
    last = frames[-1]
    print(f"\n{len(frames)} frames; extraction + measurement {t_measure:.0f} s; last image at range "
          f"{np.linalg.norm(last.truth.position_m) / 1e3:.0f} km\n")  # fmt: skip
    print("| model | measured / gated / no meas. | final ‖error‖ m | final ‖error‖ / range | final 1σ / range "
          "| final along-range error / 1σ | mean NEES (95% bounds) | mean NIS (95% bounds) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for model, m in metrics.items():
        fr, p = m["frames"], m["position_error_m"]
        along = None if p["final_sigma_along"] in (None, 0) else p["final_along"] / p["final_sigma_along"]
        print(
            f"| {model} | {fr['measured']} / {fr['gated']} / {fr['no_measurement']} | {f(p['final'])} | "
            f"{f(m['position_error_frac_range']['final'])} | {f(m['position_sigma_frac_range']['final'])} | {f(along)} | "
            f"{f(m['nees']['mean'])} ({f(m['nees']['lower95'])}–{f(m['nees']['upper95'])}) | "
            f"{f(m['nis']['mean'])} ({f(m['nis']['lower95'])}–{f(m['nis']['upper95'])}) |"
        )
    c = metrics["horizon"]
    mc = c["measurement_consistency"]
    print(f"\nmeasurement errors (same for all models): centre RMS {f(c['center_error_px']['rms'])} px, "
          f"LOS RMS {f(c['los_error_rad']['rms'])} rad, horizon position RMS "
          f"{f(c['measurement_position_error_frac_range']['rms'])} of range; measurement NEES against its own "
          f"covariance: centre {f(mc['center_nees']['mean'])} (2 dof, 95% {f(mc['center_nees']['lower95'])}–"
          f"{f(mc['center_nees']['upper95'])}), horizon position {f(mc['position_nees']['mean'])} (3 dof, 95% "
          f"{f(mc['position_nees']['lower95'])}–{f(mc['position_nees']['upper95'])})")  # fmt: skip


if __name__ == "__main__":
    main()
