"""The store's format, shared by its writer (ingest) and every reader: file names, topics, message
schemas, the ``trial`` metadata record (``TrialInfo``), the store's description (``StoreInfo``, its
``info.json``), the tables' columns and the window definition.

A store is ``STORE/<Task>/<Task>_<U><NNN>.mcap`` (one file per trial), ``index.parquet`` (one row per
trial), ``segments.parquet`` (one row per gesture segment), ``stats.parquet`` (kinematics statistics per
trial and per task) and ``info.json`` (what the store is: format version, topics, flow and video
settings, window definition, counts). docs/store.md describes it for people.

Images, video, flow, calibration and transforms use Foxglove's well-known protobuf schemas so that every
file opens in Foxglove. Kinematics and gestures have surgeme's own protobuf messages, built here from
descriptors (no protoc step): one sub-message per manipulator with one named double per column, so that
Foxglove's Plot panel can plot e.g. ``/kinematics.psml.gripper`` by name, and doubles round-trip the
text rows exactly.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

from surgeme.errors import SurgemeError
from surgeme.records import known_fields, record_version
from surgeme.vocabulary import GESTURES, MANIPULATOR_FIELDS, MANIPULATORS

STORE_FORMAT = 2
"""The store's format version: bumped when what a file or table holds changes, so that ingest rewrites
older files and readers refuse a store they cannot read."""

PACKAGE = "surgeme"
KINEMATICS_SCHEMA = f"{PACKAGE}.Kinematics"
GESTURE_SCHEMA = f"{PACKAGE}.Gesture"
PROBABILITIES_SCHEMA = f"{PACKAGE}.GestureProbabilities"

TOPIC_KINEMATICS = "/kinematics"
TOPIC_GESTURE = "/gesture"
TOPIC_PREDICTED = "/gesture/predicted"
"""Predicted gestures (``surgeme segment`` and ``surgeme recognise`` write them in files of their own),
as ``surgeme.Gesture`` messages like the annotations on ``/gesture``."""
TOPIC_PROBABILITIES = "/gesture/predicted/probabilities"
"""The class probabilities behind ``/gesture/predicted`` (``surgeme.GestureProbabilities``)."""
PREDICTION_METADATA = "prediction"
"""The metadata record of a predictions file: what predicted, from what, for which trial."""


def predicted_topic(variant: str = "") -> str:
    """``/gesture/predicted``, or ``/gesture/predicted/<variant>`` for another model's predictions."""
    return f"{TOPIC_PREDICTED}/{variant}" if variant else TOPIC_PREDICTED


TOPIC_TF = "/tf"
TRIAL_METADATA = "trial"
INDEX_FILE = "index.parquet"
"""One row per trial, beside the MCAP files (``STORE/index.parquet``)."""
SEGMENTS_FILE = "segments.parquet"
"""One row per gesture segment (``STORE/segments.parquet``)."""
STATS_FILE = "stats.parquet"
"""Kinematics statistics, one row per (task, trial, column); ``trial`` is ``""`` for a task's totals."""
INFO_FILE = "info.json"
TRANSCRIPTION_ATTACHMENT = "transcription.txt"
WORLD_FRAME = "world"
MASTER_FRAME = "master"
TIP_FRAMES: dict[str, tuple[str, str]] = {
    "psml": (WORLD_FRAME, "psml_tip"),
    "psmr": (WORLD_FRAME, "psmr_tip"),
    "mtml": (MASTER_FRAME, "mtml_tip"),
    "mtmr": (MASTER_FRAME, "mtmr_tip"),
}
"""Manipulator -> (parent frame, child frame) on /tf. The masters live in the console's own frame."""

FLOW_SCALE = 64.0
"""Flow is stored as ``round(FLOW_SCALE * flow) + FLOW_OFFSET`` in uint16: 1/64 px steps, ±512 px range."""
FLOW_OFFSET = 32768
FLOW_LAYOUT = "u_above_v"


# The window definition: what a window of the store is, for every reader.
WINDOW_FRAMES = 50
STRIDE = 2
N_FIELDS = WINDOW_FRAMES // STRIDE
OFFSETS = np.arange(0, WINDOW_FRAMES - 1, STRIDE)
"""Frame offsets of a window's fields from its start: 0, 2, ..., 48."""
CENTRE = OFFSETS[N_FIELDS // 2]
"""Offset of the field whose frame labels a sliding window (24)."""
POLICIES: tuple[str, ...] = ("segment", "sliding")
DEFAULT_HOP = 5
"""Frames between the sliding windows of an embeddings table (``surgeme embed --policy sliding``): the
rate at which ``segment`` and ``recognise`` step (6 steps a second at 30 fps, several per gesture), which
read it from the table. The learner's training windows have a hop of their own (``TrainSettings.hop``)."""
WINDOW_DEFINITION = (
    "a window starting at frame s holds the flow fields and kinematics rows of frames s, s+2, ..., s+48; it "
    "never crosses the end of a trial"
)
LABEL_COLUMNS: tuple[str, ...] = ("task", "trial", "surgeon", "skill", "gesture", "start_frame")
"""What identifies and labels a window; the embeddings table carries the same columns."""
FOLD_COLUMNS: tuple[str, ...] = ("fold_louo", "fold_loso")
COLUMNS: tuple[str, ...] = (*LABEL_COLUMNS, *FOLD_COLUMNS)
"""The columns of a window table (``make_windows``)."""


def image_topic(camera: str) -> str:
    return f"/camera/{camera}/image"


def flow_topic(camera: str) -> str:
    return f"/camera/{camera}/flow"


def flow_preview_topic(camera: str) -> str:
    return f"/camera/{camera}/flow_preview"


def calibration_topic(camera: str) -> str:
    return f"/camera/{camera}/calibration"


def camera_frame(camera: str) -> str:
    """The frame id of a camera's images, calibration and /tf frame."""
    return f"camera_{camera}"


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

    # One named double per JIGSAWS gesture, so that Foxglove's Plot panel plots e.g.
    # /gesture/predicted/probabilities.G3; a gesture outside the model's classes has probability 0.
    probabilities = proto.message_type.add(name="GestureProbabilities")
    probabilities.field.add(
        name="timestamp", number=1, type=message, label=optional, type_name=".google.protobuf.Timestamp"
    )
    probabilities.field.add(name="frame", number=2, type=int32, label=optional)
    probabilities.field.add(name="gesture", number=3, type=string, label=optional)
    probabilities.field.add(name="probability", number=4, type=double, label=optional)
    for number, name in enumerate(GESTURES, start=5):
        probabilities.field.add(name=name, number=number, type=double, label=optional)
    return proto


def _build_classes() -> tuple[type, type, type]:
    pool = descriptor_pool.DescriptorPool()
    pool.AddSerializedFile(timestamp_pb2.DESCRIPTOR.serialized_pb)
    pool.AddSerializedFile(_file_descriptor().SerializeToString())
    return tuple(
        message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
        for name in (KINEMATICS_SCHEMA, GESTURE_SCHEMA, PROBABILITIES_SCHEMA)
    )


Kinematics, Gesture, GestureProbabilities = _build_classes()
"""Message classes: ``Kinematics(frame=..., psml=Manipulator(x=...))``, ``Gesture(...)`` and
``GestureProbabilities(frame=..., gesture=..., probability=..., G1=..., ...)`` (a prediction's classes)."""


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


@dataclass(frozen=True)
class TrialInfo:
    """What one trial file holds, as written in its ``trial`` metadata record."""

    task: str
    trial: str
    surgeon: str
    trial_number: int
    skill: str
    grs_total: int
    grs_scores: list[int]
    grs_elements: list[str]
    fps: float
    n_frames: int
    """Frames stored: min(video frames, kinematics rows); flow exists for frames 0..n_frames-2."""
    n_video_frames: int
    """Frames the video decodes to (the smallest over the stored cameras); ``video_frames`` has each."""
    video_frames: dict[str, int]
    n_kinematics_rows: int
    width: int
    """Flow width (the learner's resolution); the video has its own ``video_width``."""
    height: int
    source_width: int
    """The source video's own size (the left camera's)."""
    source_height: int
    video_width: int
    """The stored video's size (the source's unless ingest was given --video-size)."""
    video_height: int
    video_format: str
    """``h264`` (foxglove.CompressedVideo) or ``jpeg`` (foxglove.CompressedImage)."""
    cameras: list[str]
    flow_algorithm: str
    flow_params: dict[str, Any]
    flow_preview: dict[str, Any]
    """How the preview is drawn; ``full_scale_px`` is the speed shown at full brightness."""
    flow_speed_percentiles: dict[str, float]
    """Percentiles (50, 90, 99) of the flow speed in px per frame, over the trial's flow fields."""
    kinematics_stats: dict[str, list[float]]
    """Per column of the stored rows: ``mean``, ``std`` (ddof 0), ``min``, ``max``."""
    segments: list[list[Any]]
    """[gesture, start_frame, end_frame] (0-based inclusive), clipped to n_frames."""
    dropped_segments: list[list[Any]]
    """Transcription segments starting at or after n_frames (not stored), as in the transcription."""
    clipped_segments: list[list[Any]]
    """Transcription segments whose end was cut to n_frames - 1, as in the transcription."""
    fold_louo: str
    fold_loso: str
    sources: dict[str, dict[str, Any]]
    """role ("kinematics", "transcription", "video_left", ...) -> file, sha256, size, mtime_ns."""
    settings: dict[str, Any]
    """Everything that shaped the file besides its sources; a change re-ingests the trial."""
    surgeme_version: str

    def to_metadata(self) -> dict[str, str]:
        return {
            f.name: value if isinstance(value := getattr(self, f.name), str) else json.dumps(value)
            for f in dataclasses.fields(self)
        }

    @classmethod
    def from_metadata(cls, data: dict[str, str]) -> TrialInfo:
        values = {}
        for f in dataclasses.fields(cls):
            if f.name not in data:
                raise ValueError(f"trial metadata has no {f.name!r}")
            values[f.name] = data[f.name] if f.type == "str" else json.loads(data[f.name])
        return cls(**values)


@dataclass(frozen=True)
class StoreCounts:
    """How many trials, frames and gesture segments the store holds."""

    trials: int = 0
    frames: int = 0
    segments: int = 0


@dataclass(frozen=True)
class StoreWindow:
    """The window definition the store was written for."""

    frames: int = WINDOW_FRAMES
    stride: int = STRIDE
    fields: int = N_FIELDS
    policies: tuple[str, ...] = POLICIES
    definition: str = WINDOW_DEFINITION


def _flow_quantisation() -> dict[str, Any]:
    return {
        "dtype": "uint16",
        "layout": FLOW_LAYOUT,
        "scale": FLOW_SCALE,
        "offset": FLOW_OFFSET,
        "dequantise": "flow_px = (value - offset) / scale",
    }


def _file_names() -> dict[str, str]:
    return {
        "index": INDEX_FILE,
        "segments": SEGMENTS_FILE,
        "stats": STATS_FILE,
        "trials": "<Task>/<Task>_<U><NNN>.mcap",
    }


@dataclass(frozen=True)
class StoreInfo:
    """What a store is, as its ``info.json`` says: for people (``surgeme inspect STORE``) and for readers,
    which refuse a store of another format. Every field but the version may be missing in an older file."""

    format_version: int = STORE_FORMAT
    """The store's format (``STORE_FORMAT`` when written), which is also this record's version."""
    surgeme_version: str | None = None
    written: str | None = None
    """When ingest last rebuilt the tables (ISO 8601, UTC)."""
    tasks: dict[str, int] = dataclasses.field(default_factory=dict)
    """Trials per task."""
    fps: tuple[float, ...] = ()
    counts: StoreCounts = StoreCounts()
    topics: dict[str, str] = dataclasses.field(default_factory=dict)
    """Every topic of the trial files -> its schema."""
    settings: tuple[dict[str, Any], ...] = ()
    """The distinct trial ``settings``, most common first, each with ``trials``: how many trials have it."""
    flow_quantisation: dict[str, Any] = dataclasses.field(default_factory=_flow_quantisation)
    window: StoreWindow = StoreWindow()
    files: dict[str, str] = dataclasses.field(default_factory=_file_names)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, path: Path | str) -> StoreInfo:
        """The record of ``path``'s content; a file without ``format_version`` is version 1. Keys this
        version does not know are left out."""
        if not isinstance(data, dict):
            raise SurgemeError(f"{path}: unreadable store description (not a JSON object)")
        version = record_version(data, path, "a store", STORE_FORMAT, key="format_version")
        values = known_fields(cls, data)
        values["format_version"] = version
        try:
            values["counts"] = StoreCounts(**known_fields(StoreCounts, values.get("counts", {})))
            window = known_fields(StoreWindow, values.get("window", {}))
            window["policies"] = tuple(window.get("policies", POLICIES))
            values["window"] = StoreWindow(**window)
            for name in ("fps", "settings"):
                values[name] = tuple(values.get(name, ()))
            return cls(**values)
        except (TypeError, AttributeError) as error:
            raise SurgemeError(f"{path}: unreadable store description ({error})") from None


INDEX_SCHEMA = pa.schema(
    [
        ("task", pa.string()),
        ("trial", pa.string()),
        ("surgeon", pa.string()),
        ("trial_number", pa.int32()),
        ("skill", pa.string()),
        ("grs_total", pa.int32()),
        ("grs_scores", pa.list_(pa.int32())),
        ("n_frames", pa.int32()),
        ("n_video_frames", pa.int32()),
        ("n_kinematics_rows", pa.int32()),
        ("fps", pa.float64()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("video_width", pa.int32()),
        ("video_height", pa.int32()),
        ("video_format", pa.string()),
        ("cameras", pa.list_(pa.string())),
        ("file", pa.string()),
        ("flow_algorithm", pa.string()),
        ("flow_params", pa.string()),
        ("fold_louo", pa.string()),
        ("fold_loso", pa.string()),
    ]
)
SEGMENTS_SCHEMA = pa.schema(
    [
        ("task", pa.string()),
        ("trial", pa.string()),
        ("surgeon", pa.string()),
        ("skill", pa.string()),
        ("gesture", pa.string()),
        ("start_frame", pa.int32()),
        ("end_frame", pa.int32()),
        ("n_frames", pa.int32()),
    ]
)
STATS_SCHEMA = pa.schema(
    [
        ("task", pa.string()),
        ("trial", pa.string()),
        ("column", pa.string()),
        ("count", pa.int64()),
        ("mean", pa.float64()),
        ("std", pa.float64()),
        ("min", pa.float64()),
        ("max", pa.float64()),
    ]
)
"""``stats.parquet``: a trial's rows have its own statistics; ``trial == ""`` rows pool a task's trials."""
