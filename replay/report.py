"""Replay report: ``metrics.json`` (stable keys for scripts), ``frames.csv``, ``report.md`` and PNG plots.

Statistics (all errors are estimate − truth from the dataset's truth channel):

- centre error: per frame the norm ‖Δ(u, v)‖ of the projected-centre error in ideal pixels;
  ``mean``/``rms``/``max`` of that norm over measured frames, plus the per-axis bias;
- apparent-radius and LOS errors, rad (LOS: angle between measured and true directions);
- filter position error: ``final`` is the norm at the last frame with a filter estimate, ``rms``
  the RMS of the norm over all frames with an estimate; ``position_error_frac_range.final`` and
  ``position_sigma_frac_range.final`` divide the final error and the final 1σ (√trace P_pos) by
  the true range;
- measurement consistency: the centre NEES eᵀΣ⁻¹e (2 dof) and the horizon position NEES (3 dof)
  of each measurement against its own reported covariance, mean with the same χ² bounds;
- NEES of the position (3 dof per frame): mean and the two-sided 95% chi-square bounds of the
  mean over N frames, χ²₃ₙ(0.025)/N and χ²₃ₙ(0.975)/N (Bar-Shalom et al. 2001, §5.4); NIS likewise
  with each frame's measurement dimension, over the frames whose update was used (not gated);
- stage times: median ms per frame of each stage (decode, extraction and its sub-stages,
  measurement, filter, logging).

``frames.total`` counts every selected frame exactly once; it equals
``measured + no_measurement + gated + unreadable``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import chi2  # noqa: E402

from replay.harness import STATUSES, FrameRow, ReplayResult  # noqa: E402

METRICS_VERSION = 1


def _stats(values: np.ndarray) -> dict[str, float | None]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "rms": None, "max": None, "n": 0}
    return {"mean": float(np.mean(v)), "rms": float(np.sqrt(np.mean(v * v))), "max": float(np.max(np.abs(v))), "n": int(v.size)}


def _chi2_mean_bounds(values: np.ndarray, dofs: np.ndarray) -> dict[str, float | None]:
    """Mean of chi-square statistics and the 95% two-sided bounds of that mean."""
    ok = np.isfinite(values) & (dofs > 0)
    n = int(ok.sum())
    if n == 0:
        return {"mean": None, "lower95": None, "upper95": None, "n": 0, "fraction_inside95": None}
    v, d = values[ok], dofs[ok]
    total_dof = int(d.sum())
    per_frame_inside = (v >= chi2.ppf(0.025, d)) & (v <= chi2.ppf(0.975, d))
    return {
        "mean": float(v.mean()),
        "lower95": float(chi2.ppf(0.025, total_dof) / n),
        "upper95": float(chi2.ppf(0.975, total_dof) / n),
        "n": n,
        "dof_per_frame": float(total_dof / n),
        "fraction_inside95": float(per_frame_inside.mean()),
    }


def _clean(obj):
    """JSON-safe: NaN/inf become None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def compute_metrics(result: ReplayResult) -> dict:
    """The ``metrics.json`` content (see the module note for every definition)."""
    rows = result.rows
    counts = {s: int(result.counts[s]) for s in STATUSES}
    counts["total"] = int(result.counts["total"])
    measured = [r for r in rows if r.status == "measured" or r.status == "gated"]
    cerr = np.array([r.center_error_px for r in measured]).reshape(-1, 2)
    cnorm = np.linalg.norm(cerr, axis=1)
    csig = np.array([r.center_sigma_px for r in measured]).reshape(-1, 2)
    center = _stats(cnorm)
    center["bias_u"] = _stats(cerr[:, 0])["mean"]
    center["bias_v"] = _stats(cerr[:, 1])["mean"]
    center["reported_sigma_rms"] = _stats(np.linalg.norm(csig, axis=1))["rms"]
    est = [r for r in rows if np.all(np.isfinite(r.position_error_m))]
    pos = {"final": None, "rms": None, "max": None, "final_sigma": None, "final_along": None, "final_sigma_along": None}
    frac = {"final": None}
    sig_frac = {"final": None}
    if est:
        pnorm = np.array([np.linalg.norm(r.position_error_m) for r in est])
        last = est[-1]
        final_sigma = float(np.linalg.norm(last.position_sigma_m))
        pos = {
            "final": float(pnorm[-1]),
            "rms": float(np.sqrt(np.mean(pnorm**2))),
            "max": float(pnorm.max()),
            "final_sigma": final_sigma,
            "final_along": float(last.position_error_rtn_m[0]),
            "final_sigma_along": float(last.position_sigma_rtn_m[0]),
            "final_index": int(last.index),
        }
        frac = {"final": float(pnorm[-1] / last.range_true_m)}
        sig_frac = {"final": float(final_sigma / last.range_true_m)}
    meas_pos = np.array([np.linalg.norm(r.meas_position_error_m) for r in measured])
    meas_frac = np.array([np.linalg.norm(r.meas_position_error_m) / r.range_true_m for r in measured])
    nees = _chi2_mean_bounds(np.array([r.nees for r in rows]), np.full(len(rows), 3))
    consistency = {
        "center_nees": _chi2_mean_bounds(np.array([r.center_nees for r in measured]), np.full(len(measured), 2)),
        "position_nees": _chi2_mean_bounds(np.array([r.meas_position_nees for r in measured]), np.full(len(measured), 3)),
    }
    used = [r for r in rows if r.status == "measured"]  # gated frames' NIS is the gate's business, not consistency
    nis = _chi2_mean_bounds(np.array([r.nis for r in used]), np.array([r.nis_dof for r in used]))
    stages = sorted({k for r in rows for k in r.timings_ms})
    timing = {k: float(np.median([r.timings_ms[k] for r in rows if k in r.timings_ms])) for k in stages}
    processed = [r for r in rows if r.status != "unreadable"]
    per_frame_total = [sum(v for k, v in r.timings_ms.items() if "." not in k) for r in processed]
    metrics = {
        "version": METRICS_VERSION,
        "dataset": {"body": result.info.body, "scenario": result.info.scenario, "seed": result.info.seed},
        "frames": counts,
        "center_error_px": center,
        "radius_error_rad": _stats(np.array([r.radius_error_rad for r in measured])),
        "los_error_rad": _stats(np.array([r.los_error_rad for r in measured])),
        "measurement_position_error_m": _stats(meas_pos),
        "measurement_position_error_frac_range": _stats(meas_frac),
        "position_error_m": pos,
        "position_error_frac_range": frac,
        "position_sigma_frac_range": sig_frac,
        "nees": nees,
        "nis": nis,
        "measurement_consistency": consistency,
        "timing_ms": timing,
        "throughput_fps": float(len(processed) / result.wall_s) if result.wall_s > 0 else None,
        "per_frame_ms_median": float(np.median(per_frame_total)) if per_frame_total else None,
        "filter": result.filter_summary,
    }
    return _clean(metrics)


CSV_COLUMNS = (
    "index", "t_ns", "status", "reason", "center_u_px", "center_v_px", "true_u_px", "true_v_px",
    "center_sigma_u_px", "center_sigma_v_px", "radius_error_rad", "los_error_rad", "range_true_m",
    "meas_pos_err_x_m", "meas_pos_err_y_m", "meas_pos_err_z_m",
    "pos_err_x_m", "pos_err_y_m", "pos_err_z_m", "sigma_x_m", "sigma_y_m", "sigma_z_m",
    "err_along_m", "err_cross1_m", "err_cross2_m", "sigma_along_m", "sigma_cross1_m", "sigma_cross2_m",
    "nees", "nis", "nis_dof", "center_nees", "meas_position_nees",
)  # fmt: skip


def _csv_row(r: FrameRow) -> list:
    return [
        r.index, r.t_ns, r.status, r.reason, *r.center_px, *r.center_true_px, *r.center_sigma_px,
        r.radius_error_rad, r.los_error_rad, r.range_true_m, *r.meas_position_error_m,
        *r.position_error_m, *r.position_sigma_m, *r.position_error_rtn_m, *r.position_sigma_rtn_m,
        r.nees, r.nis, r.nis_dof, r.center_nees, r.meas_position_nees,
    ]  # fmt: skip


def _plots(result: ReplayResult, out: Path, metrics: dict) -> list[str]:
    rows = [r for r in result.rows if r.status != "unreadable"]
    if not rows:
        return []
    t0 = rows[0].t_ns
    t = np.array([(r.t_ns - t0) * 1e-9 for r in rows])
    names = []

    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    cerr = np.array([r.center_error_px for r in rows])
    csig = np.array([r.center_sigma_px for r in rows])
    for i, (lab, c) in enumerate((("u", "C3"), ("v", "C0"))):
        ax[0].plot(t, cerr[:, i], ".", color=c, label=f"Δ{lab}")
        ax[0].plot(t, 3 * csig[:, i], "-", color=c, lw=0.6, alpha=0.6)
        ax[0].plot(t, -3 * csig[:, i], "-", color=c, lw=0.6, alpha=0.6)
    ax[0].set_ylabel("centre error, px (±3σ reported)")
    ax[0].legend(loc="upper right")
    ax[1].semilogy(t, np.abs([r.los_error_rad for r in rows]), ".", label="LOS")
    ax[1].semilogy(t, np.abs([r.radius_error_rad for r in rows]), ".", label="apparent radius")
    ax[1].set_ylabel("|error|, rad")
    ax[1].legend(loc="upper right")
    status_code = {s: i for i, s in enumerate(STATUSES)}
    ax[2].plot(t, [status_code[r.status] for r in rows], "|", ms=12)
    ax[2].set_yticks(range(len(STATUSES)), STATUSES)
    ax[2].set_xlabel("time since first frame, s")
    fig.suptitle("measurement errors against truth")
    fig.tight_layout()
    fig.savefig(out / "measurement_errors.png", dpi=90)
    plt.close(fig)
    names.append("measurement_errors.png")

    err = np.array([r.position_error_rtn_m for r in rows])
    sig = np.array([r.position_sigma_rtn_m for r in rows])
    if np.isfinite(err).any():
        fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
        for i, lab in enumerate(("along-range", "cross-range 1", "cross-range 2")):
            ax[i].plot(t, err[:, i], "-", color="C0", label="error")
            ax[i].fill_between(t, -3 * sig[:, i], 3 * sig[:, i], color="C0", alpha=0.2, label="±3σ")
            ax[i].set_ylabel(f"{lab}, m")
            ax[i].legend(loc="upper right")
        rng = np.array([r.range_true_m for r in rows])
        ax[3].semilogy(t, np.linalg.norm([r.position_error_m for r in rows], axis=1) / rng, label="‖error‖ / range")
        ax[3].semilogy(t, np.linalg.norm([r.position_sigma_m for r in rows], axis=1) / rng, label="1σ / range")
        ax[3].set_ylabel("fraction of range")
        ax[3].set_xlabel("time since first frame, s")
        ax[3].legend(loc="upper right")
        fig.suptitle("EKF position error (inertial, along/cross range)")
        fig.tight_layout()
        fig.savefig(out / "position_error.png", dpi=90)
        plt.close(fig)
        names.append("position_error.png")

        fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for a, key, label in ((ax[0], "nees", "NEES (position, 3 dof)"), (ax[1], "nis", "NIS")):
            a.semilogy(t, [getattr(r, key) for r in rows], ".", label=label)
            m = metrics[key]
            if m["n"]:
                a.axhline(m["mean"], color="k", lw=1, label=f"mean {m['mean']:.2f}")
                a.axhspan(m["lower95"], m["upper95"], color="C2", alpha=0.3, label="95% bounds of the mean")
            a.set_ylabel(label)
            a.legend(loc="upper right")
        ax[1].set_xlabel("time since first frame, s")
        fig.tight_layout()
        fig.savefig(out / "consistency.png", dpi=90)
        plt.close(fig)
        names.append("consistency.png")

    timing = {k: v for k, v in metrics["timing_ms"].items()}
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(timing) + 1.5))
    ax.barh(list(timing), list(timing.values()))
    ax.set_xlabel("median ms per frame")
    fig.tight_layout()
    fig.savefig(out / "timing.png", dpi=90)
    plt.close(fig)
    names.append("timing.png")
    return names


def _fmt(v, spec: str = ".4g") -> str:
    return "—" if v is None else format(v, spec)


def write_failure_report(out_dir: str | Path, *, title: str, error: str, options: dict) -> dict:
    """Report for a file that could not be opened at all: zero frames and the error."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    empty = {"mean": None, "rms": None, "max": None, "n": 0}
    metrics = {
        "version": METRICS_VERSION,
        "error": error,
        "frames": {"total": 0, **{s: 0 for s in STATUSES}},
        "center_error_px": empty,
        "position_error_m": {"final": None, "rms": None},
        "position_error_frac_range": {"final": None},
        "position_sigma_frac_range": {"final": None},
        "nees": {"mean": None, "lower95": None, "upper95": None, "n": 0},
        "timing_ms": {},
        "options": options,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    (out / "report.md").write_text(f"# Replay report — {title}\n\nNothing was read: {error}\n\nFrames: 0 of 0 processed.\n")
    return metrics


def write_report(
    result: ReplayResult, out_dir: str | Path, *, title: str, options: dict, reader_summary: dict | None = None, plots: bool = True
) -> dict:
    """Write ``metrics.json``, ``frames.csv``, PNG plots (unless ``plots`` is False) and ``report.md``
    to ``out_dir``; return the metrics.

    ``reader_summary`` (``DatasetReader.summary()``) adds ``frames.in_file_index`` (the frame count
    the file's index announces, None without an index) and the damage notes.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = compute_metrics(result)
    metrics["options"] = options
    metrics["damage"] = list(result.damage)
    if reader_summary is not None:
        metrics["frames"]["in_file_index"] = reader_summary.get("frames_in_index")
        metrics["read_sequentially"] = bool(reader_summary.get("read_sequentially"))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True, allow_nan=False) + "\n")
    with open(out / "frames.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for r in result.rows:
            w.writerow(_csv_row(r))
    plots = _plots(result, out, metrics) if plots else []
    fr, c, p = metrics["frames"], metrics["center_error_px"], metrics["position_error_m"]
    lines = [
        f"# Replay report — {title}",
        "",
        "Options: " + ", ".join(f"`{k}={v}`" for k, v in options.items()),
        "",
        "## Frame accounting (every selected frame counted once)",
        "",
        "| total | measured | no measurement | gated | unreadable |",
        "|---|---|---|---|---|",
        f"| {fr['total']} | {fr['measured']} | {fr['no_measurement']} | {fr['gated']} | {fr['unreadable']} |",
        "",
        "## Measurement errors against truth",
        "",
        "| channel | mean | RMS | max | n |",
        "|---|---|---|---|---|",
        f"| centre ‖Δ(u,v)‖, px | {_fmt(c['mean'])} | {_fmt(c['rms'])} | {_fmt(c['max'])} | {c['n']} |",
    ]
    for key, label in (("radius_error_rad", "apparent radius, rad"), ("los_error_rad", "LOS angle, rad"),
                       ("measurement_position_error_frac_range", "horizon position ‖Δr‖/range")):  # fmt: skip
        s = metrics[key]
        lines.append(f"| {label} | {_fmt(s['mean'])} | {_fmt(s['rms'])} | {_fmt(s['max'])} | {s['n']} |")
    lines += [
        "",
        f"Centre bias (u, v): {_fmt(c['bias_u'])}, {_fmt(c['bias_v'])} px; RMS of the reported 1σ (‖σ_u, σ_v‖): "
        f"{_fmt(c['reported_sigma_rms'])} px — compare with the RMS error above.",
        "",
        "Measurement consistency (the measurement's own normalised errors against its reported covariances; "
        "≈ dof when honest):",
        "",
        "| quantity | mean (95% bounds of the mean) | frames inside their own 95% interval |",
        "|---|---|---|",
    ]
    for key, label in (("center_nees", "centre NEES (2 dof)"), ("position_nees", "horizon position NEES (3 dof)")):
        m = metrics["measurement_consistency"][key]
        lines.append(
            f"| {label} | {_fmt(m['mean'], '.3g')} ({_fmt(m['lower95'], '.3f')}–{_fmt(m['upper95'], '.3f')}) | "
            f"{_fmt(m['fraction_inside95'], '.1%')} |"
        )
    lines += [
        "",
        "## Filter",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| final position error, m | {_fmt(p['final'])} |",
        f"| final 1σ (‖σ‖), m | {_fmt(p['final_sigma'])} |",
        f"| final error / range | {_fmt(metrics['position_error_frac_range']['final'])} |",
        f"| final 1σ / range | {_fmt(metrics['position_sigma_frac_range']['final'])} |",
        f"| RMS position error, m | {_fmt(p['rms'])} |",
    ]
    for key in ("nees", "nis"):
        m = metrics[key]
        lines.append(
            f"| mean {key.upper()} (95% bounds) | {_fmt(m['mean'], '.3f')} ({_fmt(m['lower95'], '.3f')}–{_fmt(m['upper95'], '.3f')}), "
            f"{_fmt(m['fraction_inside95'], '.1%')} of frames inside their own 95% interval |"
        )
    lines += ["", "## Time per stage (median ms per frame)", "", "| stage | ms |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in metrics["timing_ms"].items()]
    lines += ["", f"Throughput: {_fmt(metrics['throughput_fps'], '.1f')} frames/s (wall clock, including logging).", ""]
    if result.damage:
        lines += ["## File damage not tied to a frame", ""] + [f"- {d}" for d in result.damage] + [""]
    problems = [r for r in result.rows if r.status != "measured"]
    if problems:
        lines += ["## Frames without a used measurement", "", "| frame | status | reason |", "|---|---|---|"]
        lines += [f"| {r.index} | {r.status} | {r.reason.replace('|', '/')} |" for r in problems[:200]]
        if len(problems) > 200:
            lines.append(f"| … | {len(problems) - 200} more in frames.csv | |")
        lines.append("")
    lines += ["## Plots", ""] + [f"![{n}]({n})" for n in plots] + [""]
    (out / "report.md").write_text("\n".join(lines))
    return metrics
