"""Kill test: SIGINT, SIGTERM and SIGKILL at random points of ``opnav replay`` (2 worker processes) and
``opnav simulate`` leave the previous outputs byte for byte (or, if the run got to the end, the new
complete ones), no mixed report folder, no temporary file that opens as a dataset, and no process."""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from replay_fixtures import small_scenario_text

from opnav.mcap_format import DatasetError, DatasetReader

REPO = Path(__file__).resolve().parents[2]
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def _digest(paths: list[Path]) -> dict[str, str]:
    out = {}
    for p in paths:
        files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
        for q in files:
            out[str(q)] = hashlib.sha256(q.read_bytes()).hexdigest()
    return out


def _opnav(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "replay.cli", *args], cwd=REPO, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _session_processes(sid: int) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                pids.append(int(entry.name))
    return pids


def _run_and_kill(args: tuple[str, ...], delay_s: float, sig: signal.Signals) -> int:
    proc = _opnav(*args)
    time.sleep(delay_s)
    if proc.poll() is None:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=300)
    assert b"Traceback" not in err, err.decode()[-2000:]
    deadline = time.monotonic() + 10
    while _session_processes(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _session_processes(proc.pid) == [], f"processes left after {sig.name}"
    return proc.returncode


def _report_complete(report: Path) -> bool:
    metrics = json.loads((report / "metrics.json").read_text())
    rows = (report / "frames.csv").read_text().splitlines()[1:]
    return metrics["frames"]["total"] == len(rows) and (report / "report.md").is_file()


def _timed(args: tuple[str, ...]) -> float:
    t0 = time.perf_counter()
    proc = _opnav(*args)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err.decode()
    return time.perf_counter() - t0


def test_killed_replay_leaves_the_previous_report_and_recording(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(8, width=64, fx=440.0), encoding="utf-8")
    dataset, report, rrd = tmp_path / "d.mcap", tmp_path / "report", tmp_path / "d.rrd"
    assert _timed(("simulate", str(scenario), "-o", str(dataset), "--no-progress")) > 0
    args = ("replay", str(dataset), "--report", str(report), "--rrd", str(rrd), "--workers", "2", "--no-plots", "--no-progress")
    duration = _timed(args)
    rng = random.Random(16)
    codes = []
    for sig in SIGNALS:
        before = _digest([report, rrd])
        rc = _run_and_kill(args, rng.uniform(0.3, 0.95) * duration, sig)
        codes.append(rc)
        after = _digest([report, rrd])
        if rc == 0:  # the run finished before the signal: the new outputs, complete
            assert _report_complete(report) and after.keys() == before.keys()
        else:
            assert after == before, f"{sig.name} (exit {rc}) changed the previous outputs"
        leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
        if sig != signal.SIGKILL:
            assert leftovers == [], f"{sig.name} left {leftovers}"
        assert _report_complete(report)
    assert any(rc != 0 for rc in codes), codes  # at least one run was cut short


def test_killed_simulate_leaves_the_previous_dataset_and_nothing_that_opens(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(small_scenario_text(30, width=96, fx=660.0), encoding="utf-8")
    out = tmp_path / "d.mcap"
    args = ("simulate", str(scenario), "-o", str(out), "--no-progress")
    duration = _timed(args)
    rng = random.Random(16)
    codes = []
    for sig in SIGNALS:
        before = _digest([out])
        rc = _run_and_kill(args, rng.uniform(0.3, 0.95) * duration, sig)
        codes.append(rc)
        if rc != 0:
            assert _digest([out]) == before, f"{sig.name} (exit {rc}) changed the previous dataset"
        assert sum(1 for _ in DatasetReader(out)) == 30
        for p in tmp_path.iterdir():
            if p.name.startswith("."):
                assert sig == signal.SIGKILL, f"{sig.name} left {p.name}"
                with pytest.raises(DatasetError, match="not an MCAP file"):
                    DatasetReader(p)
    assert any(rc != 0 for rc in codes), codes
