"""Study throughput: runs per minute on 1 and 2 local workers and on a Dask cluster of 2 worker processes, the
scaling efficiency 1 → 2, the cost per run by stage and the result size per run.

Usage::

    python scripts/bench_study.py [--study datasets/studies/tiny.toml] [--runs 12]

Each configuration runs the same study (``--runs`` samples × the study's cells) into a fresh directory:
in this process (1 worker), on a spawned pool of 2 (``--workers 2``) and on a ``distributed.LocalCluster``
of 2 single-threaded worker processes (``--scheduler``).  Rates are runs per minute of wall time
(a) over the whole study, start-up included, and (b) in steady state: the runs completed after each
worker's first sample (its imports and the extraction's one-time tables) over the time they took.
Efficiency = rate(2) / (2 · rate(1)).  The cost per run (wall and CPU seconds, simulation shared by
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

import numpy as np
import pyarrow.parquet as pq

from replay.study.engine import run_study
from replay.study.spec import load_study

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", type=Path, default=REPO / "datasets" / "studies" / "tiny.toml")
    parser.add_argument("--runs", type=int, default=12, help="samples per configuration")
    args = parser.parse_args()
    spec = load_study(args.study).with_runs(args.runs)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        rows["local, 1 worker"] = _measure(spec, Path(tmp) / "w1", 1, workers=1)
        rows["local, 2 workers"] = _measure(spec, Path(tmp) / "w2", 2, workers=2)
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            rows["Dask, 2 workers"] = _measure(spec, Path(tmp) / "dask", 2, scheduler=cluster.scheduler_address)
        same = all((Path(tmp) / d / f"{t}.parquet").read_bytes() == (Path(tmp) / "w1" / f"{t}.parquet").read_bytes()
                   for d in ("w2", "dask") for t in ("frames", "runs"))  # fmt: skip
    n_runs = spec.runs * len(spec.cells)
    print(f"study {spec.name}: {spec.runs} samples × {len(spec.cells)} cells = {n_runs} runs per configuration; "
          f"{os.cpu_count()} CPUs; tables identical across configurations: {same}\n")
    print("| configuration | load avg (1 min) at start | wall, s | runs/min (whole study) | runs/min (steady state) | "
          "simulate s/run, wall (CPU) | replay s/run, wall (CPU) | result bytes/run (tables only) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name} | {r['load']:.1f} | {r['wall']:.1f} | {r['rate']:.1f} | {r['steady']:.1f} | "
              f"{r['simulate_s']:.3f} ({r['simulate_cpu_s']:.3f}) | {r['replay_s']:.3f} ({r['replay_cpu_s']:.3f}) | "
              f"{r['size']:.0f} ({r['table_size']:.0f}) |")
    one = rows["local, 1 worker"]
    for name in ("local, 2 workers", "Dask, 2 workers"):
        r = rows[name]
        print(f"\nscaling efficiency 1 → 2 ({name}): whole study {r['rate'] / (2 * one['rate']):.2f}, steady state "
              f"{r['steady'] / (2 * one['steady']):.2f}")
    sim, rep = one["simulate_s"] * len(spec.cells), one["replay_s"]
    print(f"\nsimulation reuse: one simulation ({sim:.3f} s) serves {len(spec.cells)} cells; a simulation per run would cost "
          f"{(sim + rep) / (one['simulate_s'] + rep):.2f}× the time per run (1 worker medians)")


if __name__ == "__main__":
    main()
