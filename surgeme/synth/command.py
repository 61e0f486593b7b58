"""``surgeme synth OUT``: write a synthetic JIGSAWS tree (see surgeme.synth.build for what it contains)."""

from __future__ import annotations

import argparse
from pathlib import Path

from surgeme.arguments import comma_list, parse_size
from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import SURGEONS, TASKS
from surgeme.synth.build import QUIRK_MIN_TRIALS, generate
from surgeme.synth.motion import Knobs

HELP = "write a synthetic JIGSAWS tree (kinematics from a gesture grammar, rendered stereo video)"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "out", type=Path, metavar="OUT", help="folder to write (created; empty or an earlier synth)"
    )
    parser.add_argument(
        "--tasks", type=comma_list, default=list(TASKS), help="comma-separated (default: all three)"
    )
    parser.add_argument(
        "--surgeons", type=comma_list, default=list(SURGEONS), help="comma-separated (default: B..I)"
    )
    parser.add_argument(
        "--trials", type=int, default=5, help="trials per surgeon, numbered 001.. (default: 5)"
    )
    parser.add_argument(
        "--seconds", type=float, default=60.0, help="nominal trial length; novices take longer (default: 60)"
    )
    parser.add_argument("--size", default="640x480", help="video WIDTHxHEIGHT (default: 640x480)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default: 1)")
    parser.add_argument(
        "--quirks",
        choices=("auto", "on", "off"),
        default="auto",
        help=f"missing, unannotated, empty, half-size and short-video trials; auto: on when a task has "
        f"at least {QUIRK_MIN_TRIALS} trials (default: auto)",
    )
    parser.add_argument(
        "--style", type=float, default=1.0, help="scale of per-surgeon differences (default: 1)"
    )
    parser.add_argument("--jitter", type=float, default=1.0, help="scale of per-gesture noise (default: 1)")


def run(args: argparse.Namespace) -> int:
    if args.style < 0 or args.jitter < 0:
        raise SurgemeError("--style and --jitter must not be negative")
    quirks = {"auto": None, "on": True, "off": False}[args.quirks]
    report = generate(
        args.out,
        tasks=args.tasks,
        surgeons=args.surgeons,
        trials=args.trials,
        seconds=args.seconds,
        size=parse_size(args.size),
        seed=args.seed,
        workers=args.workers,
        quirks=quirks,
        knobs=Knobs(style=args.style, jitter=args.jitter),
    )
    skipped = len(report.unannotated) + len(report.empty)
    print(
        f"wrote {len(report.usable)} usable trials to {report.root} "
        f"({skipped} deliberately unusable, {len(report.missing)} left out)"
    )
    return 0
