"""A TorchRL replay buffer of windows over the decoded cache.

Why a custom storage and sampler rather than TorchRL's ``SliceSampler``: a window is 25 fields taken every
other frame, and SliceSampler has no stride (it would need each trial stored twice, as even and odd
trajectories, doubling the cache); it also draws arbitrary starts with replacement, whereas the ``segment``
policy allows only segment starts, an epoch must visit each window once, distributed ranks must read
disjoint shares, and an exact resume needs the order to be a pure function of (seed, epoch). So the
storage (``WindowStorage``) maps window rows to cache entries and decompresses each window's 25 strided
fields from the trial's frame pack, and the sampler (``WindowSampler``) walks a seeded
per-epoch permutation, split between ranks like ``DistributedSampler``.

Batches are TensorDicts with ``flow`` (B, 25, 2 or 4, H, W) int16, still quantised but centred (the stored
uint16 minus the offset 32768, flipped into place during the gather at no extra cost), ``image`` (B, 25,
cameras, H, W) uint8 grayscale frames when the cache has them, ``kinematics``
(B, 25, 76) float32 (the window's own frames, or ``kinematics_shift`` frames later: the future a learner
may predict), ``window`` (row in the window table), ``start`` (its first frame), ``trial`` (row in
``storage.trials``) and ``gesture`` (index in ``storage.gestures``, -1 for unlabelled). ``to_device``
moves a batch and only then dequantises, so the CPU never casts flow to float.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
import torch
from tensordict import TensorDict
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

from surgeme.store.cache import TrialCache
from surgeme.store.format import N_FIELDS, OFFSETS, STRIDE
from surgeme.store.quantise import CENTRE_BIT, dequantise
from surgeme.vocabulary import UNLABELLED


class WindowStorage(Storage):
    """Read-only storage whose items are the windows of ``windows``, gathered from ``cache``."""

    def __init__(
        self,
        cache: TrialCache,
        windows: pd.DataFrame,
        *,
        pin_memory: bool = False,
        slots: int = 0,
        kinematics_shift: int = 0,
    ) -> None:
        super().__init__(max_size=len(windows))
        self.cache = cache
        self.windows = windows.reset_index(drop=True)
        self.position = cache.positions(self.windows)
        start = self.windows["start_frame"].to_numpy(np.int64)
        self.first_field = start
        self.frame_start = cache.trials["kinematics_offset"].to_numpy(np.int64)[self.position] + start
        self.kinematics_start = self.frame_start + kinematics_shift
        self.start_frame = torch.tensor(start)
        self.trials = sorted(self.windows["trial"].unique())
        self.gestures = sorted(g for g in self.windows["gesture"].unique() if g != UNLABELLED)
        self.trial_code = torch.tensor(self.windows["trial"].map(self.trials.index).to_numpy(np.int64))
        lookup = {g: i for i, g in enumerate(self.gestures)} | {UNLABELLED: -1}
        self.gesture_code = torch.tensor(self.windows["gesture"].map(lookup).to_numpy(np.int64))
        self.pin_memory = pin_memory
        self.slots: list[torch.Tensor | None] = [None] * slots
        self._next_slot = 0
        width, height = cache.frame_size
        self._hw = (height, width)
        self._flow_shape = (2 * len(cache.cameras), *self._hw)

    def _flow_output(self, n: int) -> torch.Tensor:
        """Where a batch's flow goes: a fresh tensor, or the next of the reused slots."""
        shape = (n, N_FIELDS, *self._flow_shape)
        if not self.slots:
            return torch.empty(shape, dtype=torch.int16, pin_memory=self.pin_memory)
        index = self._next_slot % len(self.slots)
        self._next_slot += 1
        slot = self.slots[index]
        if slot is None or slot.shape[0] < n:
            slot = self.slots[index] = torch.empty(shape, dtype=torch.int16, pin_memory=self.pin_memory)
        return slot[:n]

    def get(self, index: Any) -> TensorDict:
        index = torch.as_tensor(index, dtype=torch.int64).reshape(-1)
        rows = index.numpy()
        flow = self._flow_output(len(rows))
        target = flow.numpy().view(np.uint16)
        # Each field decompressed from its frame pack and copied into place by numpy (both release the
        # GIL, so the prefetch thread runs beside the learner). Flipping the top bit while copying turns
        # the stored ``q`` into the int16 ``q - 32768``.
        for i, row in enumerate(rows):
            packs = self.cache.flow[self.position[row]]
            first = int(self.first_field[row])
            for j in range(N_FIELDS):
                for c, pack in enumerate(packs):
                    field = pack.read(first + STRIDE * j)
                    np.bitwise_xor(field, CENTRE_BIT, out=target[i, j, 2 * c : 2 * c + 2])
        kinematics = self.cache.kinematics[(self.kinematics_start[rows, None] + OFFSETS).reshape(-1)]
        kinematics = torch.from_numpy(kinematics).view(len(rows), N_FIELDS, -1)
        batch = {
            "flow": flow,
            "kinematics": kinematics.pin_memory() if self.pin_memory else kinematics,
            "window": index,
            "start": self.start_frame[index],
            "trial": self.trial_code[index],
            "gesture": self.gesture_code[index],
        }
        if self.cache.image is not None:
            image = np.empty((len(rows), N_FIELDS, len(self.cache.cameras), *self._hw), np.uint8)
            for i, row in enumerate(rows):
                packs = self.cache.image[self.position[row]]
                first = int(self.first_field[row])
                for j in range(N_FIELDS):
                    for c, pack in enumerate(packs):
                        image[i, j, c] = pack.read(first + STRIDE * j)
            batch["image"] = torch.from_numpy(image)
        return TensorDict(batch, batch_size=[len(rows)])

    def set(self, cursor: int, data: Any, *, set_cursor: bool = True):
        raise RuntimeError("WindowStorage is read-only: it is built from a cache")

    def __len__(self) -> int:
        return self.max_size

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return None

    def _empty(self) -> None:
        return None


class WindowSampler(Sampler):
    """Window indices, batch by batch, for one rank: a deterministic stream over epochs.

    Epoch e shuffles all windows with a generator seeded by (seed, e) (or keeps their order when
    ``shuffle`` is False), pads the order with its own head to a multiple of ``world`` when ``pad``
    (so that every rank takes the same number of steps), and gives rank r every world-th window from r.
    The stream starts at (``epoch``, ``step``) and runs out at the start of ``stop_epoch``.
    """

    requires_shared_state = True

    def __init__(
        self,
        n_windows: int,
        batch_size: int,
        *,
        seed: int = 0,
        shuffle: bool = True,
        rank: int = 0,
        world: int = 1,
        pad: bool = True,
        epoch: int = 0,
        step: int = 0,
        stop_epoch: int | None = None,
    ) -> None:
        self.n_windows, self.batch_size = n_windows, batch_size
        self.seed, self.shuffle, self.rank, self.world, self.pad = seed, shuffle, rank, world, pad
        self.epoch, self.step, self.stop_epoch = epoch, step, stop_epoch
        self._shard: tuple[int, np.ndarray] | None = None

    def shard(self, epoch: int) -> np.ndarray:
        """This rank's windows in epoch ``epoch``, in order."""
        if self._shard is not None and self._shard[0] == epoch:
            return self._shard[1]
        if self.shuffle:
            order = np.random.default_rng([self.seed, epoch]).permutation(self.n_windows)
        else:
            order = np.arange(self.n_windows)
        if self.pad and self.n_windows:
            total = math.ceil(self.n_windows / self.world) * self.world
            order = np.resize(order, total)
        self._shard = (epoch, order[self.rank :: self.world])
        return self._shard[1]

    @property
    def steps_per_epoch(self) -> int:
        if self.pad:
            per_rank = math.ceil(self.n_windows / self.world)
        else:
            per_rank = len(range(self.rank, self.n_windows, self.world))
        return math.ceil(per_rank / self.batch_size)

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        if self.ran_out:
            raise StopIteration(f"the window stream stopped at epoch {self.stop_epoch}")
        shard = self.shard(self.epoch)
        index = shard[self.step * self.batch_size : (self.step + 1) * self.batch_size]
        self.step += 1
        if self.step >= self.steps_per_epoch:
            self.epoch, self.step = self.epoch + 1, 0
        return torch.from_numpy(index.astype(np.int64)), {}

    @property
    def ran_out(self) -> bool:
        return self.stop_epoch is not None and self.epoch >= self.stop_epoch

    def state_dict(self) -> dict[str, Any]:
        return {"epoch": self.epoch, "step": self.step}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.epoch, self.step = state_dict["epoch"], state_dict["step"]

    def _empty(self) -> None:
        self.epoch, self.step = 0, 0

    def dumps(self, path):
        raise NotImplementedError("the training checkpoint records the sampler position")

    def loads(self, path):
        raise NotImplementedError("the training checkpoint records the sampler position")


def _identity(batch: TensorDict) -> TensorDict:
    return batch


def make_buffer(
    cache: TrialCache,
    windows: pd.DataFrame,
    *,
    batch_size: int,
    seed: int = 0,
    shuffle: bool = True,
    rank: int = 0,
    world: int = 1,
    pad: bool = True,
    epoch: int = 0,
    step: int = 0,
    stop_epoch: int | None = None,
    prefetch: bool = True,
    pin_memory: bool = False,
    reuse: bool = False,
    kinematics_shift: int = 0,
) -> ReplayBuffer:
    """A replay buffer yielding this rank's window batches from (``epoch``, ``step``) on.

    With ``prefetch`` the next batch is gathered in a background thread while the learner steps. Only one
    batch ahead: TorchRL runs prefetch jobs in a thread pool, and more than one worker could swap batches.
    With ``reuse`` the flow of every batch is written into one of three preallocated slots in turn (no
    fresh pages to fault in per batch; on the CPU that doubles throughput): a batch then stays valid only
    until the second ``sample()`` after it, which suits a loop that consumes each batch at once.
    ``kinematics_shift`` gives each window the kinematics of frames that many later (the windows must have
    them: see ``surgeme.store.windows.with_future``).
    """
    sampler = WindowSampler(
        len(windows),
        batch_size,
        seed=seed,
        shuffle=shuffle,
        rank=rank,
        world=world,
        pad=pad,
        epoch=epoch,
        step=step,
        stop_epoch=stop_epoch,
    )
    return ReplayBuffer(
        storage=WindowStorage(
            cache, windows, pin_memory=pin_memory, slots=3 if reuse else 0, kinematics_shift=kinematics_shift
        ),
        sampler=sampler,
        batch_size=batch_size,
        collate_fn=_identity,
        prefetch=1 if prefetch else None,
    )


def to_device(batch: TensorDict, device: torch.device | str) -> TensorDict:
    """Move a batch to ``device`` and dequantise its flow there."""
    batch = batch.to(device, non_blocking=True)
    batch["flow"] = dequantise(batch["flow"])
    return batch
