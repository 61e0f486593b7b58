"""``RUN/metrics.csv`` (one row per epoch) and the ``RUN/loss.png`` curve."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from surgeme.files import atomic_path

COLUMNS = (
    "epoch",
    "train_loss",
    "val_loss",
    "trivial_val_loss",
    "seconds",
    "samples_per_second",
    "data_wait_share",
)


def write_metrics(run: Path, rows: list[dict]) -> None:
    frame = pd.DataFrame(rows, columns=list(COLUMNS))
    with atomic_path(run / "metrics.csv") as temporary:
        frame.to_csv(temporary, index=False)
    figure = Figure(figsize=(6, 4))
    axes = figure.subplots()
    axes.plot(frame["epoch"], frame["train_loss"], marker="o", label="train")
    if frame["val_loss"].notna().any():
        axes.plot(frame["epoch"], frame["val_loss"], marker="o", label="validation (held-out surgeons)")
        axes.plot(frame["epoch"], frame["trivial_val_loss"], linestyle="--", label="trivial (training mean)")
    axes.set_xlabel("epoch")
    axes.set_ylabel("MSE (standardised kinematics)")
    axes.legend()
    figure.tight_layout()
    with atomic_path(run / "loss.png") as temporary:
        figure.savefig(temporary, dpi=100)  # Figure needs no pyplot backend
