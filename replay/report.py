"""Replay report: ``metrics.json`` (stable keys for scripts), ``frames.csv`` and ``timings.csv`` (the rows,
streamed during the replay), ``report.md`` and PNG plots.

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
  with each frame's measurement dimension, over the frames whose update was used (not gated).  Those χ² bounds
  hold for N independent errors (N Monte Carlo runs); along one run the filter's errors are correlated (bias
  states barely change), so ``nees.one_run`` adds the band of one run's mean NEES from the filter's own error
  model (``filter.nees_band``, eq. B1; recorded step by step), its median and its number of independent errors;
- stage times: median ms per frame of each stage (decode, extraction and its sub-stages,
  measurement, filter, logging);
- against the Cramér–Rao bound (simulated data, whose truth carries it: ``FrameTruth.crlb_*``):
  ``center_crlb_px.rms`` is the RMS over measured frames of σ_CRLB = √tr Σ_CRLB, the bound an
  RMS of ‖Δ(u, v)‖ is compared with; ``center_error_over_crlb`` the median and RMS over frames
  of ‖Δ(u, v)‖ / σ_CRLB (≥ 1 on average for any unbiased estimator; the RMS is the efficiency
  ratio RMS/CRLB when the bound changes little); ``radius_error_over_crlb`` likewise for
  |Δ apparent radius| / σ_CRLB,radius (``radius_crlb_rad.rms``: RMS of that bound, rad).  All None ("n/a" in ``report.md``) without a bound.

``frames.total`` counts every selected frame exactly once; it equals
``measured + no_measurement + gated + unreadable``.
"""

from __future__ import annotations

import json
import math
import shutil
from array import array
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from opnav.frame import truth_provenance
from opnav.stats import mean_chi2_band
from replay.harness import (
    FRAME_COLUMNS, STATUSES, ReplayResult, RowSpool, frame_values, read_frame_values, read_timings,
)  # fmt: skip

METRICS_VERSION = 1


def _stats(values: np.ndarray) -> dict[str, float | None]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"mean": None, "rms": None, "max": None, "n": 0}
    return {"mean": float(np.mean(v)), "rms": float(np.sqrt(np.mean(v * v))), "max": float(np.max(np.abs(v))), "n": int(v.size)}


def add_verdicts(obj):
    """Give every object of ``metrics`` that holds ``lower95``/``upper95`` an ``inside_band`` verdict: True when
    its ``mean`` (else its ``final``) lies in the band, False when outside, None without a value or a band.
    Returns ``obj`` (changed in place)."""
    if isinstance(obj, dict):
        if "lower95" in obj and "upper95" in obj:
            value = obj.get("mean", obj.get("final"))
            lo, hi = obj["lower95"], obj["upper95"]
            ok = all(isinstance(x, (int, float)) and np.isfinite(x) for x in (value, lo, hi))
            obj["inside_band"] = bool(lo <= value <= hi) if ok else None
        for v in obj.values():
            add_verdicts(v)
    elif isinstance(obj, list):
        for v in obj:
            add_verdicts(v)
    return obj


def verdict(m: dict) -> str:
    """"inside", "OUTSIDE" or "n/a" for an object :func:`add_verdicts` has judged."""
    return {True: "inside", False: "OUTSIDE"}.get(m.get("inside_band"), "n/a")


def _chi2_mean_bounds(values: np.ndarray, dofs: np.ndarray) -> dict[str, float | None]:
    """Mean of chi-square statistics and the 95% two-sided bounds of that mean."""
    ok = np.isfinite(values) & (dofs > 0)
    n = int(ok.sum())
    if n == 0:
        return {"mean": None, "lower95": None, "upper95": None, "n": 0, "fraction_inside95": None}
    v, d = values[ok], dofs[ok]
    total_dof = int(d.sum())
    per_frame_inside = np.zeros(n, dtype=bool)
    for k in np.unique(d):  # each frame against the band of one χ²(its dof) value
        per_frame_inside[d == k] = mean_chi2_band(int(k), 1).inside(v[d == k])
    # n × mean = Σ v_i is one χ²(Σ d_i) value: its band over n (mean_chi2_band(d, n) when every d_i = d)
    band = mean_chi2_band(total_dof, 1)
    return {
        "mean": float(v.mean()),
        "lower95": band.lower / n,
        "upper95": band.upper / n,
        "n": n,
        "dof_per_frame": float(total_dof / n),
        "fraction_inside95": float(per_frame_inside.mean()),
    }


def _rms_of_bound(bound: np.ndarray) -> dict[str, float | None]:
    """RMS over frames of a per-frame bound where it exists (None when no frame has one)."""
    b = bound[np.isfinite(bound)]
    return {"rms": float(np.sqrt(np.mean(b * b))) if b.size else None, "n": int(b.size)}


def _ratio_stats(err: np.ndarray, bound: np.ndarray) -> dict[str, float | None]:
    """Median and RMS over frames of |err| / bound where both exist (None for both when none do)."""
    ok = np.isfinite(err) & np.isfinite(bound) & (bound > 0)
    if not ok.any():
        return {"median": None, "rms": None, "n": 0}
    r = np.abs(err[ok]) / bound[ok]
    return {"median": float(np.median(r)), "rms": float(np.sqrt(np.mean(r * r))), "n": int(ok.sum())}


def _clean(obj):
    """JSON-safe: NaN/inf become None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


@dataclass(frozen=True)
class _Table:
    """The report's view of the rows, in columns (read back from the spool, or from the kept rows)."""

    col: dict[str, np.ndarray]  # FRAME_COLUMNS except the strings
    status: np.ndarray  # (N,) str
    center_error_px: np.ndarray  # (N, 2)
    timing: dict[str, list[float]]  # stage -> ms of every row that has it
    per_frame_total_ms: list[float]  # processed rows: sum of the top-level stages
    problems: list[tuple[int, str, str]]  # first MAX_PROBLEMS rows not "measured": (index, status, reason)
    n_problems: int

    def vec(self, *names: str) -> np.ndarray:
        return np.stack([self.col[n] for n in names], axis=1)


MAX_PROBLEMS = 200


def _table(result: ReplayResult) -> _Table:
    """Columns of every row with bounded overhead: one typed array per column, no per-row objects."""
    if result.spool is None:
        rows = result.kept_rows
        values: Iterable[list] = (frame_values(r) for r in rows)
        timings: Iterable[tuple[int, str, float]] = ((i, k, float(v)) for i, r in enumerate(rows) for k, v in r.timings_ms.items())
        center_error = np.array([r.center_error_px for r in rows], dtype=np.float64).reshape(-1, 2)
    else:
        values = read_frame_values(result.spool / "frames.csv")
        timings = read_timings(result.spool / "timings.csv")
        center_error = None
    numeric = [(i, n) for i, n in enumerate(FRAME_COLUMNS) if n not in ("status", "reason")]
    store = {n: array("q" if n in ("index", "t_ns", "nis_dof") else "d") for _, n in numeric}
    status: list[str] = []
    problems: list[tuple[int, str, str]] = []
    n_problems = 0
    i_status, i_reason = FRAME_COLUMNS.index("status"), FRAME_COLUMNS.index("reason")
    for v in values:
        for i, n in numeric:
            store[n].append(v[i])
        status.append(v[i_status])
        if v[i_status] != "measured":
            n_problems += 1
            if len(problems) < MAX_PROBLEMS:
                problems.append((v[0], v[i_status], v[i_reason]))
    col = {n: np.array(a, dtype=np.int64 if a.typecode == "q" else np.float64) for n, a in store.items()}
    if center_error is None:
        center_error = np.stack([col["center_u_px"] - col["true_u_px"], col["center_v_px"] - col["true_v_px"]], axis=1)
    status_arr = np.array(status, dtype=str)
    timing: dict[str, list[float]] = {}
    totals: dict[int, float] = {}
    for row, stage, ms in timings:
        timing.setdefault(stage, []).append(ms)
        if "." not in stage:
            totals[row] = totals.get(row, 0) + ms
    processed = np.flatnonzero(status_arr != "unreadable")
    per_frame_total = [totals.get(int(i), 0) for i in processed]
    return _Table(col, status_arr, center_error, timing, per_frame_total, problems, n_problems)


def compute_metrics(result: ReplayResult, table: _Table | None = None) -> dict:
    """The ``metrics.json`` content (see the module note for every definition).

    Computed from the rows' columns, whether kept in memory or spooled to ``frames.csv``/``timings.csv``
    (the same numbers either way: the spool stores floats exactly).
    """
    t = _table(result) if table is None else table
    c = t.col
    counts = {s: int(result.counts[s]) for s in STATUSES}
    counts["total"] = int(result.counts["total"])
    measured = (t.status == "measured") | (t.status == "gated")
    cerr = t.center_error_px[measured]
    cnorm = np.linalg.norm(cerr, axis=1)
    csig = t.vec("center_sigma_u_px", "center_sigma_v_px")[measured]
    center = _stats(cnorm)
    center["bias_u"] = _stats(cerr[:, 0])["mean"]
    center["bias_v"] = _stats(cerr[:, 1])["mean"]
    center["reported_sigma_rms"] = _stats(np.linalg.norm(csig, axis=1))["rms"]
    pos_err = t.vec("pos_err_x_m", "pos_err_y_m", "pos_err_z_m")
    est = np.flatnonzero(np.all(np.isfinite(pos_err), axis=1))
    pos = {"final": None, "rms": None, "max": None, "final_sigma": None, "final_along": None, "final_sigma_along": None}
    frac = {"final": None}
    sig_frac = {"final": None}
    if est.size:
        pnorm = np.linalg.norm(pos_err[est], axis=1)
        last = int(est[-1])
        final_sigma = float(np.linalg.norm(t.vec("sigma_x_m", "sigma_y_m", "sigma_z_m")[last]))
        range_last = float(c["range_true_m"][last])
        pos = {
            "final": float(pnorm[-1]),
            "rms": float(np.sqrt(np.mean(pnorm**2))),
            "max": float(pnorm.max()),
            "final_sigma": final_sigma,
            "final_along": float(c["err_along_m"][last]),
            "final_sigma_along": float(c["sigma_along_m"][last]),
            "final_index": int(c["index"][last]),
        }
        frac = {"final": float(pnorm[-1] / range_last)}
        sig_frac = {"final": float(final_sigma / range_last)}
    meas_pos = np.linalg.norm(t.vec("meas_pos_err_x_m", "meas_pos_err_y_m", "meas_pos_err_z_m")[measured], axis=1)
    meas_frac = meas_pos / c["range_true_m"][measured]
    crlb = c["center_crlb_px"][measured]
    nees = _chi2_mean_bounds(c["nees"], np.full(c["nees"].size, 3))
    band = (result.filter_summary or {}).get("nees_one_run_band")
    if band is not None and nees["mean"] is not None:  # one run's band of correlated errors (filter.nees_band, eq. B1)
        nees["one_run"] = {"mean": nees["mean"], **band}
    n_meas = int(measured.sum())
    consistency = {
        "center_nees": _chi2_mean_bounds(c["center_nees"][measured], np.full(n_meas, 2)),
        "position_nees": _chi2_mean_bounds(c["meas_position_nees"][measured], np.full(n_meas, 3)),
    }
    used = t.status == "measured"  # gated frames' NIS is the gate's business, not consistency
    nis = _chi2_mean_bounds(c["nis"][used], c["nis_dof"][used])
    timing = {k: float(np.median(t.timing[k])) for k in sorted(t.timing)}
    n_processed = len(t.per_frame_total_ms)
    metrics = {
        "version": METRICS_VERSION,
        "dataset": {"body": result.info.body, "scenario": result.info.scenario, "seed": result.info.seed,
                    "truth": truth_provenance(result.info).label},
        "frames": counts,
        "center_error_px": center,
        "radius_error_rad": _stats(c["radius_error_rad"][measured]),
        "los_error_rad": _stats(c["los_error_rad"][measured]),
        "center_crlb_px": _rms_of_bound(crlb),
        "radius_crlb_rad": _rms_of_bound(c["radius_crlb_rad"][measured]),
        "center_error_over_crlb": _ratio_stats(cnorm, crlb),
        "radius_error_over_crlb": _ratio_stats(c["radius_error_rad"][measured], c["radius_crlb_rad"][measured]),
        "measurement_position_error_m": _stats(meas_pos),
        "measurement_position_error_frac_range": _stats(meas_frac),
        "position_error_m": pos,
        "position_error_frac_range": frac,
        "position_sigma_frac_range": sig_frac,
        "nees": nees,
        "nis": nis,
        "measurement_consistency": consistency,
        "timing_ms": timing,
        "throughput_fps": float(n_processed / result.wall_s) if result.wall_s > 0 else None,
        "per_frame_ms_median": float(np.median(t.per_frame_total_ms)) if t.per_frame_total_ms else None,
        "filter": result.filter_summary,
    }
    return _clean(metrics)


TIME_LABEL = "time since the first frame, s"
AXES_NOTE = ("along-range: body → spacecraft; cross-range 1: ⊥ range and inertial +z (+x when the range is within "
             "26° of z); cross-range 2: completes the right-handed triad")
"""The definition of the along/cross-range axes (``replay.harness.range_frame``), printed on each plot using them."""
AXIS_NAMES = ("along-range", "cross-range 1", "cross-range 2")


def _per_step_band(dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-step two-sided 95 % χ² bounds of one value with each step's dof (NaN where dof is 0)."""
    lo, hi = np.full(dofs.size, np.nan), np.full(dofs.size, np.nan)
    for d in np.unique(dofs[dofs > 0]):
        band = mean_chi2_band(int(d), 1)
        lo[dofs == d], hi[dofs == d] = band.lower, band.upper
    return lo, hi


def _tuning_lines(summary: dict) -> list[str]:
    """The report's filter-tuning and final-state section (``metrics["filter"]["tuning"]``, ``state_labels``)."""
    tuning, labels = summary.get("tuning"), summary.get("state_labels")
    lines = []
    if tuning:
        g, b = tuning["gating"], tuning["limb_bias_states"]
        gate = "off" if g["nis_threshold"] is None else f"NIS > {g['nis_threshold']:.4g} (χ²_{g['dof']}({g['probability']})) rejected"
        lines += ["", "## Filter tuning", "", "| setting | value |", "|---|---|",
                  f"| measurement model | `{tuning['model']}` |",
                  f"| Q: {tuning['Q']['kind']} PSD, m²/s³ | {tuning['Q']['accel_psd_m2_s3']:.4g} |",
                  f"| gate | {gate}; re-initialise after {g['max_consecutive_rejections_before_reset']} consecutive rejections |",
                  f"| attitude σ added to R, rad | {tuning['attitude_sigma_rad']} |",
                  f"| limb-bias states | {'on' if b['enabled'] else 'off'} (τ = {b['tau_s']:.4g} s, constant fraction {b['constant_fraction']:.3g}) |",
                  f"| initialisation | `{tuning['init']['mode']}` |"]  # fmt: skip
        if tuning["P0_sigma"]:
            lines.append(f"| P₀ one-sigmas (frame {tuning['P0_index']}) | "
                         + ", ".join(f"{k} {v:.3g}" for k, v in zip(labels or [], tuning["P0_sigma"])) + " |")
    if labels and summary.get("final_x") and all(v is not None for v in summary["final_x"]):
        lines += ["", "Final state (`metrics.json` `filter.final_x`, `final_sigma`, in the order of `filter.state_labels`):", "",
                  "| state | estimate | 1σ |", "|---|---|---|"]  # fmt: skip
        lines += [f"| {k} | {_fmt(x, '.6g')} | {_fmt(sd, '.3g')} |" for k, x, sd in zip(labels, summary["final_x"], summary["final_sigma"])]
    return lines


def _attitude_lines(attitude: dict | None) -> list[str]:
    """The report's attitude section (``metrics["filter"]["attitude"]``, ``--attitude stars``); none without it."""
    if not attitude:
        return []
    counts, reasons = attitude["frames_with_measurement"], attitude["stored_fallback_reasons"]
    lines = ["", f"## Attitude (from the stars in each image; catalogue `{attitude['catalogue']}`)", "",
             "| attitude used by the measurement | frames |", "|---|---|"]  # fmt: skip
    lines += [f"| {label} | {counts.get(key, 0)} |" for key, label in (("stars", "star solve"), ("stored", "stored (the solve failed)"))]
    if reasons:
        lines += ["", "| why the solve failed | frames |", "|---|---|"] + [f"| {k} | {v} |" for k, v in sorted(reasons.items())]
        lines += ["", "Each such frame's reason is in `frames.csv` (`stored attitude used — …`) and in the recording's log."]
    return lines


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
        "center_crlb_px": {"rms": None, "n": 0},
        "center_error_over_crlb": {"median": None, "rms": None, "n": 0},
        "position_error_m": {"final": None, "rms": None},
        "position_error_frac_range": {"final": None},
        "position_sigma_frac_range": {"final": None},
        "nees": {"mean": None, "lower95": None, "upper95": None, "n": 0},
        "timing_ms": {},
        "options": options,
    }
    (out / "metrics.json").write_text(json.dumps(add_verdicts(metrics), indent=2, sort_keys=True) + "\n")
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
    table = _table(result)
    metrics = compute_metrics(result, table)
    metrics["options"] = options
    metrics["damage"] = list(result.damage)
    if reader_summary is not None:
        metrics["frames"]["in_file_index"] = reader_summary.get("frames_in_index")
        metrics["read_sequentially"] = bool(reader_summary.get("read_sequentially"))
        metrics["truth_flagged"] = list(reader_summary.get("truth_flagged", []))  # frames whose stored truth is inconsistent
    (out / "metrics.json").write_text(json.dumps(add_verdicts(metrics), indent=2, sort_keys=True, allow_nan=False) + "\n")
    if result.spool is None:
        with RowSpool(out) as spool:
            for r in result.kept_rows:
                spool.write(r)
    elif result.spool.resolve() != out.resolve():
        for name in ("frames.csv", "timings.csv"):
            shutil.copyfile(result.spool / name, out / name)
    names = []
    if plots:
        from replay.report_plots import write_plots  # matplotlib only when there are plots

        names = write_plots(table, out, metrics)
    fr, c, p = metrics["frames"], metrics["center_error_px"], metrics["position_error_m"]
    lines = [
        f"# Replay report — {title}",
        "",
        "Options: " + ", ".join(f"`{k}={v}`" for k, v in options.items() if v is not None)
        + ("" if options.get("start") is not None or options.get("end") is not None else " (no time window: every frame in the selection)"),
        "",
        "## Frame accounting (every selected frame counted once)",
        "",
        "| total | measured | no measurement | gated | unreadable |",
        "|---|---|---|---|---|",
        f"| {fr['total']} | {fr['measured']} | {fr['no_measurement']} | {fr['gated']} | {fr['unreadable']} |",
        "",
        f"## Measurement errors against {metrics['dataset']['truth']}",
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
        "| quantity | mean (95% bounds of the mean): verdict | frames inside their own 95% interval |",
        "|---|---|---|",
    ]
    for key, label in (("center_nees", "centre NEES (2 dof)"), ("position_nees", "horizon position NEES (3 dof)")):
        m = metrics["measurement_consistency"][key]
        lines.append(
            f"| {label} | {_fmt(m['mean'], '.3g')} ({_fmt(m['lower95'], '.3f')}–{_fmt(m['upper95'], '.3f')}): "
            f"{verdict(add_verdicts(m))} | {_fmt(m['fraction_inside95'], '.1%')} |"
        )
    cb, cr, rr_ = metrics["center_crlb_px"], metrics["center_error_over_crlb"], metrics["radius_error_over_crlb"]
    na = lambda v, spec=".3g": "n/a" if v is None else format(v, spec)
    lines += [
        "",
        "Against the Cramér–Rao bound of the truth (per frame error / σ_CRLB; n/a when the dataset carries no bound):",
        "",
        "| channel | RMS of σ_CRLB | median error/CRLB | RMS error/CRLB | n |",
        "|---|---|---|---|---|",
        f"| centre ‖Δ(u,v)‖, px | {na(cb['rms'], '.4g')} | {na(cr['median'])} | {na(cr['rms'])} | {cr['n']} |",
        f"| apparent radius, rad | {na(metrics['radius_crlb_rad']['rms'], '.4g')} | {na(rr_['median'])} | {na(rr_['rms'])} | {rr_['n']} |",
    ]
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
            f"| mean {key.upper()} (95% bounds) | {_fmt(m['mean'], '.3f')} ({_fmt(m['lower95'], '.3f')}–{_fmt(m['upper95'], '.3f')}): "
            f"{verdict(add_verdicts(m))}, "
            f"{_fmt(m['fraction_inside95'], '.1%')} of frames inside their own 95% interval |"
        )
    one_run = metrics["nees"].get("one_run")
    if one_run is not None:
        lines.append(f"| mean NEES, one run's 95% band of correlated errors (eq. B1) | {_fmt(one_run['lower95'], '.3f')}–"
                     f"{_fmt(one_run['upper95'], '.3f')}: {verdict(add_verdicts(one_run))} "
                     f"(≈ {_fmt(one_run['effective_steps'], '.3g')} independent errors in {one_run['n_steps']} steps) |")
    lines += _tuning_lines(metrics["filter"])
    lines += ["", f"Axes of the along/cross-range errors (plots and `frames.csv`): {AXES_NOTE}."]
    lines += _attitude_lines(metrics["filter"].get("attitude"))
    lines += ["", "## Time per stage (median ms per frame)", "", "| stage | ms |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in metrics["timing_ms"].items()]
    lines += ["", f"Throughput: {_fmt(metrics['throughput_fps'], '.1f')} frames/s (wall clock, including logging).", ""]
    if result.damage:
        lines += ["## File damage not tied to a frame", ""] + [f"- {d}" for d in result.damage] + [""]
    if table.problems:
        lines += ["## Frames without a used measurement", "", "| frame | status | reason |", "|---|---|---|"]
        lines += [f"| {index} | {status} | {reason.replace('|', '/')} |" for index, status, reason in table.problems]
        if table.n_problems > len(table.problems):
            lines.append(f"| … | {table.n_problems - len(table.problems)} more in frames.csv | |")
        lines.append("")
    lines += ["## Plots", ""] + [f"![{n}]({n})" for n in names] + [""]
    (out / "report.md").write_text("\n".join(lines))
    return metrics
