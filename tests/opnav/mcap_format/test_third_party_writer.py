"""A dataset written from the card alone (tests/opnav/mcap_format/third_party_writer.py: the raw ``mcap``
library, foxglove's schemas and opnav.proto compiled by protoc, no opnav import) is read and replayed,
and each of its deliberate truth faults is flagged with the value that is wrong."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from opnav.mcap_format import DatasetReader

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]


@pytest.fixture(scope="module")
def third_party(tmp_path_factory):
    protoc = pytest.importorskip("grpc_tools.protoc")
    import grpc_tools

    d = tmp_path_factory.mktemp("third_party")
    include = Path(grpc_tools.__file__).parent / "_proto"
    assert protoc.main(["protoc", f"-I{REPO / 'datasets'}", f"-I{include}", f"--python_out={d}", "opnav/v1/opnav.proto"]) == 0
    out = d / "third_party.mcap"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, str(HERE / "third_party_writer.py"), str(out), str(d / "opnav" / "v1" / "opnav_pb2.py")],
                   cwd=d, env=env, check=True, timeout=120)
    return out


def test_it_is_read_and_every_truth_fault_is_flagged(third_party):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no damage, no unknown topic
        reader = DatasetReader(third_party)
        frames = list(reader)
    assert [f.index for f in frames] == list(range(6)) and reader.skipped == []
    assert reader.info.body == "Moon" and reader.info.extra["attitude_sigma_rad"] == "1e-05"
    flags = {k.index: k.reason for k in reader.truth_flags}
    assert sorted(flags) == [2, 3, 4, 5]
    assert "limb_conic has the wrong sign" in flags[2]
    assert "body_center_cam_m is 1000 m from" in flags[3]
    assert "center_px is 1 px from" in flags[4]
    assert "apparent_radius_rad" in flags[5] and "geometric-mean half-angle" in flags[5]
    for k in reader.truth_flags:
        assert str(third_party) in k.reason and f"log_time {k.t_ns} ns" in k.reason


def test_it_replays(third_party, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    report = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "replay.cli", "replay", str(third_party), "--report", str(report), "--rrd",
                           str(tmp_path / "t.rrd"), "--workers", "0", "--no-plots", "--no-progress"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["frames"]["total"] == 6 and metrics["frames"]["measured"] >= 5
    assert len(metrics["truth_flagged"]) == 4
    with open(report / "frames.csv", newline="") as f:
        rows = {int(r["index"]): r for r in csv.DictReader(f)}
    for i in (0, 1):  # frames whose truth is consistent: the measured centre agrees with it
        err = np.hypot(float(rows[i]["center_u_px"]) - float(rows[i]["true_u_px"]), float(rows[i]["center_v_px"]) - float(rows[i]["true_v_px"]))
        assert err < 0.3, (i, err)
