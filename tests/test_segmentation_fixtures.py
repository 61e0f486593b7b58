"""Session fixtures of the segmentation and recognition tests: a tiny run on the tiny store's Suturing
trials, its sliding-window table (hop 5), and a tiny ``segment`` output of it.

Modules that use them import them with ``pytest_plugins``; each is made once per session.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from surgeme.learners.embed import embed
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.learners.train import train
from surgeme.segmentation.run import segment
from surgeme.segmentation.settings import SegmentSettings

TINY_MODEL = {"stages": 2, "layers": 4, "channels": 8, "epochs": 3, "batch_size": 2, "jobs": 1}


@pytest.fixture(scope="session")
def segment_run(tiny_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("segment-run") / "run"
    settings = TrainSettings(
        tasks=("Suturing",), size=(32, 24), epochs=1, batch_size=8, embedding_dim=8, policy="sliding", hop=5
    )
    train(tiny_store, run, settings, progress=False)
    return run


@pytest.fixture(scope="session")
def sliding_table(tiny_store: Path, segment_run: Path) -> Path:
    table = segment_run.parent / "sliding.parquet"
    embed(
        segment_run,
        tiny_store,
        table,
        EmbedSettings(policy="sliding", hop=5, tasks=("Suturing",)),
        progress=False,
    )
    return table


@pytest.fixture(scope="session")
def segmented(tiny_store: Path, sliding_table: Path) -> tuple[Path, dict]:
    """(the output folder, what segmentation.json holds) of every feature set, protocol and model."""
    out = sliding_table.parent / "segmented"
    return out, segment(tiny_store, sliding_table, out, SegmentSettings(**TINY_MODEL), progress=False)
