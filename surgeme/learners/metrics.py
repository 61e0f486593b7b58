"""``RUN/metrics.csv`` (one row per epoch) and the ``RUN/loss.png`` curve."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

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
    temporary = run / ".metrics.csv.tmp"
    frame.to_csv(temporary, index=False)
    os.replace(temporary, run / "metrics.csv")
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
    figure.savefig(run / ".loss.tmp.png", dpi=100)  # Figure needs no pyplot backend
    os.replace(run / ".loss.tmp.png", run / "loss.png")
