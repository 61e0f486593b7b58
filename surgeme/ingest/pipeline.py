"""``ingest_tree``: a JIGSAWS tree into the MCAP store, in parallel, resumable, and never losing a file.

The rules (docs/store.md, "What is safe"):
- One writer per store: the run holds the store's lock (``surgeme.locks``) from start to end; a second
  run is refused with the holder's name (or waits, with ``wait``).
- A store file is only ever replaced by a complete new one. A trial whose sources are missing or
  unreadable now (a folder moved away, a mount not up yet) keeps its file and is reported as stale; a
  trial whose re-ingest fails keeps its previous file. Only ``prune`` removes files.
- A file already in the store is kept when it is intact (its summary and CRC check out; every chunk's
  CRC with ``verify``) and was made from the same sources (sha256, re-hashed only when size or mtime
  changed), labels and settings; anything else is rewritten.
- ``index.parquet``, ``segments.parquet``, ``stats.parquet`` and ``info.json`` are rebuilt from the
  files at the end.

Exit status (``IngestReport.exit_status``): 0 when every usable trial is in the store; 1 when a trial
failed, or was skipped for a bad or missing file. The release's own quirks (19 unannotated trials, one
0-byte kinematics file) are reported but are not a failure, so that ingesting the real release succeeds.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from surgeme.console import progress as show_progress
from surgeme.disk import check_free
from surgeme.errors import SurgemeError
from surgeme.ingest.estimate import ESTIMATE_FROM_FRAMES, estimate_ingest
from surgeme.ingest.jigsaws import JigsawsTree, Trial, discover
from surgeme.ingest.settings import IngestSettings
from surgeme.ingest.trial import ingest_trial, stale_reason, trial_path
from surgeme.ingest.workers import run_parallel
from surgeme.locks import WriterLock
from surgeme.store.format import TrialInfo
from surgeme.store.store import store_files
from surgeme.store.tables import write_tables
from surgeme.vocabulary import folds_from_names

log = logging.getLogger(__name__)


@dataclass
class IngestReport:
    """What an ingest run did, trial by trial."""

    store: Path
    ingested: dict[str, str] = field(default_factory=dict)
    """trial -> why it was (re)written: new, settings changed, damaged (...), ..."""
    up_to_date: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    kept: list[str] = field(default_factory=list)
    """Failed trials whose previous store file is kept as it was."""
    skipped: list[str] = field(default_factory=list)
    """One line per skipped trial (or per reason shared by several) for bad or missing source files."""
    quirks: list[str] = field(default_factory=list)
    """Skips that are the release's own quirks (unannotated trials, the empty kinematics file)."""
    n_skipped: int = 0
    n_quirks: int = 0
    stale: dict[str, tuple[Path, str]] = field(default_factory=dict)
    """trial -> (its store file, why): trials unusable or absent in the tree now; kept unless pruned."""
    pruned: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    n_trials: int = 0
    n_segments: int = 0

    @property
    def exit_status(self) -> int:
        return 1 if self.failed or self.n_skipped else 0

    def summary(self) -> str:
        stale = f", {len(self.stale)} stale kept" if self.stale and not self.pruned else ""
        pruned = f", {len(self.pruned)} pruned" if self.pruned else ""
        return (
            f"ingest: {len(self.ingested)} ingested, {len(self.up_to_date)} up to date, "
            f"{len(self.failed)} failed, {self.n_skipped} skipped for bad or missing files, "
            f"{self.n_quirks} skipped as known release quirks{stale}{pruned}; "
            f"{self.store}: {self.n_trials} trials, {self.n_segments} segments"
        )


def trial_folds(tree: JigsawsTree, trial: Trial) -> tuple[str, str]:
    """(louo fold, loso fold): from Experimental_setup when the tree has it for the task, else from names.

    A trial that Experimental_setup does not list gets "" (it is in no fold of that setup).
    """
    folds = tree.folds.get(trial.task) or folds_from_names([trial.name])
    return folds.get("louo", {}).get(trial.name, ""), folds.get("loso", {}).get(trial.name, "")


def ingest_tree(
    root: Path | str,
    store: Path | str,
    settings: IngestSettings | None = None,
    *,
    prune: bool = False,
    verify: bool = False,
    wait: bool = False,
    progress: bool = True,
    ignore_free_space: bool = False,
) -> IngestReport:
    """Bring ``store`` up to date with the JIGSAWS tree at ``root``; see the module docstring."""
    settings = settings or IngestSettings()
    settings.check()
    tree = discover(root, settings.tasks)
    store = Path(store)
    if store.exists() and not store.is_dir():
        raise SurgemeError(f"{store}: not a folder")
    report = IngestReport(store)
    with WriterLock(store, "store", wait=wait):
        _record_skips(tree, report)
        jobs = _plan(tree, store, settings, verify, report)
        _check_space(jobs, store, settings, ignore_free_space)
        _find_stale(tree, store, report)
        _run(jobs, settings, report, progress)
        if prune:
            for name, (path, _) in sorted(report.stale.items()):
                path.unlink(missing_ok=True)
                report.pruned.append(name)
                log.info(f"pruned {path}")
        report.n_trials, report.n_segments, problems = write_tables(store)
        for problem in problems:
            _warn(report, problem)
    return report


def _warn(report: IngestReport, message: str) -> None:
    report.warnings.append(message)
    log.warning(message)


def _record_skips(tree: JigsawsTree, report: IngestReport) -> None:
    report.skipped = tree.skip_lines(quirks=False)
    report.quirks = tree.skip_lines(quirks=True)
    report.n_skipped = sum(not s.quirk for s in tree.skipped)
    report.n_quirks = sum(s.quirk for s in tree.skipped)
    for line in report.skipped:
        log.warning(f"skipped {line}")
    for line in report.quirks:
        log.info(f"skipped {line} (a known quirk of the release)")


def _plan(
    tree: JigsawsTree, store: Path, settings: IngestSettings, verify: bool, report: IngestReport
) -> dict[str, tuple]:
    jobs = {}
    for trial in tree.trials:
        path, folds = trial_path(store, trial.task, trial.name), trial_folds(tree, trial)
        reason = stale_reason(path, trial, settings, folds, verify)
        if reason is None:
            report.up_to_date.append(trial.name)
            continue
        if reason.startswith("damaged"):
            log.warning(f"{path}: {reason}: it will be rewritten from its sources")
        jobs[trial.name] = (trial, path, settings, folds)
        report.ingested[trial.name] = reason
    return jobs


def _check_space(jobs: dict[str, tuple], store: Path, settings: IngestSettings, ignore: bool) -> None:
    """Say what a large run will take, and refuse one that would not fit the free disk."""
    trials = [args[0] for args in jobs.values()]
    if sum(t.n_kinematics_rows for t in trials) < ESTIMATE_FROM_FRAMES:
        return
    folds = {name: args[3] for name, args in jobs.items()}
    estimate = estimate_ingest(trials, settings, folds)
    if estimate is None:
        return
    log.info(f"ingesting {estimate.describe()}")
    replaced = sum(args[1].stat().st_size for args in jobs.values() if args[1].is_file())
    in_flight = estimate.workers * estimate.bytes / estimate.trials  # new files beside the old ones
    check_free(store, estimate.bytes - replaced + in_flight, "ingesting", ignore=ignore)


def _find_stale(tree: JigsawsTree, store: Path, report: IngestReport) -> None:
    """Store files (of the tasks read) whose trial the tree cannot give now: kept, and reported."""
    usable = {t.name for t in tree.trials}
    reasons = {s.name: s.reason for s in tree.skipped}
    for path in store_files(store):
        if path.parent.name not in tree.tasks_read or path.stem in usable:
            continue
        why = reasons.get(path.stem, "no longer in the source tree")
        report.stale[path.stem] = (path, why)
        log.warning(
            f"stale {path}: its sources are unusable now ({why}); the file is kept (--prune removes it)"
        )


def _run(jobs: dict[str, tuple], settings: IngestSettings, report: IngestReport, progress: bool) -> None:
    if not jobs:
        return
    totals = {name: args[0].n_kinematics_rows for name, args in jobs.items()}
    shown = show_progress(sum(totals.values()), "ingesting", "frames", enabled=progress)

    def advance(name: str, frames: int) -> None:
        shown.update(frames)

    def done(name: str, info: TrialInfo | None, failure: str | None) -> None:
        if failure is not None:
            del report.ingested[name]
            report.failed[name] = failure
            path = jobs[name][1]
            kept = " (its previous store file is kept)" if path.is_file() else ""
            if kept:
                report.kept.append(name)
            log.warning(f"failed {name}: {failure}{kept}")
            return
        _check_lengths(info, report)
        shown.set_postfix(name)

    workers = min(settings.workers, len(jobs))
    with shown:
        run_parallel(
            _ingest_job, jobs, workers, on_progress=advance, on_done=done, preload="surgeme.ingest.pipeline"
        )


def _ingest_job(
    trial: Trial, path: Path, settings: IngestSettings, folds: tuple[str, str], progress
) -> TrialInfo:
    return ingest_trial(trial, path, settings, folds, progress)


def _check_lengths(info: TrialInfo, report: IngestReport) -> None:
    """A video shorter than its kinematics loses the end of the trial: say what was dropped."""
    if info.n_video_frames >= info.n_kinematics_rows:
        return
    lost = info.n_kinematics_rows - info.n_frames
    dropped, clipped = len(info.dropped_segments), len(info.clipped_segments)
    _warn(
        report,
        f"{info.trial}: the video has {info.n_video_frames} frames but the kinematics "
        f"{info.n_kinematics_rows} rows: the last {lost} kinematics rows are not stored, "
        f"{dropped} gesture segment(s) dropped and {clipped} cut short",
    )
