"""Read one trial's MCAP file: its ``trial`` metadata, kinematics and dequantised flow.

The ``trial`` Metadata record is a flat string map (MCAP metadata values are strings): text fields are
stored as they are, every other field as JSON. ``TrialInfo`` is that record's single definition, used by
the writer (ingest) and by every reader.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from surgeme.store.schemas import (
    FLOW_OFFSET,
    FLOW_SCALE,
    TOPIC_KINEMATICS,
    TRIAL_METADATA,
    flow_topic,
    frame_time_ns,
    kinematics_row,
)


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
    height: int
    source_width: int
    source_height: int
    cameras: list[str]
    flow_algorithm: str
    flow_params: dict[str, Any]
    jpeg_quality: int
    flow_preview: dict[str, Any]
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


def read_trial_info(path: Path | str) -> TrialInfo:
    """The ``trial`` metadata of a store file (raises ValueError or mcap errors on a file without one)."""
    with open(path, "rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == TRIAL_METADATA:
                return TrialInfo.from_metadata(record.metadata)
    raise ValueError(f"{path}: no {TRIAL_METADATA!r} metadata record")


def read_kinematics(path: Path | str) -> np.ndarray:
    """The (n_frames, 76) float64 kinematics of a trial, exactly as in its text file."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        rows = [kinematics_row(m) for _, _, _, m in reader.iter_decoded_messages(topics=[TOPIC_KINEMATICS])]
    return np.stack(rows)


def dequantise_flow(quantised: np.ndarray) -> np.ndarray:
    """Stored flow (2, H, W) uint16 -> flow in pixels, (2, H, W) float32."""
    planes = quantised.astype(np.float32)
    planes -= FLOW_OFFSET
    planes /= FLOW_SCALE
    return planes


def iter_quantised_flow(
    path: Path | str, camera: str = "left", start: int = 0, stop: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, flow from frame to frame+1 as stored: (2, H, W) uint16) for frames start..stop-1.

    Only the flow channel's chunks are read (chunks hold one channel each). A channel quantised other
    than with the schemas' scale and offset is a ``ValueError``: every reader relies on those.
    """
    topic = flow_topic(camera)
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        channel = next((c for c in summary.channels.values() if c.topic == topic), None) if summary else None
        if channel is None:
            raise ValueError(f"{path}: no {topic} channel")
        scale, offset = float(channel.metadata["scale"]), float(channel.metadata["offset"])
        if (scale, offset) != (FLOW_SCALE, FLOW_OFFSET):
            raise ValueError(f"{path}: {topic} is quantised with scale {scale}, offset {offset}")
        fps = float(channel.metadata["fps"])
        ending_before = None if stop is None else frame_time_ns(stop, fps)
        for _, _, message, image in reader.iter_decoded_messages(
            topics=[topic], starting_at=frame_time_ns(start, fps), ending_before=ending_before
        ):
            frame = round(message.log_time * fps / 1e9)
            yield frame, np.frombuffer(image.data, dtype="<u2").reshape(2, image.height // 2, image.width)


def iter_flow(
    path: Path | str, camera: str = "left", start: int = 0, stop: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, flow from frame to frame+1 as (2, H, W) float32 pixels) for frames start..stop-1."""
    for frame, quantised in iter_quantised_flow(path, camera, start, stop):
        yield frame, dequantise_flow(quantised)


def read_flow(path: Path | str, frame: int, camera: str = "left") -> np.ndarray:
    """The flow from ``frame`` to ``frame + 1`` as (2, H, W) float32 pixels."""
    for found, flow in iter_flow(path, camera, frame, frame + 1):
        if found == frame:
            return flow
    raise ValueError(f"{path}: no flow for frame {frame} on camera {camera!r}")
