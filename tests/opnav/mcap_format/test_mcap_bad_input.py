"""Bad input: every intact frame is still yielded; every lost one is reported naming file, topic and time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from mcap.reader import make_reader
from mcap_synth import assert_frames_equal, frame_items, synthetic_frames, synthetic_info, write_raw

from opnav.mcap_format import DatasetError, DatasetReader, DatasetWarning, write_dataset
from opnav.mcap_format import schemas as s

N = 12


@pytest.fixture
def frames():
    return list(synthetic_frames(N, seed=5, width=32, height=24))


def _read(path):
    reader = DatasetReader(path)
    out = list(reader)
    return reader, out


def _mutated_reader(path, frames, mutate, lost_indices):
    """The reader of ``frames`` written to ``path`` with ``mutate`` applied to their messages, after checking that
    exactly the frames ``lost_indices`` are missing and the others intact."""
    write_raw(path, synthetic_info(), frame_items(frames, mutate))
    reader, out = _read(path)
    _check_intact(frames, out, lost_indices)
    return reader


def _check_intact(frames, out, lost_indices):
    kept = [f for f in frames if f.index not in lost_indices]
    assert [f.index for f in out] == [f.index for f in kept]
    for a, b in zip(kept, out):
        assert_frames_equal(a, b)


def _chunks_by_frame(path, frames):
    """Chunks holding each frame's messages.  From frame 2 on (frames 0 and 1 share chunks with the
    schema records) each frame must sit alone in one chunk: the damage tests rely on it."""
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    by_frame = [[c for c in chunks if c.message_start_time <= fr.t_ns <= c.message_end_time] for fr in frames]
    assert all(len(cs) == 1 and cs[0].message_start_time == cs[0].message_end_time for cs in by_frame[2:])
    return by_frame


def test_not_an_mcap_file(tmp_path):
    for name, content in (("text.mcap", b"hello, I am not MCAP\n" * 10), ("empty.mcap", b"")):
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(DatasetError, match="not an MCAP file") as info:
            DatasetReader(path)
        assert str(path) in str(info.value)
    with pytest.raises(DatasetError, match="no such file"):
        DatasetReader(tmp_path / "missing.mcap")


def test_mcap_without_opnav_metadata(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    with pytest.raises(DatasetError, match="metadata record 'opnav.generator' is missing") as info:
        DatasetReader(path)
    assert str(path) in str(info.value)


def test_truncated_tail_yields_every_complete_frame(tmp_path, frames):
    path = tmp_path / "full.mcap"
    write_dataset(path, synthetic_info(), frames, chunk_size=2048)
    (chunk,) = _chunks_by_frame(path, frames)[7]
    data = path.read_bytes()
    cut_at = chunk.chunk_start_offset + chunk.chunk_length // 2  # inside frame 7's chunk
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at])
    with pytest.warns(DatasetWarning, match="truncated"):
        reader, out = _read(cut)
    _check_intact(frames, out, set(range(7, N)))
    assert reader.info == synthetic_info()
    (tail,) = [k for k in reader.skipped if k.t_ns is None]
    assert str(cut) in tail.reason and f"after log_time {frames[6].t_ns} ns are lost" in tail.reason
    assert reader.summary()["read_sequentially"] and reader.summary()["frames_read"] == 7


def test_truncated_inside_a_frame_reports_that_frame(tmp_path, frames):
    path = tmp_path / "full.mcap"
    write_dataset(path, synthetic_info(), frames, chunk_size=256)  # small chunks: frames span chunks
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    split = [c for c in chunks if c.message_start_time == c.message_end_time == frames[4].t_ns]
    assert len(split) >= 2  # frame 4 spans several chunks
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: split[-1].chunk_start_offset + 20])  # inside the image's chunk
    with pytest.warns(DatasetWarning):
        reader, out = _read(cut)
    _check_intact(frames, out, set(range(4, N)))
    (partial,) = [k for k in reader.skipped if k.t_ns == frames[4].t_ns]
    assert (partial.index, partial.topic) == (4, s.IMAGE.name)
    assert partial.reason.startswith(f"{cut}: record at byte {split[-1].chunk_start_offset} declares")
    assert "(file truncated?)" in partial.reason
    assert "/camera/image at log_time" in partial.reason and "required topic is missing" in partial.reason


@pytest.mark.parametrize("damaged", [(3,), (2, 5, 11)])
def test_corrupted_chunks_cost_only_their_frames(tmp_path, frames, damaged):
    path = tmp_path / "bad.mcap"
    write_dataset(path, synthetic_info(), frames, chunk_size=2048)
    chunks = _chunks_by_frame(path, frames)
    data = bytearray(path.read_bytes())
    for k in damaged:
        chunk = chunks[k][-1]
        mid = chunk.chunk_start_offset + chunk.chunk_length // 2
        data[mid : mid + 8] = bytes(b ^ 0xFF for b in data[mid : mid + 8])  # flipped bytes inside the chunk
    path.write_bytes(bytes(data))
    with pytest.warns(DatasetWarning) as warned:
        reader, out = _read(path)
    messages = [str(w.message) for w in warned]
    assert sum("is damaged" in m for m in messages) == len(damaged)
    _check_intact(frames, out, set(damaged))
    assert [k.t_ns for k in reader.skipped] == [frames[k].t_ns for k in damaged]
    for k in reader.skipped:
        assert str(path) in k.reason and "damaged" in k.reason and f"log_time {k.t_ns} ns" in k.reason
    assert reader.summary()["frames_skipped"] == len(damaged)


def test_damaged_chunk_header_costs_only_its_frame(tmp_path, frames):
    path = tmp_path / "header.mcap"
    write_dataset(path, synthetic_info(), frames, chunk_size=2048)
    (chunk,) = _chunks_by_frame(path, frames)[6]
    data = bytearray(path.read_bytes())
    at = chunk.chunk_start_offset + 9 + 8 + 8 + 8 + 4  # the chunk's compression-name length field
    data[at : at + 4] = b"\xff\xff\xff\x7f"
    path.write_bytes(bytes(data))
    with pytest.warns(DatasetWarning):
        reader, out = _read(path)
    _check_intact(frames, out, {6})
    (k,) = reader.skipped
    assert k.t_ns == frames[6].t_ns
    assert k.reason.startswith(f"{path}: chunk record at byte {chunk.chunk_start_offset} is damaged")


def test_missing_required_channel(tmp_path, frames):
    drop = {3: s.CALIBRATION.name, 5: s.ATTITUDE.name, 8: s.IMAGE.name}
    path = tmp_path / "missing.mcap"
    write_raw(path, synthetic_info(), frame_items(frames, lambda f, topic, m: None if drop.get(f.index) == topic else m))
    reader, out = _read(path)
    _check_intact(frames, out, set(drop))
    assert [(k.index, k.topic) for k in reader.skipped] == list(drop.items())
    for k in reader.skipped:
        assert k.reason == f"{path}: topic {k.topic} at log_time {k.t_ns} ns: required topic is missing (exposure index {k.index})"


def test_file_without_calibration_channel_yields_nothing_and_says_why(tmp_path, frames):
    path = tmp_path / "nocal.mcap"
    write_raw(path, synthetic_info(), frame_items(frames, lambda f, topic, m: None if topic == s.CALIBRATION.name else m))
    reader, out = _read(path)
    assert out == [] and len(reader.skipped) == N
    assert {k.topic for k in reader.skipped} == {s.CALIBRATION.name}
    assert reader.summary()["frames_skipped"] == N


def test_unknown_channel_is_ignored_with_a_warning(tmp_path, frames):
    def items():
        for item in frame_items(frames):
            yield item
        for f in frames:
            yield "/payload/housekeeping", s.Exposure(frame_index=99), f.t_ns

    path = tmp_path / "unknown.mcap"
    write_raw(path, synthetic_info(), items())
    with pytest.warns(DatasetWarning, match="ignoring unknown topic '/payload/housekeeping'"):
        reader, out = _read(path)
    _check_intact(frames, out, set())
    assert reader.ignored_topics == {"/payload/housekeeping": N}
    assert reader.skipped == []


def test_unknown_channel_in_a_truncated_file(tmp_path, frames):
    def items():
        for f in frames:
            yield "/payload/housekeeping", s.Exposure(frame_index=99), f.t_ns
            yield from frame_items([f])

    path = tmp_path / "unknown.mcap"
    write_raw(path, synthetic_info(), items())
    data = path.read_bytes()
    cut = tmp_path / "unknown_cut.mcap"
    cut.write_bytes(data[: len(data) - 200])  # lose the summary and footer only
    with pytest.warns(DatasetWarning) as warned:
        reader, out = _read(cut)
    messages = [str(w.message) for w in warned]
    assert f"{cut}: ignoring unknown topic '/payload/housekeeping'" in messages
    assert any("no closing MCAP magic (file truncated?)" in m for m in messages)
    _check_intact(frames, out, set())
    assert reader.ignored_topics == {"/payload/housekeeping": N}


def test_schema_mismatch_on_a_topic(tmp_path, frames):
    def mutate(f, topic, m):
        if f.index == 4 and topic == s.ATTITUDE.name:
            pose = PoseInFrame(frame_id="inertial")
            pose.timestamp.CopyFrom(m.timestamp)
            return pose
        return m

    path = tmp_path / "mismatch.mcap"
    reader = _mutated_reader(path, frames, mutate, {4})
    (k,) = reader.skipped
    assert (k.t_ns, k.index, k.topic) == (frames[4].t_ns, 4, s.ATTITUDE.name)
    assert k.reason == (
        f"{path}: topic /camera/attitude at log_time {frames[4].t_ns} ns: schema mismatch: carries "
        "'foxglove.PoseInFrame', expected 'foxglove.FrameTransform'"
    )


def test_non_unit_and_nan_quaternions(tmp_path, frames):
    def mutate(f, topic, m):
        if f.index == 2 and topic == s.ATTITUDE.name:
            m.rotation.w *= 1.5
        if f.index == 6 and topic == s.BODY_ORIENTATION.name:
            m.rotation.x = math.nan
        if f.index == 9 and topic == s.TRUTH_POSE.name:
            m.rotation.x = m.rotation.y = m.rotation.z = m.rotation.w = 0.0
        return m

    path = tmp_path / "quat.mcap"
    reader = _mutated_reader(path, frames, mutate, {2, 6, 9})
    by_index = {k.index: k for k in reader.skipped}
    assert by_index[2].topic == s.ATTITUDE.name and "quaternion is not unit" in by_index[2].reason
    assert by_index[6].topic == s.BODY_ORIENTATION.name and "expected 4 finite numbers" in by_index[6].reason
    assert by_index[9].topic == s.TRUTH_POSE.name and "quaternion is not unit (norm 0)" in by_index[9].reason
    for i, k in by_index.items():
        assert k.reason.startswith(f"{path}: topic {k.topic} at log_time {frames[i].t_ns} ns: ")


def test_image_size_and_encoding_errors(tmp_path, frames):
    def mutate(f, topic, m):
        if topic != s.IMAGE.name:
            return m
        if f.index == 1:  # one column short: consistent bytes, wrong size for the calibration
            img = np.frombuffer(m.data, "<u2").reshape(m.height, m.width)[:, :-1]
            m.width, m.step, m.data = img.shape[1], 2 * img.shape[1], np.ascontiguousarray(img).tobytes()
        if f.index == 7:
            m.encoding = "rgb8"
        if f.index == 10:
            m.data = m.data[:-2]
        return m

    path = tmp_path / "image.mcap"
    reader = _mutated_reader(path, frames, mutate, {1, 7, 10})
    by_index = {k.index: k.reason for k in reader.skipped}
    prefix = f"{path}: topic /camera/image at log_time"
    assert by_index[1] == f"{prefix} {frames[1].t_ns} ns: image size 31x24 disagrees with the calibration 32x24 (W x H)"
    assert by_index[7] == f"{prefix} {frames[7].t_ns} ns: encoding 'rgb8', expected 'mono16'"
    assert by_index[10].startswith(f"{prefix} {frames[10].t_ns} ns: 1534 data bytes with step 64")


def test_undecodable_message_costs_one_frame(tmp_path, frames):
    def mutate(f, topic, m):
        return b"\xff\xff\xff\xff\x0f garbage" if (f.index == 6 and topic == s.SUN.name) else m

    path = tmp_path / "garbage.mcap"
    reader = _mutated_reader(path, frames, mutate, {6})
    (k,) = reader.skipped
    assert (k.index, k.topic) == (6, s.SUN.name)
    assert k.reason.startswith(f"{path}: topic /sun at log_time {frames[6].t_ns} ns: cannot decode message")


def test_timestamp_and_truth_inconsistencies(tmp_path, frames):
    def mutate(f, topic, m):
        if f.index == 0 and topic == s.SUN.name:
            m.timestamp.nanos += 1
        if f.index == 3 and topic == s.TRUTH_STATE.name:
            m.position_m.x += 1.0
        if f.index == 5 and topic == s.TRUTH_STATE.name:
            return None
        return m

    path = tmp_path / "truth.mcap"
    reader = _mutated_reader(path, frames, mutate, {0, 3, 5})
    by_index = {k.index: k for k in reader.skipped}
    assert by_index[0].topic == s.SUN.name and f"header timestamp {frames[0].t_ns + 1} ns differs" in by_index[0].reason
    assert by_index[3].topic == s.TRUTH_POSE.name and "differs from /truth/state position_m" in by_index[3].reason
    assert by_index[5].topic == s.TRUTH_STATE.name and "truth is incomplete" in by_index[5].reason
