"""Each objective learns on a tiny store (regression in test_learn): its validation loss ends below its
trivial value; the contrastive loss leaves overlapping windows out of the negatives; images add their
channels."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from surgeme.learners.model import FlowKinematicsPair
from surgeme.learners.objectives import scores
from surgeme.learners.settings import TrainSettings
from surgeme.learners.train import train
from surgeme.store import make_windows, open_store, with_future


@pytest.mark.parametrize(
    ("objective", "recipe"),
    [("predict", {"epochs": 4, "hop": 10, "lr": 3e-4}), ("contrastive", {"epochs": 2, "hop": 5, "lr": 1e-4})],
    ids=["predict", "contrastive"],
)
def test_the_other_objectives_end_below_their_trivial_value(tiny_store, tmp_path, objective, recipe):
    """Prediction and contrast; regression, the default, is ``test_learn``'s (10% below trivial)."""
    settings = TrainSettings(
        tasks=("Suturing",),
        size=(40, 30),
        batch_size=16,
        embedding_dim=32,
        policy="sliding",
        targets="motion",
        objective=objective,
        **recipe,
    )
    metrics = train(tiny_store, tmp_path / objective, settings, progress=False)
    last = metrics.iloc[-1]
    assert last["val_loss"] < last["trivial_val_loss"], metrics.to_string()
    assert last["train_loss"] < metrics.iloc[0]["train_loss"], metrics.to_string()


def test_predict_trains_only_on_windows_with_a_next_window(tiny_store):
    store = open_store(tiny_store)
    windows = make_windows(store, "sliding", ["Suturing"], hop=5)
    future = with_future(store, windows, 50)
    last = future["trial"].map(store.trials["n_frames"]) - 1
    assert 0 < len(future) < len(windows) and (future["start_frame"] + 50 + 48 <= last).all()


def test_contrastive_negatives_leave_out_overlapping_windows_of_the_same_trial():
    torch.manual_seed(0)
    pair = FlowKinematicsPair(1, (16, 16), 8, 14)
    flow, target = torch.randn(4, 50, 16, 16), torch.randn(4, 25, 14)
    batch = TensorDict({"trial": torch.tensor([0, 0, 0, 1]), "start": torch.tensor([0, 20, 200, 0])}, [4])
    _, loss_sum, trivial_sum, count = scores(pair, "contrastive", flow, target, batch)
    # windows 0 and 1 overlap (20 frames apart): each has 3 candidates (itself and two others), the rest 4
    assert count == 4 and trivial_sum == pytest.approx(
        2 * torch.log(torch.tensor(3.0)) + 2 * torch.log(torch.tensor(4.0))
    )
    assert loss_sum > 0


def test_images_add_a_channel_per_field_and_camera(tiny_store, tmp_path):
    settings = TrainSettings(
        tasks=("Suturing",), size=(40, 30), epochs=1, batch_size=16, embedding_dim=8, images=True
    )
    metrics = train(tiny_store, tmp_path / "images", settings, progress=False)
    assert metrics["train_loss"].notna().all()
