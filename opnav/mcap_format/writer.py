"""Write opnav datasets: Frames to MCAP messages (protobuf, zstd chunks) plus metadata records.

Every message of one exposure gets log_time = publish_time = ``frame.t_ns`` and a header
timestamp equal to it; the reader groups an exposure back together by that time.  The topic
table and the transform directions are in :mod:`opnav.mcap_format.schemas` and
``datasets/README.md``.
"""

from __future__ import annotations

import json
import os
import tempfile
import zlib
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema

import opnav
from opnav.frame import DatasetInfo, Frame, rotation_from_quat
from opnav.mcap_format import schemas as s

DEFAULT_CHUNK_SIZE = 1 << 20  # bytes; below one 1024² mono16 image, so chunks close at frame ends

UNITS: dict[str, str] = {
    "time": "integer ns since the Unix epoch (UTC, leap seconds ignored), mid-exposure",
    "length": "m",
    "velocity": "m/s",
    "angle": "rad",
    "pixel": "px; (u, v) = (column, row), centre of the top-left pixel at (0, 0)",
    "image": "digital numbers, uint16 little-endian (mono16)",
    "gm": "m^3/s^2",
    "exposure": "s",
    "flux": "electrons",
    "quaternion": "(x, y, z, w), scalar last",
}

FRAMES: dict[str, str] = {
    s.FRAME_INERTIAL: "body-centred, ICRF/J2000 equatorial axes",
    s.FRAME_CAMERA: "measured camera frame: +z boresight, +x along +u (columns), +y along +v (rows)",
    s.FRAME_CAMERA_TRUE: "true camera frame, origin at the spacecraft, same axes convention as camera",
    s.FRAME_BODY: "body-fixed principal axes of the ellipsoid (radii x, y, z)",
    "transforms": "foxglove.FrameTransform = pose of child in parent: p_parent = R(rotation) p_child + translation",
    s.ATTITUDE.name: "inertial <- camera: rotation = q_inertial_from_cam (measured), translation 0",
    s.BODY_ORIENTATION.name: "inertial <- body: rotation = q_inertial_from_body, translation 0",
    s.TRUTH_POSE.name: "inertial <- camera_true: rotation = true q_inertial_from_cam, translation = true position, m",
}


def _stamp(msg: Any, t_ns: int) -> Any:
    """Set ``msg.timestamp`` (google.protobuf.Timestamp) to ``t_ns`` and return ``msg``."""
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(t_ns, 1_000_000_000)
    return msg


def _vec3(v: Any) -> Any:
    x, y, z = (float(c) for c in v)
    return s.Vector3(x=x, y=y, z=z)


def _transform(topic: str, t_ns: int, q_xyzw: Any, translation: Any = (0.0, 0.0, 0.0)) -> s.FrameTransform:
    parent, child = s.TRANSFORM_FRAMES[topic]
    qx, qy, qz, qw = (float(c) for c in q_xyzw)
    tx, ty, tz = (float(c) for c in translation)
    msg = s.FrameTransform(parent_frame_id=parent, child_frame_id=child)
    _stamp(msg, t_ns)
    msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = qx, qy, qz, qw
    msg.translation.x, msg.translation.y, msg.translation.z = tx, ty, tz
    return msg


def _check_frame(frame: Frame) -> None:
    """Raise ValueError naming the frame if it cannot be stored faithfully."""
    where = f"frame {frame.index} (t_ns={frame.t_ns})"
    if not isinstance(frame.t_ns, (int, np.integer)) or not 0 <= frame.t_ns < 2**63:
        raise ValueError(f"{where}: t_ns must be an integer in [0, 2**63) (ns since the Unix epoch)")
    image = frame.image
    if not isinstance(image, np.ndarray) or image.dtype != np.uint16 or image.ndim != 2:
        raise ValueError(f"{where}: image must be a 2-D uint16 array, got {getattr(image, 'dtype', type(image))}")
    if image.shape != (frame.camera.height, frame.camera.width):
        raise ValueError(
            f"{where}: image shape {image.shape} disagrees with the camera size "
            f"{frame.camera.width}x{frame.camera.height} (W x H)"
        )
    if not (np.isfinite(frame.exposure_s) and frame.exposure_s > 0):
        raise ValueError(f"{where}: exposure_s must be positive and finite, got {frame.exposure_s!r}")
    rotation_from_quat(frame.q_inertial_from_cam, what=f"{where} q_inertial_from_cam")
    rotation_from_quat(frame.q_inertial_from_body, what=f"{where} q_inertial_from_body")
    sun = np.asarray(frame.sun_dir_inertial, dtype=np.float64)
    if sun.shape != (3,) or not np.all(np.isfinite(sun)) or abs(np.linalg.norm(sun) - 1.0) > 1e-6:
        raise ValueError(f"{where}: sun_dir_inertial must be a finite unit 3-vector, got {sun.tolist()!r}")
    if frame.truth is not None:
        truth = frame.truth
        rotation_from_quat(truth.q_inertial_from_cam, what=f"{where} truth.q_inertial_from_cam")
        for name, shape in (
            ("position_m", (3,)),
            ("velocity_mps", (3,)),
            ("body_center_cam_m", (3,)),
            ("center_px", (2,)),
            ("limb_conic", (3, 3)),
        ):
            if np.shape(getattr(truth, name)) != shape:
                raise ValueError(f"{where}: truth.{name} must have shape {shape}, got {np.shape(getattr(truth, name))}")
        if (truth.crlb_center_cov_px2 is None) != (truth.crlb_radius_sigma_px is None):
            raise ValueError(f"{where}: truth.crlb_center_cov_px2 and truth.crlb_radius_sigma_px must be given together")
        if truth.crlb_center_cov_px2 is not None:
            cov = np.asarray(truth.crlb_center_cov_px2, dtype=np.float64)
            if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
                raise ValueError(f"{where}: truth.crlb_center_cov_px2 must be a finite (2, 2) array, got {cov.tolist()!r}")
            if not (np.isfinite(truth.crlb_radius_sigma_px) and truth.crlb_radius_sigma_px > 0):
                raise ValueError(f"{where}: truth.crlb_radius_sigma_px must be > 0, got {truth.crlb_radius_sigma_px!r}")
        stars = truth.stars
        if stars is not None:
            n = np.shape(stars.flux_e)[0] if np.ndim(stars.flux_e) == 1 else -1
            expected = {"uv_px": (n, 2), "flux_e": (n,), "dir_inertial": (n, 3), "magnitude": (n,)}
            for name, shape in expected.items():
                if np.shape(getattr(stars, name)) != shape:
                    raise ValueError(
                        f"{where}: truth.stars.{name} must have shape {shape} (N stars), got {np.shape(getattr(stars, name))}"
                    )


def frame_messages(frame: Frame) -> list[tuple[str, Any]]:
    """The (topic, protobuf message) pairs of one exposure, in write order (image last).

    Pure function; it does not validate (``DatasetWriter.write`` does).  All header timestamps
    equal ``frame.t_ns``.
    """
    t = frame.t_ns
    cam = frame.camera
    calibration = s.CameraCalibration(
        frame_id=s.FRAME_CAMERA,
        width=cam.width,
        height=cam.height,
        distortion_model=s.DISTORTION_MODEL,
        D=list(cam.dist),
        K=[float(k) for k in cam.K.ravel()],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )
    _stamp(calibration, t)
    exposure = s.Exposure(frame_index=int(frame.index), exposure_s=float(frame.exposure_s))
    _stamp(exposure, t)
    sun = s.SunDirection(frame_id=s.FRAME_INERTIAL, direction=_vec3(frame.sun_dir_inertial), distance_m=float(frame.sun_distance_m))
    _stamp(sun, t)
    messages: list[tuple[str, Any]] = [
        (s.CALIBRATION.name, calibration),
        (s.ATTITUDE.name, _transform(s.ATTITUDE.name, t, frame.q_inertial_from_cam)),
        (s.EXPOSURE.name, exposure),
        (s.BODY_ORIENTATION.name, _transform(s.BODY_ORIENTATION.name, t, frame.q_inertial_from_body)),
        (s.SUN.name, sun),
    ]
    truth = frame.truth
    if truth is not None:
        messages.append((s.TRUTH_POSE.name, _transform(s.TRUTH_POSE.name, t, truth.q_inertial_from_cam, truth.position_m)))
        u, v = (float(c) for c in truth.center_px)
        state = s.TruthState(
            frame_id=s.FRAME_INERTIAL,
            position_m=_vec3(truth.position_m),
            velocity_mps=_vec3(truth.velocity_mps),
            body_center_cam_m=_vec3(truth.body_center_cam_m),
            center_px=s.PixelPoint(u=u, v=v),
            limb_conic=np.asarray(truth.limb_conic, dtype=np.float64).ravel().tolist(),
            apparent_radius_rad=float(truth.apparent_radius_rad),
        )
        if truth.crlb_center_cov_px2 is not None:
            state.crlb.center_cov_px2.extend(np.asarray(truth.crlb_center_cov_px2, dtype=np.float64).ravel().tolist())
            state.crlb.radius_sigma_px = float(truth.crlb_radius_sigma_px)
        _stamp(state, t)
        messages.append((s.TRUTH_STATE.name, state))
        if truth.stars is not None:
            st = truth.stars
            uv = np.asarray(st.uv_px, dtype=np.float64).reshape(-1, 2)
            d = np.asarray(st.dir_inertial, dtype=np.float64).reshape(-1, 3)
            stars = s.StarTruth(
                u_px=uv[:, 0].tolist(),
                v_px=uv[:, 1].tolist(),
                flux_e=np.asarray(st.flux_e, dtype=np.float64).tolist(),
                dir_x=d[:, 0].tolist(),
                dir_y=d[:, 1].tolist(),
                dir_z=d[:, 2].tolist(),
                magnitude=np.asarray(st.magnitude, dtype=np.float64).tolist(),
            )
            _stamp(stars, t)
            messages.append((s.TRUTH_STARS.name, stars))
    image = s.RawImage(
        frame_id=s.FRAME_CAMERA,
        width=cam.width,
        height=cam.height,
        encoding=s.IMAGE_ENCODING,
        step=2 * cam.width,
        data=np.ascontiguousarray(frame.image, dtype="<u2").tobytes(),
    )
    _stamp(image, t)
    messages.append((s.IMAGE.name, image))
    return messages


def metadata_records(info: DatasetInfo) -> dict[str, dict[str, str]]:
    """The MCAP metadata records (name → string map) describing a dataset; floats as exact reprs."""
    if not isinstance(info, DatasetInfo):
        raise TypeError(f"info must be a DatasetInfo, got {type(info).__name__}")
    radii = tuple(float(r) for r in info.radii_m)
    if len(radii) != 3:
        raise ValueError(f"DatasetInfo.radii_m must have three values, got {info.radii_m!r}")
    for key, value in info.extra.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(f"DatasetInfo.extra must map str to str, got {key!r}: {type(value).__name__}")
    extra = {k: v for k, v in info.extra.items() if k != s.SCENARIO_TOML_KEY}
    scenario = {"name": info.scenario, "epoch_utc": info.epoch_utc}
    if s.SCENARIO_TOML_KEY in info.extra:
        scenario["toml"] = info.extra[s.SCENARIO_TOML_KEY]
    records = {
        s.META_GENERATOR: {
            "format_version": s.FORMAT_VERSION,
            "generator": info.generator,
            "opnav_version": opnav.__version__,
            "seed": str(int(info.seed)),
        },
        s.META_BODY: {
            "name": info.body,
            "radius_x_m": repr(radii[0]),
            "radius_y_m": repr(radii[1]),
            "radius_z_m": repr(radii[2]),
            "gm_m3_s2": repr(float(info.gm)),
        },
        s.META_SCENARIO: scenario,
        s.META_FRAMES: dict(FRAMES),
        s.META_UNITS: dict(UNITS),
        s.META_EXTRA: extra,
    }
    return records | {s.META_INTEGRITY: integrity_record(records)}


def integrity_record(records: dict[str, dict[str, str]]) -> dict[str, str]:
    """The ``opnav.integrity`` metadata record: each record's name to its CRC-32 (see :func:`metadata_crc`)."""
    return {name: metadata_crc(data) for name, data in records.items()}


def metadata_crc(data: dict[str, str]) -> str:
    """CRC-32 of one metadata record's map, as 8 lower-case hex digits: zlib's crc32 of the UTF-8 of
    its compact JSON with sorted keys (``json.dumps(data, sort_keys=True, ensure_ascii=False,
    separators=(",", ":"))``), the definition in datasets/README.md."""
    text = json.dumps(data, sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    return f"{zlib.crc32(text.encode('utf-8')):08x}"


class DatasetWriter:
    """Context manager writing Frames to an open binary file as an opnav MCAP dataset.

    The metadata records go first (so a reader of a truncated file still finds them); each
    :meth:`write` appends one exposure; leaving the ``with`` block normally writes the MCAP
    summary and footer.  On an exception the file is left unfinished (use
    :func:`write_dataset` for an atomic file).

    Parameters
    ----------
    f : binary file object, open for writing
    info : DatasetInfo
    chunk_size : int, optional
        MCAP chunk size, bytes (zstd-compressed chunks).  A chunk is the unit of loss when a
        file is damaged.
    """

    def __init__(self, f: IO[bytes], info: DatasetInfo, *, chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
        records = metadata_records(info)
        self._writer = McapWriter(
            f, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True
        )
        self._writer.start(profile="", library=f"opnav {opnav.__version__}")
        for name, data in records.items():
            self._writer.add_metadata(name, data)
        self._channels: dict[str, int] = {}
        self._finished = False
        self._last_t_ns: int | None = None
        self.frames_written = 0

    def write(self, frame: Frame) -> None:
        """Validate one Frame (ValueError naming it if bad) and append its messages."""
        _check_frame(frame)
        if self._last_t_ns is not None and frame.t_ns <= self._last_t_ns:
            raise ValueError(
                f"frame {frame.index}: t_ns={frame.t_ns} is not after the previous frame's {self._last_t_ns}; "
                "exposure times must increase strictly"
            )
        t = int(frame.t_ns)
        for topic, message in frame_messages(frame):
            self._writer.add_message(self._channel(topic, message), log_time=t, data=message.SerializeToString(), publish_time=t)
        self._last_t_ns = t
        self.frames_written += 1

    def _channel(self, topic: str, message: Any) -> int:
        if topic not in self._channels:
            schema_id = register_schema(self._writer, type(message))
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=schema_id)
        return self._channels[topic]

    def finish(self) -> None:
        """Write the summary and footer (idempotent)."""
        if not self._finished:
            self._writer.finish()
        self._finished = True

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc_type is None:
            self.finish()


MCAP_MAGIC = b"\x89MCAP0\r\n"
UNFINISHED_MAGIC = b"\x89OPNAV.\n"  # the temporary file's first bytes until it is complete


def _set_magic(f: IO[bytes], magic: bytes) -> None:
    """Overwrite the file's first 8 bytes (the writer's CRCs cover the standard magic, not these bytes)."""
    end = f.tell()
    f.seek(0)
    f.write(magic)
    f.seek(end)


def write_dataset(
    path: str | os.PathLike[str], info: DatasetInfo, frames: Iterable[Frame], *, chunk_size: int = DEFAULT_CHUNK_SIZE
) -> int:
    """Write a dataset atomically and return the number of frames written.

    Parameters
    ----------
    path : str or path-like
        Output ``.mcap`` file; its directory must exist.  An existing file is replaced only on
        success.
    info : DatasetInfo
        File metadata (body, scenario, seed, ...); ``info.extra["scenario_toml"]`` goes to the
        ``opnav.scenario`` record as ``toml``.
    frames : iterable of Frame
        Exposures in strictly increasing ``t_ns``; consumed lazily (one frame in memory at a time).
    chunk_size : int, optional
        MCAP chunk size, bytes.

    Returns
    -------
    int
        Number of frames written.

    Raises
    ------
    ValueError
        A frame that cannot be stored faithfully (message names the frame index and time).
    FileNotFoundError
        The output directory does not exist.

    Notes
    -----
    The data go to a temporary file in the destination directory, which is fsynced and renamed
    onto ``path`` only when complete (until then its first bytes are not the MCAP magic, so a
    temporary file left by a killed process is not taken for a dataset); on any exception (including one raised by the ``frames``
    iterable) the temporary file is removed and nothing new appears at ``path``.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"output directory {str(path.parent)!r} for {str(path)!r} does not exist")
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            with DatasetWriter(f, info, chunk_size=chunk_size) as writer:
                _set_magic(f, UNFINISHED_MAGIC)  # a killed writer's temporary file does not open as a dataset
                for frame in frames:
                    writer.write(frame)
            _set_magic(f, MCAP_MAGIC)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp_name, 0o644)  # mkstemp creates 0600
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return writer.frames_written
