"""The training loop: flow windows -> kinematics, MSE on standardised targets, Adam, atomic checkpoints.

Exact resume: the window order is a pure function of (seed, epoch) (``WindowSampler``), the checkpoint
records model, optimiser, RNG states and the position (epoch, step) with the epoch's running sums, so a
run killed anywhere and resumed from its last checkpoint takes the same steps on the same batches as an
uninterrupted run and ends with the same weights.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch.nn.parallel import DistributedDataParallel

from surgeme.console import progress as show_progress
from surgeme.errors import SurgemeError
from surgeme.files import is_temporary, write_atomic
from surgeme.learners import distributed
from surgeme.learners.augment import random_views
from surgeme.learners.checkpoint import (
    Checkpoint,
    read_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from surgeme.learners.heap import retained_heap
from surgeme.learners.inputs import model_input
from surgeme.learners.model import input_channels
from surgeme.learners.normalise import Standardiser
from surgeme.learners.objectives import build_model, kinematics_shift, scores
from surgeme.learners.precision import Compute, resolve
from surgeme.learners.run_folder import CHECKPOINT, SETTINGS_FILE, write_metrics
from surgeme.learners.settings import TARGETS, TrainSettings, check_size, read_settings, store_size
from surgeme.locks import LOCK_FILE, OWNER_SUFFIX, WriterLock
from surgeme.store import (
    Store,
    TrialCache,
    make_buffer,
    make_windows,
    open_cache,
    open_store,
    read_stats,
    with_future,
)

log = logging.getLogger(__name__)


class StepLimitReached(Exception):
    """Raised by ``train(..., stop_after_steps=N)``: simulates a run killed after N steps (tests)."""


@dataclass
class Split:
    train: pd.DataFrame
    val: pd.DataFrame
    val_surgeons: tuple[str, ...]


def default_val_surgeons(surgeons: list[str], seed: int) -> tuple[str, ...]:
    """Two surgeons held out when there are at least six, one when at least two, chosen from the seed."""
    count = 2 if len(surgeons) >= 6 else 1 if len(surgeons) >= 2 else 0
    chosen = np.random.default_rng(seed).choice(sorted(surgeons), size=count, replace=False)
    return tuple(sorted(str(s) for s in chosen))


def split_windows(windows: pd.DataFrame, settings: TrainSettings) -> Split:
    """Training and validation windows: excluded surgeons dropped, validation surgeons held out."""
    kept = windows[~windows["surgeon"].isin(settings.exclude_surgeons)]
    surgeons = sorted(kept["surgeon"].unique())
    if settings.val_surgeons is None:
        val_surgeons = default_val_surgeons(surgeons, settings.seed)
    else:
        val_surgeons = tuple(settings.val_surgeons)
        unknown = sorted(set(val_surgeons) - set(surgeons))
        if unknown:
            raise SurgemeError(
                f"--val-surgeons {','.join(unknown)}: no windows of those surgeons to validate on"
            )
    held = kept["surgeon"].isin(val_surgeons)
    split = Split(kept[~held].reset_index(drop=True), kept[held].reset_index(drop=True), val_surgeons)
    if split.train.empty:
        raise SurgemeError("no training windows left after excluding and holding out surgeons")
    return split


def make_optimiser(model: torch.nn.Module, settings: TrainSettings) -> torch.optim.Adam:
    """Adam, fused into one kernel over all parameters (the same update, several times faster than one
    tensor at a time: on the CPU at 320x240 the per-tensor loop over 50M parameters took 40% of a step)."""
    return torch.optim.Adam(
        model.parameters(), lr=settings.lr, weight_decay=settings.weight_decay, fused=True
    )


@dataclass(frozen=True)
class _Options:
    """How a run goes, besides its settings (nothing here changes what it computes)."""

    progress: bool = True
    stop_after_steps: int | None = None
    rank_digests: bool = False
    cache_dir: Path | None = None
    ignore_free_space: bool = False


def train(
    store_path: Path | str,
    run: Path | str,
    settings: TrainSettings,
    *,
    resume: bool = False,
    progress: bool = True,
    cache_dir: Path | str | None = None,
    stop_after_steps: int | None = None,
    rank_digests: bool = False,
    ignore_free_space: bool = False,
) -> pd.DataFrame:
    """Train (or resume) the run in ``run`` on ``store_path``'s windows; returns the metrics per epoch.

    ``cache_dir`` holds the decoded cache when the store cannot be written; ``ignore_free_space`` builds
    it even when its estimated size exceeds the free disk. ``rank_digests`` makes every
    process write ``RUN/weights-rank<r>.sha256`` at the end (tests of distributed training); otherwise
    only the main process writes. One process writes a run folder at a time (its ``WriterLock``).
    """
    settings.check()
    run = Path(run)
    if run.exists() and not run.is_dir():
        raise SurgemeError(f"{run}: exists and is not a folder; choose a new run folder")
    store = open_store(store_path)
    settings = resolve_settings(store, settings)
    check_size(settings.size, store_size(store, settings.tasks))
    _previous_state(run, settings, resume)  # every check before anything is written
    options = _Options(
        progress,
        stop_after_steps,
        rank_digests,
        None if cache_dir is None else Path(cache_dir),
        ignore_free_space,
    )
    process = distributed.start()
    lock = WriterLock(run, "run") if process.main else contextlib.nullcontext()
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    try:
        with lock:
            state = _previous_state(run, settings, resume)
            # Adam's second moments of tiny gradients turn subnormal, and subnormal arithmetic made CPU
            # steps ten times slower; flushing them to zero changes nothing that matters here.
            torch.set_flush_denormal(True)
            torch.use_deterministic_algorithms(settings.deterministic or was_deterministic, warn_only=True)
            with retained_heap():
                return _train(store, run, settings, state, process, options)
    finally:
        torch.set_flush_denormal(False)
        torch.use_deterministic_algorithms(was_deterministic)
        distributed.stop(process)


def _previous_state(run: Path, settings: TrainSettings, resume: bool) -> Checkpoint | None:
    """The checkpoint to resume from, after checking that the folder holds this run and nothing else."""
    checkpoint = run / CHECKPOINT
    recorded = None
    if not checkpoint.exists() and not (run / SETTINGS_FILE).exists() and _foreign(run):
        raise SurgemeError(f"{run}: a folder that holds no run; choose a new or empty run folder")
    if checkpoint.exists():
        if not resume:
            raise SurgemeError(
                f"{run} already holds a run; pass --resume to continue it, or choose a new folder"
            )
        state = read_checkpoint(checkpoint)
        recorded = state.settings
    elif (run / SETTINGS_FILE).exists():
        state, recorded = None, read_settings(run / SETTINGS_FILE)
    else:
        return None
    differences = recorded.differences(settings)
    if differences:
        raise SurgemeError(
            f"{run} holds a run with other settings ({', '.join(differences)}); choose a new folder"
        )
    return state


def _foreign(run: Path) -> bool:
    """Whether ``run`` holds files that a run did not write (it may be someone's folder)."""
    ours = {LOCK_FILE, LOCK_FILE + OWNER_SUFFIX}
    return run.is_dir() and any(p.name not in ours and not is_temporary(p) for p in run.iterdir())


def _open_cache(
    store: Store,
    settings: TrainSettings,
    process: distributed.Process,
    options: _Options,
) -> TrialCache:
    """The main process builds the cache if needed; the others wait, then open it."""

    def opened(show: bool) -> TrialCache:
        return open_cache(
            store,
            settings.tasks,
            settings.cameras,
            images=settings.images,
            cache_dir=options.cache_dir,
            progress=show,
            ignore_free_space=options.ignore_free_space,
        )

    if process.main:
        cache = opened(options.progress)
    distributed.barrier(process)
    if not process.main:
        cache = opened(False)
    return cache


def resolve_settings(store: Store, settings: TrainSettings) -> TrainSettings:
    """The settings with the store's tasks (when all are meant) and its flow size (when the store's is)."""
    tasks = tuple(store.select_tasks(settings.tasks))
    size = settings.size if settings.size is not None else store_size(store, tasks)
    return dataclasses.replace(settings, tasks=tasks, size=size)


def _train(
    store: Store,
    run: Path,
    settings: TrainSettings,
    state: Checkpoint | None,
    process: distributed.Process,
    options: _Options,
) -> pd.DataFrame:
    progress, stop_after_steps = options.progress, options.stop_after_steps
    windows = make_windows(store, settings.policy, settings.tasks, settings.hop)
    windows = with_future(store, windows, kinematics_shift(settings.objective))
    split = split_windows(windows, settings)
    cache = _open_cache(store, settings, process, options)
    device, size = process.device, settings.size
    vector_channels = input_channels(len(settings.cameras), images=False)
    compute = resolve(device, settings.precision, settings.channels_last)
    memory = torch.channels_last if compute.channels_last else torch.contiguous_format
    model = build_model(settings).to(device, memory_format=memory)
    optimiser = make_optimiser(model, settings)
    if state is None:
        standardiser = Standardiser.fit(
            read_stats(store.root), split.train["trial"].unique(), TARGETS[settings.targets]
        )
        epoch, step, history, running = 0, 0, [], _Running()
    else:
        model.load_state_dict(state.model)
        optimiser.load_state_dict(state.optimiser)
        set_rng_state(state.rng)
        standardiser = Standardiser.from_state_dict(state.standardiser)
        epoch, step, history = state.epoch, state.step, state.history
        running = _Running(**state.running)
    if process.main:
        run.mkdir(parents=True, exist_ok=True)
        used = {"val_surgeons_used": list(split.val_surgeons), "compute_used": compute.describe()}
        _write_json(run / SETTINGS_FILE, settings.to_json() | used)
    if process.world > 1:
        trained = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    else:
        trained = model

    def save(epoch: int, step: int) -> None:
        if process.main:
            checkpoint = Checkpoint(
                model=model.state_dict(),
                optimiser=optimiser.state_dict(),
                settings=settings,
                standardiser=standardiser.state_dict(),
                epoch=epoch,
                step=step,
                rng=rng_state(),
                history=history,
                running=dataclasses.asdict(running),
                val_surgeons=split.val_surgeons,
            )
            save_checkpoint(run / CHECKPOINT, checkpoint.to_dict())

    buffer = make_buffer(
        cache,
        split.train,
        batch_size=settings.batch_size,
        seed=settings.seed,
        rank=process.rank,
        world=process.world,
        epoch=epoch,
        step=step,
        stop_epoch=settings.epochs,
        pin_memory=device.type == "cuda",
        reuse=True,
        kinematics_shift=kinematics_shift(settings.objective),
    )
    steps_per_epoch = buffer.sampler.steps_per_epoch
    steps_taken = 0
    if process.main and history:  # a run killed between its last checkpoint and its metrics
        write_metrics(run, history)
    while epoch < settings.epochs:
        bar = show_progress(
            steps_per_epoch,
            f"epoch {epoch + 1}/{settings.epochs}",
            "steps",
            enabled=progress and process.main,
        )
        bar.update(step)
        model.train()
        while step < steps_per_epoch:
            started = time.perf_counter()
            batch = buffer.sample()
            waited = time.perf_counter() - started
            flow, kinematics = model_input(batch, size, compute)
            flow = random_views(flow, settings.views, vector_channels)
            target = standardiser(kinematics)
            with compute.autocast():
                loss, *_ = scores(trained, settings.objective, flow, target, batch)
            value = loss.item()
            if process.world == 1:  # ranks of a DDP run check together, at checkpoints and epoch ends
                require_finite_loss(value, run, epoch)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            running.add(value, len(target), waited, time.perf_counter() - started)
            step += 1
            steps_taken += 1
            bar.update()
            bar.set_postfix(f"loss {value:.4f}")
            if settings.checkpoint_every and step % settings.checkpoint_every == 0 and step < steps_per_epoch:
                (loss_sum,) = distributed.all_sum(process, [running.loss_sum])
                require_finite_loss(loss_sum, run, epoch)
                save(epoch, step)
            if stop_after_steps is not None and steps_taken >= stop_after_steps:
                bar.close()
                raise StepLimitReached(f"stopped after {steps_taken} steps")
        bar.close()
        history.append(
            _epoch_row(
                epoch,
                running,
                process,
                evaluate(model, cache, split.val, standardiser, settings, process, compute),
            )
        )
        require_finite_loss(history[-1]["train_loss"], run, epoch)
        epoch, step, running = epoch + 1, 0, _Running()
        save(epoch, step)
        if process.main:
            write_metrics(run, history)
            row = history[-1]
            log.info(
                f"epoch {row['epoch']}: train {row['train_loss']:.4f}  val {row['val_loss']:.4f}"
                f"  trivial {row['trivial_val_loss']:.4f}  ({row['samples_per_second']:.1f} samples/s)"
            )
    if options.rank_digests:
        _write_digest(run, model, process)
    return pd.DataFrame(history)


def require_finite_loss(loss: float, run: Path, epoch: int) -> None:
    """Stop a run whose training loss is no longer a number (a learning rate too high for the data):
    one line, and the last checkpoint, written before the loss went wrong, is kept."""
    if not math.isfinite(loss):
        raise SurgemeError(
            f"{run}: the training loss became {loss} in epoch {epoch + 1}, so training stopped; its last "
            "checkpoint is from before (try a lower --lr)"
        )


@dataclass
class _Running:
    """An epoch's sums so far (kept in mid-epoch checkpoints)."""

    loss_sum: float = 0.0
    samples: int = 0
    wait_seconds: float = 0.0
    step_seconds: float = 0.0

    def add(self, loss: float, samples: int, waited: float, seconds: float) -> None:
        self.loss_sum += loss * samples
        self.samples += samples
        self.wait_seconds += waited
        self.step_seconds += seconds


def _epoch_row(epoch: int, running: _Running, process: distributed.Process, val: tuple[float, float]) -> dict:
    loss_sum, samples = distributed.all_sum(process, [running.loss_sum, float(running.samples)])
    seconds = running.step_seconds
    return {
        "epoch": epoch + 1,
        "train_loss": loss_sum / samples,
        "val_loss": val[0],
        "trivial_val_loss": val[1],
        "seconds": seconds,
        "samples_per_second": samples / seconds if seconds else float("nan"),
        "data_wait_share": running.wait_seconds / seconds if seconds else float("nan"),
    }


@torch.no_grad()
def evaluate(
    model: torch.nn.Module,
    cache: TrialCache,
    windows: pd.DataFrame,
    standardiser: Standardiser,
    settings: TrainSettings,
    process: distributed.Process,
    compute: Compute,
) -> tuple[float, float]:
    """(the objective's loss, the trivial loss) on ``windows``, e.g. the MSE of the model and of the
    training mean (0 after standardisation) in standardised units. NaN without windows."""
    if windows.empty:
        return float("nan"), float("nan")
    model.eval()
    buffer = make_buffer(
        cache,
        windows,
        batch_size=settings.batch_size,
        shuffle=False,
        pad=False,
        rank=process.rank,
        world=process.world,
        stop_epoch=1,
        pin_memory=process.device.type == "cuda",
        reuse=True,
        kinematics_shift=kinematics_shift(settings.objective),
    )
    size = settings.size
    errors = trivial = count = 0.0
    for _ in range(buffer.sampler.steps_per_epoch):
        batch = buffer.sample()
        flow, kinematics = model_input(batch, size, compute)
        target = standardiser(kinematics)
        with compute.autocast():
            _, loss_sum, trivial_sum, n = scores(model, settings.objective, flow, target, batch)
        errors, trivial, count = errors + loss_sum, trivial + trivial_sum, count + n
    errors, trivial, count = distributed.all_sum(process, [errors, trivial, count])
    model.train()
    return errors / count, trivial / count


def _write_json(path: Path, data: dict) -> None:
    write_atomic(path, json.dumps(data, indent=1))


def _write_digest(run: Path, model: torch.nn.Module, process: distributed.Process) -> None:
    digest = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    run.mkdir(parents=True, exist_ok=True)
    (run / f"weights-rank{process.rank}.sha256").write_text(digest.hexdigest())
