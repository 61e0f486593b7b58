"""What ``surgeme segment`` and ``surgeme recognise`` compute and how; the defaults are the commands'.

The temporal model is a small MS-TCN (Abu Farha and Gall, CVPR 2019): ``stages`` stages of ``layers``
dilated residual convolutions (kernel 3, dilation 1, 2, 4, ...) with ``channels`` channels, each stage
refining the softmax of the one before, trained with cross-entropy plus ``smoothing`` times the
truncated (at ``tau``) MSE of frame-to-frame log-probabilities, summed over the stages, with Adam. The
paper's own configuration is 4 stages x 10 layers x 64 channels, dropout 0.5, Adam 5e-4, 50 epochs,
one video a step. The defaults here are smaller and learn faster (2 stages x 8 layers x 32 channels,
Adam 2e-3, 25 epochs, 4 trials a step), so that a fold trains in a few seconds on a CPU: on the synthetic
demo set (then 3 trials per surgeon) they matched 3 stages and 40 epochs within a point at a third of the
time, and 64 channels or 10 layers gained nothing.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

from surgeme.errors import SurgemeError
from surgeme.numbers import require_finite
from surgeme.vocabulary import TASKS

FEATURES: tuple[str, ...] = ("embeddings", "kinematics", "both")
"""Per-frame inputs: the frozen encoder's sliding-window embeddings, the 76 raw kinematics columns, or
both concatenated."""
PROTOCOLS: tuple[str, ...] = ("louo", "loso")
"""Leave one user out (the protocol of the published JIGSAWS segmentation rows), leave one super trial
out."""
MODELS: tuple[str, ...] = ("offline", "causal")
"""``offline`` convolutions see both sides of a frame; ``causal`` ones only the past (left padding):
the model ``surgeme recognise`` runs online."""


@dataclass(frozen=True)
class SegmentSettings:
    features: tuple[str, ...] = field(default=FEATURES, metadata={"help": f"of {','.join(FEATURES)}"})
    protocols: tuple[str, ...] = field(default=PROTOCOLS, metadata={"help": f"of {','.join(PROTOCOLS)}"})
    models: tuple[str, ...] = field(
        default=MODELS,
        metadata={"help": f"of {','.join(MODELS)}: causal sees only the past (what surgeme recognise runs)"},
    )
    hop: int | None = field(
        default=None, metadata={"help": "the hop the table must have (default: the table's own)"}
    )
    """The hop the embeddings table must have; None: the table's own (its metadata records it). The
    temporal models step once per hop (see ``features``)."""
    stages: int = field(default=2, metadata={"help": "MS-TCN stages"})
    layers: int = field(default=8, metadata={"help": "dilated layers per stage"})
    """Dilations 1, 2, ..., 2**(layers-1): with 8 layers a stage sees 511 steps (85 s at hop 5, 30 fps)."""
    channels: int = field(default=32, metadata={"help": "channels of every layer"})
    dropout: float = field(default=0.5, metadata={"help": "dropout rate of every layer"})
    epochs: int = field(default=25, metadata={"help": "passes over each fold's training trials"})
    lr: float = field(default=2e-3, metadata={"help": "Adam learning rate"})
    batch_size: int = field(default=4, metadata={"help": "trials per step"})
    """Trials per step, padded to the longest and masked."""
    smoothing: float = field(default=0.15, metadata={"help": "weight of the smoothing loss (lambda)"})
    """lambda: weight of the truncated MSE smoothing loss (the paper's 0.15)."""
    tau: float = field(default=4.0, metadata={"help": "truncation of the smoothing loss"})
    """Truncation of |difference of log-probabilities| (the paper's 4)."""
    seed: int = field(default=0, metadata={"help": "initialisation and trial order"})
    jobs: int = field(
        default_factory=lambda: os.cpu_count() or 1, metadata={"help": "processes training folds in parallel"}
    )
    """Processes training folds in parallel (one torch thread each)."""

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    def check(self) -> None:
        require_finite(self)
        for values, allowed, what in (
            (self.features, FEATURES, "--features"),
            (self.protocols, PROTOCOLS, "--protocols"),
            (self.models, MODELS, "--models"),
        ):
            unknown = [v for v in values if v not in allowed]
            if unknown or not values:
                raise SurgemeError(
                    f"{what}: unknown {', '.join(unknown) or '(none given)'} (expected some of "
                    f"{', '.join(allowed)})"
                )
        if self.hop is not None and self.hop < 1:
            raise SurgemeError("--hop must be at least 1")
        for name in ("stages", "layers", "channels", "epochs", "batch_size", "jobs"):
            if getattr(self, name) < 1:
                raise SurgemeError(f"--{name.replace('_', '-')} must be at least 1")
        if not 0 <= self.dropout < 1:
            raise SurgemeError(f"--dropout must be in [0, 1), not {self.dropout}")
        if not self.lr > 0:
            raise SurgemeError(f"--lr must be positive, not {self.lr}")
        if self.smoothing < 0 or not self.tau > 0:
            raise SurgemeError("--smoothing must not be negative and --tau must be positive")


@dataclass(frozen=True)
class RecogniseSettings:
    hop: int | None = field(default=None, metadata={"help": "frames between windows (default: the models')"})
    """Frames between embedded windows; None: the model's (its temporal model steps at that rate)."""
    realtime: bool = field(default=False, metadata={"help": "play at the recording's own frame rate"})
    """Release frames at the recording's own frame rate instead of as fast as they decode."""
    held_out: str | None = field(
        default=None,
        metadata={
            "help": "use the fold model that never saw this trial (default: the model trained on every "
            "trial)",
            "choices": PROTOCOLS,
        },
    )
    """``louo`` or ``loso``: use the fold model that never saw the source's trial; None: the model trained
    on every trial."""
    task: str | None = field(
        default=None, metadata={"help": "the recording's task (default: from its name)", "choices": TASKS}
    )
    """The source's task; None: from the source's name or metadata, or the model's only task."""

    def check(self) -> None:
        if self.hop is not None and self.hop < 1:
            raise SurgemeError("--hop must be at least 1")
        if self.held_out is not None and self.held_out not in PROTOCOLS:
            raise SurgemeError(f"--held-out must be one of {', '.join(PROTOCOLS)}, not {self.held_out!r}")
