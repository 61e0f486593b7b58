"""The default recipe learns on a synthetic Suturing set of 16 trials (8 surgeons, 2 trials of an
expert's 40 s each, flow at 160x120): in 4 epochs the held-out-surgeon validation loss ends below the
trivial predictor's by a margin. docs/recipes.md has the measured values (0.912 of trivial here with
bf16, 0.903 in fp32, where the release's first recipe, the learner at 80x60 with Adam 1e-4, ends at
0.931; 0.805 to 0.878 with other validation surgeons). This is the hardest of the four draws
``bench/recipe.py`` measures, and the bench holds their mean to 10% below trivial; one draw is what the
suite can afford."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from surgeme.learners.settings import TrainSettings
from surgeme.learners.train import train
from tests.synthetic import recipe_store

MARGIN = 0.08
"""The validation loss must end at least this fraction below trivial."""


@pytest.fixture(scope="module")
def sixteen(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return recipe_store(tmp_path_factory.mktemp("recipe"))


def test_the_defaults_end_below_trivial_in_four_epochs(sixteen: Path, tmp_path: Path) -> None:
    settings = dataclasses.replace(TrainSettings(), epochs=4)
    metrics = train(sixteen, tmp_path / "run", settings, progress=False)
    last = metrics.iloc[-1]
    assert last["val_loss"] <= (1 - MARGIN) * last["trivial_val_loss"], metrics.to_string()
