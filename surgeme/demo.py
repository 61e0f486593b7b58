"""`surgeme demo [WORKDIR]`: the whole pipeline on a small synthetic JIGSAWS set, end to end.

synth -> ingest -> train (one encoder per task) -> embed (every encoder on every task, plus the
untrained encoder) -> segment (each task's encoder, sliding windows every 5 frames; the embeddings under
LOUO, so that the demo stays within 15 minutes on 2 cores) -> evaluate -> report. Each stage runs
through the same subcommand a user would type, so the demo exercises exactly the code a user runs on
the real release, and the encoders train with ``surgeme train``'s defaults (the learner at the store's
resolution) on a store of demo size. A second run reuses what is done: ingest and train resume by
themselves, and the other stages are skipped when a stamp in ``WORKDIR/.demo/`` says their inputs and
settings have not changed.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path

from surgeme.arguments import comma_list
from surgeme.errors import SurgemeError
from surgeme.files import RESULTS_FILE, write_atomic
from surgeme.learners.settings import TrainSettings
from surgeme.vocabulary import TASKS

HELP = "the whole pipeline (synth to report, segmentation included) on a small synthetic set"

DEFAULTS = {
    "tasks": ",".join(TASKS),
    "surgeons": "B,C,D,E,F,G,H,I",
    # 2 trials per surgeon of 20 s (an expert's Suturing): 11 min 12 s on 2 cores of an AMD EPYC without
    # native bf16, where training runs in fp32; 3 trials of 25 s took 19 min 37 s there.
    "trials": 2,
    "seconds": 20,
    "video_size": "320x240",
    "store_size": "160x120",
    "learner_size": "store",
    "workers": 2,
    # On the demo's tables (then of 3 trials per surgeon) 40 rounds scored as 60 did (accuracies 0.6 points
    # apart on average) in 0.7x the time.
    "trees": 40,
    "segment_hop": 5,
    "segment_features": "embeddings",
    "segment_protocols": "louo",
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "workdir", nargs="?", type=Path, default=Path("work/demo"), help="where the demo's files go"
    )
    parser.add_argument("--tasks", default=DEFAULTS["tasks"], help="comma-separated tasks")
    parser.add_argument("--surgeons", default=DEFAULTS["surgeons"], help="comma-separated surgeons")
    parser.add_argument("--trials", type=int, default=DEFAULTS["trials"], help="trials per surgeon")
    parser.add_argument(
        "--seconds",
        type=float,
        default=DEFAULTS["seconds"],
        help="an expert's Suturing trial length (synth --seconds)",
    )
    parser.add_argument("--video-size", default=DEFAULTS["video_size"], help="synthetic video WxH")
    parser.add_argument(
        "--store-size", default=DEFAULTS["store_size"], help="stored flow WxH (ingest --size)"
    )
    train = TrainSettings()
    parser.add_argument(
        "--learner-size", default=DEFAULTS["learner_size"], help="encoder input WxH, or store (train --size)"
    )
    parser.add_argument("--epochs", type=int, default=train.epochs, help="train --epochs")
    parser.add_argument(
        "--embedding-dim", type=int, default=train.embedding_dim, help="train --embedding-dim"
    )
    parser.add_argument("--workers", type=int, default=DEFAULTS["workers"], help="processes for synth/ingest")
    parser.add_argument("--trees", type=int, default=DEFAULTS["trees"], help="XGBoost boosting rounds")
    parser.add_argument(
        "--segment-hop", type=int, default=DEFAULTS["segment_hop"], help="frames between segmentation windows"
    )
    parser.add_argument("--segment-features", default=DEFAULTS["segment_features"], help="segment --features")
    parser.add_argument(
        "--segment-protocols", default=DEFAULTS["segment_protocols"], help="segment --protocols"
    )
    parser.add_argument("--seed", type=int, default=0)


class _Stages:
    """Runs named stages, skipping those whose stamp matches, and keeps each stage's wall time."""

    def __init__(self, workdir: Path) -> None:
        self.stamps = workdir / ".demo"
        self.stamps.mkdir(parents=True, exist_ok=True)
        self.times: dict[str, float] = {}

    def run(self, name: str, key: dict | None, action: Callable[[], int]) -> None:
        stamp = self.stamps / f"{name}.json"
        started = time.perf_counter()
        if key is not None and stamp.is_file() and json.loads(stamp.read_text()) == key:
            print(f"demo: {name}: up to date, reused")
        else:
            print(f"demo: {name} ...", flush=True)
            status = action()
            if status:
                raise SurgemeError(f"stage {name} failed (exit status {status}); see the lines above")
            if key is not None:
                write_atomic(stamp, json.dumps(key, sort_keys=True))
        self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - started


def _fingerprint(*paths: Path) -> list[list[str]]:
    """Name and content hash of each input file: stages that rewrite an unchanged file do not count."""
    stats = [(p, p.stat()) for p in paths]
    return [[str(p), _digest(p, stat.st_mtime_ns, stat.st_size)] for p, stat in stats]


@functools.cache
def _digest(path: Path, mtime_ns: int, size: int) -> str:
    """The content hash of ``path`` as it was at ``mtime_ns`` and ``size``: every stage's key names a
    run's checkpoint, which is hashed once, not once per stage."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run(args: argparse.Namespace) -> int:
    from surgeme.cli import main

    workdir: Path = args.workdir
    tasks = comma_list(args.tasks)
    jigsaws, store = workdir / "jigsaws", workdir / "store"
    runs, tables, report = workdir / "runs", workdir / "embeddings", workdir / "report"
    stages = _Stages(workdir)

    synth_args = [str(jigsaws), "--tasks", ",".join(tasks), "--surgeons", args.surgeons]
    synth_args += ["--trials", str(args.trials), "--seconds", str(args.seconds), "--size", args.video_size]
    synth_args += ["--seed", str(args.seed), "--workers", str(args.workers)]
    stages.run("synth", {"args": synth_args}, lambda: main(["synth", *synth_args]))

    ingest_args = [str(jigsaws), str(store), "--tasks", ",".join(tasks), "--size", args.store_size]
    ingest_args += ["--workers", str(args.workers)]
    stages.run("ingest", None, lambda: main(["ingest", *ingest_args]))

    for task in tasks:
        run_dir = runs / task
        train_args = [str(store), str(run_dir), "--tasks", task, "--size", args.learner_size]
        train_args += ["--epochs", str(args.epochs), "--embedding-dim", str(args.embedding_dim)]
        train_args += ["--seed", str(args.seed)]
        if (run_dir / "checkpoint.pt").is_file():
            train_args.append("--resume")
        stages.run(f"train {task}", None, lambda a=train_args: main(["train", *a]))

    outputs: list[Path] = []
    for encoder_task in tasks:
        checkpoint = runs / encoder_task / "checkpoint.pt"
        embed_jobs = [(task, False) for task in tasks] + [(encoder_task, True)]
        for task, untrained in embed_jobs:
            name = f"untrained_{task}" if untrained else f"{encoder_task}_on_{task}"
            out = tables / f"{name}.parquet"
            embed_args = [str(runs / encoder_task), str(store), str(out), "--tasks", task]
            embed_args += ["--untrained"] if untrained else []
            key = {"args": embed_args, "inputs": _fingerprint(checkpoint, store / "index.parquet")}
            stages.run(f"embed {name}", key, lambda a=embed_args: main(["embed", *a]))
            outputs.append(out)

    segmented: list[Path] = []
    for task in tasks:
        checkpoint = runs / task / "checkpoint.pt"
        sliding = tables / f"sliding_{task}.parquet"
        embed_args = [str(runs / task), str(store), str(sliding), "--tasks", task]
        embed_args += ["--policy", "sliding", "--hop", str(args.segment_hop)]
        key = {"args": embed_args, "inputs": _fingerprint(checkpoint, store / "index.parquet")}
        stages.run(f"embed sliding_{task}", key, lambda a=embed_args: main(["embed", *a]))
        out = workdir / "segmentation" / task
        segment_args = [str(store), str(sliding), str(out), "--hop", str(args.segment_hop)]
        segment_args += ["--features", args.segment_features, "--protocols", args.segment_protocols]
        key = {"args": segment_args, "inputs": _fingerprint(sliding)}
        stages.run(f"segment {task}", key, lambda a=segment_args: main(["segment", *a]))
        segmented.append(out)

    evaluate_args = [*map(str, outputs), str(report), "--store", str(store), "--run", str(runs / tasks[0])]
    evaluate_args += ["--trees", str(args.trees), "--segmentation", *map(str, segmented)]
    key = {
        "args": evaluate_args,
        "inputs": _fingerprint(*outputs, *(s / RESULTS_FILE for s in segmented)),
    }
    stages.run("evaluate", key, lambda: main(["evaluate", *evaluate_args]))

    timings = {name: round(seconds, 1) for name, seconds in stages.times.items()}
    write_atomic(workdir / "timings.json", json.dumps(timings, indent=2) + "\n")
    print("demo: wall time per stage (s): " + ", ".join(f"{k} {v}" for k, v in timings.items()))
    print(f"demo: report at {report / 'report.html'}")
    return 0
