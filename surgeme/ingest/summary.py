"""`surgeme summary ROOT`: what the reader finds in a JIGSAWS tree, which trials it must skip, and what
ingesting it with the given settings will take (``surgeme.ingest.estimate``)."""

from __future__ import annotations

import argparse
from collections import Counter

from surgeme.ingest.command import FLAGS
from surgeme.ingest.jigsaws import JigsawsTree, discover
from surgeme.ingest.settings import IngestSettings
from surgeme.options import add_flags, settings_from_args
from surgeme.vocabulary import SKILLS

HELP = (
    "summarise a JIGSAWS tree: usable trials per task, skill and surgeon, skipped trials with reasons, "
    "and what ingesting it will take"
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("root", help="JIGSAWS root folder (the one holding Suturing/, Knot_Tying/, ...)")
    add_flags(parser, IngestSettings, only=FLAGS)
    parser.add_argument(
        "--no-estimate",
        dest="estimate",
        action="store_false",
        help="do not time ingest's first frames to estimate its disk and time",
    )


def describe(tree: JigsawsTree) -> str:
    """A human-readable summary of a discovered tree."""
    lines = [f"JIGSAWS tree {tree.root}"]
    for task in tree.tasks():
        trials = [t for t in tree.trials if t.task == task]
        skills = Counter(t.skill for t in trials)
        frames = sum(t.n_kinematics_rows for t in trials)
        segments = sum(len(t.segments) for t in trials)
        cameras = sum(len(t.videos) for t in trials)
        folds = "Experimental_setup" if task in tree.folds else "from trial names"
        surgeons = "".join(sorted({t.surgeon for t in trials}))
        lines.append(
            f"  {task}: {len(trials)} usable trials, surgeons {surgeons}, "
            f"skill {' '.join(f'{s}={skills.get(s, 0)}' for s in SKILLS)}, {frames} kinematics frames, "
            f"{segments} gesture segments, {cameras} videos, folds {folds}"
        )
    if tree.skipped:
        lines.append(f"  skipped {len(tree.skipped)} trial(s):")
        lines.extend(f"    {line}" for line in tree.skip_lines())
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from surgeme.ingest.estimate import estimate_ingest
    from surgeme.ingest.pipeline import trial_folds

    settings = settings_from_args(IngestSettings, args)
    settings.check()
    tree = discover(args.root, settings.tasks)
    print(describe(tree))
    if args.estimate and tree.trials:
        folds = {trial.name: trial_folds(tree, trial) for trial in tree.trials}
        estimate = estimate_ingest(tree.trials, settings, folds)
        said = estimate.describe() if estimate else "no estimate (none of the first trials could be read)"
        print(f"  ingest at these settings: {said}")
    return 0
