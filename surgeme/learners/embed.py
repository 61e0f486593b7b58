"""Embed a store's windows with a run's frozen encoder (or its untrained twin) into an embeddings table.

The encoder may come from a run trained on other tasks (transfer): windows are read at the run's input
size and cameras from a cache of the embedded tasks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from surgeme.errors import SurgemeError
from surgeme.learners import distributed
from surgeme.learners.checkpoint import CHECKPOINT, load_checkpoint
from surgeme.learners.settings import TrainSettings, input_size, read_settings
from surgeme.learners.train import SETTINGS_FILE, autocast, build_model, model_input
from surgeme.store import make_buffer, make_windows, open_cache, open_store
from surgeme.store.embeddings import UNTRAINED, write_embeddings
from surgeme.store.windows import DEFAULT_HOP


def embed(
    run: Path | str,
    store_path: Path | str,
    out: Path | str,
    *,
    policy: str = "segment",
    tasks: list[str] | None = None,
    hop: int = DEFAULT_HOP,
    untrained: bool = False,
    batch_size: int = 64,
    progress: bool = True,
) -> pd.DataFrame:
    """Write ``out`` (one row per window of ``tasks``) and return its rows without the embeddings.

    ``untrained`` embeds with a freshly initialised encoder of the run's architecture and seed; it needs
    only the run's ``settings.json``.
    """
    run = Path(run)
    settings, state = _run_settings(run, untrained)
    store = open_store(store_path)
    tasks = store.select_tasks(tasks)
    windows = make_windows(store, policy, tasks, hop)
    if windows.empty:
        raise SurgemeError(f"store {store.root} has no {policy} windows for {', '.join(tasks)}")
    cache = open_cache(store, tasks, settings.cameras, progress=progress)
    size = input_size(settings.size)
    if size[0] > cache.frame_size[0] or size[1] > cache.frame_size[1]:
        raise SurgemeError(f"the run's size {settings.size} is larger than the store's frames")

    device = distributed.start().device
    model = build_model(settings)
    if state is not None:
        model.load_state_dict(state["model"])
    model.to(device).eval()
    buffer = make_buffer(
        cache,
        windows,
        batch_size=batch_size,
        shuffle=False,
        pad=False,
        stop_epoch=1,
        pin_memory=device.type == "cuda",
        reuse=True,
    )
    parts = []
    with torch.no_grad():
        for _ in tqdm(range(buffer.sampler.steps_per_epoch), desc="embedding", disable=not progress):
            flow, _ = model_input(buffer.sample(), size, device)
            with autocast(device):
                parts.append(model.embed(flow).float().cpu())
    embeddings = torch.cat(parts).numpy()

    rows = windows.copy()
    rows["encoder_tasks"] = ",".join(settings.tasks or ())
    rows["checkpoint"] = UNTRAINED if state is None else f"{run.name}@epoch{state['epoch']}"
    metadata = {
        "run": str(run.resolve()),
        "size": settings.size,
        "cameras": settings.cameras,
        "embedding_dim": settings.embedding_dim,
        "policy": policy,
        "hop": hop if policy == "sliding" else None,
        "encoder_tasks": list(settings.tasks or ()),
        "targets": settings.targets,
        "seed": settings.seed,
        "epoch": None if state is None else state["epoch"],
        "untrained": untrained,
    }
    write_embeddings(out, rows, np.asarray(embeddings), metadata)
    return rows


def _run_settings(run: Path, untrained: bool) -> tuple[TrainSettings, dict | None]:
    if untrained:
        if not (run / SETTINGS_FILE).is_file():
            raise SurgemeError(f"{run} holds no run ({SETTINGS_FILE} missing)")
        return read_settings(run / SETTINGS_FILE), None
    if not (run / CHECKPOINT).is_file():
        raise SurgemeError(f"{run} holds no trained run ({CHECKPOINT} missing)")
    state = load_checkpoint(run / CHECKPOINT)
    return TrainSettings.from_json(state["settings"]), state
