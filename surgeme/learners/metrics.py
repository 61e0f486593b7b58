"""``RUN/metrics.csv`` (one row per epoch) and the ``RUN/loss.png`` curve."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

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
    loss_curve(frame, run / "loss.png", title=f"learner loss ({run.name})")


def loss_curve(metrics: pd.DataFrame, path: Path | str, title: str = "learner loss") -> Path:
    """Training and validation loss against the trivial predictor's validation loss, per epoch (PNG)."""
    figure = Figure(figsize=(6, 4))  # a bare Figure: no pyplot state, no global backend switch
    axis = figure.subplots()
    axis.plot(metrics["epoch"], metrics["train_loss"], marker="o", ms=3, label="train")
    if metrics["val_loss"].notna().any():
        axis.plot(
            metrics["epoch"], metrics["val_loss"], marker="o", ms=3, label="validation (held-out surgeons)"
        )
        axis.plot(
            metrics["epoch"],
            metrics["trivial_val_loss"],
            ls="--",
            color="grey",
            label="trivial (training mean)",
        )
    axis.xaxis.set_major_locator(MaxNLocator(integer=True))
    axis.set_xlabel("epoch")
    axis.set_ylabel("MSE (standardised kinematics)")
    axis.set_title(title)
    axis.legend(frameon=False)
    with atomic_path(path) as temporary:
        figure.savefig(temporary, format="png", dpi=110, bbox_inches="tight")
    return Path(path)
