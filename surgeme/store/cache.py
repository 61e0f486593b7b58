"""The decoded cache: each trial's flow fields, kinematics and (when asked for) grayscale frames, decoded
once from the store and kept where a window's 25 fields are quick to read.

One entry per trial, ``<store>/.cache/<trial>-<key>/`` (or under ``cache_dir`` for a store the user
cannot write), shared by every selection of tasks: a run on all tasks and one on Suturing alone read the
same Suturing entries. The key hashes the trial's file (size, modification time) and its row in the
index, so a re-ingested trial gets a new entry and the one it supersedes is removed; the other trials'
entries stay. An entry holds ``kinematics.npy`` (n_frames, 76) float32, ``flow-<camera>.pack`` (a frame
pack of the quantised (2, H, W) uint16 fields, ``surgeme.store.frame_pack``) and, for learners that read
the video, ``image-<camera>.pack`` ((H, W) uint8 frames at the flow's size). Each field is compressed
on its own, so the cache takes about the store's flow bytes on disk (the uncompressed fields would take
five times that) while a window still costs only its own 25 fields to read.

One process builds at a time (the cache folder's ``WriterLock``: a second one waits, then finds the
entries built), never while ingest is writing the store. Every file is written under a temporary name
and renamed into place when complete: a killed build leaves no half file, and the next build removes
the temporary files of a dead one. Every read from the store checks chunk CRCs, and every field in the
cache carries a checksum, so the cache never holds silently damaged data. Caches of earlier versions (one
folder of uncompressed memory maps per selection) are removed when an entry is built.
"""

from __future__ import annotations

import errno
import hashlib
import json
import logging
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from surgeme.console import progress as show_progress
from surgeme.disk import check_free, format_bytes
from surgeme.errors import SurgemeError
from surgeme.files import atomic_path
from surgeme.locks import WriterLock, held_by_other
from surgeme.store.format import flow_topic
from surgeme.store.frame_pack import FramePack, write_pack
from surgeme.store.mcap_reader import topic_bytes
from surgeme.store.store import Store
from surgeme.vocabulary import N_KINEMATICS

log = logging.getLogger(__name__)

CACHE_VERSION = 2
CACHE_FOLDER = ".cache"
_KINEMATICS = "kinematics.npy"
_EARLIER_SETTINGS = "settings.json"
"""The file that marks a cache folder of version 1."""
FLOW_MARGIN = 1.05
"""Frame packs at zstd level 1 against the store's chunks at level 3 (0.98-1.03 measured)."""


class TrialCache:
    """The cache entries of a selection of trials, in name order.

    ``trials`` has one row per trial (``trial``, ``task``, ``surgeon``, ``n_frames`` and
    ``kinematics_offset``, its first row in ``kinematics``); ``kinematics`` is every trial's kinematics
    concatenated, (total frames, 76) float32, in memory; ``flow[i][c]`` and ``image[i][c]`` are trial i's
    frame packs for camera c."""

    def __init__(self, folders: list[Path], trials: pd.DataFrame, cameras: tuple[str, ...], images: bool):
        self.folders = folders
        self.cameras = cameras
        n_frames = trials["n_frames"].to_numpy(np.int64)
        self.trials = trials.assign(kinematics_offset=np.concatenate([[0], np.cumsum(n_frames)[:-1]]))
        self.kinematics = np.concatenate([np.load(folder / _KINEMATICS) for folder in folders])
        self.flow = [[FramePack(folder / _pack("flow", c)) for c in cameras] for folder in folders]
        self.image = (
            [[FramePack(folder / _pack("image", c)) for c in cameras] for folder in folders]
            if images
            else None
        )

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) of the cached flow."""
        height, width = self.flow[0][0].shape[-2:]
        return width, height

    @property
    def nbytes(self) -> int:
        """The entries' bytes on disk."""
        return sum(p.stat().st_size for folder in self.folders for p in folder.iterdir())

    def positions(self, windows: pd.DataFrame) -> np.ndarray:
        """Each window's trial as a position in ``trials`` (and in ``flow`` and ``image``)."""
        index = pd.Index(self.trials["trial"])
        positions = index.get_indexer(windows["trial"])
        if (positions < 0).any():
            missing = sorted(set(windows["trial"]) - set(index))
            raise KeyError(f"trials not in the cache: {missing[:3]}")
        return positions


def entry_key(store: Store, trial: str) -> str:
    """The name of ``trial``'s entry: its name and a hash of its file and its index row."""
    stat = store.existing(trial).stat()
    row = store.trials.loc[trial]
    described = [CACHE_VERSION, trial, stat.st_size, stat.st_mtime_ns]
    described += [str(row[c]) for c in ("n_frames", "height", "width", "cameras") if c in row.index]
    return f"{trial}-{hashlib.sha256(json.dumps(described).encode()).hexdigest()[:16]}"


def cache_folder(store: Store, cache_dir: Path | str | None = None) -> Path:
    """Where a store's caches live: ``cache_dir`` when given, else ``<store>/.cache``."""
    return Path(cache_dir) if cache_dir is not None else store.root / CACHE_FOLDER


def open_cache(
    store: Store,
    tasks: Iterable[str] | None = None,
    cameras: tuple[str, ...] = ("left",),
    *,
    images: bool = False,
    cache_dir: Path | str | None = None,
    progress: bool = True,
    ignore_free_space: bool = False,
) -> TrialCache:
    """The cache of these tasks' trials (``images``: with the grayscale video frames), building the
    entries that are missing: refused at once when they would not fit the free disk (``cache_need``),
    unless ``ignore_free_space``."""
    tasks = store.select_tasks(tasks)
    names = sorted(store.trials.index[store.trials["task"].isin(tasks)])
    cameras = store.check_cameras(tuple(cameras), names)
    rows = store.trials.loc[names]
    sizes = set(zip(rows["height"], rows["width"], strict=True))
    if len(sizes) != 1:
        raise SurgemeError(f"trials of different sizes {sorted(sizes)} cannot share a cache")
    folder = cache_folder(store, cache_dir)
    entries = [folder / entry_key(store, name) for name in names]
    wanted = [_KINEMATICS] + [_pack(kind, c) for kind in ("flow", "image")[: 1 + images] for c in cameras]
    todo = [(name, entry) for name, entry in zip(names, entries, strict=True) if _missing(entry, wanted)]
    if todo:
        _build(store, folder, todo, cameras, images, progress, ignore_free_space)
    table = rows[["trial", "task", "surgeon", "n_frames"]].reset_index(drop=True)
    return TrialCache(entries, table, cameras, images)


def cache_need(store: Store, trials: Iterable[str], cameras: tuple[str, ...], images: bool) -> float:
    """The bytes the cache entries of ``trials`` will take: the store's compressed flow chunks (frame
    packs take within a few percent of them), the float32 kinematics and, with ``images``, the grayscale
    frames at half their raw bytes (what zstd gives on endoscope video)."""
    need = 0.0
    for trial in trials:
        row = store.trials.loc[trial]
        n_frames, pixels = int(row["n_frames"]), int(row["height"]) * int(row["width"])
        flow = sum(topic_bytes(store.existing(trial), flow_topic(camera)) for camera in cameras)
        need += FLOW_MARGIN * flow + n_frames * N_KINEMATICS * 4
        if images:
            need += 0.5 * n_frames * pixels * len(cameras)
    return need


def _pack(kind: str, camera: str) -> str:
    return f"{kind}-{camera}.pack"


def _missing(entry: Path, wanted: list[str]) -> list[str]:
    return [name for name in wanted if not (entry / name).is_file()]


def _build(
    store: Store,
    folder: Path,
    todo: list[tuple[str, Path]],
    cameras: tuple[str, ...],
    images: bool,
    progress: bool,
    ignore_free_space: bool,
) -> None:
    """Build the missing files of these entries, one process at a time."""
    writer = held_by_other(store.root)
    if writer is not None:
        raise SurgemeError(f"{store.root}: the store is being written by {writer}; wait for it to finish")
    need = cache_need(store, [name for name, _ in todo], cameras, images)
    log.info(f"caching {len(todo)} trial(s): about {format_bytes(need)} in {folder}")
    check_free(folder, need, "the decoded cache", ignore=ignore_free_space)
    try:
        lock = WriterLock(folder, "cache", wait=True)
        lock.acquire()
    except OSError as error:
        if error.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise
        raise SurgemeError(
            f"{error.filename or folder}: cannot write the decoded cache there ({error.strerror}); "
            "choose a folder for it with --cache-dir"
        ) from None
    try:
        n_fields = sum(int(store.trials.loc[name, "n_frames"]) - 1 for name, _ in todo) * len(cameras)
        bar = show_progress(n_fields, "caching flow", "fields", enabled=progress)
        for name, entry in todo:  # another process may have built some while this one waited
            _build_entry(store, name, entry, cameras, images, bar)
            _remove_superseded(folder, name, entry)
        bar.close()
        _remove_earlier_versions(folder)
    finally:
        lock.release()


def _build_entry(store: Store, trial: str, entry: Path, cameras: tuple[str, ...], images: bool, bar) -> None:
    entry.mkdir(parents=True, exist_ok=True)
    row = store.trials.loc[trial]
    height, width = int(row["height"]), int(row["width"])
    if not (entry / _KINEMATICS).is_file():
        with atomic_path(entry / _KINEMATICS) as temporary, open(temporary, "wb") as stream:
            np.save(stream, store.kinematics(trial).astype(np.float32))
    for camera in cameras:
        if not (entry / _pack("flow", camera)).is_file():
            write_pack(
                entry / _pack("flow", camera),
                _counted(store.iter_flow(trial, camera), bar),
                (2, height, width),
                np.uint16,
            )
        else:
            bar.update(int(row["n_frames"]) - 1)
        if images and not (entry / _pack("image", camera)).is_file():
            frames = store.gray_frames(trial, camera, (width, height))
            write_pack(entry / _pack("image", camera), iter(frames), (height, width), np.uint8)


def _counted(fields: Iterable[np.ndarray], bar) -> Iterable[np.ndarray]:
    for field in fields:
        yield field
        bar.update()


def _remove_superseded(folder: Path, trial: str, entry: Path) -> None:
    """Drop the entries of ``trial`` made from earlier contents of its file."""
    for other in folder.glob(f"{trial}-*"):
        if other != entry and other.is_dir() and other.name.rsplit("-", 1)[0] == trial:
            shutil.rmtree(other, ignore_errors=True)


def _remove_earlier_versions(folder: Path) -> None:
    """Drop caches of earlier versions, which no surgeme of this version reads."""
    for other in folder.iterdir():
        if not other.name.startswith(".") and (other / _EARLIER_SETTINGS).is_file():
            shutil.rmtree(other, ignore_errors=True)
