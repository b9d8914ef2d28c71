"""MCAP dataset format: exact round trip, message layout, schemas vs .proto, streaming memory, atomic write."""

from __future__ import annotations

import json
import re
import struct
import tracemalloc
import zlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from mcap_synth import T0_NS, assert_frames_equal, synthetic_frames, synthetic_info
from scipy.spatial.transform import Rotation

from opnav.frame import Frame, FrameTruth, StarTruth
from opnav.mcap_format import DatasetReader, DatasetWriter, write_dataset
from opnav.mcap_format import schemas as s

PROTO = Path(__file__).resolve().parents[3] / "datasets" / "opnav" / "v1" / "opnav.proto"


def _mixed_frames() -> list[Frame]:
    """Frames with truth and stars, truth without stars, an empty star list, and no truth at all."""
    frames = list(synthetic_frames(6, seed=3))
    no_truth = list(synthetic_frames(3, seed=4, truth=False))
    empty = frames[1]
    empty = Frame(**{**empty.__dict__, "truth": FrameTruth(**{**empty.truth.__dict__, "stars": StarTruth(
        np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3)), np.zeros(0))})})
    out = frames[:1] + [empty] + frames[2:]
    t = out[-1].t_ns
    for k, f in enumerate(no_truth):
        out.append(Frame(**{**f.__dict__, "index": len(out), "t_ns": t + (k + 1) * 7}))
    return out


def test_round_trip_is_exact(tmp_path):
    frames = _mixed_frames()
    path = tmp_path / "rt.mcap"
    assert write_dataset(path, synthetic_info(), frames, chunk_size=4096) == len(frames)
    reader = DatasetReader(path)
    assert reader.info == synthetic_info()
    out = list(reader)
    assert len(out) == len(frames)
    for a, b in zip(frames, out):
        assert_frames_equal(a, b)
    assert out[1].truth.stars.uv_px.shape == (0, 2)
    assert out[-1].truth is None
    assert reader.skipped == [] and reader.frames_read == len(frames)
    summary = reader.summary()
    assert summary["frames_skipped"] == 0 and summary["frames_in_index"] == len(frames)
    assert not summary["read_sequentially"]
    assert [f.t_ns for f in DatasetReader(path)] == [f.t_ns for f in frames]  # a second reader, same frames


def test_info_without_scenario_toml_round_trips(tmp_path):
    info = synthetic_info(toml=False)
    path = tmp_path / "no_toml.mcap"
    write_dataset(path, info, synthetic_frames(2))
    assert DatasetReader(path).info == info
    assert "scenario_toml" not in DatasetReader(path).info.extra


def test_message_layout_times_compression_and_metadata(tmp_path):
    frames = list(synthetic_frames(5, seed=7))
    path = tmp_path / "layout.mcap"
    write_dataset(path, synthetic_info(), frames, chunk_size=2048)
    times = {f.t_ns for f in frames}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        schema_of = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schema_of == {t.name: t.schema_name for t in s.TOPICS}
        assert schema_of["/camera/image"] == "foxglove.RawImage"
        assert schema_of["/camera/calibration"] == "foxglove.CameraCalibration"
        assert schema_of["/camera/attitude"] == schema_of["/truth/camera_pose"] == "foxglove.FrameTransform"
        per_time: dict[int, list[str]] = {}
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            assert message.log_time == message.publish_time and message.log_time in times
            assert decoded.timestamp.seconds * 10**9 + decoded.timestamp.nanos == message.log_time
            per_time.setdefault(message.log_time, []).append(channel.topic)
            if channel.topic == "/camera/image":
                assert decoded.encoding == "mono16" and decoded.step == 2 * decoded.width
            if channel.topic == "/camera/calibration":
                assert decoded.distortion_model == "plumb_bob" and len(decoded.D) == 5
            if channel.topic in s.TRANSFORM_FRAMES:
                assert (decoded.parent_frame_id, decoded.child_frame_id) == s.TRANSFORM_FRAMES[channel.topic]
        assert sorted(per_time) == sorted(times)
        assert all(len(v) == len(set(v)) for v in per_time.values())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert set(metadata) == {"opnav.body", "opnav.frames", "opnav.units", "opnav.scenario", "opnav.generator", "opnav.extra", "opnav.integrity"}
    for name, data in metadata.items():  # the card's definition of the integrity CRC, recomputed here
        text = json.dumps(dict(data), sort_keys=True, ensure_ascii=False, separators=(",", ":"))
        assert name == "opnav.integrity" or metadata["opnav.integrity"][name] == f"{zlib.crc32(text.encode()):08x}"
    assert metadata["opnav.body"]["name"] == "Moon"
    assert float(metadata["opnav.body"]["gm_m3_s2"]) == 4.9028000661e12
    assert metadata["opnav.generator"]["seed"] == "1234" and metadata["opnav.generator"]["format_version"] == "opnav.v1.1"
    assert metadata["opnav.scenario"]["toml"].startswith('name = "synthetic"')
    assert metadata["opnav.units"]["length"] == "m"


def test_chunk_data_and_summary_crcs_are_written(tmp_path):
    path = tmp_path / "crc.mcap"
    write_dataset(path, synthetic_info(), synthetic_frames(4, seed=2), chunk_size=2048)
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes and all(c.compressed_size > 0 for c in summary.chunk_indexes)
    footer = len(data) - 8 - 29
    summary_start, _, summary_crc = struct.unpack_from("<QQI", data, footer + 9)
    assert summary_crc == zlib.crc32(data[summary_start : footer + 9 + 16]) != 0
    data_end = summary_start - 13
    assert data[data_end] == 0x0F
    (data_crc,) = struct.unpack_from("<I", data, data_end + 9)
    assert data_crc == zlib.crc32(data[:data_end]) != 0
    for c in summary.chunk_indexes:
        (crc,) = struct.unpack_from("<I", data, c.chunk_start_offset + 9 + 24)
        assert crc != 0


def test_frame_transform_is_pose_of_child_in_parent(tmp_path):
    """foxglove: p_parent = R p_child + t.  For /truth/camera_pose the body centre (inertial origin)
    seen from the camera is then c = -Rᵀ t, which must equal the independently built truth."""
    rng = np.random.default_rng(11)
    position = np.array([3.0e7, -1.2e7, 4.0e6])
    boresight = -position / np.linalg.norm(position)
    # camera z along the boresight; x, y completed to a right-handed frame
    x = np.cross([0.0, 0.0, 1.0], boresight)
    x /= np.linalg.norm(x)
    R_inertial_from_cam = np.column_stack([x, np.cross(boresight, x), boresight])
    q = Rotation.from_matrix(R_inertial_from_cam).as_quat()
    base = next(synthetic_frames(1, seed=2))
    truth = FrameTruth(position, rng.normal(size=3), q, np.array([0.0, 0.0, np.linalg.norm(position)]),
                       np.array([11.5, 7.5]), np.eye(3), 0.05)
    frame = Frame(**{**base.__dict__, "truth": truth})
    path = tmp_path / "tf.mcap"
    write_dataset(path, synthetic_info(), [frame])
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        (_, _, _, tf), = reader.iter_decoded_messages(topics=["/truth/camera_pose"])
    R = Rotation.from_quat([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w]).as_matrix()
    t = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
    np.testing.assert_allclose(-R.T @ t, truth.body_center_cam_m, atol=1e-6)
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], boresight, atol=1e-12)  # camera +z in inertial


_PROTO_TYPES = {"double": s._DOUBLE, "int64": s._INT64, "string": s._STRING}


def _parse_proto(text: str) -> tuple[str, list[str], dict[str, list[tuple[str, int, int, bool, str]]]]:
    text = re.sub(r"//[^\n]*", "", text)
    package = re.search(r"^\s*package\s+([\w.]+)\s*;", text, re.M).group(1)
    imports = re.findall(r'^\s*import\s+"([^"]+)"\s*;', text, re.M)
    messages = {}
    for name, body in re.findall(r"message\s+(\w+)\s*\{([^}]*)\}", text):
        fields = []
        for repeated, ftype, fname, number in re.findall(r"(repeated\s+)?([\w.]+)\s+(\w+)\s*=\s*(\d+)\s*;", body):
            if ftype in _PROTO_TYPES:
                fields.append((fname, int(number), _PROTO_TYPES[ftype], bool(repeated), ""))
            else:
                full = "." + ftype if "." in ftype else f".{package}.{ftype}"
                fields.append((fname, int(number), s._MESSAGE, bool(repeated), full))
        messages[name] = fields
    return package, imports, messages


def test_checked_in_proto_matches_runtime_descriptor():
    package, imports, messages = _parse_proto(PROTO.read_text())
    fdp = s.file_descriptor_proto()
    assert package == fdp.package == "opnav.v1"
    assert imports == list(fdp.dependency)
    runtime = {
        m.name: [(f.name, f.number, f.type, f.label == f.LABEL_REPEATED, f.type_name) for f in m.field]
        for m in fdp.message_type
    }
    assert messages == runtime
    for name in messages:  # the classes really are built from this descriptor
        assert [f.name for f in getattr(s, name).DESCRIPTOR.fields] == [f[0] for f in messages[name]]


def _peak_bytes_reading(path: Path) -> int:
    tracemalloc.start()
    reader = DatasetReader(path)
    n = sum(1 for _ in reader)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert n == reader.frames_read
    return peak


def test_streaming_memory_does_not_grow_with_file_length(tmp_path):
    small, large = tmp_path / "f20.mcap", tmp_path / "f200.mcap"
    kwargs = dict(width=128, height=128, stars=2)
    write_dataset(small, synthetic_info(), synthetic_frames(20, **kwargs), chunk_size=16384)
    write_dataset(large, synthetic_info(), synthetic_frames(200, **kwargs), chunk_size=16384)
    assert large.stat().st_size > 9 * small.stat().st_size
    peak_small, peak_large = _peak_bytes_reading(small), _peak_bytes_reading(large)
    image_bytes = 128 * 128 * 2
    # Keeping the 180 extra frames would add > 180 images; only the MCAP chunk index (under 1 KiB a
    # chunk) may grow with the file.
    assert peak_large - peak_small < 180 * image_bytes / 20, (peak_small, peak_large)
    assert peak_large < 2 * peak_small, (peak_small, peak_large)


def test_writer_rejects_bad_frames_naming_them(tmp_path):
    frame = next(synthetic_frames(1))
    bad = {
        "image must be a 2-D uint16": {"image": frame.image.astype(np.float32)},
        "disagrees with the camera size": {"image": frame.image[:, :-1].copy()},
        "quaternion is not unit": {"q_inertial_from_cam": frame.q_inertial_from_cam * 1.01},
        "expected 4 finite numbers": {"q_inertial_from_body": np.array([np.nan, 0.0, 0.0, 1.0])},
        "sun_dir_inertial must be a finite unit": {"sun_dir_inertial": np.array([1.0, 1.0, 0.0])},
        "exposure_s must be positive": {"exposure_s": 0.0},
    }
    for text, change in bad.items():
        with open(tmp_path / "w.mcap", "wb") as f, pytest.raises(ValueError, match=text) as info:
            with DatasetWriter(f, synthetic_info()) as writer:
                writer.write(Frame(**{**frame.__dict__, **change}))
        assert f"frame 0 (t_ns={T0_NS})" in str(info.value)
    with open(tmp_path / "w.mcap", "wb") as f, pytest.raises(ValueError, match="is not after the previous"):
        with DatasetWriter(f, synthetic_info()) as writer:
            writer.write(frame)
            writer.write(Frame(**{**frame.__dict__, "index": 1}))


def test_write_dataset_is_atomic(tmp_path):
    path = tmp_path / "out.mcap"

    def failing():
        yield from synthetic_frames(3)
        raise RuntimeError("simulator crashed")

    with pytest.raises(RuntimeError, match="simulator crashed"):
        write_dataset(path, synthetic_info(), failing())
    assert list(tmp_path.iterdir()) == []

    write_dataset(path, synthetic_info(), synthetic_frames(2))
    before = path.read_bytes()
    bad = Frame(**{**next(synthetic_frames(1)).__dict__, "exposure_s": -1.0})
    with pytest.raises(ValueError, match="exposure_s"):
        write_dataset(path, synthetic_info(), [bad])
    assert path.read_bytes() == before  # the old file survives a failed rewrite
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]
    assert len(list(DatasetReader(path))) == 2


CARD = Path(__file__).resolve().parents[3] / "datasets" / "README.md"


def test_dataset_card_lists_exactly_the_topics_and_schemas():
    rows = re.findall(r"^\| `(/[\w/]+)` \| `([\w.]+)` \| (yes|no\*?) \|", CARD.read_text(), re.M)
    assert {(t, schema, req == "yes") for t, schema, req in rows} == {(t.name, t.schema_name, t.required) for t in s.TOPICS}


def test_file_written_from_the_card_alone_is_read(tmp_path):
    """A third-party writer: plain mcap_protobuf + the schema classes, following datasets/README.md only."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from mcap_protobuf.writer import Writer

    rng = np.random.default_rng(21)
    image = rng.integers(0, 4096, size=(6, 8), dtype=np.uint16)
    q = Rotation.from_euler("zyx", [0.1, 0.2, 0.3]).as_quat()
    t = 1_700_000_000_000_000_001
    stamp = dict(timestamp={"seconds": t // 10**9, "nanos": t % 10**9})

    def transform(child):
        tf = FrameTransform(parent_frame_id="inertial", child_frame_id=child, **stamp)
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = q
        return tf

    path = tmp_path / "third_party.mcap"
    with open(path, "wb") as f, Writer(f) as w:
        w.add_metadata("opnav.generator", {"format_version": "opnav.v1", "generator": "card", "seed": "0"})
        w.add_metadata("opnav.body", {"name": "Mars", "radius_x_m": "3396190.0", "radius_y_m": "3396190.0",
                                      "radius_z_m": "3376200.0", "gm_m3_s2": "42828370000000.0"})
        messages = {
            "/camera/calibration": CameraCalibration(frame_id="camera", width=8, height=6, distortion_model="plumb_bob",
                                                     D=[0.0] * 5, K=[100.0, 0, 3.5, 0, 100.0, 2.5, 0, 0, 1], **stamp),
            "/camera/attitude": transform("camera"),
            "/camera/exposure": s.Exposure(frame_index=0, exposure_s=0.02, **stamp),
            "/body/orientation": transform("body"),
            "/sun": s.SunDirection(frame_id="inertial", direction=s.Vector3(x=0.0, y=1.0, z=0.0), **stamp),
            "/camera/image": RawImage(frame_id="camera", width=8, height=6, encoding="mono16", step=16,
                                      data=image.astype("<u2").tobytes(), **stamp),
        }
        for topic, msg in messages.items():
            w.write_message(topic, msg, log_time=t, publish_time=t)
    reader = DatasetReader(path)
    (frame,) = list(reader)
    assert reader.info.body == "Mars" and reader.info.radii_m == (3396190.0, 3396190.0, 3376200.0)
    assert np.array_equal(frame.image, image) and frame.t_ns == t and frame.truth is None
    assert frame.camera.K[0, 2] == 3.5 and frame.exposure_s == 0.02
    assert np.array_equal(frame.q_inertial_from_cam, q) and np.array_equal(frame.sun_dir_inertial, [0.0, 1.0, 0.0])


def test_padded_rows_and_16uc1_alias_are_read(tmp_path):
    from mcap_synth import frame_items, write_raw

    frames = list(synthetic_frames(2, seed=8, width=10, height=4))

    def mutate(frame, topic, msg):
        if topic == "/camera/image" and frame.index == 0:  # 6 padding bytes at the end of each row
            rows = np.frombuffer(msg.data, np.uint8).reshape(4, 20)
            msg.data = np.hstack([rows, np.full((4, 6), 0xAB, np.uint8)]).tobytes()
            msg.step = 26
        if topic == "/camera/image" and frame.index == 1:
            msg.encoding = "16UC1"
        return msg

    path = tmp_path / "padded.mcap"
    write_raw(path, synthetic_info(), frame_items(frames, mutate))
    out = list(DatasetReader(path))
    for a, b in zip(frames, out, strict=True):
        assert_frames_equal(a, b)
