"""``surgeme embed``: one row per window with its labels, trained, untrained and transfer encoders."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from surgeme.cli import main
from surgeme.errors import SurgemeError
from surgeme.learners.embed import embed
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.learners.train import train
from surgeme.store import FOLD_COLUMNS, make_windows, open_store
from surgeme.store.embeddings import (
    EMBEDDING_COLUMNS,
    TABLE_FORMAT,
    UNTRAINED,
    TableInfo,
    read_embeddings,
    write_embeddings,
)


@pytest.fixture(scope="module")
def suturing_run(tiny_store, tmp_path_factory):
    run = tmp_path_factory.mktemp("embed") / "run"
    settings = TrainSettings(tasks=("Suturing",), size=(32, 24), epochs=1, batch_size=8, embedding_dim=12)
    train(tiny_store, run, settings, progress=False)
    return run


def test_embed_writes_one_row_per_window_with_its_labels(tiny_store, suturing_run, tmp_path):
    out = tmp_path / "su.parquet"
    assert (
        main(["embed", str(suturing_run), str(tiny_store), str(out), "--tasks", "Suturing", "--quiet"]) == 0
    )
    rows, embeddings, info = read_embeddings(out)
    windows = make_windows(open_store(tiny_store), "segment", ["Suturing"])
    assert embeddings.shape == (len(windows), 12) and np.isfinite(embeddings).all()
    assert set(EMBEDDING_COLUMNS) - {"embedding"} | set(FOLD_COLUMNS) <= set(rows.columns)
    for column in ("trial", "surgeon", "skill", "gesture", "start_frame", "fold_louo", "fold_loso"):
        assert rows[column].tolist() == windows[column].tolist(), column
    assert (rows["encoder_tasks"] == "Suturing").all() and (rows["checkpoint"] == "run@epoch1").all()
    assert info.size == (32, 24) and info.embedding_dim == 12 and info.epoch == 1
    assert info.policy == "segment" and info.encoder_tasks == ("Suturing",)


def test_untrained_and_transfer_embeddings(tiny_store, suturing_run, tmp_path):
    trained = embed(
        suturing_run,
        tiny_store,
        tmp_path / "kt.parquet",
        EmbedSettings(tasks=("Knot_Tying",)),
        progress=False,
    )
    embed(
        suturing_run,
        tiny_store,
        tmp_path / "kt0.parquet",
        EmbedSettings(tasks=("Knot_Tying",), untrained=True),
        progress=False,
    )
    rows, learned, _ = read_embeddings(tmp_path / "kt.parquet")
    rows0, random, info = read_embeddings(tmp_path / "kt0.parquet")
    assert (rows["task"] == "Knot_Tying").all() and (rows["encoder_tasks"] == "Suturing").all()  # transfer
    assert len(trained) == len(rows0) and (rows0["checkpoint"] == UNTRAINED).all()
    assert info.untrained and not np.allclose(learned, random)
    again = embed(
        suturing_run,
        tiny_store,
        tmp_path / "kt1.parquet",
        EmbedSettings(tasks=("Knot_Tying",), untrained=True),
    )
    assert len(again) == len(rows0)
    np.testing.assert_array_equal(read_embeddings(tmp_path / "kt1.parquet")[1], random)  # same seed


def test_sliding_embedding_covers_every_window_of_every_task(tiny_store, suturing_run, tmp_path):
    rows = embed(
        suturing_run,
        tiny_store,
        tmp_path / "s.parquet",
        EmbedSettings(policy="sliding", hop=25),
        progress=False,
    )
    assert len(rows) == len(make_windows(open_store(tiny_store), "sliding", hop=25))
    assert set(rows["task"]) == {"Suturing", "Knot_Tying"}


def test_embed_errors_are_one_line(tiny_store, tmp_path, capsys):
    assert main(["embed", str(tmp_path / "none"), str(tiny_store), str(tmp_path / "o.parquet")]) == 2
    assert "holds no trained run" in capsys.readouterr().err
    assert not (tmp_path / "o.parquet").exists()


def test_a_tables_record_refuses_a_newer_format_and_reads_an_older_table(tmp_path):
    rows = pd.DataFrame({c: ["x"] for c in EMBEDDING_COLUMNS if c != "embedding"}).assign(start_frame=0)
    newer = tmp_path / "newer.parquet"
    write_embeddings(newer, rows, np.zeros((1, 2)), TableInfo(format=TABLE_FORMAT + 1))
    with pytest.raises(SurgemeError, match="newer than this surgeme reads"):
        read_embeddings(newer)
    table = pq.read_table(newer)
    older = {"policy": "sliding", "hop": 5, "size": [32, 24], "something_else": 1}  # as 0.2.0 wrote it
    pq.write_table(
        table.replace_schema_metadata({b"surgeme": json.dumps(older).encode()}), tmp_path / "o.parquet"
    )
    info = read_embeddings(tmp_path / "o.parquet")[2]
    assert (info.policy, info.hop, info.size, info.format) == ("sliding", 5, (32, 24), 1)
