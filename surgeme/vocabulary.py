"""The JIGSAWS vocabulary: tasks, surgeons, skills, gestures, kinematics columns, cameras, trial names, folds.

The bottom floor of the package: it imports nothing of surgeme, and every stage (synth, ingest, store,
learners, evaluation) takes these names from here, so that no stage needs another stage's code to know
what a JIGSAWS trial is. The definitions follow the release (see docs/jigsaws.md).
"""

from __future__ import annotations

import re

TASKS: tuple[str, ...] = ("Knot_Tying", "Needle_Passing", "Suturing")
TASK_SHORT: dict[str, str] = {"Knot_Tying": "KT", "Needle_Passing": "NP", "Suturing": "SU"}
SURGEONS: tuple[str, ...] = tuple("BCDEFGHI")
SKILLS: tuple[str, ...] = ("N", "I", "E")
"""Self-reported expertise: novice, intermediate, expert (one level per surgeon in the release)."""
FPS = 30.0
"""The release's video and kinematics rate."""

GESTURES: dict[str, str] = {
    "G1": "reaching for needle with right hand",
    "G2": "positioning needle",
    "G3": "pushing needle through tissue",
    "G4": "transferring needle from left to right",
    "G5": "moving to center with needle in grip",
    "G6": "pulling suture with left hand",
    "G7": "pulling suture with right hand",
    "G8": "orienting needle",
    "G9": "using right hand to help tighten suture",
    "G10": "loosening more suture",
    "G11": "dropping suture at end and moving to end points",
    "G12": "reaching for needle with left hand",
    "G13": "making C loop around right hand",
    "G14": "reaching for suture with right hand",
    "G15": "pulling suture with both hands",
}
TASK_GESTURES: dict[str, tuple[str, ...]] = {
    "Suturing": ("G1", "G2", "G3", "G4", "G5", "G6", "G8", "G9", "G10", "G11"),
    "Knot_Tying": ("G1", "G11", "G12", "G13", "G14", "G15"),
    "Needle_Passing": ("G1", "G2", "G3", "G4", "G5", "G6", "G8", "G9", "G10", "G11"),
}
UNLABELLED = ""
"""The gesture label of frames outside every annotated segment."""

MANIPULATORS: tuple[str, ...] = ("mtml", "mtmr", "psml", "psmr")
"""Master left, master right, patient-side left, patient-side right: 19 columns each, in this order."""
MANIPULATOR_FIELDS: tuple[str, ...] = (
    "x", "y", "z",
    "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33",
    "vx", "vy", "vz",
    "wx", "wy", "wz",
    "gripper",
)  # fmt: skip
KINEMATICS_COLUMNS: tuple[str, ...] = tuple(f"{m}_{f}" for m in MANIPULATORS for f in MANIPULATOR_FIELDS)
N_KINEMATICS = len(KINEMATICS_COLUMNS)
MOTION_COLUMNS: tuple[int, ...] = tuple(
    KINEMATICS_COLUMNS.index(f"{m}_{f}")
    for m in ("psml", "psmr")
    for f in ("vx", "vy", "vz", "wx", "wy", "wz", "gripper")
)
"""The 14 patient-side velocity and gripper columns: what optical flow can see in any session (absolute
poses differ between sessions)."""

GRS_ELEMENTS: tuple[str, ...] = (
    "respect_for_tissue",
    "suture_needle_handling",
    "time_and_motion",
    "flow_of_operation",
    "overall_performance",
    "quality_of_final_product",
)
"""The six elements of the modified global rating score, each scored 1..5, in the meta file's order."""

CAMERAS: dict[str, str] = {"left": "capture1", "right": "capture2"}
"""Camera name used by surgeme -> suffix of the JIGSAWS video file."""
CAMERA_CHOICES: dict[str, tuple[str, ...]] = {"left": ("left",), "both": ("left", "right")}
"""A ``--cameras`` value -> the cameras it stands for, in channel order."""

PROTOCOLS: tuple[str, ...] = ("random", "louo", "loso")
"""How trials are split for testing (``surgeme.protocols``): the paper's random 75/25 splits of windows,
and the release's leave-one-user-out and leave-one-super-trial-out folds."""
PROTOCOL_NAMES: dict[str, str] = {
    "random": "random 75/25 splits",
    "louo": "leave one user out",
    "loso": "leave one super trial out",
}

TRIAL_NAME = re.compile(r"^(?P<task>[A-Za-z_]+)_(?P<surgeon>[A-Z])(?P<number>[0-9]{3})$")


def parse_trial_name(name: str) -> tuple[str, str, int]:
    """``Suturing_B001`` -> ("Suturing", "B", 1); raises ValueError for anything else."""
    match = TRIAL_NAME.match(name)
    if match is None or match["task"] not in TASKS:
        raise ValueError(f"not a JIGSAWS trial name: {name!r}")
    return match["task"], match["surgeon"], int(match["number"])


def folds_from_names(names: list[str]) -> dict[str, dict[str, str]]:
    """protocol ("louo", "loso") -> trial name -> fold, from trial names alone (no Experimental_setup).

    Leave one user out tests each surgeon in turn; leave one super trial out each trial number.
    """
    folds: dict[str, dict[str, str]] = {"louo": {}, "loso": {}}
    for name in names:
        _, surgeon, number = parse_trial_name(name)
        folds["louo"][name] = surgeon
        folds["loso"][name] = f"{number}"
    return folds
