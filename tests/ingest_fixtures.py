"""A small simulated pass (128², 4 frames, no attitude error) written out as images plus geometry, for the
ingest tests: the simulator's geometry is the truth the ingested datasets must reproduce."""

from __future__ import annotations

import csv
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from replay_fixtures import small_scenario_text
from scipy.spatial.transform import Rotation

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


def write_pds3(frame, folder, name: str, *, upward: bool, doy: bool, extra: Sequence[str] = ()) -> Path:
    """A detached PDS3 label (with the ``extra`` keyword lines) and its MSB uint16 image; stored bottom row first
    when ``upward``."""
    image = np.flipud(frame.image) if upward else frame.image
    image.astype(">u2").tofile(folder / f"{name}.img")
    half = int(round(frame.exposure_s * 0.5e9))
    fmt = _day_of_year if doy else ns_to_utc
    lines = ["PDS_VERSION_ID = PDS3", "RECORD_TYPE = FIXED_LENGTH", f"RECORD_BYTES = {2 * image.shape[1]}",
             f"FILE_RECORDS = {image.shape[0]}", f'^IMAGE = "{name}.img"', f"START_TIME = {fmt(frame.t_ns - half)}",
             f"STOP_TIME = {fmt(frame.t_ns + half)}", f"EXPOSURE_DURATION = {frame.exposure_s * 1e3!r} <MS>",
             "TARGET_NAME = MARS", *extra, "OBJECT = IMAGE", f"  LINES = {image.shape[0]}", f"  LINE_SAMPLES = {image.shape[1]}",
             "  SAMPLE_TYPE = MSB_UNSIGNED_INTEGER", "  SAMPLE_BITS = 16",
             f"  LINE_DISPLAY_DIRECTION = {'UP' if upward else 'DOWN'}", "END_OBJECT = IMAGE", "END"]
    label = folder / f"{name}.lbl"
    label.write_text("\r\n".join(lines) + "\r\n", encoding="ascii")
    return label


def label_vectors(frame) -> dict[str, np.ndarray]:
    """A simulated frame's geometry as a label states it at START_TIME (J2000, km, km/s): spacecraft → target,
    spacecraft → Sun, target relative to spacecraft, and the C-matrix quaternion (q0, q1, q2, q3) J2000 → camera."""
    t = frame.truth
    start = t.position_m - t.velocity_mps * (round(frame.exposure_s * 0.5e9) * 1e-9)
    sun = -start + frame.sun_dir_inertial * frame.sun_distance_m
    x, y, z, w = Rotation.from_quat(frame.q_inertial_from_cam).inv().as_quat()
    return {"target_km": -start / 1e3, "sun_km": sun / 1e3, "velocity_kms": -t.velocity_mps / 1e3,
            "quaternion": np.array([w, x, y, z])}


def _tuple(v: np.ndarray, unit: str = "") -> str:
    return "(" + ", ".join(repr(float(c)) for c in v) + ")" + (f" <{unit}>" if unit else "")


def pds3_geometry_lines(frame, *, quaternion: bool = True, angles: bool = False) -> list[str]:
    """PDS3 geometry keyword lines of a simulated frame; RA/DEC/TWIST from SPICE's own ``m2eul``."""
    import spiceypy

    g = label_vectors(frame)
    lines = [f"SC_TARGET_POSITION_VECTOR = {_tuple(g['target_km'], 'KM')}", f"SC_SUN_POSITION_VECTOR = {_tuple(g['sun_km'], 'KM')}",
             f"SC_TARGET_VELOCITY_VECTOR = {_tuple(g['velocity_kms'], 'KM/S')}",
             f"TARGET_CENTER_DISTANCE = {float(np.linalg.norm(g['target_km']))!r} <KM>"]
    if quaternion:
        lines.append(f"QUATERNION = {_tuple(g['quaternion'])}")
    if angles:
        twist, colat, lon = spiceypy.m2eul(spiceypy.q2m(g["quaternion"]), 3, 1, 3)
        ra, dec, twist = (float(np.degrees(lon) - 90.0) % 360.0, float(90.0 - np.degrees(colat)),
                          float(np.degrees(twist)) % 360.0)
        lines += [f"RIGHT_ASCENSION = {ra!r} <DEG>", f"DECLINATION = {dec!r} <DEG>", f"TWIST_ANGLE = {twist!r} <DEG>"]
    return lines


def _xyz(tag: str, kind: str, v: np.ndarray, unit: str) -> str:
    inner = "".join(f"<geom:{a}_{kind} unit=\"{unit}\">{float(c)!r}</geom:{a}_{kind}>" for a, c in zip("xyz", v))
    return f"<geom:{tag}>{inner}<geom:light_time_correction_applied>None</geom:light_time_correction_applied></geom:{tag}>"


def write_pds4(frame, folder, name: str, *, geometry: str | None = None) -> Path:
    """A PDS4 XML label and its MSB uint16 image (New Horizons MVIC layout of the ``geom:`` classes); the label's
    geometry is the frame's unless ``geometry`` (the ``geom:Geometry`` XML) replaces it."""
    frame.image.astype(">u2").tofile(folder / f"{name}.img")
    half = round(frame.exposure_s * 0.5e9)
    g = label_vectors(frame)
    q = g["quaternion"]
    if geometry is None:
        quat = "".join(f"<geom:{k}>{float(c)!r}</geom:{k}>" for k, c in zip(("qcos", "qsin1", "qsin2", "qsin3"), q))
        geometry = (
            "<geom:Geometry><geom:Image_Display_Geometry><geom:Quaternion_Plus_To_From>" + quat
            + "<geom:Rotate_From><geom:frame_spice_name>J2000</geom:frame_spice_name></geom:Rotate_From>"
            + "<geom:Rotate_To><geom:name>Camera</geom:name></geom:Rotate_To></geom:Quaternion_Plus_To_From>"
            + "</geom:Image_Display_Geometry><geom:Geometry_Orbiter>"
            + f"<geom:geometry_reference_time_utc>{ns_to_utc(frame.t_ns - half)}Z</geom:geometry_reference_time_utc>"
            + "<geom:Vectors><geom:Vectors_Cartesian_Specific>"
            + _xyz("Vector_Cartesian_Position_Spacecraft_To_Target", "position", g["target_km"], "km")
            + _xyz("Vector_Cartesian_Velocity_Spacecraft_Relative_To_Target", "velocity", -g["velocity_kms"], "km/s")
            + _xyz("Vector_Cartesian_Position_Sun_To_Target", "position", g["target_km"] - g["sun_km"], "km")
            + "</geom:Vectors_Cartesian_Specific></geom:Vectors></geom:Geometry_Orbiter></geom:Geometry>")
    h, w = frame.image.shape
    xml = f"""<?xml version="1.0" encoding="UTF-8"?>
<Product_Observational xmlns="http://pds.nasa.gov/pds4/pds/v1" xmlns:geom="http://pds.nasa.gov/pds4/geom/v1">
 <Identification_Area><logical_identifier>urn:nasa:pds:opnav_test:data:{name}</logical_identifier><version_id>1.0</version_id>
  <title>{name}</title><information_model_version>1.11.0.0</information_model_version>
  <product_class>Product_Observational</product_class></Identification_Area>
 <Observation_Area>
  <Time_Coordinates><start_date_time>{ns_to_utc(frame.t_ns - half)}Z</start_date_time>
   <stop_date_time>{ns_to_utc(frame.t_ns + half)}Z</stop_date_time></Time_Coordinates>
  <Discipline_Area>{geometry}</Discipline_Area>
 </Observation_Area>
 <File_Area_Observational><File><file_name>{name}.img</file_name></File>
  <Array_2D_Image><local_identifier>image</local_identifier><offset unit="byte">0</offset><axes>2</axes>
   <axis_index_order>Last Index Fastest</axis_index_order><Element_Array><data_type>UnsignedMSB2</data_type></Element_Array>
   <Axis_Array><axis_name>Line</axis_name><elements>{h}</elements><sequence_number>1</sequence_number></Axis_Array>
   <Axis_Array><axis_name>Sample</axis_name><elements>{w}</elements><sequence_number>2</sequence_number></Axis_Array>
  </Array_2D_Image></File_Area_Observational>
</Product_Observational>
"""
    label = folder / f"{name}.xml"
    label.write_text(xml, encoding="utf-8")
    return label
