"""``surgeme evaluate TABLES... OUT``: the command line of ``surgeme.evaluation.run.evaluate``."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import comma_list
from surgeme.evaluation.settings import (
    BASELINES,
    KINEMATICS_FEATURES,
    PROTOCOLS,
    TARGETS,
    UMAP_MODES,
    EvaluateSettings,
)

HELP = "measure what embeddings know (gesture, skill, transfer) and write OUT/report.html, .md, results.json"


def configure(parser: argparse.ArgumentParser) -> None:
    defaults = EvaluateSettings()
    parser.add_argument(
        "tables", nargs="+", type=Path, metavar="EMBEDDINGS.parquet", help="embeddings tables"
    )
    parser.add_argument(
        "out", type=Path, metavar="OUT", help="folder for the report, figures and results.json"
    )
    parser.add_argument(
        "--protocols", type=comma_list, default=",".join(defaults.protocols), help=f"of {','.join(PROTOCOLS)}"
    )
    parser.add_argument(
        "--targets", type=comma_list, default=",".join(defaults.targets), help=f"of {','.join(TARGETS)}"
    )
    parser.add_argument(
        "--baselines",
        type=comma_list,
        default=",".join(defaults.baselines),
        help=f"of {','.join(BASELINES)}, or '' for none: random-encoder evaluates the input tables whose "
        "checkpoint is 'untrained'; kinematics needs --store",
    )
    parser.add_argument(
        "--store", type=Path, default=None, help="the tables' store, for the kinematics baseline"
    )
    parser.add_argument(
        "--kinematics-features",
        choices=KINEMATICS_FEATURES,
        default=defaults.kinematics_features,
        help="kinematics baseline per window: 380 summary statistics, or the 1,900 raw values",
    )
    parser.add_argument(
        "--run", type=Path, default=None, help="a run folder: its loss curve goes in the report"
    )
    parser.add_argument(
        "--umap", choices=UMAP_MODES, default=defaults.umap, help="which representations get UMAP pictures"
    )
    parser.add_argument(
        "--seed", type=int, default=defaults.seed, help="seed of the splits, XGBoost and UMAP"
    )
    parser.add_argument(
        "--trees", type=int, default=defaults.trees, help="boosting rounds of each classifier"
    )
    parser.add_argument("--splits", type=int, default=defaults.n_splits, help="random 75/25 splits")
    parser.add_argument("--jobs", type=int, default=defaults.jobs, help="processes fitting folds in parallel")
    parser.add_argument(
        "--segmentation",
        type=Path,
        nargs="+",
        default=[],
        metavar="SEGMENT_OUT",
        help="surgeme segment output folders to show in the report",
    )
    parser.add_argument(
        "--allow-mixed-stores",
        action="store_true",
        help="evaluate tables of different stores together (every row names its store)",
    )


def run(args: argparse.Namespace) -> int:
    from surgeme.evaluation.run import evaluate

    settings = EvaluateSettings(
        protocols=tuple(args.protocols),
        targets=tuple(args.targets),
        baselines=tuple(args.baselines),
        umap=args.umap,
        seed=args.seed,
        trees=args.trees,
        n_splits=args.splits,
        kinematics_features=args.kinematics_features,
        jobs=args.jobs,
        allow_mixed_stores=args.allow_mixed_stores,
    )
    results = evaluate(
        args.tables,
        args.out,
        settings,
        store=args.store,
        run=args.run,
        segmentation=args.segmentation,
        progress=not args.quiet,
    )
    ok = sum(r["status"] == "ok" for r in results["results"])
    print(f"evaluate: {ok} of {len(results['results'])} results; report at {args.out / 'report.html'}")
    return 0
