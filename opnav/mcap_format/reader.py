"""Read opnav datasets: group MCAP messages by log time into Frames, survive damage.

Reading strategy (two passes, memory bounded by a chunk plus one exposure)
--------------------------------------------------------------------------
1. :func:`opnav.mcap_format.layout.survey` walks the file's records with bounded reads, opens
   each chunk (declared sizes capped, CRC checked) and notes the exposure times every chunk holds,
   the schemas and channels, and every damaged stretch with the times it cost.  It does not trust
   the summary section for anything but the schemas and channels of a lost chunk and the message
   counts, and uses those only when the summary passes its CRC.
2. The exposures are then assembled in log-time order from the chunks that hold them (a chunk is
   opened again when its times come up and dropped after its last one), so out-of-order and
   repeated chunks neither lose nor double an exposure: identical copies of a message count once.

An exposure that is incomplete, damaged or inconsistent becomes a
:class:`~opnav.mcap_format.errors.SkippedFrame` whose reason names the file, the topic and the log
time; every intact exposure is still yielded.  When damage of unknown extent was met (or the
summary's count disagrees), the frame indices missing from the sequence 0, 1, 2, ... are reported
as SkippedFrames too, so no exposure vanishes without a word.
Metadata: every record is checked against the ``opnav.integrity`` CRCs (format v1.1; v1 files
have none) and a damaged or missing record refuses the file naming it.
"""

from __future__ import annotations

import os
import struct
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from google.protobuf.message import DecodeError
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap_protobuf.decoder import DecoderFactory

from opnav.bodies import MAX_RADIUS_M, MIN_RADIUS_M
from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame, FrameTruth, StarTruth, rotation_from_quat
from opnav.mcap_format import layout as lay
from opnav.mcap_format import schemas as s
from opnav.mcap_format.errors import DatasetError, DatasetWarning, SkippedFrame
from opnav.mcap_format.truth_check import truth_problems
from opnav.mcap_format.writer import metadata_crc

MCAP_MAGIC = lay.MAGIC
# What a damaged schema or message can raise inside the protobuf and mcap-protobuf libraries
# (protobuf's descriptor pool raises TypeError for a malformed file descriptor).
_DECODE_ERRORS = (McapError, ValueError, KeyError, IndexError, TypeError, struct.error, EOFError, zstandard.ZstdError, DecodeError)
_IMAGE_ENCODINGS = ("mono16", "16UC1")  # foxglove documents 16UC1 as the same layout
_UNIT_TOL = 1e-6
MAX_T_NS = 2**63 - 1  # times are int64 ns downstream (numpy, Rerun)
MAX_GM = 1e21  # m³/s² (the Sun's is 1.3e20)
READABLE_VERSIONS = (s.FORMAT_VERSION_V1, s.FORMAT_VERSION)


@dataclass
class _Msg:
    """One message as read: decoded protobuf or the reason it could not be decoded."""

    topic: str
    schema_name: str
    log_time: int
    publish_time: int
    decoded: Any = None
    error: str = ""


class _BadMessage(Exception):
    def __init__(self, topic: str, text: str) -> None:
        super().__init__(text)
        self.topic = topic
        self.text = text


class DatasetReader:
    """Iterate the Frames of an opnav MCAP dataset in time order.

    Memory: the exposure times of the file (a few bytes per exposure), one or two chunks and one
    exposure; frames are not retained.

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
    truth_flags : list of SkippedFrame
        Frames yielded whose stored truth is inconsistent (:mod:`opnav.mcap_format.truth_check`),
        with the reason; the frame keeps its truth, the report lists it.

    Raises
    ------
    DatasetError
        At construction, if the file is missing, is not MCAP, or its opnav metadata is missing,
        damaged or invalid.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DatasetError(f"{self.path}: no such file")
        self._size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
            if head != MCAP_MAGIC:
                raise DatasetError(f"{self.path}: not an MCAP file (starts with {head!r}, expected {MCAP_MAGIC!r})")
            if self._size < 2 * len(MCAP_MAGIC) + 9:
                raise DatasetError(f"{self.path}: {self._size} bytes, too short to hold an MCAP header")
            with lay.open_file(f) as mm:
                self._summary, self._summary_problem = lay.read_summary(mm)
                records, problems = lay.metadata(mm)
        self.info = _parse_info(self.path, _metadata_map(self.path, records, problems))
        self.skipped: list[SkippedFrame] = []
        self.frames_read = 0
        self.ignored_topics: dict[str, int] = {}
        self._index_times: dict[int, int] = {}
        self.truth_flags: list[SkippedFrame] = []
        self._layout: tuple[tuple[int, int, int], lay.Layout] | None = None

    # ------------------------------------------------------------------ iteration
    def __iter__(self) -> Iterator[Frame]:
        self.skipped = []
        self.frames_read = 0
        self.ignored_topics = {}
        self._index_times = {}
        self.truth_flags = []
        if self._summary_problem:
            warnings.warn(f"{self.path}: {self._summary_problem}; reading without it", DatasetWarning, stacklevel=2)
        with open(self.path, "rb") as f, lay.open_file(f) as mm:
            layout = self._survey(f, mm)
            self._note_topics(layout)
            lost: dict[int, str] = {}
            unknown_extent = False
            tail = next((d.reason for d in layout.damage if d.to_end), "")
            for d in layout.damage:
                warnings.warn(f"{self.path}: {d.reason}", DatasetWarning, stacklevel=2)
                for t in d.times:
                    lost.setdefault(t, d.reason)
                if not d.times:
                    unknown_extent = True
                    self.skipped.append(SkippedFrame(None, None, "", f"{self.path}: {d.reason}"))
            yield from self._exposures(mm, layout, lost, tail)
        self._reconcile(unknown_extent)

    def _survey(self, f, mm: Any) -> lay.Layout:
        """The data section's layout (``lay.survey``), kept for the next iteration while the file's size,
        modification time and inode are the same (replay reads the first frames once more for its PSF)."""
        st = os.fstat(f.fileno())
        key = (st.st_size, st.st_mtime_ns, st.st_ino)
        if self._layout is None or self._layout[0] != key:
            self._layout = (key, lay.survey(mm, self._summary))
        return self._layout[1]

    def _note_topics(self, layout: lay.Layout) -> None:
        for cid, n in layout.message_counts.items():
            channel = layout.channels.get(cid)
            if channel is not None and channel.topic not in s.TOPICS_BY_NAME:
                if channel.topic not in self.ignored_topics:
                    warnings.warn(f"{self.path}: ignoring unknown topic {channel.topic!r}", DatasetWarning, stacklevel=3)
                self.ignored_topics[channel.topic] = self.ignored_topics.get(channel.topic, 0) + n

    def _exposures(self, mm: Any, layout: lay.Layout, lost: dict[int, str], tail: str) -> Iterator[Frame]:
        times = np.frombuffer(layout.pair_time, dtype=np.uint64) if layout.pair_time else np.zeros(0, np.uint64)
        sources = np.frombuffer(layout.pair_source, dtype=np.int64) if layout.pair_source else np.zeros(0, np.int64)
        order = np.argsort(times, kind="stable")
        times, sources = times[order], sources[order]
        left = np.bincount(sources, minlength=len(layout.offsets))  # times still to assemble, per source
        starts = np.flatnonzero(np.r_[True, times[1:] != times[:-1]]) if times.size else np.zeros(0, np.int64)
        held = dict(zip((int(times[k]) for k in starts), np.split(sources, starts[1:]) if times.size else ()))
        every = sorted(held.keys() | lost.keys())
        open_sources: dict[int, dict[int, list[tuple[int, int, bytes]]]] = {}
        decoders: dict[int, Any] = {}
        for t in every:
            raw: list[tuple[int, int, bytes]] = []
            for i in held.get(t, ()):
                i = int(i)
                if i not in open_sources:
                    open_sources[i] = _messages_by_time(mm, layout.offsets[i])
                for item in open_sources[i].get(t, ()):
                    if item not in raw:  # a repeated chunk holds identical copies
                        raw.append(item)
                left[i] -= 1
                if not left[i]:
                    del open_sources[i]
            group: dict[str, list[_Msg]] = {}
            for cid, publish_time, data in raw:
                msg = self._decode(cid, t, publish_time, data, layout, decoders)
                if msg is not None:
                    group.setdefault(msg.topic, []).append(msg)
            for result in self._assemble(t, group, lost.get(t, "")):
                if isinstance(result, SkippedFrame):
                    if tail and t == every[-1]:  # the file ended inside this exposure
                        result = SkippedFrame(result.t_ns, result.index, result.topic, f"{self.path}: {tail}; {result.reason}")
                    self.skipped.append(result)
                else:
                    self.frames_read += 1
                    yield result

    def _decode(self, cid: int, t: int, publish_time: int, data: bytes, layout: lay.Layout, decoders: dict[int, Any]) -> _Msg | None:
        channel = layout.channels.get(cid)
        if channel is None:
            return _Msg(f"<channel {cid}>", "", t, publish_time, error="message on an undeclared channel")
        if channel.topic not in s.TOPICS_BY_NAME:
            return None
        schema = layout.schemas.get(channel.schema_id)
        msg = _Msg(channel.topic, schema.name if schema else "", t, publish_time)
        try:
            decoder = decoders.get(cid) or DecoderFactory().decoder_for(channel.message_encoding, schema)
            if decoder is None:
                msg.error = f"no protobuf decoder for message encoding {channel.message_encoding!r} / schema {msg.schema_name!r}"
                return msg
            decoders[cid] = decoder
            msg.decoded = decoder(bytes(data))
        except _DECODE_ERRORS as exc:
            msg.error = f"cannot decode message ({type(exc).__name__}: {exc})"
        return msg

    def _reconcile(self, unknown_extent: bool) -> None:
        """After damage of unknown extent (or a summary count that disagrees), report the frame
        indices missing from 0, 1, 2, ... that no skipped exposure already accounts for."""
        expected = self.frames_in_index if self.frames_in_index is not None else self._declared_frames()
        accounted = self.frames_read + sum(1 for k in self.skipped if k.t_ns is not None or k.index is not None)
        if not unknown_extent and (expected is None or expected == accounted):
            return
        seen = set(self._index_times)
        timed = sorted(k.t_ns for k in self.skipped if k.t_ns is not None and k.index is None)
        top = max(seen, default=-1)
        n = max(top + 1, expected or 0)
        known = sorted(self._index_times.items())  # index -> time of exposures whose index is known
        missing = [i for i in range(n) if i not in seen]
        for i in _unexplained(missing, known, timed):
            self.skipped.append(
                SkippedFrame(None, i, "", f"{self.path}: exposure index {i} is missing (lost with the damage reported for this file)")
            )
        if expected is not None and expected > n:
            self.skipped.append(SkippedFrame(None, None, "", f"{self.path}: the summary counts {expected} exposures, {accounted} found"))

    # ------------------------------------------------------------------ one exposure
    def _assemble(self, t: int, group: dict[str, list[_Msg]], damage: str) -> list[Frame | SkippedFrame]:
        """The Frame at log time ``t``, or the SkippedFrame(s) saying why not (one per frame index
        when several exposures share the time)."""
        indices = _frame_indices(group)
        if len(indices) > 1:
            text = f"{self.path}: exposures {indices} share log_time {t} ns; each skipped"
            results: list[Frame | SkippedFrame] = [SkippedFrame(t, i, s.EXPOSURE.name, text) for i in indices]
        elif damage:
            results = [SkippedFrame(t, indices[0] if indices else None, "", f"{self.path}: {damage}; exposure at log_time {t} ns skipped")]
        else:
            index = indices[0] if indices else None
            try:
                results = [self._build(t, group, index)]
            except _BadMessage as bad:
                results = [SkippedFrame(t, index, bad.topic, f"{self.path}: topic {bad.topic} at log_time {t} ns: {bad.text}")]
        for r in results:
            if r.index is not None:
                self._index_times[r.index] = t
        return results

    def _build(self, t: int, group: dict[str, list[_Msg]], index: int | None) -> Frame:
        if t > MAX_T_NS:
            raise _BadMessage(s.EXPOSURE.name, f"log_time {t} ns is beyond {MAX_T_NS} ns (2262-04-11), not representable as int64 ns")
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
        frame = Frame(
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
        if frame.truth is not None:
            problems = truth_problems(frame.truth, camera, frame.q_inertial_from_body, self.info.radii_m)
            if problems:
                self.truth_flags.append(SkippedFrame(t, frame.index, s.TRUTH_STATE.name,
                                                     f"{self.path}: truth at log_time {t} ns (frame {frame.index}) is inconsistent: "
                                                     + "; ".join(problems)))
        return frame

    def _declared_frames(self) -> int | None:
        """The card's ``opnav.extra n_frames`` (exposures the writer wrote), when it is a count."""
        raw = self.info.extra.get("n_frames", "")
        return int(raw) if raw.isdigit() else None

    @property
    def frames_in_index(self) -> int | None:
        """Exposures the summary section counts (messages on the image topic), None without a valid summary."""
        summary = self._summary
        if summary is None or summary.message_counts is None:
            return None
        ids = [c.id for c in summary.channels.values() if c.topic == s.IMAGE.name]
        return sum(summary.message_counts.get(i, 0) for i in ids)

    def summary(self) -> dict[str, Any]:
        """Counts of the current (or last) iteration: frames read and skipped, reasons, ignored topics."""
        frames_skipped = [k for k in self.skipped if k.t_ns is not None or k.index is not None]
        return {
            "path": str(self.path),
            "frames_read": self.frames_read,
            "frames_skipped": len(frames_skipped),
            "frames_in_index": self.frames_in_index,
            "damage": [k.reason for k in self.skipped if k.t_ns is None and k.index is None],
            "skipped": [k.reason for k in frames_skipped],
            "ignored_topics": dict(self.ignored_topics),
            "read_sequentially": self._summary is None,
            "summary_problem": self._summary_problem,
            "truth_flagged": [k.reason for k in self.truth_flags],
        }


# ---------------------------------------------------------------------- helpers (pure)
def _frame_indices(group: dict[str, list[_Msg]]) -> list[int]:
    """The distinct frame indices of the readable exposure messages at one log time."""
    msgs = group.get(s.EXPOSURE.name, [])
    return sorted({int(m.decoded.frame_index) for m in msgs if m.schema_name == s.EXPOSURE.schema_name and not m.error})


def _unexplained(missing: list[int], known: list[tuple[int, int]], timed: list[int]) -> list[int]:
    """The missing frame indices that the skipped exposures of unknown index (at ``timed`` log
    times) cannot account for.  Each such skip takes the missing index nearest to the one its
    time implies (linear in time between the nearest exposures of known index (index, time))."""
    left = set(missing)
    for t in timed:
        if not left:
            break
        if len(known) >= 2:
            (i0, t0), (i1, t1) = known[0], known[-1]
            ref_i, ref_t = min(known, key=lambda k: abs(k[1] - t))
            guess = ref_i + (t - ref_t) * (i1 - i0) / (t1 - t0) if t1 != t0 else ref_i
        else:
            guess = min(left)
        left.discard(min(left, key=lambda i: (abs(i - guess), i)))
    return sorted(left)


def _messages_by_time(mm: Any, offset: int) -> dict[int, list[tuple[int, int, bytes]]]:
    """(channel, publish time, data) of the messages of the source at ``offset``, by log time
    (the survey opened it already, so it is intact)."""
    opcode, length = struct.unpack_from("<BQ", mm, offset)
    body = mm[offset + 9 : offset + 9 + length]
    inner = lay.chunk_records(body, check_crc=False)[2] if opcode == Opcode.CHUNK else [(opcode, body)]
    out: dict[int, list[tuple[int, int, bytes]]] = {}
    for op, rec in inner:
        if op == Opcode.MESSAGE:
            channel, log_time, publish_time, data = lay.message_head(rec)
            out.setdefault(log_time, []).append((channel, publish_time, data))
    return out


def _metadata_map(path: Path, records: list[tuple[str, dict[str, str]]], problems: list[str]) -> dict[str, dict[str, str]]:
    """Metadata records by name, checked against ``opnav.integrity`` when the file has it."""
    out: dict[str, dict[str, str]] = {}
    for name, data in records:
        if name in out and out[name] != data:
            raise DatasetError(f"{path}: metadata record {name!r} appears twice with different content")
        out[name] = data
    if s.META_INTEGRITY not in out:
        if out.get(s.META_GENERATOR, {}).get("format_version") == s.FORMAT_VERSION:
            raise DatasetError(f"{path}: metadata record {s.META_INTEGRITY!r} is missing (required by {s.FORMAT_VERSION})")
        return out
    crcs = out.pop(s.META_INTEGRITY)
    for name, data in out.items():
        if name in crcs and crcs[name] != metadata_crc(data):
            raise DatasetError(f"{path}: metadata record {name!r} fails its CRC (stored {crcs[name]}, computed {metadata_crc(data)}): damaged")
    absent = sorted(crcs.keys() - out.keys())
    if absent:
        damage = f" ({'; '.join(problems)})" if problems else ""
        raise DatasetError(f"{path}: metadata record(s) {absent} listed in {s.META_INTEGRITY!r} are missing{damage}")
    return out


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



def _parse_info(path: Path, records: dict[str, dict[str, str]]) -> DatasetInfo:
    for name in (s.META_GENERATOR, s.META_BODY):
        if name not in records:
            raise DatasetError(f"{path}: metadata record {name!r} is missing; not an opnav dataset (or its header is damaged)")
    gen, body = records[s.META_GENERATOR], records[s.META_BODY]
    version = gen.get("format_version", "")
    if version not in READABLE_VERSIONS:
        raise DatasetError(f"{path}: metadata {s.META_GENERATOR}/format_version is {version!r}, this reader reads {READABLE_VERSIONS!r}")

    def number(record: str, data: dict[str, str], key: str, kind: type, low: float | None = None, high: float | None = None) -> Any:
        try:
            value = kind(data[key])
        except (KeyError, ValueError, OverflowError):
            raise DatasetError(f"{path}: metadata {record}/{key} is {data.get(key)!r}, expected a {kind.__name__}") from None
        if low is not None and not (np.isfinite(value) and low <= value <= high):
            raise DatasetError(f"{path}: metadata {record}/{key} is {data.get(key)!r}, expected a finite number in [{low:g}, {high:g}]")
        return value

    scenario = records.get(s.META_SCENARIO, {})
    extra = dict(records.get(s.META_EXTRA, {}))
    if "toml" in scenario:
        extra[s.SCENARIO_TOML_KEY] = scenario["toml"]
    return DatasetInfo(
        body=body.get("name", ""),
        radii_m=tuple(number(s.META_BODY, body, f"radius_{a}_m", float, MIN_RADIUS_M, MAX_RADIUS_M) for a in "xyz"),
        gm=number(s.META_BODY, body, "gm_m3_s2", float, 0.0, MAX_GM),
        scenario=scenario.get("name", ""),
        seed=number(s.META_GENERATOR, gen, "seed", int),
        generator=gen.get("generator", ""),
        epoch_utc=scenario.get("epoch_utc", ""),
        extra=extra,
    )


SATURATION_KEY = "saturation_dn"
"""``opnav.extra`` key of the sensor's saturation level, DN (dataset card v1.1, optional)."""


def saturation_dn(info: DatasetInfo) -> float | None:
    """The sensor's saturation level, DN: ``extra["saturation_dn"]``, else from the ``[sensor]`` table of the scenario
    TOML the simulator embeds, min(full_well_e / gain_e_per_dn + bias_dn, 2^bits − 1) (datasets written before the
    field); None when the dataset states neither (the extraction then detects it from each image).

    Raises
    ------
    ValueError
        ``saturation_dn`` is not a finite positive number (the message names the key and the value).
    """
    import tomllib

    raw = info.extra.get(SATURATION_KEY)
    if raw is not None:
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ValueError(f"dataset metadata: opnav.extra {SATURATION_KEY} = {raw!r} is not a number") from None
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"dataset metadata: opnav.extra {SATURATION_KEY} = {raw!r} must be a finite positive number of DN")
        return value
    try:
        sensor = tomllib.loads(info.extra.get(s.SCENARIO_TOML_KEY, "")).get("sensor", {})
    except tomllib.TOMLDecodeError:
        return None
    if not isinstance(sensor, dict) or not {"full_well_e", "gain_e_per_dn"} <= sensor.keys():
        return None
    try:
        well = float(sensor["full_well_e"]) / float(sensor["gain_e_per_dn"]) + float(sensor.get("bias_dn", 0.0))
        top = float((1 << int(sensor.get("bits", 16))) - 1)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    level = min(well, top)
    return level if np.isfinite(level) and level > 0 else None
