"""Reader for the JIGSAWS release exactly as it lies on disk.

docs/jigsaws.md describes the layout, file formats and quirks it accepts (from "Layout" to "Quirks and
how surgeme handles them"). ``discover(root)`` finds every trial of every task, parses and checks its
files, and sorts the trials into those an experiment can use and those it cannot (with the reason).
Parsers raise ``JigsawsFormatError`` naming the file, the line and what is wrong.

Frame indices in this module's records are 0-based and inclusive: the transcription line ``80 219 G1``
becomes ``Segment("G1", 79, 218)``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from surgeme.errors import SurgemeError
from surgeme.numbers import ascii_digits
from surgeme.vocabulary import (
    CAMERAS,
    GRS_ELEMENTS,
    N_KINEMATICS,
    SKILLS,
    TASKS,
    parse_trial_name,
)

_SEGMENT_FILE = re.compile(r"^(?P<trial>.+_[A-Z][0-9]{3})_[0-9]{6}_[0-9]{6}\.txt$")
KINEMATICS_BOUND = 1e6
"""No kinematics value of the release comes near this (positions in metres, rotation matrix entries,
velocities in m/s and rad/s, gripper angles in radians): a value beyond it is a corrupt file, not motion,
and would overflow the store's statistics."""
_GESTURE = re.compile(r"^G([1-9]|1[0-5])$")
_MAX_DIGITS = 9
"""Most digits of a frame number or score: any such number fits the store's int32 columns (and ``int``
raises ValueError past 4300 digits)."""


class JigsawsFormatError(SurgemeError):
    """A JIGSAWS file that does not follow the release's format."""

    def __init__(self, path: Path | str, message: str, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path = Path(path)
        self.line = line
        self.reason = message


@dataclass(frozen=True)
class Segment:
    """One gesture segment, 0-based inclusive frame indices."""

    gesture: str
    start: int
    end: int

    @property
    def n_frames(self) -> int:
        return self.end - self.start + 1


@dataclass(frozen=True)
class MetaRow:
    """One trial's row of ``meta_file_<Task>.txt``: self-reported skill and the GRS scores."""

    trial: str
    skill: str
    grs_total: int
    grs_scores: tuple[int, ...]


@dataclass(frozen=True)
class Trial:
    """A usable trial: every file it needs is present and parses."""

    task: str
    name: str
    surgeon: str
    number: int
    kinematics: Path
    transcription: Path
    videos: dict[str, Path]
    meta: MetaRow
    n_kinematics_rows: int
    segments: tuple[Segment, ...]

    @property
    def skill(self) -> str:
        return self.meta.skill


@dataclass(frozen=True)
class Skipped:
    """A trial the reader found but cannot use, and why.

    ``quirk`` marks the release's own known gaps (an unannotated trial, the one empty kinematics file):
    reported, but not a fault of the user's copy.
    """

    task: str
    name: str
    reason: str
    quirk: bool = False


@dataclass
class JigsawsTree:
    """What ``discover`` found under a JIGSAWS root."""

    root: Path
    trials: list[Trial] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)
    folds: dict[str, dict[str, dict[str, str]]] = field(default_factory=dict)
    """task -> protocol ("louo", "loso") -> trial name -> fold name, from Experimental_setup."""
    tasks_read: list[str] = field(default_factory=list)
    """The task folders ``discover`` read (those asked for, or every one present)."""

    def tasks(self) -> list[str]:
        return sorted({t.task for t in self.trials})

    def skip_lines(self, quirks: bool | None = None) -> list[str]:
        """One line per skipped trial (``name: reason``), or one per reason shared by several trials
        (a missing meta file is one line, not one per trial); ``quirks`` selects quirks or faults only."""
        chosen = [s for s in self.skipped if quirks is None or s.quirk == quirks]
        by_reason: dict[str, list[str]] = {}
        for skipped in chosen:
            by_reason.setdefault(skipped.reason, []).append(skipped.name)
        lines = []
        for reason, names in by_reason.items():
            if len(names) == 1:
                lines.append(f"{names[0]}: {reason}")
            else:
                lines.append(f"{len(names)} trials ({names[0]} .. {names[-1]}): {reason}")
        return lines


def read_kinematics(path: Path | str) -> np.ndarray:
    """Parse a kinematics file into a float64 array of shape (frames, 76)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise JigsawsFormatError(path, f"cannot read kinematics: {error}") from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise JigsawsFormatError(path, "empty kinematics file (no rows)")
    if not text.isascii() or "_" in text:
        _raise_first_bad_value(path, lines)
    tokens: list[str] = []
    for number, line in enumerate(lines, start=1):
        parts = line.split()
        if len(parts) != N_KINEMATICS:
            raise JigsawsFormatError(path, f"expected {N_KINEMATICS} columns, found {len(parts)}", number)
        tokens.extend(parts)
    try:
        values = np.array(tokens, dtype=np.float64).reshape(len(lines), N_KINEMATICS)
    except ValueError:
        _raise_first_bad_value(path, lines)
        raise
    if not np.isfinite(values).all():
        row = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise JigsawsFormatError(path, "non-finite value (nan or inf)", row + 1)
    if (np.abs(values) > KINEMATICS_BOUND).any():
        row, column = (int(i) for i in np.argwhere(np.abs(values) > KINEMATICS_BOUND)[0])
        raise JigsawsFormatError(
            path,
            f"value {values[row, column]:g} in column {column + 1} is beyond any physical kinematics "
            f"(|x| > {KINEMATICS_BOUND:g})",
            row + 1,
        )
    return values


def _raise_first_bad_value(path: Path, lines: list[str]) -> None:
    for number, line in enumerate(lines, start=1):
        for column, token in enumerate(line.split(), start=1):
            if not _number(token):
                raise JigsawsFormatError(path, f"non-numeric value {token!r} in column {column}", number)


def _number(token: str) -> bool:
    """Whether ``token`` is a number written in ASCII (``float`` also reads ``١٢`` and ``1_0``)."""
    if not token.isascii() or "_" in token:
        return False
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_transcription(path: Path | str, n_frames: int | None = None) -> tuple[Segment, ...]:
    """Parse ``start end G<k>`` lines (1-based inclusive) into 0-based segments, checking their order.

    With ``n_frames``, a segment that ends beyond the last frame is an error.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise JigsawsFormatError(path, f"cannot read transcription: {error}") from None
    segments: list[Segment] = []
    for number, line in enumerate(lines, start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3:
            raise JigsawsFormatError(path, f"expected 'start end G<k>', found {line.strip()!r}", number)
        start_text, end_text, gesture = parts
        if not (ascii_digits(start_text) and ascii_digits(end_text)):
            raise JigsawsFormatError(path, f"frame numbers must be integers: {line.strip()!r}", number)
        if not _GESTURE.match(gesture):
            raise JigsawsFormatError(path, f"unknown gesture {gesture!r} (expected G1..G15)", number)
        if max(len(start_text), len(end_text)) > _MAX_DIGITS:
            raise JigsawsFormatError(path, f"frame number of more than {_MAX_DIGITS} digits", number)
        start, end = int(start_text), int(end_text)
        if start < 1 or end < start:
            raise JigsawsFormatError(path, f"segment {start}-{end} is empty or starts before frame 1", number)
        if segments and start <= segments[-1].end + 1:
            raise JigsawsFormatError(
                path, f"segment {start}-{end} overlaps or precedes the one before it", number
            )
        if n_frames is not None and end > n_frames:
            raise JigsawsFormatError(
                path, f"segment {start}-{end} goes beyond the last frame ({n_frames})", number
            )
        segments.append(Segment(gesture, start - 1, end - 1))
    if not segments:
        raise JigsawsFormatError(path, "transcription has no segments")
    return tuple(segments)


def read_meta(path: Path | str) -> dict[str, MetaRow]:
    """Parse ``meta_file_<Task>.txt`` (tab-separated with empty fields) into rows by trial name."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise JigsawsFormatError(path, f"cannot read meta file: {error}") from None
    rows: dict[str, MetaRow] = {}
    for number, line in enumerate(lines, start=1):
        fields = [f.strip() for f in line.split("\t") if f.strip()]
        if not fields:
            continue
        if len(fields) != 3 + len(GRS_ELEMENTS):
            raise JigsawsFormatError(
                path, f"expected trial, skill, GRS and 6 scores, found {len(fields)} fields", number
            )
        name, skill, *scores = fields
        if name in rows:
            raise JigsawsFormatError(path, f"a second row for {name} (a trial has one row)", number)
        if skill not in SKILLS:
            raise JigsawsFormatError(path, f"skill must be one of N, I, E, found {skill!r}", number)
        if not all(ascii_digits(s) for s in scores):
            raise JigsawsFormatError(path, "GRS scores must be integers", number)
        if max(len(s) for s in scores) > _MAX_DIGITS:
            raise JigsawsFormatError(path, f"GRS score of more than {_MAX_DIGITS} digits", number)
        total, *elements = (int(s) for s in scores)
        rows[name] = MetaRow(name, skill, total, tuple(elements))
    return rows


def read_folds(root: Path | str, task: str) -> dict[str, dict[str, str]]:
    """Leave-one-user-out and leave-one-supertrial-out folds of a task from ``Experimental_setup``.

    Returns protocol ("louo", "loso") -> trial name -> the fold in which that trial is tested, or an
    empty dict when the tree has no Experimental_setup for the task.
    """
    base = Path(root) / "Experimental_setup" / task
    for balance in ("Balanced", "unBalanced"):
        setup = base / balance / "GestureClassification"
        if setup.is_dir():
            break
    else:
        return {}
    folds: dict[str, dict[str, str]] = {}
    for protocol, folder in (("louo", "UserOut"), ("loso", "SuperTrialOut")):
        assignment: dict[str, str] = {}
        for test_file in sorted((setup / folder).glob("*_Out/itr_*/Test.txt")):
            fold = test_file.parent.parent.name
            try:
                lines = test_file.read_text().splitlines()
            except (OSError, UnicodeDecodeError) as error:
                raise JigsawsFormatError(test_file, f"cannot read fold list: {error}") from None
            for number, line in enumerate(lines, start=1):
                parts = line.split()
                if not parts:
                    continue
                match = _SEGMENT_FILE.match(parts[0])
                if match is None:
                    raise JigsawsFormatError(test_file, f"not a segment file name: {parts[0]!r}", number)
                previous = assignment.setdefault(match["trial"], fold)
                if previous != fold:
                    raise JigsawsFormatError(
                        test_file, f"{match['trial']} is tested in both {previous} and {fold}", number
                    )
        if assignment:
            folds[protocol] = assignment
    return folds


def discover(root: Path | str, tasks: list[str] | tuple[str, ...] | None = None) -> JigsawsTree:
    """Find, parse and check every trial under a JIGSAWS root; report the unusable ones with the reason."""
    root = Path(root)
    if not root.is_dir():
        raise SurgemeError(f"{root}: no such JIGSAWS folder")
    present = [t for t in TASKS if (root / t).is_dir()]
    tasks = present if tasks is None else list(dict.fromkeys(tasks))
    for task in tasks:
        if task not in TASKS:
            raise SurgemeError(f"unknown task {task!r} (expected one of {', '.join(TASKS)})")
        if task not in present:
            raise SurgemeError(f"{root / task}: task folder not found")
    if not tasks:
        raise SurgemeError(f"{root}: no task folder ({', '.join(TASKS)}) found")
    tree = JigsawsTree(root=root, tasks_read=list(tasks))
    for task in tasks:
        _discover_task(root / task, task, tree)
        folds = read_folds(root, task)
        if folds:
            tree.folds[task] = folds
    return tree


def _discover_task(folder: Path, task: str, tree: JigsawsTree) -> None:
    kinematics = {p.stem: p for p in (folder / "kinematics" / "AllGestures").glob(f"{task}_*.txt")}
    transcriptions = {p.stem: p for p in (folder / "transcriptions").glob(f"{task}_*.txt")}
    videos: dict[str, dict[str, Path]] = {}
    for camera, suffix in CAMERAS.items():
        for path in (folder / "video").glob(f"{task}_*_{suffix}.avi"):
            videos.setdefault(path.stem.removesuffix(f"_{suffix}"), {})[camera] = path
    meta_path = folder / f"meta_file_{task}.txt"
    meta = read_meta(meta_path) if meta_path.is_file() else None
    names = sorted(set(kinematics) | set(transcriptions) | set(videos))
    for name in names:
        try:
            _, surgeon, number = parse_trial_name(name)
        except ValueError as error:
            tree.skipped.append(Skipped(task, name, str(error)))
            continue
        found = _unusable_reason(name, kinematics, transcriptions, videos, meta, meta_path)
        if found is not None:
            tree.skipped.append(Skipped(task, name, *found))
            continue
        try:
            n_rows = len(read_kinematics(kinematics[name]))
            segments = read_transcription(transcriptions[name], n_rows)
        except JigsawsFormatError as error:
            tree.skipped.append(Skipped(task, name, str(error)))
            continue
        tree.trials.append(
            Trial(
                task=task,
                name=name,
                surgeon=surgeon,
                number=number,
                kinematics=kinematics[name],
                transcription=transcriptions[name],
                videos=dict(sorted(videos[name].items())),
                meta=meta[name],
                n_kinematics_rows=n_rows,
                segments=segments,
            )
        )


def _unusable_reason(
    name: str,
    kinematics: dict[str, Path],
    transcriptions: dict[str, Path],
    videos: dict[str, dict[str, Path]],
    meta: dict[str, MetaRow] | None,
    meta_path: Path,
) -> tuple[str, bool] | None:
    """(why the trial cannot be used, whether that is a known quirk of the release), or None."""
    if meta is None and name in transcriptions:
        return f"{meta_path}: missing file (the task's skill and GRS labels)", False
    meta = meta or {}
    missing = [
        what
        for what, present in (
            ("kinematics file", name in kinematics),
            ("transcription", name in transcriptions),
            (f"{CAMERAS['left']} video", "left" in videos.get(name, {})),
            (f"row in {meta_path.name}", name in meta),
        )
        if not present
    ]
    if len(missing) == 3 and name in kinematics:
        return "unannotated: kinematics file only (no video, transcription or meta row)", True
    if missing:
        return "no " + ", no ".join(missing), False
    if kinematics[name].stat().st_size == 0:
        return f"{kinematics[name]}: empty kinematics file (0 bytes)", True
    return None
