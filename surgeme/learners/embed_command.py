"""``surgeme embed RUN STORE OUT.parquet``: the command line of ``surgeme.learners.embed.embed``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from surgeme.arguments import add_cache_flags
from surgeme.learners.settings import EmbedSettings
from surgeme.options import add_flags, settings_from_args

if TYPE_CHECKING:
    import pandas as pd

HELP = "embed a store's windows with a trained (or --untrained) encoder into a Parquet table"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, help="run folder written by `surgeme train`")
    parser.add_argument("store", type=Path, help="store whose windows to embed (any task: transfer)")
    parser.add_argument("out", type=Path, help="embeddings table to write (.parquet)")
    add_flags(parser, EmbedSettings)
    add_cache_flags(parser)


def run(args: argparse.Namespace) -> int:
    from surgeme.learners.embed import embed  # torch loads only when a run starts, not for --help

    settings = settings_from_args(EmbedSettings, args)
    rows = embed(
        args.run,
        args.store,
        args.out,
        settings,
        cache_dir=args.cache_dir,
        progress=not args.quiet,
        ignore_free_space=args.ignore_free_space,
    )
    print(summary(rows, args.out))
    return 0


def summary(rows: pd.DataFrame, out: Path) -> str:
    """The line ``surgeme embed`` (and ``surgeme demo``) prints when the table is written."""
    return f"embed: {len(rows)} windows -> {out}"
