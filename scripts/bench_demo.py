"""``opnav demo`` end to end, fresh: wall clock and CPU, and the CPU budget per phase (the main job's budget).

Usage::

    python scripts/bench_demo.py --runs 3 [--repo TREE ...]     # fresh runs, alternating between code trees
    python scripts/bench_demo.py --phases                      # one run in this interpreter, per phase

Fresh runs: ``python -m replay.cli demo --resimulate --no-progress --out DIR`` in a new interpreter (start-up
included) with ``PYTHONPATH`` and the working directory set to each ``--repo`` in turn (default this repository;
e.g. an old commit's ``git archive`` beside it); per run the wall time, the CPU time of the command and all its
processes (user + system) and the load average at the start.

``--phases``: the demo's phases timed in this interpreter, with the modules the demo uses imported first (so the
"imports" row is their whole cost, which the demo itself spends while it simulates): imports, simulation (render
processes + the MCAP writer, and the demo's preparation thread), the sequence-PSF pass, the replay (extraction
workers, decode, filter, logging), the report (metrics, CSV, plots) and the rest (scenario and plan, the
recording's static entities and close); for each the wall s, this process's CPU s (all its threads) and the CPU s
of the child processes that ended in it (render, extraction and plot workers).

The machine is shared: wall times follow the other jobs' load; CPU times much less.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
IMPORTED = ("replay.replay_cmd", "replay.rerun_log", "replay.report_plots", "replay.report")
"""The modules the demo runs, imported in the "imports" phase (the demo itself imports them while it simulates)."""
PHASES = (  # (label, module, function) wrapped with --phases, where the module has it
    ("simulation", "replay.demo_cmd", "write_dataset"),
    ("PSF pass", "replay.replay_cmd", "dataset_psf"),
    ("replay", "replay.replay_cmd", "run_replay"),
    ("report", "replay.replay_cmd", "write_report"),
)


def _load() -> str:
    return "–".join(f"{x:.1f}" for x in os.getloadavg()[:1])


def _clock() -> tuple[float, float, float]:
    child = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.perf_counter(), time.process_time(), child.ru_utime + child.ru_stime


def _run_fresh(repo: Path, out: Path) -> tuple[float, float]:
    """Wall s and CPU s (user + system, the command and all its processes) of one fresh ``opnav demo`` of the code in ``repo``."""
    env = dict(os.environ, PYTHONPATH=str(repo))
    start = _clock()
    subprocess.run([sys.executable, "-m", "replay.cli", "demo", "--out", str(out), "--resimulate", "--no-progress"],
                   check=True, env=env, cwd=repo, stdout=subprocess.DEVNULL)  # fmt: skip
    end = _clock()
    return end[0] - start[0], end[2] - start[2]


def _run_phases(out: Path) -> list[tuple[str, float, float, float]]:
    import importlib.util

    t = _clock()
    demo = importlib.import_module("replay.demo_cmd")
    for name in IMPORTED:
        if importlib.util.find_spec(name) is not None:  # (report_plots: not in code before it)
            importlib.import_module(name)
    spent: dict[str, list[float]] = {"imports": [a - b for a, b in zip(_clock(), t)]}
    for label, module_name, name in PHASES:
        module = importlib.import_module(module_name)
        if not hasattr(module, name):
            continue

        def timed(*args, _f=getattr(module, name), _label=label, **kwargs):  # noqa: B008 (bound once, at definition)
            before = _clock()
            try:
                return _f(*args, **kwargs)
            finally:
                d = [a - b for a, b in zip(_clock(), before)]
                spent[_label] = [x + y for x, y in zip(spent.get(_label, [0.0] * 3), d)]

        setattr(module, name, timed)
    from replay.cli import build_parser

    argv = ["demo", "--out", str(out), "--resimulate", "--no-progress"]
    args = build_parser(argv).parse_args(argv)
    before = _clock()
    with open(os.devnull, "w") as devnull:
        stdout, sys.stdout = sys.stdout, devnull
        try:
            demo.run(args)
        finally:
            sys.stdout = stdout
    total = [a - b for a, b in zip(_clock(), before)]
    rest = [x - sum(v[i] for k, v in spent.items() if k != "imports") for i, x in enumerate(total)]
    rows = [(k, *v) for k, v in spent.items()] + [("rest (static entities, recording close)", *rest)]
    return rows + [("total", *[x + y for x, y in zip(total, spent["imports"])])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="output directory (default: a temporary one)")
    ap.add_argument("--runs", type=int, default=1, help="fresh runs per code tree")
    ap.add_argument("--repo", type=Path, action="append",
                    help="code tree to run (repeatable: the runs alternate between them; default this repository)")
    ap.add_argument("--phases", action="store_true", help="one run in this interpreter, timed per phase")
    a = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the command line sets it, before numpy loads
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out or Path(tmp)
        if a.phases:
            load = _load()
            rows = _run_phases(out)
            print(f"load at start {load}, end {_load()}\n")
            print("| phase | wall s | main process CPU s | child processes CPU s |")
            print("|---|---|---|---|")
            for label, wall, cpu, child in rows:
                print(f"| {label} | {wall:.2f} | {cpu:.2f} | {child:.2f} |")
            return
        print("| run | code | wall s (fresh, start-up included) | CPU s (all processes) | load at start |")
        print("|---|---|---|---|---|")
        for i in range(a.runs):
            for repo in a.repo or [REPO]:
                load = _load()
                wall, cpu = _run_fresh(repo.resolve(), out)
                print(f"| {i + 1} | {repo} | {wall:.2f} | {cpu:.2f} | {load} |", flush=True)


if __name__ == "__main__":
    main()
