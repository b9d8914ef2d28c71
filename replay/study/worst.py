"""Rerun recordings of a study's K worst runs (largest final ‖error‖ / range), for a look in the viewer.

Each is re-simulated from its sample (the same bytes: the scenario and seed are the study's), written to a
temporary MCAP beside the recording (a given dataset's run: its file as it is) and replayed by ``opnav replay``'s :func:`replay.replay_cmd.replay_dataset`
with the run's method and measurement model, into ``DIR/worst/<run>.rrd`` and ``DIR/worst/<run>_report/``.
The recording is written under a temporary name and renamed when complete; one that exists already is kept
(a resumed study does not redo it).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pyarrow as pa

from opnav.mcap_format import write_dataset
from opnav.sim.simulator import simulate

from replay.harness import Workers
from replay.replay_cmd import ReplayOptions, replay_dataset
from replay.study.spec import StudySpec


def worst_runs(runs: pa.Table, k: int) -> list[dict]:
    """The ``k`` runs with a filter estimate and the largest final ‖error‖ / range, worst first."""
    ok = [r for r in runs.to_pylist() if r["ok"] and r["final_error_frac_range"] is not None
          and math.isfinite(r["final_error_frac_range"])]  # fmt: skip
    return sorted(ok, key=lambda r: (-r["final_error_frac_range"], r["run_id"]))[:k]


def record_worst(spec: StudySpec, runs: pa.Table, out_dir: str | Path, k: int) -> list[Path]:
    """Record the ``k`` worst runs under ``out_dir/worst``; return the recordings' paths."""
    folder = Path(out_dir) / "worst"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in worst_runs(runs, k):
        name = r["run_id"].replace("/", "_")
        rrd = folder / f"{name}.rrd"
        if not rrd.exists():
            given = r["run_id"][0] == "d"
            dataset = Path(spec.datasets[r["sample"]].path) if given else folder / f"{name}.mcap"
            partial = folder / f".{name}.rrd.tmp"
            try:
                if not given:
                    write_dataset(dataset, *simulate(spec.scenario(r["sample"])))
                replay_dataset(dataset, ReplayOptions(method=r["method"], measurement=r["measurement"]), rrd=partial,
                               report_dir=folder / f"{name}_report", progress=False, workers=Workers())
                os.replace(partial, rrd)
            finally:
                if not given:
                    dataset.unlink(missing_ok=True)
                partial.unlink(missing_ok=True)
        paths.append(rrd)
    return paths
