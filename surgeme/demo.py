"""`surgeme demo [WORKDIR]`: the whole pipeline on a small synthetic JIGSAWS set, end to end.

synth -> ingest -> train (one encoder per task) -> embed (every encoder on every task, plus the
untrained encoder) -> segment (each task's encoder, sliding windows every 5 frames; the embeddings under
LOUO, so that the demo stays within 15 minutes on 2 cores) -> evaluate -> report. Each stage calls the
library function its subcommand calls, with the settings its flags would give, and prints the line the
subcommand prints, so the demo exercises the code a user runs on the real release, and the encoders
train with ``surgeme train``'s defaults (the learner at the store's resolution) on a store of demo size.
A second run reuses what is done: ingest and train resume by themselves, and the other stages are
skipped when a stamp in ``WORKDIR/.demo/`` says their inputs and settings have not changed.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path

from surgeme import console
from surgeme.arguments import CommaLists, comma_list, size_type
from surgeme.errors import SurgemeError
from surgeme.evaluation import command as evaluate_command
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.files import RESULTS_FILE, write_atomic
from surgeme.ingest.settings import IngestSettings
from surgeme.learners import embed_command, train_command
from surgeme.learners.settings import EmbedSettings, TrainSettings
from surgeme.options import flag_type
from surgeme.segmentation import command as segment_command
from surgeme.segmentation.settings import SegmentSettings
from surgeme.synth import command as synth_command
from surgeme.synth.settings import SynthSettings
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
    for name in ("tasks", "surgeons"):
        parser.add_argument(
            f"--{name}",
            action=CommaLists,
            type=comma_list,
            default=comma_list(DEFAULTS[name]),
            help=f"{name}, comma-separated (or repeat the flag)",
        )
    parser.add_argument("--trials", type=int, default=DEFAULTS["trials"], help="trials per surgeon")
    parser.add_argument(
        "--seconds",
        type=float,
        default=DEFAULTS["seconds"],
        help="an expert's Suturing trial length (synth --seconds)",
    )
    parser.add_argument(
        "--video-size", type=size_type, default=DEFAULTS["video_size"], help="synthetic video WxH"
    )
    parser.add_argument(
        "--store-size", type=size_type, default=DEFAULTS["store_size"], help="stored flow WxH (ingest --size)"
    )
    train = TrainSettings()
    parser.add_argument(
        "--learner-size",
        type=flag_type(TrainSettings, "size"),
        default=DEFAULTS["learner_size"],
        help="encoder input WxH, or store (train --size)",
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
    parser.add_argument(
        "--segment-features", type=comma_list, default=DEFAULTS["segment_features"], help="segment --features"
    )
    parser.add_argument(
        "--segment-protocols",
        type=comma_list,
        default=DEFAULTS["segment_protocols"],
        help="segment --protocols",
    )
    parser.add_argument("--seed", type=int, default=0)


class _Stages:
    """Runs named stages, skipping those whose stamp matches, and keeps each stage's wall time.

    A stage's log lines name its command (``surgeme train: ...``), as when it runs on its own."""

    def __init__(self, workdir: Path, args: argparse.Namespace) -> None:
        self.stamps = workdir / ".demo"
        self.stamps.mkdir(parents=True, exist_ok=True)
        self.times: dict[str, float] = {}
        self.verbosity = console.VERBOSE if args.verbose else console.QUIET if args.quiet else console.NORMAL
        self.progress = not args.no_progress

    def run(self, name: str, key: dict | None, action: Callable[[], int | None]) -> None:
        """Run ``action`` unless ``key`` (JSON: settings, paths, input fingerprints) is the stamp's."""
        stamp = self.stamps / f"{name}.json"
        started = time.perf_counter()
        key = None if key is None else json.loads(json.dumps(key, sort_keys=True, default=str))
        if key is not None and stamp.is_file() and json.loads(stamp.read_text()) == key:
            print(f"demo: {name}: up to date, reused")
        else:
            print(f"demo: {name} ...", flush=True)
            console.configure(name.split()[0], self.verbosity, self.progress)
            try:
                status = action()
            except SurgemeError as error:
                raise SurgemeError(f"stage {name}: {error}") from None
            finally:
                console.configure("demo", self.verbosity, self.progress)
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
    # the library loads here, not for --help
    from surgeme.evaluation.run import evaluate
    from surgeme.ingest.pipeline import ingest_tree
    from surgeme.learners.embed import embed
    from surgeme.learners.train import train
    from surgeme.segmentation.run import segment
    from surgeme.synth import generate

    workdir: Path = args.workdir
    tasks: list[str] = args.tasks
    progress = not args.quiet
    jigsaws, store = workdir / "jigsaws", workdir / "store"
    runs, tables, report = workdir / "runs", workdir / "embeddings", workdir / "report"
    stages = _Stages(workdir, args)

    synth = SynthSettings(
        tasks=tuple(tasks),
        surgeons=tuple(args.surgeons),
        trials=args.trials,
        seconds=args.seconds,
        size=args.video_size,
        seed=args.seed,
        workers=args.workers,
    )

    def write_tree() -> None:
        print(synth_command.summary(generate(jigsaws, synth, progress=progress)))

    stages.run("synth", {"out": jigsaws, "settings": dataclasses.asdict(synth)}, write_tree)

    ingest = IngestSettings(size=args.store_size, tasks=tuple(tasks), workers=args.workers)

    def ingest_store() -> int:
        ingested = ingest_tree(jigsaws, store, ingest, progress=progress)
        print(ingested.summary())
        return ingested.exit_status

    stages.run("ingest", None, ingest_store)

    for task in tasks:
        run_dir = runs / task
        learner = TrainSettings(
            tasks=(task,),
            size=args.learner_size,
            epochs=args.epochs,
            embedding_dim=args.embedding_dim,
            seed=args.seed,
        )

        def train_encoder(run_dir: Path = run_dir, learner: TrainSettings = learner) -> None:
            resume = (run_dir / "checkpoint.pt").is_file()
            metrics = train(store, run_dir, learner, resume=resume, progress=progress)
            if len(metrics):
                print(train_command.summary(metrics, run_dir))

        stages.run(f"train {task}", None, train_encoder)

    def embedding(name: str, run_dir: Path, out: Path, settings: EmbedSettings) -> None:
        """The stage that embeds ``out`` with ``run_dir``'s encoder, unless it is up to date."""
        inputs = _fingerprint(run_dir / "checkpoint.pt", store / "index.parquet")
        key = {
            "run": run_dir,
            "store": store,
            "out": out,
            "settings": dataclasses.asdict(settings),
            "inputs": inputs,
        }

        def write_table() -> None:
            print(embed_command.summary(embed(run_dir, store, out, settings, progress=progress), out))

        stages.run(f"embed {name}", key, write_table)

    outputs: list[Path] = []
    for encoder_task in tasks:
        for task, untrained in [(task, False) for task in tasks] + [(encoder_task, True)]:
            name = f"untrained_{task}" if untrained else f"{encoder_task}_on_{task}"
            out = tables / f"{name}.parquet"
            embedding(name, runs / encoder_task, out, EmbedSettings(tasks=(task,), untrained=untrained))
            outputs.append(out)

    segmented: list[Path] = []
    segmenting = SegmentSettings(
        features=tuple(args.segment_features), protocols=tuple(args.segment_protocols)
    )
    for task in tasks:
        sliding = tables / f"sliding_{task}.parquet"
        windows = EmbedSettings(policy="sliding", hop=args.segment_hop, tasks=(task,))
        embedding(f"sliding_{task}", runs / task, sliding, windows)
        out = workdir / "segmentation" / task
        key = {"store": store, "table": sliding, "out": out, "settings": dataclasses.asdict(segmenting)}

        def segment_task(sliding: Path = sliding, out: Path = out) -> None:
            results = segment(store, sliding, out, segmenting, progress=progress)
            print(segment_command.summary(results, out))

        stages.run(f"segment {task}", key | {"inputs": _fingerprint(sliding)}, segment_task)
        segmented.append(out)

    evaluating = EvaluateSettings(trees=args.trees)
    sources = {"store": store, "run": runs / tasks[0], "segmentation": segmented}
    key = {"tables": outputs, "out": report, **sources, "settings": dataclasses.asdict(evaluating)}
    inputs = _fingerprint(*outputs, *(s / RESULTS_FILE for s in segmented))

    def evaluate_all() -> None:
        results = evaluate(outputs, report, evaluating, **sources, progress=progress)
        print(evaluate_command.summary(results, report))

    stages.run("evaluate", key | {"inputs": inputs}, evaluate_all)

    timings = {name: round(seconds, 1) for name, seconds in stages.times.items()}
    write_atomic(workdir / "timings.json", json.dumps(timings, indent=2) + "\n")
    print("demo: wall time per stage (s): " + ", ".join(f"{k} {v}" for k, v in timings.items()))
    print(f"demo: report at {report / 'report.html'}")
    return 0
