"""``surgeme segment STORE [EMBEDDINGS.parquet] OUT``: the command line of ``surgeme.segmentation.run``."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import comma_list
from surgeme.segmentation.settings import FEATURES, MODELS, PROTOCOLS, SegmentSettings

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
    defaults = SegmentSettings()
    parser.add_argument("store", type=Path, help="the store the table was embedded from")
    parser.add_argument(
        "table",
        type=Path,
        nargs="?",
        metavar="EMBEDDINGS.parquet",
        help="a sliding-window embeddings table (not needed with --features kinematics)",
    )
    parser.add_argument("out", type=Path, metavar="OUT", help="folder for the report, predictions and models")
    parser.add_argument(
        "--features", type=comma_list, default=",".join(defaults.features), help=f"of {','.join(FEATURES)}"
    )
    parser.add_argument(
        "--protocols", type=comma_list, default=",".join(defaults.protocols), help=f"of {','.join(PROTOCOLS)}"
    )
    parser.add_argument(
        "--models",
        type=comma_list,
        default=",".join(defaults.models),
        help=f"of {','.join(MODELS)}: causal sees only the past (what surgeme recognise runs)",
    )
    parser.add_argument(
        "--hop", type=int, default=defaults.hop, help="the hop the table must have (default: the table's own)"
    )
    parser.add_argument("--stages", type=int, default=defaults.stages, help="MS-TCN stages")
    parser.add_argument("--layers", type=int, default=defaults.layers, help="dilated layers per stage")
    parser.add_argument("--channels", type=int, default=defaults.channels, help="channels of every layer")
    parser.add_argument("--dropout", type=float, default=defaults.dropout)
    parser.add_argument("--epochs", type=int, default=defaults.epochs)
    parser.add_argument("--lr", type=float, default=defaults.lr, help="Adam learning rate")
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size, help="trials per step")
    parser.add_argument(
        "--smoothing", type=float, default=defaults.smoothing, help="weight of the smoothing loss (lambda)"
    )
    parser.add_argument("--tau", type=float, default=defaults.tau, help="truncation of the smoothing loss")
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument(
        "--jobs", type=int, default=defaults.jobs, help="processes training folds in parallel"
    )


def run(args: argparse.Namespace) -> int:
    from surgeme.segmentation.run import segment

    settings = SegmentSettings(
        features=tuple(args.features),
        protocols=tuple(args.protocols),
        models=tuple(args.models),
        hop=args.hop,
        stages=args.stages,
        layers=args.layers,
        channels=args.channels,
        dropout=args.dropout,
        epochs=args.epochs,
        lr=args.lr,
        batch_size=args.batch_size,
        smoothing=args.smoothing,
        tau=args.tau,
        seed=args.seed,
        jobs=args.jobs,
    )
    results = segment(args.store, args.table, args.out, settings, progress=not args.quiet)
    best = max(results["results"], key=lambda r: r["metrics"]["accuracy"]["mean"])
    what = ", ".join(best[k] for k in ("task", "features", "protocol", "model"))
    accuracy = best["metrics"]["accuracy"]["mean"]
    print(
        f"segment: {len(results['results'])} results; best frame accuracy {accuracy:.1f} ({what}); "
        f"report at {args.out / 'segmentation.html'}"
    )
    return 0
