"""One sample of a study: simulate it once in memory (or read a given dataset), replay it for every factor cell, tabulate.

The frames go from the simulator straight to the replay harness (no MCAP: the rows are the same as a
replay of the written file, ``tests/replay/test_study.py``), and the one simulation serves every cell
(method × measurement model) — simulating is the cost a study shares.  A given dataset is streamed from
its file once per cell.  Never raises for a failing sample or run: a failure (a simulation that fails,
a file that cannot be read, has changed or has no truth) becomes a run row with ``ok = False`` and its reason.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from opnav.mcap_format import DatasetError, DatasetReader
from opnav.sim.simulator import simulate

from replay.harness import FRAME_COLUMNS, frame_values, run_replay
from replay.montecarlo import StudyOptions, _failed, run_result, study_metrics
from replay.report import compute_metrics
from replay.stages import build_pipeline, calibrate_psf
from replay.study.spec import FACTORS, Dispersion, GivenDataset, StudySpec, file_sha256

RUN_SUMMARY = ("final_error_m", "final_sigma_m", "final_error_frac_range", "final_nees", "mean_nees",
               "center_error_rms_px", "center_error_over_crlb_rms")  # fmt: skip
"""Per-run summary columns (``replay.montecarlo.study_metrics`` per-run entries)."""


@dataclass(frozen=True)
class SampleResult:
    """The tables of one sample: ``frames`` (one row per run and frame), ``runs`` (one per run) and ``timings``
    (one per run: wall and CPU seconds of its replay and its share of the sample's simulation, kept apart so the
    result tables are reproducible bytes)."""

    unit: str
    sample: int
    frames: pa.Table
    runs: pa.Table
    timings: pa.Table


def _draw_value(value):
    return value if isinstance(value, (int, float, str, bool)) else str(value)


def run_unit(spec: StudySpec, unit: str) -> SampleResult:
    """Sample ``unit`` of ``spec`` (:attr:`StudySpec.units`): ``sNNNNN`` simulated, ``dNNNNN`` a given dataset."""
    return (run_sample if unit[0] == "s" else run_given)(spec, int(unit[1:]))


def run_sample(spec: StudySpec, sample: int) -> SampleResult:
    """Simulate sample ``sample`` of ``spec`` and replay it with every factor cell."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        info, stream = simulate(spec.scenario(sample))
        frames = list(stream)
        source, error = (lambda: (info, frames, None)), ""
    except Exception as exc:  # a sample that cannot be simulated fails its runs, not the study
        source, error = None, f"simulation failed: {type(exc).__name__}: {exc}"
    keys = {f"disp.{k}": _draw_value(v) for k, v in spec.draws(sample).items()}
    return _replay_cells(spec, f"s{sample:05d}", sample, spec.seed + sample, {**keys, **_dataset_keys(spec, None, "")},
                         source, error, (time.perf_counter() - t0, time.process_time() - c0))  # fmt: skip


def run_given(spec: StudySpec, index: int) -> SampleResult:
    """Read given dataset ``index`` of ``spec`` (checking its bytes are those hashed when the study was loaded) and
    replay it with every factor cell; an unreadable or changed file fails its runs."""
    given = spec.datasets[index]
    t0, c0 = time.perf_counter(), time.process_time()
    source, error, seed, sha = None, given.error, -1, given.sha256
    if not error:
        try:
            sha = file_sha256(given.path)
            if sha != given.sha256:
                error = f"{given.label}: changed since the study was loaded (sha256 {given.sha256[:12]}… → {sha[:12]}…)"
            else:
                reader = DatasetReader(given.path)
                seed = reader.info.seed
                source = lambda: (reader.info, reader, lambda: reader.skipped)  # noqa: E731
        except (OSError, DatasetError) as exc:
            error = f"{given.label}: dataset unreadable: {exc.strerror if isinstance(exc, OSError) and exc.strerror else exc}"
    keys = {f"disp.{d.key}": None for d in spec.dispersions}
    return _replay_cells(spec, f"d{index:05d}", index, seed, {**keys, **_dataset_keys(spec, given, sha)}, source, error,
                         (time.perf_counter() - t0, time.process_time() - c0), need_truth=True)  # fmt: skip


def _dataset_keys(spec: StudySpec, given: GivenDataset | None, sha: str) -> dict[str, str]:
    """The ``dataset`` / ``dataset_sha256`` columns (only in a study with given datasets; empty for a simulated sample)."""
    if not spec.datasets:
        return {}
    return {"dataset": given.label if given else "", "dataset_sha256": sha if given else ""}


def _replay_cells(spec: StudySpec, unit: str, sample: int, seed: int, keys: dict, source, error: str,
                  shared: tuple[float, float], *, need_truth: bool = False) -> SampleResult:
    """Replay ``source()`` → (info, frames, skipped) with every cell; ``error`` (no source): every run fails with it.
    ``shared``: wall and CPU seconds spent before the cells (simulating or opening), split evenly over them."""
    frame_cols = _frame_columns(spec)
    runs, timings = [], []
    extra = {"dataset": keys["dataset"]} if spec.datasets else {}
    for cell in spec.cells:
        rid = "/".join([unit, *cell.values()])
        t1, c1 = time.perf_counter(), time.process_time()
        rows, phase = [], {}
        if error:
            result = _failed(sample, seed, error)
        else:
            try:
                info, frames, skipped = source()
                options = StudyOptions(**cell)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # damage is counted in the rows
                    # the sequence PSF from the first frames, as opnav replay (a re-iterable list or reader)
                    pipeline, _ = build_pipeline(info, options, psf=calibrate_psf(iter(frames), info, options))
                    replayed = run_replay(info, _tap_phase(frames, phase), pipeline, skipped=skipped)
                rows = list(replayed.rows)
                if need_truth and not phase:
                    result, rows = _failed(sample, seed, f"{keys['dataset']}: no frame has truth (a study scores against it)"), []
                else:
                    result = run_result(sample, seed, rows, replayed.counts, compute_metrics(replayed))
            except Exception as exc:
                result, rows = _failed(sample, seed, f"replay failed: {type(exc).__name__}: {exc}"), []
        entry = study_metrics([result], scenario=spec.name, seed=seed, options=StudyOptions(**cell))["per_run"][0]
        for r in rows:
            for name, value in zip(("run_id", "sample", *extra, *cell, *FRAME_COLUMNS, "phase_rad"),
                                   (rid, sample, *extra.values(), *cell.values(), *frame_values(r), phase.get(r.index, np.nan))):
                frame_cols[name].append(value)
        counts = {s: sum(r.status == s for r in rows) for s in ("measured", "no_measurement", "gated", "unreadable")}
        runs.append({"run_id": rid, "sample": sample, "seed": seed, **cell, **keys, "ok": result.ok, "reason": result.reason,
                     "frames": len(rows), **counts, **{k: entry.get(k) for k in RUN_SUMMARY}})
        timings.append({"run_id": rid, "sample": sample, "simulate_s": shared[0] / len(spec.cells), "replay_s": time.perf_counter() - t1,
                        "simulate_cpu_s": shared[1] / len(spec.cells), "replay_cpu_s": time.process_time() - c1})
    return SampleResult(unit, sample, _frames_table(frame_cols), _table(runs, spec), _table(timings, spec))


def _tap_phase(frames, phase: dict[int, float]):
    """``frames`` unchanged, recording each one's Sun–body–camera angle (from its truth, when it has one) in ``phase``."""
    for f in frames:
        if f.truth is not None:
            p = f.truth.position_m / np.linalg.norm(f.truth.position_m)
            phase[f.index] = float(np.arccos(np.clip(np.dot(f.sun_dir_inertial, p), -1, 1)))
        yield f


def failed_unit(spec: StudySpec, unit: str, reason: str) -> SampleResult:
    """The tables of a sample that did not come back (its worker was lost): one failed run per cell, no frames."""
    index = int(unit[1:])
    if unit[0] == "s":
        keys, seed = {f"disp.{k}": _draw_value(v) for k, v in spec.draws(index).items()}, spec.seed + index
        keys |= _dataset_keys(spec, None, "")
    else:
        given = spec.datasets[index]
        keys, seed = {f"disp.{d.key}": None for d in spec.dispersions} | _dataset_keys(spec, given, given.sha256), -1
    counts = dict.fromkeys(("frames", "measured", "no_measurement", "gated", "unreadable"), 0)
    runs = [{"run_id": "/".join([unit, *c.values()]), "sample": index, "seed": seed, **c, **keys, "ok": False, "reason": reason,
             **counts, **dict.fromkeys(RUN_SUMMARY)} for c in spec.cells]  # fmt: skip
    timings = [{"run_id": r["run_id"], "sample": index, **dict.fromkeys(("simulate_s", "replay_s", "simulate_cpu_s", "replay_cpu_s"), 0.0)}
               for r in runs]
    return SampleResult(unit, index, _frames_table(_frame_columns(spec)), _table(runs, spec), _table(timings, spec))


def _frame_columns(spec: StudySpec) -> dict[str, list]:
    extra = ("dataset",) if spec.datasets else ()
    return {c: [] for c in ("run_id", "sample", *extra, *(n for n, _ in spec.factors), *FRAME_COLUMNS, "phase_rad")}


def _frames_table(cols: dict[str, list]) -> pa.Table:
    types = {"index": pa.int64(), "t_ns": pa.int64(), "nis_dof": pa.int64(), "sample": pa.int64(), "status": pa.string(),
             "reason": pa.string(), "run_id": pa.string(), "dataset": pa.string()}  # fmt: skip
    return pa.table({c: pa.array(v, type=types.get(c, pa.string() if c in FACTORS else pa.float64()))
                     for c, v in cols.items()})  # fmt: skip


_RUN_TYPES = {"run_id": pa.string(), "sample": pa.int64(), "seed": pa.int64(), "ok": pa.bool_(), "reason": pa.string(),
              "frames": pa.int64(), "measured": pa.int64(), "no_measurement": pa.int64(), "gated": pa.int64(),
              "unreadable": pa.int64(), "dataset": pa.string(), "dataset_sha256": pa.string()}  # fmt: skip
_PY_TYPES = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}


def _disp_type(d: Dispersion) -> pa.DataType:
    return pa.float64() if d.kind != "choice" else _PY_TYPES[type(_draw_value(d.args[0]))]


def _table(rows: list[dict], spec: StudySpec) -> pa.Table:
    """Rows with the same keys → a table of fixed column types (factor levels strings, summaries float64, draws by
    distribution: a given dataset's draws are nulls of the simulated samples' type)."""
    disp = {f"disp.{d.key}": _disp_type(d) for d in spec.dispersions}

    def kind(name: str) -> pa.DataType:
        if name in _RUN_TYPES:
            return _RUN_TYPES[name]
        return disp[name] if name in disp else pa.string() if name in FACTORS else pa.float64()

    return pa.table({c: pa.array([r[c] for r in rows], type=kind(c)) for c in rows[0]})
