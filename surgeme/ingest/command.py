"""``surgeme ingest ROOT STORE``: a JIGSAWS tree -> the MCAP store, in parallel, resumable.

A trial whose file already exists and was made from the same source files (sha256, re-hashed only when
size or mtime changed), the same labels and the same settings is skipped; any difference re-ingests it.
Files are written under a temporary name and renamed when complete, so a killed run leaves no file
that looks complete; running the same command again resumes. ``index.parquet`` and ``segments.parquet``
are rebuilt from every complete file at the end.

Exit status: 0 when every usable trial is in the store; 1 when a trial failed during ingest or was
skipped by the reader for a bad or missing file. The release's own known quirks are reported but are
not an error: unannotated trials (kinematics only; 19 in the release) and a 0-byte kinematics file
(one in the release), so that ingesting the real release can succeed.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import queue
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import cv2
from tqdm import tqdm

from surgeme.arguments import parse_size, task_list
from surgeme.errors import SurgemeError
from surgeme.ingest.flow import DEFAULT_DIS_PRESET, DIS_PRESETS
from surgeme.ingest.jigsaws import TASKS, JigsawsTree, Skipped, Trial, discover, folds_from_names
from surgeme.ingest.tables import write_tables
from surgeme.ingest.trial import IngestSettings, ingest_trial, trial_path, up_to_date

HELP = "ingest a JIGSAWS tree into the MCAP store (video, optical flow, kinematics, gestures)"

UNANNOTATED = "unannotated"
"""Prefix of the reader's reason for kinematics-only trials."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("root", type=Path, help="JIGSAWS root (the folder holding Suturing/, ...)")
    parser.add_argument("store", type=Path, help="store folder to write (created if missing)")
    parser.add_argument(
        "--tasks",
        nargs="+",
        metavar="TASK",
        help=f"tasks to ingest, comma or space separated ({', '.join(TASKS)})",
    )
    parser.add_argument("--cameras", choices=["left", "both"], default="left", help="left camera, or both")
    parser.add_argument("--size", default="320x240", help="stored frame size WxH (default 320x240)")
    parser.add_argument(
        "--flow", choices=["farneback", "dis"], default="farneback", help="optical flow algorithm"
    )
    parser.add_argument(
        "--dis-preset",
        choices=list(DIS_PRESETS),
        default=DEFAULT_DIS_PRESET,
        help="DIS preset (with --flow dis)",
    )
    parser.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="trials ingested in parallel (processes)"
    )


def settings_from_args(args: argparse.Namespace) -> IngestSettings:
    return IngestSettings(
        size=parse_size(args.size, minimum=16),
        cameras=("left", "right") if args.cameras == "both" else ("left",),
        flow=args.flow,
        dis_preset=args.dis_preset,
    )


@dataclass(frozen=True)
class Job:
    trial: Trial
    path: Path
    folds: tuple[str, str]


def trial_folds(tree: JigsawsTree, trial: Trial) -> tuple[str, str]:
    """(louo fold, loso fold): from Experimental_setup when the tree has it for the task, else from names.

    A trial that Experimental_setup does not list gets "" (it is in no fold of that setup).
    """
    folds = tree.folds.get(trial.task) or folds_from_names([trial])
    return folds.get("louo", {}).get(trial.name, ""), folds.get("loso", {}).get(trial.name, "")


def run(args: argparse.Namespace) -> int:
    settings = settings_from_args(args)
    settings.algorithm()  # an unusable flow setting is a user mistake: fail before any work
    if args.workers < 1:
        raise SurgemeError("--workers must be at least 1")
    tree = discover(args.root, task_list(args.tasks))
    store: Path = args.store
    if store.exists() and not store.is_dir():
        raise SurgemeError(f"{store}: not a folder")
    store.mkdir(parents=True, exist_ok=True)
    for stale in store.glob("*/*.mcap.tmp"):
        stale.unlink()  # left by a killed run

    bad_skips = 0
    for skipped in tree.skipped:
        tqdm.write(f"skipped {skipped.name}: {skipped.reason}")
        if not _known_quirk(tree, skipped):
            bad_skips += 1
            _discard(trial_path(store, skipped.task, skipped.name))

    jobs, current = [], 0
    for trial in tree.trials:
        job = Job(trial, trial_path(store, trial.task, trial.name), trial_folds(tree, trial))
        if up_to_date(job.path, trial, settings, job.folds):
            current += 1
        else:
            jobs.append(job)
    failures = _run_jobs(jobs, settings, min(args.workers, max(len(jobs), 1)))
    for name, reason in failures.items():
        tqdm.write(f"failed {name}: {reason}")
    n_trials, n_segments, problems = write_tables(store)
    for problem in problems:
        tqdm.write(f"warning: {problem}")
    quirks = len(tree.skipped) - bad_skips
    print(
        f"ingest: {len(jobs) - len(failures)} ingested, {current} up to date, {len(failures)} failed, "
        f"{bad_skips} skipped for bad or missing files, {quirks} skipped as known release quirks; "
        f"{store}: {n_trials} trials, {n_segments} segments"
    )
    return 1 if failures or bad_skips else 0


def _known_quirk(tree: JigsawsTree, skipped: Skipped) -> bool:
    """An unannotated trial or a 0-byte kinematics file: as the release itself has them, not an error."""
    if skipped.reason.startswith(UNANNOTATED):
        return True
    kinematics = tree.root / skipped.task / "kinematics" / "AllGestures" / f"{skipped.name}.txt"
    return kinematics.is_file() and kinematics.stat().st_size == 0


def _discard(path: Path) -> None:
    """Remove a store file that no longer matches its (now unusable) sources."""
    if path.exists():
        path.unlink()
        tqdm.write(f"removed {path}: its sources are no longer usable")


def one_line(error: BaseException) -> str:
    """An exception as one line: a SurgemeError's message, anything else prefixed with its type."""
    text = " ".join(str(error).split())
    return text if isinstance(error, SurgemeError) else f"{type(error).__name__}: {text}"


_progress_queue: multiprocessing.Queue | None = None


def _init_worker(progress_queue: multiprocessing.Queue) -> None:
    global _progress_queue
    _progress_queue = progress_queue
    cv2.setNumThreads(1)


def _ingest(job: Job, settings: IngestSettings, progress) -> str | None:
    """Ingest one trial; the failure reason in one line, or None."""
    try:
        ingest_trial(job.trial, job.path, settings, job.folds, progress)
    except Exception as error:  # reported per trial; the other trials go on
        if job.path.exists():
            _discard(job.path)
        return one_line(error)
    return None


def _ingest_in_worker(job: Job, settings: IngestSettings) -> str | None:
    name = job.trial.name
    assert _progress_queue is not None
    return _ingest(job, settings, lambda n: _progress_queue.put((name, n)))


def _run_jobs(jobs: list[Job], settings: IngestSettings, workers: int) -> dict[str, str]:
    """Ingest the jobs over ``workers`` processes (in this process for one); trial name -> failure.

    Workers come from a fork server where the platform has one (Linux): it imports the ingest modules
    once, single-threaded, and forks each worker from that clean state, so workers start at once where
    spawned ones would each import the whole package again (seconds). Forking this process instead
    is unsafe: threads of OpenCV, pyarrow or tqdm may hold locks at the fork, and a child then hangs.
    """
    failures: dict[str, str] = {}
    totals = {job.trial.name: job.trial.n_kinematics_rows for job in jobs}
    bars: dict[str, tqdm] = {}

    def advance(name: str, frames: int) -> None:
        if name not in totals:  # a late progress report of a trial already done
            return
        if name not in bars:
            bars[name] = tqdm(total=totals[name], unit="frame", desc=name, leave=False, disable=None)
        bars[name].update(frames)

    def done(name: str, failure: str | None) -> None:
        totals.pop(name, None)
        if name in bars:
            bars.pop(name).close()
        if failure is not None:
            failures[name] = failure
        overall.update(1)

    if workers == 1:
        cv2.setNumThreads(1)
        overall = tqdm(total=len(jobs), unit="trial", desc="trials", disable=None)
        for job in jobs:
            name = job.trial.name
            done(name, _ingest(job, settings, lambda n, name=name: advance(name, n)))
        overall.close()
        return failures

    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(["surgeme.ingest.command"])
    else:
        context = multiprocessing.get_context("spawn")
    progress = context.Queue()
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_init_worker, initargs=(progress,)
    ) as pool:
        pending: dict[Future, str] = {
            pool.submit(_ingest_in_worker, job, settings): job.trial.name for job in jobs
        }
        overall = tqdm(total=len(jobs), unit="trial", desc="trials", disable=None)
        try:
            while pending:
                finished, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(progress, advance)
                for future in finished:
                    name = pending.pop(future)
                    try:
                        done(name, future.result())
                    except Exception as error:  # the worker process died (e.g. a crash in a decoder)
                        done(name, one_line(error))
        except BaseException:
            pool.shutdown(cancel_futures=True)
            raise
        finally:
            overall.close()
    return failures


def _drain(progress: multiprocessing.Queue, advance) -> None:
    while True:
        try:
            name, frames = progress.get_nowait()
        except queue.Empty:
            return
        advance(name, frames)
