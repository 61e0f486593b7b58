"""The learner: model sizes, flow resizing, learning, exact resume, DDP, and one-line errors."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import resource
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch

from surgeme.cli import main
from surgeme.learners.augment import random_views, warp
from surgeme.learners.checkpoint import read_checkpoint
from surgeme.learners.embed import embed
from surgeme.learners.inputs import encoder_input, resize_flow
from surgeme.learners.model import FlowToKinematics
from surgeme.learners.objectives import build_model
from surgeme.learners.precision import Compute
from surgeme.learners.run_folder import CHECKPOINT
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.learners.train import StepLimitReached, train
from surgeme.store import make_windows, open_store

TINY = TrainSettings(
    tasks=("Suturing",),
    size=(32, 24),
    epochs=2,
    batch_size=8,
    embedding_dim=16,
    policy="segment",
    deterministic=True,
)


@pytest.mark.parametrize(
    ("cameras", "size"), [(1, (240, 320)), (1, (60, 80)), (1, (48, 64)), (2, (24, 32)), (1, (8, 8))]
)
def test_model_works_at_any_input_size(cameras, size):
    model = FlowToKinematics(cameras, size, embedding_dim=8, n_targets=76, decoder_hidden=16)
    flow = torch.zeros(2, 25, 2 * cameras, *size)
    assert model.embed(flow).shape == (2, 8)
    assert model(flow).shape == (2, 25, 76)


def test_resize_scales_vectors_with_the_image():
    flow = torch.empty(1, 25, 4, 120, 160)
    flow[:, :, 0::2], flow[:, :, 1::2] = 4.0, 2.0  # u = 4 px, v = 2 px, both cameras
    small = resize_flow(flow, (80, 30))
    assert small.shape == (1, 25, 4, 30, 80)
    assert torch.allclose(small[:, :, 0::2], torch.tensor(2.0)) and torch.allclose(
        small[:, :, 1::2], torch.tensor(0.5)
    )


def test_a_turned_view_moves_the_flow_and_turns_its_vectors():
    flow = torch.zeros(1, 3, 40, 60)  # one (u, v) pair, then an image channel
    flow[0, 0] = 1.0  # u = 1 px everywhere
    flow[0, 2, 19:21, 39:41] = 1.0  # a spot 10 px right of the centre (29.5, 19.5)
    quarter = warp(flow, torch.tensor([math.pi / 2]), torch.tensor([1.0]), torch.zeros(1, 2), 2)
    assert torch.allclose(quarter[0, :2, 20, 30], torch.tensor([0.0, 1.0]), atol=1e-6)  # u turned into v
    spot = (quarter[0, 2] > 0.5).nonzero().float().mean(0)  # (row, column): y is down, so 10 px below
    assert torch.allclose(spot, torch.tensor([19.5 + 10, 29.5]), atol=0.1)
    moved = warp(flow, torch.tensor([0.0]), torch.tensor([2.0]), torch.tensor([[0.1, -0.1]]), 2)
    assert torch.allclose(moved[0, 0, 20, 30], torch.tensor(2.0))  # twice as near, twice as fast
    spot = (moved[0, 2] > 0.5).nonzero().float().mean(0)  # 20 px right, then 6 px right and 4 px up
    assert torch.allclose(spot, torch.tensor([19.5 - 4, 29.5 + 20 + 6]), atol=0.6)
    assert torch.allclose(warp(flow, torch.zeros(1), torch.ones(1), torch.zeros(1, 2), 2), flow, atol=1e-5)
    assert random_views(flow, 0.0, 2) is flow


def test_training_brings_validation_loss_below_the_trivial_predictor(tiny_store, tmp_path):
    """Held-out surgeon (one of B, C, D, chosen from the seed); the 14 motion columns, which flow sees. On 2
    cores of an AMD EPYC (fp32) this ends at 0.855 of trivial; 64x48 at Adam 3e-4 ended at 0.839 in 1.4
    times the time."""
    settings = TrainSettings(
        tasks=("Suturing",),
        size=(40, 30),
        epochs=6,
        batch_size=16,
        lr=6e-4,
        embedding_dim=32,
        policy="sliding",
        hop=5,
        targets="motion",
    )
    metrics = train(tiny_store, tmp_path / "run", settings, progress=False)
    final = metrics.iloc[-1]
    assert final["val_loss"] < 0.9 * final["trivial_val_loss"], metrics.to_string()
    assert final["val_loss"] < metrics["val_loss"].iloc[0], metrics.to_string()
    written = pd.read_csv(tmp_path / "run" / "metrics.csv")
    assert list(written.columns[:4]) == ["epoch", "train_loss", "val_loss", "trivial_val_loss"]
    assert {"seconds", "samples_per_second", "data_wait_share"} <= set(written.columns)
    assert len(written) == 6 and (tmp_path / "run" / "loss.png").stat().st_size > 0
    assert (tmp_path / "run" / "settings.json").exists()


def test_the_default_recipe_runs_an_epoch_at_the_stores_size(tiny_store, tmp_path):
    """A smoke test of train's defaults; how far they learn is ``bench/recipe.py``'s to measure."""
    settings = dataclasses.replace(TrainSettings(), epochs=1, tasks=("Suturing",))
    metrics = train(tiny_store, tmp_path / "run", settings, progress=False)
    recorded = json.loads((tmp_path / "run" / "settings.json").read_text())
    assert recorded["size"] == [160, 120] and recorded["embedding_dim"] == 256 and recorded["hop"] == 20
    final = metrics.iloc[-1]
    assert len(metrics) == 1 and 0 < final["train_loss"] < 10 and 0 < final["val_loss"] < 10
    assert final["trivial_val_loss"] > 0 and (tmp_path / "run" / CHECKPOINT).is_file()


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return read_checkpoint(run / CHECKPOINT).model


@pytest.mark.parametrize("views", [0.0, 1.0])
def test_a_killed_run_resumes_to_the_same_weights(tiny_store, tmp_path, views):
    changes = {"checkpoint_every": 1, "policy": "sliding", "hop": 10, "views": views}
    settings = TrainSettings(**{**TINY.to_json(), **changes})
    full = train(tiny_store, tmp_path / "full", settings, progress=False)
    held_out = json.loads((tmp_path / "full" / "settings.json").read_text())["val_surgeons_used"]
    windows = make_windows(open_store(tiny_store), policy="sliding", tasks=["Suturing"], hop=10)
    steps_per_epoch = math.ceil((~windows["surgeon"].isin(held_out)).sum() / settings.batch_size)
    assert steps_per_epoch >= 2
    with pytest.raises(StepLimitReached):
        train(tiny_store, tmp_path / "killed", settings, progress=False, stop_after_steps=steps_per_epoch + 1)
    state = read_checkpoint(tmp_path / "killed" / CHECKPOINT)
    assert state.epoch == 1 and state.step > 0  # killed part-way through the second epoch
    resumed = train(tiny_store, tmp_path / "killed", settings, resume=True, progress=False)
    ours, theirs = _weights(tmp_path / "full"), _weights(tmp_path / "killed")
    assert all(torch.equal(ours[k], theirs[k]) for k in ours)
    pd.testing.assert_frame_equal(
        full[["epoch", "train_loss", "val_loss"]], resumed[["epoch", "train_loss", "val_loss"]]
    )


def test_two_torchrun_ranks_keep_identical_weights(tiny_store, tmp_path):
    run = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
    command += [
        "-m",
        "surgeme.cli",
        "train",
        str(tiny_store),
        str(run),
        "--tasks",
        "Suturing",
        "--size",
        "32x24",
    ]
    command += [
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--embedding-dim",
        "8",
        "--quiet",
        "--rank-digests",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    digests = [(run / f"weights-rank{r}.sha256").read_text() for r in (0, 1)]
    assert digests[0] == digests[1]
    assert len(pd.read_csv(run / "metrics.csv")) == 1
    settings = TrainSettings(tasks=("Suturing",), size=(32, 24), epochs=1, batch_size=4, embedding_dim=8)
    start = build_model(settings).state_dict()  # the run's own initial weights (same seed)
    trained = _weights(run)
    assert all(start[k].shape == trained[k].shape for k in start)
    assert not all(torch.equal(start[k], trained[k]) for k in start)  # it did train


def _error(capsys, argv: list[str]) -> str:
    try:
        assert main(argv) == 2
    except SystemExit as usage:  # a malformed flag: argparse's one-line usage error
        assert usage.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_bad_inputs_give_one_line_errors_and_overwrite_nothing(tiny_store, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["train", str(tiny_store), str(run), "--tasks", "Suturing", "--size", "32x24", "--epochs", "1"]
    base += ["--batch-size", "8", "--embedding-dim", "8", "--quiet"]
    assert "no task Needle_Passing" in _error(capsys, [*base, "--tasks", "Needle_Passing"])
    assert "not WIDTHxHEIGHT" in _error(capsys, [*base, "--size", "32by24"])
    assert "larger than the store" in _error(capsys, [*base, "--size", "320x240"])
    assert not run.exists()

    assert main(base) == 0
    before = (run / CHECKPOINT).read_bytes()
    assert "already holds a run" in _error(capsys, base)
    assert "other settings (embedding_dim)" in _error(capsys, [*base, "--embedding-dim", "16", "--resume"])
    assert (run / CHECKPOINT).read_bytes() == before

    (run / CHECKPOINT).write_bytes(before[: len(before) // 2])
    assert "not a readable checkpoint" in _error(capsys, [*base, "--resume"])
    assert (run / CHECKPOINT).read_bytes() == before[: len(before) // 2]


def test_both_cameras_train_and_embed_without_validation(stereo_store, tmp_path):
    """One surgeon only: nobody to hold out, so the validation columns are empty (NaN)."""
    settings = TrainSettings(
        size=(32, 24),
        epochs=1,
        batch_size=4,
        embedding_dim=8,
        cameras=("left", "right"),
        policy="sliding",
        hop=20,
    )
    metrics = train(stereo_store, tmp_path / "run", settings, progress=False)
    assert metrics["val_loss"].isna().all() and metrics["train_loss"].notna().all()
    rows = embed(
        tmp_path / "run",
        stereo_store,
        tmp_path / "e.parquet",
        EmbedSettings(policy="sliding", hop=20),
        progress=False,
    )
    assert len(rows) > 0 and (rows["task"] == "Needle_Passing").all()


def test_the_bf16_input_is_what_autocast_makes_of_the_fp32_input():
    centred = torch.randint(-3000, 3000, (2, 25, 2, 12, 16), dtype=torch.int16)
    cpu = torch.device("cpu")
    fast = encoder_input(centred, (16, 12), Compute(cpu, torch.bfloat16, True))
    reference = encoder_input(centred, (16, 12), Compute(cpu, torch.float32, False))
    assert reference.dtype == torch.float32 and reference.shape == (2, 50, 12, 16)
    assert fast.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(fast, reference.to(torch.bfloat16))


def test_the_encoder_computes_the_papers_conv_relu_pool_order():
    """The encoder pools before its ReLUs (a quarter of the ReLU work); max commutes with the monotone
    ReLU, so the model's outputs and gradients are those of the paper's conv-ReLU-pool stack with the same
    weights."""
    torch.manual_seed(0)
    model = FlowToKinematics(1, (30, 34), embedding_dim=8, n_targets=14, decoder_hidden=16)
    flow = torch.randn(3, 25, 2, 30, 34)

    def papers(x: torch.Tensor) -> torch.Tensor:
        x = x.flatten(1, 2)
        for conv in (m for m in model.encoder.features if isinstance(m, torch.nn.Conv2d)):
            x = torch.nn.functional.max_pool2d(torch.relu(conv(x)), 2, ceil_mode=True)
        return model.decoder(model.encoder.head(x.flatten(1)))

    outputs, grads = [], []
    for forward in (model, papers):
        model.zero_grad()
        out = forward(flow)
        ((out**2).sum() + out.sum()).backward()
        outputs.append(out.detach())
        grads.append(model.encoder.features[0].weight.grad.clone())
    assert any(isinstance(m, torch.nn.MaxPool2d) for m in model.encoder.features)
    assert torch.allclose(outputs[0], outputs[1], atol=1e-6) and torch.allclose(grads[0], grads[1], atol=1e-5)


_FAULTS = """
import resource, torch
from surgeme.learners.heap import retained_heap

def faults(megabytes):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    torch.ones(megabytes << 18, dtype=torch.float32)  # allocated, filled and freed
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

with retained_heap():
    faults(64)
    reused = faults(60)
print(reused, faults(64))
"""


@pytest.mark.skipif(
    not hasattr(os, "confstr") or "glibc" not in os.confstr("CS_GNU_LIBC_VERSION"), reason="glibc"
)
def test_a_retained_heap_reuses_freed_blocks_without_page_faults_and_then_restores_the_defaults():
    # In a fresh process: in one with a history, malloc's best fit may place the block in another free
    # block whose pages an earlier malloc_trim returned. The block re-used is a little smaller than the
    # one freed because torch asks for 64-byte aligned memory, which glibc serves only from a free block
    # with room to spare.
    done = subprocess.run([sys.executable, "-c", _FAULTS], capture_output=True, text=True, check=True)
    reused, fresh = map(int, done.stdout.split())
    pages = (64 << 20) // resource.getpagesize()
    assert reused < pages / 10, f"{reused} page faults re-using a freed 64 MB block"
    assert fresh > pages / 2, f"only {fresh} page faults: freed memory stayed after the block"
