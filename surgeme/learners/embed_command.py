"""``surgeme embed RUN STORE OUT.parquet``: the frozen encoder's embedding of every window."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import task_list
from surgeme.errors import SurgemeError
from surgeme.store.windows import DEFAULT_HOP, POLICIES

HELP = "embed a store's windows with a trained (or --untrained) encoder into a Parquet table"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, help="run folder written by `surgeme train`")
    parser.add_argument("store", type=Path, help="store whose windows to embed (any task: transfer)")
    parser.add_argument("out", type=Path, help="embeddings table to write (.parquet)")
    parser.add_argument("--policy", choices=POLICIES, default="segment", help="window policy")
    parser.add_argument("--hop", type=int, default=DEFAULT_HOP, help="frames between sliding windows")
    parser.add_argument(
        "--tasks", nargs="+", metavar="TASK", help="tasks to embed (default: all in the store)"
    )
    parser.add_argument(
        "--untrained", action="store_true", help="embed with a freshly initialised encoder (the baseline)"
    )
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from surgeme.learners.embed import embed  # torch loads only when a run starts, not for --help

    if args.batch_size < 1:
        raise SurgemeError("--batch-size must be at least 1")
    rows = embed(
        args.run,
        args.store,
        args.out,
        policy=args.policy,
        tasks=task_list(args.tasks),
        hop=args.hop,
        untrained=args.untrained,
        batch_size=args.batch_size,
        progress=args.progress,
    )
    print(f"embed: {len(rows)} windows -> {args.out}")
    return 0
