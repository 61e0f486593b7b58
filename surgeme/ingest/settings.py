"""What ``surgeme ingest`` makes of a JIGSAWS tree: the settings that shape a store file, and the run's.

The defaults are the command's defaults. ``file_settings()`` is what every trial file records and what a
re-run compares: a change to any of it re-ingests the trial; the run options (tasks, workers, prune,
verify, wait) shape no file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from surgeme.errors import SurgemeError
from surgeme.numbers import require_finite
from surgeme.options import tasks_flag
from surgeme.store.format import STORE_FORMAT
from surgeme.vocabulary import CAMERA_CHOICES, CAMERAS, TASKS

FLOW_ALGORITHMS: tuple[str, ...] = ("farneback", "dis")
DIS_PRESET_NAMES: tuple[str, ...] = ("ultrafast", "fast", "medium")
VIDEO_FORMATS: tuple[str, ...] = ("h264", "jpeg")


@dataclass(frozen=True)
class IngestSettings:
    size: tuple[int, int] = field(
        default=(320, 240),
        metadata={"help": "flow resolution WxH: what the learner reads (the paper's 320x240)"},
    )
    """Flow resolution (width, height): what the learner reads. The paper's 320x240."""
    video_size: tuple[int, int] | None = field(
        default=None,
        metadata={"help": "stored video WxH (default: each video's own size, 640x480 or 320x240)"},
    )
    """Stored video resolution; None keeps each video's own (640x480, or 320x240 for a tenth of them)."""
    cameras: tuple[str, ...] = field(
        default=("left",), metadata={"help": "left camera (capture1), or both", "choices": CAMERA_CHOICES}
    )
    flow: str = field(
        default="farneback",
        metadata={"help": "optical flow: the paper's Farneback, or DIS", "choices": FLOW_ALGORITHMS},
    )
    """The paper's Farneback; ``dis`` is OpenCV's DIS, about 5x faster."""
    dis_preset: str = field(
        default="fast", metadata={"help": "DIS preset (with --flow dis)", "choices": DIS_PRESET_NAMES}
    )
    video_format: str = field(
        default="h264",
        metadata={
            "help": "H.264 (foxglove.CompressedVideo, about 15x smaller) or JPEG (foxglove.CompressedImage)",
            "choices": VIDEO_FORMATS,
        },
    )
    """H.264 (``foxglove.CompressedVideo``) or JPEG (``foxglove.CompressedImage``); see docs/store.md."""
    h264_crf: int = field(default=23, metadata={"help": "H.264 quality (lower: better)"})
    """x264 constant rate factor: lower is better quality and larger files."""
    jpeg_quality: int = field(default=90, metadata={"help": "JPEG quality 1-100"})
    keyframe_every: int = 30
    """H.264 keyframe interval in frames (1 s at 30 fps): a viewer seeks to a keyframe and decodes on."""
    preview_step: int = 2
    """The flow preview is drawn from every ``preview_step``-th pixel in each direction (2 = half size)."""
    preview_every: int = 2
    """One preview per ``preview_every`` flow fields (15 previews/s at 30 fps): the preview is for people."""
    preview_percentile: float = 99.0
    """The preview's full brightness is this percentile of the trial's flow speed, so that a person
    sees where the instruments move in every recording, slow or fast."""
    tasks: tuple[str, ...] | None = field(default=None, metadata=tasks_flag("to ingest"))
    """None: every task folder the tree has."""
    workers: int = field(
        default_factory=lambda: os.cpu_count() or 1,
        metadata={"help": "trials ingested in parallel (processes)"},
    )
    """Trials ingested in parallel (processes)."""

    def check(self) -> None:
        """A bad setting is a user mistake: reported before any work."""
        require_finite(self)
        if min(self.size) < 16:
            raise SurgemeError(f"--size {self.size[0]}x{self.size[1]}: at least 16 pixels each way")
        if self.video_size is not None and min(self.video_size) < 16:
            raise SurgemeError("--video-size: at least 16 pixels each way")
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown or not self.cameras:
            raise SurgemeError(f"unknown camera(s) {unknown} (expected {', '.join(CAMERAS)})")
        if self.flow not in FLOW_ALGORITHMS:
            raise SurgemeError(f"--flow must be one of {', '.join(FLOW_ALGORITHMS)}, not {self.flow!r}")
        if self.dis_preset not in DIS_PRESET_NAMES:
            raise SurgemeError(f"--dis-preset must be one of {', '.join(DIS_PRESET_NAMES)}")
        if self.video_format not in VIDEO_FORMATS:
            raise SurgemeError(f"--video-format must be one of {', '.join(VIDEO_FORMATS)}")
        if not 0 <= self.h264_crf <= 51:
            raise SurgemeError("--h264-crf must be between 0 and 51")
        if not 1 <= self.jpeg_quality <= 100:
            raise SurgemeError("--jpeg-quality must be between 1 and 100")
        if self.workers < 1:
            raise SurgemeError("--workers must be at least 1")
        if self.tasks is not None:
            unknown = [t for t in self.tasks if t not in TASKS]
            if unknown:
                raise SurgemeError(f"unknown task(s) {', '.join(unknown)} (expected {', '.join(TASKS)})")

    def preview_size(self) -> tuple[int, int]:
        return -(-self.size[0] // self.preview_step), -(-self.size[1] // self.preview_step)

    def file_settings(self, flow_params: dict[str, Any]) -> dict[str, Any]:
        """What shapes a trial file (recorded in it; a change re-ingests the trial)."""
        video = {
            "format": self.video_format,
            "size": None if self.video_size is None else list(self.video_size),
        }
        video |= {"crf": self.h264_crf, "keyframe_every": self.keyframe_every}
        if self.video_format == "jpeg":
            video = {"format": "jpeg", "size": video["size"], "quality": self.jpeg_quality}
        return {
            "store_format": STORE_FORMAT,
            "size": list(self.size),
            "cameras": list(self.cameras),
            "flow_algorithm": self.flow,
            "flow_params": flow_params,
            "video": video,
            "flow_preview": {
                "step": self.preview_step,
                "every": self.preview_every,
                "percentile": self.preview_percentile,
            },
        }
