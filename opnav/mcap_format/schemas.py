"""Protobuf schemas and topic table of the opnav MCAP dataset format (version ``opnav.v1``).

Foxglove schemas carry everything they fit (image, calibration, transforms); the rest is the
custom package ``opnav.v1`` whose checked-in text is ``datasets/opnav/v1/opnav.proto``.  The
Python classes of ``opnav.v1`` are built without protoc: a ``FileDescriptorProto`` assembled
here is added to a private descriptor pool and turned into classes with
``message_factory.GetMessageClass``.  ``tests/opnav/mcap_format/test_mcap_format.py`` checks field by field that
this descriptor and the ``.proto`` text agree.

Transform direction (checked against the comments of ``foxglove.FrameTransform`` in
foxglove-schemas-protobuf 0.4): a FrameTransform is the pose of the child frame in the parent
frame, p_parent = R(rotation) · p_child + translation.  With parent ``inertial`` and child
``camera`` its rotation is therefore ``q_inertial_from_cam``, exactly opnav's convention.
"""

from __future__ import annotations

from dataclasses import dataclass

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

FORMAT_VERSION = "opnav.v1.1"  # what the writer writes (dataset card v1.1)
FORMAT_VERSION_V1 = "opnav.v1"  # still read: no opnav.integrity record
PROTO_FILE_NAME = "opnav/v1/opnav.proto"  # relative to datasets/, as in the descriptor

# (name, number, type, repeated, message type) per field, in declaration order.
_T = descriptor_pb2.FieldDescriptorProto
_DOUBLE, _INT64, _STRING, _MESSAGE = _T.TYPE_DOUBLE, _T.TYPE_INT64, _T.TYPE_STRING, _T.TYPE_MESSAGE
_TIMESTAMP = ".google.protobuf.Timestamp"
_V3 = ".opnav.v1.Vector3"

MESSAGE_FIELDS: dict[str, list[tuple[str, int, int, bool, str]]] = {
    "Vector3": [("x", 1, _DOUBLE, False, ""), ("y", 2, _DOUBLE, False, ""), ("z", 3, _DOUBLE, False, "")],
    "PixelPoint": [("u", 1, _DOUBLE, False, ""), ("v", 2, _DOUBLE, False, "")],
    "SunDirection": [
        ("timestamp", 1, _MESSAGE, False, _TIMESTAMP),
        ("frame_id", 2, _STRING, False, ""),
        ("direction", 3, _MESSAGE, False, _V3),
        ("distance_m", 4, _DOUBLE, False, ""),
    ],
    "Exposure": [
        ("timestamp", 1, _MESSAGE, False, _TIMESTAMP),
        ("frame_index", 2, _INT64, False, ""),
        ("exposure_s", 3, _DOUBLE, False, ""),
    ],
    "CramerRaoBound": [("center_cov_px2", 1, _DOUBLE, True, ""), ("radius_sigma_px", 2, _DOUBLE, False, "")],
    "TruthState": [
        ("timestamp", 1, _MESSAGE, False, _TIMESTAMP),
        ("frame_id", 2, _STRING, False, ""),
        ("position_m", 3, _MESSAGE, False, _V3),
        ("velocity_mps", 4, _MESSAGE, False, _V3),
        ("body_center_cam_m", 5, _MESSAGE, False, _V3),
        ("center_px", 6, _MESSAGE, False, ".opnav.v1.PixelPoint"),
        ("limb_conic", 7, _DOUBLE, True, ""),
        ("apparent_radius_rad", 8, _DOUBLE, False, ""),
        ("crlb", 9, _MESSAGE, False, ".opnav.v1.CramerRaoBound"),
    ],
    "StarTruth": [
        ("timestamp", 1, _MESSAGE, False, _TIMESTAMP),
        ("u_px", 2, _DOUBLE, True, ""),
        ("v_px", 3, _DOUBLE, True, ""),
        ("flux_e", 4, _DOUBLE, True, ""),
        ("dir_x", 5, _DOUBLE, True, ""),
        ("dir_y", 6, _DOUBLE, True, ""),
        ("dir_z", 7, _DOUBLE, True, ""),
        ("magnitude", 8, _DOUBLE, True, ""),
    ],
}


def file_descriptor_proto() -> descriptor_pb2.FileDescriptorProto:
    """The ``FileDescriptorProto`` of ``opnav/v1/opnav.proto`` (proto3, package ``opnav.v1``)."""
    fdp = descriptor_pb2.FileDescriptorProto(
        name=PROTO_FILE_NAME, package="opnav.v1", syntax="proto3", dependency=[timestamp_pb2.DESCRIPTOR.name]
    )
    for message_name, fields in MESSAGE_FIELDS.items():
        message = fdp.message_type.add(name=message_name)
        for name, number, ftype, repeated, type_name in fields:
            field = message.field.add(name=name, number=number, type=ftype, json_name=_json_name(name))
            field.label = _T.LABEL_REPEATED if repeated else _T.LABEL_OPTIONAL
            if type_name:
                field.type_name = type_name
    return fdp


def _json_name(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(part.capitalize() for part in rest)


def _build_classes() -> dict[str, type]:
    pool = descriptor_pool.DescriptorPool()
    timestamp_fdp = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(timestamp_fdp)
    pool.Add(timestamp_fdp)
    pool.Add(file_descriptor_proto())
    return {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"opnav.v1.{name}"))
        for name in MESSAGE_FIELDS
    }


_CLASSES = _build_classes()
Vector3 = _CLASSES["Vector3"]
PixelPoint = _CLASSES["PixelPoint"]
SunDirection = _CLASSES["SunDirection"]
Exposure = _CLASSES["Exposure"]
CramerRaoBound = _CLASSES["CramerRaoBound"]
TruthState = _CLASSES["TruthState"]
StarTruth = _CLASSES["StarTruth"]


@dataclass(frozen=True)
class Topic:
    """One channel of the format: topic name, protobuf schema class and whether a frame needs it."""

    name: str
    schema: type
    required: bool

    @property
    def schema_name(self) -> str:
        return self.schema.DESCRIPTOR.full_name


IMAGE = Topic("/camera/image", RawImage, True)
CALIBRATION = Topic("/camera/calibration", CameraCalibration, True)
ATTITUDE = Topic("/camera/attitude", FrameTransform, True)
EXPOSURE = Topic("/camera/exposure", Exposure, True)
BODY_ORIENTATION = Topic("/body/orientation", FrameTransform, True)
SUN = Topic("/sun", SunDirection, True)
TRUTH_POSE = Topic("/truth/camera_pose", FrameTransform, False)
TRUTH_STATE = Topic("/truth/state", TruthState, False)
TRUTH_STARS = Topic("/truth/stars", StarTruth, False)

# Write order inside one exposure: the image last, so that with a chunk size below one image
# every chunk closes at an exposure boundary and damage to a chunk costs whole frames only.
TOPICS: tuple[Topic, ...] = (
    CALIBRATION,
    ATTITUDE,
    EXPOSURE,
    BODY_ORIENTATION,
    SUN,
    TRUTH_POSE,
    TRUTH_STATE,
    TRUTH_STARS,
    IMAGE,
)
TOPICS_BY_NAME: dict[str, Topic] = {t.name: t for t in TOPICS}

# Frame ids (foxglove frame_id / parent_frame_id / child_frame_id).
FRAME_INERTIAL = "inertial"
FRAME_CAMERA = "camera"
FRAME_CAMERA_TRUE = "camera_true"
FRAME_BODY = "body"
# (parent, child) of each FrameTransform topic.
TRANSFORM_FRAMES: dict[str, tuple[str, str]] = {
    ATTITUDE.name: (FRAME_INERTIAL, FRAME_CAMERA),
    BODY_ORIENTATION.name: (FRAME_INERTIAL, FRAME_BODY),
    TRUTH_POSE.name: (FRAME_INERTIAL, FRAME_CAMERA_TRUE),
}

IMAGE_ENCODING = "mono16"
DISTORTION_MODEL = "plumb_bob"

# MCAP metadata record names.
META_BODY = "opnav.body"
META_FRAMES = "opnav.frames"
META_UNITS = "opnav.units"
META_SCENARIO = "opnav.scenario"
META_GENERATOR = "opnav.generator"
META_EXTRA = "opnav.extra"
META_INTEGRITY = "opnav.integrity"  # CRC-32 of every other metadata record (card v1.1)
SCENARIO_TOML_KEY = "scenario_toml"  # DatasetInfo.extra key whose text goes to opnav.scenario/toml
