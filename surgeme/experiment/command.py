"""``surgeme experiment PLAN.toml OUT``: the command line of ``surgeme.experiment.run.run_plan``."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.disk import add_ignore_flag

HELP = "train, embed and evaluate several recipes from a TOML plan, and rank them by LOUO gesture accuracy"
DESCRIPTION = (
    "Compare training recipes on one store: PLAN.toml names the store, its tasks and [[recipe]] tables of "
    "`surgeme train` settings (by option name). Every recipe is trained (resumable; finished work is "
    "reused), embedded on every task beside its untrained twin, and all are evaluated in one run; "
    "OUT/report.html ranks them by leave-one-user-out gesture accuracy beside the untrained and raw "
    "kinematics baselines, with what each cost. experiments/recipes.toml is a plan to start from."
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("plan", type=Path, help="the plan (TOML)")
    parser.add_argument("out", type=Path, help="folder for runs, tables, the evaluation and the report")
    add_ignore_flag(parser)


def run(args: argparse.Namespace) -> int:
    from surgeme.experiment.run import run_plan

    everything = run_plan(
        args.plan, args.out, progress=not args.quiet, ignore_free_space=args.ignore_free_space
    )
    best = everything["ranking"][0]
    print(
        f"experiment: {len(everything['ranking'])} rows; best LOUO gesture accuracy "
        f"{best['louo_mean']:.3f} ({best['recipe']}); report at {args.out / 'report.html'}"
    )
    return 0
