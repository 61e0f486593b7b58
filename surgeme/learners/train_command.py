"""``surgeme train STORE RUN``: the command line of ``surgeme.learners.train.train`` (also under torchrun)."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import (
    add_cameras,
    add_tasks,
    cameras_of,
    comma_list,
    size_type,
    task_list,
)
from surgeme.learners.settings import OBJECTIVES, PRECISIONS, SWITCHES, TARGETS, TrainSettings
from surgeme.store import POLICIES

HELP = "train the encoder on a store's flow windows to regress their kinematics"
DESCRIPTION = (
    "Train the paper's encoder-decoder on a store's flow windows: 25 stacked flow fields in, the 25 "
    "matching kinematics vectors out (standardised, MSE). Checkpoints RUN/checkpoint.pt each epoch, writes "
    "metrics.csv (with a held-out-surgeon validation loss beside the trivial predictor's) and loss.png; "
    "--resume continues a stopped run exactly. Under torchrun it trains with DistributedDataParallel."
)


def learner_size(text: str) -> tuple[int, int] | None:
    """``--size``: WxH, or ``store`` (None) for the store's own flow resolution."""
    return None if text.strip().lower() == "store" else size_type(text)


def _names(text: str) -> tuple[str, ...]:
    """Comma-separated names; ``none`` stands for no name at all (``--val-surgeons none``)."""
    return tuple(name for name in comma_list(text) if name.lower() != "none")


def configure(parser: argparse.ArgumentParser) -> None:
    defaults = TrainSettings()
    parser.add_argument("store", type=Path, help="store folder written by `surgeme ingest`")
    parser.add_argument("run", type=Path, help="run folder: checkpoint, metrics.csv, loss.png, settings.json")
    add_tasks(parser, "to train on")
    parser.add_argument(
        "--size",
        type=learner_size,
        default="store",
        help="learner input WxH, at most the store's; 'store': the store's flow resolution",
    )
    parser.add_argument(
        "--epochs", type=int, default=defaults.epochs, help="passes over the training windows"
    )
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size, help="windows per step")
    parser.add_argument("--lr", type=float, default=defaults.lr, help="Adam learning rate")
    parser.add_argument("--embedding-dim", type=int, default=defaults.embedding_dim, help="embedding size")
    add_cameras(parser, defaults.cameras, "flow of the left camera, or of both stacked")
    parser.add_argument(
        "--exclude-surgeons", type=_names, default="", help="surgeons left out entirely, e.g. B,C (for LOUO)"
    )
    parser.add_argument(
        "--val-surgeons",
        type=_names,
        default=None,
        help="surgeons held out for validation (default: one or two from the seed; 'none': no validation)",
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="initialisation and window order")
    parser.add_argument("--policy", choices=POLICIES, default=defaults.policy, help="window policy")
    parser.add_argument("--hop", type=int, default=defaults.hop, help="frames between sliding windows")
    parser.add_argument(
        "--targets",
        choices=list(TARGETS),
        default=defaults.targets,
        help="all 76 columns, or 14 motion columns",
    )
    parser.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default=defaults.objective,
        help="regress the window's kinematics (the paper's), predict the next window's, or contrastive: "
        "agree with a kinematics encoder (InfoNCE)",
    )
    parser.add_argument(
        "--images", action="store_true", help="also give the encoder each field's grayscale video frame"
    )
    parser.add_argument(
        "--views",
        type=float,
        default=defaults.views,
        help="train on each window turned, scaled and shifted as another endoscope placement would see "
        "it; 1: 15 degrees, 10%%, 5%% of the image (standard deviations); 0: as stored",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=defaults.checkpoint_every,
        help="also checkpoint every N steps within an epoch (0: at epoch ends only)",
    )
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default=defaults.precision,
        help="auto: bf16 autocast where the CPU or GPU has native bf16 (AVX-512 BF16, AMX), else fp32",
    )
    parser.add_argument(
        "--channels-last",
        choices=SWITCHES,
        default=defaults.channels_last,
        help="channels-last memory; auto: on with bf16 on a CPU, where it is faster",
    )
    parser.add_argument("--deterministic", action="store_true", help="torch.use_deterministic_algorithms")
    parser.add_argument("--resume", action="store_true", help="continue the run in RUN where it stopped")
    parser.add_argument(
        "--cache-dir", type=Path, default=None, help="folder for the decoded cache (default: STORE/.cache)"
    )
    parser.add_argument("--rank-digests", action="store_true", help=argparse.SUPPRESS)


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    tasks = task_list(args.tasks)
    return TrainSettings(
        tasks=tasks,
        size=args.size,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        embedding_dim=args.embedding_dim,
        cameras=cameras_of(args.cameras),
        exclude_surgeons=args.exclude_surgeons,
        val_surgeons=args.val_surgeons,
        seed=args.seed,
        policy=args.policy,
        hop=args.hop,
        targets=args.targets,
        objective=args.objective,
        images=args.images,
        views=args.views,
        checkpoint_every=args.checkpoint_every,
        deterministic=args.deterministic,
        precision=args.precision,
        channels_last=args.channels_last,
    )


def run(args: argparse.Namespace) -> int:
    from surgeme.learners.train import train  # torch loads only when a run starts, not for --help

    metrics = train(
        args.store,
        args.run,
        settings_from_args(args),
        resume=args.resume,
        progress=not args.quiet,
        cache_dir=args.cache_dir,
        rank_digests=args.rank_digests,
    )
    if len(metrics):
        last = metrics.iloc[-1]
        print(
            f"train: {len(metrics)} epochs in {args.run}; validation loss {last['val_loss']:.4f} "
            f"against trivial {last['trivial_val_loss']:.4f}"
        )
    return 0
