"""Long fuzz run over the reader, ``opnav simulate``, ``opnav measure`` and ``opnav replay``; prints the
count of every outcome class per target (tests/fuzz_cases.py, tests/fuzz_cli.py) and the first
example of each class that is not ``ok``/``refused``.

    PYTHONPATH=$PWD python scripts/fuzz.py --reader 90000 --measure 6000 --simulate 3000 --replay 1000

The CI suite runs the same targets with a small budget (tests/test_fuzz.py).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(REPO), str(REPO / "tests")]

import fuzz_cases as fc
import fuzz_cli as fz
from hypothesis import HealthCheck, given, seed, settings


def run_target(name: str, n: int, strategy, fn, batch_seed: int) -> dict:
    counts: collections.Counter = collections.Counter()
    examples: dict[str, str] = {}
    t0 = time.perf_counter()

    @seed(batch_seed)
    @settings(max_examples=n, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(strategy)
    def case(c):
        kind, detail = fn(c)
        counts[kind] += 1
        if kind not in ("ok", "refused", "skipped") and kind not in examples:
            examples[kind] = f"{c!r} -> {detail}"[:600]

    case()
    out = {"target": name, "inputs": sum(counts.values()), "counts": dict(counts), "examples": examples,
           "seconds": round(time.perf_counter() - t0, 1)}
    print(json.dumps(out), flush=True)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reader", type=int, default=90_000)
    p.add_argument("--measure", type=int, default=6_000)
    p.add_argument("--simulate", type=int, default=3_000)
    p.add_argument("--replay", type=int, default=1_000)
    p.add_argument("--seed", type=int, default=0, help="seed of the first batch (each batch its own)")
    p.add_argument("--batch", type=int, default=5_000, help="inputs per hypothesis run (fresh random draws each)")
    args = p.parse_args()
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)  # libpng and friends write warnings straight to fd 2
    work = fc.fresh_dir()
    base = fc.make_base(work)
    scenario = fz.tiny_scenario()
    tiny = work / "tiny.mcap"
    fz.tiny_dataset(tiny)
    n_records = len(fz._records(tiny.read_bytes()))
    targets = {
        "reader": (args.reader, fc.corruptions(base), lambda c: fc.run_case(base, c, work)),
        "measure": (args.measure, fz.measure_cases(), lambda c: fz.run_measure(c, work)),
        "simulate": (args.simulate, fz.scenario_cases(scenario), lambda c: fz.run_simulate(scenario, c, work)),
        "replay": (args.replay, fz.replay_cases(n_records), lambda c: fz.run_replay(tiny, c, work)),
    }
    total: dict[str, collections.Counter] = {}
    for name, (n, strategy, fn) in targets.items():
        done = 0
        total[name] = collections.Counter()
        while done < n:
            batch = min(args.batch, n - done)
            out = run_target(name, batch, strategy, fn, args.seed * 100_003 + done)
            total[name].update(out["counts"])
            done += out["inputs"]
    print("\n| target | inputs | " + " | ".join(CLASSES) + " |")
    print("|---|---:|" + "---:|" * len(CLASSES))
    for name, counts in total.items():
        print(f"| {name} | {sum(counts.values())} | " + " | ".join(str(counts.get(c, 0)) for c in CLASSES) + " |")
    bad = sum(c for counts in total.values() for k, c in counts.items() if k not in ("ok", "refused", "skipped"))
    return 1 if bad else 0


CLASSES = ("ok", "refused", "skipped", "uncaught", "hang", "vanished", "invented", "nameless")

if __name__ == "__main__":
    sys.exit(main())
