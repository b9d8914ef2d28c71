"""``opnav demo`` (the replay prepared in a thread while the frames render) gives the outputs of ``opnav simulate``
followed by ``opnav replay``: the same MCAP bytes and the same metrics."""

from __future__ import annotations

import json

import pytest
from replay_fixtures import small_scenario_text

from opnav.sim.scenario import parse_scenario
from opnav.sim.simulator import simulate
from replay.cli import main
from replay.demo_cmd import Preparation
from replay.replay_cmd import ReplayOptions, replay_dataset

RUN_DEPENDENT = ("timing_ms", "throughput_fps", "per_frame_ms_median")
"""metrics.json keys that are clock readings of the run."""


def _metrics(path) -> dict:
    metrics = json.loads(path.read_text())
    for key in RUN_DEPENDENT:
        metrics.pop(key)
    return metrics


def test_demo_gives_the_dataset_and_metrics_of_simulate_then_replay(tmp_path):
    scenario = tmp_path / "small.toml"
    scenario.write_text(small_scenario_text(4))
    demo, sequential = tmp_path / "demo", tmp_path / "sequential"
    sequential.mkdir()
    assert main(["demo", "--scenario", str(scenario), "--out", str(demo), "--no-progress"]) == 0
    assert main(["simulate", str(scenario), "-o", str(sequential / "small.mcap"), "--no-progress"]) == 0
    replay_dataset(sequential / "small.mcap", ReplayOptions(), rrd=sequential / "small.rrd", report_dir=sequential / "report",
                   progress=False, plots=False)  # fmt: skip
    assert (demo / "small.mcap").read_bytes() == (sequential / "small.mcap").read_bytes()
    got, want = _metrics(demo / "report" / "metrics.json"), _metrics(sequential / "report" / "metrics.json")
    assert got["frames"]["measured"] == 4
    assert got == want
    assert (demo / "small.rrd").stat().st_size > 0


def test_a_failure_while_preparing_is_raised_by_wait():
    info, frames = simulate(parse_scenario(small_scenario_text(1), source="small"))
    preparation = Preparation(info, measurement="no-such-model")
    assert list(preparation.passing(frames))  # the frames pass through unchanged while the thread fails
    with pytest.raises(ValueError, match="no-such-model"):
        preparation.wait()
