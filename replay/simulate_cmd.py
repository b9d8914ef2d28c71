"""``opnav simulate SCENARIO.toml -o OUT.mcap [--frames N] [--seed S]``: render a scenario into a dataset.

The file is written atomically (``opnav.mcap_format.write_dataset``: temporary file, then
rename), so a failure leaves nothing at the output path.  Exit codes: 0 success, 2 bad scenario
or output path (the message names the file, key and value, or the frame).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from opnav.mcap_format import write_dataset
from opnav.sim.scenario import ScenarioError, load_scenario, with_overrides
from opnav.sim.simulator import SimulationError, simulate

SIMULATE_WORKERS = 2
"""``--workers`` default: the frames of a 2-core machine rendered two at a time (``opnav.sim.simulator.simulate``)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file (see datasets/*.toml)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output MCAP file")
    parser.add_argument("--frames", type=int, default=None, help="number of frames (overrides time.n_frames)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (overrides the scenario's seed)")
    parser.add_argument("--no-progress", action="store_true", help="do not draw the progress bar")
    parser.add_argument("--workers", type=int, default=SIMULATE_WORKERS,
                        help=f"processes that render frames (the same bytes for any number; default {SIMULATE_WORKERS})")


def _fail(message: str) -> int:
    print(f"opnav simulate: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    try:
        scenario = with_overrides(load_scenario(args.scenario), n_frames=args.frames, seed=args.seed)
        if args.workers < 0:
            return _fail(f"--workers must be >= 0, got {args.workers}")
        info, frames = simulate(scenario, workers=args.workers)
    except (ScenarioError, SimulationError) as exc:
        return _fail(str(exc))
    out = Path(args.output)
    if not out.parent.is_dir():
        return _fail(f"output directory {str(out.parent)!r} does not exist")
    n = scenario.time.n_frames
    start = time.perf_counter()
    bar = tqdm(frames, total=n, unit="frame", file=sys.stderr, desc=scenario.name, disable=args.no_progress)
    try:
        written = write_dataset(out, info, bar)
    except (SimulationError, ValueError) as exc:
        return _fail(f"{args.scenario}: simulation failed, no file written: {exc}")
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    print(f"wrote {written} frames to {out} in {elapsed:.1f} s ({written / elapsed:.2f} frames/s)", file=sys.stderr)
    return 0
