"""Decode a JIGSAWS video frame by frame, and encode frames for the store (H.264 or JPEG).

Stored video is for people (Foxglove) and for the online recogniser; the learner reads flow. H.264 goes
out as ``foxglove.CompressedVideo`` the way Foxglove documents it: an Annex B byte stream, one access
unit per message, no B-frames, and a keyframe (IDR, with SPS and PPS) every ``keyframe_every`` frames
so that a viewer can seek. libx264 comes with PyAV; OpenCV's bundled FFmpeg has no H.264 encoder.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo

from surgeme.capture import open_capture
from surgeme.errors import SurgemeError


class VideoError(SurgemeError):
    """A video that cannot be opened, has no frames, or decodes fewer frames than its header promises."""


class VideoReader:
    """Sequential reader of a video's BGR frames at its own size.

    The decoder runs single-threaded: parallelism comes from ingesting trials in separate processes.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise VideoError(f"{self.path}: no such video file")
        self._capture = open_capture(self.path)
        if not self._capture.isOpened():
            raise VideoError(f"{self.path}: unreadable video (cannot be opened)")
        self.header_frames = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT))
        self.fps = float(self._capture.get(cv2.CAP_PROP_FPS))
        self.source_size = (
            int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
            int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        )
        if self.header_frames <= 0 or not self.fps > 0:
            self.close()
            raise VideoError(f"{self.path}: unreadable video (no frame count or frame rate in its header)")
        self.decoded = 0

    def read(self) -> np.ndarray | None:
        """The next frame (a new array), or None at the end of the video."""
        ok, image = self._capture.read()
        if not ok:
            return None
        self.decoded += 1
        return image

    def finish(self) -> int:
        """Skip the frames not read, check the video is complete, close it; return its decoded frame count."""
        while self._capture.grab():
            self.decoded += 1
        self.close()
        if self.decoded == 0:
            raise VideoError(f"{self.path}: unreadable video (no frame decodes)")
        if self.decoded < self.header_frames:
            raise VideoError(
                f"{self.path}: truncated video: header says {self.header_frames} frames, "
                f"only {self.decoded} decode"
            )
        return self.decoded

    def close(self) -> None:
        self._capture.release()

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return data.tobytes()


class JpegEncoder:
    """Each frame a JPEG, as ``foxglove.CompressedImage``."""

    format = "jpeg"
    message_class = CompressedImage

    def __init__(self, quality: int) -> None:
        self.quality = quality

    def encode(self, image: np.ndarray) -> tuple[bytes, bool]:
        """(data, keyframe); every JPEG stands alone."""
        return encode_jpeg(image, self.quality), True

    def describe(self) -> dict[str, str]:
        return {"encoding": "jpeg", "jpeg_quality": str(self.quality)}


class H264Encoder:
    """H.264 (libx264) as ``foxglove.CompressedVideo``: one Annex B access unit per frame, no B-frames."""

    format = "h264"
    message_class = CompressedVideo
    PRESET = "ultrafast"

    def __init__(self, size: tuple[int, int], fps: float, crf: int, keyframe_every: int) -> None:
        import av  # PyAV's bundled FFmpeg has libx264; loaded only where video is encoded

        width, height = size
        if width % 2 or height % 2:
            raise VideoError(f"H.264 needs an even frame size, not {width}x{height} (choose --video-size)")
        self.crf, self.keyframe_every, self._av = crf, keyframe_every, av
        self._context = av.CodecContext.create("libx264", "w")
        self._context.width, self._context.height = width, height
        self._context.pix_fmt = "yuv420p"
        rate = Fraction(fps).limit_denominator(1001)
        self._context.time_base = 1 / rate
        self._context.framerate = rate
        self._context.thread_count = 1
        # bf=0: no B-frames (Foxglove decodes frame by frame); sc_threshold=0: keyframes only every g frames;
        # zerolatency: each frame comes out of encode() at once.
        self._context.options = {
            "preset": self.PRESET,
            "tune": "zerolatency",
            "crf": str(crf),
            "bf": "0",
            "g": str(keyframe_every),
            "sc_threshold": "0",
        }
        self._frames = 0

    def encode(self, image: np.ndarray) -> tuple[bytes, bool]:
        yuv = cv2.cvtColor(image, cv2.COLOR_BGR2YUV_I420)
        frame = self._av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        frame.pts = self._frames
        self._frames += 1
        packets = self._context.encode(frame)
        if len(packets) != 1:
            raise RuntimeError(f"H.264 encoder returned {len(packets)} packets for one frame")
        return bytes(packets[0]), bool(packets[0].is_keyframe)

    def describe(self) -> dict[str, str]:
        return {
            "encoding": "h264",
            "bitstream": "Annex B, one access unit per message, no B-frames, SPS/PPS with every keyframe",
            "h264_crf": str(self.crf),
            "h264_preset": self.PRESET,
            "keyframe_every": str(self.keyframe_every),
        }


def make_encoder(
    video_format: str, size: tuple[int, int], fps: float, *, crf: int, quality: int, keyframe_every: int
) -> JpegEncoder | H264Encoder:
    if video_format == "jpeg":
        return JpegEncoder(quality)
    return H264Encoder(size, fps, crf, keyframe_every)
