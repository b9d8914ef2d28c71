"""The replay report's PNG plots (``replay.report.write_report``), one function per figure, drawn in parallel by
forked processes (matplotlib is imported here only, when a report has plots).

matplotlib takes ≈ 0.3 s of CPU per figure here (layout, tick text, PNG encoding), 2.5 s for the eight figures
of the demo's report: :func:`write_plots` hands them to :data:`PLOT_WORKERS` processes forked from this one
(its arrays and warm matplotlib inherited, nothing pickled but the figure's index and its file name).
"""

from __future__ import annotations

import multiprocessing
import os
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from opnav.workers import die_with_parent, worker_forks
from replay.harness import INNOVATION_SLOTS, STATUSES
from replay.report import AXES_NOTE, AXIS_NAMES, TIME_LABEL, _per_step_band, _Table, add_verdicts, verdict
from replay.stages import innovation_components

PLOT_WORKERS = 2
"""Processes drawing the figures (the cores of the 2-core machine the replay is measured on; 0: in this process)."""


@dataclass(frozen=True)
class PlotData:
    """What the figures draw: the readable rows' columns, status, time since the first frame and centre error."""

    c: dict[str, np.ndarray]
    status: np.ndarray
    tt: np.ndarray
    cerr: np.ndarray
    metrics: dict


def plot_data(t: _Table, metrics: dict) -> PlotData | None:
    """The figures' data from the report's table; None when no row is readable (no plot)."""
    keep = t.status != "unreadable"
    if not keep.any():
        return None
    c = {k: v[keep] for k, v in t.col.items()}
    return PlotData(c, t.status[keep], (c["t_ns"] - c["t_ns"][0]) * 1e-9, t.center_error_px[keep], metrics)


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path.name


def measurement_errors(d: PlotData, out: Path) -> str:
    c, tt = d.c, d.tt
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    csig = np.stack([c["center_sigma_u_px"], c["center_sigma_v_px"]], axis=1)
    for i, (lab, col) in enumerate((("u", "C3"), ("v", "C0"))):
        ax[0].plot(tt, d.cerr[:, i], ".", color=col, label=f"Δ{lab}")
        ax[0].plot(tt, 3 * csig[:, i], "-", color=col, lw=0.6, alpha=0.6)
        ax[0].plot(tt, -3 * csig[:, i], "-", color=col, lw=0.6, alpha=0.6)
    ax[0].set_ylabel("centre error, px (±3σ reported)")
    ax[0].legend(loc="upper right")
    ax[1].semilogy(tt, np.abs(c["los_error_rad"]), ".", label="LOS")
    ax[1].semilogy(tt, np.abs(c["radius_error_rad"]), ".", label="apparent radius")
    ax[1].set_ylabel("|error|, rad")
    ax[1].legend(loc="upper right")
    status_code = {s: i for i, s in enumerate(STATUSES)}
    ax[2].plot(tt, [status_code[s] for s in d.status], "|", ms=12)
    ax[2].set_yticks(range(len(STATUSES)), STATUSES)
    ax[2].set_xlabel(TIME_LABEL)
    fig.suptitle(f"measurement errors against {d.metrics['dataset']['truth']}")
    return _save(fig, out / "measurement_errors.png")


def _position(d: PlotData) -> tuple[np.ndarray, np.ndarray]:
    c = d.c
    return (np.stack([c["err_along_m"], c["err_cross1_m"], c["err_cross2_m"]], axis=1),
            np.stack([c["sigma_along_m"], c["sigma_cross1_m"], c["sigma_cross2_m"]], axis=1))  # fmt: skip


def position_error(d: PlotData, out: Path) -> str | None:
    err, sig = _position(d)
    if not np.isfinite(err).any():
        return None
    c, tt = d.c, d.tt
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    _error_panels(ax[:3], tt, err, sig, "m", "error")
    rng = c["range_true_m"]
    pos_err = np.stack([c["pos_err_x_m"], c["pos_err_y_m"], c["pos_err_z_m"]], axis=1)
    pos_sig = np.stack([c["sigma_x_m"], c["sigma_y_m"], c["sigma_z_m"]], axis=1)
    ax[3].semilogy(tt, np.linalg.norm(pos_err, axis=1) / rng, label="‖error‖ / range")
    ax[3].semilogy(tt, np.linalg.norm(pos_sig, axis=1) / rng, label="1σ / range")
    ax[3].set_ylabel("fraction of range")
    ax[3].set_xlabel(TIME_LABEL)
    ax[3].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.suptitle("EKF position error against truth, with ±3σ\n" + textwrap.fill(AXES_NOTE, 100), fontsize="medium")
    return _save(fig, out / "position_error.png")


def consistency(d: PlotData, out: Path) -> str | None:
    if not np.isfinite(_position(d)[0]).any():
        return None
    c, tt = d.c, d.tt
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    dof = np.where(c["nis_dof"] > 0, c["nis_dof"], 0)
    nis_dofs = sorted({int(k) for k in dof[d.status == "measured"] if k > 0})
    nis_label = f"NIS ({', '.join(map(str, nis_dofs))} dof)" if nis_dofs else "NIS"
    for a, key, label, dofs in ((ax[0], "nees", "NEES (position, 3 dof)", np.full(tt.size, 3)), (ax[1], "nis", nis_label, dof)):
        a.semilogy(tt, c[key], ".", color="C0", label=f"{label}, per step")
        lo, hi = _per_step_band(dofs)
        a.plot(tt, lo, "-", color="C1", lw=0.8, label="per-step χ² 95 % bounds")
        a.plot(tt, hi, "-", color="C1", lw=0.8)
        m = d.metrics[key]
        if m["n"]:
            a.axhspan(m["lower95"], m["upper95"], color="C2", alpha=0.3, label=f"95 % bounds of the mean ({m['n']} steps)")
            a.axhline(m["mean"], color="k", lw=1, label=f"mean {m['mean']:.3g}: {verdict(add_verdicts(m))}")
        a.set_ylabel(label)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    ax[1].set_xlabel(TIME_LABEL)
    fig.suptitle("filter consistency: NEES against truth, NIS of the used updates")
    return _save(fig, out / "consistency.png")


def velocity_error(d: PlotData, out: Path) -> str | None:
    c = d.c
    vel = np.stack([c["vel_err_along_mps"], c["vel_err_cross1_mps"], c["vel_err_cross2_mps"]], axis=1)
    if not np.isfinite(vel).any():
        return None
    vsig = np.stack([c["vel_sigma_along_mps"], c["vel_sigma_cross1_mps"], c["vel_sigma_cross2_mps"]], axis=1)
    return _error_figure(out / "velocity_error.png", d.tt, vel, vsig, "m/s", "EKF velocity error against truth, with ±3σ")


def horizon_position_error(d: PlotData, out: Path) -> str | None:
    c = d.c
    hor = np.stack([c["meas_err_along_m"], c["meas_err_cross1_m"], c["meas_err_cross2_m"]], axis=1)
    if not np.isfinite(hor).any():
        return None
    hsig = np.stack([c["meas_sigma_along_m"], c["meas_sigma_cross1_m"], c["meas_sigma_cross2_m"]], axis=1)
    return _error_figure(out / "horizon_position_error.png", d.tt, hor, hsig, "m",
                         "horizon measurement's position error against truth, with ±3σ it reports", style=".")  # fmt: skip


def innovation(d: PlotData, out: Path) -> str | None:
    c, tt = d.c, d.tt
    innov = np.stack([c[f"innovation_{k}"] for k in range(INNOVATION_SLOTS)], axis=1)
    if not np.isfinite(innov).any():
        return None
    isig = np.stack([c[f"innovation_sigma_{k}"] for k in range(INNOVATION_SLOTS)], axis=1)
    components = innovation_components(d.metrics.get("options", {}).get("measurement"))
    fig, ax = plt.subplots(INNOVATION_SLOTS, 1, figsize=(9, 8), sharex=True)
    for k, (name, unit) in enumerate(components):
        ax[k].plot(tt, innov[:, k], ".", color="C0", label="innovation z − h(x⁻)")
        ax[k].fill_between(tt, -3 * isig[:, k], 3 * isig[:, k], color="C0", alpha=0.2, label="±3√S")
        ax[k].set_ylabel(f"{name}, {unit}")
        ax[k].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    ax[-1].set_xlabel(TIME_LABEL)
    fig.suptitle("filter innovations per measurement component, with ±3√S (gated steps included)")
    return _save(fig, out / "innovation.png")


def crlb(d: PlotData, out: Path) -> str | None:
    c, tt = d.c, d.tt
    bound = c["center_crlb_px"]
    if not np.isfinite(bound).any():
        return None
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.semilogy(tt, np.linalg.norm(d.cerr, axis=1) / bound, ".", color="C3", label="‖Δ(u,v)‖ / σ_CRLB")
    ax.semilogy(tt, np.abs(c["radius_error_rad"]) / c["radius_crlb_rad"], ".", color="C1", label="|Δ radius| / σ_CRLB")
    ax.axhline(1.0, color="k", lw=1, label="the bound")
    ax.set_ylabel("error / Cramér–Rao bound")
    ax.set_xlabel(TIME_LABEL)
    ax.legend(loc="upper right")
    fig.suptitle("measurement errors against the Cramér–Rao bound of the truth")
    return _save(fig, out / "crlb.png")


def timing(d: PlotData, out: Path) -> str:
    """Median ms per frame: each top-level stage's wall-clock time beside the CPU time of the thread that ran
    it (``cpu.<stage>``), and the extraction's sub-stages (wall clock) below."""
    timing_ms = d.metrics["timing_ms"]
    stages = [k for k in timing_ms if "." not in k]
    subs = [k for k in timing_ms if k.startswith("extraction.")]
    fig, ax = plt.subplots(2, 1, figsize=(9, 0.35 * (len(stages) + len(subs)) + 3), height_ratios=[max(len(stages), 1), max(len(subs), 1)])
    y = np.arange(len(stages))
    ax[0].barh(y - 0.2, [timing_ms[k] for k in stages], height=0.4, color="C0", label="wall clock")
    ax[0].barh(y + 0.2, [timing_ms.get(f"cpu.{k}", np.nan) for k in stages], height=0.4, color="C1", label="CPU (its thread)")
    ax[0].set_yticks(y, stages)
    ax[0].invert_yaxis()
    ax[0].set_xlabel("median ms per frame")
    ax[0].legend(loc="lower right", fontsize="small")
    ax[0].set_title("stages: wall clock and CPU time")
    ax[1].barh(subs, [timing_ms[k] for k in subs], color="C0")
    ax[1].invert_yaxis()
    ax[1].set_xlabel("median ms per frame (wall clock)")
    ax[1].set_title("extraction sub-stages")
    return _save(fig, out / "timing.png")


def _error_panels(ax, tt: np.ndarray, err: np.ndarray, sig: np.ndarray, unit: str, what: str, style: str = "-") -> None:
    for i, lab in enumerate(AXIS_NAMES):
        ax[i].plot(tt, err[:, i], style, color="C0", label=what)
        ax[i].fill_between(tt, -3 * sig[:, i], 3 * sig[:, i], color="C0", alpha=0.2, label="±3σ")
        ax[i].set_ylabel(f"{lab}, {unit}")
        ax[i].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")


def _error_figure(path: Path, tt: np.ndarray, err: np.ndarray, sig: np.ndarray, unit: str, title: str, style: str = "-") -> str:
    """Three along/cross-range panels of an error with its ±3σ band; returns the file name."""
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    _error_panels(ax, tt, err, sig, unit, "error", style)
    ax[-1].set_xlabel(TIME_LABEL)
    fig.suptitle(f"{title}\n{textwrap.fill(AXES_NOTE, 100)}", fontsize="medium")
    return _save(fig, path)


FIGURES: tuple[Callable[[PlotData, Path], str | None], ...] = (
    measurement_errors, position_error, consistency, velocity_error, horizon_position_error, innovation, crlb, timing,
)  # fmt: skip
"""The report's figures in the order ``report.md`` shows them; each returns its file name, or None when its data is absent."""

_JOB: tuple[PlotData, Path] | None = None
"""What the forked plot workers draw (set in the parent before the fork, inherited)."""


def _draw(k: int) -> str | None:
    return FIGURES[k](*_JOB)


def write_plots(t: _Table, out: Path, metrics: dict, workers: int = PLOT_WORKERS) -> list[str]:
    """Draw every figure of :data:`FIGURES` into ``out``; returns the names of the PNG files written, in order.

    ``workers`` > 1 and a platform that forks: the figures are drawn by that many forked processes (the same
    files as in this process, ``workers = 0``); an exception in one is raised here."""
    global _JOB
    data = plot_data(t, metrics)
    if data is None:
        return []
    if workers < 2 or "fork" not in multiprocessing.get_all_start_methods():
        names = [f(data, out) for f in FIGURES]
    else:
        _JOB = (data, out)
        try:
            with worker_forks(), multiprocessing.get_context("fork").Pool(
                min(workers, len(FIGURES)), initializer=die_with_parent, initargs=(os.getpid(),)
            ) as pool:
                names = pool.map(_draw, range(len(FIGURES)), chunksize=1)
        finally:
            _JOB = None
    return [n for n in names if n is not None]
