"""``surgeme train STORE RUN``: the command line of ``surgeme.learners.train.train`` (also under torchrun)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from surgeme.arguments import add_cache_flags
from surgeme.learners.settings import TrainSettings
from surgeme.options import add_flags, settings_from_args

if TYPE_CHECKING:
    import pandas as pd

HELP = "train the encoder on a store's flow windows to regress their kinematics"
DESCRIPTION = (
    "Train the paper's encoder-decoder on a store's flow windows: 25 stacked flow fields in, the 25 "
    "matching kinematics vectors out (standardised, MSE). Checkpoints RUN/checkpoint.pt each epoch, writes "
    "metrics.csv (with a held-out-surgeon validation loss beside the trivial predictor's) and loss.png; "
    "--resume continues a stopped run exactly. Under torchrun it trains with DistributedDataParallel."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("store", type=Path, help="store folder written by `surgeme ingest`")
    parser.add_argument("run", type=Path, help="run folder: checkpoint, metrics.csv, loss.png, settings.json")
    add_flags(parser, TrainSettings, skip=("deterministic",))
    add_flags(parser, TrainSettings, only=("deterministic",))  # last, where --help has always had it
    parser.add_argument("--resume", action="store_true", help="continue the run in RUN where it stopped")
    add_cache_flags(parser)
    parser.add_argument("--rank-digests", action="store_true", help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    from surgeme.learners.train import train  # torch loads only when a run starts, not for --help

    metrics = train(
        args.store,
        args.run,
        settings_from_args(TrainSettings, args),
        resume=args.resume,
        progress=not args.quiet,
        cache_dir=args.cache_dir,
        rank_digests=args.rank_digests,
        ignore_free_space=args.ignore_free_space,
    )
    if len(metrics):
        print(summary(metrics, args.run))
    return 0


def summary(metrics: pd.DataFrame, run: Path) -> str:
    """The line ``surgeme train`` (and ``surgeme demo``) prints after a run of one epoch or more."""
    last = metrics.iloc[-1]
    if last["val_loss"] != last["val_loss"]:  # NaN: no surgeon was held out
        return f"train: {len(metrics)} epochs in {run}; no validation (no surgeon held out)"
    return (
        f"train: {len(metrics)} epochs in {run}; validation loss {last['val_loss']:.4f} "
        f"against trivial {last['trivial_val_loss']:.4f}"
    )
