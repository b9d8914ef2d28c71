"""Study throughput: runs per minute on 1 and 2 local workers and on a Dask cluster of 2 worker processes, the
scaling efficiency 1 → 2, the cost per run by stage and the result size per run.

Usage::

    python scripts/bench_study.py [--study datasets/studies/tiny.toml] [--runs 12] [--repeats 1]

Each configuration runs the same study (``--runs`` samples × the study's cells) into a fresh directory:
in this process (1 worker), on a spawned pool of 2 (``--workers 2``) and on a ``distributed.LocalCluster``
of 2 single-threaded worker processes (``--scheduler``).  Rates are runs per minute of wall time
(a) over the whole study, start-up included, and (b) in steady state: the runs completed after each
worker's first sample (its imports and the extraction's one-time tables) over the time they took.
Efficiency = rate(2) / (2 · rate(1)).  With ``--repeats R`` the three configurations run R times in turn
(so a change of the machine's load hits all of them) and each row is one run; the efficiencies are given per
repeat and their median.  The Dask cluster is started before its timing (the local pool's start-up is inside
its whole-study time; the steady-state rates leave start-up out for both).  The CPU-bound efficiency,
CPU s per run with 1 worker / with 2, is what the wall-clock efficiency becomes on two otherwise idle
cores (start-up aside): with the kernel's autogroup scheduling all processes of one session share one
CPU share, so on a machine busy with other sessions a second worker process gains no CPU time.  The cost per run (wall and CPU seconds, simulation shared by
a sample's cells and replay) comes from ``timings.parquet``; the result size is the bytes under ``DIR``
(tables, parts, manifest) per run.  The machine is shared: the 1-minute load average is printed before
each configuration, and CPU seconds per run beside the wall ones.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread per process, as the opnav command line sets it

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from replay.study.engine import run_study  # noqa: E402
from replay.study.spec import load_study  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _measure(spec, out: Path, n_workers: int, **kwargs) -> dict:
    stamps = []
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    run_study(spec, out, progress=lambda r: stamps.append(time.perf_counter()), **kwargs)
    wall = time.perf_counter() - t0
    cells = len(spec.cells)
    steady = (len(stamps) - n_workers) * cells * 60 / (stamps[-1] - stamps[n_workers - 1]) if len(stamps) > n_workers else float("nan")
    timings = pq.read_table(out / "timings.parquet").to_pydict()
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    n_runs = spec.runs * cells
    return {"load": load, "wall": wall, "rate": n_runs * 60 / wall, "steady": steady, "size": size / n_runs,
            "table_size": sum((out / f"{t}.parquet").stat().st_size for t in ("frames", "runs")) / n_runs,
            **{k: float(np.median(v)) for k, v in timings.items() if k.endswith("_s")}}


def _cpu(r: dict) -> float:
    """CPU seconds per run (its simulation share + its replay, medians)."""
    return r["simulate_cpu_s"] + r["replay_cpu_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", type=Path, default=REPO / "datasets" / "studies" / "tiny.toml")
    parser.add_argument("--runs", type=int, default=12, help="samples per configuration")
    parser.add_argument("--repeats", type=int, default=1, help="times the three configurations are run in turn")
    args = parser.parse_args()
    spec = load_study(args.study).with_runs(args.runs)
    rows: list[tuple[int, str, dict]] = []
    same = True
    from distributed import LocalCluster

    for rep in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            rows.append((rep, "local, 1 worker", _measure(spec, Path(tmp) / "w1", 1, workers=1)))
            rows.append((rep, "local, 2 workers", _measure(spec, Path(tmp) / "w2", 2, workers=2)))
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
                rows.append((rep, "Dask, 2 workers", _measure(spec, Path(tmp) / "dask", 2, scheduler=cluster.scheduler_address)))
            same &= all((Path(tmp) / d / f"{t}.parquet").read_bytes() == (Path(tmp) / "w1" / f"{t}.parquet").read_bytes()
                        for d in ("w2", "dask") for t in ("frames", "runs"))  # fmt: skip
    n_runs = spec.runs * len(spec.cells)
    print(f"study {spec.name}: {spec.runs} samples × {len(spec.cells)} cells = {n_runs} runs per configuration; "
          f"{os.cpu_count()} CPUs; tables identical across configurations: {same}\n")
    print("| repeat | configuration | load avg (1 min) at start | wall, s | runs/min (whole study) | runs/min (steady state) | "
          "simulate s/run, wall (CPU) | replay s/run, wall (CPU) | result bytes/run (tables only) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for rep, name, r in rows:
        print(f"| {rep} | {name} | {r['load']:.1f} | {r['wall']:.1f} | {r['rate']:.1f} | {r['steady']:.1f} | "
              f"{r['simulate_s']:.3f} ({r['simulate_cpu_s']:.3f}) | {r['replay_s']:.3f} ({r['replay_cpu_s']:.3f}) | "
              f"{r['size']:.0f} ({r['table_size']:.0f}) |")
    by = {(rep, name): r for rep, name, r in rows}
    print()
    for name in ("local, 2 workers", "Dask, 2 workers"):
        whole = [by[rep, name]["rate"] / (2 * by[rep, "local, 1 worker"]["rate"]) for rep in range(args.repeats)]
        steady = [by[rep, name]["steady"] / (2 * by[rep, "local, 1 worker"]["steady"]) for rep in range(args.repeats)]
        cpu = [_cpu(by[rep, "local, 1 worker"]) / _cpu(by[rep, name]) for rep in range(args.repeats)]
        print(f"scaling efficiency 1 → 2 ({name}): whole study {', '.join(f'{x:.2f}' for x in whole)} (median {np.median(whole):.2f}); "
              f"steady state {', '.join(f'{x:.2f}' for x in steady)} (median {np.median(steady):.2f}); "
              f"CPU-bound (CPU s/run of 1 worker / of 2) {', '.join(f'{x:.2f}' for x in cpu)} (median {np.median(cpu):.2f})")
    one = by[0, "local, 1 worker"]
    sim, rep_s = one["simulate_cpu_s"] * len(spec.cells), one["replay_cpu_s"]
    print(f"\nsimulation reuse: one simulation ({sim:.3f} s CPU) serves {len(spec.cells)} cells; a simulation per run would cost "
          f"{(sim + rep_s) / (one['simulate_cpu_s'] + rep_s):.2f}× the CPU per run (repeat 0, 1 worker medians)")


if __name__ == "__main__":
    main()
