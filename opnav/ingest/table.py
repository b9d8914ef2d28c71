"""Geometry table → dataset: a folder of images plus one CSV/JSON row per frame.

The columns (``datasets/README.md``, "Ingesting real data: the geometry table"), all SI, frames as in
``opnav.frame``; an empty CSV cell or a missing JSON key is an absent value:

=====================================  ========  ==============================================================
column                                 required  meaning
=====================================  ========  ==============================================================
``image``                              yes       image file, relative to the table's folder (or ``images_dir``)
``time_utc`` or ``t_ns``               yes       mid-exposure time: ISO-8601 UTC, or integer ns since the epoch
``exposure_s``                         *         exposure time, s (* or the ``exposure_s`` default)
``fx fy cx cy``                        *         intrinsics, px (* unless a camera file is given)
``k1 k2 p1 p2 k3``                     no        Brown–Conrady distortion (zeros)
``width height``                       no        image size, px (default: the image's own)
``q_cam_x q_cam_y q_cam_z q_cam_w``    yes       camera attitude q_inertial_from_cam (x, y, z, w)
``q_body_x q_body_y q_body_z q_body_w``  no      body orientation q_inertial_from_body (identity)
``sun_x sun_y sun_z``                  yes       body → Sun vector, inertial (any length; normalised)
``sun_distance_m``                     no        body–Sun distance, m (0 = unknown)
``pos_x_m pos_y_m pos_z_m``            no        camera relative to the target centre, inertial, m → truth
``vel_x_mps vel_y_mps vel_z_mps``      no        its velocity, m/s (zeros)
=====================================  ========  ==============================================================

A ``.csv`` is read with a header row; a ``.json`` holds a list of row objects; a ``.jsonl`` one object per
line.  Rows are read one at a time (CSV, JSON Lines), and images one frame at a time.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.frame import Frame
from opnav.ingest.common import FrameGeometry, IngestError, make_frame, utc_to_ns

ImageReader = Callable[[Path], NDArray]
"""Reads one image file into a 2-D array of DN (``replay.imageio.read_image``); raises ValueError naming it."""

SUFFIXES = (".csv", ".json", ".jsonl")

INTRINSICS = ("fx", "fy", "cx", "cy")
DISTORTION = ("k1", "k2", "p1", "p2", "k3")
Q_CAM = ("q_cam_x", "q_cam_y", "q_cam_z", "q_cam_w")
Q_BODY = ("q_body_x", "q_body_y", "q_body_z", "q_body_w")
SUN = ("sun_x", "sun_y", "sun_z")
POSITION = ("pos_x_m", "pos_y_m", "pos_z_m")
VELOCITY = ("vel_x_mps", "vel_y_mps", "vel_z_mps")
COLUMNS = ("image", "time_utc", "t_ns", "exposure_s", *INTRINSICS, *DISTORTION, "width", "height", *Q_CAM, *Q_BODY,
           *SUN, "sun_distance_m", *POSITION, *VELOCITY)
"""Every column the table may have; others are refused (a misspelt name would otherwise be lost)."""


def read_rows(table: Path) -> Iterator[dict[str, Any]]:
    """The table's rows as dicts with absent values dropped, one at a time (a ``.json`` list is parsed whole)."""
    suffix = table.suffix.lower()
    if suffix not in SUFFIXES:
        raise IngestError(f"{table}: unsupported table type {table.suffix!r}; use .csv, .json or .jsonl")
    if not table.is_file():
        raise IngestError(f"{table}: no such table file")
    with open(table, encoding="utf-8", newline="") as f:
        if suffix == ".csv":
            rows: Any = csv.DictReader(f)
        elif suffix == ".json":
            try:
                rows = json.load(f)
            except json.JSONDecodeError as exc:
                raise IngestError(f"{table}: not valid JSON ({exc})") from None
            if not isinstance(rows, list):
                raise IngestError(f"{table}: a .json table must hold a list of row objects")
        else:
            rows = (_json_line(table, n, line) for n, line in enumerate(f, start=1) if line.strip())
        for n, row in enumerate(rows, start=1):
            if not isinstance(row, dict):
                raise IngestError(f"{table}: row {n} is not an object of column → value")
            yield {k.strip(): v for k, v in row.items() if k is not None and v not in (None, "")}


def _json_line(table: Path, n: int, line: str) -> Any:
    try:
        return json.loads(line)
    except json.JSONDecodeError as exc:
        raise IngestError(f"{table}: line {n} is not valid JSON ({exc})") from None


def count_rows(table: Path) -> int:
    """Number of frames in the table (for a progress total), reading it once without images."""
    return sum(1 for _ in read_rows(table))


class Row:
    """Typed access to one row's cells, every error naming the table, row and image."""

    def __init__(self, row: dict[str, Any], where: str, *, columns: tuple[str, ...] = COLUMNS) -> None:
        self.row, self.where = row, where
        unknown = sorted(set(row) - set(columns))
        if unknown:
            raise IngestError(f"{where}: unknown column {unknown[0]!r}; the columns are listed in datasets/README.md")

    def has(self, *names: str) -> bool:
        return all(n in self.row for n in names)

    def number(self, name: str, default: float | None = None) -> float:
        if name not in self.row:
            if default is None:
                raise IngestError(f"{self.where}: column {name!r} is missing" + (" (or give --exposure)" if name == "exposure_s" else ""))
            return default
        value = self.row[name]
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise IngestError(f"{self.where}: column {name!r} is {value!r}, expected a number") from None
        if not np.isfinite(number):
            raise IngestError(f"{self.where}: column {name!r} is {value!r}, expected a finite number")
        return number

    def integer(self, name: str) -> int:
        value = self.row[name]
        try:
            return int(str(value).strip())
        except ValueError:
            raise IngestError(f"{self.where}: column {name!r} is {value!r}, expected an integer") from None

    def time_ns(self) -> int:
        """The row's time: ``t_ns``, else ``time_utc``."""
        if self.has("t_ns"):
            return self.integer("t_ns")
        if self.has("time_utc"):
            return utc_to_ns(self.row["time_utc"], where=self.where)
        raise IngestError(f"{self.where}: column 'time_utc' (or 't_ns') is missing")

    def vector(self, names: tuple[str, ...], default: tuple[float, ...] | None = None) -> NDArray[np.float64] | None:
        present = [n in self.row for n in names]
        if not any(present):
            if default is None:
                return None
            return np.array(default, dtype=np.float64)
        if not all(present):
            missing = names[present.index(False)]
            raise IngestError(f"{self.where}: column {missing!r} is missing (the group {' '.join(names)} goes together)")
        return np.array([self.number(n) for n in names])


def row_geometry(row: Row, image_shape: tuple[int, int], *, camera: Camera | None, exposure_s: float | None) -> FrameGeometry:
    """The FrameGeometry one row states (``image_shape`` (H, W) gives the camera size when the row has none)."""
    where = row.where
    t_ns = row.time_ns()
    if camera is None:
        if not any(row.has(n) for n in INTRINSICS):
            raise IngestError(f"{where}: columns fx fy cx cy are missing and no camera file was given")
        fx, fy, cx, cy = row.vector(INTRINSICS)
        width = row.integer("width") if row.has("width") else image_shape[1]
        height = row.integer("height") if row.has("height") else image_shape[0]
        try:
            camera = Camera(fx, fy, cx, cy, width, height, tuple(row.vector(DISTORTION, (0.0,) * 5)))
        except ValueError as exc:
            raise IngestError(f"{where}: {exc}") from None
    q_cam = row.vector(Q_CAM)
    sun = row.vector(SUN)
    if q_cam is None:
        raise IngestError(f"{where}: columns {' '.join(Q_CAM)} (camera attitude) are missing")
    if sun is None:
        raise IngestError(f"{where}: columns {' '.join(SUN)} (Sun direction) are missing")
    exposure = row.number("exposure_s", exposure_s)
    if exposure <= 0:
        raise IngestError(f"{where}: column 'exposure_s' must be > 0, got {exposure!r}")
    return FrameGeometry(
        t_ns=t_ns,
        camera=camera,
        exposure_s=exposure,
        q_inertial_from_cam=_unit(q_cam, where, "camera attitude"),
        q_inertial_from_body=_unit(row.vector(Q_BODY, (0.0, 0.0, 0.0, 1.0)), where, "body orientation"),
        sun_dir_inertial=sun,
        sun_distance_m=row.number("sun_distance_m", 0.0),
        position_m=row.vector(POSITION),
        velocity_mps=row.vector(VELOCITY),
    )


def _unit(q: NDArray[np.float64], where: str, what: str) -> NDArray[np.float64]:
    """Normalise a quaternion given to table precision (a printed unit quaternion is unit to ~1e-9)."""
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-6:
        raise IngestError(f"{where}: {what} quaternion is not unit (norm {norm:.9g})")
    return q / norm


def table_frames(table: Path, body: Body, read_image: ImageReader, *, camera: Camera | None = None,
                 images_dir: Path | None = None, exposure_s: float | None = None) -> Iterator[Frame]:
    """The table's frames in row order, one image in memory at a time.

    Raises
    ------
    IngestError
        A bad row (missing or malformed column, unreadable image, image size against the camera, geometry
        with no limb); the message names the table, the row (from 1) and its image.
    """
    table = Path(table)
    folder = table.parent if images_dir is None else Path(images_dir)
    for index, cells in enumerate(read_rows(table)):
        name = cells.get("image")
        where = f"{table}: row {index + 1} (image {name!r})"
        row = Row(cells, where)
        if name is None:
            raise IngestError(f"{where}: column 'image' is missing")
        try:
            image = read_image(folder / str(name))
        except ValueError as exc:
            raise IngestError(f"{where}: {exc}") from None
        geometry = row_geometry(row, np.shape(image)[:2], camera=camera, exposure_s=exposure_s)
        yield make_frame(index, image, geometry, body, where=where)
