"""Pieces every ingest source shares: the error type, per-frame geometry → :class:`Frame`, DN conversion,
UTC parsing and the truth-provenance metadata.

A source (table, SPICE, FITS, PDS) reduces each exposure to a :class:`FrameGeometry` — camera, attitude,
body orientation, Sun, and (when known) the camera position relative to the target — plus its image;
:func:`make_frame` turns that into the dataset's :class:`opnav.frame.Frame`, with the analytic limb
truth (``opnav.geometry.limb_truth``) computed from the position, so that replay scores its errors
against the geometry the source states.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import opnav
from opnav.bodies import Body
from opnav.camera import Camera
from opnav.frame import (
    TRUTH_KIND_KEY,
    TRUTH_KIND_REFERENCE,
    TRUTH_SIGMA_KEYS,
    DatasetInfo,
    Frame,
    FrameTruth,
    rotation_from_quat,
)
from opnav.geometry import limb_truth
from opnav.mcap_format.body_photometry import law_metadata
from opnav.photometry import ReflectanceLaw

F64 = NDArray[np.float64]


class IngestError(ValueError):
    """An input that cannot become a dataset; the message names the file, the frame and what is wrong."""


@dataclass(frozen=True)
class FrameGeometry:
    """What a source states about one exposure (SI units; frames as in ``opnav.frame``).

    ``position_m``/``velocity_mps``: camera relative to the target centre, inertial; None when the source
    gives no position (the frame then has no truth).  ``sun_dir_inertial``: unit vector body → Sun.
    """

    t_ns: int
    camera: Camera
    exposure_s: float
    q_inertial_from_cam: F64
    q_inertial_from_body: F64
    sun_dir_inertial: F64
    sun_distance_m: float = 0.0
    position_m: F64 | None = None
    velocity_mps: F64 | None = None


ORDINAL = re.compile(r"^(\d{4})-(\d{3})(?=T|$)")
"""Day-of-year dates (``2004-061T00:00:10.515``, as PDS3 labels write them)."""


def utc_to_ns(text: str, *, where: str) -> int:
    """UTC time → integer ns since the Unix epoch, to the nanosecond: ISO-8601 calendar
    (``2026-09-15T00:00:00.25Z``) or day-of-year (``2026-258T00:00:00.25``) form; no zone = UTC."""
    t = str(text).strip().removesuffix("Z").replace(" ", "T")
    m = ORDINAL.match(t)
    if m:
        day = np.datetime64(m.group(1), "D") + np.timedelta64(int(m.group(2)) - 1, "D")
        t = str(day) + t[m.end():]
    try:
        return int(np.datetime64(t, "ns").astype(np.int64))
    except ValueError:
        raise IngestError(f"{where}: time {text!r} is not an ISO-8601 UTC time (e.g. 2026-09-15T00:00:00Z)") from None


def ns_to_utc(t_ns: int) -> str:
    """Integer ns since the Unix epoch → ISO-8601 UTC with nanoseconds (``2026-09-15T00:00:00.000000000``)."""
    return str(np.datetime64(int(t_ns), "ns"))


def to_dn16(image: NDArray, *, where: str) -> NDArray[np.uint16]:
    """The image as uint16 DN: unsigned/signed integers within [0, 65535] and whole-valued floats keep their
    values; anything else (negative, fractional or larger values, NaN) is refused naming ``where``, since
    rescaling would change the DN that the noise model reads."""
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise IngestError(f"{where}: expected a 2-D monochrome image, got shape {arr.shape}")
    if arr.dtype == np.uint16:
        return arr
    if arr.dtype.kind in "iuf":
        finite = np.isfinite(arr) if arr.dtype.kind == "f" else np.ones(arr.shape, bool)
        if not finite.all():
            raise IngestError(f"{where}: {int((~finite).sum())} pixels are not finite (NaN or inf)")
        lo, hi = arr.min(), arr.max()
        whole = arr.dtype.kind != "f" or np.array_equal(arr, np.round(arr))
        if lo >= 0 and hi <= 65535 and whole:
            return arr.astype(np.uint16)
        raise IngestError(f"{where}: pixel values span [{lo}, {hi}] ({arr.dtype}); the dataset stores whole DN in "
                          "[0, 65535] — convert the image (e.g. subtract the offset, scale to DN) before ingesting")
    raise IngestError(f"{where}: unsupported pixel type {arr.dtype}")


def check_image_size(image: NDArray, camera: Camera, *, where: str) -> None:
    """IngestError naming ``where`` when the image's (H, W) disagrees with the camera's size."""
    if image.shape != (camera.height, camera.width):
        raise IngestError(f"{where}: image is {image.shape[1]}x{image.shape[0]} px (W x H) but the camera is "
                          f"{camera.width}x{camera.height}")


def make_frame(index: int, image: NDArray, geometry: FrameGeometry, body: Body, *, where: str) -> Frame:
    """The dataset Frame of one exposure; with a position, its truth (limb conic, centre, apparent radius) from
    the stated geometry, with the stated attitude as the true one.

    Raises
    ------
    IngestError
        The image's size disagrees with the camera, or the stated geometry puts the camera inside the body
        or the body behind the camera (message names ``where``).
    """
    g = geometry
    dn = to_dn16(image, where=where)
    check_image_size(dn, g.camera, where=where)
    try:
        R_inertial_from_cam = rotation_from_quat(g.q_inertial_from_cam, what=f"{where}: camera attitude")
        R_inertial_from_body = rotation_from_quat(g.q_inertial_from_body, what=f"{where}: body orientation")
    except ValueError as exc:
        raise IngestError(str(exc)) from None
    sun = np.asarray(g.sun_dir_inertial, dtype=np.float64)
    norm = float(np.linalg.norm(sun))
    if sun.shape != (3,) or not np.isfinite(norm) or norm == 0.0:
        raise IngestError(f"{where}: Sun direction must be a finite non-zero 3-vector, got {sun.tolist()!r}")
    truth = None
    if g.position_m is not None:
        position = np.asarray(g.position_m, dtype=np.float64)
        velocity = np.zeros(3) if g.velocity_mps is None else np.asarray(g.velocity_mps, dtype=np.float64)
        R_cam_from_inertial = R_inertial_from_cam.inv()
        R_cam_from_body = (R_cam_from_inertial * R_inertial_from_body).as_matrix()
        try:
            limb = limb_truth(g.camera, body.radii_m, R_cam_from_body, R_cam_from_inertial.apply(-position))
        except ValueError as exc:
            raise IngestError(f"{where}: the stated geometry has no limb in front of the camera ({exc})") from None
        truth = FrameTruth(
            position_m=position,
            velocity_mps=velocity,
            q_inertial_from_cam=np.asarray(g.q_inertial_from_cam, dtype=np.float64),
            body_center_cam_m=limb.body_center_cam_m,
            center_px=limb.center_px,
            limb_conic=limb.conic,
            apparent_radius_rad=limb.apparent_radius_rad,
        )
    return Frame(
        index=index,
        t_ns=int(g.t_ns),
        image=dn,
        camera=g.camera,
        exposure_s=float(g.exposure_s),
        q_inertial_from_cam=np.asarray(g.q_inertial_from_cam, dtype=np.float64),
        q_inertial_from_body=np.asarray(g.q_inertial_from_body, dtype=np.float64),
        sun_dir_inertial=sun / norm,
        sun_distance_m=float(g.sun_distance_m),
        truth=truth,
    )


def reference_truth_metadata(source: str, *, position_sigma_m: float | None, attitude_sigma_rad: float | None) -> dict[str, str]:
    """``opnav.extra`` keys recording that the truth is a reconstructed reference (``datasets/README.md``,
    "Truth provenance"): its source and its stated 1σ uncertainty (``unstated`` when not given)."""
    sigmas = (position_sigma_m, attitude_sigma_rad)
    out = {TRUTH_KIND_KEY: TRUTH_KIND_REFERENCE, "truth.source": source}
    for key, value in zip(TRUTH_SIGMA_KEYS, sigmas):
        if value is not None and not (np.isfinite(value) and value >= 0):
            raise IngestError(f"{key}: a stated uncertainty must be a finite number >= 0, got {value!r}")
        out[key] = "unstated" if value is None else repr(float(value))
    return out


def ingest_info(body: Body, *, source: str, name: str, truth_source: str, position_sigma_m: float | None = None,
                attitude_sigma_rad: float | None = None, gain_e_per_dn: float | None = None, bias_dn: float | None = None,
                saturation_dn: float | None = None, law: ReflectanceLaw | None = None,
                extra: dict[str, str] | None = None) -> DatasetInfo:
    """File metadata of an ingested dataset: the body, ``generator = "opnav ingest SOURCE"``, the truth's
    provenance (a reconstructed reference from ``truth_source``), and when given the sensor gain/bias
    (``gain_e_per_dn``/``bias_dn``, read by replay's noise model), its saturation level (``saturation_dn``, read by
    the extraction) and the body's reflectance law."""
    meta = reference_truth_metadata(truth_source, position_sigma_m=position_sigma_m, attitude_sigma_rad=attitude_sigma_rad)
    for key, value, positive in (("gain_e_per_dn", gain_e_per_dn, True), ("bias_dn", bias_dn, False),
                                 ("saturation_dn", saturation_dn, True)):
        if value is None:
            continue
        if not np.isfinite(value) or (positive and value <= 0):
            raise IngestError(f"{key}: must be a finite{' positive' if positive else ''} number, got {value!r}")
        meta[key] = repr(float(value))
    if law is not None:
        meta.update(law_metadata(law))
    meta.update(extra or {})
    return DatasetInfo(body=body.name, radii_m=body.radii_m, gm=body.gm, scenario=name,
                       generator=f"opnav ingest {source} {opnav.__version__}", extra=meta)
