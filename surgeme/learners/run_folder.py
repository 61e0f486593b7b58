"""A training run's folder: what ``surgeme train`` writes there and every later stage reads.

``RUN/checkpoint.pt`` (a ``Checkpoint``: weights, optimiser, standardiser, position; written atomically
each epoch), ``RUN/settings.json`` (the run's ``TrainSettings`` and the validation surgeons it used),
``RUN/metrics.csv`` (one row per epoch, ``METRICS_COLUMNS``) and ``RUN/loss.png`` (the loss curve).
This module imports neither torch nor the training code, so that evaluation can read a run cheaply.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from surgeme.errors import SurgemeError
from surgeme.files import atomic_path

CHECKPOINT = "checkpoint.pt"
SETTINGS_FILE = "settings.json"
METRICS_FILE = "metrics.csv"
LOSS_FIGURE = "loss.png"

METRICS_COLUMNS = (
    "epoch",
    "train_loss",
    "val_loss",
    "trivial_val_loss",
    "seconds",
    "samples_per_second",
    "data_wait_share",
)


LOSS_COLUMNS: tuple[str, ...] = ("epoch", "train_loss", "val_loss", "trivial_val_loss")
"""The columns a loss curve needs."""


def write_metrics(run: Path, rows: list[dict]) -> None:
    """``RUN/metrics.csv`` and ``RUN/loss.png`` from the epochs so far."""
    frame = pd.DataFrame(rows, columns=list(METRICS_COLUMNS))
    with atomic_path(run / METRICS_FILE) as temporary:
        frame.to_csv(temporary, index=False)
    loss_curve(frame, run / LOSS_FIGURE, title=f"learner loss ({run.name})")


def read_metrics(run: Path | str) -> pd.DataFrame:
    """``RUN/metrics.csv``: one row per epoch with at least the train, validation and trivial losses."""
    path = Path(run) / METRICS_FILE
    try:
        metrics = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as error:
        raise SurgemeError(f"{path}: cannot read the run's metrics ({error})") from None
    missing = [c for c in LOSS_COLUMNS if c not in metrics.columns]
    if missing:
        raise SurgemeError(f"{path}: lacks column(s) {', '.join(missing)}")
    if metrics.empty:
        raise SurgemeError(f"{path}: no epochs")
    return metrics


def loss_curve(metrics: pd.DataFrame, path: Path | str, title: str = "learner loss") -> Path:
    """Training and validation loss against the trivial predictor's validation loss, per epoch (PNG)."""
    from matplotlib.figure import Figure  # matplotlib loads when a figure is drawn, not with the module
    from matplotlib.ticker import MaxNLocator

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
