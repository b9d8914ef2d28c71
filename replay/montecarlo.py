"""Monte Carlo navigation studies: one scenario, N runs with different noise, ensemble statistics.

Run i simulates the scenario with seed S + i (``opnav.sim.scenario.with_overrides``): the trajectory,
Sun, body and star sky are the scenario's, the sensor noise and the attitude-knowledge error are
redrawn (``opnav.sim.simulator`` seeds them per frame from the scenario seed).  The dataset goes to
``runs/run_XXX.mcap`` and is replayed by the replay harness (:func:`replay.harness.run_replay`,
no Rerun recording) with the rows spooled to ``runs/run_XXX/frames.csv``.  A run that fails
(simulation, replay, no filter estimate) is kept with its reason.

Ensemble statistics over the M runs that produced a filter estimate (Bar-Shalom, Li & Kirubarajan
2001, §5.4.2):

- time-wise average NEES ε̄_k = (1/M) Σ_r e_rkᵀ P_rk⁻¹ e_rk of the 3-dof position error at frame k;
  if the filter is consistent, M ε̄_k ~ χ²(3M), so its two-sided 95 % interval is
  [χ²₃ₘ(0.025)/M, χ²₃ₘ(0.975)/M] (M = runs with an estimate at frame k);
- per axis (along-range, two cross-range, :func:`replay.harness.range_frame`) the error RMS over
  runs √((1/M) Σ_r e_rk²) against the mean reported 1σ (1/M) Σ_r σ_rk: a ratio ≈ 1 when the
  reported covariance is honest;
- the fraction of runs whose final error lies inside ±3σ, per axis and on all three at once;
- the centre error split per frame into its mean over runs (the bias, the same in every run) and
  the scatter about it, √tr of the sample covariance over runs, which is what the Cramér–Rao σ
  bounds (``center_scatter_over_crlb`` ≥ 1 for any unbiased estimator, up to sampling error).

``metrics.json`` holds no wall-clock times, so the same seed gives the same bytes whatever the
number of worker processes (the runs are independent and collected in run order).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import textwrap
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from opnav.mcap_format import DatasetReader, write_dataset  # noqa: E402
from opnav.measure.pipeline import PROFILE_FIT_DEFAULT
from opnav.sim.scenario import load_scenario, with_overrides  # noqa: E402
from opnav.sim.simulator import simulate  # noqa: E402
from opnav.stats import mean_chi2_band  # noqa: E402

from replay.harness import FrameRow, RowSpool, run_replay  # noqa: E402
from replay.report import AXES_NOTE, TIME_LABEL, add_verdicts, compute_metrics, verdict  # noqa: E402
from replay.stages import LIMB_BIAS_CONSTANT_FRACTION, LIMB_BIAS_TAU_S, build_pipeline, calibrate_psf  # noqa: E402

F64 = NDArray[np.float64]
METRICS_VERSION = 1
AXES = ("along", "cross1", "cross2")


@dataclass(frozen=True)
class StudyOptions:
    """What every run of a study shares: the replay's extraction method, measurement model, attitude source
    and photometric correction (as ``replay.replay_cmd.ReplayOptions``)."""

    method: str = "du"
    measurement: str = "horizon"
    attitude: str = "stored"
    photometric: bool = True
    reflectance: str = "dataset"
    profile_fit: bool = PROFILE_FIT_DEFAULT
    keep_datasets: bool = False
    """Keep each run's simulated MCAP under ``runs/`` (≈ 34 MB a run of the default scenario); off: each is
    deleted once its replay is done."""
    bias_tau_s: float = LIMB_BIAS_TAU_S
    bias_constant_fraction: float = LIMB_BIAS_CONSTANT_FRACTION
    """The filter's limb-offset bias model, replay's defaults (``--bias-tau``, ``--bias-constant-fraction``)."""

    def as_dict(self) -> dict:
        return {"method": self.method, "measurement": self.measurement, "attitude": self.attitude,
                "photometric": self.photometric, "reflectance": self.reflectance, "profile_fit": self.profile_fit,
                "keep_datasets": self.keep_datasets}


@dataclass(frozen=True)
class RunResult:
    """One run: its seed, whether it produced a filter estimate, and its per-frame traces.

    Traces are over the run's rows in time order (frame index ``index``): position error and
    reported 1σ along/cross range (N, 3), m; NEES (N,), NaN where the filter had no estimate; true
    range (N,), m; centre error (N, 2) and its Cramér–Rao bound σ = √tr Σ (N,), px; ``time_s`` (N,) the
    frames' times since the dataset's first frame, s (the x axis of the plots, as in a replay report).
    ``metrics`` is the replay report's :func:`replay.report.compute_metrics` of the run (None when it
    failed before).
    """

    run: int
    seed: int
    ok: bool
    reason: str
    index: NDArray[np.int64]
    error_rtn_m: F64
    sigma_rtn_m: F64
    nees: F64
    range_m: F64
    center_error_px: F64
    center_crlb_px: F64
    metrics: dict | None
    sim_s: float = 0.0
    replay_s: float = 0.0
    time_s: F64 = field(default_factory=lambda: np.empty(0))


def _failed(run: int, seed: int, reason: str, sim_s: float = 0.0, replay_s: float = 0.0, metrics: dict | None = None) -> RunResult:
    e3, e2, e1 = np.empty((0, 3)), np.empty((0, 2)), np.empty(0)
    return RunResult(run, seed, False, reason, np.empty(0, dtype=np.int64), e3, e3, e1, e1, e2, e1, metrics, sim_s, replay_s)


def run_one(scenario_path: str, run: int, seed: int, options: StudyOptions, runs_dir: str) -> RunResult:
    """Simulate run ``run`` of the scenario with ``seed`` into ``runs_dir/run_XXX.mcap`` and replay it (the file is
    deleted afterwards unless ``options.keep_datasets``).

    Never raises for a failing run: the returned result has ``ok=False`` and the reason.
    """
    name = f"run_{run:03d}"
    dataset = Path(runs_dir) / f"{name}.mcap"
    t0 = time.perf_counter()
    try:
        scenario = with_overrides(load_scenario(scenario_path), seed=seed)
        info, frames = simulate(scenario)
        write_dataset(dataset, info, frames)
    except Exception as exc:  # a run that cannot be simulated is reported, not dropped
        return _failed(run, seed, f"simulation failed: {type(exc).__name__}: {exc}", time.perf_counter() - t0)
    t1 = time.perf_counter()
    try:
        reader = DatasetReader(dataset)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # damage is counted in the rows
            # the sequence PSF from the first frames, as opnav replay (the reader starts afresh for the replay)
            pipeline, _ = build_pipeline(reader.info, options, psf=calibrate_psf(iter(reader), reader.info, options))
            result = run_replay(reader.info, reader, pipeline, skipped=lambda: reader.skipped, spool=RowSpool(Path(runs_dir) / name))
        rows = list(result.iter_rows())
        metrics = compute_metrics(result)
    except Exception as exc:
        return _failed(run, seed, f"replay failed: {type(exc).__name__}: {exc}", t1 - t0, time.perf_counter() - t1)
    finally:
        if not options.keep_datasets:
            dataset.unlink(missing_ok=True)
    return run_result(run, seed, rows, result.counts, metrics, t1 - t0, time.perf_counter() - t1)


def run_result(run: int, seed: int, rows: Sequence[FrameRow], counts: dict, metrics: dict | None, sim_s: float = 0.0,
               replay_s: float = 0.0) -> RunResult:
    """The :class:`RunResult` of a replayed run from its rows and counts (``ok=False`` when no row has a filter estimate)."""
    nees = np.array([r.nees for r in rows], dtype=np.float64)
    if not np.isfinite(nees).any():
        c = counts
        return _failed(run, seed, f"no filter estimate ({c['measured']} of {c['total']} frames measured, {c['gated']} gated, "
                                  f"{c['unreadable']} unreadable)", sim_s, replay_s, metrics)  # fmt: skip
    return RunResult(
        run, seed, True, "",
        np.array([r.index for r in rows], dtype=np.int64),
        np.array([r.position_error_rtn_m for r in rows], dtype=np.float64),
        np.array([r.position_sigma_rtn_m for r in rows], dtype=np.float64),
        nees,
        np.array([r.range_true_m for r in rows], dtype=np.float64),
        np.array([r.center_error_px for r in rows], dtype=np.float64).reshape(-1, 2),
        np.array([r.center_crlb_px for r in rows], dtype=np.float64),
        metrics, sim_s, replay_s,
        1e-9 * (np.array([r.t_ns for r in rows], dtype=np.int64) - rows[0].t_ns),
    )  # fmt: skip


def nees_bounds(n_runs: int, dof: int = 3, *, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided interval of the time-wise average NEES over ``n_runs`` runs: χ²(dof·N) quantiles / N."""
    if n_runs < 1:
        raise ValueError(f"n_runs must be >= 1, got {n_runs}")
    return mean_chi2_band(dof, n_runs, confidence).bounds


@dataclass(frozen=True)
class Ensemble:
    """Ensemble traces over frame indices ``index`` (K,): runs with an estimate ``n_runs`` (K,),
    time-wise average NEES and its 95 % bounds (K,), error RMS over runs and mean reported 1σ (K, 3);
    the centre error's mean over runs (bias, (K, 2) px), its scatter about that mean √tr Cov over
    runs (K,) px (unbiased, NaN with fewer than two runs) and the mean Cramér–Rao σ (K,) px;
    ``time_s`` (K,) each frame's time since the first frame, s (the runs share the scenario's times)."""

    index: NDArray[np.int64]
    n_runs: NDArray[np.int64]
    mean_nees: F64
    lower95: F64
    upper95: F64
    error_rms_m: F64
    mean_sigma_m: F64
    center_bias_px: F64
    center_scatter_px: F64
    center_crlb_px: F64
    time_s: F64 = field(default_factory=lambda: np.empty(0))


def ensemble(runs: Sequence[RunResult]) -> Ensemble:
    """Time-wise ensemble statistics of the runs that have a filter estimate (module note)."""
    ok = [r for r in runs if r.ok]
    index = np.unique(np.concatenate([r.index for r in ok])) if ok else np.empty(0, dtype=np.int64)
    K = index.size
    nees = np.full((len(ok), K), np.nan)
    err = np.full((len(ok), K, 3), np.nan)
    sig = np.full((len(ok), K, 3), np.nan)
    cerr = np.full((len(ok), K, 2), np.nan)
    crlb = np.full((len(ok), K), np.nan)
    time_s = np.full(K, np.nan)
    for j, r in enumerate(ok):
        k = np.searchsorted(index, r.index)
        if r.time_s.size == k.size:
            time_s[k] = np.where(np.isfinite(time_s[k]), time_s[k], r.time_s)
        nees[j, k], err[j, k], sig[j, k] = r.nees, r.error_rtn_m, r.sigma_rtn_m
        cerr[j, k], crlb[j, k] = r.center_error_px, r.center_crlb_px
    have = np.isfinite(nees)
    n = have.sum(axis=0)
    lo, hi = np.full(K, np.nan), np.full(K, np.nan)
    for m in np.unique(n[n > 0]):
        lo[n == m], hi[n == m] = nees_bounds(int(m))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_nees = np.where(n > 0, np.nansum(np.where(have, nees, 0.0), axis=0) / np.maximum(n, 1), np.nan)
        hv = have[:, :, None]
        m3 = np.maximum(n, 1)[:, None]
        rms = np.where(n[:, None] > 0, np.sqrt(np.sum(np.where(hv, err**2, 0.0), axis=0) / m3), np.nan)
        msig = np.where(n[:, None] > 0, np.sum(np.where(hv, sig, 0.0), axis=0) / m3, np.nan)
        hc = np.all(np.isfinite(cerr), axis=2)
        nc = hc.sum(axis=0)
        bias = np.where(nc[:, None] > 0, np.sum(np.where(hc[:, :, None], cerr, 0.0), axis=0) / np.maximum(nc, 1)[:, None], np.nan)
        dev2 = np.where(hc, np.sum((cerr - bias) ** 2, axis=2), 0.0)
        scatter = np.where(nc > 1, np.sqrt(np.sum(dev2, axis=0) / np.maximum(nc - 1, 1)), np.nan)
        hb = np.isfinite(crlb)
        mcrlb = np.where(hb.any(axis=0), np.sum(np.where(hb, crlb, 0.0), axis=0) / np.maximum(hb.sum(axis=0), 1), np.nan)
    return Ensemble(index, n.astype(np.int64), mean_nees, lo, hi, rms, msig, bias, scatter, mcrlb, time_s)


def _spread(values: F64) -> dict:
    """Median, min and max over frames of a per-frame quantity (None where no frame has it)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"median": None, "min": None, "max": None, "n": 0}
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


def _final(r: RunResult) -> int:
    """Position of the run's last row with a filter estimate."""
    return int(np.flatnonzero(np.isfinite(r.nees))[-1])


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def study_metrics(runs: Sequence[RunResult], *, scenario: str, seed: int, options: StudyOptions) -> dict:
    """The ``metrics.json`` content of a study (no wall-clock times: reproducible bytes)."""
    per_run = []
    for r in runs:
        entry = {"run": r.run, "seed": r.seed, "ok": r.ok, "reason": r.reason}
        m = r.metrics or {}
        entry["frames"] = m.get("frames")
        if r.ok:
            k = _final(r)
            e, s = r.error_rtn_m[k], r.sigma_rtn_m[k]
            entry |= {
                "final_index": int(r.index[k]),
                "final_error_m": _num(np.linalg.norm(e)),
                "final_sigma_m": _num(np.linalg.norm(s)),
                "final_error_frac_range": _num(np.linalg.norm(e) / r.range_m[k]),
                "final_error_rtn_m": [_num(x) for x in e],
                "final_sigma_rtn_m": [_num(x) for x in s],
                "final_nees": _num(r.nees[k]),
                "mean_nees": m.get("nees", {}).get("mean"),
                "center_error_rms_px": m.get("center_error_px", {}).get("rms"),
                "center_error_over_crlb_rms": m.get("center_error_over_crlb", {}).get("rms"),
            }
        per_run.append(entry)
    ok = [r for r in runs if r.ok]
    ens = ensemble(runs)
    out = {
        "version": METRICS_VERSION,
        "scenario": scenario,
        "seed": seed,
        "options": options.as_dict(),
        "runs": {"total": len(runs), "ok": len(ok), "failed": [{"run": r.run, "seed": r.seed, "reason": r.reason} for r in runs if not r.ok]},
        "per_run": per_run,
    }
    if not ok:
        out["ensemble"] = None
        return out
    inside_steps = np.isfinite(ens.mean_nees) & (ens.mean_nees >= ens.lower95) & (ens.mean_nees <= ens.upper95)
    n_steps = int(np.isfinite(ens.mean_nees).sum())
    final_e = np.array([r.error_rtn_m[_final(r)] for r in ok])
    final_s = np.array([r.sigma_rtn_m[_final(r)] for r in ok])
    final_frac = np.array([np.linalg.norm(r.error_rtn_m[_final(r)]) / r.range_m[_final(r)] for r in ok])
    inside = np.abs(final_e) <= 3.0 * final_s
    rms_final = np.sqrt(np.mean(final_e**2, axis=0))
    mean_sig_final = np.mean(final_s, axis=0)
    lo, hi = nees_bounds(len(ok))
    cerr = np.concatenate([np.linalg.norm(r.center_error_px, axis=1) for r in ok])
    ccrlb = np.concatenate([r.center_crlb_px for r in ok])
    has = np.isfinite(cerr) & np.isfinite(ccrlb) & (ccrlb > 0)
    ratio = cerr[has] / ccrlb[has]
    out["ensemble"] = {
        "nees": {
            "mean_over_steps": _num(np.nanmean(ens.mean_nees)),
            "final": _num(ens.mean_nees[np.flatnonzero(np.isfinite(ens.mean_nees))[-1]]),
            "lower95": lo,
            "upper95": hi,
            "n_runs": len(ok),
            "n_steps": n_steps,
            "fraction_of_steps_inside95": _num(inside_steps.sum() / n_steps) if n_steps else None,
        },
        "final": {
            "error_rms_m": dict(zip(AXES, map(_num, rms_final))),
            "mean_sigma_m": dict(zip(AXES, map(_num, mean_sig_final))),
            "rms_over_mean_sigma": dict(zip(AXES, map(_num, rms_final / mean_sig_final))),
            "fraction_inside_3sigma": {**dict(zip(AXES, map(_num, inside.mean(axis=0)))), "all": _num(np.all(inside, axis=1).mean())},
            "error_frac_range": {"rms": _num(np.sqrt(np.mean(final_frac**2))), "max": _num(final_frac.max())},
        },
        "center_error_over_crlb": {"median": _num(np.median(ratio)), "rms": _num(np.sqrt(np.mean(ratio**2))), "n": int(ratio.size)}
        if ratio.size else {"median": None, "rms": None, "n": 0},
        "center_scatter_over_crlb": _spread(ens.center_scatter_px / ens.center_crlb_px),
        "center_bias_px": _spread(np.linalg.norm(ens.center_bias_px, axis=1)),
        "center_scatter_px": _spread(ens.center_scatter_px),
    }  # fmt: skip
    return out


def _plots(runs: Sequence[RunResult], ens: Ensemble, out: Path) -> list[str]:
    ok = [r for r in runs if r.ok]
    if not ok:
        return []
    names = []
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for i, axis in enumerate(AXES):
        for r in ok:
            ax[i].plot(r.time_s, r.error_rtn_m[:, i], "-", color="C0", lw=0.6, alpha=0.5)
        ax[i].fill_between(ens.time_s, -3 * ens.mean_sigma_m[:, i], 3 * ens.mean_sigma_m[:, i], color="C1", alpha=0.2,
                           label="±3σ (mean reported)")
        ax[i].plot(ens.time_s, ens.error_rms_m[:, i], "--", color="k", lw=1, label="RMS over runs")
        ax[i].set_ylabel(f"{axis} error, m")
        ax[i].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    ax[2].set_xlabel(TIME_LABEL)
    fig.suptitle(f"position error of {len(ok)} runs against truth\n{textwrap.fill(AXES_NOTE, 100)}", fontsize="medium")
    fig.tight_layout()
    fig.savefig(out / "errors.png", dpi=90)
    plt.close(fig)
    names.append("errors.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.semilogy(ens.time_s, ens.mean_nees, ".-", label="time-wise average NEES over runs")
    ax.fill_between(ens.time_s, ens.lower95, ens.upper95, color="C2", alpha=0.3, step="mid", label="95 % bounds (χ²(3N)/N)")
    ax.axhline(3.0, color="k", lw=0.8)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel("NEES (position, 3 dof)")
    ax.set_title(f"time-wise average NEES over {len(ok)} runs")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.tight_layout()
    fig.savefig(out / "nees.png", dpi=90)
    plt.close(fig)
    names.append("nees.png")
    return names


def run_study(
    scenario_path: str | Path,
    *,
    runs: int,
    seed: int,
    options: StudyOptions,
    out_dir: str | Path,
    workers: int = 2,
    progress: Callable[[RunResult], None] | None = None,
) -> list[RunResult]:
    """Simulate and replay ``runs`` runs (seeds ``seed``, ``seed + 1``, …) into ``out_dir/runs``.

    ``workers`` processes run them in parallel (1: in this process); the results come back in run
    order.  ``progress`` is called with each finished run, in completion order.

    Raises
    ------
    ValueError
        ``runs`` or ``workers`` < 1, a negative seed, or a scenario file that does not load.
    """
    if runs < 1:
        raise ValueError(f"--runs must be >= 1, got {runs}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    load_scenario(scenario_path)  # a bad file fails here, once, with the loader's message
    runs_dir = Path(out_dir) / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(str(scenario_path), i, seed + i, options, str(runs_dir)) for i in range(runs)]
    results: dict[int, RunResult] = {}
    if workers == 1:
        for job in jobs:
            results[job[1]] = r = run_one(*job)
            if progress is not None:
                progress(r)
    else:
        with ProcessPoolExecutor(min(workers, runs), mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(run_one, *job): job for job in jobs}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    job = futures[fut]
                    try:
                        r = fut.result()
                    except Exception as exc:  # the worker process itself died: the run is reported, not dropped
                        r = _failed(job[1], job[2], f"worker failed: {type(exc).__name__}: {exc}")
                    results[job[1]] = r
                    if progress is not None:
                        progress(r)
    return [results[i] for i in range(runs)]


def _f(v, spec: str = ".4g") -> str:
    return "n/a" if v is None else format(v, spec)


def write_study(runs: Sequence[RunResult], out_dir: str | Path, *, scenario: str, seed: int, options: StudyOptions,
                command: str = "", wall_s: float | None = None) -> dict:
    """Write ``metrics.json`` (reproducible bytes), ``montecarlo.md`` and the plots; return the metrics."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = study_metrics(runs, scenario=scenario, seed=seed, options=options)
    (out / "metrics.json").write_text(json.dumps(add_verdicts(metrics), indent=2, sort_keys=True, allow_nan=False) + "\n")
    ens = ensemble(runs)
    plots = _plots(runs, ens, out)
    lines = [f"# Monte Carlo study — {scenario}", ""]
    if command:
        lines += ["```bash", command, "```", ""]
    lines += [
        f"{metrics['runs']['total']} runs (seeds {seed}…{seed + len(runs) - 1}), {metrics['runs']['ok']} with a filter estimate; "
        "options: " + ", ".join(f"`{k}={v}`" for k, v in options.as_dict().items()) + ".",
        "",
    ]
    e = metrics.get("ensemble")
    if e is not None:
        n, fin = e["nees"], e["final"]
        lines += [
            "## Ensemble",
            "",
            "| quantity | value |",
            "|---|---|",
            f"| time-wise average NEES, mean over frames (3 dof) | {_f(n['mean_over_steps'], '.3f')} |",
            f"| time-wise average NEES, last frame | {_f(n['final'], '.3f')} |",
            f"| 95 % bounds for {n['n_runs']} runs (χ²(3N)/N) | {n['lower95']:.3f}–{n['upper95']:.3f}: last frame "
            f"{verdict(add_verdicts(n))} |",
            f"| frames whose average NEES is inside the bounds | {_f(n['fraction_of_steps_inside95'], '.1%')} of {n['n_steps']} |",
            f"| final ‖error‖/range, RMS over runs (max) | {_f(fin['error_frac_range']['rms'])} ({_f(fin['error_frac_range']['max'])}) |",
            f"| runs inside ±3σ at the last frame, all three axes | {_f(fin['fraction_inside_3sigma']['all'], '.0%')} |",
            f"| centre error / CRLB over all frames, median (RMS) | {_f(e['center_error_over_crlb']['median'], '.3g')} "
            f"({_f(e['center_error_over_crlb']['rms'], '.3g')}) |",
            f"| centre bias ‖mean over runs‖ per frame, median (min–max), px | {_f(e['center_bias_px']['median'])} "
            f"({_f(e['center_bias_px']['min'])}–{_f(e['center_bias_px']['max'])}) |",
            f"| centre scatter over runs √tr Cov / CRLB σ per frame, median (min–max) | {_f(e['center_scatter_over_crlb']['median'], '.3g')} "
            f"({_f(e['center_scatter_over_crlb']['min'], '.3g')}–{_f(e['center_scatter_over_crlb']['max'], '.3g')}) |",
            "",
            f"Last frame, per axis ({AXES_NOTE}):",
            "",
            "| axis | error RMS over runs, m | mean reported 1σ, m | RMS / 1σ | runs inside ±3σ |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {a} | {_f(fin['error_rms_m'][a])} | {_f(fin['mean_sigma_m'][a])} | {_f(fin['rms_over_mean_sigma'][a], '.3f')} | "
            f"{_f(fin['fraction_inside_3sigma'][a], '.0%')} |"
            for a in AXES
        ]
        lines.append("")
    lines += [
        "## Runs",
        "",
        "| run | seed | status | final ‖error‖, m | final ‖1σ‖, m | final error/range | final NEES | mean NEES | centre RMS, px | centre RMS/CRLB | sim s | replay s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r, m in zip(runs, metrics["per_run"]):
        if r.ok:
            lines.append(
                f"| {r.run} | {r.seed} | ok | {_f(m['final_error_m'])} | {_f(m['final_sigma_m'])} | {_f(m['final_error_frac_range'])} | "
                f"{_f(m['final_nees'], '.3f')} | {_f(m['mean_nees'], '.3f')} | {_f(m['center_error_rms_px'])} | "
                f"{_f(m['center_error_over_crlb_rms'], '.3g')} | {r.sim_s:.1f} | {r.replay_s:.1f} |"
            )
        else:
            lines.append(f"| {r.run} | {r.seed} | failed: {r.reason.replace('|', '/')} | | | | | | | | {r.sim_s:.1f} | {r.replay_s:.1f} |")
    lines.append("")
    if wall_s is not None:
        lines += [f"Wall time {wall_s:.1f} s for {len(runs)} runs.", ""]
    lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    (out / "montecarlo.md").write_text("\n".join(lines))
    return metrics
