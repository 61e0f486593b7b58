"""Open a store written by ``surgeme ingest``: its tables, and per-trial reads of kinematics and flow.

The store is one MCAP file per trial beside ``index.parquet``, ``segments.parquet``, ``stats.parquet``
and ``info.json`` (``surgeme.store.format``). A store of another format version is refused in one line.
Reading flow or kinematics touches only that topic's chunks (ingest groups chunks by topic), never the
video, and checks their CRCs: a damaged file is an error naming it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from surgeme.errors import SurgemeError
from surgeme.files import is_temporary
from surgeme.store.format import (
    FLOW_LAYOUT,
    INDEX_FILE,
    INDEX_SCHEMA,
    INFO_FILE,
    SEGMENTS_FILE,
    STORE_FORMAT,
    StoreInfo,
    flow_topic,
    image_topic,
)
from surgeme.store.mcap_reader import REINGEST, damaged, iter_images, iter_quantised_flow, read_kinematics
from surgeme.vocabulary import N_KINEMATICS


def store_files(store: Path | str) -> list[Path]:
    """Every complete trial file of the store (never another writer's temporary file)."""
    return sorted(p for p in Path(store).glob("*/*.mcap") if not is_temporary(p))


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

    def check_cameras(self, cameras: tuple[str, ...], trials: Iterable[str] | None = None) -> tuple[str, ...]:
        """``cameras``, checked against every trial (of ``trials``, or of the store) that must have them."""
        rows = self.trials if trials is None else self.trials.loc[list(trials)]
        lacking = [t for t, row in rows.iterrows() if not set(cameras) <= set(row["cameras"])]
        if lacking:
            raise SurgemeError(
                f"store {self.root}: trial {lacking[0]} has no {'/'.join(cameras)} flow "
                "(ingest it with --cameras both)"
            )
        return tuple(cameras)

    def path(self, trial: str) -> Path:
        return self.root / self.trials.loc[trial, "file"]

    def existing(self, trial: str) -> Path:
        """The trial's file, or the one-line error for a file the index lists but the disk lacks."""
        path = self.path(trial)
        if not path.is_file():
            raise SurgemeError(f"{path}: listed in {INDEX_FILE} but missing; {REINGEST}")
        return path

    def identity(self) -> str:
        """A hash of what the store's windows are made of (its index and segments tables): two stores, or
        one store before and after a re-ingest that changed a trial, have different identities."""
        digest = hashlib.sha256()
        for name in (INDEX_FILE, SEGMENTS_FILE):
            digest.update((self.root / name).read_bytes())
        return digest.hexdigest()[:16]

    def fingerprint(self, trials: Iterable[str]) -> str:
        """A hash that changes whenever the tables or any of these trials' files change."""
        digest = hashlib.sha256()
        for name in (INDEX_FILE, SEGMENTS_FILE):
            digest.update((self.root / name).read_bytes())
        for trial in sorted(trials):
            stat = self.existing(trial).stat()
            digest.update(f"{trial}:{stat.st_size}:{stat.st_mtime_ns}".encode())
        return digest.hexdigest()

    def kinematics(self, trial: str) -> np.ndarray:
        """The trial's kinematics, (n_frames, 76) float64, row i = frame i."""
        n_frames = int(self.trials.loc[trial, "n_frames"])
        rows = read_kinematics(self.existing(trial))  # a damaged file is a SurgemeError naming it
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

    def gray_frames(self, trial: str, camera: str, size: tuple[int, int]) -> np.ndarray:
        """The trial's video frames in grayscale at ``size`` (width, height): (n_frames, H, W) uint8."""
        from surgeme.store.flow import flow_gray  # OpenCV, loaded only where frames are decoded

        path = self.existing(trial)
        n_frames = int(self.trials.loc[trial, "n_frames"])
        out = np.empty((n_frames, size[1], size[0]), np.uint8)
        try:
            count = 0
            for frame, image in iter_images(path, camera):
                if frame < n_frames:
                    out[frame] = flow_gray(image, size)
                    count += 1
        except SurgemeError:
            raise
        except Exception as error:  # whatever OpenCV raises on a frame the decoder made of damaged bytes
            raise damaged(path, image_topic(camera), error) from None
        if count != n_frames:
            raise SurgemeError(f"{path}: {image_topic(camera)} has {count} of {n_frames} frames; {REINGEST}")
        return out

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
        yield from iter_quantised_flow(self.existing(trial), camera, start, stop)


def read_info(root: Path | str) -> StoreInfo:
    """``STORE/info.json``'s record, checked to be of the format this surgeme reads."""
    root = Path(root)
    path = root / INFO_FILE
    if not (root / INDEX_FILE).is_file():
        raise SurgemeError(f"{root} is not a surgeme store (no {INDEX_FILE})")
    if not path.is_file():
        raise SurgemeError(
            f"{root}: no {INFO_FILE}: written by an older surgeme; run surgeme ingest to update it"
        )
    try:
        info = StoreInfo.from_dict(json.loads(path.read_text()), path)
    except (OSError, ValueError) as error:
        raise SurgemeError(f"{path}: unreadable store description ({error})") from None
    if info.format_version != STORE_FORMAT:
        raise SurgemeError(
            f"{root}: store format {info.format_version}, this surgeme reads format {STORE_FORMAT}; "
            "run surgeme ingest to rewrite it"
        )
    return info


def open_store(path: Path | str) -> Store:
    """Open the store at ``path``; a folder that is not a (current) store is a ``SurgemeError``."""
    root = Path(path)
    read_info(root)
    try:
        trials = pd.read_parquet(root / INDEX_FILE)
        segments = pd.read_parquet(root / SEGMENTS_FILE)
    except (OSError, ValueError) as error:
        raise SurgemeError(f"{root}: unreadable store tables ({' '.join(str(error).split())})") from None
    missing = [c for c in INDEX_SCHEMA.names if c not in trials.columns]
    if missing:
        raise SurgemeError(f"{root / INDEX_FILE}: not a store index (lacks {', '.join(missing)}); {REINGEST}")
    trials = trials.set_index("trial", drop=False).rename_axis(None)
    trials["cameras"] = trials["cameras"].map(list)
    return Store(root, trials, segments)


def describe_store(root: Path | str) -> str:
    """A human summary of a store: its info.json, in lines."""
    info = read_info(root)
    counts, window = info.counts, info.window
    lines = [f"store:     {root} (format {info.format_version}, surgeme {info.surgeme_version})"]
    lines.append(f"trials:    {counts.trials} ({', '.join(f'{t} {n}' for t, n in info.tasks.items())})")
    lines.append(f"frames:    {counts.frames} at {', '.join(f'{f:g}' for f in info.fps)} fps")
    lines.append(f"segments:  {counts.segments}")
    lines.append("topics:")
    lines += [f"  {topic}  {schema}" for topic, schema in info.topics.items()]
    for settings in info.settings:
        lines.append(f"settings of {settings.get('trials')} trial(s):")
        lines += [f"  {key}: {json.dumps(value)}" for key, value in settings.items() if key != "trials"]
    lines.append(f"window:    {window.frames} frames, every {window.stride}nd ({window.fields} fields)")
    return "\n".join(lines)
