"""Reader for the JIGSAWS release exactly as it lies on disk (see shared/JIGSAWS_FORMAT.md).

``discover(root)`` finds every trial of every task, parses and checks its files, and sorts the trials
into those an experiment can use and those it cannot (with the reason). Parsers raise
``JigsawsFormatError`` naming the file, the line and what is wrong.

Frame indices in this module's records are 0-based and inclusive: the transcription line ``80 219 G1``
becomes ``Segment("G1", 79, 218)``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from surgeme.errors import SurgemeError

TASKS: tuple[str, ...] = ("Knot_Tying", "Needle_Passing", "Suturing")
SURGEONS: tuple[str, ...] = tuple("BCDEFGHI")
SKILLS: tuple[str, ...] = ("N", "I", "E")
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

CAMERAS: dict[str, str] = {"left": "capture1", "right": "capture2"}
"""Camera name used by surgeme -> suffix of the JIGSAWS video file."""

TRIAL_NAME = re.compile(r"^(?P<task>[A-Za-z_]+)_(?P<surgeon>[A-Z])(?P<number>\d{3})$")
_SEGMENT_FILE = re.compile(r"^(?P<trial>.+_[A-Z]\d{3})_\d{6}_\d{6}\.txt$")
_GESTURE = re.compile(r"^G([1-9]|1[0-5])$")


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


GRS_ELEMENTS: tuple[str, ...] = (
    "respect_for_tissue",
    "suture_needle_handling",
    "time_and_motion",
    "flow_of_operation",
    "overall_performance",
    "quality_of_final_product",
)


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
    """A trial the reader found but cannot use, and why."""

    task: str
    name: str
    reason: str


@dataclass
class JigsawsTree:
    """What ``discover`` found under a JIGSAWS root."""

    root: Path
    trials: list[Trial] = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)
    folds: dict[str, dict[str, dict[str, str]]] = field(default_factory=dict)
    """task -> protocol ("louo", "loso") -> trial name -> fold name, from Experimental_setup."""

    def tasks(self) -> list[str]:
        return sorted({t.task for t in self.trials})


def parse_trial_name(name: str) -> tuple[str, str, int]:
    """``Suturing_B001`` -> ("Suturing", "B", 1); raises ValueError for anything else."""
    match = TRIAL_NAME.match(name)
    if match is None or match["task"] not in TASKS:
        raise ValueError(f"not a JIGSAWS trial name: {name!r}")
    return match["task"], match["surgeon"], int(match["number"])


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
    return values


def _raise_first_bad_value(path: Path, lines: list[str]) -> None:
    for number, line in enumerate(lines, start=1):
        for column, token in enumerate(line.split(), start=1):
            try:
                float(token)
            except ValueError:
                raise JigsawsFormatError(
                    path, f"non-numeric value {token!r} in column {column}", number
                ) from None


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
        if not (start_text.isdigit() and end_text.isdigit()):
            raise JigsawsFormatError(path, f"frame numbers must be integers: {line.strip()!r}", number)
        if not _GESTURE.match(gesture):
            raise JigsawsFormatError(path, f"unknown gesture {gesture!r} (expected G1..G15)", number)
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
        if skill not in SKILLS:
            raise JigsawsFormatError(path, f"skill must be one of N, I, E, found {skill!r}", number)
        if not all(s.isdigit() for s in scores):
            raise JigsawsFormatError(path, "GRS scores must be integers", number)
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
            for number, line in enumerate(test_file.read_text().splitlines(), start=1):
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
    tree = JigsawsTree(root=root)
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
    meta = read_meta(meta_path) if meta_path.is_file() else {}
    names = sorted(set(kinematics) | set(transcriptions) | set(videos))
    for name in names:
        try:
            _, surgeon, number = parse_trial_name(name)
        except ValueError as error:
            tree.skipped.append(Skipped(task, name, str(error)))
            continue
        reason = _unusable_reason(name, kinematics, transcriptions, videos, meta, meta_path)
        if reason is not None:
            tree.skipped.append(Skipped(task, name, reason))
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
    meta: dict[str, MetaRow],
    meta_path: Path,
) -> str | None:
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
        return "unannotated: kinematics file only (no video, transcription or meta row)"
    if missing:
        return "no " + ", no ".join(missing)
    if kinematics[name].stat().st_size == 0:
        return f"{kinematics[name]}: empty kinematics file (0 bytes)"
    return None


def folds_from_names(trials: list[Trial] | list[str]) -> dict[str, dict[str, str]]:
    """The folds computed from trial names alone, for trees without Experimental_setup."""
    folds: dict[str, dict[str, str]] = {"louo": {}, "loso": {}}
    for trial in trials:
        name = trial if isinstance(trial, str) else trial.name
        _, surgeon, number = parse_trial_name(name)
        folds["louo"][name] = surgeon
        folds["loso"][name] = f"{number}"
    return folds
