"""How far below the trivial predictor the default recipe's held-out-surgeon loss ends, draw by draw.

    .venv/bin/python bench/recipe.py [--quick] [--seeds N]

Builds a 16-trial Suturing set (8 surgeons x 2 trials of an expert's 40 s, video 320x240, flow 160x120
by DIS) and trains on it for 4 epochs once per seed 0 .. N-1, with train's defaults and with the
release's first recipe (the learner at 80x60 and Adam 1e-4, the rest the same: the simple way). A seed
draws the two held-out surgeons, the initialisation and the window order; which two surgeons are held
out moves the result more than any recipe change measured on this set (docs/recipes.md, "How fast the
defaults learn"), so one draw says little. The table has each draw's held-out loss at the last epoch as
a fraction of the trivial predictor's on the same windows, for both recipes.

Targets: the defaults' mean over the draws at least 10% below trivial (at most 0.90 of it), and below the
release's first recipe on the same draws (the ratio of the two means under 1).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from pathlib import Path

from common import Target, finish, table

from surgeme.learners.run_folder import SETTINGS_FILE
from surgeme.learners.settings import TrainSettings
from surgeme.learners.train import train
from tests.synthetic import ingest, make_tree

EPOCHS = 4
MARGIN = 0.10
"""The defaults' held-out loss must end at least this fraction below trivial, on average over the draws."""
RECIPES = {
    "defaults": TrainSettings(epochs=EPOCHS),
    "release's first (80x60, Adam 1e-4)": TrainSettings(epochs=EPOCHS, size=(80, 60), lr=1e-4),
}


def recipe_store(base: Path) -> Path:
    """The 16-trial Suturing store the default recipe is held to."""
    make_tree(
        base / "jigsaws", tasks=["Suturing"], trials=2, seconds=40, size=(320, 240), workers=2, quirks=False
    )
    report = ingest(base / "jigsaws", base / "store", flow="dis", workers=2)
    assert report.exit_status == 0, report.failed
    return base / "store"


def held_out_ratios(store: Path, run: Path, settings: TrainSettings) -> tuple[list[float], str]:
    """The held-out loss over trivial at every epoch, and the held-out surgeons the run chose."""
    metrics = train(store, run, settings, progress=False)
    surgeons = json.loads((run / SETTINGS_FILE).read_text())["val_surgeons_used"]
    return (metrics["val_loss"] / metrics["trivial_val_loss"]).tolist(), ",".join(surgeons)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two draws (seeds 0 and 1) instead of --seeds")
    parser.add_argument("--seeds", type=int, default=4, help="draws of the held-out surgeons (seeds 0..N-1)")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    seeds = range(2 if args.quick else args.seeds)
    started = time.perf_counter()
    results: dict[str, list[dict]] = {name: [] for name in RECIPES}
    with tempfile.TemporaryDirectory(prefix="surgeme-recipe-") as tmp:
        work = Path(tmp)
        store = recipe_store(work)
        for seed in seeds:
            for index, (name, recipe) in enumerate(RECIPES.items()):
                begun = time.perf_counter()
                run = work / f"run-{seed}-{index}"
                epochs, surgeons = held_out_ratios(store, run, dataclasses.replace(recipe, seed=seed))
                results[name].append(
                    {
                        "seed": seed,
                        "held_out": surgeons,
                        "ratio": epochs[-1],
                        "epochs": epochs,
                        "seconds": time.perf_counter() - begun,
                    }
                )
    (default, simple) = (results[name] for name in RECIPES)
    rows = [
        [
            d["seed"],
            d["held_out"],
            d["ratio"],
            s["ratio"],
            d["ratio"] / s["ratio"],
            d["seconds"],
            s["seconds"],
        ]
        for d, s in zip(default, simple, strict=True)
    ]
    means = [statistics.mean(r["ratio"] for r in results[name]) for name in RECIPES]
    rows.append(["mean", "", means[0], means[1], means[0] / means[1], None, None])
    text = table(
        [
            "seed",
            "held-out surgeons",
            "defaults: loss / trivial",
            "release's first: loss / trivial",
            "defaults / release's first",
            "defaults s",
            "release's first s",
        ],
        rows,
    )
    targets = [
        Target(
            "defaults' held-out loss over trivial, mean over the draws", means[0], 1 - MARGIN, at_least=False
        ),
        Target("defaults' mean over the release's first recipe's", means[0] / means[1], 1.0, at_least=False),
    ]
    data = {"epochs": EPOCHS, "seeds": list(seeds), "quick": args.quick, "runs": results}
    return finish("recipe", text, targets, data, started)


if __name__ == "__main__":
    raise SystemExit(main())
