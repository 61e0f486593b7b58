"""``surgeme recognise``: causal online recognition on a short synthetic trial, its flow, outputs, errors."""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from surgeme.cli import main
from surgeme.segmentation.online import LAG_FRAMES, centred, open_source, play
from surgeme.segmentation.recognise import build
from surgeme.segmentation.settings import RecogniseSettings
from surgeme.store import open_store
from surgeme.store.flow import flow_function
from surgeme.store.format import TOPIC_PREDICTED, TOPIC_PROBABILITIES, frame_time_ns


def _trial_file(store: Path) -> Path:
    opened = open_store(store)
    return opened.path(opened.trials[opened.trials["task"] == "Suturing"].index[0])


def _video(tree: Path, trial: str) -> Path:
    return next(tree.rglob(f"{trial}_capture1.avi"))


def test_predictions_up_to_a_frame_do_not_depend_on_the_frames_after_it(tiny_store, segment_run, segmented):
    out, _ = segmented
    source = open_source(_trial_file(tiny_store))
    settings = RecogniseSettings(held_out="louo")
    whole = list(play(source, build(segment_run, source, out, settings)[0], realtime=False))
    cut = 97  # frames 0..96 exist, nothing after
    truncated = dataclasses.replace(source, frames=lambda: itertools.islice(source.frames(), cut))
    early = list(play(truncated, build(segment_run, truncated, out, settings)[0], realtime=False))
    assert early and all(p.arrived < cut for p in early)
    assert len(early) == sum(p.arrived < cut for p in whole)
    for a, b in zip(early, whole, strict=False):
        assert (a.frame, a.arrived, a.gesture) == (b.frame, b.arrived, b.gesture)
        np.testing.assert_array_equal(a.probabilities, b.probabilities)
    # A window starting at s completes when frame s + 49 arrives and labels its centre s + 24, every 5 frames.
    assert [(p.frame, p.arrived) for p in whole[:3]] == [(24, 49), (29, 54), (34, 59)]
    assert whole[0].arrived - whole[0].frame == LAG_FRAMES


def test_online_flow_from_the_video_is_the_stored_flow(tiny_store, tiny_tree):
    import cv2

    store = open_store(tiny_store)
    trial = store.trials[store.trials["task"] == "Suturing"].index[0]
    row = store.trials.loc[trial]
    flow = flow_function(row["flow_algorithm"], json.loads(row["flow_params"]))
    size = (int(row["width"]), int(row["height"]))
    source = open_source(_video(tiny_tree, trial))
    assert source.trial == trial and source.task == "Suturing" and source.flow is None
    grays = [
        cv2.cvtColor(cv2.resize(image, size, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2GRAY)
        for image in itertools.islice(source.frames(), 6)
    ]
    stored = list(itertools.islice(store.iter_flow(trial), 5))
    for i, field in enumerate(stored):
        online = centred(flow(grays[i], grays[i + 1]))
        np.testing.assert_array_equal(online, (field.astype(np.int32) - 32768).astype(np.int16))


def test_online_causal_predictions_match_the_causal_model_offline(
    tiny_store, tiny_tree, segment_run, segmented
):
    """From the trial's own video the flow is the store's, so the online causal model predicts what the
    offline evaluation of the same fold's causal model predicted (embeddings batched differently may round
    differently, hence a tolerance)."""
    out, _ = segmented
    trial = _trial_file(tiny_store).stem
    source = open_source(_video(tiny_tree, trial))
    online = list(play(source, build(segment_run, source, out, RecogniseSettings(held_out="louo"))[0], False))
    frames = pd.read_parquet(out / "predictions.parquet")
    offline = frames[(frames["trial"] == trial) & (frames["features"] == "embeddings")]
    offline = offline[(offline["protocol"] == "louo") & (offline["model"] == "causal")].set_index("frame")
    agree = np.mean([offline.loc[p.frame, "predicted"] == p.gesture for p in online])
    assert agree >= 0.9
    assert np.mean([abs(offline.loc[p.frame, "probability"] - p.probability) for p in online]) < 0.02


def test_the_command_prints_json_lines_and_latency_and_writes_an_mcap(
    tiny_store, segment_run, segmented, tmp_path, capsys
):
    out, _ = segmented
    path, written = _trial_file(tiny_store), tmp_path / "online.mcap"
    assert main(["recognise", str(segment_run), str(path), "--model", str(out), "--out", str(written)]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    assert lines and {"t", "frame", "gesture", "p"} <= set(lines[0])
    assert [line["frame"] for line in lines] == list(range(24, 24 + 5 * len(lines), 5))
    assert "p50" in captured.err and "p99" in captured.err
    with open(written, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        messages = list(reader.iter_decoded_messages(topics=[TOPIC_PREDICTED, TOPIC_PROBABILITIES]))
    fps = open_store(tiny_store).trials.loc[path.stem, "fps"]
    gestures = [m for _, c, r, m in messages if c.topic == TOPIC_PREDICTED]
    assert [m.gesture for m in gestures] == [line["gesture"] for line in lines]
    assert all(r.log_time == frame_time_ns(m.frame, fps) for _, c, r, m in messages)


def test_recognise_refuses_what_its_models_were_not_made_for(
    tiny_store, segment_run, segmented, tmp_path, capsys
):
    from surgeme.learners.checkpoint import read_checkpoint, save_checkpoint

    out, _ = segmented
    path = str(_trial_file(tiny_store))
    other = tmp_path / "other-run"
    shutil.copytree(segment_run, other)
    checkpoint = read_checkpoint(other / "checkpoint.pt")
    next(iter(checkpoint.model.values())).add_(1.0)  # other weights, same settings
    save_checkpoint(other / "checkpoint.pt", checkpoint.to_dict())
    cases = [
        (["recognise", str(other), path, "--model", str(out)], "not the encoder whose embeddings"),
        (
            ["recognise", str(segment_run), path, "--model", str(out), "--hop", "10"],
            "step once every 5 frames",
        ),
        (["recognise", str(segment_run), path, "--model", str(tmp_path)], "no models.pt"),
        (["recognise", str(segment_run), str(tmp_path / "x.txt"), "--model", str(out)], "no such file"),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        error = capsys.readouterr().err.strip()
        assert len(error.splitlines()) == 1 and message in error, error
