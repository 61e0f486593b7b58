"""The decoded cache: every selected trial's quantised flow and kinematics in one memory-mapped TensorDict.

Built once per (store contents, tasks, cameras) under ``<store>/.cache/<key>/``, where the key hashes the
store's tables, the trials' file sizes and times and the settings; any change to the store gives a new key,
so a stale cache is never read. It is built in a temporary folder and renamed into place, so a killed build
leaves no half cache behind; building a new cache removes the caches it supersedes (same tasks and cameras,
older store contents).

Layout: ``data`` holds ``flow`` (total flow fields, 2 per camera, H, W) uint16 (the store's quantisation,
cameras stacked along channels) and ``kinematics`` (total frames, 76) float32, trials concatenated in name
order; ``trials.parquet`` gives each trial's row offsets. Flow stays quantised: casting to float happens on
the training device.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDict
from tqdm import tqdm

from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import N_KINEMATICS
from surgeme.store.store import Store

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


def cache_key(store: Store, tasks: Iterable[str] | None, cameras: str) -> tuple[str, dict]:
    """The cache folder name for these settings and the settings it records."""
    tasks = store.select_tasks(tasks)
    names = _trial_names(store, tasks)
    settings = {
        "version": CACHE_VERSION,
        "tasks": tasks,
        "cameras": list(store.check_cameras(cameras)),
        "store": store.fingerprint(names),
    }
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:20], settings


def open_cache(
    store: Store, tasks: Iterable[str] | None = None, cameras: str = "left", *, progress: bool = True
) -> TrialCache:
    """The cache for these settings, built first if it does not exist yet."""
    key, settings = cache_key(store, tasks, cameras)
    folder = store.root / CACHE_FOLDER
    final = folder / key
    if not (final / _SETTINGS).is_file():
        folder.mkdir(exist_ok=True)
        _remove_abandoned(folder)
        temporary = folder / f".tmp-{key}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            _build(store, settings, temporary, progress)
            os.rename(temporary, final)
        except OSError:
            if not (final / _SETTINGS).is_file():
                raise
        finally:
            shutil.rmtree(temporary, ignore_errors=True)
        _remove_superseded(folder, key, settings)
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
    meta = TensorDict({k: torch.empty(s, dtype=d, device="meta") for k, (s, d) in shape.items()}, [])
    data = meta.memmap_like(folder / "data")
    flow = data["flow"].numpy()
    kinematics = data["kinematics"].numpy()
    bar = tqdm(
        total=int(flow_offsets[-1]) * len(cameras), unit="field", desc="caching flow", disable=not progress
    )
    for index, trial in enumerate(names):
        kinematics[kinematics_offsets[index] : kinematics_offsets[index + 1]] = store.kinematics(trial)
        for channel, camera in enumerate(cameras):
            start = int(flow_offsets[index])
            for row, field in enumerate(store.iter_flow(trial, camera), start=start):
                flow[row, 2 * channel : 2 * channel + 2] = field
                bar.update()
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


def _remove_abandoned(folder: Path) -> None:
    """Delete half-built caches whose building process is gone (killed before it could clean up)."""
    for other in folder.glob(".tmp-*"):
        pid = other.name.rsplit("-", 2)[-2]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(other, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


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
