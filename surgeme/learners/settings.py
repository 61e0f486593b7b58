"""The learner's settings: what ``RUN/settings.json`` records and ``--resume`` must match, and embed's.

The defaults are the commands' defaults and the best recipe measured (docs/recipes.md): on the real
JIGSAWS release, the learner at the store's resolution (160x120) for 6 epochs of sliding windows (hop 20,
batch 32, standardised targets, Adam 1e-4, embedding 256) took Suturing gesture accuracy from 0.725 (at
80x60, 4 epochs) to 0.829 under random splits, above the paper's 0.778, where the paper's raw targets
with Adam 1e-3 learned nothing. On a synthetic set of 8 surgeons x 3 trials, Adam 3e-4 with the same
recipe raised the leave-one-user-out gesture accuracy of every task (by 2 to 7 points), so it is the
default.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from surgeme.arguments import comma_list, parse_size
from surgeme.errors import SurgemeError
from surgeme.numbers import require_finite
from surgeme.options import tasks_flag
from surgeme.store import DEFAULT_HOP, POLICIES
from surgeme.vocabulary import CAMERA_CHOICES, CAMERAS, MOTION_COLUMNS, N_KINEMATICS

if TYPE_CHECKING:
    from surgeme.store import Store

TARGETS: dict[str, tuple[int, ...]] = {"all": tuple(range(N_KINEMATICS)), "motion": MOTION_COLUMNS}
"""Regression targets: all 76 columns (the paper's), or the 14 patient-side velocity and gripper columns,
which flow can see in any session (absolute poses differ between sessions)."""

OBJECTIVES: tuple[str, ...] = ("regress", "contrastive", "predict")
"""What the encoder learns from (``surgeme.learners.objectives``)."""

PRECISIONS: tuple[str, ...] = ("auto", "fp32", "bf16")
"""``--precision``: auto is bf16 where the hardware has native bf16 (``surgeme.learners.precision``)."""
SWITCHES: tuple[str, ...] = ("auto", "on", "off")
MAY_CHANGE_ON_RESUME = ("epochs", "checkpoint_every")


def _size(value: Any) -> tuple[int, int] | None:
    """A size as settings.json may hold it: [320, 240], "320x240" (runs of earlier versions), or None."""
    if value is None:
        return None
    return parse_size(value) if isinstance(value, str) else (int(value[0]), int(value[1]))


def _cameras(value: Any) -> tuple[str, ...]:
    """Cameras as settings.json may hold them: ["left"], or "left"/"both" (runs of earlier versions)."""
    return CAMERA_CHOICES[value] if isinstance(value, str) else tuple(value)


def _names(text: str) -> tuple[str, ...]:
    """Comma-separated names; ``none`` stands for no name at all (``--val-surgeons none``)."""
    return tuple(name for name in comma_list(text) if name.lower() != "none")


_POLICY = {"help": "window policy", "choices": POLICIES}
_HOP = {"help": "frames between sliding windows"}


@dataclass(frozen=True)
class TrainSettings:
    tasks: tuple[str, ...] | None = field(default=None, metadata=tasks_flag("to train on"))
    """None: every task of the store (resolved to the list when the run starts)."""
    size: tuple[int, int] | None = field(
        default=None,
        metadata={
            "help": "learner input WxH, at most the store's; 'store': the store's flow resolution",
            "none": "store",
        },
    )
    """Learner input (width, height); None: the store's flow resolution. Smaller than the store's resizes
    the flow on the device (and hides the instruments' motion: 80x60 lost 0.10 on real Suturing)."""
    epochs: int = field(default=6, metadata={"help": "passes over the training windows"})
    batch_size: int = field(default=32, metadata={"help": "windows per step"})
    lr: float = field(default=3e-4, metadata={"help": "Adam learning rate"})
    weight_decay: float = 1e-8
    embedding_dim: int = field(default=256, metadata={"help": "embedding size"})
    cameras: tuple[str, ...] = field(
        default=("left",),
        metadata={"help": "flow of the left camera, or of both stacked", "choices": CAMERA_CHOICES},
    )
    exclude_surgeons: tuple[str, ...] = field(
        default=(), metadata={"help": "surgeons left out entirely, e.g. B,C (for LOUO)", "parse": _names}
    )
    val_surgeons: tuple[str, ...] | None = field(
        default=None,
        metadata={
            "help": "surgeons held out for validation (default: one or two from the seed; 'none': no "
            "validation)",
            "parse": _names,
        },
    )
    """None: one or two surgeons chosen from the seed; () for no validation."""
    seed: int = field(default=0, metadata={"help": "initialisation and window order"})
    policy: str = field(default="sliding", metadata=_POLICY)
    """``sliding``: a window every ``hop`` frames (many more than the paper's one per gesture segment)."""
    hop: int = field(default=20, metadata=_HOP)
    targets: str = field(
        default="all", metadata={"help": "all 76 columns, or 14 motion columns", "choices": tuple(TARGETS)}
    )
    objective: str = field(
        default="regress",
        metadata={
            "help": "regress the window's kinematics (the paper's), predict the next window's, or "
            "contrastive: agree with a kinematics encoder (InfoNCE)",
            "choices": OBJECTIVES,
        },
    )
    images: bool = field(
        default=False, metadata={"help": "also give the encoder each field's grayscale video frame"}
    )
    """Also give the encoder each field's grayscale video frame (25 more channels per camera)."""
    views: float = field(
        default=0.0,
        metadata={
            "help": "train on each window turned, scaled and shifted as another endoscope placement would "
            "see it; 1: 15 degrees, 10%%, 5%% of the image (standard deviations); 0: as stored"
        },
    )
    """Train on each window seen through a view drawn for it (``surgeme.learners.augment``): at 1 turned
    15 degrees, scaled 10% and shifted 5% of the image (standard deviations); 0 for the stored view."""
    checkpoint_every: int = field(
        default=0, metadata={"help": "also checkpoint every N steps within an epoch (0: at epoch ends only)"}
    )
    """Also checkpoint every this many steps within an epoch (0: at epoch ends only)."""
    deterministic: bool = field(default=False, metadata={"help": "torch.use_deterministic_algorithms"})
    precision: str = field(
        default="auto",
        metadata={
            "help": "auto: bf16 autocast where the CPU or GPU has native bf16 (AVX-512 BF16, AMX), else fp32",
            "choices": PRECISIONS,
        },
    )
    """``auto``: bf16 autocast where the CPU or GPU has native bf16, fp32 otherwise."""
    channels_last: str = field(
        default="auto",
        metadata={
            "help": "channels-last memory; auto: on with bf16 on a CPU, where it is faster",
            "choices": SWITCHES,
        },
    )
    """``auto``: channels-last memory with bf16 on a CPU (where it wins), contiguous otherwise."""

    @property
    def input_hw(self) -> tuple[int, int]:
        """The learner's input as (height, width), the order of tensor dimensions."""
        if self.size is None:
            raise ValueError("the learner's size is the store's until a run resolves it")
        return self.size[1], self.size[0]

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> TrainSettings:
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in known}
        if "size" in values:
            values["size"] = _size(values["size"])
        if "cameras" in values:
            values["cameras"] = _cameras(values["cameras"])
        return cls(**values)

    def differences(self, other: TrainSettings) -> list[str]:
        """Names of the settings (other than those a resume may change) that differ."""
        mine, theirs = self.to_json(), other.to_json()
        return [k for k in mine if k not in MAY_CHANGE_ON_RESUME and mine[k] != theirs[k]]

    def check(self) -> None:
        require_finite(self)
        if self.size is not None and min(self.size) < 1:
            raise SurgemeError(f"--size {self.size[0]}x{self.size[1]}: at least 1 pixel each way")
        if self.targets not in TARGETS:
            raise SurgemeError(f"--targets must be one of {', '.join(TARGETS)}, not {self.targets!r}")
        if self.policy not in POLICIES:
            raise SurgemeError(f"--policy must be one of {', '.join(POLICIES)}, not {self.policy!r}")
        if self.objective not in OBJECTIVES:
            raise SurgemeError(f"--objective must be one of {', '.join(OBJECTIVES)}, not {self.objective!r}")
        if not self.cameras or any(c not in CAMERAS for c in self.cameras):
            raise SurgemeError(f"unknown cameras {self.cameras} (expected some of {', '.join(CAMERAS)})")
        for name in ("epochs", "batch_size", "embedding_dim", "hop"):
            if getattr(self, name) < 1:
                raise SurgemeError(f"--{name.replace('_', '-')} must be at least 1")
        if self.precision not in PRECISIONS:
            raise SurgemeError(f"--precision must be one of {', '.join(PRECISIONS)}, not {self.precision!r}")
        if self.channels_last not in SWITCHES:
            raise SurgemeError(f"--channels-last must be one of {', '.join(SWITCHES)}")
        if self.checkpoint_every < 0:
            raise SurgemeError("--checkpoint-every must be 0 (epoch ends only) or a number of steps")
        if not self.views >= 0:
            raise SurgemeError(f"--views must be 0 (the stored view) or more, not {self.views}")
        if not self.lr > 0:
            raise SurgemeError(f"--lr must be positive, not {self.lr}")


@dataclass(frozen=True)
class EmbedSettings:
    """How ``surgeme embed`` cuts the store into windows and runs the frozen encoder."""

    policy: str = field(default="segment", metadata=_POLICY)
    """The paper's: the first 50 frames of every gesture segment; ``sliding`` for every ``hop`` frames."""
    hop: int = field(default=DEFAULT_HOP, metadata=_HOP)
    tasks: tuple[str, ...] | None = field(default=None, metadata=tasks_flag("to embed"))
    untrained: bool = field(
        default=False, metadata={"help": "embed with a freshly initialised encoder (the baseline)"}
    )
    batch_size: int = field(default=64, metadata={"help": "windows per batch"})

    def check(self) -> None:
        if self.policy not in POLICIES:
            raise SurgemeError(f"--policy must be one of {', '.join(POLICIES)}, not {self.policy!r}")
        if self.batch_size < 1:
            raise SurgemeError("--batch-size must be at least 1")
        if self.hop < 1:
            raise SurgemeError("--hop must be at least 1")


def read_settings(path: Path) -> TrainSettings:
    try:
        return TrainSettings.from_json(json.loads(path.read_text()))
    except (OSError, ValueError, TypeError, KeyError) as error:
        raise SurgemeError(f"{path}: unreadable run settings ({error})") from None


def store_size(store: Store, tasks: Iterable[str]) -> tuple[int, int]:
    """(width, height) of the store's flow for ``tasks``: the smallest width and height of their trials."""
    trials = store.trials[store.trials["task"].isin(tuple(tasks))]
    return int(trials["width"].min()), int(trials["height"].min())


def check_size(size: tuple[int, int], stored: tuple[int, int], what: str = "--size") -> None:
    """A learner reads the store's flow at its size or smaller, never larger: refuse a ``size`` larger
    either way than the ``stored`` flow's, both (width, height). ``what`` names the size in the error."""
    (width, height), (most_width, most_height) = size, stored
    if width > most_width or height > most_height:
        raise SurgemeError(f"{what} {width}x{height} is larger than the store's {most_width}x{most_height}")
