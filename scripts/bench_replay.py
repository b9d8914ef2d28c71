"""Replay benchmarks: throughput at 1024² with the time split per stage, and memory against sequence length.

Usage::

    python scripts/bench_replay.py throughput [--frames 24] [--repeats 1]
    python scripts/bench_replay.py memory [--frames 10000] [--width 128] [--image-every 500] [--no-footer]

``throughput`` simulates ``--frames`` frames of ``datasets/default.toml`` (1024², Mars) once, then
replays the file in the same process: decode only (the reader alone: the baseline), Du + Rerun
logging to a file (the product), Du without logging, and Canny + ``fitEllipse`` with logging (the
baseline method).  It prints median milliseconds per frame for each stage and frames/s.

``memory`` generates a long stream in-process (the simulator's generator on a small camera, no file)
and replays it as ``opnav replay`` does (rows streamed to the report directory, no filter step
history) through every stage with logging to a file, images logged every ``--image-every``
frames (``--no-footer``: the ``.rrd`` without its footer), then writes the report; it prints the process's resident memory (RSS, from /proc/self/statm) at checkpoints, so
flatness with sequence length can be read off directly.

Both print markdown tables; ``docs/results/replay.md`` holds the numbers and the commands.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from opnav.mcap_format import DatasetReader, write_dataset
from opnav.scenario import parse_scenario
from opnav.simulator import simulate
from replay import rerun_log
from replay.harness import RowSpool, Selection, run_replay
from replay.replay_cmd import ReplayOptions
from replay.report import write_report
from replay.stages import build_pipeline

REPO = Path(__file__).resolve().parent.parent
STAGES = ("decode", "extraction", "measurement", "filter", "logging")


def scenario_text(n_frames: int, *, width: int | None = None, cadence_s: float | None = None) -> str:
    text = (REPO / "datasets" / "default.toml").read_text(encoding="utf-8")
    text = re.sub(r"(?m)^n_frames = .*$", f"n_frames = {n_frames}", text)
    if width is not None:
        f = 3500.0 * width / 1024.0  # same field of view
        for key, value in (("width", width), ("height", width), ("fx", f), ("fy", f)):
            text = re.sub(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
    if cadence_s is not None:
        text = re.sub(r"(?m)^cadence_s = .*$", f"cadence_s = {cadence_s}", text)
    return text


def peak_rss_mib() -> float:
    """The process's peak resident memory (VmHWM), MiB."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def load_average() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def replay_once(path: Path, method: str, *, log: bool, rrd: Path | None) -> tuple[dict[str, float], float, int]:
    """Replay ``path``; returns (median ms per stage, frames/s wall clock, frames)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        pipeline, body = build_pipeline(reader.info, ReplayOptions(method=method))
        logger = None
        if log:
            rec = rerun_log.new_recording("bench_replay")
            rec.save(rrd, default_blueprint=rerun_log.blueprint())
            logger = rerun_log.RecordLogger(rec)
        t0 = time.perf_counter()
        result = run_replay(reader.info, reader, pipeline, selection=Selection(), skipped=lambda: reader.skipped, on_record=logger)
        if logger is not None:
            logger.finish()
            rec.disconnect()
        wall = time.perf_counter() - t0
    rows = [r for r in result.rows if r.status != "unreadable"]
    med = {s: float(np.median([r.timings_ms.get(s, 0.0) for r in rows])) for s in STAGES}
    return med, len(rows) / wall, len(rows)


def decode_only(path: Path) -> tuple[float, float]:
    """Median ms per frame and frames/s of the reader alone."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        times, t_last = [], time.perf_counter()
        t0 = t_last
        for _ in reader:
            now = time.perf_counter()
            times.append(1e3 * (now - t_last))
            t_last = now
    return float(np.median(times)), len(times) / (time.perf_counter() - t0)


def throughput(args: argparse.Namespace) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_replay_"))
    path = tmp / "default.mcap"
    t0 = time.perf_counter()
    info, frames = simulate(parse_scenario(scenario_text(args.frames), source="default.toml"))
    write_dataset(path, info, frames)
    print(f"simulated {args.frames} frames at 1024² in {time.perf_counter() - t0:.1f} s; load average {load_average()}\n")
    runs = []
    for _ in range(args.repeats):
        dec_ms, dec_fps = decode_only(path)
        runs.append(("decode only (reader; baseline)", {"decode": dec_ms}, dec_fps))
        for label, method, log in (
            ("du + Rerun logging to file", "du", True),
            ("du, no logging", "du", False),
            ("canny + fitEllipse + logging", "canny", True),
        ):
            med, fps, n = replay_once(path, method, log=log, rrd=tmp / f"{method}.rrd")
            runs.append((label, med, fps))
    size = (tmp / "du.rrd").stat().st_size
    base_fps = runs[0][2]
    print("| run | " + " | ".join(f"{s} ms" for s in STAGES) + " | sum of medians ms | frames/s (wall) | vs decode-only |")
    print("|---|" + "---|" * (len(STAGES) + 3))
    for label, med, fps in runs:
        cells = " | ".join(f"{med[s]:.1f}" if s in med else "—" for s in STAGES)
        print(f"| {label} | {cells} | {sum(med.values()):.1f} | {fps:.2f} | {fps / base_fps:.3f} |")
    print(f"\nrecording size with every 1024² image: {size / args.frames / 2**20:.2f} MiB per frame "
          f"({size / 2**20:.1f} MiB for {args.frames} frames); load average {load_average()}")  # fmt: skip


def memory(args: argparse.Namespace) -> None:
    checkpoints = sorted({int(c) for c in np.geomspace(100, args.frames, 6)} | ({1000} if args.frames > 1000 else set()))
    info, frames = simulate(parse_scenario(scenario_text(args.frames, width=args.width, cadence_s=args.cadence), source="default.toml"))
    pipeline, body = build_pipeline(info, ReplayOptions())
    tmp = Path(tempfile.mkdtemp(prefix="bench_replay_mem_"))
    rec = rerun_log.new_recording("bench_replay_memory")
    rec.save(tmp / "long.rrd", default_blueprint=rerun_log.blueprint(), write_footer=not args.no_footer)
    logger = rerun_log.RecordLogger(rec, image_every=args.image_every)
    samples: list[tuple[int, float, float]] = []
    t0 = time.perf_counter()
    first = next(frames)
    rerun_log.log_static(rec, info, body, first.camera, source="generated", options={})

    def stream():
        yield first
        yield from frames

    def progress(row) -> None:
        seen[0] += 1
        n = seen[0]
        if n in checkpoints:
            samples.append((n, rss_mib(), time.perf_counter() - t0))
            print(f"  {n} frames: RSS {samples[-1][1]:.1f} MiB, {samples[-1][2]:.0f} s", file=sys.stderr, flush=True)

    seen = [0]
    result = run_replay(info, stream(), pipeline, on_record=logger, progress=progress, spool=RowSpool(tmp / "report"))
    logger.finish()
    rec.disconnect()
    rss_closed = rss_mib()
    write_report(result, tmp / "report", title="generated", options={})
    rss_report = rss_mib()
    size = (tmp / "long.rrd").stat().st_size
    print(f"{args.frames} generated frames at {args.width}², images logged every {args.image_every}; load average {load_average()}\n")
    print("| frames replayed | RSS MiB | RSS growth since first checkpoint, MiB | KiB per frame since first checkpoint | elapsed s |")
    print("|---|---|---|---|---|")
    n0, m0, _ = samples[0]
    for n, m, t in samples:
        per = (m - m0) * 1024 / (n - n0) if n > n0 else 0.0
        print(f"| {n} | {m:.1f} | {m - m0:+.1f} | {per:.2f} | {t:.0f} |")
    at_1000 = [m for n, m, _ in samples if n == 1000]
    if at_1000:
        print(f"\ngrowth from frame 1,000 to {n}: {m - at_1000[0]:+.1f} MiB ({(m - at_1000[0]) * 1024 / (n - 1000):.2f} KiB per frame)")
    print(f"\nafter closing the recording: RSS {rss_closed:.1f} MiB; after the report (metrics, frames.csv, plots): "
          f"{rss_report:.1f} MiB (peak RSS of the process {peak_rss_mib():.1f} MiB)")
    print(f"frames: {result.counts}; recording {size / 2**20:.1f} MiB ({size / args.frames / 1024:.1f} KiB per frame), "
          f"footer {'off' if args.no_footer else 'on'}; outputs in {tmp}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("throughput")
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--repeats", type=int, default=1)
    p = sub.add_parser("memory")
    p.add_argument("--frames", type=int, default=10000)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--cadence", type=float, default=4.0, help="s between frames (10,000 × 4 s spans the approach leg)")
    p.add_argument("--image-every", type=int, default=500)
    p.add_argument("--no-footer", action="store_true", help="save the .rrd without its footer (write_footer=False)")
    args = parser.parse_args()
    throughput(args) if args.what == "throughput" else memory(args)


if __name__ == "__main__":
    main()
