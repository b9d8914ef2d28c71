"""A small simulated pass (128², 4 frames, no attitude error) written out as images plus geometry, for the
ingest tests: the simulator's geometry is the truth the ingested datasets must reproduce."""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from opnav.frame import DatasetInfo, Frame
from opnav.mcap_format import write_dataset
from opnav.sim.scenario import Scenario, parse_scenario
from opnav.sim.simulator import simulate
from replay_fixtures import small_scenario_text


@dataclass(frozen=True)
class Pass:
    scenario: Scenario
    info: DatasetInfo
    frames: list[Frame]
    folder: Path
    images: list[str]
    dataset: Path


def simulated_pass(folder: Path, n_frames: int = 4) -> Pass:
    """Simulate the small scenario (Mars, 128², stars off, exact attitude), save each image as a 16-bit PNG
    and the simulated dataset as ``sim.mcap`` in ``folder``."""
    text = small_scenario_text(n_frames, width=128, fx=875.0)
    text = re.sub(r"(?m)^error_sigma_rad = .*$", "error_sigma_rad = 0.0", text)
    text = re.sub(r"(?m)^enabled = true", "enabled = false", text)
    scenario = parse_scenario(text, source="ingest-pass")
    info, frames = simulate(scenario)
    frames = list(frames)
    names = []
    for f in frames:
        names.append(f"frame_{f.index:03d}.png")
        assert cv2.imwrite(str(folder / names[-1]), f.image)
    dataset = folder / "sim.mcap"
    write_dataset(dataset, info, frames)
    return Pass(scenario, info, frames, folder, names, dataset)


def write_table(p: Pass, path: Path, *, position: bool = True) -> Path:
    """The pass as a geometry table (CSV): every column of ``opnav.ingest.table``, floats as exact reprs."""
    rows = []
    for f, name in zip(p.frames, p.images):
        c = f.camera
        row = {"image": name, "t_ns": f.t_ns, "exposure_s": f.exposure_s, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy}
        row.update(zip(("q_cam_x", "q_cam_y", "q_cam_z", "q_cam_w"), f.q_inertial_from_cam))
        row.update(zip(("q_body_x", "q_body_y", "q_body_z", "q_body_w"), f.q_inertial_from_body))
        row.update(zip(("sun_x", "sun_y", "sun_z"), f.sun_dir_inertial))
        row["sun_distance_m"] = f.sun_distance_m
        if position:
            row.update(zip(("pos_x_m", "pos_y_m", "pos_z_m"), f.truth.position_m))
            row.update(zip(("vel_x_mps", "vel_y_mps", "vel_z_mps"), f.truth.velocity_mps))
        rows.append({k: repr(float(v)) if isinstance(v, (float, np.floating)) else v for k, v in row.items()})
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path
