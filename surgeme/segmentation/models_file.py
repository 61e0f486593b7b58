"""``OUT/models.pt``, what ``segment`` leaves for ``recognise``: the embeddings MS-TCNs of every fold and
the causal one trained on every trial, with what they were fed (the table's encoder, the hop, the store's
flow). ``ModelsFile`` is its record: segment writes it, recognise reads its fields, never its keys.
"""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from surgeme.errors import SurgemeError, one_line
from surgeme.files import write_atomic
from surgeme.records import known_fields, record_version, require_keys
from surgeme.store import TableInfo

MODELS_FILE = "models.pt"
MODELS_FORMAT = 1
"""The version of ``ModelsFile``; a file that records a newer one is refused (a newer surgeme wrote it)."""
EVERY_TRIAL = "all"
"""The protocol name of the models trained on every trial (the ones to run on new recordings)."""
REQUIRED = ("hop", "encoder", "flow", "tasks")


@dataclass(frozen=True)
class TemporalModel:
    """One trained MS-TCN: its architecture (``model.build``'s config), its weights, and the per-column
    standardisation of its features (the mean and std of its training trials')."""

    config: dict[str, Any]
    state: dict[str, torch.Tensor]
    mean: torch.Tensor
    std: torch.Tensor

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class FoldModels:
    """The models of one fold, by kind (``offline``, ``causal``), and the trials the fold holds out."""

    test_trials: tuple[str, ...]
    models: dict[str, TemporalModel]

    def to_dict(self) -> dict[str, Any]:
        return {"test_trials": list(self.test_trials)} | {k: m.to_dict() for k, m in self.models.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FoldModels:
        models = {k: TemporalModel(**v) for k, v in data.items() if k != "test_trials"}
        return cls(tuple(data["test_trials"]), models)


@dataclass(frozen=True)
class TaskModels:
    """A task's gesture classes (the models' outputs, in order) and its folds."""

    classes: tuple[str, ...]
    folds: dict[str, dict[str, FoldModels]]
    """protocol (``louo``, ``loso``, ``EVERY_TRIAL``) -> fold name (``""`` for every trial) -> models."""

    def to_dict(self) -> dict[str, Any]:
        folds = {p: {n: f.to_dict() for n, f in named.items()} for p, named in self.folds.items()}
        return {"classes": list(self.classes), "folds": folds}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TaskModels:
        folds = {
            protocol: {name: FoldModels.from_dict(fold) for name, fold in named.items()}
            for protocol, named in data["folds"].items()
        }
        return cls(tuple(data["classes"]), folds)


@dataclass(frozen=True)
class ModelsFile:
    """What ``models.pt`` holds. ``settings``, ``table`` and ``store`` describe where the models came from
    (recognise checks the encoder, the hop and the flow instead) and may be missing in an older file."""

    hop: int
    """Frames between the steps the models were trained at (the table's sliding-window hop)."""
    encoder: TableInfo
    """How the embeddings table the models learned from was made."""
    flow: dict[str, Any] | None
    """The store's flow (``surgeme.store.flow.flow_settings``); None when its trials mix flow settings."""
    tasks: dict[str, TaskModels]
    settings: dict[str, Any] = field(default_factory=dict)
    """``SegmentSettings.to_json()``."""
    table: str | None = None
    store: dict[str, str] = field(default_factory=dict)
    """The store's ``root`` and ``identity``."""
    format: int = MODELS_FORMAT

    def to_dict(self) -> dict[str, Any]:
        """What ``torch.save`` writes: plain containers and tensors, which ``weights_only`` loading reads."""
        return {
            "format": self.format,
            "hop": self.hop,
            "settings": self.settings,
            "table": self.table,
            "encoder": self.encoder.to_metadata(),
            "store": self.store,
            "flow": self.flow,
            "tasks": {task: models.to_dict() for task, models in self.tasks.items()},
        }

    @classmethod
    def from_dict(cls, data: Any, path: Path | str) -> ModelsFile:
        """The record of ``path``'s content; a file without ``format`` is version 1. Keys this version does
        not know are left out."""
        version = record_version(data, path, "a models file", MODELS_FORMAT)
        require_keys(data, path, "models file", REQUIRED)
        values = known_fields(cls, data)
        values["format"] = version
        try:
            values["encoder"] = TableInfo.from_metadata(values["encoder"], path)
            values["tasks"] = {task: TaskModels.from_dict(m) for task, m in values["tasks"].items()}
            return cls(**values)
        except (TypeError, KeyError, AttributeError) as error:
            raise SurgemeError(f"{path}: unreadable models file ({one_line(error)})") from None


def write_models(path: Path, models: ModelsFile) -> None:
    """Write ``models`` to ``path`` atomically."""
    buffer = io.BytesIO()
    torch.save(models.to_dict(), buffer)
    write_atomic(path, buffer.getvalue())


def read_models(folder: Path | str) -> ModelsFile:
    """The ``models.pt`` of a ``segment`` output folder; a missing, unreadable or newer one is a
    ``SurgemeError``."""
    path = Path(folder) / MODELS_FILE
    if not path.is_file():
        raise SurgemeError(
            f"{folder}: no {MODELS_FILE}; run surgeme segment with the embeddings features to make one"
        )
    try:
        content = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # whatever torch raises on a damaged or foreign file
        raise SurgemeError(f"{path}: not a readable models file ({str(error).splitlines()[0]})") from None
    return ModelsFile.from_dict(content, path)
