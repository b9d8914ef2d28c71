"""Read opnav datasets: stream MCAP messages, group them by log time into Frames, survive damage.

Reading strategy
----------------
1. Indexed path: ``mcap.reader.make_reader`` (CRCs validated) with
   ``mcap_protobuf.decoder.DecoderFactory`` and ``iter_decoded_messages(log_time_order=True)``
   over the known topics.  The library reads one chunk at a time, so memory stays bounded by a
   chunk plus one frame.
2. Recovery path, used when the file has no readable summary (truncated tail, damaged footer)
   or when the indexed path hits damage (a chunk failing its CRC or decompression, a message
   that does not decode): a sequential pass that cuts the file into records by their length
   prefixes (so damage inside one record cannot misalign the rest), unpacks chunk by chunk
   (``mcap.stream_reader.breakup_chunk`` with the CRC check), decodes message by message, notes
   each damaged chunk (and, from the message indexes that follow it, the exposure times it
   held) and stops cleanly at a truncated record.  It resumes after the last exposure the indexed path already delivered.
   It relies on the file's messages being in non-decreasing log time, as the writer makes them.

Messages with the same log time form one exposure.  An exposure that is incomplete, damaged or
inconsistent becomes a :class:`~opnav.mcap_format.errors.SkippedFrame` whose reason names the
file, the topic and the log time; every intact exposure is still yielded.
"""

from __future__ import annotations

import io
import struct
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, breakup_chunk
from mcap.summary import Summary
from mcap_protobuf.decoder import DecoderFactory

from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame, FrameTruth, StarTruth, rotation_from_quat
from opnav.mcap_format import schemas as s
from opnav.mcap_format.errors import DatasetError, DatasetWarning, SkippedFrame

MCAP_MAGIC = b"\x89MCAP0\r\n"
# What damaged bytes can raise inside the mcap, zstandard and protobuf libraries.
_READ_ERRORS = (McapError, ValueError, KeyError, IndexError, struct.error, EOFError, zstandard.ZstdError, DecodeError)
_IMAGE_ENCODINGS = ("mono16", "16UC1")  # foxglove documents 16UC1 as the same layout
_UNIT_TOL = 1e-6


@dataclass
class _Msg:
    """One message as read: decoded protobuf or the reason it could not be decoded."""

    topic: str
    schema_name: str
    log_time: int
    publish_time: int
    decoded: Any = None
    error: str = ""


@dataclass
class _Damage:
    """Lost file content: the exposure times it held (from the message indexes after a damaged
    chunk), else the chunk's declared time range; ``to_end``: the rest of the file is unreadable."""

    reason: str
    lost_times: set[int] = field(default_factory=set)
    t_range: tuple[int, int] | None = None
    to_end: bool = False

    def covers(self, t: int) -> bool:
        if self.lost_times:
            return t in self.lost_times
        return self.t_range is not None and self.t_range[0] <= t <= self.t_range[1]


class _Truncated(Exception):
    pass


@dataclass
class _Restart:
    """The indexed path failed; the recovery pass starts from the top of the file."""

    reason: str


@dataclass(frozen=True)
class _Index:
    """What the reader keeps of the MCAP summary (not the per-chunk indexes, which grow with the file)."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    message_counts: dict[int, int]
    n_chunks: int

    @classmethod
    def of(cls, summary: Summary) -> _Index:
        counts = dict(summary.statistics.channel_message_counts) if summary.statistics else {}
        return cls(dict(summary.schemas), dict(summary.channels), counts, len(summary.chunk_indexes))


class _BadMessage(Exception):
    def __init__(self, topic: str, text: str) -> None:
        super().__init__(text)
        self.topic = topic
        self.text = text


class DatasetReader:
    """Iterate the Frames of an opnav MCAP dataset in time order, streaming.

    Memory: one chunk plus one exposure, and the mcap library's chunk index (about 1 KiB per
    chunk) while iterating; frames are not retained.

    Parameters
    ----------
    path : str or path-like
        The ``.mcap`` file.

    Attributes
    ----------
    info : DatasetInfo
        File metadata, parsed from the MCAP metadata records.
    skipped : list of SkippedFrame
        Exposures (and damaged stretches) that could not be read, filled as iteration proceeds.
    frames_read : int
        Frames yielded so far in the current iteration.
    ignored_topics : dict of str to int
        Unknown topics and how many of their messages were ignored (each also warns once).

    Raises
    ------
    DatasetError
        At construction, if the file is missing, is not MCAP, or lacks the opnav metadata.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DatasetError(f"{self.path}: no such file")
        self._size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            head = f.read(MAGIC_SIZE)
            if head != MCAP_MAGIC:
                raise DatasetError(f"{self.path}: not an MCAP file (starts with {head!r}, expected {MCAP_MAGIC!r})")
            summary, self._summary_problem = self._read_summary(f)
            records = self._read_metadata(f, summary)
        self._index = _Index.of(summary) if summary is not None else None
        self.info = _parse_info(self.path, records)
        self.skipped: list[SkippedFrame] = []
        self.frames_read = 0
        self.ignored_topics: dict[str, int] = {}
        self._recovered = False

    # ------------------------------------------------------------------ file level
    def _read_summary(self, f: IO[bytes]) -> tuple[Summary | None, str]:
        """Summary section, or None with the reason it is unusable ("" when the file has none)."""
        f.seek(-MAGIC_SIZE, 2)
        if self._size < 2 * MAGIC_SIZE or f.read(MAGIC_SIZE) != MCAP_MAGIC:
            return None, f"{self.path}: no closing MCAP magic (file truncated?); reading sequentially"
        try:
            f.seek(0)
            summary = make_reader(f).get_summary()
        except _READ_ERRORS as exc:
            return None, f"{self.path}: unreadable summary section ({exc}); reading sequentially"
        return summary, ""

    def _read_metadata(self, f: IO[bytes], summary: Summary | None) -> dict[str, dict[str, str]]:
        wanted = {s.META_BODY, s.META_FRAMES, s.META_UNITS, s.META_SCENARIO, s.META_GENERATOR, s.META_EXTRA}
        records: dict[str, dict[str, str]] = {}
        if summary is not None and summary.metadata_indexes:
            f.seek(0)
            try:
                for record in make_reader(f).iter_metadata():
                    records[record.name] = dict(record.metadata)
                return records
            except _READ_ERRORS:
                records.clear()  # damaged index: fall through to the sequential scan
        try:
            for _, _, record, _ in _framed_records(f, self._size):
                if isinstance(record, Metadata):
                    records[record.name] = dict(record.metadata)
                    if wanted <= records.keys():
                        break
        except _Truncated:
            pass  # damage after the metadata is the frame reader's business; missing records are reported below
        return records

    # ------------------------------------------------------------------ iteration
    def __iter__(self) -> Iterator[Frame]:
        self.skipped = []
        self.frames_read = 0
        self.ignored_topics = {}
        self._recovered = False
        group_t: int | None = None  # log time of the exposure being collected
        group: dict[str, list[_Msg]] = {}
        done_t = -1  # log time of the last exposure already turned into a Frame or a SkippedFrame
        replay_until = -1  # after a restart, messages up to this time were handled before it
        damaged: list[_Damage] = []

        def flush(tail: str = "") -> Frame | None:
            nonlocal done_t
            if group_t is None:
                return None
            result = self._assemble(group_t, group, _damage_reason(damaged, group_t))
            done_t = group_t
            if isinstance(result, SkippedFrame):
                if tail:  # the file ended inside this exposure
                    result = SkippedFrame(result.t_ns, result.index, result.topic, f"{tail}; {result.reason}")
                self.skipped.append(result)
                return None
            self.frames_read += 1
            return result

        tail = ""
        for event in self._events():
            if isinstance(event, _Restart):
                warnings.warn(event.reason, DatasetWarning, stacklevel=2)
                self._recovered = True
                group_t, group = None, {}
                replay_until = done_t
            elif isinstance(event, _Damage):
                warnings.warn(event.reason, DatasetWarning, stacklevel=2)
                if event.to_end or (not event.lost_times and event.t_range is None):
                    self.skipped.append(SkippedFrame(None, None, "", event.reason))
                    if event.to_end:
                        tail = event.reason
                        break
                    continue
                damaged.append(event)
                for t in sorted(event.lost_times):
                    if t <= done_t or (group_t is not None and t <= group_t):
                        continue
                    frame = flush()
                    if frame is not None:
                        yield frame
                    group_t, group = t, {}
            elif event.log_time <= replay_until:
                continue
            elif event.log_time <= done_t or (group_t is not None and event.log_time < group_t):
                self.skipped.append(
                    SkippedFrame(
                        event.log_time,
                        None,
                        event.topic,
                        f"{self.path}: topic {event.topic} at log_time {event.log_time} ns: message out of log-time "
                        f"order (after {max(done_t, group_t or -1)} ns); the sequential reader needs non-decreasing "
                        "log times",
                    )
                )
            else:
                if event.log_time != group_t:
                    frame = flush()
                    if frame is not None:
                        yield frame
                    group_t, group = event.log_time, {}
                group.setdefault(event.topic, []).append(event)
        frame = flush(tail)
        if frame is not None:
            yield frame

    def _events(self) -> Iterator[_Msg | _Damage | _Restart]:
        index = self._index
        if index is None or not index.n_chunks:
            if self._summary_problem:
                yield _Restart(self._summary_problem)
            yield from self._scan()
            return
        known = [c.topic for c in index.channels.values() if c.topic in s.TOPICS_BY_NAME]
        for channel in index.channels.values():
            if channel.topic not in s.TOPICS_BY_NAME:
                self._ignore(channel.topic, index.message_counts.get(channel.id, 0))
        try:
            with open(self.path, "rb") as f:
                reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
                for schema, channel, message, decoded in reader.iter_decoded_messages(topics=known, log_time_order=True):
                    yield _Msg(channel.topic, schema.name if schema else "", message.log_time, message.publish_time, decoded)
        except _READ_ERRORS as exc:
            yield _Restart(f"{self.path}: damage found while reading by index ({type(exc).__name__}: {exc}); re-reading sequentially")
            yield from self._scan(count_unknown=False)

    def _ignore(self, topic: str, n: int) -> None:
        if topic not in self.ignored_topics:
            warnings.warn(f"{self.path}: ignoring unknown topic {topic!r}", DatasetWarning, stacklevel=4)
        self.ignored_topics[topic] = self.ignored_topics.get(topic, 0) + n

    def _scan(self, *, count_unknown: bool = True) -> Iterator[_Msg | _Damage]:
        """Sequential pass over the file, record by record, chunk by chunk, message by message."""
        schemas: dict[int, Schema] = dict(self._index.schemas) if self._index else {}
        channels: dict[int, Channel] = dict(self._index.channels) if self._index else {}
        decoders: dict[int, Any] = {}
        factory = DecoderFactory()
        last_t = 0
        pending: _Damage | None = None  # damaged chunk collecting the times from its message indexes
        with open(self.path, "rb") as f:
            try:
                for offset, opcode, record, error in _framed_records(f, self._size):
                    if isinstance(record, MessageIndex) and pending is not None:
                        pending.lost_times.update(t for t, _ in record.records)
                        continue
                    if pending is not None:
                        yield pending
                        pending = None
                    if error is not None:
                        what = f"{self.path}: {Opcode(opcode).name.lower()} record at byte {offset} is damaged ({type(error).__name__}: {error})"
                        if opcode == Opcode.CHUNK:
                            pending = _Damage(f"{what}; its messages are lost")
                        else:
                            yield _Damage(what)
                        continue
                    if isinstance(record, Chunk):
                        try:
                            inner = breakup_chunk(record, validate_crc=True)
                        except _READ_ERRORS as exc:
                            pending = _Damage(
                                f"{self.path}: chunk at byte {offset} with log times {record.message_start_time}.."
                                f"{record.message_end_time} ns is damaged ({type(exc).__name__}: {exc}); its messages are lost",
                                t_range=(record.message_start_time, record.message_end_time),
                            )
                            continue
                    else:
                        inner = [record]
                    for r in inner:
                        if isinstance(r, Schema):
                            schemas[r.id] = r
                        elif isinstance(r, Channel):
                            channels[r.id] = r
                        elif isinstance(r, Message):
                            last_t = max(last_t, r.log_time)
                            msg = self._decode(r, channels, schemas, decoders, factory, count_unknown)
                            if msg is not None:
                                yield msg
            except _Truncated as exc:
                if pending is not None:
                    yield pending
                    pending = None
                yield _Damage(f"{self.path}: {exc} (file truncated?); exposures after log_time {last_t} ns are lost", to_end=True)
        if pending is not None:
            yield pending

    def _decode(
        self,
        r: Message,
        channels: dict[int, Channel],
        schemas: dict[int, Schema],
        decoders: dict[int, Any],
        factory: DecoderFactory,
        count_unknown: bool,
    ) -> _Msg | None:
        channel = channels.get(r.channel_id)
        if channel is None:
            return _Msg(f"<channel {r.channel_id}>", "", r.log_time, r.publish_time, error="message on an undeclared channel")
        if channel.topic not in s.TOPICS_BY_NAME:
            if count_unknown:
                self._ignore(channel.topic, 1)
            return None
        schema = schemas.get(channel.schema_id)
        msg = _Msg(channel.topic, schema.name if schema else "", r.log_time, r.publish_time)
        try:
            decoder = decoders.get(channel.id) or factory.decoder_for(channel.message_encoding, schema)
            if decoder is None:
                msg.error = f"no protobuf decoder for message encoding {channel.message_encoding!r} / schema {msg.schema_name!r}"
                return msg
            decoders[channel.id] = decoder
            msg.decoded = decoder(r.data)
        except _READ_ERRORS as exc:
            msg.error = f"cannot decode message ({type(exc).__name__}: {exc})"
        return msg

    # ------------------------------------------------------------------ one exposure
    def _assemble(self, t: int, group: dict[str, list[_Msg]], damage: str) -> Frame | SkippedFrame:
        index = _frame_index(group)
        if damage:
            return SkippedFrame(t, index, "", f"{damage}; exposure at log_time {t} ns skipped")
        try:
            frame = self._build(t, group, index)
        except _BadMessage as bad:
            return SkippedFrame(t, index, bad.topic, f"{self.path}: topic {bad.topic} at log_time {t} ns: {bad.text}")
        return frame

    def _build(self, t: int, group: dict[str, list[_Msg]], index: int | None) -> Frame:
        for topic in s.TOPICS:
            msgs = group.get(topic.name, [])
            if topic.required and not msgs:
                raise _BadMessage(topic.name, f"required topic is missing (exposure index {index})")
            if len(msgs) > 1:
                raise _BadMessage(topic.name, f"{len(msgs)} messages at one exposure time, expected 1")
            for m in msgs:
                if m.error:
                    raise _BadMessage(topic.name, m.error)
                if m.schema_name != topic.schema_name:
                    raise _BadMessage(topic.name, f"schema mismatch: carries {m.schema_name!r}, expected {topic.schema_name!r}")
                if m.publish_time != t:
                    raise _BadMessage(topic.name, f"publish_time {m.publish_time} differs from log_time")
                stamp = m.decoded.timestamp.seconds * 1_000_000_000 + m.decoded.timestamp.nanos
                if stamp != t:
                    raise _BadMessage(topic.name, f"header timestamp {stamp} ns differs from log_time")

        def one(topic: s.Topic) -> Any:
            msgs = group.get(topic.name)
            return msgs[0].decoded if msgs else None

        camera = _camera(one(s.CALIBRATION))
        image = _image(one(s.IMAGE), camera)
        exposure = one(s.EXPOSURE)
        if not (np.isfinite(exposure.exposure_s) and exposure.exposure_s > 0):
            raise _BadMessage(s.EXPOSURE.name, f"exposure_s must be positive and finite, got {exposure.exposure_s!r}")
        sun = one(s.SUN)
        if sun.frame_id != s.FRAME_INERTIAL:
            raise _BadMessage(s.SUN.name, f"frame_id {sun.frame_id!r}, expected {s.FRAME_INERTIAL!r}")
        sun_dir = _vec(sun.direction)
        if not np.all(np.isfinite(sun_dir)) or abs(np.linalg.norm(sun_dir) - 1.0) > _UNIT_TOL:
            raise _BadMessage(s.SUN.name, f"direction must be a finite unit vector, got {sun_dir.tolist()!r}")
        if not (np.isfinite(sun.distance_m) and sun.distance_m >= 0):
            raise _BadMessage(s.SUN.name, f"distance_m must be finite and >= 0, got {sun.distance_m!r}")
        return Frame(
            index=int(exposure.frame_index),
            t_ns=t,
            image=image,
            camera=camera,
            exposure_s=float(exposure.exposure_s),
            q_inertial_from_cam=_rotation(s.ATTITUDE, one(s.ATTITUDE)),
            q_inertial_from_body=_rotation(s.BODY_ORIENTATION, one(s.BODY_ORIENTATION)),
            sun_dir_inertial=sun_dir,
            truth=_truth(one(s.TRUTH_POSE), one(s.TRUTH_STATE), one(s.TRUTH_STARS)),
            sun_distance_m=float(sun.distance_m),
        )

    def summary(self) -> dict[str, Any]:
        """Counts of the current (or last) iteration: frames read and skipped, reasons, ignored topics."""
        frames_skipped = [k for k in self.skipped if k.t_ns is not None]
        index = self._index
        return {
            "path": str(self.path),
            "frames_read": self.frames_read,
            "frames_skipped": len(frames_skipped),
            "frames_in_index": (
                sum(n for c, n in index.message_counts.items() if index.channels[c].topic == s.IMAGE.name)
                if index is not None and index.message_counts
                else None
            ),
            "damage": [k.reason for k in self.skipped if k.t_ns is None],
            "skipped": [k.reason for k in frames_skipped],
            "ignored_topics": dict(self.ignored_topics),
            "read_sequentially": self._recovered,
        }


# ---------------------------------------------------------------------- helpers (pure)
def _damage_reason(damaged: list[_Damage], t: int) -> str:
    return next((d.reason for d in damaged if d.covers(t)), "")


def _frame_index(group: dict[str, list[_Msg]]) -> int | None:
    msgs = group.get(s.EXPOSURE.name, [])
    if len(msgs) == 1 and msgs[0].schema_name == s.EXPOSURE.schema_name and not msgs[0].error:
        return int(msgs[0].decoded.frame_index)
    return None


def _vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _rotation(topic: s.Topic, msg: Any) -> np.ndarray:
    parent, child = s.TRANSFORM_FRAMES[topic.name]
    if (msg.parent_frame_id, msg.child_frame_id) != (parent, child):
        raise _BadMessage(
            topic.name,
            f"transform {msg.parent_frame_id!r} <- {msg.child_frame_id!r}, expected parent {parent!r}, child {child!r}",
        )
    q = np.array([msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w], dtype=np.float64)
    try:
        rotation_from_quat(q, what="rotation")
    except ValueError as exc:
        raise _BadMessage(topic.name, str(exc)) from None
    return q


def _camera(msg: Any) -> Camera:
    topic = s.CALIBRATION.name
    if msg.frame_id != s.FRAME_CAMERA:
        raise _BadMessage(topic, f"frame_id {msg.frame_id!r}, expected {s.FRAME_CAMERA!r}")
    K = list(msg.K)
    if len(K) != 9 or K[1] != 0 or K[3] != 0 or K[6] != 0 or K[7] != 0 or K[8] != 1:
        raise _BadMessage(topic, f"K must be a 3x3 row-major pinhole matrix without skew, got {K!r}")
    D = list(msg.D)
    if msg.distortion_model not in (s.DISTORTION_MODEL, "") or len(D) not in (0, 5):
        raise _BadMessage(
            topic,
            f"distortion {msg.distortion_model!r} with {len(D)} coefficients; expected 'plumb_bob' (k1, k2, p1, p2, k3)",
        )
    try:
        return Camera(K[0], K[4], K[2], K[5], msg.width, msg.height, tuple(D) if D else (0.0,) * 5)
    except ValueError as exc:
        raise _BadMessage(topic, str(exc)) from None


def _image(msg: Any, camera: Camera) -> np.ndarray:
    topic = s.IMAGE.name
    if msg.encoding not in _IMAGE_ENCODINGS:
        raise _BadMessage(topic, f"encoding {msg.encoding!r}, expected {s.IMAGE_ENCODING!r}")
    if (msg.width, msg.height) != (camera.width, camera.height):
        raise _BadMessage(
            topic,
            f"image size {msg.width}x{msg.height} disagrees with the calibration {camera.width}x{camera.height} (W x H)",
        )
    if msg.frame_id != s.FRAME_CAMERA:
        raise _BadMessage(topic, f"frame_id {msg.frame_id!r}, expected {s.FRAME_CAMERA!r}")
    row = 2 * msg.width
    if msg.step < row or len(msg.data) != msg.step * msg.height:
        raise _BadMessage(
            topic, f"{len(msg.data)} data bytes with step {msg.step} do not hold {msg.width}x{msg.height} mono16 pixels"
        )
    rows = np.frombuffer(msg.data, dtype=np.uint8).reshape(msg.height, msg.step)[:, :row]
    return np.ascontiguousarray(rows).view("<u2").astype(np.uint16)


def _truth(pose: Any, state: Any, stars: Any) -> FrameTruth | None:
    if pose is None and state is None:
        if stars is not None:
            raise _BadMessage(s.TRUTH_STARS.name, f"star truth without {s.TRUTH_STATE.name} and {s.TRUTH_POSE.name}")
        return None
    if pose is None or state is None:
        missing = s.TRUTH_POSE if pose is None else s.TRUTH_STATE
        raise _BadMessage(missing.name, f"truth is incomplete: {missing.name} missing while its partner is present")
    q_true = _rotation(s.TRUTH_POSE, pose)
    position = _vec(state.position_m)
    if not np.array_equal(_vec(pose.translation), position):
        raise _BadMessage(
            s.TRUTH_POSE.name, f"translation {_vec(pose.translation).tolist()} differs from {s.TRUTH_STATE.name} position_m"
        )
    if len(state.limb_conic) != 9:
        raise _BadMessage(s.TRUTH_STATE.name, f"limb_conic has {len(state.limb_conic)} values, expected 9")
    crlb_cov = crlb_radius = None
    if state.HasField("crlb"):
        if len(state.crlb.center_cov_px2) != 4:
            raise _BadMessage(s.TRUTH_STATE.name, f"crlb.center_cov_px2 has {len(state.crlb.center_cov_px2)} values, expected 4")
        crlb_cov = np.array(state.crlb.center_cov_px2, dtype=np.float64).reshape(2, 2)
        crlb_radius = float(state.crlb.radius_sigma_px)
    star_truth = None
    if stars is not None:
        columns = [np.array(getattr(stars, n), dtype=np.float64) for n in ("u_px", "v_px", "flux_e", "dir_x", "dir_y", "dir_z", "magnitude")]
        if len({c.size for c in columns}) != 1:
            raise _BadMessage(s.TRUTH_STARS.name, f"star arrays differ in length: {[c.size for c in columns]}")
        u, v, flux, dx, dy, dz, mag = columns
        star_truth = StarTruth(np.stack([u, v], axis=1), flux, np.stack([dx, dy, dz], axis=1), mag)
    return FrameTruth(
        position_m=position,
        velocity_mps=_vec(state.velocity_mps),
        q_inertial_from_cam=q_true,
        body_center_cam_m=_vec(state.body_center_cam_m),
        center_px=np.array([state.center_px.u, state.center_px.v], dtype=np.float64),
        limb_conic=np.array(state.limb_conic, dtype=np.float64).reshape(3, 3),
        apparent_radius_rad=float(state.apparent_radius_rad),
        stars=star_truth,
        crlb_center_cov_px2=crlb_cov,
        crlb_radius_sigma_px=crlb_radius,
    )


_PARSERS = {
    Opcode.CHUNK: Chunk.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.METADATA: Metadata.read,
}


def _framed_records(f: IO[bytes], size: int) -> Iterator[tuple[int, int, Any, Exception | None]]:
    """Top-level MCAP records as (byte offset, opcode, parsed record or None, parse error or None).

    Each record is cut out by its own length prefix before it is parsed, so damage inside one
    record (a chunk, say) cannot misalign the records after it.  Stops at the footer; raises
    ``_Truncated`` when a record runs past the end of the file.  Record types the reader does not
    need (indexes, statistics, attachments) come back as None.
    """
    f.seek(MAGIC_SIZE)
    offset = MAGIC_SIZE
    while True:
        head = f.read(9)
        if len(head) < 9:
            raise _Truncated(f"file ends inside the record header at byte {offset}")
        opcode, length = struct.unpack("<BQ", head)
        if opcode == Opcode.FOOTER:
            return
        if length > size - offset - 9:
            raise _Truncated(f"record at byte {offset} declares {length} bytes, more than the file holds")
        body = f.read(length)
        record, error = None, None
        try:
            if opcode == Opcode.MESSAGE:
                record = Message.read(ReadDataStream(io.BytesIO(body)), length)
            elif opcode in _PARSERS:
                record = _PARSERS[opcode](ReadDataStream(io.BytesIO(body)))
        except _READ_ERRORS as exc:
            error = exc
        yield offset, opcode, record, error
        offset += 9 + length


def _parse_info(path: Path, records: dict[str, dict[str, str]]) -> DatasetInfo:
    for name in (s.META_GENERATOR, s.META_BODY):
        if name not in records:
            raise DatasetError(f"{path}: metadata record {name!r} is missing; not an opnav dataset (or its header is damaged)")
    gen, body = records[s.META_GENERATOR], records[s.META_BODY]
    version = gen.get("format_version", "")
    if version != s.FORMAT_VERSION:
        raise DatasetError(f"{path}: metadata {s.META_GENERATOR}/format_version is {version!r}, this reader reads {s.FORMAT_VERSION!r}")

    def number(record: str, data: dict[str, str], key: str, kind: type) -> Any:
        try:
            return kind(data[key])
        except (KeyError, ValueError):
            raise DatasetError(f"{path}: metadata {record}/{key} is {data.get(key)!r}, expected a {kind.__name__}") from None

    scenario = records.get(s.META_SCENARIO, {})
    extra = dict(records.get(s.META_EXTRA, {}))
    if "toml" in scenario:
        extra[s.SCENARIO_TOML_KEY] = scenario["toml"]
    return DatasetInfo(
        body=body.get("name", ""),
        radii_m=tuple(number(s.META_BODY, body, f"radius_{a}_m", float) for a in "xyz"),
        gm=number(s.META_BODY, body, "gm_m3_s2", float),
        scenario=scenario.get("name", ""),
        seed=number(s.META_GENERATOR, gen, "seed", int),
        generator=gen.get("generator", ""),
        epoch_utc=scenario.get("epoch_utc", ""),
        extra=extra,
    )
