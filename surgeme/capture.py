"""OpenCV's FFmpeg video capture, opened without the library's own log lines.

OpenCV logs its own warnings to stderr when a file cannot be opened (``[ WARN:0@0.03] global cap.cpp:212
open VIDEOIO(FFMPEG): backend is generally available but can't be used to capture by name``), ahead of
the one line surgeme prints about the same file. Its log level is lowered to errors for the open only,
and put back afterwards.
"""

from __future__ import annotations

from pathlib import Path

import cv2


def open_capture(path: Path | str, threads: int | None = 1) -> cv2.VideoCapture:
    """``cv2.VideoCapture`` of ``path`` through FFmpeg (``threads`` decoding threads; None: OpenCV's
    choice); check ``isOpened()``."""
    previous = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    try:
        if threads is None:
            return cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
        return cv2.VideoCapture(str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, threads])
    finally:
        cv2.utils.logging.setLogLevel(previous)
