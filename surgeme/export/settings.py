"""What ``surgeme export`` writes: the format, the tasks and cameras, and the knobs of its outputs.

The defaults are the command's defaults. This module imports only the vocabulary and the flag helpers,
so that ``surgeme export --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from surgeme.errors import SurgemeError
from surgeme.options import tasks_flag
from surgeme.vocabulary import CAMERA_CHOICES

FORMATS: tuple[str, ...] = ("parquet", "hdf5", "lerobot")
"""``parquet``: per-frame tables, one file per trial (``surgeme.export.parquet``); ``hdf5``: one file, a
group per trial with kinematics, gestures and the quantised flow (``surgeme.export.hdf5``); ``lerobot``: a
LeRobot v3.0 dataset folder with the video as mp4 (``surgeme.export.lerobot``)."""
COMPRESSIONS: tuple[str, ...] = ("gzip", "lzf")
"""HDF5 filters: gzip, which every HDF5 reader has (MATLAB, HDFView, h5py), or lzf, faster but h5py's own."""


@dataclass(frozen=True)
class ExportSettings:
    format: str = field(
        default="parquet",
        metadata={
            "help": "parquet: a per-frame table per trial; hdf5: one file with kinematics, gestures and "
            "flow; lerobot: a LeRobot v3.0 dataset folder with mp4 video",
            "choices": FORMATS,
        },
    )
    tasks: tuple[str, ...] | None = field(default=None, metadata=tasks_flag("to export"))
    """None: every task of the store."""
    cameras: tuple[str, ...] = field(
        default=("left",),
        metadata={
            "help": "cameras whose flow (hdf5) or video (lerobot) to export: left, or both",
            "choices": CAMERA_CHOICES,
        },
    )
    video_size: tuple[int, int] | None = field(
        default=None,
        metadata={
            "help": "lerobot: video WxH, one size for every trial (default: the stored video's size; "
            "trials stored at another size are resized to the largest)",
        },
    )
    """LeRobot's video feature has one shape; None: the selected trials' stored size, the largest where
    they differ (JIGSAWS has a few half-size videos)."""
    h264_crf: int = field(
        default=23, metadata={"help": "lerobot: H.264 quality of the mp4 video (lower: better)"}
    )
    keyframe_every: int = 2
    """A keyframe every 2 frames, LeRobot's own default: a training loader that reads random frames
    decodes at most one frame before the one it wants."""
    compression: str = field(
        default="gzip", metadata={"help": "hdf5: compression of every dataset", "choices": COMPRESSIONS}
    )

    def check(self) -> None:
        """A bad setting is a user mistake: reported before any work."""
        if self.format not in FORMATS:
            raise SurgemeError(f"--format must be one of {', '.join(FORMATS)}, not {self.format!r}")
        if self.compression not in COMPRESSIONS:
            raise SurgemeError(
                f"--compression must be one of {', '.join(COMPRESSIONS)}, not {self.compression!r}"
            )
        if not 0 <= self.h264_crf <= 51:
            raise SurgemeError(f"--h264-crf must be 0 to 51, not {self.h264_crf}")
        if self.keyframe_every < 1:
            raise SurgemeError(f"keyframe interval must be at least 1 frame, not {self.keyframe_every}")
        if self.video_size is not None:
            width, height = self.video_size
            if width % 2 or height % 2 or min(width, height) < 16:
                raise SurgemeError(
                    f"--video-size {width}x{height}: H.264 needs an even width and height of at least 16"
                )
