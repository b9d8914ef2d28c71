"""``opnav montecarlo SCENARIO.toml --runs N [--seed S] [--workers W] [--method M] [--measurement K] --out DIR``.

Runs a Monte Carlo navigation study (``replay.montecarlo``): N simulations of the scenario with
seeds S, S + 1, … (default S = the scenario's seed), each replayed through extraction →
measurement → EKF without a Rerun recording, in W worker processes (default 2).  Writes
``DIR/runs/run_XXX.mcap`` (+ ``run_XXX/frames.csv``), ``DIR/metrics.json``, ``DIR/montecarlo.md``
and the plots ``errors.png`` and ``nees.png``.

Exit status: 0 when at least one run produced a filter estimate, 1 when none did, 2 for bad
arguments or a scenario that does not load.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from tqdm import tqdm

from opnav.limb import METHODS
from opnav.measure.pipeline import PROFILE_FIT_DEFAULT
from opnav.sim.scenario import ScenarioError, load_scenario

from replay.montecarlo import RunResult, StudyOptions, run_study, write_study
from replay.stages import MODEL_KINDS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file (see datasets/*.toml)")
    parser.add_argument("--runs", type=int, required=True, help="number of Monte Carlo runs")
    parser.add_argument("--seed", type=int, default=None, help="seed of run 0; run i uses seed + i (default: the scenario's seed)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 runs in this process)")
    parser.add_argument("--method", default="du", help=f"limb extraction method ({', '.join(METHODS)}; default du)")
    parser.add_argument("--measurement", choices=tuple(MODEL_KINDS), default="horizon", help="EKF measurement model (default horizon)")
    parser.add_argument("--no-photometric", dest="photometric", action="store_false",
                        help="no photometric limb-offset correction (it is on by default)")
    parser.add_argument("--profile-fit", action=argparse.BooleanOptionalAction, default=PROFILE_FIT_DEFAULT,
                        help="place the limb by the limb-profile fit (opnav.limb.profile_fit; as opnav replay)")
    parser.add_argument("--keep-datasets", action="store_true",
                        help="keep each run's simulated MCAP under OUT/runs/ (deleted after its replay by default)")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _fail(message: str) -> int:
    print(f"opnav montecarlo: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    if args.method not in METHODS:
        return _fail(f"--method {args.method!r} is not available; choose one of {', '.join(METHODS)}")
    try:
        scenario = load_scenario(args.scenario)
    except (OSError, ScenarioError) as exc:
        return _fail(str(exc))
    seed = scenario.seed if args.seed is None else args.seed
    options = StudyOptions(method=args.method, measurement=args.measurement, photometric=args.photometric,
                           profile_fit=args.profile_fit, keep_datasets=args.keep_datasets)
    bar = tqdm(total=args.runs, unit="run", file=sys.stderr, desc=scenario.name, disable=args.no_progress)
    failed = []

    def progress(r: RunResult) -> None:
        if not r.ok:
            failed.append(r.run)
        bar.update(1)
        bar.set_postfix({"failed": len(failed)}, refresh=False)

    t0 = time.perf_counter()
    try:
        runs = run_study(args.scenario, runs=args.runs, seed=seed, options=options, out_dir=args.out, workers=args.workers, progress=progress)
    except ValueError as exc:
        return _fail(str(exc))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    command = shlex.join(["opnav", "montecarlo", str(args.scenario), "--runs", str(args.runs), "--seed", str(seed), "--workers",
                          str(args.workers), "--method", args.method, "--measurement", args.measurement, "--out", str(args.out)])
    metrics = write_study(runs, args.out, scenario=scenario.name, seed=seed, options=options, command=command, wall_s=wall)
    for r in runs:
        if not r.ok:
            print(f"run {r.run} (seed {r.seed}) failed: {r.reason}", file=sys.stderr)
    e = metrics["ensemble"]
    print(f"{metrics['runs']['ok']} of {metrics['runs']['total']} runs ok in {wall:.1f} s")
    if e is not None:
        n = e["nees"]
        print(f"time-wise average NEES: mean {n['mean_over_steps']:.3f} (95 % bounds {n['lower95']:.3f}–{n['upper95']:.3f}), "
              f"{n['fraction_of_steps_inside95']:.0%} of frames inside")
    print(f"report: {Path(args.out) / 'montecarlo.md'}  metrics: {Path(args.out) / 'metrics.json'}")
    return 0 if metrics["runs"]["ok"] else 1
