"""The MCAP store's topics and message schemas, shared by the writer (ingest) and the readers (store).

Images, flow and transforms use Foxglove's well-known protobuf schemas so that every file opens in
Foxglove. Kinematics and gestures have surgeme's own protobuf messages, built here from descriptors
(no protoc step): one sub-message per manipulator with one named double per column, so that Foxglove's
Plot panel can plot e.g. ``/kinematics.psml.gripper`` by name, and doubles round-trip the text rows exactly.
"""

from __future__ import annotations

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

from surgeme.ingest.jigsaws import MANIPULATOR_FIELDS, MANIPULATORS

PACKAGE = "surgeme"
KINEMATICS_SCHEMA = f"{PACKAGE}.Kinematics"
GESTURE_SCHEMA = f"{PACKAGE}.Gesture"

TOPIC_KINEMATICS = "/kinematics"
TOPIC_GESTURE = "/gesture"
TOPIC_TF = "/tf"
TRIAL_METADATA = "trial"
INDEX_FILE = "index.parquet"
"""One row per trial, beside the MCAP files (``STORE/index.parquet``)."""
SEGMENTS_FILE = "segments.parquet"
"""One row per gesture segment (``STORE/segments.parquet``)."""
TRANSCRIPTION_ATTACHMENT = "transcription.txt"

FLOW_SCALE = 64.0
"""Flow is stored as ``round(FLOW_SCALE * flow) + FLOW_OFFSET`` in uint16: 1/64 px steps, ±512 px range."""
FLOW_OFFSET = 32768
FLOW_LAYOUT = "u_above_v"
UNLABELLED = ""
"""The gesture label of frames outside every segment."""


def image_topic(camera: str) -> str:
    return f"/camera/{camera}/image"


def flow_topic(camera: str) -> str:
    return f"/camera/{camera}/flow"


def flow_preview_topic(camera: str) -> str:
    return f"/camera/{camera}/flow_preview"


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    double = descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE
    int32 = descriptor_pb2.FieldDescriptorProto.TYPE_INT32
    string = descriptor_pb2.FieldDescriptorProto.TYPE_STRING
    message = descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE
    optional = descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL

    proto = descriptor_pb2.FileDescriptorProto(name="surgeme.proto", package=PACKAGE, syntax="proto3")
    proto.dependency.append("google/protobuf/timestamp.proto")
    manipulator = proto.message_type.add(name="Manipulator")
    for number, name in enumerate(MANIPULATOR_FIELDS, start=1):
        manipulator.field.add(name=name, number=number, type=double, label=optional)

    kinematics = proto.message_type.add(name="Kinematics")
    kinematics.field.add(
        name="timestamp", number=1, type=message, label=optional, type_name=".google.protobuf.Timestamp"
    )
    kinematics.field.add(name="frame", number=2, type=int32, label=optional)
    for number, name in enumerate(MANIPULATORS, start=3):
        kinematics.field.add(
            name=name, number=number, type=message, label=optional, type_name=f".{PACKAGE}.Manipulator"
        )

    gesture = proto.message_type.add(name="Gesture")
    gesture.field.add(
        name="timestamp", number=1, type=message, label=optional, type_name=".google.protobuf.Timestamp"
    )
    for number, (name, kind) in enumerate(
        [
            ("frame", int32),
            ("gesture", string),
            ("description", string),
            ("segment_start", int32),
            ("segment_end", int32),
        ],
        start=2,
    ):
        gesture.field.add(name=name, number=number, type=kind, label=optional)
    return proto


def _build_classes() -> tuple[type, type]:
    pool = descriptor_pool.DescriptorPool()
    pool.AddSerializedFile(timestamp_pb2.DESCRIPTOR.serialized_pb)
    pool.AddSerializedFile(_file_descriptor().SerializeToString())
    kinematics = message_factory.GetMessageClass(pool.FindMessageTypeByName(KINEMATICS_SCHEMA))
    gesture = message_factory.GetMessageClass(pool.FindMessageTypeByName(GESTURE_SCHEMA))
    return kinematics, gesture


Kinematics, Gesture = _build_classes()
"""Message classes: ``Kinematics(frame=..., psml=Manipulator(x=...))`` and ``Gesture(...)``."""


def kinematics_message(frame: int, row: np.ndarray, log_time_ns: int):
    """One 76-column kinematics row as a ``surgeme.Kinematics`` message."""
    message = Kinematics(frame=frame)
    message.timestamp.FromNanoseconds(log_time_ns)
    values = row.tolist()
    width = len(MANIPULATOR_FIELDS)
    for index, name in enumerate(MANIPULATORS):
        part = getattr(message, name)
        for field, value in zip(MANIPULATOR_FIELDS, values[index * width : (index + 1) * width], strict=True):
            setattr(part, field, value)
    return message


def kinematics_row(message) -> np.ndarray:
    """The 76-column row (float64) of a decoded ``surgeme.Kinematics`` message."""
    return np.array(
        [getattr(getattr(message, m), f) for m in MANIPULATORS for f in MANIPULATOR_FIELDS], dtype=np.float64
    )


def frame_time_ns(frame: int, fps: float) -> int:
    """Log time of a frame: its own time ``frame / fps`` from zero, in nanoseconds (never the wall clock)."""
    return round(frame * 1_000_000_000 / fps)
