"""A run's frozen encoder: its settings and weights read from the run folder, and the model built from
them on a device, in evaluation mode."""

from __future__ import annotations

from pathlib import Path

import torch

from surgeme.errors import SurgemeError
from surgeme.learners.checkpoint import Checkpoint, read_checkpoint
from surgeme.learners.objectives import build_model
from surgeme.learners.precision import Compute, resolve
from surgeme.learners.run_folder import CHECKPOINT, SETTINGS_FILE
from surgeme.learners.settings import TrainSettings, read_settings


def read_run(run: Path, untrained: bool) -> tuple[TrainSettings, Checkpoint | None]:
    """The run's settings and its checkpoint; ``untrained`` needs only its ``settings.json`` and gives no
    checkpoint."""
    if untrained:
        if not (run / SETTINGS_FILE).is_file():
            raise SurgemeError(f"{run} holds no run ({SETTINGS_FILE} missing)")
        return read_settings(run / SETTINGS_FILE), None
    if not (run / CHECKPOINT).is_file():
        raise SurgemeError(f"{run} holds no trained run ({CHECKPOINT} missing)")
    checkpoint = read_checkpoint(run / CHECKPOINT)
    return checkpoint.settings, checkpoint


def load_encoder(
    settings: TrainSettings, checkpoint: Checkpoint | None, device: torch.device
) -> tuple[torch.nn.Module, Compute]:
    """The model of ``settings`` with the weights of ``checkpoint`` (freshly initialised when None) on
    ``device`` in evaluation mode, and how it computes there (its precision and memory format)."""
    compute = resolve(device, settings.precision, settings.channels_last)
    model = build_model(settings)
    if checkpoint is not None:
        model.load_state_dict(checkpoint.model)
    memory = torch.channels_last if compute.channels_last else torch.contiguous_format
    return model.to(compute.device, memory_format=memory).eval(), compute
