"""Generate a whole synthetic JIGSAWS tree: plan the trials and the release's quirks, write every trial
(in parallel processes if asked), then the per-task meta file, readme and Experimental_setup.

Seeding: a trial's content (gestures, kinematics, video, GRS) comes from (seed, task, surgeon, number),
its surgeon's style from (seed, surgeon) and its surgeon's camera setup from (seed, surgeon, task),
never from which other trials are generated or in what order. Which trials carry a quirk is drawn per
task from (seed, task) over the requested trials.

Quirks (``quirks``): with ``None`` they are on when a task has at least ``QUIRK_MIN_TRIALS`` requested
trials, so that small sets (other stages' tests) are entirely usable and predictable. When on, per
task: about 5% of the trials missing entirely (at least one), about 5% unannotated (kinematics file
only; at least one), one with an empty (0-byte) kinematics file (its video, transcription and meta row
present), one whose video is about 470 frames shorter than its kinematics, and about one in ten with
both videos at half the requested size. Every video otherwise has 2 to 17 frames more than its
kinematics file has rows; lead-ins and occasional gaps between segments are always there.
"""

from __future__ import annotations

import multiprocessing
import re
import shutil
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from surgeme.console import progress as show_progress
from surgeme.errors import SurgemeError
from surgeme.locks import WriterLock
from surgeme.synth import layout, render, scene
from surgeme.synth.grammar import FPS, annotate, plan_trial
from surgeme.synth.motion import Style, simulate
from surgeme.synth.placement import Placement
from surgeme.synth.settings import QUIRK_MIN_TRIALS, Knobs, SynthSettings
from surgeme.vocabulary import SURGEONS, TASKS

SKILL_OF: dict[str, str] = {"B": "N", "G": "N", "H": "N", "I": "N", "C": "I", "F": "I", "D": "E", "E": "E"}
GRS_MEAN: dict[str, float] = {"N": 2.3, "I": 3.0, "E": 3.8}
"""Mean GRS element score by skill (each element 1..5)."""
SHORT_VIDEO_FRAMES = 470
MARKER = ".surgeme_synth"
"""Hidden file marking a folder as written by this generator (so a re-run may overwrite it)."""

USABLE, UNANNOTATED, EMPTY, MISSING = "usable", "unannotated", "empty", "missing"


@dataclass(frozen=True)
class TrialRecord:
    """What the generator wrote for one requested trial."""

    task: str
    name: str
    surgeon: str
    number: int
    skill: str
    status: str
    """usable, unannotated (kinematics only), empty (0-byte kinematics) or missing (nothing written)."""
    n_kinematics_rows: int = 0
    """Rows of motion generated (0 for a missing trial; the file of an empty trial has none)."""
    n_video_frames: int = 0
    size: tuple[int, int] | None = None
    """Video width and height (None without video)."""
    transcription: tuple[tuple[int, int, str], ...] = ()
    grs: tuple[int, ...] = ()


@dataclass(frozen=True)
class SynthReport:
    """What ``generate`` wrote: one record per requested trial, with the quirks it was given."""

    root: Path
    size: tuple[int, int]
    """The requested video size (half-size trials have half of it)."""
    trials: tuple[TrialRecord, ...] = field(default=())

    def _names(self, status: str) -> tuple[str, ...]:
        return tuple(t.name for t in self.trials if t.status == status)

    @property
    def usable(self) -> tuple[str, ...]:
        return self._names(USABLE)

    @property
    def unannotated(self) -> tuple[str, ...]:
        return self._names(UNANNOTATED)

    @property
    def empty(self) -> tuple[str, ...]:
        return self._names(EMPTY)

    @property
    def missing(self) -> tuple[str, ...]:
        return self._names(MISSING)

    @property
    def half_size(self) -> tuple[str, ...]:
        """Trials with video at half the requested size."""
        return tuple(t.name for t in self.trials if t.size and t.size != self.size)

    @property
    def short_video(self) -> tuple[str, ...]:
        """Trials whose video has fewer frames than their kinematics."""
        return tuple(t.name for t in self.trials if t.size and t.n_video_frames < t.n_kinematics_rows)


@dataclass(frozen=True)
class _Job:
    task: str
    surgeon: str
    number: int
    status: str
    size: tuple[int, int]
    short_video: bool
    seconds: float
    seed: int
    knobs: Knobs


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


_Slot = tuple[str, int]  # surgeon, trial number


def _quirk_plan(
    task: str, slots: list[_Slot], seed: int, size: tuple[int, int], on: bool
) -> dict[_Slot, tuple[str, tuple[int, int], bool]]:
    """Per slot: (status, video size, short video). Draws from (seed, task) over the requested slots."""
    plan = {slot: (USABLE, size, False) for slot in slots}
    if not on:
        return plan
    rng = _rng(seed, 1, TASKS.index(task))
    order = [slots[i] for i in rng.permutation(len(slots))]
    n = len(slots)
    few = max(1, round(0.05 * n))
    kinds = [MISSING] * few + [UNANNOTATED] * few + [EMPTY]
    kinds = kinds[: max(0, n - 2)]  # always keep two usable trials
    for slot, kind in zip(order, kinds, strict=False):
        plan[slot] = (kind, size, False)
    usable = [slot for slot in order if plan[slot][0] == USABLE]
    half = (size[0] // 2 // 2 * 2, size[1] // 2 // 2 * 2)
    for slot in usable[: max(1, round(0.1 * n))]:
        plan[slot] = (USABLE, half, False)
    if len(usable) > 2:
        plan[usable[-1]] = (USABLE, plan[usable[-1]][1], True)
    return plan


def _write_trial(job: _Job, root: Path) -> TrialRecord:
    """Plan, simulate, render and write one trial; runs in a worker process when workers > 1."""
    task, surgeon, number = job.task, job.surgeon, job.number
    name = layout.trial_name(task, surgeon, number)
    skill = SKILL_OF[surgeon]
    record = TrialRecord(task, name, surgeon, number, skill, job.status)
    if job.status == MISSING:
        return record
    style = Style.draw(_rng(job.seed, 2, SURGEONS.index(surgeon)), job.knobs)
    trial_key = (3, TASKS.index(task), SURGEONS.index(surgeon), number)
    grammar_rng, motion_rng, video_rng, grs_rng, annotation_rng, *scene_rngs = (
        np.random.default_rng(s) for s in np.random.SeedSequence(job.seed, spawn_key=trial_key).spawn(7)
    )
    plan = plan_trial(task, skill, job.seconds, style.speed, grammar_rng)
    n_rows = plan.n_frames + int(video_rng.integers(0, 30))
    extra = int(video_rng.integers(2, 18))
    if job.short_video:
        extra = -min(SHORT_VIDEO_FRAMES, n_rows // 4)
    n_video = n_rows + extra
    motion = simulate(task, plan, skill, style, max(n_rows, n_video), motion_rng, job.knobs)
    text = layout.format_kinematics(motion.head(n_rows).table())
    layout.write_text(layout.kinematics_path(root, name), "" if job.status == EMPTY else text)
    if job.status == UNANNOTATED:
        return TrialRecord(task, name, surgeon, number, skill, job.status, n_rows)
    shown = motion.head(n_video)
    gestures = scene.frame_gestures(plan.lead_in, plan.segments, n_video)
    placement = Placement.draw(
        _rng(job.seed, 5, SURGEONS.index(surgeon), TASKS.index(task)),
        _rng(job.seed, 6, *trial_key[1:]),
        job.knobs.placement,
    )
    views = placement.move(render.cameras(job.size, task))
    for (camera_name, camera), scene_rng in zip(views.items(), scene_rngs, strict=True):
        still = render.background(task, camera, job.seed)
        extras = scene.build(
            gestures,
            shown.position,
            shown.rotation,
            camera,
            task,
            job.knobs.props,
            job.knobs.nuisance,
            scene_rng,
        )
        layout.write_video(
            layout.video_path(root, name, camera_name),
            render.frames(shown, camera, still, extras),
            job.size,
            FPS,
        )
    rows = annotate(plan, annotation_rng)
    layout.write_text(layout.transcription_path(root, name), layout.format_transcription(rows))
    grs = _grs(skill, number, _rng(job.seed, 4, SURGEONS.index(surgeon)), grs_rng)
    return TrialRecord(
        task, name, surgeon, number, skill, job.status, n_rows, n_video, job.size, tuple(rows), grs
    )


def _grs(
    skill: str, number: int, surgeon_rng: np.random.Generator, rng: np.random.Generator
) -> tuple[int, ...]:
    """Six GRS element scores (1..5): the skill's mean, a surgeon bias, practice over trials, noise."""
    mean = GRS_MEAN[skill] + surgeon_rng.normal(0, 0.3) + 0.1 * (number - 3)
    return tuple(int(v) for v in np.clip(np.round(mean + rng.normal(0, 0.6, 6)), 1, 5))


def _prepare(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise SurgemeError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise SurgemeError(f"{out}: folder is not empty and was not written by surgeme synth; choose another")
    out.mkdir(parents=True, exist_ok=True)
    layout.write_text(out / MARKER, "written by surgeme synth; a re-run may overwrite this folder\n")


_OWN_FILE = re.compile(r"^(?P<name>[A-Za-z_]+_[A-Z][0-9]{3})(_capture[12])?\.(txt|avi)$")


def _remove_stale(root: Path, tasks: tuple[str, ...], written: dict[str, str]) -> None:
    """Delete what an earlier run into this folder wrote for tasks and trials this run does not write.

    ``written`` maps trial name -> status in this run; an unannotated trial keeps only its kinematics.
    """
    for task in TASKS:
        if task not in tasks:
            shutil.rmtree(root / task, ignore_errors=True)
            shutil.rmtree(root / "Experimental_setup" / task, ignore_errors=True)
    for task in tasks:
        for folder in ("kinematics/AllGestures", "transcriptions", "video"):
            for path in (root / task / folder).glob(f"{task}_*"):
                match = _OWN_FILE.match(path.name)
                if match is None:
                    continue
                status = written.get(match["name"], MISSING)
                if status == MISSING or (status == UNANNOTATED and folder != "kinematics/AllGestures"):
                    path.unlink()


def _init_worker() -> None:
    cv2.setNumThreads(1)


def generate(out: Path | str, settings: SynthSettings | None = None, *, progress: bool = True) -> SynthReport:
    """Write a synthetic JIGSAWS tree at ``out`` (see the module docstring for seeding and quirks).

    Trial lengths follow ``settings.seconds``, an expert's Suturing trial, scaled per task and skill as
    on the release (when the shortest grammatical trial is longer, segments shrink to no less than 50
    frames). ``out`` must be empty, new, or an earlier output of this function, which is then
    overwritten. Raises SurgemeError for bad settings.
    """
    settings = settings or SynthSettings()
    settings.check()
    tasks, surgeons = tuple(dict.fromkeys(settings.tasks)), tuple(dict.fromkeys(settings.surgeons))
    trials, seconds, size, seed = settings.trials, settings.seconds, settings.size, settings.seed
    quirks, knobs, workers = settings.quirks, settings.knobs, settings.workers
    root = Path(out)
    _prepare(root)
    with WriterLock(root, "synthetic tree"):
        jobs = []
        for task in tasks:
            slots = [(s, n) for s in surgeons for n in range(1, trials + 1)]
            on = len(slots) >= QUIRK_MIN_TRIALS if quirks is None else quirks
            for (surgeon, number), (status, video_size, short) in _quirk_plan(
                task, slots, seed, size, on
            ).items():
                jobs.append(_Job(task, surgeon, number, status, video_size, short, seconds, seed, knobs))
        records: list[TrialRecord] = []
        with show_progress(len(jobs), "synth", "trials", enabled=progress) as bar:
            if workers == 1:
                for job in jobs:
                    records.append(_write_trial(job, root))
                    bar.update()
            else:
                # spawn, not fork: a forked child can inherit a lock held by one of OpenCV's threads and hang.
                context = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(min(workers, len(jobs)), context, initializer=_init_worker) as pool:
                    for record in pool.map(_write_trial, jobs, [root] * len(jobs)):
                        records.append(record)
                        bar.update()
        _remove_stale(root, tasks, {r.name: r.status for r in records})
        for task in tasks:
            mine = [r for r in records if r.task == task]
            annotated = [r for r in mine if r.status in (USABLE, EMPTY)]
            meta = [(r.name, r.skill, r.grs) for r in sorted(annotated, key=lambda r: r.name)]
            layout.write_text(root / task / f"meta_file_{task}.txt", layout.format_meta(meta))
            layout.write_text(root / task / "readme.txt", layout.readme_text(task))
            usable = {r.name: list(r.transcription) for r in mine if r.status == USABLE}
            layout.write_experimental_setup(root, task, usable)
        return SynthReport(root, size, tuple(records))
