"""Reader integrity: frames counted from what the file holds (reordered, repeated, deleted records,
shared times), bounded reads, CRC-protected metadata, v1 files still read."""

from __future__ import annotations

import dataclasses
import struct
import warnings

import fuzz_cases as fc
import pytest
from mcap_synth import assert_frames_equal, frame_items, synthetic_frames, synthetic_info, write_raw

from opnav.mcap_format import DatasetError, DatasetReader
from opnav.mcap_format import schemas as s


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return fc.make_base(tmp_path_factory.mktemp("base"))


def _read(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        frames = list(reader)
    return reader, frames


def _write(tmp_path, base, case):
    path = tmp_path / "case.mcap"
    path.write_bytes(fc.apply(base, case))
    return path


def _chunks(base):
    return [i for i, r in enumerate(base.records) if r.opcode == fc.OP_CHUNK]


def test_reversed_and_repeated_chunks_yield_every_frame_once(tmp_path, base):
    chunks = _chunks(base)
    for case in (("reverse_chunks",), ("duplicate", chunks[3], base.data_end), ("move", chunks[-1], chunks[0])):
        path = _write(tmp_path, base, case)
        reader, frames = _read(path)
        assert [f.index for f in frames] == [f.index for f in base.frames], case
        for a, b in zip(base.frames, frames):
            assert_frames_equal(a, b)
        assert reader.summary()["frames_skipped"] == 0


def test_a_deleted_chunk_costs_its_frame_and_names_it(tmp_path, base):
    chunks = _chunks(base)
    last = chunks[-1]  # frame 5's own chunk; its deletion shifts the summary, which then fails its CRC
    reader, frames = _read(_write(tmp_path, base, ("delete", last)))
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert reader.frames_in_index is None and "fails its CRC" in reader.summary()["summary_problem"]


def test_a_deleted_middle_chunk_is_reported_by_its_index(tmp_path, base):
    chunks = _chunks(base)
    reader, frames = _read(_write(tmp_path, base, ("delete", chunks[-3])))
    lost = {f.index for f in base.frames} - {f.index for f in frames}
    assert lost
    named = {k.index for k in reader.skipped if k.index is not None} | {
        f.index for f in base.frames if f.t_ns in {k.t_ns for k in reader.skipped}
    }
    assert lost <= named
    for k in reader.skipped:
        assert str(reader.path) in k.reason


def test_exposures_sharing_a_log_time_are_each_skipped_by_index(tmp_path):
    frames = list(synthetic_frames(5, seed=4, width=16, height=12))
    frames[3] = dataclasses.replace(frames[3], t_ns=frames[2].t_ns)
    path = tmp_path / "shared.mcap"
    write_raw(path, synthetic_info(), frame_items(frames))
    reader, out = _read(path)
    assert [f.index for f in out] == [0, 1, 4]
    shared = [k for k in reader.skipped if k.t_ns == frames[2].t_ns]
    assert sorted(k.index for k in shared) == [2, 3]
    assert all("share log_time" in k.reason for k in shared)
    assert reader.frames_read + reader.summary()["frames_skipped"] == 5


def test_huge_declared_lengths_are_refused_before_allocating(tmp_path, base):
    chunk = _chunks(base)[2]
    for case in (("length", chunk, (1 << 64) - 1), ("chunk_field", chunk, 16, 1 << 62), ("chunk_field", chunk, 24, (1 << 64) - 1)):
        reader, frames = _read(_write(tmp_path, base, case))
        assert len(frames) == len(base.frames) - 1, case
        reasons = " ".join(k.reason for k in reader.skipped)
        assert "declares" in reasons or "damaged" in reasons, reasons


def test_a_damaged_metadata_value_refuses_the_file_naming_the_record(tmp_path, base):
    data = bytearray(base.data)
    at = data.index(b"1738100.0")  # radius_x_m of the Moon
    data[at] ^= 0x01  # '1' -> '0'
    path = tmp_path / "meta.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"metadata record 'opnav.body' fails its CRC") as info:
        DatasetReader(path)
    assert str(path) in str(info.value)


def _write_low(path, records, frames):
    """A dataset written with the plain mcap writer and the given metadata records."""
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import register_schema

    from opnav.mcap_format import frame_messages

    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        for name, data in records.items():
            w.add_metadata(name, data)
        channels = {}
        for frame in frames:
            for topic, msg in frame_messages(frame):
                if topic not in channels:
                    channels[topic] = w.register_channel(topic, "protobuf", register_schema(w, type(msg)))
                w.add_message(channels[topic], log_time=frame.t_ns, data=msg.SerializeToString(), publish_time=frame.t_ns)
        w.finish()


def test_v1_file_without_integrity_record_is_still_read_and_v11_needs_it(tmp_path):
    from opnav.mcap_format import metadata_records

    frames = list(synthetic_frames(3, seed=1, width=16, height=12))
    records = metadata_records(synthetic_info())
    del records[s.META_INTEGRITY]
    _write_low(tmp_path / "v11.mcap", records, frames)
    with pytest.raises(DatasetError, match="'opnav.integrity' is missing"):
        DatasetReader(tmp_path / "v11.mcap")
    records[s.META_GENERATOR] = {**records[s.META_GENERATOR], "format_version": "opnav.v1"}
    _write_low(tmp_path / "v1.mcap", records, frames)
    reader, out = _read(tmp_path / "v1.mcap")
    assert [f.index for f in out] == [0, 1, 2] and reader.info == synthetic_info()


def test_times_beyond_int64_are_skipped_per_frame(tmp_path):
    frames = list(synthetic_frames(3, seed=2, width=16, height=12))
    frames[2] = dataclasses.replace(frames[2], t_ns=2**63 + 5)
    path = tmp_path / "late.mcap"
    write_raw(path, synthetic_info(), frame_items(frames))
    reader, out = _read(path)
    assert [f.index for f in out] == [0, 1]
    (k,) = reader.skipped
    assert (k.t_ns, k.index) == (2**63 + 5, 2) and "not representable as int64 ns" in k.reason


def test_damaged_summary_schema_is_not_used(tmp_path, base):
    summary_schema = next(i for i, r in enumerate(base.records) if i > base.data_end and r.opcode == 0x03)
    r = base.records[summary_schema]
    data = bytearray(base.data)
    data[r.offset + 40] ^= 0x55
    path = tmp_path / "summary.mcap"
    path.write_bytes(bytes(data))
    reader, out = _read(path)
    assert len(out) == len(base.frames) and "fails its CRC" in reader.summary()["summary_problem"]
    (footer_crc,) = struct.unpack_from("<I", data, len(data) - 8 - 4)
    assert footer_crc != 0


def test_a_second_iteration_reuses_the_survey_until_the_file_changes(tmp_path, base, monkeypatch):
    """Replay reads the first frames once for its PSF, then the whole file: the layout is surveyed once while the
    file is the same, and again (with the new damage) once it changed; a partial first pass changes nothing."""
    from opnav.mcap_format import layout as lay

    chunks = _chunks(base)
    path = _write(tmp_path, base, ("reverse_chunks",))
    calls = []
    real = lay.survey
    monkeypatch.setattr(lay, "survey", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = DatasetReader(path)
        first = iter(reader)
        head = [next(first), next(first)]
        del first
        frames = list(reader)
        assert len(calls) == 1
        assert [f.index for f in head] == [0, 1] and [f.index for f in frames] == [f.index for f in base.frames]
        assert reader.summary()["frames_read"] == len(base.frames) and reader.summary()["frames_skipped"] == 0
        path.write_bytes(fc.apply(base, ("delete", chunks[-1])))
        frames = list(reader)
    assert len(calls) == 2 and [f.index for f in frames] == [0, 1, 2, 3, 4]
