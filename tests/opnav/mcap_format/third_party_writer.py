"""A third-party writer of an opnav v1.1 dataset, following datasets/README.md alone (no opnav import).

Usage: python third_party_writer.py OUT.mcap OPNAV_PB2.py  (the second: opnav.proto compiled by protoc)

Six 64² exposures of a Lambertian Moon at ~27° phase, ~15 px radius, from a straight approach.
Deliberate truth faults (the reader must flag each): frame 2 the conic's sign flipped, frame 3
body_center_cam_m 1 km off, frame 4 center_px 1 px off, frame 5 apparent_radius_rad = R/ρ
instead of asin(R/ρ).
"""

from __future__ import annotations

import importlib.util
import json
import sys
import zlib

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema
from scipy.spatial.transform import Rotation

R_MOON = 1737.4e3
GM_MOON = 4.9028e12
W = H = 64
FX = 300.0
K = np.array([[FX, 0.0, (W - 1) / 2 + 0.3], [0.0, FX, (H - 1) / 2 - 0.2], [0.0, 0.0, 1.0]])
T0 = 1_800_000_000_000_000_000
DT = 60 * 10**9


def crc_of(record: dict[str, str]) -> str:  # card: "Metadata integrity"
    text = json.dumps(record, sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    return f"{zlib.crc32(text.encode('utf-8')):08x}"


def camera_rotation(p: np.ndarray) -> np.ndarray:
    """inertial ← camera with +z towards the body centre, +y roughly along −inertial z."""
    z = -p / np.linalg.norm(p)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def truth(p: np.ndarray, R: np.ndarray) -> dict:
    """The card's definitions, for a sphere (body orientation identity)."""
    r = R.T @ -p
    A = R.T @ np.diag([R_MOON**-2] * 3) @ R
    Ar = A @ r
    M = np.outer(Ar, Ar) - (r @ Ar - 1.0) * A
    Kinv = np.linalg.inv(K)
    C = Kinv.T @ M @ Kinv
    C = 0.5 * (C + C.T)
    C /= np.linalg.norm(C)
    if C[0, 0] + C[1, 1] < 0:
        C = -C
    lam = np.linalg.eigvalsh(M)
    if np.sum(lam > 0) > 1:
        lam = -lam
    big = lam.max()
    half = np.arctan(np.sqrt(big / -np.sort(lam)[:2]))
    return {"r": r, "uv": (K @ (r / r[2]))[:2], "C": C, "radius": float(np.sqrt(half[0] * half[1]))}


def render(r_cam: np.ndarray, sun_cam: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Lambert sphere lit from ``sun_cam`` (camera frame), 4×4 samples per pixel, 2 DN read noise, bias 100 DN."""
    n = 4
    off = (np.arange(n) + 0.5) / n - 0.5
    u = (np.arange(W)[None, :, None, None] + off[None, None, None, :]).repeat(H, 0).repeat(n, 2)
    v = (np.arange(H)[:, None, None, None] + off[None, None, :, None]).repeat(W, 1).repeat(n, 3)
    d = np.stack([(u - K[0, 2]) / FX, (v - K[1, 2]) / FX, np.ones_like(u)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ r_cam
    disc = b**2 - (r_cam @ r_cam - R_MOON**2)
    hit = disc > 0
    t = b - np.sqrt(np.where(hit, disc, 0.0))
    normal = (t[..., None] * d - r_cam) / R_MOON
    cos_i = np.clip(normal @ sun_cam, 0.0, 1.0) * hit
    signal = 3000.0 * cos_i.mean(axis=(2, 3))
    return np.clip(np.round(signal + 100.0 + rng.normal(0.0, 2.0, signal.shape)), 0, 65535).astype("<u2")


def main(out: str, pb2_path: str) -> None:
    spec = importlib.util.spec_from_file_location("opnav_v1_pb2", pb2_path)
    pb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pb)
    rng = np.random.default_rng(7)
    metadata = {
        "opnav.generator": {"format_version": "opnav.v1.1", "generator": "third_party_writer.py 1.0", "opnav_version": "card-1.1", "seed": "0"},
        "opnav.body": {"name": "Moon", "radius_x_m": repr(R_MOON), "radius_y_m": repr(R_MOON), "radius_z_m": repr(R_MOON),
                       "gm_m3_s2": repr(GM_MOON)},
        "opnav.extra": {"n_frames": "6", "attitude_sigma_rad": "1e-05", "gain_e_per_dn": "2.0", "bias_dn": "100.0"},
    }
    metadata["opnav.integrity"] = {name: crc_of(record) for name, record in metadata.items()}
    velocity = np.array([-2000.0, 300.0, 100.0])
    p0 = np.array([3.6e7, 4.0e6, -2.0e6])
    with open(out, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
        w.start(profile="", library="third_party_writer.py")
        for name, record in metadata.items():
            w.add_metadata(name, record)
        channels: dict[str, int] = {}
        for i in range(6):
            t = T0 + i * DT
            p = p0 + velocity * (i * DT / 1e9)
            R = camera_rotation(p)
            q = Rotation.from_matrix(R).as_quat()
            tr = truth(p, R)
            sun = p / np.linalg.norm(p) + 0.5 * R[:, 0]  # body → Sun: behind the spacecraft, off to camera +x
            sun /= np.linalg.norm(sun)
            image = render(tr["r"], R.T @ sun, rng)
            if i == 2:
                tr["C"] = -tr["C"]
            if i == 3:
                tr["r"] = tr["r"] + np.array([1000.0, 0.0, 0.0])
                tr["uv"] = (K @ (tr["r"] / tr["r"][2]))[:2]  # consistent with the wrong centre, which the position contradicts
            if i == 4:
                tr["uv"] = tr["uv"] + np.array([1.0, 0.0])
            if i == 5:
                tr["radius"] = R_MOON / np.linalg.norm(p)
            stamp = {"timestamp": {"seconds": t // 10**9, "nanos": t % 10**9}}

            def transform(child: str, quat, translation=(0.0, 0.0, 0.0)) -> FrameTransform:
                tf = FrameTransform(parent_frame_id="inertial", child_frame_id=child, **stamp)
                tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = (float(c) for c in quat)
                tf.translation.x, tf.translation.y, tf.translation.z = (float(c) for c in translation)
                return tf

            Kl = K.ravel().tolist()
            messages = {
                "/camera/calibration": CameraCalibration(
                    frame_id="camera", width=W, height=H, distortion_model="plumb_bob", D=[0.0] * 5, K=Kl,
                    R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=[Kl[0], 0, Kl[2], 0, 0, Kl[4], Kl[5], 0, 0, 0, 1, 0], **stamp),
                "/camera/attitude": transform("camera", q),
                "/camera/exposure": pb.Exposure(frame_index=i, exposure_s=0.01, **stamp),
                "/body/orientation": transform("body", (0.0, 0.0, 0.0, 1.0)),
                "/sun": pb.SunDirection(frame_id="inertial", direction=pb.Vector3(**dict(zip("xyz", sun.tolist()))),
                                        distance_m=1.496e11, **stamp),
                "/truth/camera_pose": transform("camera_true", q, p),
                "/truth/state": pb.TruthState(
                    frame_id="inertial", position_m=pb.Vector3(**dict(zip("xyz", p.tolist()))),
                    velocity_mps=pb.Vector3(**dict(zip("xyz", velocity.tolist()))),
                    body_center_cam_m=pb.Vector3(**dict(zip("xyz", tr["r"].tolist()))),
                    center_px=pb.PixelPoint(u=float(tr["uv"][0]), v=float(tr["uv"][1])),
                    limb_conic=tr["C"].ravel().tolist(), apparent_radius_rad=tr["radius"], **stamp),
                "/camera/image": RawImage(frame_id="camera", width=W, height=H, encoding="mono16", step=2 * W,
                                          data=image.tobytes(), **stamp),
            }
            for topic, msg in messages.items():
                if topic not in channels:
                    channels[topic] = w.register_channel(topic, "protobuf", register_schema(w, type(msg)))
                w.add_message(channels[topic], log_time=t, data=msg.SerializeToString(), publish_time=t)
        w.finish()
    assert not any(m == "opnav" or m.startswith("opnav.") for m in sys.modules), "the writer must not use opnav"


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
