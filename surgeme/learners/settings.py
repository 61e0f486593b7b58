"""A training run's settings: what ``RUN/settings.json`` records and ``--resume`` must match."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from surgeme.arguments import parse_size
from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import KINEMATICS_COLUMNS, MANIPULATORS
from surgeme.store.windows import DEFAULT_HOP

TARGETS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(len(KINEMATICS_COLUMNS))),
    "motion": tuple(
        KINEMATICS_COLUMNS.index(f"{m}_{f}")
        for m in MANIPULATORS[2:]
        for f in ("vx", "vy", "vz", "wx", "wy", "wz", "gripper")
    ),
}
"""Regression targets: all 76 columns (the paper's), or the 14 patient-side velocity and gripper columns,
which flow can see in any session (absolute poses differ between sessions; see DESIGN.md)."""

MAY_CHANGE_ON_RESUME = ("epochs", "checkpoint_every")


@dataclass(frozen=True)
class TrainSettings:
    tasks: tuple[str, ...] | None = None
    """None: every task of the store (resolved to the list when the run starts)."""
    size: str = "320x240"
    """Learner input, WIDTHxHEIGHT; smaller than the store's resizes the flow on the device."""
    epochs: int = 10
    batch_size: int = 128
    lr: float = 1e-3
    """The issue's default. The team measured 1e-4 with standardised targets to work better (DESIGN.md)."""
    weight_decay: float = 1e-8
    embedding_dim: int = 512
    cameras: str = "left"
    exclude_surgeons: tuple[str, ...] = ()
    val_surgeons: tuple[str, ...] | None = None
    """None: one or two surgeons chosen from the seed; () for no validation."""
    seed: int = 0
    policy: str = "segment"
    hop: int = DEFAULT_HOP
    targets: str = "all"
    checkpoint_every: int = 0
    """Also checkpoint every this many steps within an epoch (0: at epoch ends only)."""
    deterministic: bool = False

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> TrainSettings:
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in known}
        return cls(**values)

    def differences(self, other: TrainSettings) -> list[str]:
        """Names of the settings (other than those a resume may change) that differ."""
        mine, theirs = self.to_json(), other.to_json()
        return [k for k in mine if k not in MAY_CHANGE_ON_RESUME and mine[k] != theirs[k]]

    def check(self) -> None:
        input_size(self.size)
        if self.targets not in TARGETS:
            raise SurgemeError(f"--targets must be one of {', '.join(TARGETS)}, not {self.targets!r}")
        for name in ("epochs", "batch_size", "embedding_dim"):
            if getattr(self, name) < 1:
                raise SurgemeError(f"--{name.replace('_', '-')} must be at least 1")
        if not self.lr > 0:
            raise SurgemeError(f"--lr must be positive, not {self.lr}")


def input_size(text: str) -> tuple[int, int]:
    """The learner's input ``WIDTHxHEIGHT`` as (height, width), the order of tensor dimensions."""
    width, height = parse_size(text)
    return height, width


def read_settings(path: Path) -> TrainSettings:
    try:
        return TrainSettings.from_json(json.loads(path.read_text()))
    except (OSError, ValueError, TypeError) as error:
        raise SurgemeError(f"{path}: unreadable run settings ({error})") from None
