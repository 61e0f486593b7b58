"""Per-column standardisation of the kinematics targets, fitted on the training trials only."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch

from surgeme.store.cache import TrialCache

STD_FLOOR = 1e-4
"""Columns that hardly move in the training trials (e.g. a constant rotation entry) get this std, so that
standardising never divides by zero; the kinematics are in metres, radians and their rates."""


class Standardiser:
    """``(x[..., columns] - mean) / std`` with statistics of the training trials' frames."""

    def __init__(self, columns: Sequence[int], mean: torch.Tensor, std: torch.Tensor) -> None:
        self.columns = torch.as_tensor(list(columns), dtype=torch.int64)
        self.mean = mean.to(torch.float64)
        self.std = std.to(torch.float64)

    @classmethod
    def fit(cls, cache: TrialCache, trials: Iterable[str], columns: Sequence[int]) -> Standardiser:
        kinematics = cache.data["kinematics"]
        rows = torch.cat(
            [
                kinematics[offset : offset + n][:, list(columns)].to(torch.float64)
                for offset, n in cache.trials.loc[
                    sorted(trials), ["kinematics_offset", "n_frames"]
                ].to_numpy()
            ]
        )
        return cls(columns, rows.mean(0), rows.std(0).clamp_min(STD_FLOOR))

    def __call__(self, kinematics: torch.Tensor) -> torch.Tensor:
        """(..., 76) float32 on any device -> (..., len(columns)) float32 standardised."""
        device = kinematics.device
        selected = kinematics.index_select(-1, self.columns.to(device))
        mean = self.mean.to(device, torch.float32)
        std = self.std.to(device, torch.float32)
        return (selected - mean) / std

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"columns": self.columns, "mean": self.mean, "std": self.std}

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> Standardiser:
        return cls(state["columns"].tolist(), state["mean"], state["std"])
