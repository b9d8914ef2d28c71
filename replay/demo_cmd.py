"""``opnav demo``: the main job.

Simulates ``datasets/default.toml`` to ``out/default.mcap`` (once; reused when present), replays it
through extraction → measurement → EKF into ``out/default.rrd`` and ``out/report/``, prints a short
summary table and how to open the recording.

While the render processes draw the frames, a thread of this process gets the replay ready: it imports the
replay's modules (rerun, matplotlib, the filter: ≈ 2 s of start-up) and runs the extraction once on the first
frame, which builds its tables (≈ 1 s) before the replay's workers are forked.  The replay itself then reads
the written file as ``opnav replay`` does, so the dataset, recording and report are those of ``opnav simulate``
followed by ``opnav replay`` (tested).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from opnav.frame import DatasetInfo, Frame
from opnav.mcap_format import write_dataset
from opnav.sim.scenario import load_scenario
from opnav.sim.simulator import simulate
from replay.simulate_cmd import SIMULATE_WORKERS

REPO = Path(__file__).resolve().parent.parent
REPLAY_MODULES = ("replay.replay_cmd", "replay.rerun_log", "replay.report_plots")
"""What the replay imports (``replay_cmd`` itself imports rerun and matplotlib only when they are needed)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=Path, default=REPO / "datasets" / "default.toml", help="scenario file (default datasets/default.toml)")
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory (default out/)")
    parser.add_argument("--resimulate", action="store_true", help="simulate again even if the dataset exists")
    parser.add_argument("--measurement", choices=("los-diameter", "pixel", "horizon"), default="horizon", help="EKF measurement model")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


class Preparation:
    """The replay's imports and extraction tables, made in a thread while the simulation renders.

    :meth:`start` takes the first simulated frame; :meth:`wait` joins the thread and raises what it raised.
    Its outputs are only warm module and table caches: nothing it computes reaches the replay's results.
    """

    def __init__(self, info: DatasetInfo, measurement: str) -> None:
        self.info, self.measurement = info, measurement
        self.error: BaseException | None = None
        self.thread: threading.Thread | None = None

    def start(self, frame: Frame) -> None:
        self.thread = threading.Thread(target=self._run, args=(frame,), name="demo-prepare", daemon=True)
        self.thread.start()

    def _run(self, frame: Frame) -> None:
        try:
            for name in REPLAY_MODULES:
                importlib.import_module(name)
            from replay.harness import analyse
            from replay.replay_cmd import ReplayOptions
            from replay.stages import build_pipeline

            analyse(build_pipeline(self.info, ReplayOptions(measurement=self.measurement))[0], frame)
        except BaseException as exc:  # noqa: BLE001 (re-raised in the main thread by wait())
            self.error = exc

    def wait(self) -> None:
        if self.thread is not None:
            self.thread.join()
        if self.error is not None:
            raise self.error

    def passing(self, frames: Iterator[Frame]) -> Iterator[Frame]:
        """``frames`` unchanged, the first one also handed to :meth:`start`."""
        for i, frame in enumerate(frames):
            if i == 0:
                self.start(frame)
            yield frame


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
        preparation = Preparation(info, args.measurement)
        n = write_dataset(dataset, info, preparation.passing(frames))
        print(f"simulated {n} frames of {args.scenario} into {dataset} ({time.perf_counter() - t0:.1f} s)")
        preparation.wait()
    else:
        print(f"using existing {dataset} (pass --resimulate to rebuild it)")
    from replay.replay_cmd import ReplayOptions, replay_dataset, summary_table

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
