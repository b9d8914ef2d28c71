"""``opnav demo``: the main job.

Simulates ``datasets/default.toml`` to ``out/default.mcap`` (once; reused when present), replays it
through extraction → measurement → EKF into ``out/default.rrd`` and ``out/report/``, prints a short
summary table and how to open the recording.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from opnav.mcap_format import write_dataset
from opnav.sim.scenario import load_scenario
from opnav.sim.simulator import simulate
from replay.replay_cmd import ReplayOptions, replay_dataset, summary_table
from replay.simulate_cmd import SIMULATE_WORKERS

REPO = Path(__file__).resolve().parent.parent


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, default=REPO / "datasets" / "default.toml", help="scenario file (default datasets/default.toml)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory (default out/)")
    parser.add_argument("--resimulate", action="store_true", help="simulate again even if the dataset exists")
    parser.add_argument("--measurement", choices=("los-diameter", "pixel", "horizon"), default="horizon", help="EKF measurement model")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dataset = out / (Path(args.scenario).stem + ".mcap")
    if args.resimulate or not dataset.exists():
        try:
            scenario = load_scenario(args.scenario)
        except (OSError, ValueError) as exc:
            print(f"opnav demo: error: {exc}", file=sys.stderr)
            return 2
        info, frames = simulate(scenario, workers=SIMULATE_WORKERS)
        n = write_dataset(dataset, info, frames)
        print(f"simulated {n} frames of {args.scenario} into {dataset} ({time.perf_counter() - t0:.1f} s)")
    else:
        print(f"using existing {dataset} (pass --resimulate to rebuild it)")
    outcome = replay_dataset(
        dataset,
        ReplayOptions(measurement=args.measurement),
        rrd=out / (dataset.stem + ".rrd"),
        report_dir=out / "report",
        progress=not args.no_progress,
    )
    if outcome.error:
        print(f"opnav demo: error: {outcome.error}", file=sys.stderr)
        return 1
    print()
    print(summary_table(outcome.metrics))
    print()
    print(f"report:    {outcome.report_dir / 'report.md'} (metrics.json, frames.csv, PNG plots)")
    print(f"recording: {outcome.recording}")
    print(f"open it with:  rerun {outcome.recording}")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0 if outcome.result.usable else 1
