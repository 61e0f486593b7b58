"""The decoded cache: every selected trial's quantised flow and kinematics in one memory-mapped TensorDict.

Built once per (store contents, tasks, cameras) under ``<store>/.cache/<key>/`` (or ``<cache_dir>/<key>/``
for a store the user cannot write), where the key hashes the store's tables, the trials' file sizes and
times and the settings; any change to the store gives a new key, so a stale cache is never read. One
process builds at a time (the cache folder's ``WriterLock``: a second one waits, then finds the cache
built), never while ingest is writing the store, in a temporary folder renamed into place when complete:
a killed build leaves no half cache, and the next build removes the temporary folder of a dead one. The
memory-mapped files get their disk blocks before they are written (``reserve``), so a full disk is an
error naming the file, never a SIGBUS; a reader maps only a finished cache, which is never written again
(a changed store gets a new key and folder, and superseded caches are unlinked, not truncated).
Building a new cache removes the caches it supersedes (same tasks and cameras, older store contents).
Every read from the store checks chunk CRCs, so the cache never holds silently damaged data.

Layout: ``data`` holds ``flow`` (total flow fields, 2 per camera, H, W) uint16 (the store's quantisation,
cameras stacked along channels), ``kinematics`` (total frames, 76) float32 and, when asked for,
``image`` (total frames, cameras, H, W) uint8: each video frame in grayscale at the flow's size, trials
concatenated in name order; ``trials.parquet`` gives each trial's row offsets. Flow stays quantised:
casting to float happens on the training device.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDict

from surgeme.console import progress as show_progress
from surgeme.errors import SurgemeError
from surgeme.files import temporary_path
from surgeme.locks import WriterLock, held_by_other
from surgeme.store.store import Store
from surgeme.vocabulary import N_KINEMATICS

CACHE_VERSION = 1
CACHE_FOLDER = ".cache"
_SETTINGS = "settings.json"


class TrialCache:
    """An opened cache: ``data`` (the memory-mapped TensorDict) and ``trials`` (offsets per trial name)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.data = TensorDict.load_memmap(root / "data")
        self.trials = (
            pd.read_parquet(root / "trials.parquet").set_index("trial", drop=False).rename_axis(None)
        )
        self.settings = json.loads((root / _SETTINGS).read_text())

    @property
    def frame_size(self) -> tuple[int, int]:
        """(height, width) of the cached flow."""
        return tuple(self.data["flow"].shape[-2:])

    def offsets(self, windows: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
        """Row of each window's first flow field and first kinematics row in ``data``."""
        missing = sorted(set(windows["trial"]) - set(self.trials.index))
        if missing:
            raise KeyError(f"trials not in the cache: {missing[:3]}")
        trials = self.trials.loc[windows["trial"]]
        start = windows["start_frame"].to_numpy(np.int64)
        return trials["flow_offset"].to_numpy() + start, trials["kinematics_offset"].to_numpy() + start


def cache_key(
    store: Store, tasks: Iterable[str] | None, cameras: tuple[str, ...], images: bool = False
) -> tuple[str, dict]:
    """The cache folder name for these settings and the settings it records."""
    tasks = store.select_tasks(tasks)
    names = _trial_names(store, tasks)
    settings = {
        "version": CACHE_VERSION,
        "tasks": tasks,
        "cameras": list(store.check_cameras(cameras, names)),
        "images": images,
        "store": store.fingerprint(names),
    }
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:20], settings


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
) -> TrialCache:
    """The cache for these settings (``images``: with the grayscale video frames), built if it is not yet."""
    key, settings = cache_key(store, tasks, cameras, images)
    folder = cache_folder(store, cache_dir)
    final = folder / key
    if (final / _SETTINGS).is_file():
        return TrialCache(final)
    writer = held_by_other(store.root)
    if writer is not None:
        raise SurgemeError(f"{store.root}: the store is being written by {writer}; wait for it to finish")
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
        if not (final / _SETTINGS).is_file():  # another process may have built it while we waited
            temporary = temporary_path(final)
            try:
                _build(store, settings, temporary, progress)
                os.rename(temporary, final)
            finally:
                shutil.rmtree(temporary, ignore_errors=True)
            _remove_superseded(folder, key, settings)
    finally:
        lock.release()
    return TrialCache(final)


def _trial_names(store: Store, tasks: list[str]) -> list[str]:
    return sorted(store.trials.index[store.trials["task"].isin(tasks)])


def _build(store: Store, settings: dict, folder: Path, progress: bool) -> None:
    names = _trial_names(store, settings["tasks"])
    cameras = settings["cameras"]
    rows = store.trials.loc[names]
    n_frames = rows["n_frames"].to_numpy(np.int64)
    flow_offsets = np.concatenate([[0], np.cumsum(n_frames - 1)])
    kinematics_offsets = np.concatenate([[0], np.cumsum(n_frames)])
    sizes = set(zip(rows["height"], rows["width"], strict=True))
    if len(sizes) != 1:
        raise SurgemeError(f"trials of different sizes {sorted(sizes)} cannot share a cache")
    height, width = sizes.pop()
    shape = {
        "flow": ((int(flow_offsets[-1]), 2 * len(cameras), int(height), int(width)), torch.uint16),
        "kinematics": ((int(kinematics_offsets[-1]), N_KINEMATICS), torch.float32),
    }
    if settings.get("images"):
        shape["image"] = ((int(kinematics_offsets[-1]), len(cameras), int(height), int(width)), torch.uint8)
    meta = TensorDict({k: torch.empty(s, dtype=d, device="meta") for k, (s, d) in shape.items()}, [])
    data = meta.memmap_like(folder / "data")
    reserve(folder / "data", folder.parent)
    flow = data["flow"].numpy()
    kinematics = data["kinematics"].numpy()
    image = data["image"].numpy() if "image" in shape else None
    bar = show_progress(int(flow_offsets[-1]) * len(cameras), "caching flow", "fields", enabled=progress)
    for index, trial in enumerate(names):
        kinematics[kinematics_offsets[index] : kinematics_offsets[index + 1]] = store.kinematics(trial)
        for channel, camera in enumerate(cameras):
            start = int(flow_offsets[index])
            for row, field in enumerate(store.iter_flow(trial, camera), start=start):
                flow[row, 2 * channel : 2 * channel + 2] = field
                bar.update()
            if image is not None:
                first = int(kinematics_offsets[index])
                image[first : first + n_frames[index], channel] = store.gray_frames(
                    trial, camera, (width, height)
                )
    bar.close()
    pd.DataFrame(
        {
            "trial": names,
            "task": rows["task"].to_numpy(),
            "surgeon": rows["surgeon"].to_numpy(),
            "n_frames": n_frames,
            "flow_offset": flow_offsets[:-1],
            "kinematics_offset": kinematics_offsets[:-1],
        }
    ).to_parquet(folder / "trials.parquet")
    (folder / _SETTINGS).write_text(json.dumps(settings, indent=1))


def reserve(folder: Path, where: Path) -> None:
    """Give the memory-mapped files in ``folder`` their disk blocks before anything is written through the
    mapping. The files start sparse: on a full disk, writing a page of one kills the process with SIGBUS
    instead of raising, whereas reserving the blocks fails here with an OSError (ENOSPC) naming ``where``
    (the cache folder, not its temporary)."""
    for path in sorted(folder.glob("*.memmap")):
        fd = os.open(path, os.O_RDWR)
        try:
            if hasattr(os, "posix_fallocate"):
                os.posix_fallocate(fd, 0, os.fstat(fd).st_size)
        except OSError as error:
            raise OSError(error.errno, f"{error.strerror} for the decoded cache", str(where)) from None
        finally:
            os.close(fd)


def _remove_superseded(folder: Path, key: str, settings: dict) -> None:
    """Drop caches of the same tasks and cameras built from older store contents."""
    for other in folder.iterdir():
        if other.name == key or other.name.startswith("."):
            continue
        try:
            recorded = json.loads((other / _SETTINGS).read_text())
        except (OSError, ValueError):
            continue
        if recorded.get("tasks") == settings["tasks"] and recorded.get("cameras") == settings["cameras"]:
            shutil.rmtree(other, ignore_errors=True)
