"""One trial's topics as MCAP messages: video, flow and its preview, calibration, kinematics, /tf, gestures.

Every message is logged at its frame's own time (``frame / fps``); see docs/store.md for what each topic
holds and how Foxglove shows it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from scipy.spatial.transform import Rotation

from surgeme import rig
from surgeme.ingest.flow import FlowAlgorithm, SpeedHistogram, flow_preview
from surgeme.ingest.jigsaws import Segment
from surgeme.ingest.settings import IngestSettings
from surgeme.ingest.video import VideoError, VideoReader, make_encoder
from surgeme.store.flow import flow_gray, resize
from surgeme.store.format import (
    FLOW_LAYOUT,
    FLOW_OFFSET,
    FLOW_SCALE,
    MASTER_FRAME,
    TIP_FRAMES,
    TOPIC_GESTURE,
    TOPIC_KINEMATICS,
    TOPIC_TF,
    WORLD_FRAME,
    Gesture,
    Kinematics,
    calibration_topic,
    camera_frame,
    flow_preview_topic,
    flow_topic,
    frame_time_ns,
    image_topic,
    kinematics_message,
)
from surgeme.store.mcap_writer import GroupedMcapWriter, stamp
from surgeme.store.quantise import quantise_flow
from surgeme.vocabulary import GESTURES, MANIPULATOR_FIELDS, MANIPULATORS

PROGRESS_EVERY = 30
"""Frames between progress reports."""
CALIBRATION_EVERY = 30
"""Frames between calibration messages (1 Hz): a viewer that seeks finds one within a second."""
NOMINAL = (
    "nominal, not measured: JIGSAWS ships no camera calibration; a pinhole camera without distortion "
    "with a 45 degree horizontal field of view (see surgeme.rig)"
)


@dataclass
class VideoResult:
    """What writing the video and flow found out."""

    video_size: tuple[int, int]
    speed_percentiles: dict[str, float]
    full_scale_px: float


def write_video(
    out: GroupedMcapWriter,
    readers: dict[str, VideoReader],
    algorithm: FlowAlgorithm,
    settings: IngestSettings,
    fps: float,
    n_frames: int,
    progress: Callable[[int], None] | None,
) -> VideoResult:
    """Video, flow and (after the flow, once its speed is known) the flow preview of every camera."""
    width, height = settings.size
    first = readers[settings.cameras[0]]
    video_size = settings.video_size or first.source_size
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
        "viewer_range": f"{FLOW_OFFSET - 4 * int(FLOW_SCALE)}..{FLOW_OFFSET + 4 * int(FLOW_SCALE)} (±4 px)",
    }
    encoders, channels, previews = {}, {}, {}
    for camera, reader in readers.items():
        encoders[camera] = make_encoder(
            settings.video_format,
            video_size,
            fps,
            crf=settings.h264_crf,
            quality=settings.jpeg_quality,
            keyframe_every=settings.keyframe_every,
        )
        video_metadata = {
            "width": str(video_size[0]),
            "height": str(video_size[1]),
            "source_width": str(reader.source_size[0]),
            "source_height": str(reader.source_size[1]),
            "source": reader.path.name,
            **encoders[camera].describe(),
        }
        if settings.video_size is None and reader.source_size != first.source_size:
            raise VideoError(f"{reader.path}: its size differs from {first.path.name}'s")
        if reader.source_size[0] < 640:
            video_metadata["note"] = "stored at the source's own size, which is half the release's usual"
        channels[camera] = (
            out.add_channel(image_topic(camera), encoders[camera].message_class, video_metadata),
            out.add_channel(flow_topic(camera), RawImage, flow_metadata),
        )
        previews[camera] = _Previews(settings)
    speeds = SpeedHistogram()
    previous: dict[str, np.ndarray] = {}
    for frame in range(n_frames):
        time = frame_time_ns(frame, fps)
        for camera, reader in readers.items():
            image = reader.read()
            if image is None:
                reader.finish()  # raises: the video decodes fewer frames than its header says
                raise VideoError(f"{reader.path}: video ended at frame {frame} of {n_frames}")
            image_channel, flow_channel = channels[camera]
            data, _ = encoders[camera].encode(resize(image, video_size))
            message = encoders[camera].message_class(
                frame_id=camera_frame(camera), data=data, format=encoders[camera].format
            )
            out.write(image_channel, time, stamp(message, time))
            gray = flow_gray(image, settings.size)
            if frame > 0:
                flow = algorithm.compute(previous[camera], gray)
                before = frame_time_ns(frame - 1, fps)
                raw = RawImage(
                    frame_id=camera_frame(camera),
                    width=width,
                    height=2 * height,
                    encoding="16UC1",
                    step=2 * width,
                    data=quantise_flow(flow).tobytes(),
                )
                out.write(flow_channel, before, stamp(raw, before))
                if (frame - 1) % settings.preview_every == 0:
                    sub = flow[:: settings.preview_step, :: settings.preview_step]
                    previews[camera].add(before, sub)
                    if camera == settings.cameras[0]:
                        speeds.add(sub)
            previous[camera] = gray
        if progress is not None and (frame + 1) % PROGRESS_EVERY == 0:
            progress(PROGRESS_EVERY)
    if progress is not None and n_frames % PROGRESS_EVERY:
        progress(n_frames % PROGRESS_EVERY)
    percentiles = speeds.percentiles((50, 90, settings.preview_percentile))
    full_scale = max(percentiles[f"p{settings.preview_percentile:g}"], 1 / FLOW_SCALE)
    for camera, shown in previews.items():
        shown.write(out, camera, full_scale)
    return VideoResult(video_size, percentiles, full_scale)


class _Previews:
    """A camera's flow previews, kept (subsampled, as hue and speed) until the trial's speed is known."""

    def __init__(self, settings: IngestSettings) -> None:
        self.settings = settings
        self.times: list[int] = []
        self.fields: list[np.ndarray] = []

    def add(self, time: int, sub: np.ndarray) -> None:
        self.times.append(time)
        self.fields.append(sub.astype(np.float16))

    def write(self, out: GroupedMcapWriter, camera: str, full_scale: float) -> None:
        width, height = self.settings.preview_size()
        metadata = {
            "rendering": "colour wheel: hue = direction, brightness = speed",
            "full_scale_px": f"{full_scale:.4g}",
            "full_scale": f"the trial's {self.settings.preview_percentile:g}th-percentile flow speed",
            "every_nth_flow_field": str(self.settings.preview_every),
            "width": str(width),
            "height": str(height),
            "note": "for people only; learn from the flow topic",
        }
        channel = out.add_channel(flow_preview_topic(camera), CompressedImage, metadata)
        for time, sub in zip(self.times, self.fields, strict=True):
            colour = flow_preview(sub.astype(np.float32), full_scale)
            message = CompressedImage(frame_id=camera_frame(camera), data=colour, format="jpeg")
            out.write(channel, time, stamp(message, time))
        self.fields.clear()


def write_calibration(
    out: GroupedMcapWriter, cameras: tuple[str, ...], size: tuple[int, int], fps: float, n_frames: int
) -> None:
    """The nominal ``foxglove.CameraCalibration`` of each camera, once a second."""
    K = rig.intrinsics(size)
    P = np.hstack([K, np.zeros((3, 1))])
    for camera in cameras:
        channel = out.add_channel(calibration_topic(camera), CameraCalibration, {"calibration": NOMINAL})
        for frame in range(0, n_frames, CALIBRATION_EVERY):
            time = frame_time_ns(frame, fps)
            message = CameraCalibration(
                frame_id=camera_frame(camera),
                width=size[0],
                height=size[1],
                distortion_model="plumb_bob",
                D=[0.0] * 5,
                K=K.reshape(-1).tolist(),
                R=np.eye(3).reshape(-1).tolist(),
                P=P.reshape(-1).tolist(),
            )
            out.write(channel, time, stamp(message, time))


def quaternions(rotations: np.ndarray) -> np.ndarray:
    """(n, 3, 3) matrices -> (n, 4) unit quaternions (x, y, z, w), w >= 0, of the nearest rotations.

    The recorded matrices are rotations up to noise, but a damaged row may be none at all (a reflection,
    zeros), which ``Rotation.from_matrix`` refuses: every matrix is first replaced by its nearest rotation
    (its SVD's, the last axis turned round where the nearest orthogonal matrix would mirror).
    """
    u, _, vt = np.linalg.svd(rotations)
    u[:, :, 2] *= np.linalg.det(u @ vt)[:, None]
    return Rotation.from_matrix(u @ vt).as_quat(canonical=True)


def static_frames(cameras: tuple[str, ...], task: str) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(parent, child, translation, quaternion) of the frames that never move: the nominal cameras
    filming ``task`` in ``world`` and the master console placed beside the patient side."""
    frames = []
    for camera in cameras:
        R, centre = rig.pose(camera, task)
        frames.append((WORLD_FRAME, camera_frame(camera), centre, quaternions(R.T[None])[0]))
    frames.append((WORLD_FRAME, MASTER_FRAME, np.array(rig.MASTER_OFFSET), np.array([0.0, 0.0, 0.0, 1.0])))
    return frames


def write_kinematics(
    out: GroupedMcapWriter, rows: np.ndarray, fps: float, cameras: tuple[str, ...], task: str
) -> None:
    """``/kinematics`` (all 76 values, by name) and ``/tf`` (the tool tips and the static frames)."""
    kinematics = out.add_channel(
        TOPIC_KINEMATICS,
        Kinematics,
        {"columns": "76 JIGSAWS columns: mtml, mtmr, psml, psmr x (x y z, R row-major, v, w, gripper)"},
    )
    fixed = static_frames(cameras, task)
    tf = out.add_channel(
        TOPIC_TF,
        FrameTransforms,
        {
            "frames": json.dumps(TIP_FRAMES),
            "static": json.dumps([[parent, child] for parent, child, _, _ in fixed]),
            "cameras": NOMINAL,
            "master": f"the master console drawn at {list(rig.MASTER_OFFSET)} m from world, for display",
        },
    )
    width = len(MANIPULATOR_FIELDS)
    poses = {}
    for index, name in enumerate(MANIPULATORS):
        block = rows[:, index * width : (index + 1) * width]
        poses[name] = (block[:, 0:3], quaternions(block[:, 3:12].reshape(-1, 3, 3)))
    for frame, row in enumerate(rows):
        time = frame_time_ns(frame, fps)
        out.write(kinematics, time, kinematics_message(frame, row, time))
        transforms = FrameTransforms()
        moving = [(*TIP_FRAMES[name], poses[name][0][frame], poses[name][1][frame]) for name in TIP_FRAMES]
        for parent, child, position, rotation in moving + fixed:
            transform = transforms.transforms.add(parent_frame_id=parent, child_frame_id=child)
            transform.timestamp.FromNanoseconds(time)
            transform.translation.x, transform.translation.y, transform.translation.z = position.tolist()
            r = transform.rotation
            r.x, r.y, r.z, r.w = rotation.tolist()
        out.write(tf, time, transforms)


def write_gestures(out: GroupedMcapWriter, covered: list[Segment], fps: float) -> None:
    """``/gesture``: every frame's gesture and its segment's bounds (``""`` between segments)."""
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
            out.write(channel, time, stamp(message, time))
