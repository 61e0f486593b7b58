"""What every export format shares: the trials it takes, each trial's per-frame rows, and its output.

A trial's frames are the store's frames (``n_frames``): kinematics row i, video frame i and the gesture
of frame i describe the same instant, and flow field i is the motion from frame i to i + 1. Kinematics
leave the store as float32, as the learner reads them. A frame's gesture is that of the segment holding
it (``segments.parquet``, 0-based inclusive ends), ``""`` where it lies in no segment.

Outputs appear only when complete. A folder output (parquet, lerobot) is written in a hidden temporary
folder beside OUT (``.<OUT>.tmp<pid>-<token>``) and renamed to OUT at the end, so that a reader never
finds half an export and an interrupted run leaves OUT as it was; the next run removes what a killed
one left. OUT must be new, an empty folder, or an earlier ``surgeme export`` (it holds the marker file
``.surgeme_export``), which the new export then replaces whole: a folder of other files is refused, as
``surgeme synth`` refuses one. A file output (hdf5) is replaced atomically, as ``surgeme embed``
replaces its table.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import surgeme
from surgeme.errors import SurgemeError
from surgeme.files import check_writable, fsync_dir, remove_abandoned, temporary_path
from surgeme.store import Store, frame_labels

MARKER = ".surgeme_export"
"""The file that marks a folder as written by ``surgeme export`` (hidden: readers of a folder of Parquet
files, pyarrow's included, skip names that start with a dot)."""

LABELS: tuple[str, ...] = ("task", "trial", "surgeon", "trial_number", "skill", "grs_total")
FOLDS: tuple[str, ...] = ("fold_louo", "fold_loso")


@dataclass(frozen=True)
class Trial:
    """One trial's per-frame data, as every format exports it."""

    name: str
    row: pd.Series
    """The trial's row of ``index.parquet``."""
    kinematics: np.ndarray
    """(n_frames, 76) float32, columns ``KINEMATICS_COLUMNS``."""
    gestures: np.ndarray
    """(n_frames,) str: each frame's gesture, ``""`` outside every segment."""

    @property
    def n_frames(self) -> int:
        return len(self.kinematics)

    @property
    def fps(self) -> float:
        return float(self.row["fps"])

    def labels(self) -> dict[str, object]:
        """The trial's labels as plain Python values (for attributes and metadata)."""
        values: dict[str, object] = {key: _plain(self.row[key]) for key in (*LABELS, *FOLDS)}
        values["grs_scores"] = [int(score) for score in self.row["grs_scores"]]
        return values


def _plain(value: object) -> object:
    return value.item() if isinstance(value, np.generic) else value


def select_trials(store: Store, tasks: tuple[str, ...] | None, cameras: tuple[str, ...] = ()) -> list[str]:
    """The trials of ``tasks`` (every task when None), by task then name; each must have ``cameras``."""
    chosen = store.select_tasks(tasks)
    rows = store.trials[store.trials["task"].isin(chosen)].sort_values(["task", "trial"])
    if rows.empty:
        raise SurgemeError(f"store {store.root} has no trials of {', '.join(chosen)}")
    for trial, row in rows.iterrows():
        lacking = [camera for camera in cameras if camera not in row["cameras"]]
        if lacking:
            raise SurgemeError(
                f"{store.path(trial)}: no {'/'.join(lacking)} camera (ingest it with --cameras both, or "
                "export --cameras left)"
            )
    return list(rows.index)


def read_trial(store: Store, name: str) -> Trial:
    """The trial's kinematics (float32) and per-frame gestures."""
    kinematics = store.kinematics(name).astype(np.float32)
    segments = store.segments[store.segments["trial"] == name]
    gestures = frame_labels(np.arange(len(kinematics)), segments).astype(str)
    return Trial(name, store.trials.loc[name], kinematics, gestures)


def check_folder(out: Path) -> None:
    """OUT can take a folder export: new, an empty folder, or an earlier export (refused otherwise)."""
    if out.exists() and not out.is_dir():
        raise SurgemeError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise SurgemeError(
            f"{out}: folder is not empty and was not written by surgeme export; choose another"
        )
    check_writable(out.parent)


def check_file(out: Path) -> None:
    """OUT can take a file export: not a folder, and its folder writable."""
    if out.is_dir():
        raise SurgemeError(f"{out}: is a folder; give the export's file name (e.g. jigsaws.h5)")
    check_writable(out.parent)


def remove_leftovers(out: Path) -> None:
    """Remove the temporaries that killed exports to ``out`` left beside it (their writers are dead)."""
    remove_abandoned(p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.tmp"))


@contextmanager
def folder_output(out: Path, description: dict) -> Iterator[Path]:
    """A temporary folder to write the export into; when the block succeeds it becomes ``out`` (an
    earlier export there is replaced whole), with the marker file holding ``description``."""
    check_folder(out)
    remove_leftovers(out)
    temporary = temporary_path(out)
    temporary.mkdir()
    try:
        yield temporary
        marker = {"written_by": f"surgeme export {surgeme.__version__}", **description}
        (temporary / MARKER).write_text(json.dumps(marker, indent=1) + "\n")
        _replace_folder(out, temporary)
    finally:
        shutil.rmtree(temporary, ignore_errors=True)


def _replace_folder(out: Path, new: Path) -> None:
    """Rename ``new`` to ``out``; an earlier export at ``out`` goes first (an empty folder is replaced)."""
    old = None
    if out.is_dir() and any(out.iterdir()):
        old = temporary_path(out)
        os.replace(out, old)
    try:
        os.replace(new, out)
    except OSError:
        if old is not None:
            os.replace(old, out)  # put the earlier export back
        raise
    fsync_dir(out.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextmanager
def interrupts_between_writes() -> Iterator[Callable[[], None]]:
    """Hold Ctrl-C and SIGTERM until the block calls the function it is given (between two writes), which
    then raises what the handlers in place would have raised (``KeyboardInterrupt``, the command line's
    ``Terminated``).

    h5py runs code in weakref callbacks, and Python drops an exception that a signal handler raises there:
    without this an interrupt would often be lost and the export would run on.
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    handlers = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
    handlers = {number: handler for number, handler in handlers.items() if callable(handler)}
    pending: list[tuple[int, object]] = []

    def hold(number: int, frame: object) -> None:
        pending.append((number, frame))

    def deliver() -> None:
        if pending:
            number, frame = pending.pop(0)
            handlers[number](number, frame)

    for number in handlers:
        signal.signal(number, hold)
    try:
        yield deliver
        deliver()
    finally:
        for number, handler in handlers.items():
            signal.signal(number, handler)
