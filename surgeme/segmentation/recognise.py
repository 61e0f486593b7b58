"""``recognise``: a run's frozen encoder and a ``segment`` output's causal MS-TCN on a recording, online.

The model folder's ``models.pt`` records what its models were fed: the embeddings table's encoder (the
hash of its weights), the hop, and the store's flow algorithm, parameters and size; the run and the
source are checked against them before any frame is read, so the temporal model never sees embeddings
of another encoder or of other flow. By default the causal model trained on every trial of the store is
used (on one of those trials it has seen the answer); ``held_out`` picks the fold model that never saw
the source's trial instead.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from surgeme.errors import SurgemeError
from surgeme.files import remove_abandoned
from surgeme.learners.settings import check_size
from surgeme.segmentation import model as tcn
from surgeme.segmentation.models_file import EVERY_TRIAL, ModelsFile, TemporalModel, read_models
from surgeme.segmentation.online import (
    LAG_FRAMES,
    Prediction,
    Recogniser,
    Source,
    open_source,
    play,
    torch_encoder,
)
from surgeme.segmentation.recording import PredictionWriter
from surgeme.segmentation.settings import RecogniseSettings
from surgeme.store.flow import flow_function

if TYPE_CHECKING:
    from surgeme.learners.precision import Compute
    from surgeme.learners.settings import TrainSettings


@dataclass(frozen=True)
class Chosen:
    """The causal model to run and what it is."""

    task: str
    classes: list[str]
    model: TemporalModel
    description: str


def choose(content: ModelsFile, source: Source, settings: RecogniseSettings, folder: Path) -> Chosen:
    tasks = sorted(content.tasks)
    task = settings.task or source.task or (tasks[0] if len(tasks) == 1 else None)
    if task is None:
        raise SurgemeError(f"{source.path}: which task is it? pass --task, one of {', '.join(tasks)}")
    if task not in content.tasks:
        raise SurgemeError(f"{folder}: no models of task {task} (it has {', '.join(tasks)})")
    entry = content.tasks[task]
    if settings.held_out is None:
        fold = entry.folds.get(EVERY_TRIAL, {}).get("")
        description = f"causal MS-TCN trained on every {task} trial of the store"
    else:
        folds = entry.folds.get(settings.held_out, {})
        name = next((n for n, f in folds.items() if source.trial in f.test_trials), None)
        if name is None:
            raise SurgemeError(
                f"{folder}: trial {source.trial} is in no {settings.held_out.upper()} fold of the models "
                "(it is not a trial of their store)"
            )
        fold = folds[name]
        description = f"causal MS-TCN of {settings.held_out.upper()} fold {name} (never saw {source.trial})"
    if fold is None or "causal" not in fold.models:
        raise SurgemeError(f"{folder}: no causal model there; run surgeme segment with --models causal")
    return Chosen(task, list(entry.classes), fold.models["causal"], description)


def _encoder(run: Path, content: ModelsFile) -> tuple[torch.nn.Module, TrainSettings, Compute]:
    """The run's frozen model, its settings and how it computes, checked to be the table's encoder."""
    from surgeme.learners.embed import weights_identity
    from surgeme.learners.encoder import load_encoder, read_run

    untrained = content.encoder.untrained
    trained, state = read_run(run, untrained)
    if weights_identity(run, trained, untrained) != content.encoder.weights:
        raise SurgemeError(
            f"{run}: not the encoder whose embeddings the models learned from ({content.encoder.run})"
        )
    if tuple(trained.cameras) != ("left",):
        raise SurgemeError(
            f"{run}: an encoder of cameras {'+'.join(trained.cameras)}; recognise reads the left one"
        )
    model, compute = load_encoder(trained, state, torch.device("cpu"))
    return model, trained, compute


def _check_flow(content: ModelsFile, source: Source, folder: Path) -> dict:
    flow = content.flow
    if flow is None:
        raise SurgemeError(f"{folder}: the models' store mixes flow settings; recognise needs one")
    if source.flow is not None and json.dumps(source.flow, sort_keys=True) != json.dumps(
        flow, sort_keys=True
    ):
        theirs, ours = (f"{f['algorithm']} at {f['width']}x{f['height']}" for f in (source.flow, flow))
        raise SurgemeError(
            f"{source.path}: flow {theirs}, not the models' store's {ours} with the same parameters"
        )
    return flow


def build(
    run: Path | str, source: Source, folder: Path | str, settings: RecogniseSettings
) -> tuple[Recogniser, dict]:
    """The recogniser for ``source``, and what it runs (for the output's metadata)."""
    settings.check()
    run, folder = Path(run), Path(folder)
    content = read_models(folder)
    hop = content.hop if settings.hop is None else settings.hop
    if hop != content.hop:
        raise SurgemeError(
            f"--hop {hop}: the models step once every {content.hop} frames (the hop they were trained at)"
        )
    chosen = choose(content, source, settings, folder)
    flow = _check_flow(content, source, folder)
    model, trained, compute = _encoder(run, content)
    check_size(trained.size, (flow["width"], flow["height"]), f"{run}: the encoder's input")
    streaming = tcn.Streaming(tcn.build(chosen.model.config, chosen.model.state))
    mean, std = chosen.model.mean.numpy(), chosen.model.std.numpy()
    recogniser = Recogniser(
        flow=flow_function(flow["algorithm"], flow["params"]),
        size=(flow["width"], flow["height"]),
        hop=hop,
        encoder=torch_encoder(model, trained.size, compute),
        step=lambda embedding: streaming.step((embedding - mean) / std),
        classes=chosen.classes,
        images=trained.images,
    )
    info = {
        "task": chosen.task,
        "trial": source.trial,
        "source": str(source.path),
        "run": str(run),
        "models": str(folder),
        "model": chosen.description,
        "hop": str(hop),
        "flow": f"{flow['algorithm']} at {flow['width']}x{flow['height']}",
        "compute": json.dumps(compute.describe()),
        "lag": f"a prediction labels the frame {LAG_FRAMES} frames before the one that completed its window",
    }
    return recogniser, info


def recognise(
    run: Path | str,
    source_path: Path | str,
    folder: Path | str,
    settings: RecogniseSettings | None = None,
    *,
    out: Path | str | None = None,
    emit: Callable[[str], None] = print,
) -> dict:
    """Play ``source_path`` through the recogniser; ``emit`` gets one JSON line per prediction, ``out``
    (an .mcap file) the predictions. Returns the latency summary and the predictions."""
    settings = settings or RecogniseSettings()
    source = open_source(source_path)
    recogniser, info = build(run, source, folder, settings)
    if (
        out is not None
    ):  # what an earlier run killed while writing ``out`` left (this and earlier versions' names)
        out = Path(out)
        remove_abandoned([*out.parent.glob(f".{out.name}.tmp*"), *out.parent.glob(f".{out.stem}.tmp*")])
    predictions: list[Prediction] = []
    started = time.perf_counter()
    writer = nullcontext() if out is None else PredictionWriter(out, source.fps, recogniser.classes, info)
    with writer:
        run_start = 0
        for prediction in play(source, recogniser, settings.realtime):
            emit(prediction.json(source.fps))
            if predictions and predictions[-1].gesture != prediction.gesture:
                run_start = prediction.frame
            if out is not None:
                writer.gesture(
                    prediction.frame,
                    prediction.gesture,
                    (run_start, prediction.frame),
                    prediction.probabilities,
                    description=info["model"],
                )
            predictions.append(prediction)
    seconds = time.perf_counter() - started
    return summary(predictions, recogniser.frame + 1, seconds, source.fps) | {
        "info": info,
        "predictions": predictions,
    }


def summary(predictions: list[Prediction], frames: int, seconds: float, fps: float) -> dict:
    """Latency percentiles (ms), frames per second sustained, and counts."""
    latencies = np.array([p.latency_s for p in predictions]) * 1000
    return {
        "frames": frames,
        "windows": len(predictions),
        "seconds": seconds,
        "frames_per_s": frames / seconds if seconds else float("nan"),
        "latency_ms": {
            "p50": float(np.percentile(latencies, 50)) if len(latencies) else float("nan"),
            "p99": float(np.percentile(latencies, 99)) if len(latencies) else float("nan"),
            "max": float(latencies.max()) if len(latencies) else float("nan"),
        },
        "lag_frames": LAG_FRAMES,
        "lag_s": LAG_FRAMES / fps,
    }
