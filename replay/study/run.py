"""One sample of a study: simulate it once in memory, replay it for every factor cell, tabulate.

The frames go from the simulator straight to the replay harness (no MCAP: the rows are the same as a
replay of the written file, ``tests/replay/test_study.py``), and the one simulation serves every cell
(method × measurement model) — simulating is the cost a study shares.  Never raises for a failing
sample or run: a failure becomes a run row with ``ok = False`` and its reason.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from opnav.sim.simulator import simulate

from replay.harness import FRAME_COLUMNS, frame_values, run_replay
from replay.montecarlo import StudyOptions, _failed, run_result, study_metrics
from replay.report import compute_metrics
from replay.stages import build_pipeline
from replay.study.spec import FACTORS, StudySpec

RUN_SUMMARY = ("final_error_m", "final_sigma_m", "final_error_frac_range", "final_nees", "mean_nees",
               "center_error_rms_px", "center_error_over_crlb_rms")  # fmt: skip
"""Per-run summary columns (``replay.montecarlo.study_metrics`` per-run entries)."""


@dataclass(frozen=True)
class SampleResult:
    """The tables of one sample: ``frames`` (one row per run and frame), ``runs`` (one per run) and ``timings``
    (one per run: wall and CPU seconds of its replay and its share of the sample's simulation, kept apart so the
    result tables are reproducible bytes)."""

    sample: int
    frames: pa.Table
    runs: pa.Table
    timings: pa.Table


def run_id(sample: int, cell: dict[str, str]) -> str:
    return "/".join([f"s{sample:05d}", *cell.values()])


def _phase_rad(frames) -> dict[int, float]:
    """Sun–body–camera angle per frame index, from the truth position and the Sun direction."""
    return {f.index: float(np.arccos(np.clip(np.dot(f.sun_dir_inertial, f.truth.position_m / np.linalg.norm(f.truth.position_m)), -1, 1)))
            for f in frames}  # fmt: skip


def _draw_value(value):
    return value if isinstance(value, (int, float, str, bool)) else str(value)


def run_sample(spec: StudySpec, sample: int) -> SampleResult:
    """Simulate sample ``sample`` of ``spec`` and replay it with every factor cell."""
    seed = spec.seed + sample
    draws = {f"disp.{k}": _draw_value(v) for k, v in spec.draws(sample).items()}
    frame_cols = _frame_columns(spec)
    runs, timings = [], []
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        info, stream = simulate(spec.scenario(sample))
        frames = list(stream)
        sim_error = ""
    except Exception as exc:  # a sample that cannot be simulated fails its runs, not the study
        frames, sim_error = [], f"simulation failed: {type(exc).__name__}: {exc}"
    sim_s, sim_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    phase = _phase_rad(frames)
    for cell in spec.cells:
        rid = run_id(sample, cell)
        t1, c1 = time.perf_counter(), time.process_time()
        rows = []
        if sim_error:
            result = _failed(sample, seed, sim_error)
        else:
            try:
                pipeline, _ = build_pipeline(info, StudyOptions(**cell))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # damage is counted in the rows
                    replayed = run_replay(info, frames, pipeline)
                rows = list(replayed.rows)
                result = run_result(sample, seed, rows, replayed.counts, compute_metrics(replayed))
            except Exception as exc:
                result = _failed(sample, seed, f"replay failed: {type(exc).__name__}: {exc}")
        entry = study_metrics([result], scenario=spec.name, seed=seed, options=StudyOptions(**cell))["per_run"][0]
        for r in rows:
            for name, value in zip(("run_id", "sample", *cell, *FRAME_COLUMNS, "phase_rad"),
                                   (rid, sample, *cell.values(), *frame_values(r), phase.get(r.index, np.nan))):
                frame_cols[name].append(value)
        counts = {s: sum(r.status == s for r in rows) for s in ("measured", "no_measurement", "gated", "unreadable")}
        runs.append({"run_id": rid, "sample": sample, "seed": seed, **cell, **draws, "ok": result.ok, "reason": result.reason,
                     "frames": len(rows), **counts, **{k: entry.get(k) for k in RUN_SUMMARY}})
        timings.append({"run_id": rid, "sample": sample, "simulate_s": sim_s / len(spec.cells), "replay_s": time.perf_counter() - t1,
                        "simulate_cpu_s": sim_cpu_s / len(spec.cells), "replay_cpu_s": time.process_time() - c1})
    return SampleResult(sample, _frames_table(frame_cols), _table(runs), _table(timings))


def failed_sample(spec: StudySpec, sample: int, reason: str) -> SampleResult:
    """The tables of a sample that did not come back (its worker was lost): one failed run per cell, no frames."""
    draws = {f"disp.{k}": _draw_value(v) for k, v in spec.draws(sample).items()}
    counts = dict.fromkeys(("frames", "measured", "no_measurement", "gated", "unreadable"), 0)
    runs = [{"run_id": run_id(sample, c), "sample": sample, "seed": spec.seed + sample, **c, **draws, "ok": False, "reason": reason,
             **counts, **dict.fromkeys(RUN_SUMMARY)} for c in spec.cells]  # fmt: skip
    timings = [{"run_id": r["run_id"], "sample": sample, **dict.fromkeys(("simulate_s", "replay_s", "simulate_cpu_s", "replay_cpu_s"), 0.0)}
               for r in runs]
    return SampleResult(sample, _frames_table(_frame_columns(spec)), _table(runs), _table(timings))


def _frame_columns(spec: StudySpec) -> dict[str, list]:
    return {c: [] for c in ("run_id", "sample", *(n for n, _ in spec.factors), *FRAME_COLUMNS, "phase_rad")}


def _frames_table(cols: dict[str, list]) -> pa.Table:
    types = {"index": pa.int64(), "t_ns": pa.int64(), "nis_dof": pa.int64(), "sample": pa.int64(), "status": pa.string(),
             "reason": pa.string(), "run_id": pa.string()}  # fmt: skip
    return pa.table({c: pa.array(v, type=types.get(c, pa.string() if c in FACTORS else pa.float64()))
                     for c, v in cols.items()})  # fmt: skip


_RUN_TYPES = {"run_id": pa.string(), "sample": pa.int64(), "seed": pa.int64(), "ok": pa.bool_(), "reason": pa.string(),
              "frames": pa.int64(), "measured": pa.int64(), "no_measurement": pa.int64(), "gated": pa.int64(),
              "unreadable": pa.int64()}  # fmt: skip
_PY_TYPES = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}


def _table(rows: list[dict]) -> pa.Table:
    """Rows with the same keys → a table of fixed column types (factor levels strings, summaries float64, draws by type)."""
    def kind(name: str, value) -> pa.DataType:
        if name in _RUN_TYPES:
            return _RUN_TYPES[name]
        return _PY_TYPES[type(value)] if name.startswith("disp.") else pa.string() if name in FACTORS else pa.float64()
    return pa.table({c: pa.array([r[c] for r in rows], type=kind(c, rows[0][c])) for c in rows[0]})
