"""``opnav study STUDY.toml --out DIR [--runs N] [--workers N] [--scheduler tcp://HOST:PORT]``.

Runs an accuracy study (``replay.study``): the study file's samples of a dispersed scenario, each
simulated once in memory, and its given datasets (``study.datasets``), each read from its file, replayed for every factor cell (method × measurement model), on W local
worker processes (default 2) or on the Dask cluster at ``--scheduler``.  Writes ``DIR/frames.parquet``,
``DIR/runs.parquet``, ``DIR/timings.parquet``, ``DIR/summary.md`` and its plots (with ``--record-worst K``
also Rerun recordings of the K worst runs, ``DIR/worst/``); ``DIR/manifest.json``
and ``DIR/parts/`` make it resumable (running it again runs only the samples not yet done).

Exit status: 0 when at least one run produced a filter estimate, 1 when none did, 2 for bad arguments,
a study file that does not load or an output directory holding another study.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from tqdm import tqdm

from opnav.sim.scenario import ScenarioError

from replay.study.engine import run_study
from replay.study.run import SampleResult
from replay.study.spec import load_study
from replay.study.summary import write_summary
from replay.study.worst import record_worst


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", type=Path, help="study TOML file (see datasets/studies/)")
    parser.add_argument("--out", type=Path, required=True, help="output directory (re-use it to resume)")
    parser.add_argument("--runs", type=int, default=None, help="number of samples (default: the study file's runs)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2; 1 runs in this process)")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT (instead of local workers)")
    parser.add_argument("--record-worst", type=int, default=0, metavar="K",
                        help="Rerun recordings of the K runs with the largest final error under OUT/worst/ (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _fail(message: str) -> int:
    print(f"opnav study: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    try:
        spec = load_study(args.study)
        if args.runs is not None:
            spec = spec.with_runs(args.runs)
    except (OSError, ScenarioError) as exc:
        return _fail(str(exc))
    bar = tqdm(total=len(spec.units), unit="sample", file=sys.stderr, desc=spec.name, disable=args.no_progress)

    def progress(r: SampleResult) -> None:
        bar.update(1)

    t0 = time.perf_counter()
    try:
        tables = run_study(spec, args.out, workers=args.workers, scheduler=args.scheduler, progress=progress,
                           notify=lambda message: print(f"opnav study: {message}", file=sys.stderr))
    except ScenarioError as exc:
        return _fail(str(exc))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    command = shlex.join(["opnav", "study", str(args.study), "--out", str(args.out), *(["--runs", str(spec.runs)] if spec.scenario_path else []),
                          *(["--scheduler", args.scheduler] if args.scheduler else ["--workers", str(args.workers)])])
    write_summary(spec, tables, args.out, command=command, wall_s=wall)
    for rrd in record_worst(spec, tables["runs"], args.out, args.record_worst):
        print(f"recording of a worst run: {rrd}")
    runs = tables["runs"]
    ok = sum(runs["ok"].to_pylist())
    for rid, good, reason in zip(runs["run_id"].to_pylist(), runs["ok"].to_pylist(), runs["reason"].to_pylist()):
        if not good:
            print(f"run {rid} failed: {reason}", file=sys.stderr)
    print(f"{ok} of {runs.num_rows} runs ok ({spec.runs} simulated samples, {len(spec.datasets)} given datasets) in {wall:.1f} s")
    print(f"summary: {Path(args.out) / 'summary.md'}  tables: {Path(args.out) / 'frames.parquet'}, {Path(args.out) / 'runs.parquet'}")
    return 0 if ok else 1
