"""The store as a PyTorch dataset (``surgeme.open_dataset``), and the runnable examples of docs/python.md."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import torch
from torch.utils.data import DataLoader

import surgeme
from surgeme.learners.model import FlowToKinematics
from surgeme.store import open_store, window_frames
from surgeme.store.mcap_reader import read_flow
from surgeme.vocabulary import SKILLS
from tests.conftest import ROOT


def test_an_item_is_the_window_of_the_table_in_pixels_and_indices(tiny_store):
    dataset = surgeme.open_dataset(tiny_store, tasks=["Suturing"], progress=False)
    store = open_store(tiny_store)
    assert len(dataset) == len(dataset.windows) > 0
    for index in (0, len(dataset) - 1):
        item, row = dataset[index], dataset.windows.iloc[index]
        frames = window_frames(int(row["start_frame"]))
        assert item["flow"].dtype == torch.float32 and item["flow"].shape == (25, 2, 120, 160)
        np.testing.assert_array_equal(
            item["flow"][7].numpy(), read_flow(store.path(row["trial"]), int(frames[7]))
        )
        np.testing.assert_array_equal(
            item["kinematics"].numpy(), store.kinematics(row["trial"])[frames].astype(np.float32)
        )
        assert dataset.gestures[int(item["gesture"])] == row["gesture"]
        assert SKILLS[int(item["skill"])] == row["skill"]
        assert dataset.surgeons[int(item["surgeon"])] == row["surgeon"]
        assert dataset.trials[int(item["trial"])] == row["trial"] and int(item["start"]) == row["start_frame"]
    small = surgeme.open_dataset(tiny_store, tasks=["Suturing"], size=(40, 30), progress=False)
    assert small[0]["flow"].shape == (25, 2, 30, 40)


def negate_flow(item):
    """A transform (at module level: spawned workers import it by name)."""
    item["flow"] = -item["flow"]
    return item


def test_one_epoch_trains_through_a_loader_of_two_workers_and_a_transform(tiny_store):
    dataset = surgeme.open_dataset(
        tiny_store, tasks=["Knot_Tying"], size=(40, 30), transform=negate_flow, progress=False
    )
    plain = surgeme.open_dataset(tiny_store, tasks=["Knot_Tying"], size=(40, 30), progress=False)
    loader = DataLoader(dataset, batch_size=8, num_workers=2)  # TorchRL makes spawn the start method
    model = FlowToKinematics(cameras=1, size=(30, 40), embedding_dim=8, n_targets=76, decoder_hidden=16)
    before = [p.detach().clone() for p in model.parameters()]
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    seen = 0
    for batch in loader:
        if seen == 0:
            assert batch.batch_size == torch.Size([8])
            assert torch.equal(batch["flow"][3], -plain[3]["flow"])
        target = batch["kinematics"] / 100
        loss = torch.nn.functional.mse_loss(model(batch["flow"]), target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        assert torch.isfinite(loss)
        seen += len(batch)
    assert seen == len(dataset)
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))


def test_louo_folds_hold_out_one_surgeon_each(tiny_store):
    dataset = surgeme.open_dataset(tiny_store, tasks=["Suturing"], progress=False)
    splits = dataset.splits("louo")
    assert len(splits) == dataset.windows["surgeon"].nunique()
    for split in splits:
        held_out = set(dataset.windows.iloc[split.test]["surgeon"])
        assert len(held_out) == 1 and not held_out & set(dataset.windows.iloc[split.train]["surgeon"])


def test_the_examples_of_docs_python_md_run(tiny_store, tmp_path):
    """Each block as a script a user saved and ran beside their store."""
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "python.md").read_text(), re.S)
    assert len(blocks) == 3
    (tmp_path / "store").symlink_to(tiny_store)
    printed = []
    for number, block in enumerate(blocks):
        script = tmp_path / f"example{number}.py"
        script.write_text(block)
        result = subprocess.run(
            [sys.executable, script], cwd=tmp_path, capture_output=True, text=True, timeout=300
        )
        assert result.returncode == 0, result.stderr
        printed.append(result.stdout)
    assert "torch.Size([25, 2, 60, 80]) torch.Size([25, 76])" in printed[0]
    assert "torch.Size([8, 25, 2, 60, 80])" in printed[1]
    assert "torch.Size([16, 25, 2, 120, 160])" in printed[2]
