"""PDS3/PDS4 images → dataset frames: image and timing from the label (read with ``pdr``), geometry from the
label where it has it (``opnav.ingest.pds_label_geometry``), otherwise from SPICE (``opnav.ingest.spice``) at
the label's mid-exposure time.

From each product:

- the image: the first 2-D array among the product's objects (PDS3 ``IMAGE``, PDS4 ``Array_2D_Image``),
  oriented for display — PDS3 ``LINE_DISPLAY_DIRECTION = UP`` / ``SAMPLE_DISPLAY_DIRECTION = LEFT`` and PDS4
  ``vertical_display_direction = Bottom to Top`` / ``horizontal_display_direction = Right to Left`` are flipped,
  so row 0 is the top row as displayed and the camera frame is the displayed image's (+x right, +y down);
- the time: the midpoint of ``START_TIME``/``STOP_TIME`` (PDS4 ``start_date_time``/``stop_date_time``), else
  the start plus half the exposure; UTC, calendar or day-of-year form;
- the exposure: ``EXPOSURE_DURATION`` (PDS3, units MS or S; default ms) or PDS4 ``exposure_duration`` (s),
  else the given default, else STOP − START.

With label geometry, the camera position is propagated linearly (with the label's velocity, when given) from the
label's reference time to mid-exposure; the attitude is the label's; the body's axes are taken as J2000's (labels
do not state the body's orientation — exact for a sphere); the camera is ``--camera`` (or the IK's, with kernels).
PDS4 products are read by their ``.xml`` label.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opnav.bodies import Body
from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame
from opnav.ingest.common import FrameGeometry, IngestError, ingest_info, make_frame, ns_to_utc, utc_to_ns
from opnav.ingest.pds_label_geometry import LabelGeometry, pds3_geometry, pds4_geometry
from opnav.ingest.spice import SpiceOptions, loaded, spice_geometry, spice_metadata, spice_setup

START_KEYS = ("START_TIME", "start_date_time")
STOP_KEYS = ("STOP_TIME", "stop_date_time")
EXPOSURE_KEYS = ("EXPOSURE_DURATION", "exposure_duration")
UNITS_S = {"MS": 1e-3, "MSEC": 1e-3, "S": 1.0, "SEC": 1.0, "SECOND": 1.0, "SECONDS": 1.0}


def read_product(path: Path) -> Any:
    """The pdr Data object of a product (any of its files; a detached label preferably)."""
    import pdr

    if not Path(path).is_file():
        raise IngestError(f"{path}: no such PDS product file")
    try:
        return pdr.read(str(path))
    except Exception as exc:  # pdr raises many types for a bad label; one clear message
        raise IngestError(f"{path}: not a readable PDS product ({type(exc).__name__}: {exc})") from None


def _meta(data: Any, keys: tuple[str, ...]) -> Any:
    for key in keys:
        value = data.metaget(key, None)
        if value is not None:
            return value
    return None


def product_image(data: Any, path: Path) -> NDArray:
    """The product's first 2-D array, flipped to its display orientation."""
    for key in data.keys():  # pdr's Data is not a dict
        if key in ("LABEL",) or "HEADER" in key.upper():
            continue
        try:
            arr = data[key]
        except Exception as exc:  # pdr decodes lazily; a damaged object raises from here
            raise IngestError(f"{path}: object {key!r} cannot be read ({type(exc).__name__}: {exc})") from None
        if isinstance(arr, np.ndarray) and arr.ndim == 2:
            vertical = str(_meta(data, ("LINE_DISPLAY_DIRECTION", "vertical_display_direction")) or "").upper()
            horizontal = str(_meta(data, ("SAMPLE_DISPLAY_DIRECTION", "horizontal_display_direction")) or "").upper()
            if vertical in ("UP", "BOTTOM TO TOP"):
                arr = np.flipud(arr)
            if horizontal in ("LEFT", "RIGHT TO LEFT"):
                arr = np.fliplr(arr)
            return np.asarray(arr)
    raise IngestError(f"{path}: no 2-D image object in the product (objects: {', '.join(data.keys())})")


def _seconds(value: Any, path: Path, pds4: bool) -> float:
    """An exposure value in s: PDS3 ``{value, units}`` (ms when unitless), PDS4 seconds."""
    units = "S" if pds4 else "MS"
    if isinstance(value, dict):
        value, units = value.get("value"), str(value.get("units", units)).upper()
    try:
        seconds = float(value) * UNITS_S[units]
    except (TypeError, ValueError, KeyError):
        raise IngestError(f"{path}: exposure duration {value!r} <{units}> is not a number of ms or s") from None
    if not (np.isfinite(seconds) and seconds > 0):
        raise IngestError(f"{path}: exposure duration {seconds!r} s must be positive")
    return seconds


def product_timing(data: Any, path: Path, default_exposure_s: float | None) -> tuple[int, float]:
    """(mid-exposure t_ns, exposure s) from the label (module docstring)."""
    start, stop = _meta(data, START_KEYS), _meta(data, STOP_KEYS)
    if start is None:
        raise IngestError(f"{path}: the label has no START_TIME (PDS4 start_date_time)")
    t0 = utc_to_ns(str(start), where=f"{path}: START_TIME")
    t1 = None if stop in (None, "N/A", "UNK") else utc_to_ns(str(stop), where=f"{path}: STOP_TIME")
    raw = _meta(data, EXPOSURE_KEYS)
    if raw is not None:
        exposure = _seconds(raw, path, pds4=data.metaget("PDS_VERSION_ID", None) is None)
    elif default_exposure_s is not None:
        exposure = float(default_exposure_s)
    elif t1 is not None and t1 > t0:
        exposure = (t1 - t0) * 1e-9
    else:
        raise IngestError(f"{path}: no exposure duration in the label and no default given (--exposure)")
    mid = (t0 + t1) // 2 if t1 is not None and t1 > t0 else t0 + int(round(exposure * 0.5e9))
    return mid, exposure


def label_geometry(data: Any, path: Path, start_ns: int) -> LabelGeometry | None:
    """The product's label geometry (PDS4 for a ``.xml`` label, else PDS3), or None when the label has none."""
    if Path(path).suffix.lower() == ".xml":
        return pds4_geometry(Path(path), start_ns)
    return pds3_geometry(data, Path(path))


def _from_label(g: LabelGeometry, t_ns: int, camera: Camera, exposure: float) -> FrameGeometry:
    sun = g.sun_from_target_m
    return FrameGeometry(t_ns=t_ns, camera=camera, exposure_s=exposure, q_inertial_from_cam=g.q_inertial_from_cam,
                         q_inertial_from_body=np.array([0.0, 0.0, 0.0, 1.0]), sun_dir_inertial=sun / np.linalg.norm(sun),
                         sun_distance_m=float(np.linalg.norm(sun)), position_m=g.position_at(t_ns), velocity_mps=g.velocity_mps)


def pds_frames(products: Sequence[Path], options: SpiceOptions | None = None, *, camera: Camera | None = None,
               body: Body | None = None, exposure_s: float | None = None, **meta) -> tuple[DatasetInfo, Iterator[Frame]]:
    """Metadata and lazy frames of PDS products (in time order), with each label's geometry where it has it and
    SPICE geometry (``options``) otherwise; ``meta`` goes to :func:`opnav.ingest.common.ingest_info`.
    Without ``options`` every label must carry geometry and ``camera`` and ``body`` are required.

    Raises
    ------
    IngestError
        An unreadable product, a label without timing, partial or contradictory label geometry, a label without
        geometry and no kernels, and every SPICE failure of ``spice_frames``; the message names the product file,
        the frame and what is missing.
    """
    products = [Path(p) for p in products]
    if not products:
        raise IngestError("no PDS products given")
    if options is not None:
        body, camera = spice_setup(options, camera, where=str(options.kernels))
        extra = spice_metadata(options)
        source = f"PDS label geometry where present, else SPICE kernels {Path(options.kernels).name}, abcorr {options.abcorr}"
    elif camera is None or body is None:
        raise IngestError(f"{products[0]}: without SPICE kernels, label geometry needs a camera file and a body")
    else:
        extra, source = {}, "PDS label geometry"
    info = ingest_info(body, source="pds", name=products[0].stem, extra=extra, truth_source=source, **meta)

    def frames() -> Iterator[Frame]:
        with loaded(options.kernels) if options is not None else nullcontext():
            for index, path in enumerate(products):
                data = read_product(path)
                t_ns, exposure = product_timing(data, path, exposure_s)
                where = f"{path} (frame {index}, {ns_to_utc(t_ns)} UTC)"
                start_ns = utc_to_ns(str(_meta(data, START_KEYS)), where=f"{path}: START_TIME")
                from_label = label_geometry(data, path, start_ns)
                if from_label is not None:
                    geometry = _from_label(from_label, t_ns, camera, exposure)
                elif options is None:
                    raise IngestError(f"{where}: the label has no geometry keywords and no SPICE kernels were given")
                else:
                    geometry = spice_geometry(t_ns, options, camera, exposure, where=where)
                yield make_frame(index, product_image(data, path), geometry, body, where=where)

    return info, frames()
