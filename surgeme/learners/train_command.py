"""``surgeme train STORE RUN``: train the flow -> kinematics encoder-decoder (also under ``torchrun``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import comma_list, task_list
from surgeme.learners.settings import TARGETS, TrainSettings
from surgeme.store.windows import DEFAULT_HOP, POLICIES

HELP = "train the encoder on a store's flow windows to regress their kinematics"


def _names(text: str) -> tuple[str, ...]:
    """Comma-separated names; ``none`` stands for no name at all (``--val-surgeons none``)."""
    return tuple(name for name in comma_list(text) if name.lower() != "none")


def configure(parser: argparse.ArgumentParser) -> None:
    defaults = TrainSettings()
    parser.add_argument("store", type=Path, help="store folder written by `surgeme ingest`")
    parser.add_argument("run", type=Path, help="run folder: checkpoint, metrics.csv, loss.png, settings.json")
    parser.add_argument(
        "--tasks", nargs="+", metavar="TASK", help="tasks to train on (default: all in the store)"
    )
    parser.add_argument("--size", default=defaults.size, help=f"learner input WxH (default {defaults.size})")
    parser.add_argument("--epochs", type=int, default=defaults.epochs)
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size)
    parser.add_argument(
        "--lr",
        type=float,
        default=defaults.lr,
        help="Adam learning rate (default 1e-3, the issue's; the team measured 1e-4 better on real data)",
    )
    parser.add_argument("--embedding-dim", type=int, default=defaults.embedding_dim)
    parser.add_argument("--cameras", choices=["left", "both"], default=defaults.cameras)
    parser.add_argument(
        "--exclude-surgeons", type=_names, default=(), help="surgeons left out entirely, e.g. B,C (for LOUO)"
    )
    parser.add_argument(
        "--val-surgeons",
        type=_names,
        default=None,
        help="surgeons held out for validation (default: one or two from the seed; 'none': no validation)",
    )
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--policy", choices=POLICIES, default=defaults.policy, help="window policy")
    parser.add_argument("--hop", type=int, default=DEFAULT_HOP, help="frames between sliding windows")
    parser.add_argument(
        "--targets",
        choices=list(TARGETS),
        default=defaults.targets,
        help="all 76 columns, or 14 motion columns",
    )
    parser.add_argument(
        "--checkpoint-every", type=int, default=0, help="also checkpoint every N steps within an epoch"
    )
    parser.add_argument("--deterministic", action="store_true", help="torch.use_deterministic_algorithms")
    parser.add_argument("--resume", action="store_true", help="continue the run in RUN where it stopped")
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    parser.add_argument("--rank-digests", action="store_true", help=argparse.SUPPRESS)


def settings_from_args(args: argparse.Namespace) -> TrainSettings:
    tasks = task_list(args.tasks)
    return TrainSettings(
        tasks=tuple(tasks) if tasks else None,
        size=args.size,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        embedding_dim=args.embedding_dim,
        cameras=args.cameras,
        exclude_surgeons=args.exclude_surgeons,
        val_surgeons=args.val_surgeons,
        seed=args.seed,
        policy=args.policy,
        hop=args.hop,
        targets=args.targets,
        checkpoint_every=args.checkpoint_every,
        deterministic=args.deterministic,
    )


def run(args: argparse.Namespace) -> int:
    from surgeme.learners.train import train  # torch loads only when a run starts, not for --help

    train(
        args.store,
        args.run,
        settings_from_args(args),
        resume=args.resume,
        progress=args.progress,
        rank_digests=args.rank_digests,
    )
    return 0
