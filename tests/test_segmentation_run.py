"""``surgeme segment`` end to end on the tiny synthetic store, its folds, and its one-line errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from surgeme.cli import main
from surgeme.errors import SurgemeError
from surgeme.protocols import LeakageError
from surgeme.segmentation.features import load_sequences
from surgeme.segmentation.metrics import METRICS
from surgeme.segmentation.run import trial_folds
from surgeme.store import open_store, read_embeddings, write_embeddings
from surgeme.store.format import (
    PREDICTION_METADATA,
    TOPIC_PREDICTED,
    TOPIC_PROBABILITIES,
    frame_time_ns,
)
from surgeme.store.store import Store


def test_segment_scores_every_feature_set_protocol_and_model(segmented, tiny_store):
    out, results = segmented
    store = open_store(tiny_store)
    trials = store.trials[store.trials["task"] == "Suturing"]
    assert json.loads((out / "results.json").read_text())["results"] == results["results"]
    combinations = {(r["features"], r["protocol"], r["model"]) for r in results["results"]}
    assert len(combinations) == len(results["results"]) == 12
    for result in results["results"]:
        assert result["n_folds"] == (3 if result["protocol"] == "louo" else 2)  # surgeons B-D; trials 1, 2
        assert result["n_trials"] == len(trials)
        for name in METRICS:
            assert 0 <= result["metrics"][name]["mean"] <= 100
    predictions = pd.read_parquet(out / "predictions.parquet")
    assert {"task", "trial", "frame", "gesture", "predicted", "fold", "features", "protocol", "model"} <= set(
        predictions.columns
    )
    per_trial = predictions.groupby("trial").size()
    assert (per_trial == trials.loc[per_trial.index, "n_frames"] * 12).all()  # every frame, every model
    assert set(predictions["predicted"]) <= set(results["tasks"]["Suturing"]["classes"])
    for name in ("segmentation.md", "segmentation.html"):
        text = (out / name).read_text()
        assert "TCN" in text and "LOUO" in text and "excluded from scoring" in text
    assert all((out / "timelines" / "Suturing" / f"{t}.png").is_file() for t in trials.index)
    assert "timelines/Suturing/" in (out / "segmentation.md").read_text()


def test_folds_hold_out_each_surgeon_and_each_trial_number(segmented, tiny_store):
    _, results = segmented
    surgeon = open_store(tiny_store).trials["surgeon"]
    for result in results["results"]:
        held = [
            {surgeon[t] if result["protocol"] == "louo" else t[-3:] for t in fold["test_trials"]}
            for fold in result["folds"]
        ]
        assert all(len(h) == 1 for h in held) and len(set.union(*held)) == len(held)  # one each, each once
        for fold in result["folds"]:
            assert fold["n_train_trials"] + len(fold["test_trials"]) == result["n_trials"]


def test_a_fold_with_a_surgeon_on_both_sides_is_refused(tiny_store):
    store = open_store(tiny_store)
    trials = store.trials.copy()
    trials.loc[trials.index[0], "fold_louo"] = "X"  # one of surgeon B's trials in a fold of its own
    with pytest.raises(LeakageError, match="surgeon"):
        trial_folds(list(trials.index), Store(store.root, trials, store.segments), "louo")


def test_the_predictions_file_plays_beside_the_store_file(segmented, tiny_store):
    out, results = segmented
    store = open_store(tiny_store)
    trial = store.trials[store.trials["task"] == "Suturing"].index[0]
    fps, n_frames = float(store.trials.loc[trial, "fps"]), int(store.trials.loc[trial, "n_frames"])
    with open(out / "mcap" / "Suturing" / f"{trial}.predicted.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        metadata = next(r.metadata for r in reader.iter_metadata() if r.name == PREDICTION_METADATA)
        predicted = list(reader.iter_decoded_messages(topics=[TOPIC_PREDICTED, TOPIC_PROBABILITIES]))
    assert topics[TOPIC_PREDICTED] == "surgeme.Gesture"
    assert topics[TOPIC_PROBABILITIES] == "surgeme.GestureProbabilities"
    assert len(topics) == 2 + 11  # every other (features, protocol, model) on a topic of its own
    assert metadata["trial"] == trial and metadata["primary"] == "embeddings/louo/offline"
    gestures = [m for _, c, r, m in predicted if c.topic == TOPIC_PREDICTED]
    assert [m.frame for m in gestures] == list(range(n_frames))
    assert all(r.log_time == frame_time_ns(m.frame, fps) for _, c, r, m in predicted)
    frames = pd.read_parquet(out / "predictions.parquet")
    primary = frames[(frames["trial"] == trial) & (frames["features"] == "embeddings")]
    primary = primary[(primary["protocol"] == "louo") & (primary["model"] == "offline")]
    assert [m.gesture for m in gestures] == primary["predicted"].tolist()
    probabilities = [m for _, c, r, m in predicted if c.topic == TOPIC_PROBABILITIES]
    total = [sum(getattr(m, g) for g in results["tasks"]["Suturing"]["classes"]) for m in probabilities]
    np.testing.assert_allclose(total, 1, atol=1e-5)


def test_the_models_file_holds_every_fold_and_the_model_of_every_trial(segmented):
    out, results = segmented
    content = torch.load(out / "models.pt", weights_only=True)
    folds = content["tasks"]["Suturing"]["folds"]
    assert set(folds) == {"louo", "loso", "all"} and len(folds["louo"]) == 3 and len(folds["loso"]) == 2
    assert all(set(fold) == {"test_trials", "offline", "causal"} for fold in folds["louo"].values())
    assert set(folds["all"][""]) == {"test_trials", "causal"}
    assert folds["all"][""]["causal"]["config"]["causal"] and content["flow"]["algorithm"] == "dis"
    assert results["models"]["every_trial"] == ["Suturing"]


def _rewrite(table: Path, to: Path, **changes) -> Path:
    rows, embeddings, info = read_embeddings(table)
    write_embeddings(to, rows, embeddings, dataclasses.replace(info, **changes))
    return to


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"hop": 10}, "30 sliding windows every 10 frames; embed it"),  # a hop its windows do not have
        ({"policy": "segment"}, "a table of segment windows"),
        ({"store_identity": "0" * 16}, "embedded from another store"),
    ],
)
def test_a_table_that_does_not_match_is_a_one_line_error(
    tiny_store, sliding_table, tmp_path, capsys, changes, message
):
    table = _rewrite(sliding_table, tmp_path / "bad.parquet", **changes)
    assert main(["segment", str(tiny_store), str(table), str(tmp_path / "out"), "--quiet"]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and message in error and str(table) in error
    assert not (tmp_path / "out" / "results.json").exists()


def test_a_trial_without_annotations_is_a_one_line_error(tiny_store, sliding_table):
    store = open_store(tiny_store)
    trial = store.trials[store.trials["task"] == "Suturing"].index[1]
    bare = Store(store.root, store.trials, store.segments[store.segments["trial"] != trial])
    rows, embeddings, _ = read_embeddings(sliding_table)
    with pytest.raises(SurgemeError, match=f"trial {trial} has no annotated gesture") as raised:
        load_sequences(bare, rows, embeddings, sliding_table, 5)
    assert "\n" not in str(raised.value)


def test_the_command_line_runs_one_feature_set_protocol_and_model(
    tiny_store, sliding_table, tmp_path, capsys
):
    out = tmp_path / "kinematics"
    flags = ["--features", "kinematics", "--protocols", "loso", "--models", "causal", "--epochs", "2"]
    flags += ["--stages", "1", "--layers", "3", "--channels", "8", "--jobs", "1", "--quiet"]
    assert main(["segment", str(tiny_store), str(sliding_table), str(out), *flags]) == 0
    assert "best frame accuracy" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert [(r["features"], r["protocol"], r["model"]) for r in results["results"]] == [
        ("kinematics", "loso", "causal")
    ]
    assert results["models"] is None and not (out / "models.pt").exists()  # nothing recognise could run
    assert main(["segment", str(tiny_store), str(sliding_table), str(out), "--features", "video"]) == 2
    assert "--features: unknown video" in capsys.readouterr().err
