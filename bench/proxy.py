"""Does the synthetic set rank recipes the way the real release does? Synthetic against real, side by side.

    .venv/bin/python bench/proxy.py [--quick] [--trials N] [--seconds S] [--jitter J] [--technique T]
                                    [--placement P]

Builds a small synthetic set per task (8 surgeons, release-like 640x480 video; see ``--trials`` and
``--seconds``), ingests it as the real release was measured (flow at 160x120, Farneback), and measures with
surgeme's own tools: XGBoost gesture accuracy (segment windows) of the raw kinematics under random 75/25
splits and leave one user out, of an untrained encoder at 80x60 (random splits), of the encoder trained
with the demo's recipe at 80x60 and at the store's 160x120; and the learner's held-out-surgeon loss
against the trivial predictor's, and the trivial loss itself (the standardised targets' mean square on
the held-out surgeons' windows: above 1 when their kinematics lie farther from the mean than the
training surgeons' do); and how much the video moves, measured as on the release (Farneback
with the paper's parameters on 320x240 grayscale, every 10th frame pair of the first 600 frames of the
capture1 videos: the release's three a task, here all of them, since the surgeons differ). The real
release's numbers (the same commands, measured on the licensed data) are printed beside them. Targets:
each real aggregate within a tolerance of its synthetic twin (the flow's within a factor of 2), and the
direction of "learned minus untrained" and "160x120 minus 80x60" the same as on the release for every
task.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from common import Target, finish, table

from surgeme.evaluation.baselines import kinematics_table
from surgeme.evaluation.run import evaluate_subject, subjects_of
from surgeme.ingest.pipeline import ingest_tree
from surgeme.ingest.settings import IngestSettings
from surgeme.ingest.video import VideoReader
from surgeme.learners.embed import embed
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.learners.train import train
from surgeme.store import open_store, read_embeddings
from surgeme.store.flow import FARNEBACK_PARAMS, flow_function, flow_gray
from surgeme.synth import Knobs, SynthSettings, generate
from surgeme.vocabulary import SURGEONS, TASK_SHORT, TASKS

REAL: dict[str, dict[str, float]] = {
    "kinematics random": {"Knot_Tying": 0.921, "Needle_Passing": 0.824, "Suturing": 0.922},
    "kinematics louo": {"Knot_Tying": 0.908, "Needle_Passing": 0.789, "Suturing": 0.815},
    "untrained 80x60 random": {"Knot_Tying": 0.640, "Needle_Passing": 0.502, "Suturing": 0.647},
    "learned 80x60 random": {"Knot_Tying": 0.628, "Needle_Passing": 0.450, "Suturing": 0.725},
    "learned 160x120 random": {"Knot_Tying": 0.702, "Needle_Passing": 0.529, "Suturing": 0.829},
    "validation / trivial loss 80x60": {
        "Knot_Tying": 0.942 / 0.946,
        "Needle_Passing": 1.144 / 1.212,
        "Suturing": 0.956 / 1.010,
    },
    "trivial validation loss": {"Knot_Tying": 0.946, "Needle_Passing": 1.212, "Suturing": 1.010},
}
"""Measured on the real JIGSAWS release with the demo's recipe (store 160x120 Farneback, sliding windows
hop 20, batch 32, Adam 1e-4, embedding 256, 4 epochs at 80x60 and 6 at 160x120; XGBoost on segment
windows)."""
TOLERANCE = {"kinematics random": 0.06, "kinematics louo": 0.08, "untrained 80x60 random": 0.10}
"""How far a synthetic aggregate may be from the real one and still count as matching."""
REAL_FLOW: dict[str, dict[str, float]] = {
    "flow 99th percentile, px (median frame pair)": {
        "Knot_Tying": 1.16,
        "Needle_Passing": 0.31,
        "Suturing": 1.19,
    },
    "pixels moving > 0.5 px (median frame pair)": {
        "Knot_Tying": 0.069,
        "Needle_Passing": 0.004,
        "Suturing": 0.068,
    },
}
"""How much the release's video moves (docs/jigsaws.md, "Kinematics and flow")."""
FLOW_FACTOR = 2.0
"""How many times larger or smaller than the release's a synthetic flow statistic may be."""


def recipe(size: tuple[int, int], epochs: int, task: str) -> TrainSettings:
    """The recipe the real numbers were measured with."""
    return TrainSettings(
        tasks=(task,),
        size=size,
        epochs=epochs,
        batch_size=32,
        lr=1e-4,
        embedding_dim=256,
        policy="sliding",
        hop=20,
    )


def accuracy(rows, features, protocol: str, trees: int) -> float:
    (subject,) = subjects_of("proxy", rows, features)
    result = evaluate_subject(subject, "gesture", protocol, {"n_estimators": trees, "random_state": 0})
    return result["metrics"]["accuracy"]["mean"]


def flow_statistics(videos: list[Path]) -> dict[str, float]:
    """The medians over frame pairs of each pair's 99th-percentile flow speed and of its share of pixels
    moving more than half a pixel, measured as on the release."""
    compute = flow_function("farneback", dict(FARNEBACK_PARAMS))
    percentile, moving = [], []
    for video in videos:
        frames = []
        with VideoReader(video) as reader:
            while len(frames) < 600 and (frame := reader.read()) is not None:
                frames.append(flow_gray(frame, (320, 240)))
        for i in range(0, len(frames) - 1, 10):
            speed = np.hypot(*np.moveaxis(compute(frames[i], frames[i + 1]), -1, 0))
            percentile.append(np.percentile(speed, 99))
            moving.append(np.mean(speed > 0.5))
    return dict(zip(REAL_FLOW, (float(np.median(percentile)), float(np.median(moving))), strict=True))


def measure_task(work: Path, root: Path, store: Path, task: str, quick: bool, trees: int) -> dict[str, float]:
    out = flow_statistics(sorted((root / task / "video").glob("*_capture1.avi")))
    rows, features = kinematics_table(open_store(store), "segment", [task])
    rows = rows.assign(encoder_tasks="", checkpoint="kinematics")
    out["kinematics random"] = accuracy(rows, features, "random", trees)
    out["kinematics louo"] = accuracy(rows, features, "louo", trees)
    epochs = {(80, 60): 1 if quick else 4, (160, 120): 1 if quick else 6}
    for size, n in epochs.items():
        name = f"{size[0]}x{size[1]}"
        run = work / f"run-{task}-{name}"
        metrics = train(store, run, recipe(size, n, task), progress=False)
        for untrained in (False, True) if size == (80, 60) else (False,):
            path = work / f"{task}-{name}-{'untrained' if untrained else 'learned'}.parquet"
            embed(run, store, path, EmbedSettings(tasks=(task,), untrained=untrained), progress=False)
            table_rows, table_features, _ = read_embeddings(path)
            label = f"{'untrained' if untrained else 'learned'} {name} random"
            out[label] = accuracy(table_rows, table_features, "random", trees)
        if size == (80, 60):
            last = metrics.iloc[-1]
            out["validation / trivial loss 80x60"] = float(last["val_loss"] / last["trivial_val_loss"])
            out["trivial validation loss"] = float(last["trivial_val_loss"])
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Suturing only, short trials, one epoch")
    parser.add_argument("--trials", type=int, default=2, help="trials per surgeon")
    parser.add_argument("--seconds", type=float, default=40, help="an expert's Suturing trial length")
    parser.add_argument("--trees", type=int, default=60, help="XGBoost boosting rounds")
    knobs = Knobs()
    parser.add_argument("--jitter", type=float, default=knobs.jitter, help="synth --jitter")
    parser.add_argument("--technique", type=float, default=knobs.technique, help="synth --technique")
    parser.add_argument("--placement", type=float, default=knobs.placement, help="synth --placement")
    args = parser.parse_args()
    started = time.perf_counter()
    tasks = ("Suturing",) if args.quick else TASKS
    synthetic: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="surgeme-proxy-") as tmp:
        work = Path(tmp)
        root, store = work / "jigsaws", work / "store"
        seconds = 15 if args.quick else args.seconds
        settings = SynthSettings(
            tasks=tasks,
            surgeons=SURGEONS,
            trials=1 if args.quick else args.trials,
            seconds=seconds,
            size=(640, 480),
            seed=0,
            workers=2,
            quirks=False,
            knobs=Knobs(jitter=args.jitter, technique=args.technique, placement=args.placement),
        )
        generate(root, settings, progress=False)
        report = ingest_tree(root, store, IngestSettings(size=(160, 120), workers=2), progress=False)
        assert report.exit_status == 0, report.failed
        for task in tasks:
            synthetic[task] = measure_task(work, root, store, task, args.quick, args.trees)
    rows, targets = [], []
    for measure, real in REAL_FLOW.items():
        for task in tasks:
            ours = synthetic[task][measure]
            rows.append([measure, TASK_SHORT[task], real[task], ours, ours - real[task]])
            targets.append(
                Target(
                    f"{measure}, {TASK_SHORT[task]}: synthetic / real, the larger over the smaller",
                    max(ours / real[task], real[task] / ours) if ours > 0 else math.inf,
                    FLOW_FACTOR,
                    at_least=False,
                )
            )
    for measure, real in REAL.items():
        for task in tasks:
            ours = synthetic[task].get(measure, math.nan)
            rows.append([measure, TASK_SHORT[task], real[task], ours, ours - real[task]])
            if measure in TOLERANCE:
                targets.append(
                    Target(
                        f"{measure}, {TASK_SHORT[task]}: |synthetic - real|",
                        abs(ours - real[task]),
                        TOLERANCE[measure],
                        at_least=False,
                    )
                )
    for task in tasks:
        ours, real = synthetic[task], {k: v[task] for k, v in REAL.items()}
        learned = ours["learned 80x60 random"] - ours["untrained 80x60 random"]
        real_learned = real["learned 80x60 random"] - real["untrained 80x60 random"]
        rows.append(
            ["learned - untrained, 80x60", TASK_SHORT[task], real_learned, learned, learned - real_learned]
        )
        resolution = ours["learned 160x120 random"] - ours["learned 80x60 random"]
        real_resolution = real["learned 160x120 random"] - real["learned 80x60 random"]
        rows.append(
            [
                "160x120 - 80x60, learned",
                TASK_SHORT[task],
                real_resolution,
                resolution,
                resolution - real_resolution,
            ]
        )
        same = (learned > 0.02) == (real_learned > 0.02)
        targets.append(
            Target(
                f"learned - untrained, {TASK_SHORT[task]}: same sign as real (gain > 2 points)",
                float(same),
                1.0,
            )
        )
        targets.append(
            Target(
                f"160x120 - 80x60, {TASK_SHORT[task]}: same direction as real",
                float((resolution > 0) == (real_resolution > 0)),
                1.0,
            )
        )
    text = table(["aggregate", "task", "real release", "synthetic", "synthetic - real"], rows)
    data = {
        "synthetic": synthetic,
        "real": REAL | REAL_FLOW,
        "quick": args.quick,
        "trials": args.trials,
        "seconds": args.seconds,
        "jitter": args.jitter,
        "technique": args.technique,
        "placement": args.placement,
    }
    return finish("proxy", text, targets, data, started)


if __name__ == "__main__":
    raise SystemExit(main())
