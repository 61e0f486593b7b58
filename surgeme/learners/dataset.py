"""A store's windows as a PyTorch dataset: ``surgeme.open_dataset(store, tasks=..., size=..., policy=...)``.

One entry for Python users. The same windows and decoded cache serve two readers:

- ``WindowDataset`` is a map-style ``torch.utils.data.Dataset``: item ``i`` is a TensorDict of window
  ``i`` with its flow as float32 pixels a frame at the dataset's size, its kinematics, and its labels as
  indices (``gesture`` into ``dataset.gestures``, -1 where unlabelled; ``skill`` into ``SKILLS``;
  ``trial``, ``surgeon`` and ``task`` into ``dataset.trials``, ``dataset.surgeons`` and
  ``dataset.tasks``). ``transform`` is applied to each item; a ``DataLoader`` batches items into one
  TensorDict with PyTorch's default collation, in worker processes too. ``dataset.windows`` is the
  window table (one row per item, strings included), and ``dataset.splits("louo")`` the
  leave-one-user-out folds (``surgeme.protocols``) as index arrays for ``torch.utils.data.Subset``.
- ``dataset.buffer(batch_size)`` is the TorchRL replay buffer the trainer reads (``make_buffer``): whole
  batches gathered in a background thread, flow still quantised (``surgeme.store.to_device``
  dequantises it on the device).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDict
from torchrl.data import ReplayBuffer

from surgeme.learners.inputs import resize_flow
from surgeme.protocols import Split, make_splits
from surgeme.store import (
    DEFAULT_HOP,
    Store,
    WindowStorage,
    dequantise,
    make_buffer,
    make_windows,
    open_cache,
    open_store,
)
from surgeme.vocabulary import SKILLS, UNLABELLED

Transform = Callable[[TensorDict], TensorDict]


class WindowDataset(torch.utils.data.Dataset):
    """The windows of a store's trials; see the module docstring for what an item holds."""

    def __init__(
        self,
        store: Store,
        windows: pd.DataFrame,
        *,
        size: tuple[int, int] | None = None,
        cameras: tuple[str, ...] = ("left",),
        images: bool = False,
        transform: Transform | None = None,
        cache_dir: Path | str | None = None,
        progress: bool = True,
    ) -> None:
        self.store = store
        self.windows = windows.reset_index(drop=True)
        tasks = sorted(self.windows["task"].unique())
        self.cache = open_cache(store, tasks, cameras, images=images, cache_dir=cache_dir, progress=progress)
        self._storage = WindowStorage(self.cache, self.windows)
        self.size = size
        self.transform = transform
        self.gestures: list[str] = self._storage.gestures
        self.trials: list[str] = self._storage.trials
        self.surgeons: list[str] = sorted(self.windows["surgeon"].unique())
        self.tasks: list[str] = tasks
        self._labels = {
            "skill": _codes(self.windows["skill"], SKILLS),
            "surgeon": _codes(self.windows["surgeon"], self.surgeons),
            "task": _codes(self.windows["task"], self.tasks),
        }

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, index: int) -> TensorDict:
        if not -len(self) <= index < len(self):
            raise IndexError(f"window {index} of {len(self)}")
        index = int(index) % len(self)
        batch = self._storage.get([index])
        flow = dequantise(batch["flow"])
        if self.size is not None:
            flow = resize_flow(flow, self.size)
        item = {
            "flow": flow[0],
            "kinematics": batch["kinematics"][0],
            "gesture": batch["gesture"][0],
            "trial": batch["trial"][0],
            "start": batch["start"][0],
            "window": batch["window"][0],
        } | {name: torch.tensor(codes[index]) for name, codes in self._labels.items()}
        image = batch.get("image", None)
        if image is not None:
            item["image"] = image[0].float().div_(255)
        sample = TensorDict(item, batch_size=[])
        return self.transform(sample) if self.transform is not None else sample

    def splits(self, protocol: str = "louo") -> list[Split]:
        """The folds of ``protocol`` (``louo``, ``loso`` or ``random``) over the windows, checked for
        leakage: each ``Split`` has ``train`` and ``test`` index arrays (for ``Subset``)."""
        labels = self.windows["gesture"].to_numpy()
        return make_splits(protocol, self.windows, labels)[0]

    def buffer(self, batch_size: int, **options) -> ReplayBuffer:
        """The trainer's TorchRL replay buffer over the same windows (``surgeme.store.make_buffer``'s
        options: ``seed``, ``shuffle``, ``rank``, ``world``, ``prefetch``, ...)."""
        return make_buffer(self.cache, self.windows, batch_size=batch_size, **options)


def _codes(values: pd.Series, names: Iterable[str]) -> np.ndarray:
    lookup = {name: i for i, name in enumerate(names)}
    return values.map(lambda value: lookup.get(value, -1)).to_numpy(np.int64)


def open_dataset(
    store: Store | Path | str,
    tasks: Iterable[str] | None = None,
    *,
    policy: str = "segment",
    hop: int = DEFAULT_HOP,
    size: tuple[int, int] | None = None,
    cameras: tuple[str, ...] = ("left",),
    images: bool = False,
    labelled_only: bool = False,
    transform: Transform | None = None,
    cache_dir: Path | str | None = None,
    progress: bool = True,
) -> WindowDataset:
    """The windows of ``store``'s ``tasks`` (all when None) as a ``WindowDataset``.

    ``policy``/``hop``: which windows (``surgeme.store.make_windows``: the first 50 frames of each
    gesture segment, or one every ``hop`` frames); ``size``: the flow's (width, height), the store's when
    None (area-resized, vectors scaled to the new pixels); ``cameras``: ``("left",)`` or
    ``("left", "right")`` (flow channels u, v per camera); ``images``: also the grayscale frames;
    ``labelled_only``: drop sliding windows whose centre lies in no gesture segment. The decoded cache is
    built on first use (``cache_dir`` for a store you cannot write).
    """
    store = store if isinstance(store, Store) else open_store(store)
    windows = make_windows(store, policy, store.select_tasks(tasks), hop)
    if labelled_only:
        windows = windows[windows["gesture"] != UNLABELLED]
    return WindowDataset(
        store,
        windows,
        size=size,
        cameras=tuple(cameras),
        images=images,
        transform=transform,
        cache_dir=cache_dir,
        progress=progress,
    )
