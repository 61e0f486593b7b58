"""Embed a store's windows with a run's frozen encoder (or its untrained twin) into an embeddings table.

The encoder may come from a run trained on other tasks (transfer): windows are read at the run's input
size and cameras from a cache of the embedded tasks. The table's metadata carries the identity of the
store (``Store.identity``) and of the weights (a hash of the checkpoint, or of the untrained
architecture and seed), so that evaluate can refuse to mix tables that look alike but are not.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from surgeme.console import progress as show_progress
from surgeme.errors import SurgemeError
from surgeme.files import check_writable
from surgeme.learners import distributed
from surgeme.learners.encoder import load_encoder, read_run
from surgeme.learners.heap import retained_heap
from surgeme.learners.inputs import model_input
from surgeme.learners.run_folder import CHECKPOINT
from surgeme.learners.settings import EmbedSettings, TrainSettings, check_size, store_size
from surgeme.store import (
    UNTRAINED,
    TableInfo,
    make_buffer,
    make_windows,
    open_cache,
    open_store,
    write_embeddings,
)


def embed(
    run: Path | str,
    store_path: Path | str,
    out: Path | str,
    settings: EmbedSettings | None = None,
    *,
    cache_dir: Path | str | None = None,
    progress: bool = True,
    ignore_free_space: bool = False,
) -> pd.DataFrame:
    """Write ``out`` (one row per window of the tasks) and return its rows without the embeddings.

    ``settings.untrained`` embeds with a freshly initialised encoder of the run's architecture and seed;
    it needs only the run's ``settings.json``. Every check that can fail is made before any computing.
    """
    embedding = settings or EmbedSettings()
    embedding.check()
    run, out = Path(run), Path(out)
    check_output(out)
    trained, state = read_run(run, embedding.untrained)
    store = open_store(store_path)
    tasks = store.select_tasks(embedding.tasks)
    windows = make_windows(store, embedding.policy, tasks, embedding.hop)
    if windows.empty:
        raise SurgemeError(f"store {store.root} has no {embedding.policy} windows for {', '.join(tasks)}")
    check_size(trained.size, store_size(store, tasks))
    cache = open_cache(
        store,
        tasks,
        trained.cameras,
        images=trained.images,
        cache_dir=cache_dir,
        progress=progress,
        ignore_free_space=ignore_free_space,
    )

    model, compute = load_encoder(trained, state, distributed.start().device)
    device = compute.device
    buffer = make_buffer(
        cache,
        windows,
        batch_size=embedding.batch_size,
        shuffle=False,
        pad=False,
        stop_epoch=1,
        pin_memory=device.type == "cuda",
        reuse=True,
    )
    parts = []
    steps = buffer.sampler.steps_per_epoch
    progress_bar = show_progress(steps, "embedding", "batches", enabled=progress)
    with torch.inference_mode(), retained_heap(), progress_bar as bar:
        for _ in range(steps):
            flow, _ = model_input(buffer.sample(), trained.size, compute)
            with compute.autocast():
                parts.append(model.embed(flow).float().cpu())
            bar.update()
    embeddings = torch.cat(parts).numpy()

    rows = windows.copy()
    rows["encoder_tasks"] = ",".join(trained.tasks or ())
    epoch = None if state is None else state.epoch
    rows["checkpoint"] = UNTRAINED if epoch is None else f"{run.name}@epoch{epoch}"
    info = TableInfo(
        store=str(store.root.resolve()),
        store_identity=store.identity(),
        run=str(run.resolve()),
        weights=weights_identity(run, trained, state is None),
        size=trained.size,
        cameras=trained.cameras,
        embedding_dim=trained.embedding_dim,
        policy=embedding.policy,
        hop=embedding.hop if embedding.policy == "sliding" else None,
        encoder_tasks=tuple(trained.tasks or ()),
        targets=trained.targets,
        seed=trained.seed,
        epoch=epoch,
        untrained=embedding.untrained,
        compute=compute.describe(),
    )
    write_embeddings(out, rows, np.asarray(embeddings), info)
    return rows


def check_output(out: Path) -> None:
    """The table can be written at ``out``: not a folder, and its folder writable."""
    if out.is_dir():
        raise SurgemeError(f"{out}: is a folder; give the embeddings table's file name (.parquet)")
    check_writable(out.parent)


def weights_identity(run: Path, settings: TrainSettings, untrained: bool) -> str:
    """A hash of the weights' origin: the checkpoint file, or the untrained architecture and seed."""
    digest = hashlib.sha256()
    if untrained:
        architecture = {
            k: v for k, v in settings.to_json().items() if k in ("size", "cameras", "embedding_dim")
        }
        digest.update(json.dumps({"untrained": architecture, "seed": settings.seed}, sort_keys=True).encode())
    else:
        with open(run / CHECKPOINT, "rb") as stream:
            digest = hashlib.file_digest(stream, "sha256")
    return digest.hexdigest()[:16]
