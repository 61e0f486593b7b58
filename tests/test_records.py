"""The versioned records of the checkpoint, the segmentation models file and the store's ``info.json``:
each round-trips, a newer version is refused in one line naming the file, and a file as the code before
the records wrote it (no version) still loads."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
import torch

from surgeme.errors import SurgemeError
from surgeme.learners.checkpoint import (
    CHECKPOINT_FORMAT,
    read_checkpoint,
    save_checkpoint,
)
from surgeme.learners.run_folder import CHECKPOINT
from surgeme.learners.train import train
from surgeme.segmentation.models_file import (
    MODELS_FILE,
    MODELS_FORMAT,
    ModelsFile,
    read_models,
    write_models,
)
from surgeme.store import StoreInfo, read_info
from surgeme.store.format import INDEX_FILE, INFO_FILE, STORE_FORMAT


def _same(a: Any, b: Any) -> bool:
    """Whether two nests of dicts, lists, tuples and tensors hold equal values."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return isinstance(b, list | tuple) and len(a) == len(b) and all(map(_same, a, b))
    return a == b


def _refused(read, path: Path) -> str:
    with pytest.raises(SurgemeError) as caught:
        read()
    message = str(caught.value)
    assert len(message.splitlines()) == 1 and str(path) in message, message
    return message


def _raw(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def test_a_checkpoint_round_trips(segment_run, tmp_path):
    checkpoint = read_checkpoint(segment_run / CHECKPOINT)
    assert checkpoint.format == CHECKPOINT_FORMAT and checkpoint.epoch == 1 and checkpoint.step == 0
    save_checkpoint(tmp_path / CHECKPOINT, checkpoint.to_dict())
    again = read_checkpoint(tmp_path / CHECKPOINT)
    assert again.settings == checkpoint.settings and _same(again.to_dict(), checkpoint.to_dict())


def test_a_newer_checkpoint_is_refused(segment_run, tmp_path):
    path = tmp_path / CHECKPOINT
    save_checkpoint(path, _raw(segment_run / CHECKPOINT) | {"format": CHECKPOINT_FORMAT + 1})
    assert "newer than this surgeme reads" in _refused(lambda: read_checkpoint(path), path)
    save_checkpoint(path, {"model": {}})
    assert "lacks optimiser" in _refused(lambda: read_checkpoint(path), path)


def test_a_checkpoint_without_a_version_loads_and_resumes(tiny_store, segment_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(segment_run, run)
    state = _raw(run / CHECKPOINT)
    del state["format"], state["val_surgeons"]  # as the first checkpoints were written
    save_checkpoint(run / CHECKPOINT, state | {"unknown": 1})
    checkpoint = read_checkpoint(run / CHECKPOINT)
    assert checkpoint.format == 1 and checkpoint.val_surgeons == ()
    metrics = train(tiny_store, run, checkpoint.settings, resume=True, progress=False)  # nothing left to do
    assert list(metrics["epoch"]) == [1] and _same(read_checkpoint(run / CHECKPOINT).model, checkpoint.model)


def test_the_models_file_round_trips(segmented, tmp_path):
    out, _ = segmented
    models = read_models(out)
    assert models.format == MODELS_FORMAT and models.hop == 5 and models.encoder.policy == "sliding"
    fold = models.tasks["Suturing"].folds["all"][""]
    assert fold.test_trials == () and fold.models["causal"].config["causal"]
    assert _same(models.to_dict(), _raw(out / MODELS_FILE))  # the layout the file had before the record
    write_models(tmp_path / MODELS_FILE, models)
    assert _same(read_models(tmp_path).to_dict(), models.to_dict())


def test_a_newer_models_file_is_refused_and_one_without_a_version_loads(segmented, tmp_path):
    out, _ = segmented
    content, path = _raw(out / MODELS_FILE), tmp_path / MODELS_FILE
    torch.save(content | {"format": MODELS_FORMAT + 1}, path)
    assert "newer than this surgeme reads" in _refused(lambda: read_models(tmp_path), path)
    torch.save({"format": MODELS_FORMAT}, path)
    assert "lacks hop" in _refused(lambda: read_models(tmp_path), path)
    del content["format"], content["settings"], content["store"]
    torch.save(content | {"unknown": 1}, path)
    models = read_models(tmp_path)
    assert models.format == 1 and models.settings == {} and models.store == {}
    assert isinstance(models, ModelsFile) and set(models.tasks) == {"Suturing"}


def _store_with_info(folder: Path, info: dict) -> Path:
    folder.mkdir()
    (folder / INDEX_FILE).touch()
    (folder / INFO_FILE).write_text(json.dumps(info))
    return folder


def test_the_store_info_round_trips_and_keeps_its_layout(tiny_store):
    info = read_info(tiny_store)
    assert info.format_version == STORE_FORMAT and info.counts.trials == 12 and info.window.frames == 50
    on_disk = json.loads((tiny_store / INFO_FILE).read_text())
    assert json.loads(json.dumps(info.to_dict())) == on_disk
    assert StoreInfo.from_dict(on_disk, tiny_store / INFO_FILE) == info


def test_a_newer_store_is_refused_and_an_older_record_is_read(tiny_store, tmp_path):
    on_disk = json.loads((tiny_store / INFO_FILE).read_text())
    newer = _store_with_info(tmp_path / "newer", on_disk | {"format_version": STORE_FORMAT + 1})
    message = _refused(lambda: read_info(newer), newer / INFO_FILE)
    assert "newer than this surgeme reads" in message and "upgrade surgeme" in message
    unversioned = {k: v for k, v in on_disk.items() if k != "format_version"}
    older = _store_with_info(tmp_path / "older", unversioned)
    assert "run surgeme ingest to rewrite it" in _refused(lambda: read_info(older), older)
    sparse = StoreInfo.from_dict({"format_version": STORE_FORMAT, "counts": {"trials": 3}, "x": 1}, "info")
    assert sparse.counts.trials == 3 and sparse.counts.frames == 0 and sparse.topics == {}
