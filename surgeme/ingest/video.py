"""Decode a JIGSAWS video frame by frame at the stored size, and encode frames as JPEG."""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from surgeme.errors import SurgemeError


class VideoError(SurgemeError):
    """A video that cannot be opened, has no frames, or decodes fewer frames than its header promises."""


class VideoReader:
    """Sequential reader yielding BGR frames resized to ``size`` (width, height) with ``cv2.INTER_AREA``.

    The decoder runs single-threaded: parallelism comes from ingesting trials in separate processes.
    """

    def __init__(self, path: Path | str, size: tuple[int, int]) -> None:
        self.path = Path(path)
        self.size = size
        if not self.path.is_file():
            raise VideoError(f"{self.path}: no such video file")
        self._capture = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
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
        self._buffer: np.ndarray | None = None

    def read(self) -> np.ndarray | None:
        """The next frame at the stored size (a new array), or None at the end of the video."""
        ok, self._buffer = self._capture.read(self._buffer)
        if not ok:
            return None
        self.decoded += 1
        if (self._buffer.shape[1], self._buffer.shape[0]) == self.size:
            return self._buffer.copy()
        return cv2.resize(self._buffer, self.size, interpolation=cv2.INTER_AREA)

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
