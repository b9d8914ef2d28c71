"""Replay benchmarks: throughput at 1024² with the time split per stage, and memory against sequence length.

Usage::

    python scripts/bench_replay.py throughput [--frames 48] [--repeats 1]
    python scripts/bench_replay.py memory [--frames 10000] [--width 128] [--image-every 500] [--workers N] [--no-footer | --no-logging]
                                         [--malloc-trim]

``throughput`` simulates ``--frames`` frames of ``datasets/default.toml`` (1024², Mars) once, warms
the extraction's tables, then replays the file in the same process, in turn: decode only (the
reader alone), Du + Rerun logging to a file in-process (``--workers 0``: the baseline), the same
with 1 forked worker process (also with 4 frames in flight instead of 2) and 2 (the product default),
and with 2 worker threads, Du without logging, and Canny + ``fitEllipse`` with logging.  It prints
per-stage medians of wall and CPU milliseconds per frame (CPU: ``time.thread_time`` of the thread
that ran the stage, so extraction and measurement are the worker's), the main process's CPU per
frame (all its threads, Rerun's encoder included) and the worker processes' (their rusage once
joined), the frame rate that this CPU time allows on 2 cores (2 / total CPU s per frame: what a
quiet machine could reach with the work spread perfectly), frames/s (wall, whole replay including
the recording's close) and the ratio to the in-process baseline, with the load average at the start
of each run (the machine is shared: wall rates follow the other jobs' load, CPU times much less).

``memory`` generates a long stream in-process (the simulator's generator on a small camera, no file)
and replays it as ``opnav replay`` does (rows streamed to the report directory, no filter step
history, ``--workers`` forked workers, logging through the column batcher) through every stage with
logging to a file, images logged every ``--image-every`` frames (``--no-footer``: the ``.rrd``
without its footer; ``--no-logging``: no per-frame Rerun logging, to tell its share of the growth;
``--malloc-trim``: glibc's free heap pages returned before each checkpoint, to tell fragmentation
from live memory), then writes the report.  It prints the resident memory (RSS, from
/proc/PID/statm) of the replay process and of its workers at checkpoints, with pyarrow's allocated bytes (the column batcher's
buffers) and Python's allocated block count beside it to tell where growth sits.  Checkpoints at
multiples of 1,000 frames fall right after a flush of the column batcher (500 frames per chunk),
when RSS is at a transient high (±10 MiB from one checkpoint to the next); the RSS is also sampled
every 50 frames and the table gives its median and maximum over the batch period before each
checkpoint, which is what the growth is read from.

Both print markdown tables; ``docs/results/replay.md`` holds the numbers and the commands.
"""

from __future__ import annotations

import argparse
import ctypes
import multiprocessing
import os
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the opnav command line sets it (replay/cli.py), before numpy loads

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from opnav.mcap_format import DatasetReader, write_dataset
from opnav.sim.scenario import parse_scenario
from opnav.sim.simulator import simulate
from replay import rerun_log
from replay.harness import RowSpool, Selection, Workers, analyse, run_replay
from replay.replay_cmd import DEFAULT_WORKERS, ReplayOptions, dataset_psf
from replay.report import write_report
from replay.rerun_columns import DEFAULT_FRAMES
from replay.stages import build_pipeline

REPO = Path(__file__).resolve().parent.parent
SAMPLE_EVERY = 50  # frames between RSS samples in ``memory``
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


def rss_mib(pid: int | str = "self") -> float:
    """Resident memory of a process (this one by default), MiB."""
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def children_cpu_s() -> float:
    """User + system CPU seconds of this process's reaped children (the worker processes, once joined)."""
    t = os.times()
    return t.children_user + t.children_system


def load_average() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def replay_once(path: Path, method: str, *, log: bool, rrd: Path, workers: Workers, psf_per_frame: bool = False) -> dict:
    """Replay ``path``; per-stage medians (wall and CPU ms), frames/s wall, main-process CPU ms per frame.  The
    sequence PSF's calibration pass (``replay.replay_cmd.dataset_psf``, unless ``psf_per_frame``) is timed with it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        t0, c0, k0 = time.perf_counter(), time.process_time(), children_cpu_s()
        options = ReplayOptions(method=method, psf_per_frame=psf_per_frame)
        pipeline, body = build_pipeline(reader.info, options, psf=dataset_psf(reader, options))
        logger = None
        if log:
            rec = rerun_log.new_recording("bench_replay")
            rec.save(rrd, default_blueprint=rerun_log.blueprint())
            logger = rerun_log.RecordLogger(rec)
        result = run_replay(reader.info, reader, pipeline, selection=Selection(), skipped=lambda: reader.skipped, on_record=logger, workers=workers)
        if logger is not None:
            logger.finish()
            rec.disconnect()
        wall, cpu, workers_cpu = time.perf_counter() - t0, time.process_time() - c0, children_cpu_s() - k0
    rows = [r for r in result.rows if r.status != "unreadable"]
    med = lambda key: float(np.median([r.timings_ms.get(key, 0.0) for r in rows]))
    return {
        "wall": {s: med(s) for s in STAGES},
        "cpu": {s: med(f"cpu.{s}") for s in STAGES},
        "fps": len(rows) / wall,
        "main_cpu_ms": 1e3 * cpu / len(rows),
        "worker_cpu_ms": 1e3 * workers_cpu / len(rows),
        "n": len(rows),
        "load": os.getloadavg()[0],
    }


def decode_only(path: Path) -> dict:
    """Median ms per frame and frames/s of the reader alone."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        times, t_last = [], time.perf_counter()
        t0, c0 = t_last, time.process_time()
        for _ in reader:
            now = time.perf_counter()
            times.append(1e3 * (now - t_last))
            t_last = now
    n = len(times)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"wall": {"decode": float(np.median(times))}, "cpu": {}, "fps": n / wall, "main_cpu_ms": 1e3 * cpu / n, "worker_cpu_ms": 0.0, "n": n,
            "load": os.getloadavg()[0]}  # fmt: skip


THROUGHPUT_RUNS = (  # label, method, logging, workers, PSF solved per frame
    ("decode only (reader)", None, False, Workers(0), False),
    ("du + logging, in-process (baseline)", "du", True, Workers(0), False),
    ("du + logging, 1 worker process", "du", True, Workers(1, "process"), False),
    ("du + logging, 1 worker process, 4 frames in flight", "du", True, Workers(1, "process", in_flight=4), False),
    ("du + logging, 2 worker processes (default)", "du", True, Workers(2, "process"), False),
    ("du + logging, 2 worker processes, PSF solved per frame", "du", True, Workers(2, "process"), True),
    ("du + logging, 2 worker threads", "du", True, Workers(2, "thread"), False),
    ("du, no logging, 1 worker process", "du", False, Workers(1, "process"), False),
    ("du, no logging, in-process", "du", False, Workers(0), False),
    ("canny + fitEllipse + logging, 1 worker process", "canny", True, Workers(1, "process"), False),
)


def throughput(args: argparse.Namespace) -> None:
    tmp = Path(tempfile.mkdtemp(prefix="bench_replay_"))
    path = tmp / "default.mcap"
    t0 = time.perf_counter()
    info, frames = simulate(parse_scenario(scenario_text(args.frames), source="default.toml"))
    write_dataset(path, info, frames)
    print(f"simulated {args.frames} frames at 1024² in {time.perf_counter() - t0:.1f} s; load average {load_average()}\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        first = next(iter(reader))
        for method in ("du", "canny"):  # warm the extraction's tables (forked workers inherit them)
            analyse(build_pipeline(reader.info, ReplayOptions(method=method))[0], first)
    runs: dict[str, list[dict]] = {label: [] for label, *_ in THROUGHPUT_RUNS}
    for _ in range(args.repeats):
        for label, method, log, workers, per_frame in THROUGHPUT_RUNS:
            if method is None:
                runs[label].append(decode_only(path))
            else:
                runs[label].append(replay_once(path, method, log=log, rrd=tmp / f"{method}.rrd", workers=workers,
                                               psf_per_frame=per_frame))
    size = (tmp / "du.rrd").stat().st_size
    median = lambda label, f: float(np.median([f(r) for r in runs[label]]))
    base = median(THROUGHPUT_RUNS[1][0], lambda r: r["fps"])
    print("| run | " + " | ".join(f"{s} ms" for s in STAGES) + " | CPU ms: " + " / ".join(STAGES)
          + " | main process CPU ms / frame | worker processes CPU ms / frame | frames/s the CPU allows on 2 cores | frames/s (wall) "
          + "| vs in-process | load at start |")  # fmt: skip
    print("|---|" + "---|" * (len(STAGES) + 7))
    for label, *_ in THROUGHPUT_RUNS:
        rs = runs[label]
        wall = " | ".join(f"{median(label, lambda r: r['wall'][s]):.1f}" if s in rs[0]["wall"] else "—" for s in STAGES)
        cpu = " / ".join(f"{median(label, lambda r: r['cpu'][s]):.1f}" if s in rs[0]["cpu"] else "—" for s in STAGES)
        fps = median(label, lambda r: r["fps"])
        main_ms, workers_ms = median(label, lambda r: r["main_cpu_ms"]), median(label, lambda r: r["worker_cpu_ms"])
        print(f"| {label} | {wall} | {cpu} | {main_ms:.1f} | {workers_ms:.1f} | {2e3 / (main_ms + workers_ms):.1f} | {fps:.2f} | {fps / base:.2f} | "
              f"{min(r['load'] for r in rs):.1f}–{max(r['load'] for r in rs):.1f} |")  # fmt: skip
    print(f"\n{args.repeats} repeat(s), medians over repeats; recording size with every 1024² image: "
          f"{size / args.frames / 2**20:.2f} MiB per frame; load average at the end {load_average()}")  # fmt: skip


def memory(args: argparse.Namespace) -> None:
    early = {int(c) for c in np.geomspace(100, min(args.frames, 1000), 4)}
    checkpoints = sorted(early | set(range(1000, args.frames + 1, 1000)) | {args.frames})
    info, frames = simulate(parse_scenario(scenario_text(args.frames, width=args.width, cadence_s=args.cadence), source="default.toml"))
    pipeline, body = build_pipeline(info, ReplayOptions())
    tmp = Path(tempfile.mkdtemp(prefix="bench_replay_mem_"))
    rec = rerun_log.new_recording("bench_replay_memory")
    rec.save(tmp / "long.rrd", default_blueprint=rerun_log.blueprint(), write_footer=not args.no_footer)
    logger = None if args.no_logging else rerun_log.RecordLogger(rec, image_every=args.image_every)
    every: list[tuple[int, float]] = []  # (frames replayed, RSS MiB) every SAMPLE_EVERY frames
    samples: list[tuple[int, float, float, float, float, int]] = []  # at checkpoints: frames, RSS, worker RSS, s, pyarrow MiB, Python blocks
    t0 = time.perf_counter()
    first = next(frames)
    rerun_log.log_static(rec, info, body, first.camera, source="generated", options={})

    def stream():
        yield first
        yield from frames

    def progress(row) -> None:
        seen[0] += 1
        n = seen[0]
        if n in checkpoints and args.malloc_trim:
            ctypes.CDLL("libc.so.6").malloc_trim(0)  # diagnosis: return the C heap's free pages first
        if n % SAMPLE_EVERY == 0 or n in checkpoints:
            every.append((n, rss_mib()))
        if n in checkpoints:
            children = multiprocessing.active_children()
            worker = sum(rss_mib(c.pid) for c in children) if children else float("nan")
            samples.append((n, every[-1][1], worker, time.perf_counter() - t0, pa.total_allocated_bytes() / 2**20, sys.getallocatedblocks()))
            print(f"  {n} frames: RSS {samples[-1][1]:.1f} MiB, worker {worker:.1f} MiB, {samples[-1][3]:.0f} s", file=sys.stderr, flush=True)

    def window(n: int) -> NDArray[np.float64]:
        """RSS samples of the batch period (DEFAULT_FRAMES frames) ending at frame n."""
        return np.array([m for k, m in every if n - DEFAULT_FRAMES < k <= n])

    seen = [0]
    workers = Workers(args.workers, "process")
    result = run_replay(info, stream(), pipeline, on_record=logger, progress=progress, spool=RowSpool(tmp / "report"), workers=workers)
    if logger is not None:
        logger.finish()
    rec.disconnect()
    rss_closed = rss_mib()
    write_report(result, tmp / "report", title="generated", options={})
    rss_report = rss_mib()
    size = (tmp / "long.rrd").stat().st_size
    print(f"{args.frames} generated frames at {args.width}², images logged every {args.image_every}, {args.workers} worker process(es), "
          f"{'no per-frame Rerun logging' if logger is None else f'{logger.out.n_chunks} chunks sent by the column batcher'}; "
          f"load average {load_average()}\n")  # fmt: skip
    print(f"| frames replayed | RSS MiB | median / max RSS over the last {DEFAULT_FRAMES} frames, MiB | growth of the median since the first "
          "checkpoint, MiB | worker RSS MiB | pyarrow allocated MiB | Python heap blocks | elapsed s |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    med0 = float(np.median(window(samples[0][0])))
    for n, m, w, t, arrow, blocks in samples:
        win = window(n)
        med = float(np.median(win))
        print(f"| {n} | {m:.1f} | {med:.1f} / {win.max():.1f} | {med - med0:+.1f} | {w:.1f} | {arrow:.2f} | {blocks:,} | {t:.0f} |")
    at_1000 = [s for s in samples if s[0] == 1000]
    if at_1000:
        (_, m1, w1, *_), (n, m, w, *_) = at_1000[0], samples[-1]
        g = float(np.median(window(n)) - np.median(window(1000)))
        print(f"\ngrowth from frame 1,000 to {n}: {m - m1:+.1f} MiB at the checkpoints (right after a batch flush), {g:+.1f} MiB in the "
              f"median over the batch period ({g * 1024 / (n - 1000):.2f} KiB per frame); worker {w - w1:+.1f} MiB")  # fmt: skip
    print(f"\nafter closing the recording: RSS {rss_closed:.1f} MiB; after the report (metrics, frames.csv, plots): "
          f"{rss_report:.1f} MiB (peak RSS of the process {peak_rss_mib():.1f} MiB)")
    print(f"frames: {result.counts}; recording {size / 2**20:.1f} MiB ({size / args.frames / 1024:.1f} KiB per frame), "
          f"footer {'off' if args.no_footer else 'on'}{', malloc_trim at checkpoints' if args.malloc_trim else ''}; outputs in {tmp}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("throughput")
    p.add_argument("--frames", type=int, default=48)
    p.add_argument("--repeats", type=int, default=1)
    p = sub.add_parser("memory")
    p.add_argument("--frames", type=int, default=10000)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--cadence", type=float, default=4.0, help="s between frames (10,000 × 4 s spans the approach leg)")
    p.add_argument("--image-every", type=int, default=500)
    p.add_argument("--workers", type=int, default=DEFAULT_WORKERS, help=f"worker processes (default {DEFAULT_WORKERS}, as opnav replay)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--no-footer", action="store_true", help="save the .rrd without its footer (write_footer=False)")
    p.add_argument("--malloc-trim", action="store_true", help="call glibc malloc_trim(0) at each checkpoint (diagnosis: heap fragmentation)")
    group.add_argument("--no-logging", action="store_true",
                       help="replay without per-frame Rerun logging, static entities only (diagnosis: the harness's own growth)")  # fmt: skip
    args = parser.parse_args()
    throughput(args) if args.what == "throughput" else memory(args)


if __name__ == "__main__":
    main()
