"""`surgeme summary ROOT`: what the reader finds in a JIGSAWS tree, and which trials it must skip."""

from __future__ import annotations

import argparse
from collections import Counter

from surgeme.arguments import add_tasks, task_list
from surgeme.ingest.jigsaws import JigsawsTree, discover
from surgeme.vocabulary import SKILLS

HELP = "summarise a JIGSAWS tree: usable trials per task, skill and surgeon, and skipped trials with reasons"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("root", help="JIGSAWS root folder (the one holding Suturing/, Knot_Tying/, ...)")
    add_tasks(parser, "to summarise")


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
    print(describe(discover(args.root, task_list(args.tasks))))
    return 0
