"""File names, text formats and atomic writes of the JIGSAWS tree (as in docs/jigsaws.md).

Every file is written under a hidden temporary name in its final folder and renamed into place, so an
interrupted run never leaves a half-written file under a name the reader would pick up.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from surgeme.errors import SurgemeError
from surgeme.files import atomic_path, write_atomic
from surgeme.vocabulary import CAMERAS, GESTURES, SURGEONS, TASK_GESTURES, parse_trial_name

FOURCC = "DX50"
README_GESTURES: dict[str, tuple[str, ...]] = {
    **TASK_GESTURES,
    "Needle_Passing": tuple(g for g in TASK_GESTURES["Needle_Passing"] if g not in ("G9", "G10")),
}
"""Gestures each task's readme lists (the release's Needle_Passing readme omits G9 and G10)."""

Transcription = list[tuple[int, int, str]]
"""1-based inclusive (start, end, gesture) rows."""


def trial_name(task: str, surgeon: str, number: int) -> str:
    return f"{task}_{surgeon}{number:03d}"


def kinematics_path(root: Path, name: str) -> Path:
    return root / parse_trial_name(name)[0] / "kinematics" / "AllGestures" / f"{name}.txt"


def transcription_path(root: Path, name: str) -> Path:
    return root / parse_trial_name(name)[0] / "transcriptions" / f"{name}.txt"


def video_path(root: Path, name: str, camera: str) -> Path:
    return root / parse_trial_name(name)[0] / "video" / f"{name}_{CAMERAS[camera]}.avi"


def write_text(path: Path, text: str) -> None:
    write_atomic(path, text)


def write_video(path: Path, frames: Iterable[np.ndarray], size: tuple[int, int], fps: float) -> int:
    """Encode BGR frames as a DX50 AVI; returns the number of frames written."""
    count = 0
    with atomic_path(path, keep_extension=True) as temporary:
        writer = cv2.VideoWriter(str(temporary), cv2.VideoWriter_fourcc(*FOURCC), fps, size)
        if not writer.isOpened():
            raise SurgemeError(f"{path}: cannot open a {FOURCC} video writer (OpenCV without FFmpeg?)")
        try:
            for frame in frames:
                writer.write(frame)
                count += 1
        finally:
            writer.release()
    return count


def format_kinematics(table: np.ndarray) -> str:
    """76 ``%15.8f`` fields a row, no separator but the fields' own leading spaces, no header."""
    row = "%15.8f" * table.shape[1] + "\n"
    return "".join(row % tuple(values) for values in table.tolist())


def format_transcription(rows: Transcription) -> str:
    """``start end G<k> `` lines, with the release's trailing space."""
    return "".join(f"{start} {end} {gesture} \n" for start, end, gesture in rows)


def format_meta(rows: Iterable[tuple[str, str, tuple[int, ...]]]) -> str:
    """Meta lines ``name\\t\\tskill\\tGRS\\t\\ts1\\t…\\ts6`` (tab-separated, empty fields between)."""
    lines = []
    for name, skill, scores in rows:
        lines.append("\t".join([name, "", skill, str(sum(scores)), "", *map(str, scores)]) + "\n")
    return "".join(lines)


def readme_text(task: str) -> str:
    title = task.replace("_", " ")
    gestures = "\n".join(f"{g}\t{GESTURES[g]}" for g in README_GESTURES[task])
    return (
        f"{title} (synthetic, written by surgeme synth)\n\n"
        "Files: video/<trial>_capture1.avi and _capture2.avi (left and right endoscope cameras, 30 fps),\n"
        "kinematics/AllGestures/<trial>.txt (76 columns: MTML, MTMR, PSML, PSMR; position, rotation,\n"
        "linear and rotational velocity, gripper angle), transcriptions/<trial>.txt (start end gesture),\n"
        f"meta_file_{task}.txt (skill, GRS total and its six elements).\n\n"
        f"Gestures:\n{gestures}\n"
    )


_SETUP_KINDS = ("GestureClassification", "GestureRecognition", "SkillDetection")
_PROTOCOLS = ("UserOut", "SuperTrialOut", "OneTrialOut")


def _fold_of(protocol: str, name: str, names: list[str]) -> int:
    _, surgeon, number = parse_trial_name(name)
    if protocol == "UserOut":
        return SURGEONS.index(surgeon) + 1
    if protocol == "SuperTrialOut":
        return number
    return names.index(name) + 1


def _setup_lines(kind: str, name: str, rows: Transcription) -> list[str]:
    if kind == "GestureClassification":
        return [f"{name}_{start:06d}_{end:06d}.txt   {gesture}\n" for start, end, gesture in rows]
    return [f"{name}_{rows[0][0]:06d}_{rows[-1][1]:06d}.txt   {name}.txt\n"]


def write_experimental_setup(root: Path, task: str, transcriptions: dict[str, Transcription]) -> None:
    """Standard cross-validation splits of the usable trials, one iteration (``itr_1``) per fold.

    UserOut fold k tests surgeon SURGEONS[k-1] (B is 1_Out), SuperTrialOut fold k tests trial number k,
    OneTrialOut fold k the k-th trial by name. Balanced and unBalanced hold the same splits. The task's
    old Experimental_setup folder is replaced, so no fold of an earlier run survives.
    """
    base = root / "Experimental_setup" / task
    shutil.rmtree(base, ignore_errors=True)
    names = sorted(transcriptions)
    for protocol in _PROTOCOLS:
        folds = sorted({_fold_of(protocol, name, names) for name in names})
        for kind in _SETUP_KINDS:
            lines = {name: _setup_lines(kind, name, transcriptions[name]) for name in names}
            for fold in folds:
                test = [line for n in names if _fold_of(protocol, n, names) == fold for line in lines[n]]
                train = [line for n in names if _fold_of(protocol, n, names) != fold for line in lines[n]]
                for balance in ("Balanced", "unBalanced"):
                    folder = base / balance / kind / protocol / f"{fold}_Out" / "itr_1"
                    write_text(folder / "Train.txt", "".join(train))
                    write_text(folder / "Test.txt", "".join(test))
