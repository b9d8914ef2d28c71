"""Synthetic Frames for the MCAP format tests (random images and states; no simulator)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from opnav.camera import Camera
from opnav.frame import DatasetInfo, Frame, FrameTruth, StarTruth

T0_NS = 1_800_000_000_123_456_789
DT_NS = 2_000_000_000


def synthetic_info(*, toml: bool = True) -> DatasetInfo:
    extra = {"operator": "tests", "note": "ünïcode ✓"}
    if toml:
        extra["scenario_toml"] = 'name = "synthetic"\n[camera]\nwidth = 24\n'
    return DatasetInfo(
        body="Moon",
        radii_m=(1738.1e3, 1738.1e3, 1736.0e3),
        gm=4.9028000661e12,
        scenario="synthetic",
        seed=1234,
        generator="tests/mcap_synth.py",
        epoch_utc="2027-01-15T00:00:00Z",
        extra=extra,
    )


def synthetic_frames(n: int, *, seed: int = 0, width: int = 24, height: int = 16, truth: bool = True, stars: int = 3):
    """n frames with random uint16 images, random unit quaternions and truth with random floats."""
    rng = np.random.default_rng(seed)
    camera = Camera(410.123456789, 409.5, (width - 1) / 2 + 0.25, (height - 1) / 2 - 0.125, width, height,
                    (-0.01, 0.002, 1e-4, -2e-4, 1e-5))
    for i in range(n):
        q_cam = Rotation.random(random_state=rng.integers(1 << 31)).as_quat()
        q_body = Rotation.random(random_state=rng.integers(1 << 31)).as_quat()
        sun = rng.normal(size=3)
        sun /= np.linalg.norm(sun)
        star_truth = None
        if stars >= 0 and i % 2 == 0:
            dirs = rng.normal(size=(stars, 3))
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            star_truth = StarTruth(rng.uniform(0, width, (stars, 2)), rng.uniform(1e3, 1e5, stars), dirs,
                                   rng.uniform(2, 9, stars))
        frame_truth = None
        if truth:
            frame_truth = FrameTruth(
                position_m=rng.normal(size=3) * 1e7,
                velocity_mps=rng.normal(size=3) * 1e3,
                q_inertial_from_cam=Rotation.random(random_state=rng.integers(1 << 31)).as_quat(),
                body_center_cam_m=rng.normal(size=3) * 1e7,
                center_px=rng.uniform(0, width, 2),
                limb_conic=rng.normal(size=(3, 3)),
                apparent_radius_rad=float(rng.uniform(0.001, 0.1)),
                stars=star_truth,
            )
        yield Frame(
            index=i,
            t_ns=T0_NS + i * DT_NS,
            image=rng.integers(0, 65536, size=(height, width), dtype=np.uint16),
            camera=camera,
            exposure_s=float(rng.uniform(0.001, 0.5)),
            q_inertial_from_cam=q_cam,
            q_inertial_from_body=q_body,
            sun_dir_inertial=sun,
            truth=frame_truth,
            sun_distance_m=float(rng.uniform(1e11, 2e11)),
        )


def assert_frames_equal(a: Frame, b: Frame) -> None:
    """Exact equality of every field (arrays bit for bit, dtypes included)."""
    assert a.index == b.index and a.t_ns == b.t_ns
    assert a.image.dtype == b.image.dtype == np.uint16
    assert np.array_equal(a.image, b.image)
    assert a.camera == b.camera
    assert a.exposure_s == b.exposure_s and a.sun_distance_m == b.sun_distance_m
    for name in ("q_inertial_from_cam", "q_inertial_from_body", "sun_dir_inertial"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert (a.truth is None) == (b.truth is None)
    if a.truth is not None:
        for name in ("position_m", "velocity_mps", "q_inertial_from_cam", "body_center_cam_m", "center_px", "limb_conic"):
            x, y = np.asarray(getattr(a.truth, name)), np.asarray(getattr(b.truth, name))
            assert x.shape == y.shape and np.array_equal(x, y), name
        assert a.truth.apparent_radius_rad == b.truth.apparent_radius_rad
        assert (a.truth.stars is None) == (b.truth.stars is None)
        if a.truth.stars is not None:
            for name in ("uv_px", "flux_e", "dir_inertial", "magnitude"):
                x, y = np.asarray(getattr(a.truth.stars, name)), np.asarray(getattr(b.truth.stars, name))
                assert x.shape == y.shape and np.array_equal(x, y), name


def write_raw(path, info: DatasetInfo, items, *, chunk_size: int = 1 << 20) -> None:
    """Write (topic, message or raw bytes, log_time[, publish_time]) items with the low-level mcap
    writer, one channel per (topic, schema) pair, so tests can build files the DatasetWriter
    refuses to write (wrong schema on a topic, undecodable bytes, unknown topics)."""
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import register_schema

    from opnav.mcap_format import metadata_records
    from opnav.mcap_format import schemas as s

    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="", library="tests")
        for name, data in metadata_records(info).items():
            writer.add_metadata(name, data)
        schema_ids: dict[str, int] = {}
        channel_ids: dict[tuple[str, str], int] = {}
        for item in items:
            topic, message, log_time = item[:3]
            publish_time = item[3] if len(item) > 3 else log_time
            if isinstance(message, bytes):  # raw bytes on the topic's normal schema
                cls, data = s.TOPICS_BY_NAME[topic].schema, message
            else:
                cls, data = type(message), message.SerializeToString()
            name = cls.DESCRIPTOR.full_name
            if name not in schema_ids:
                schema_ids[name] = register_schema(writer, cls)
            key = (topic, name)
            if key not in channel_ids:
                channel_ids[key] = writer.register_channel(topic=topic, message_encoding="protobuf", schema_id=schema_ids[name])
            writer.add_message(channel_ids[key], log_time=log_time, data=data, publish_time=publish_time)
        writer.finish()


def frame_items(frames, mutate=None):
    """(topic, message, t) items of frames via the real frame_messages; ``mutate(frame, topic, msg)``
    may return a replacement message, bytes, or None to drop the message."""
    from opnav.mcap_format import frame_messages

    for frame in frames:
        for topic, msg in frame_messages(frame):
            if mutate is not None:
                msg = mutate(frame, topic, msg)
                if msg is None:
                    continue
            yield topic, msg, frame.t_ns
