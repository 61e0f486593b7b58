"""A run's checkpoint: the ``Checkpoint`` record, written atomically (beside the target and renamed over
it, so a kill never leaves half a file) and read back through the record, never by key."""

from __future__ import annotations

import dataclasses
import io
import pickle
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from surgeme.errors import SurgemeError
from surgeme.files import write_atomic
from surgeme.learners.settings import TrainSettings
from surgeme.records import known_fields, record_version, require_keys

CHECKPOINT_FORMAT = 1
"""The version of ``Checkpoint``; a checkpoint that records a newer one is refused (a newer surgeme wrote
it)."""
REQUIRED = ("model", "optimiser", "settings", "standardiser", "epoch", "step", "rng")


@dataclass(frozen=True)
class Checkpoint:
    """A run's state after a step: enough to resume it exactly (``surgeme.learners.train``) or to embed
    with its weights. ``history``, ``running`` and ``val_surgeons`` may be missing in an older file."""

    model: dict[str, torch.Tensor]
    optimiser: dict[str, Any]
    settings: TrainSettings
    standardiser: dict[str, torch.Tensor]
    """``Standardiser.state_dict()``."""
    epoch: int
    """Epochs completed."""
    step: int
    """Steps taken in epoch ``epoch`` (0 at an epoch's end)."""
    rng: dict[str, Any]
    """``rng_state()``."""
    history: list[dict[str, float]] = field(default_factory=list)
    """One metrics row per completed epoch."""
    running: dict[str, float] = field(default_factory=dict)
    """The epoch's sums so far (the training loop's ``_Running``)."""
    val_surgeons: tuple[str, ...] = ()
    format: int = CHECKPOINT_FORMAT

    def to_dict(self) -> dict[str, Any]:
        """What ``torch.save`` writes: the fields as they are (no tensor copied), the settings as JSON."""
        state = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return state | {"settings": self.settings.to_json(), "val_surgeons": list(self.val_surgeons)}

    @classmethod
    def from_dict(cls, data: Any, path: Path | str) -> Checkpoint:
        """The record of ``path``'s state; a checkpoint without ``format`` (as written before the record
        had one) is version 1. Keys this version does not know are left out."""
        version = record_version(data, path, "a checkpoint", CHECKPOINT_FORMAT)
        require_keys(data, path, "checkpoint", REQUIRED)
        values = known_fields(cls, data)
        values["format"] = version
        try:
            values["settings"] = TrainSettings.from_json(values["settings"])
            values["val_surgeons"] = tuple(values.get("val_surgeons", ()))
            return cls(**values)
        except (TypeError, ValueError, AttributeError) as error:
            raise SurgemeError(f"{path}: unreadable checkpoint ({error})") from None


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write a checkpoint's state (``Checkpoint.to_dict()``). Serialised in memory, then written
    atomically: torch's own file writer turns a full disk into an opaque RuntimeError, a plain write gives
    the OSError that names the file."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    write_atomic(path, buffer.getvalue(), durable=True)


def read_checkpoint(path: Path) -> Checkpoint:
    """The checkpoint at ``path``; an unreadable, incomplete or newer file is a ``SurgemeError``."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as error:
        raise SurgemeError(f"{path}: not a readable checkpoint ({str(error).splitlines()[0]})") from None
    return Checkpoint.from_dict(state, path)


def rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
