"""One JIGSAWS trial -> one MCAP file of the store (see DESIGN.md, "The MCAP store").

Frame i of the video and row i of the kinematics are the same instant: the file holds the common
length ``n_frames = min(video frames, kinematics rows)``, every topic logged at ``frame / fps``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

import surgeme
from surgeme.ingest.flow import PREVIEW_FULL_SCALE_PX, FlowAlgorithm, flow_preview, make_flow, quantise_flow
from surgeme.ingest.jigsaws import (
    GESTURES,
    GRS_ELEMENTS,
    MANIPULATOR_FIELDS,
    MANIPULATORS,
    Segment,
    Trial,
    read_kinematics,
)
from surgeme.ingest.mcap_writer import GroupedMcapWriter
from surgeme.ingest.video import VideoError, VideoReader, encode_jpeg
from surgeme.store.mcap_reader import TrialInfo, read_trial_info
from surgeme.store.schemas import (
    FLOW_LAYOUT,
    FLOW_OFFSET,
    FLOW_SCALE,
    TOPIC_GESTURE,
    TOPIC_KINEMATICS,
    TOPIC_TF,
    TRANSCRIPTION_ATTACHMENT,
    TRIAL_METADATA,
    UNLABELLED,
    Gesture,
    Kinematics,
    flow_preview_topic,
    flow_topic,
    frame_time_ns,
    image_topic,
    kinematics_message,
)

STORE_FORMAT = 1
"""Bumped when the file layout changes, so that existing files are re-ingested."""

TIP_FRAMES: dict[str, tuple[str, str]] = {
    "psml": ("world", "psml_tip"),
    "psmr": ("world", "psmr_tip"),
    "mtml": ("master", "mtml_tip"),
    "mtmr": ("master", "mtmr_tip"),
}
"""Manipulator -> (parent frame, child frame) on /tf. The masters live in their own console frame."""

PROGRESS_EVERY = 30
"""Frames between progress reports."""


@dataclass(frozen=True)
class IngestSettings:
    """Everything besides the sources that shapes a trial file."""

    size: tuple[int, int] = (320, 240)
    cameras: tuple[str, ...] = ("left",)
    flow: str = "farneback"
    dis_preset: str = "fast"
    jpeg_quality: int = 90
    preview_step: int = 2
    """The flow preview is drawn from every ``preview_step``-th pixel in each direction (2 = half size)."""
    preview_every: int = 2
    """One preview per ``preview_every`` flow fields (15 previews/s at 30 fps): the preview is for people,
    and drawing every field at 320x240 would cost a few percent of the Farneback time per frame."""

    def algorithm(self) -> FlowAlgorithm:
        return make_flow(self.flow, self.dis_preset)

    def as_dict(self) -> dict[str, Any]:
        algorithm = self.algorithm()
        return {
            "store_format": STORE_FORMAT,
            "size": list(self.size),
            "cameras": list(self.cameras),
            "flow_algorithm": algorithm.name,
            "flow_params": algorithm.params,
            "jpeg_quality": self.jpeg_quality,
            "flow_preview": self.preview_dict(),
        }

    def preview_dict(self) -> dict[str, Any]:
        return {
            "every": self.preview_every,
            "width": -(-self.size[0] // self.preview_step),
            "height": -(-self.size[1] // self.preview_step),
            "colour_wheel": "hue = direction, value = magnitude",
            "full_scale_px": PREVIEW_FULL_SCALE_PX,
        }


def trial_path(store: Path, task: str, name: str) -> Path:
    """Where a trial's file lives in the store: ``<store>/<Task>/<Task>_<U><NNN>.mcap``."""
    return store / task / f"{name}.mcap"


def source_files(trial: Trial, cameras: tuple[str, ...]) -> dict[str, Path]:
    """role -> source path of everything a trial file is made from."""
    files = {"kinematics": trial.kinematics, "transcription": trial.transcription}
    for camera in cameras:
        if camera not in trial.videos:
            raise VideoError(f"{trial.name}: no {camera} camera video")
        files[f"video_{camera}"] = trial.videos[camera]
    return files


def sha256(path: Path) -> str:
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def describe_sources(
    files: dict[str, Path], known: dict[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """role -> file name, size, mtime and sha256; a hash in ``known`` is reused when size and mtime match."""
    described = {}
    for role, path in files.items():
        stat = path.stat()
        entry = {"file": path.name, "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}
        previous = (known or {}).get(role, {})
        same = all(previous.get(k) == entry[k] for k in entry) and "sha256" in previous
        entry["sha256"] = previous["sha256"] if same else sha256(path)
        described[role] = entry
    return described


def labels(trial: Trial, folds: tuple[str, str]) -> dict[str, Any]:
    """The trial's labels that come from outside its own files (meta file, Experimental_setup)."""
    return {
        "skill": trial.meta.skill,
        "grs_total": trial.meta.grs_total,
        "grs_scores": list(trial.meta.grs_scores),
        "fold_louo": folds[0],
        "fold_loso": folds[1],
    }


def up_to_date(path: Path, trial: Trial, settings: IngestSettings, folds: tuple[str, str]) -> bool:
    """True when ``path`` is a complete file made from these very sources, labels and settings."""
    if not path.is_file():
        return False
    try:
        info = read_trial_info(path)
    except Exception:  # an unreadable file is simply not up to date: it gets rewritten
        return False
    if info.settings != json.loads(json.dumps(settings.as_dict())):
        return False
    if any(getattr(info, key) != value for key, value in labels(trial, folds).items()):
        return False
    try:
        files = source_files(trial, settings.cameras)
    except VideoError:
        return False
    if set(files) != set(info.sources):
        return False
    current = describe_sources(files, info.sources)
    return all(current[r]["sha256"] == info.sources[r]["sha256"] for r in files)


def clip_segments(
    segments: tuple[Segment, ...], n_frames: int
) -> tuple[list[Segment], list[Segment], list[Segment]]:
    """(kept and clipped to the last frame, those whose end was cut, those dropped entirely)."""
    kept, clipped, dropped = [], [], []
    for segment in segments:
        if segment.start >= n_frames:
            dropped.append(segment)
        elif segment.end >= n_frames:
            clipped.append(segment)
            kept.append(Segment(segment.gesture, segment.start, n_frames - 1))
        else:
            kept.append(segment)
    return kept, clipped, dropped


def runs(segments: list[Segment], n_frames: int) -> list[Segment]:
    """Segments plus the unlabelled stretches between them, covering frames 0..n_frames-1 in order."""
    covered: list[Segment] = []
    cursor = 0
    for segment in segments:
        if segment.start > cursor:
            covered.append(Segment(UNLABELLED, cursor, segment.start - 1))
        covered.append(segment)
        cursor = segment.end + 1
    if cursor < n_frames:
        covered.append(Segment(UNLABELLED, cursor, n_frames - 1))
    return covered


def quaternions(rotations: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices -> (n, 4) unit quaternions (x, y, z, w), w >= 0.

    Bar-Itzhack's method: the eigenvector of the largest eigenvalue of a symmetric 4x4 matrix built
    from R. It is exact for orthonormal R and gives the nearest rotation for slightly noisy ones.
    """
    r = rotations
    k = np.empty((len(r), 4, 4))
    k[:, 0, 0] = r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2]
    k[:, 1, 1] = r[:, 1, 1] - r[:, 0, 0] - r[:, 2, 2]
    k[:, 2, 2] = r[:, 2, 2] - r[:, 0, 0] - r[:, 1, 1]
    k[:, 3, 3] = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    k[:, 0, 1] = k[:, 1, 0] = r[:, 1, 0] + r[:, 0, 1]
    k[:, 0, 2] = k[:, 2, 0] = r[:, 2, 0] + r[:, 0, 2]
    k[:, 1, 2] = k[:, 2, 1] = r[:, 2, 1] + r[:, 1, 2]
    k[:, 0, 3] = k[:, 3, 0] = r[:, 2, 1] - r[:, 1, 2]
    k[:, 1, 3] = k[:, 3, 1] = r[:, 0, 2] - r[:, 2, 0]
    k[:, 2, 3] = k[:, 3, 2] = r[:, 1, 0] - r[:, 0, 1]
    _, vectors = np.linalg.eigh(k / 3.0)
    q = vectors[:, :, -1]
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)
    return q


def _stamp(message, log_time_ns: int):
    message.timestamp.FromNanoseconds(log_time_ns)
    return message


def ingest_trial(
    trial: Trial,
    path: Path,
    settings: IngestSettings,
    folds: tuple[str, str],
    progress: Callable[[int], None] | None = None,
) -> TrialInfo:
    """Write ``trial`` to ``path`` (atomically) and return what its metadata says.

    Raises ``SurgemeError`` subclasses (``VideoError``, ``JigsawsFormatError``) for bad input; nothing
    appears at ``path`` unless the whole file was written. ``progress(n)`` is called with frames done.
    """
    kinematics = read_kinematics(trial.kinematics)
    transcription = trial.transcription.read_bytes()
    files = source_files(trial, settings.cameras)
    sources = describe_sources(files)
    algorithm = settings.algorithm()
    path.parent.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        readers = {
            c: stack.enter_context(VideoReader(files[f"video_{c}"], settings.size)) for c in settings.cameras
        }
        first = readers[settings.cameras[0]]
        fps = first.fps
        n_frames = min(len(kinematics), *(r.header_frames for r in readers.values()))
        kept, clipped, dropped = clip_segments(trial.segments, n_frames)
        out = stack.enter_context(GroupedMcapWriter(path))
        _write_video(out, readers, algorithm, settings, fps, n_frames, progress)
        video_frames = {camera: reader.finish() for camera, reader in readers.items()}
        _write_kinematics(out, kinematics[:n_frames], fps)
        _write_gestures(out, runs(kept, n_frames), fps)
        info = TrialInfo(
            task=trial.task,
            trial=trial.name,
            surgeon=trial.surgeon,
            trial_number=trial.number,
            grs_elements=list(GRS_ELEMENTS),
            **labels(trial, folds),
            fps=fps,
            n_frames=n_frames,
            n_video_frames=min(video_frames.values()),
            video_frames=video_frames,
            n_kinematics_rows=len(kinematics),
            width=settings.size[0],
            height=settings.size[1],
            source_width=first.source_size[0],
            source_height=first.source_size[1],
            cameras=list(settings.cameras),
            flow_algorithm=algorithm.name,
            flow_params=algorithm.params,
            jpeg_quality=settings.jpeg_quality,
            flow_preview=settings.preview_dict(),
            segments=[[s.gesture, s.start, s.end] for s in kept],
            dropped_segments=[[s.gesture, s.start, s.end] for s in dropped],
            clipped_segments=[[s.gesture, s.start, s.end] for s in clipped],
            sources=sources,
            settings=settings.as_dict(),
            surgeme_version=surgeme.__version__,
        )
        out.add_metadata(TRIAL_METADATA, info.to_metadata())
        out.add_attachment(TRANSCRIPTION_ATTACHMENT, "text/plain", transcription)
    return info


def _write_video(
    out: GroupedMcapWriter,
    readers: dict[str, VideoReader],
    algorithm: FlowAlgorithm,
    settings: IngestSettings,
    fps: float,
    n_frames: int,
    progress: Callable[[int], None] | None,
) -> None:
    width, height = settings.size
    flow_metadata = {
        "encoding": "16UC1",
        "layout": FLOW_LAYOUT,
        "layout_description": "u plane (rows 0..H-1) above v plane (rows H..2H-1), little-endian uint16",
        "dequantise": "flow_px = (value - offset) / scale",
        "scale": str(FLOW_SCALE),
        "offset": str(FLOW_OFFSET),
        "width": str(width),
        "height": str(height),
        "fps": repr(fps),
        "frames": "flow from frame i to frame i+1, logged at frame i's time",
        "algorithm": algorithm.name,
        "parameters": json.dumps(algorithm.params),
    }
    preview = settings.preview_dict()
    preview_metadata = {
        "rendering": preview["colour_wheel"],
        "full_scale_px": str(preview["full_scale_px"]),
        "every_nth_flow_field": str(preview["every"]),
        "width": str(preview["width"]),
        "height": str(preview["height"]),
        "note": "for people only; learn from the flow topic",
    }
    channels = {}
    for camera in readers:
        channels[camera] = (
            out.add_channel(
                image_topic(camera), CompressedImage, {"width": str(width), "height": str(height)}
            ),
            out.add_channel(flow_topic(camera), RawImage, flow_metadata),
            out.add_channel(flow_preview_topic(camera), CompressedImage, preview_metadata),
        )
    previous: dict[str, np.ndarray] = {}
    for frame in range(n_frames):
        time = frame_time_ns(frame, fps)
        for camera, reader in readers.items():
            image = reader.read()
            if image is None:
                reader.finish()  # raises: the video decodes fewer frames than its header says
                raise VideoError(f"{reader.path}: video ended at frame {frame} of {n_frames}")
            image_channel, flow_channel, preview_channel = channels[camera]
            frame_id = f"camera_{camera}"
            jpeg = encode_jpeg(image, settings.jpeg_quality)
            out.write(
                image_channel,
                time,
                _stamp(CompressedImage(frame_id=frame_id, data=jpeg, format="jpeg"), time),
            )
            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
            if frame > 0:
                flow = algorithm.compute(previous[camera], gray)
                before = frame_time_ns(frame - 1, fps)
                quantised = quantise_flow(flow)
                raw = RawImage(
                    frame_id=frame_id,
                    width=width,
                    height=2 * height,
                    encoding="16UC1",
                    step=2 * width,
                    data=quantised.tobytes(),
                )
                out.write(flow_channel, before, _stamp(raw, before))
                if (frame - 1) % settings.preview_every == 0:
                    colour = flow_preview(flow, settings.preview_step)
                    out.write(
                        preview_channel,
                        before,
                        _stamp(CompressedImage(frame_id=frame_id, data=colour, format="jpeg"), before),
                    )
            previous[camera] = gray
        if progress is not None and (frame + 1) % PROGRESS_EVERY == 0:
            progress(PROGRESS_EVERY)
    if progress is not None and n_frames % PROGRESS_EVERY:
        progress(n_frames % PROGRESS_EVERY)


def _write_kinematics(out: GroupedMcapWriter, rows: np.ndarray, fps: float) -> None:
    kinematics = out.add_channel(
        TOPIC_KINEMATICS,
        Kinematics,
        {"columns": "76 JIGSAWS columns: mtml, mtmr, psml, psmr x (x y z, R row-major, v, w, gripper)"},
    )
    tf = out.add_channel(TOPIC_TF, FrameTransforms, {"frames": json.dumps(TIP_FRAMES)})
    width = len(MANIPULATOR_FIELDS)
    poses = {}
    for index, name in enumerate(MANIPULATORS):
        block = rows[:, index * width : (index + 1) * width]
        poses[name] = (block[:, 0:3], quaternions(block[:, 3:12].reshape(-1, 3, 3)))
    for frame, row in enumerate(rows):
        time = frame_time_ns(frame, fps)
        out.write(kinematics, time, kinematics_message(frame, row, time))
        transforms = FrameTransforms()
        for name, (parent, child) in TIP_FRAMES.items():
            position, rotation = poses[name][0][frame], poses[name][1][frame]
            transform = transforms.transforms.add(parent_frame_id=parent, child_frame_id=child)
            transform.timestamp.FromNanoseconds(time)
            transform.translation.x, transform.translation.y, transform.translation.z = position.tolist()
            r = transform.rotation
            r.x, r.y, r.z, r.w = rotation.tolist()
        out.write(tf, time, transforms)


def _write_gestures(out: GroupedMcapWriter, covered: list[Segment], fps: float) -> None:
    channel = out.add_channel(
        TOPIC_GESTURE,
        Gesture,
        {"unlabelled": "gesture '' with the bounds of the unlabelled stretch", "frames": "0-based inclusive"},
    )
    for segment in covered:
        description = GESTURES.get(segment.gesture, "")
        for frame in range(segment.start, segment.end + 1):
            time = frame_time_ns(frame, fps)
            message = Gesture(
                frame=frame,
                gesture=segment.gesture,
                description=description,
                segment_start=segment.start,
                segment_end=segment.end,
            )
            out.write(channel, time, _stamp(message, time))
