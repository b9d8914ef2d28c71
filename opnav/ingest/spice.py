"""SPICE kernels → frame geometry (spiceypy): a meta-kernel, the observer, target and camera frame, and a frame
list (image, time) → dataset frames.

At each frame's epoch ``et`` (TDB seconds past J2000, from the frame's UTC via the LSK):

- camera position: ``spkezr(target, et, "J2000", abcorr, observer)`` — the target's state seen from the
  observer (SPK) — negated: the camera relative to the target centre, inertial (J2000 = ICRF axes), m;
- camera attitude: ``pxform("J2000", camera_frame, et)`` = R_cam_from_inertial (CK, with the SCLK that maps
  ``et`` to the spacecraft clock, plus FK frames to the camera frame);
- body orientation: ``pxform("J2000", body_frame, et − lt)`` (PCK, or FK/CK for other body frames), at the
  epoch the light left the target (lt = one-way light time; 0 with ``abcorr = "NONE"``);
- Sun: ``spkpos("SUN", et − lt, "J2000", abcorr, target)`` (SPK): direction and distance from the target;
- radii (``BODY<id>_RADII``) and GM (``BODY<id>_GM``, else the catalogue's) from the PCK text kernel;
- intrinsics from the IK when it has them (:func:`ik_camera`), else a camera file.

The aberration correction ``abcorr`` (default ``"LT+S"``: light time and stellar aberration, the apparent
geometry the image shows) is recorded in the dataset metadata (``spice.abcorr``).  The camera frame must
follow opnav's camera convention (+z boresight, +x along columns, +y along rows); an instrument frame that
does not (Cassini ISS: +x, +y opposite to sample and line) is given one by a small FK frame relative to it
(``README.md``, "Real data").
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import spiceypy as sp
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation
from spiceypy.utils.exceptions import SpiceyError

from opnav.bodies import BODIES, Body
from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame
from opnav.ingest.common import FrameGeometry, IngestError, ingest_info, make_frame, ns_to_utc
from opnav.ingest.table import Row, read_rows

ABCORRS = ("NONE", "LT", "LT+S", "CN", "CN+S")
"""SPICE aberration corrections accepted (reception); ``LT+S`` is the default."""

FRAME_LIST_COLUMNS = ("image", "time_utc", "t_ns", "exposure_s")
"""Columns of a SPICE frame list: the geometry comes from the kernels."""


@dataclass(frozen=True)
class SpiceOptions:
    """Which kernels and names give the geometry.

    Attributes
    ----------
    kernels : Path
        Meta-kernel (``.tm``) or single kernel; its paths are resolved by SPICE (``PATH_VALUES``).
    observer : str
        SPICE name or ID of the spacecraft carrying the camera.
    target : str
        SPICE name of the imaged body.
    camera_frame : str
        SPICE frame of the camera, in opnav's convention (+z boresight, +x columns, +y rows).
    body_frame : str or None
        Body-fixed frame; None = ``IAU_<TARGET>``.
    abcorr : str
        Aberration correction, one of :data:`ABCORRS`; default ``LT+S`` (apparent geometry).
    body_name : str or None
        Catalogue name to record (default: the target's name).
    """

    kernels: Path
    observer: str
    target: str
    camera_frame: str
    body_frame: str | None = None
    abcorr: str = "LT+S"
    body_name: str | None = None

    def __post_init__(self) -> None:
        if self.abcorr not in ABCORRS:
            raise IngestError(f"abcorr {self.abcorr!r}: use one of {', '.join(ABCORRS)}")

    @property
    def body_frame_name(self) -> str:
        return self.body_frame or f"IAU_{self.target.upper()}"


def _spice_message(exc: SpiceyError) -> str:
    text = " ".join(str(getattr(exc, "long", "") or exc).split())
    short = getattr(exc, "short", "")
    return f"{short} {text}".strip()


@contextmanager
def loaded(kernels: Path) -> Iterator[None]:
    """Furnish ``kernels`` for the duration of the block (then unload them again; SPICE's pool is global)."""
    kernels = Path(kernels)
    if not kernels.is_file():
        raise IngestError(f"{kernels}: no such kernel or meta-kernel")
    sp.reset()
    try:
        sp.furnsh(str(kernels))
    except SpiceyError as exc:
        sp.unload(str(kernels))
        raise IngestError(f"{kernels}: the kernels could not be loaded: {_spice_message(exc)}") from None
    try:
        yield
    finally:
        sp.unload(str(kernels))
        sp.reset()


def _call(where: str, what: str, fn: Callable, *args):
    """``fn(*args)``, a SPICE error becoming an IngestError naming ``where`` and what was being computed."""
    try:
        return fn(*args)
    except SpiceyError as exc:
        raise IngestError(f"{where}: {what}: {_spice_message(exc)}") from None


def et_from_ns(t_ns: int, *, where: str) -> float:
    """TDB seconds past J2000 of a UTC time in ns since the Unix epoch (needs the LSK)."""
    seconds, nanos = divmod(int(t_ns), 1_000_000_000)
    whole = ns_to_utc(seconds * 1_000_000_000)[:19]
    return _call(where, "UTC → ET (is a leapseconds kernel, LSK, loaded?)", sp.str2et, whole) + nanos * 1e-9


def target_body(options: SpiceOptions, *, where: str) -> Body:
    """The target as a Body: radii (and GM when present) from the PCK, the rest from the catalogue."""
    try:
        code = sp.bodn2c(options.target)
    except SpiceyError:
        raise IngestError(f"{where}: unknown target {options.target!r}: SPICE has no NAIF ID for it "
                          "(a NAIF_BODY_NAME/NAIF_BODY_CODE pair in an FK, or a built-in name)") from None
    if not sp.bodfnd(code, "RADII"):
        raise IngestError(f"{where}: no radii for target {options.target!r}: variable BODY{code}_RADII is missing "
                          "(load a PCK text kernel)")
    radii = tuple(float(r) * 1e3 for r in _call(where, "target radii (PCK)", sp.bodvcd, code, "RADII", 3)[1])
    name = options.body_name or options.target.capitalize()
    known = BODIES.get(name.lower())
    gm = float(sp.bodvcd(code, "GM", 1)[1][0]) * 1e9 if sp.bodfnd(code, "GM") else (known.gm if known else 0.0)
    if known is None:
        return Body(name, radii, gm)
    return Body(known.name, radii, gm, known.j2, known.reference_radius_m, known.naif_id, known.self_luminous)


def _pool(name: str) -> NDArray[np.float64] | None:
    try:
        sp.dtpool(name)
    except SpiceyError:
        return None
    return np.asarray(sp.gdpool(name, 0, 16), dtype=np.float64)


def ik_camera(options: SpiceOptions, *, where: str) -> Camera | None:
    """The camera from the instrument kernel of ``camera_frame`` (instrument ID = the frame's ID), when it has
    ``INS<id>_FOCAL_LENGTH`` (mm) with ``INS<id>_PIXEL_SIZE`` (µm per pixel, one value or x y) or
    ``INS<id>_PIXEL_PITCH`` (mm), and ``INS<id>_PIXEL_SAMPLES``/``_PIXEL_LINES`` (width, height); the principal
    point is ``INS<id>_FOV_CENTER_PIXEL`` (zero-based sample, line; default the image centre).  No distortion.
    None when the IK lacks these."""
    code = sp.namfrm(options.camera_frame)
    if code == 0:
        raise IngestError(f"{where}: unknown camera frame {options.camera_frame!r} (define it in an FK)")
    prefix = f"INS{code}_"
    focal, size, pitch = _pool(prefix + "FOCAL_LENGTH"), _pool(prefix + "PIXEL_SIZE"), _pool(prefix + "PIXEL_PITCH")
    samples, lines = _pool(prefix + "PIXEL_SAMPLES"), _pool(prefix + "PIXEL_LINES")
    if focal is None or (size is None and pitch is None) or samples is None or lines is None:
        return None
    pixel_mm = pitch if pitch is not None else size / 1000.0
    px, py = (float(pixel_mm[0]), float(pixel_mm[-1]))
    width, height = int(samples[0]), int(lines[0])
    centre = _pool(prefix + "FOV_CENTER_PIXEL")
    cx, cy = (centre[0], centre[1]) if centre is not None else ((width - 1) / 2.0, (height - 1) / 2.0)
    try:
        return Camera(float(focal[0]) / px, float(focal[0]) / py, float(cx), float(cy), width, height)
    except ValueError as exc:
        raise IngestError(f"{where}: the IK of {options.camera_frame!r} gives no valid camera ({exc})") from None


def spice_geometry(t_ns: int, options: SpiceOptions, camera: Camera, exposure_s: float, *, where: str) -> FrameGeometry:
    """The geometry of one frame from the loaded kernels (module docstring for the calls and frames)."""
    et = et_from_ns(t_ns, where=where)
    o = options
    state, lt = _call(where, f"camera position (SPK: {o.target} seen from {o.observer})", sp.spkezr, o.target, et, "J2000",
                      o.abcorr, o.observer)
    R_cam_from_inertial = _call(where, f"camera attitude (CK + SCLK + FK: J2000 → {o.camera_frame})", sp.pxform, "J2000",
                                o.camera_frame, et)
    et_target = et if o.abcorr == "NONE" else et - lt  # SPICE returns the geometric light time even without correction
    R_body_from_inertial = _call(where, f"body orientation (PCK: J2000 → {o.body_frame_name})", sp.pxform, "J2000",
                                 o.body_frame_name, et_target)
    sun, _ = _call(where, f"Sun position (SPK: SUN seen from {o.target})", sp.spkpos, "SUN", et_target, "J2000", o.abcorr,
                   o.target)
    state = np.asarray(state, dtype=np.float64) * 1e3
    sun = np.asarray(sun, dtype=np.float64) * 1e3
    distance = float(np.linalg.norm(sun))
    return FrameGeometry(
        t_ns=int(t_ns),
        camera=camera,
        exposure_s=exposure_s,
        q_inertial_from_cam=Rotation.from_matrix(np.asarray(R_cam_from_inertial).T).as_quat(),
        q_inertial_from_body=Rotation.from_matrix(np.asarray(R_body_from_inertial).T).as_quat(),
        sun_dir_inertial=sun / distance,
        sun_distance_m=distance,
        position_m=-state[:3],
        velocity_mps=-state[3:],
    )


def spice_metadata(options: SpiceOptions) -> dict[str, str]:
    """``opnav.extra`` keys recording where the SPICE geometry came from and which corrections were used."""
    return {"spice.kernels": Path(options.kernels).name, "spice.observer": options.observer, "spice.target": options.target,
            "spice.camera_frame": options.camera_frame, "spice.body_frame": options.body_frame_name,
            "spice.abcorr": options.abcorr}


def spice_setup(options: SpiceOptions, camera: Camera | None, *, where: str) -> tuple[Body, Camera]:
    """The target body and the camera (the given one, else the IK's) from the kernels."""
    with loaded(options.kernels):
        body = target_body(options, where=where)
        ik = ik_camera(options, where=where)
    camera = camera or ik
    if camera is None:
        raise IngestError(f"{where}: no camera: the IK of {options.camera_frame!r} has no INS<id>_FOCAL_LENGTH/"
                          "PIXEL_SIZE/PIXEL_SAMPLES/PIXEL_LINES, and no camera file was given")
    return body, camera


def spice_frames(frame_list: Path, options: SpiceOptions, read_image: Callable[[Path], NDArray], *,
                 camera: Camera | None = None, exposure_s: float | None = None, **meta) -> tuple[DatasetInfo, Iterator[Frame]]:
    """Metadata and lazy frames of a frame list (columns :data:`FRAME_LIST_COLUMNS`; images relative to it)
    with geometry from the kernels; ``meta`` goes to :func:`opnav.ingest.common.ingest_info`.

    Raises
    ------
    IngestError
        Kernels missing or unloadable, unknown target or frame, a time the kernels do not cover, an image
        whose size disagrees with the camera; the message names the file, the frame and what is missing.
    """
    frame_list = Path(frame_list)
    body, camera = spice_setup(options, camera, where=str(options.kernels))
    info = ingest_info(body, source="spice", name=frame_list.stem, extra=spice_metadata(options),
                       truth_source=f"SPICE kernels {Path(options.kernels).name}, abcorr {options.abcorr}", **meta)
    return info, _frames(frame_list, options, body, camera, read_image, exposure_s)


def _frames(frame_list: Path, options: SpiceOptions, body: Body, camera: Camera, read_image, exposure_s) -> Iterator[Frame]:
    with loaded(options.kernels):
        for index, cells in enumerate(read_rows(frame_list)):
            name = cells.get("image")
            row = Row(cells, f"{frame_list}: row {index + 1} (image {name!r})", columns=FRAME_LIST_COLUMNS)
            t_ns = row.time_ns()
            where = f"{row.where} at {ns_to_utc(t_ns)} UTC"
            exposure = row.number("exposure_s", exposure_s)
            geometry = spice_geometry(t_ns, options, camera, exposure, where=where)
            if name is None:
                raise IngestError(f"{where}: column 'image' is missing")
            try:
                image = read_image(frame_list.parent / str(name))
            except ValueError as exc:
                raise IngestError(f"{where}: {exc}") from None
            yield make_frame(index, image, geometry, body, where=where)
