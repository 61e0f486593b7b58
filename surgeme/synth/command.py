"""``surgeme synth OUT``: the command line of ``surgeme.synth.generate``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from surgeme.options import add_flags, settings_from_args
from surgeme.synth.settings import SynthSettings

if TYPE_CHECKING:
    from surgeme.synth.build import SynthReport

HELP = "write a synthetic JIGSAWS tree (kinematics from a gesture grammar, rendered stereo video)"
DESCRIPTION = (
    "Write a synthetic JIGSAWS tree with the release's layout, formats and quirks: kinematics from a "
    "gesture grammar with surgeon styles and skill effects, stereo video rendered through a nominal "
    "endoscope, transcriptions, meta files and Experimental_setup. Deterministic per seed."
)
FLAGS = (
    *("tasks", "surgeons", "trials", "seconds", "size", "seed", "workers", "quirks"),
    *("knobs.style", "knobs.jitter", "knobs.technique", "knobs.placement"),
)
"""The settings' flags in the order ``--help`` lists them."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "out", type=Path, metavar="OUT", help="folder to write (created; empty or an earlier synth)"
    )
    add_flags(parser, SynthSettings, only=FLAGS)


def run(args: argparse.Namespace) -> int:
    from surgeme.synth.build import generate

    report = generate(args.out, settings_from_args(SynthSettings, args), progress=not args.quiet)
    print(summary(report))
    return 0


def summary(report: SynthReport) -> str:
    """The line ``surgeme synth`` (and ``surgeme demo``) prints when the tree is written."""
    skipped = len(report.unannotated) + len(report.empty)
    return (
        f"wrote {len(report.usable)} usable trials to {report.root} "
        f"({skipped} deliberately unusable, {len(report.missing)} left out)"
    )
