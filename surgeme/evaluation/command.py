"""``surgeme evaluate``: XGBoost on frozen embeddings under every protocol, UMAP pictures, the report."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import comma_list
from surgeme.evaluation.protocols import PROTOCOLS
from surgeme.evaluation.run import BASELINES, TARGETS, UMAP_MODES, evaluate

HELP = "measure what embeddings know (gesture, skill, transfer) and write OUT/report.md, .html, results.json"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "tables", nargs="+", type=Path, metavar="EMBEDDINGS.parquet", help="embeddings tables"
    )
    parser.add_argument(
        "out", type=Path, metavar="OUT", help="folder for the report, figures and results.json"
    )
    parser.add_argument(
        "--protocols",
        type=comma_list,
        default=list(PROTOCOLS),
        help=f"comma-separated, of {','.join(PROTOCOLS)}",
    )
    parser.add_argument(
        "--targets", type=comma_list, default=list(TARGETS), help=f"comma-separated, of {','.join(TARGETS)}"
    )
    parser.add_argument(
        "--baselines",
        type=comma_list,
        default=list(BASELINES),
        help=f"comma-separated, of {','.join(BASELINES)}; empty for none. random-encoder evaluates the "
        "input tables whose checkpoint is 'untrained'; kinematics needs --store",
    )
    parser.add_argument("--store", type=Path, help="the MCAP store, for the raw-kinematics baseline")
    parser.add_argument(
        "--run", type=Path, help="a learner run folder: plots RUN/metrics.csv as a loss curve"
    )
    parser.add_argument(
        "--umap", choices=UMAP_MODES, default="learned", help="which representations get UMAP pictures"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random splits, XGBoost and UMAP")
    parser.add_argument("--trees", type=int, default=100, help="boosting rounds of each XGBoost classifier")


def run(args: argparse.Namespace) -> int:
    results = evaluate(
        args.tables,
        args.out,
        protocols=args.protocols,
        targets=args.targets,
        baselines=args.baselines,
        store=args.store,
        run=args.run,
        umap=args.umap,
        seed=args.seed,
        classifier={"n_estimators": args.trees},
    )
    ok = sum(r["status"] == "ok" for r in results["results"])
    print(f"{ok} of {len(results['results'])} results; report in {args.out / 'report.md'}")
    return 0
