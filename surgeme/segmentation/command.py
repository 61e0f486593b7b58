"""``surgeme segment STORE [EMBEDDINGS.parquet] OUT``: the command line of ``surgeme.segmentation.run``."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.options import add_flags, settings_from_args
from surgeme.segmentation.settings import SegmentSettings

HELP = "label every frame of every trial (MS-TCN on embeddings, kinematics or both; LOUO and LOSO)"
DESCRIPTION = (
    "Frame-wise gesture segmentation: a small MS-TCN, offline and causal, trained per fold on the "
    "sliding-window embeddings of EMBEDDINGS.parquet (surgeme embed RUN STORE OUT.parquet --policy sliding), "
    "on the raw kinematics, or on both, scored with frame accuracy, edit score and F1@10/25/50 under leave "
    "one user out and leave one super trial out; the kinematics alone need no table (surgeme segment "
    "STORE OUT --features kinematics). Writes OUT/segmentation.md and .html, results.json, "
    "predictions.parquet, a timeline per trial, an MCAP of predictions per trial (open it in Foxglove "
    "beside the trial's store file) and models.pt for surgeme recognise."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("store", type=Path, help="the store the table was embedded from")
    parser.add_argument(
        "table",
        type=Path,
        nargs="?",
        metavar="EMBEDDINGS.parquet",
        help="a sliding-window embeddings table (not needed with --features kinematics)",
    )
    parser.add_argument("out", type=Path, metavar="OUT", help="folder for the report, predictions and models")
    add_flags(parser, SegmentSettings)


def run(args: argparse.Namespace) -> int:
    from surgeme.segmentation.run import segment

    settings = settings_from_args(SegmentSettings, args)
    results = segment(args.store, args.table, args.out, settings, progress=not args.quiet)
    print(summary(results, args.out))
    return 0


def summary(results: dict, out: Path) -> str:
    """The line ``surgeme segment`` (and ``surgeme demo``) prints when the report is written."""
    best = max(results["results"], key=lambda r: r["metrics"]["accuracy"]["mean"])
    what = ", ".join(best[k] for k in ("task", "features", "protocol", "model"))
    accuracy = best["metrics"]["accuracy"]["mean"]
    return (
        f"segment: {len(results['results'])} results; best frame accuracy {accuracy:.1f} ({what}); "
        f"report at {out / 'segmentation.html'}"
    )
