"""Online recognition: latency per window, frames per second sustained, online accuracy against offline.

    .venv/bin/python bench/online.py [--quick] [--work DIR]

Makes (in DIR, reused when it is there, or in a temporary folder) a synthetic Suturing set at the demo's
sizes: video 320x240, flow stored at 160x120 with Farneback (the demo's ingest), an encoder trained at
80x60 on sliding windows (hop 20, batch 32, Adam 1e-4), its sliding-window embeddings every 5 frames and
``segment`` on them (embeddings features, leave one user out, offline and causal). Then every trial's
store file is played through ``recognise`` with the causal model of the LOUO fold that never saw it, as
fast as it decodes, and measured:
- latency per window: from the arrival of the frame that completes a window to its prediction (that
  frame's flow, the encoder, one causal MS-TCN step), p50 and p99 over all windows;
- frames per second sustained over whole trials, decoding included;
- online frame accuracy (predictions held between window centres, unlabelled frames excluded, pooled
  over frames) against the offline, non-causal model of the same folds on the same trials, and beside
  the causal model evaluated offline on the store's own flow;
- the same trial at its own frame rate (``--realtime``), where frames arrive on schedule whether or not
  the recogniser is done, so falling behind would show in the latencies;
- latency with a 160x120 encoder (the demo's learner size; untrained, same embedding size: latency does not
  depend on the weights).
Prints the tables, then each target with PASS/FAIL; writes ``bench/results/online.json``; exits 1 when a
target is missed. Targets on 2 CPU cores: p99 <= 100 ms per window, >= 30 frames/s, online accuracy at
most 5 points below offline.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from common import Target, finish, table

from surgeme.learners.embed import embed
from surgeme.learners.encoder import load_encoder, read_run
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.learners.train import train
from surgeme.segmentation.features import to_frames
from surgeme.segmentation.metrics import score_fold, score_trial
from surgeme.segmentation.online import open_source, play, torch_encoder
from surgeme.segmentation.recognise import build
from surgeme.segmentation.run import segment
from surgeme.segmentation.settings import RecogniseSettings, SegmentSettings
from surgeme.store import open_store

LATENCY_P99_MS = 100.0
FPS_TARGET = 30.0
ACCURACY_GAP = 5.0
HOP = 5

_BUILD = """
import sys
from surgeme.ingest.pipeline import ingest_tree
from surgeme.ingest.settings import IngestSettings
from surgeme.synth import SynthSettings, generate
tree, store, surgeons, trials, seconds = sys.argv[1:]
generate(tree, SynthSettings(tasks=("Suturing",), surgeons=tuple(surgeons.split(",")), trials=int(trials),
         seconds=float(seconds), size=(320, 240), seed=0, workers=2), progress=False)
settings = IngestSettings(size=(160, 120), flow="farneback", workers=2)
report = ingest_tree(tree, store, settings, progress=False)
print(report.summary())
sys.exit(report.exit_status)
"""


def prepare(work: Path, quick: bool) -> tuple[Path, Path, Path]:
    """(store, run, segment output), each made unless already in ``work``."""
    surgeons, trials, seconds, epochs = ("B,C,D,E", 2, 20, 2) if quick else ("B,C,D,E,F,G,H,I", 2, 30, 3)
    store, run, table, out = work / "store", work / "run", work / "sliding.parquet", work / "segment"
    if not (store / "index.parquet").is_file():
        command = [
            sys.executable,
            "-c",
            _BUILD,
            str(work / "tree"),
            str(store),
            surgeons,
            str(trials),
            str(seconds),
        ]
        subprocess.run(command, check=True)
    if not (run / "checkpoint.pt").is_file():
        settings = TrainSettings(
            tasks=("Suturing",), size=(80, 60), epochs=epochs, batch_size=32, lr=1e-4, embedding_dim=256,
            policy="sliding",
        )  # fmt: skip
        train(store, run, settings, progress=False)
    if not table.is_file():
        embed(run, store, table, EmbedSettings(policy="sliding", hop=HOP), progress=False)
    if not (out / "models.pt").is_file():
        segment(
            store, table, out, SegmentSettings(features=("embeddings",), protocols=("louo",)), progress=False
        )
    return store, run, out


def percentiles(latencies: list[float]) -> dict[str, float]:
    return {"p50": float(np.percentile(latencies, 50)), "p99": float(np.percentile(latencies, 99))}


def accuracy(trials: dict[str, np.ndarray], predicted: dict[str, np.ndarray]) -> float:
    """Frame accuracy pooled over the trials, unlabelled frames excluded."""
    return score_fold([score_trial(trials[t], predicted[t]) for t in trials])["accuracy"]


def stream_trials(store, run: Path, out: Path, limit: int | None) -> dict:
    """Every trial (or the first ``limit``) through the recogniser as fast as it decodes."""
    trials = sorted(store.trials.index)[:limit]
    latencies, frames, seconds, online, truth = [], 0, 0.0, {}, {}
    offline = pd.read_parquet(out / "predictions.parquet")
    for trial in trials:
        source = open_source(store.path(trial))
        recogniser, info = build(run, source, out, RecogniseSettings(held_out="louo"))
        started = time.perf_counter()
        predictions = list(play(source, recogniser, realtime=False))
        seconds += time.perf_counter() - started
        frames += recogniser.frame + 1
        latencies += [p.latency_s * 1000 for p in predictions]
        mine = offline[offline["trial"] == trial]
        truth[trial] = mine[mine["model"] == "offline"]["gesture"].to_numpy(dtype=object)
        steps = np.stack([p.probabilities for p in predictions])
        centres = np.array([p.frame for p in predictions])
        held = to_frames(centres, steps, len(truth[trial]), causal=True)
        online[trial] = np.array(recogniser.classes, dtype=object)[held.argmax(1)]
    by_model = {
        model: {t: part["predicted"].to_numpy(dtype=object) for t, part in frames_of.groupby("trial")}
        for model, frames_of in offline.groupby("model")
    }
    return {
        "trials": len(trials),
        "frames": frames,
        "windows": len(latencies),
        "frames_per_s": frames / seconds,
        "latency_ms": percentiles(latencies),
        "latency_max_ms": float(np.max(latencies)),
        "accuracy": {
            "online": accuracy(truth, online),
            "causal_offline": accuracy(truth, {t: by_model["causal"][t] for t in truth}),
            "offline": accuracy(truth, {t: by_model["offline"][t] for t in truth}),
        },
        "compute": info["compute"],
        "flow": info["flow"],
    }


def realtime_trial(store, run: Path, out: Path, frames: int | None) -> dict:
    """The first trial at its own frame rate (its first ``frames`` frames)."""
    source = open_source(store.path(sorted(store.trials.index)[0]))
    if frames is not None:
        source = dataclasses.replace(source, frames=lambda s=source: itertools.islice(s.frames(), frames))
    recogniser, _ = build(run, source, out, RecogniseSettings(held_out="louo"))
    latencies = [p.latency_s * 1000 for p in play(source, recogniser, realtime=True)]
    return percentiles(latencies) | {"windows": len(latencies)}


def larger_encoder(store, run: Path, out: Path, frames: int) -> dict:
    """Latency with an untrained 160x120 encoder of the same embedding size in place of the run's."""
    source = open_source(store.path(sorted(store.trials.index)[0]))
    source = dataclasses.replace(source, frames=lambda s=source: itertools.islice(s.frames(), frames))
    recogniser, _ = build(run, source, out, RecogniseSettings(held_out="louo"))
    trained, _ = read_run(run, untrained=False)
    settings = dataclasses.replace(trained, size=(160, 120))
    model, compute = load_encoder(settings, None, torch.device("cpu"))
    recogniser.encoder = torch_encoder(model, settings.size, compute)
    started = time.perf_counter()
    latencies = [p.latency_s * 1000 for p in play(source, recogniser, realtime=False)]
    fps = (recogniser.frame + 1) / (time.perf_counter() - started)
    return percentiles(latencies) | {"frames_per_s": fps}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="4 surgeons, shorter trials, fewer trials streamed"
    )
    parser.add_argument("--work", type=Path, default=None, help="folder to make (or reuse) the set in")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="surgeme-bench-online-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        store_path, run, out = prepare(work, args.quick)
        store = open_store(store_path)
        streamed = stream_trials(store, run, out, 4 if args.quick else None)
        realtime = realtime_trial(store, run, out, 300 if args.quick else None)
        larger = larger_encoder(store, run, out, 300)
    acc = streamed["accuracy"]
    text = "\n\n".join(
        [
            f"{streamed['trials']} synthetic Suturing trials, {streamed['frames']} frames, "
            f"{streamed['windows']} windows (hop {HOP}); flow {streamed['flow']}; encoder 80x60, "
            f"compute {streamed['compute']}; {os.cpu_count()} CPU cores; torch {torch.__version__}",
            table(
                ["run", "windows", "latency p50 (ms)", "latency p99 (ms)", "frames/s"],
                [
                    [
                        "80x60 encoder, as fast as it decodes",
                        streamed["windows"],
                        streamed["latency_ms"]["p50"],
                        streamed["latency_ms"]["p99"],
                        streamed["frames_per_s"],
                    ],
                    [
                        "80x60 encoder, real time (30 fps)",
                        realtime["windows"],
                        realtime["p50"],
                        realtime["p99"],
                        None,
                    ],
                    [
                        "160x120 encoder (untrained), as fast as it decodes",
                        None,
                        larger["p50"],
                        larger["p99"],
                        larger["frames_per_s"],
                    ],
                ],
            ),
            table(
                ["model (LOUO, held-out trials)", "frame accuracy (%)"],
                [
                    ["offline MS-TCN (non-causal)", acc["offline"]],
                    ["causal MS-TCN on the store's flow", acc["causal_offline"]],
                    ["online: causal MS-TCN on flow computed from the stored video", acc["online"]],
                ],
            ),
        ]
    )
    targets = [
        Target("latency p99 per window (80x60)", streamed["latency_ms"]["p99"], LATENCY_P99_MS, False, "ms"),
        Target("latency p99 per window, real time", realtime["p99"], LATENCY_P99_MS, False, "ms"),
        Target("latency p99 per window (160x120)", larger["p99"], LATENCY_P99_MS, False, "ms"),
        Target("frames per second sustained", streamed["frames_per_s"], FPS_TARGET, True, "frames/s"),
        Target(
            "online accuracy minus offline", acc["online"] - acc["offline"], -ACCURACY_GAP, True, "points"
        ),
    ]
    data = {"quick": args.quick, "streamed": streamed, "realtime": realtime, "encoder_160x120": larger}
    return finish("online", text, targets, data, started)


if __name__ == "__main__":
    sys.exit(main())
