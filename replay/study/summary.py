"""A study's ``summary.md`` and plots from its Parquet tables: comparisons per factor cell and per factor level.

Per cell (method × measurement model) the ensemble statistics are ``replay.montecarlo``'s (time-wise
average NEES against its χ²(3M)/M band with a verdict, runs inside ±3σ); errors are given with 95 %
confidence intervals over runs (percentile bootstrap that resamples whole runs, fixed seed: the same
tables give the same bytes).  Error against range and phase: the frames are binned by true range and by
phase angle (quantile bins over the whole study), and in each bin the RMS over that cell's frames of the
centre error (px) and of the filter's ‖position error‖ / range is given with its interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
from scipy.stats import bootstrap  # noqa: E402

from replay.montecarlo import RunResult, StudyOptions, ensemble, study_metrics  # noqa: E402
from replay.report import add_verdicts, verdict  # noqa: E402
from replay.study.engine import atomic_write  # noqa: E402
from replay.study.spec import StudySpec  # noqa: E402

N_BINS = 4
N_RESAMPLES = 1000


def _columns(table: pa.Table) -> dict[str, np.ndarray]:
    return {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}


def rms_ci(sum_sq: np.ndarray, count: np.ndarray) -> tuple[float, float, float]:
    """RMS pooled over runs (Σ sum_sq / Σ count) and its 95 % percentile-bootstrap interval resampling runs
    (NaN bounds with fewer than two runs)."""
    keep = count > 0
    ss, n = sum_sq[keep].astype(float), count[keep].astype(float)
    if n.size == 0:
        return math.nan, math.nan, math.nan
    value = math.sqrt(ss.sum() / n.sum())
    if n.size < 2 or np.all(ss / n == ss[0] / n[0]):
        return value, math.nan, math.nan
    ci = bootstrap((ss, n), lambda a, b, axis=-1: np.sqrt(a.sum(axis=axis) / b.sum(axis=axis)), paired=True, vectorized=True,
                   n_resamples=N_RESAMPLES, method="percentile", rng=np.random.default_rng(0)).confidence_interval  # fmt: skip
    return value, float(ci.low), float(ci.high)


def _fmt_ci(v: tuple[float, float, float], spec: str = ".3g") -> str:
    if not math.isfinite(v[0]):
        return "n/a"
    return f"{v[0]:{spec}}" + (f" [{v[1]:{spec}}, {v[2]:{spec}}]" if math.isfinite(v[1]) else "")


def _index_runs(frames: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each run id's frame rows (in table order, i.e. time order within a run)."""
    ids, codes = np.unique(frames["run_id"].astype(str), return_inverse=True)
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(ids.size + 1))
    return {rid: order[bounds[i] : bounds[i + 1]] for i, rid in enumerate(ids)}


def run_results(frames: dict[str, np.ndarray], runs: dict[str, np.ndarray], ids: Sequence[str],
                rows: dict[str, np.ndarray] | None = None) -> list[RunResult]:
    """``replay.montecarlo.RunResult`` of the runs ``ids`` from the study's tables (for its ensemble statistics);
    ``rows``: :func:`_index_runs` of ``frames`` if already computed."""
    rows = _index_runs(frames) if rows is None else rows
    where = {str(rid): j for j, rid in enumerate(runs["run_id"])}
    out = []
    for rid in ids:
        j = where[rid]
        f = {c: v[rows.get(rid, np.empty(0, dtype=np.int64))] for c, v in frames.items()}
        stack = lambda *names: np.column_stack([f[n] for n in names]).astype(float).reshape(-1, len(names))  # noqa: E731
        out.append(RunResult(int(runs["sample"][j]), int(runs["seed"][j]), bool(runs["ok"][j]), str(runs["reason"][j] or ""),
                             f["index"].astype(np.int64), stack("err_along_m", "err_cross1_m", "err_cross2_m"),
                             stack("sigma_along_m", "sigma_cross1_m", "sigma_cross2_m"), f["nees"].astype(float),
                             f["range_true_m"].astype(float),
                             stack("center_u_px", "center_v_px") - stack("true_u_px", "true_v_px"),
                             f["center_crlb_px"].astype(float), None))  # fmt: skip
    return out


def _per_run_sq(rows: dict[str, np.ndarray], ids: Sequence[str], values: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per run: Σ value² and count over its frames in ``mask`` with a finite value."""
    ok = mask & np.isfinite(values)
    empty = np.empty(0, dtype=np.int64)
    picked = [(k := rows.get(r, empty))[ok[k]] for r in ids]
    return np.array([np.sum(values[k] ** 2) for k in picked]), np.array([k.size for k in picked])


def _quantities(frames: dict) -> dict[str, np.ndarray]:
    centre = np.hypot(frames["center_u_px"] - frames["true_u_px"], frames["center_v_px"] - frames["true_v_px"])
    pos = np.sqrt(frames["pos_err_x_m"] ** 2 + frames["pos_err_y_m"] ** 2 + frames["pos_err_z_m"] ** 2) / frames["range_true_m"]
    return {"centre error, px": centre, "‖position error‖ / range": pos}


def _edges(values: np.ndarray) -> np.ndarray:
    v = values[np.isfinite(values)]
    return np.unique(np.quantile(v, np.linspace(0, 1, N_BINS + 1))) if v.size else np.array([0.0, 1.0])


def write_summary(spec: StudySpec, tables: dict[str, pa.Table], out_dir: str | Path, *, command: str = "",
                  wall_s: float | None = None) -> str:
    """Write ``summary.md`` and the plots into ``out_dir``; return the markdown."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frames, runs = _columns(tables["frames"]), _columns(tables["runs"])
    names = [n for n, _ in spec.factors]
    cells = spec.cells
    cell_ids = [[str(r) for r, *lv in zip(runs["run_id"], *(runs[n] for n in names)) if dict(zip(names, lv)) == c] for c in cells]
    label = lambda c: " / ".join(c.values())  # noqa: E731
    quantities = _quantities(frames)
    rows = _index_runs(frames)
    n_ok = int(np.sum(runs["ok"]))
    lines = [f"# Study — {spec.name}", ""]
    if command:
        lines += ["```bash", command, "```", ""]
    sources = [f"base scenario `{Path(spec.scenario_path).name}`, {spec.runs} samples (seeds {spec.seed}…{spec.seed + spec.runs - 1})"] if spec.scenario_path else []
    sources += [f"{len(spec.datasets)} given datasets (" + ", ".join(f"`{d.label}`" for d in spec.datasets) + ")"] if spec.datasets else []
    head = " + ".join(sources)
    lines += [f"{head[0].upper()}{head[1:]} × {len(cells)} cells ({' × '.join(names)}) = {len(runs['run_id'])} runs, {n_ok} with a filter estimate."]  # fmt: skip
    if spec.overrides:
        lines += ["", "Overrides: " + ", ".join(f"`{k} = {v}`" for k, v in spec.overrides) + "."]
    if spec.dispersions:
        lines += ["", "Dispersions: " + ", ".join(f"`{d.key}` {d.kind} {list(d.args)}" for d in spec.dispersions) + "."]
    if wall_s is not None:
        lines += ["", f"Wall time {wall_s:.1f} s for the runs done in this invocation."]
    lines += ["", "## Per cell", "",
              "| " + " | ".join(names) + " | runs ok | final ‖e‖/range RMS [95 % CI] | centre error RMS, px [95 % CI] | "
              "time-wise avg NEES, mean over frames | last frame NEES (95 % band) | runs inside ±3σ (last frame) |",
              "|" + "---|" * (len(names) + 6)]  # fmt: skip
    ens_by_cell = []
    for c, ids in zip(cells, cell_ids):
        rr = run_results(frames, runs, ids, rows)
        ens_by_cell.append(ensemble(rr))
        ok = [r for r in rr if r.ok]
        final = np.array([np.linalg.norm(r.error_rtn_m[np.flatnonzero(np.isfinite(r.nees))[-1]]) /
                          r.range_m[np.flatnonzero(np.isfinite(r.nees))[-1]] for r in ok])  # fmt: skip
        fin = rms_ci(final**2, np.ones(final.size)) if ok else (math.nan,) * 3
        cen = rms_ci(*_per_run_sq(rows, ids, quantities["centre error, px"], np.ones(len(frames["run_id"]), bool)))
        e = study_metrics(rr, scenario=spec.name, seed=spec.seed, options=StudyOptions(**c))["ensemble"]
        if e is None:
            nees_txt, last_txt, inside = "n/a", "n/a", "n/a"
        else:
            n = add_verdicts(e["nees"])
            nees_txt = f"{n['mean_over_steps']:.3g}"
            last_txt = f"{n['final']:.3g} ({n['lower95']:.3g}–{n['upper95']:.3g}): {verdict(n)}"
            inside = f"{e['final']['fraction_inside_3sigma']['all']:.0%}"
        cols = (*c.values(), f"{len(ok)}/{len(ids)}", _fmt_ci(fin), _fmt_ci(cen), nees_txt, last_txt, inside)
        lines.append("| " + " | ".join(cols) + " |")
    all_mask = np.ones(len(frames["run_id"]), bool)
    for name, levels in spec.factors:
        if len(levels) < 2:
            continue
        lines += ["", f"## By {name} (over all other factors)", "",
                  f"| {name} | runs | centre error RMS, px [95 % CI] | ‖position error‖/range RMS over frames [95 % CI] |",
                  "|---|---|---|---|"]  # fmt: skip
        for level in levels:
            ids = [str(r) for r, lv in zip(runs["run_id"], runs[name]) if lv == level]
            vals = [_fmt_ci(rms_ci(*_per_run_sq(rows, ids, q, all_mask))) for q in quantities.values()]
            lines.append(f"| {level} | {len(ids)} | {vals[0]} | {vals[1]} |")
    plots = []
    for axis, col, scale, unit in (("range", "range_true_m", 1e-6, "10³ km"), ("phase", "phase_rad", 180 / math.pi, "°")):
        edges = _edges(frames[col])
        bins = list(zip(edges[:-1], edges[1:]))
        fig, axs = plt.subplots(1, len(quantities), figsize=(11, 4))
        for qi, (qname, q) in enumerate(quantities.items()):
            heads = " | ".join(f"{lo * scale:.4g}–{hi * scale:.4g} {unit}" for lo, hi in bins)
            lines += ["", f"## {qname} against {axis}", "", f"| cell | {heads} |", "|---|" + "---|" * len(bins)]
            for c, ids in zip(cells, cell_ids):
                vals = []
                for b, (lo, hi) in enumerate(bins):
                    m = (frames[col] >= lo) & ((frames[col] <= hi) if b == len(bins) - 1 else (frames[col] < hi))
                    vals.append(rms_ci(*_per_run_sq(rows, ids, q, m)))
                lines.append(f"| {label(c)} | " + " | ".join(_fmt_ci(v) for v in vals) + " |")
                mid = np.array([(lo + hi) / 2 * scale for lo, hi in bins])
                v = np.array(vals)
                axs[qi].errorbar(mid, v[:, 0], yerr=np.abs(v[:, 1:].T - v[:, 0]), fmt="o-", capsize=3, label=label(c))
            axs[qi].set_xlabel(f"{axis}, {unit}")
            axs[qi].set_ylabel(f"RMS {qname}")
            axs[qi].set_yscale("log")
        axs[0].legend(fontsize=8)
        fig.tight_layout()
        atomic_write(out / f"error_vs_{axis}.png", lambda p: fig.savefig(p, dpi=80, format="png"))
        plt.close(fig)
        plots.append(f"error_vs_{axis}.png")
    fig, ax = plt.subplots(figsize=(9, 4))
    for c, ens in zip(cells, ens_by_cell):
        if ens.index.size:
            line, = ax.semilogy(ens.index, ens.mean_nees, ".-", label=label(c))
            ax.fill_between(ens.index, ens.lower95, ens.upper95, color=line.get_color(), alpha=0.12, step="mid")
    ax.axhline(3.0, color="k", lw=0.8)
    ax.set_xlabel("frame")
    ax.set_ylabel("time-wise average NEES (3 dof)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write(out / "nees.png", lambda p: fig.savefig(p, dpi=80, format="png"))
    plt.close(fig)
    plots.append("nees.png")
    failed = [(str(r), str(why)) for r, ok, why in zip(runs["run_id"], runs["ok"], runs["reason"]) if not ok]
    if failed:
        lines += ["", "## Failed runs", "", "| run | reason |", "|---|---|"] + [f"| {r} | {why.replace('|', '/')} |" for r, why in failed]
    lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    text = "\n".join(lines)
    atomic_write(out / "summary.md", lambda p: p.write_text(text))
    return text
