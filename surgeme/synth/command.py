"""``surgeme synth OUT``: the command line of ``surgeme.synth.generate``."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from surgeme.arguments import comma_list, format_size, size_type
from surgeme.synth.settings import QUIRK_MIN_TRIALS, Knobs, SynthSettings

HELP = "write a synthetic JIGSAWS tree (kinematics from a gesture grammar, rendered stereo video)"
DESCRIPTION = (
    "Write a synthetic JIGSAWS tree with the release's layout, formats and quirks: kinematics from a "
    "gesture grammar with surgeon styles and skill effects, stereo video rendered through a nominal "
    "endoscope, transcriptions, meta files and Experimental_setup. Deterministic per seed."
)
QUIRKS = {"auto": None, "on": True, "off": False}


def configure(parser: argparse.ArgumentParser) -> None:
    defaults = SynthSettings()
    parser.add_argument(
        "out", type=Path, metavar="OUT", help="folder to write (created; empty or an earlier synth)"
    )
    parser.add_argument(
        "--tasks", type=comma_list, default=",".join(defaults.tasks), help="comma-separated tasks"
    )
    parser.add_argument(
        "--surgeons", type=comma_list, default=",".join(defaults.surgeons), help="comma-separated surgeons"
    )
    parser.add_argument(
        "--trials", type=int, default=defaults.trials, help="trials per surgeon, numbered 001.."
    )
    parser.add_argument(
        "--seconds",
        type=float,
        default=defaults.seconds,
        help="an expert's Suturing trial length in seconds; other tasks and skills scale as on the "
        "release (an expert's Knot_Tying trial is half as long; no trial is shorter than about 10 s)",
    )
    parser.add_argument(
        "--size", type=size_type, default=format_size(defaults.size), help="video WIDTHxHEIGHT"
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="the seed of everything drawn")
    parser.add_argument("--workers", type=int, default=defaults.workers, help="parallel processes")
    parser.add_argument(
        "--quirks",
        choices=list(QUIRKS),
        default="auto",
        help=f"missing, unannotated, empty, half-size and short-video trials; auto: on when a task has "
        f"at least {QUIRK_MIN_TRIALS} trials",
    )
    knobs = Knobs()
    parser.add_argument(
        "--style", type=float, default=knobs.style, help="scale of per-surgeon differences (1: calibrated)"
    )
    parser.add_argument(
        "--jitter", type=float, default=knobs.jitter, help="scale of per-gesture noise (1: calibrated)"
    )
    parser.add_argument(
        "--technique",
        type=float,
        default=knobs.technique,
        help="scale of each surgeon's own way of doing every gesture (1: 12 mm and 0.7 rad; off by default)",
    )
    parser.add_argument(
        "--placement",
        type=float,
        default=knobs.placement,
        help="scale of where the endoscope was set up for each surgeon (1: 15 degrees, 10%% nearer or "
        "farther, 1 cm; off by default, so every trial is filmed from the nominal camera)",
    )


def run(args: argparse.Namespace) -> int:
    from surgeme.synth.build import generate

    settings = SynthSettings(
        tasks=tuple(args.tasks),
        surgeons=tuple(args.surgeons),
        trials=args.trials,
        seconds=args.seconds,
        size=args.size,
        seed=args.seed,
        quirks=QUIRKS[args.quirks],
        knobs=replace(
            Knobs(), style=args.style, jitter=args.jitter, technique=args.technique, placement=args.placement
        ),
        workers=args.workers,
    )
    report = generate(args.out, settings, progress=not args.quiet)
    skipped = len(report.unannotated) + len(report.empty)
    print(
        f"wrote {len(report.usable)} usable trials to {report.root} "
        f"({skipped} deliberately unusable, {len(report.missing)} left out)"
    )
    return 0
