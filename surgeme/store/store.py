"""Open an MCAP store written by ``surgeme ingest``: its trial and segment tables, and per-trial reads.

The store is ``<root>/index.parquet`` (one row per trial), ``<root>/segments.parquet`` (one row per
gesture segment) and one MCAP file per trial. Reading flow or kinematics touches only that topic's chunks
(ingest groups chunks by topic), never the video.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pandas as pd
from mcap.exceptions import McapError

from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import N_KINEMATICS
from surgeme.store.mcap_reader import iter_quantised_flow, read_kinematics
from surgeme.store.schemas import FLOW_LAYOUT, INDEX_FILE, SEGMENTS_FILE, TOPIC_KINEMATICS, flow_topic

CAMERA_CHOICES: dict[str, tuple[str, ...]] = {"left": ("left",), "both": ("left", "right")}
"""``--cameras`` value -> the cameras whose flow is stacked, in channel order."""


class Store:
    """A store on disk. ``trials`` is ``index.parquet`` indexed by trial name, ``segments`` its segments."""

    def __init__(self, root: Path, trials: pd.DataFrame, segments: pd.DataFrame) -> None:
        self.root = root
        self.trials = trials
        self.segments = segments

    def tasks(self) -> list[str]:
        return sorted(self.trials["task"].unique())

    def select_tasks(self, tasks: Iterable[str] | None) -> list[str]:
        """The requested tasks, checked against the store (all of its tasks when ``tasks`` is None)."""
        if tasks is None:
            return self.tasks()
        tasks = sorted(set(tasks))
        missing = [t for t in tasks if t not in self.tasks()]
        if missing:
            raise SurgemeError(
                f"store {self.root} has no task {', '.join(missing)} (it has {', '.join(self.tasks())})"
            )
        return tasks

    def check_cameras(self, cameras: str) -> tuple[str, ...]:
        """The camera names for a ``--cameras`` value, checked against every trial of the store."""
        if cameras not in CAMERA_CHOICES:
            raise SurgemeError(f"--cameras must be one of {', '.join(CAMERA_CHOICES)}, not {cameras!r}")
        names = CAMERA_CHOICES[cameras]
        lacking = [t for t, row in self.trials.iterrows() if not set(names) <= set(row["cameras"])]
        if lacking:
            raise SurgemeError(f"store {self.root}: trial {lacking[0]} has no {'/'.join(names)} flow")
        return names

    def path(self, trial: str) -> Path:
        return self.root / self.trials.loc[trial, "file"]

    def fingerprint(self, trials: Iterable[str]) -> str:
        """A hash that changes whenever the tables or any of these trials' files change."""
        digest = hashlib.sha256()
        for name in (INDEX_FILE, SEGMENTS_FILE):
            digest.update((self.root / name).read_bytes())
        for trial in sorted(trials):
            stat = self.path(trial).stat()
            digest.update(f"{trial}:{stat.st_size}:{stat.st_mtime_ns}".encode())
        return digest.hexdigest()

    def kinematics(self, trial: str) -> np.ndarray:
        """The trial's kinematics, (n_frames, 76) float64, row i = frame i."""
        n_frames = int(self.trials.loc[trial, "n_frames"])
        try:
            rows = read_kinematics(self.path(trial))
        except (OSError, McapError, ValueError) as error:
            raise SurgemeError(f"{self.path(trial)}: cannot read {TOPIC_KINEMATICS} ({error})") from None
        if rows.shape != (n_frames, N_KINEMATICS):
            raise SurgemeError(f"{self.path(trial)}: {len(rows)} kinematics rows, index says {n_frames}")
        return rows

    def iter_flow(self, trial: str, camera: str = "left") -> Iterator[np.ndarray]:
        """The quantised flow fields (2, H, W) uint16 in frame order, one at a time."""
        row = self.trials.loc[trial]
        n_flow, shape = int(row["n_frames"]) - 1, (2, int(row["height"]), int(row["width"]))
        expected = 0
        for frame, field in self._quantised_flow(trial, camera):
            if frame >= n_flow:
                continue
            if frame != expected or field.shape != shape:
                raise SurgemeError(
                    f"{self.path(trial)}: flow message at frame {frame} is not frame {expected} "
                    f"of shape {shape} ({FLOW_LAYOUT})"
                )
            expected += 1
            yield field
        if expected != n_flow:
            raise SurgemeError(f"{self.path(trial)}: {flow_topic(camera)} has {expected} of {n_flow} frames")

    def flow_at(self, trial: str, frames: Iterable[int], camera: str = "left") -> np.ndarray:
        """Only the given flow fields, (len(frames), 2, H, W) uint16, seeking by log time in the file."""
        row = self.trials.loc[trial]
        wanted = {int(frame): i for i, frame in enumerate(frames)}
        out = np.empty((len(wanted), 2, int(row["height"]), int(row["width"])), dtype=np.uint16)
        found = 0
        for frame, field in self._quantised_flow(trial, camera, min(wanted), max(wanted) + 1):
            if frame in wanted:
                out[wanted[frame]] = field
                found += 1
        if found != len(wanted):
            raise SurgemeError(f"{self.path(trial)}: {flow_topic(camera)} lacks some requested frames")
        return out

    def _quantised_flow(
        self, trial: str, camera: str, start: int = 0, stop: int | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        path = self.path(trial)
        try:
            yield from iter_quantised_flow(path, camera, start, stop)
        except (OSError, McapError, ValueError) as error:
            raise SurgemeError(f"{path}: cannot read {flow_topic(camera)} ({error})") from None


def open_store(path: Path | str) -> Store:
    """Open the store at ``path``; a folder that is not a store is a ``SurgemeError``."""
    root = Path(path)
    if not (root / INDEX_FILE).is_file() or not (root / SEGMENTS_FILE).is_file():
        raise SurgemeError(f"{root} is not a surgeme store (no {INDEX_FILE} and {SEGMENTS_FILE})")
    try:
        trials = pd.read_parquet(root / INDEX_FILE)
        segments = pd.read_parquet(root / SEGMENTS_FILE)
    except (OSError, ValueError) as error:
        raise SurgemeError(f"{root}: unreadable store tables ({error})") from None
    trials = trials.set_index("trial", drop=False).rename_axis(None)
    trials["cameras"] = trials["cameras"].map(list)
    return Store(root, trials, segments)
