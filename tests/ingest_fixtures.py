"""A small simulated pass (128², 4 frames, no attitude error) written out as images plus geometry, for the
ingest tests: the simulator's geometry is the truth the ingested datasets must reproduce."""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from replay_fixtures import small_scenario_text

from opnav.frame import DatasetInfo, Frame
from opnav.ingest.common import ns_to_utc
from opnav.mcap_format import write_dataset
from opnav.sim.scenario import Scenario, parse_scenario
from opnav.sim.simulator import simulate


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


def _day_of_year(t_ns: int) -> str:
    iso = ns_to_utc(t_ns)
    day = (np.datetime64(iso[:10], "D") - np.datetime64(iso[:4] + "-01-01", "D")).astype(int) + 1
    return f"{iso[:4]}-{day:03d}{iso[10:]}"


def write_pds3(frame, folder, name: str, *, upward: bool, doy: bool) -> Path:
    """A detached PDS3 label and its MSB uint16 image; stored bottom row first when ``upward``."""
    image = np.flipud(frame.image) if upward else frame.image
    image.astype(">u2").tofile(folder / f"{name}.img")
    half = int(round(frame.exposure_s * 0.5e9))
    fmt = _day_of_year if doy else ns_to_utc
    lines = ["PDS_VERSION_ID = PDS3", "RECORD_TYPE = FIXED_LENGTH", f"RECORD_BYTES = {2 * image.shape[1]}",
             f"FILE_RECORDS = {image.shape[0]}", f'^IMAGE = "{name}.img"', f"START_TIME = {fmt(frame.t_ns - half)}",
             f"STOP_TIME = {fmt(frame.t_ns + half)}", f"EXPOSURE_DURATION = {frame.exposure_s * 1e3!r} <MS>",
             "TARGET_NAME = MARS", "OBJECT = IMAGE", f"  LINES = {image.shape[0]}", f"  LINE_SAMPLES = {image.shape[1]}",
             "  SAMPLE_TYPE = MSB_UNSIGNED_INTEGER", "  SAMPLE_BITS = 16",
             f"  LINE_DISPLAY_DIRECTION = {'UP' if upward else 'DOWN'}", "END_OBJECT = IMAGE", "END"]
    label = folder / f"{name}.lbl"
    label.write_text("\r\n".join(lines) + "\r\n", encoding="ascii")
    return label
