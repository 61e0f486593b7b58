"""``surgeme evaluate TABLES... OUT``: the command line of ``surgeme.evaluation.run.evaluate``."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import CommaLists, comma_list
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.options import add_flags, settings_from_args

HELP = "measure what embeddings know (gesture, skill, transfer) and write OUT/report.html, .md, results.json"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "tables", nargs="+", type=Path, metavar="EMBEDDINGS.parquet", help="embeddings tables"
    )
    parser.add_argument(
        "out", type=Path, metavar="OUT", help="folder for the report, figures and results.json"
    )
    add_flags(parser, EvaluateSettings, only=("protocols", "targets", "baselines"))
    parser.add_argument(
        "--store", type=Path, default=None, help="the tables' store, for the kinematics baseline"
    )
    add_flags(parser, EvaluateSettings, only=("kinematics_features",))
    parser.add_argument(
        "--run", type=Path, default=None, help="a run folder: its loss curve goes in the report"
    )
    add_flags(parser, EvaluateSettings, only=("umap", "seed", "trees", "n_splits", "jobs"))
    parser.add_argument(
        "--segmentation",
        action=CommaLists,
        type=comma_list,
        nargs="+",
        default=[],
        metavar="SEGMENT_OUT",
        help="surgeme segment output folders to show in the report, comma-separated (or repeat the flag)",
    )
    add_flags(parser, EvaluateSettings, only=("allow_mixed_stores",))


def run(args: argparse.Namespace) -> int:
    from surgeme.evaluation.run import evaluate

    settings = settings_from_args(EvaluateSettings, args)
    results = evaluate(
        args.tables,
        args.out,
        settings,
        store=args.store,
        run=args.run,
        segmentation=[Path(folder) for folder in args.segmentation],
        progress=not args.quiet,
    )
    print(summary(results, args.out))
    return 0


def summary(results: dict, out: Path) -> str:
    """The line ``surgeme evaluate`` (and ``surgeme demo``) prints when the report is written."""
    ok = sum(r["status"] == "ok" for r in results["results"])
    return f"evaluate: {ok} of {len(results['results'])} results; report at {out / 'report.html'}"
