"""``segment``: every frame of every trial of an embeddings table (or of a store) labelled, under LOUO and
LOSO.

Per task, feature set, protocol and fold, a small MS-TCN (offline and causal) is trained on the training
trials and predicts the held-out ones; the folds are the store's (``fold_louo``/``fold_loso``, or from
the trial names), checked at the trial level so that no surgeon (LOUO) or trial number (LOSO) is on both
sides. Features are standardised per column on each fold's training trials. The models are small and
their steps tiny, so folds train in parallel processes with one torch thread each.

Outputs in OUT: ``results.json`` (every number, the settings and the folds), ``segmentation.md`` and
``.html`` (the report), ``predictions.parquet`` (every frame of every trial under every model),
``timelines/<Task>/<trial>.png``, ``mcap/<Task>/<trial>.predicted.mcap`` (for Foxglove, beside the store
file) and ``models.pt`` (the embeddings models, for ``surgeme recognise``).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

import surgeme
from surgeme.console import progress as show_progress
from surgeme.errors import SurgemeError
from surgeme.files import atomic_path, check_writable, write_results
from surgeme.locks import WriterLock
from surgeme.pictures import label_order
from surgeme.protocols import Split, Unsupported, group_splits, mean_std
from surgeme.segmentation import model as tcn
from surgeme.segmentation import report
from surgeme.segmentation.features import (
    TrialSequence,
    check_table,
    load_sequences,
    standardiser,
    store_sequences,
    to_frames,
)
from surgeme.segmentation.metrics import score_fold, score_trial
from surgeme.segmentation.models_file import (
    EVERY_TRIAL,
    MODELS_FILE,
    FoldModels,
    ModelsFile,
    TaskModels,
    TemporalModel,
    write_models,
)
from surgeme.segmentation.recording import write_trial
from surgeme.segmentation.settings import SegmentSettings
from surgeme.segmentation.timeline import timeline_figure
from surgeme.store import DEFAULT_HOP, TableInfo, open_store, read_embeddings
from surgeme.store.flow import flow_settings
from surgeme.store.store import Store
from surgeme.vocabulary import UNLABELLED

PREDICTIONS_FILE = "predictions.parquet"

METHOD: dict[str, str] = {
    "offline_frames": "class probabilities interpolated linearly between window centres",
    "causal_frames": "class probabilities held from the last window centre at or before the frame",
    "standardised": "every feature column, on each fold's training trials",
    "excluded": "frames outside every annotated segment (gesture '')",
    "accuracy": "pooled over the scored frames of a fold's test trials",
    "edit": "mean over a fold's test trials",
    "f1": "from true/false positives and false negatives summed over a fold's test trials",
    "summary": "mean and population std (ddof 0) over folds",
}
"""How the numbers of results.json are made, as it states them."""

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Job:
    """One model to train: on ``train`` (indices into the task's trials), predicting ``test``."""

    task: str
    features: str
    protocol: str
    fold: str
    model: str
    train: tuple[int, ...]
    test: tuple[int, ...]

    @property
    def key(self) -> tuple[str, str, str, str, str]:
        return self.task, self.features, self.protocol, self.fold, self.model


def trial_folds(trials: list[str], store: Store, protocol: str) -> tuple[list[Split], str]:
    """Leave-one-group-out splits of the named trials (indices into ``trials``), checked for leakage."""
    return group_splits(store.trials.loc[trials].reset_index(drop=True), protocol)


def targets(trial: TrialSequence, classes: list[str]) -> np.ndarray:
    """The class index of every step's centre frame, ``IGNORE`` where it is unlabelled."""
    index = {name: i for i, name in enumerate(classes)}
    return np.array([index.get(g, tcn.IGNORE) for g in trial.truth[trial.centres]], dtype=np.int64)


def fit_job(
    train: list[np.ndarray],
    train_targets: list[np.ndarray],
    test: list[np.ndarray],
    classes: int,
    settings: SegmentSettings,
    causal: bool,
    single_thread: bool,
) -> dict:
    """Train one model and predict the test sequences: the model's parts and the (K, C) probabilities."""
    if single_thread:
        torch.set_num_threads(1)
    started = time.perf_counter()
    mean, std = standardiser(train)
    model = tcn.fit(
        [(x - mean) / std for x in train],
        train_targets,
        classes,
        causal=causal,
        stages=settings.stages,
        layers=settings.layers,
        channels=settings.channels,
        dropout=settings.dropout,
        epochs=settings.epochs,
        lr=settings.lr,
        batch_size=settings.batch_size,
        smoothing=settings.smoothing,
        tau=settings.tau,
        seed=settings.seed,
    )
    return {
        "model": TemporalModel(
            model.config, model.state_dict(), torch.from_numpy(mean), torch.from_numpy(std)
        ),
        "probabilities": [tcn.predict(model, (x - mean) / std) for x in test],
        "seconds": time.perf_counter() - started,
    }


def _train_all(
    jobs: list[Job], tasks: dict, classes: dict, settings: SegmentSettings, progress: bool
) -> list[dict]:
    def arguments(job: Job) -> tuple:
        trials = tasks[job.task]
        return (
            [trials[i].features(job.features) for i in job.train],
            [targets(trials[i], classes[job.task]) for i in job.train],
            [trials[i].features(job.features) for i in job.test],
            len(classes[job.task]),
            settings,
            job.model == "causal",
        )

    out = []
    with show_progress(len(jobs), "segment", "models", enabled=progress) as bar:
        if settings.jobs <= 1 or len(jobs) < 2:
            for job in jobs:
                out.append(fit_job(*arguments(job), single_thread=False))
                bar.update()
            return out
        from joblib import Parallel, delayed

        parallel = Parallel(n_jobs=settings.jobs, return_as="generator", backend="loky")
        for fitted in parallel(delayed(fit_job)(*arguments(job), single_thread=True) for job in jobs):
            out.append(fitted)
            bar.update()
    return out


def _plan(
    tasks: dict[str, list[TrialSequence]], store: Store, settings: SegmentSettings, notes: list[str]
) -> tuple[list[Job], dict]:
    """Every model to train, and the folds of every (task, protocol)."""
    jobs, folds = [], {}
    for task, trials in tasks.items():
        for protocol in settings.protocols:
            try:
                splits, origin = trial_folds([t.trial for t in trials], store, protocol)
            except Unsupported as reason:
                message = f"{task} {protocol}: skipped: {reason}"
                notes.append(message)
                log.warning(message)
                continue
            folds[task, protocol] = {"origin": origin, "splits": splits}
            for features in settings.features:
                for model in settings.models:
                    for split in splits:
                        train, test = tuple(split.train.tolist()), tuple(split.test.tolist())
                        jobs.append(Job(task, features, protocol, split.name, model, train, test))
        if "embeddings" in settings.features and "causal" in settings.models:
            everything = tuple(range(len(trials)))
            jobs.append(Job(task, "embeddings", EVERY_TRIAL, "", "causal", everything, ()))
    return jobs, folds


def segment(
    store_path: Path | str,
    table: Path | str | None,
    out: Path | str,
    settings: SegmentSettings | None = None,
    *,
    progress: bool = True,
) -> dict:
    """Segment every trial of ``table`` (a sliding-window embeddings table of ``store_path``) into OUT;
    returns what ``results.json`` holds. Every check that can fail is made before any training.

    With no table (``--features kinematics`` only) every annotated trial of the store is segmented from
    its kinematics, at the centres of sliding windows every ``settings.hop`` frames (``DEFAULT_HOP``
    when None), the same steps a table of that hop would give.
    """
    settings = settings or SegmentSettings()
    settings.check()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SurgemeError(f"{out}: exists and is not a folder")
    started = time.perf_counter()
    store = open_store(store_path)
    if table is None:
        if set(settings.features) != {"kinematics"}:
            raise SurgemeError(
                "--features embeddings and both need an embeddings table (surgeme embed RUN STORE "
                "OUT.parquet --policy sliding); --features kinematics needs only the store"
            )
        settings = dataclasses.replace(settings, hop=settings.hop or DEFAULT_HOP)
        tasks, info, checkpoints = store_sequences(store, settings.hop), None, []
    else:
        table = Path(table)
        rows, embeddings, info = read_embeddings(table)
        settings = dataclasses.replace(settings, hop=check_table(table, info, store, settings.hop))
        tasks = load_sequences(store, rows, embeddings, table, settings.hop)
        checkpoints = sorted(set(rows["checkpoint"].astype(str)))
    check_writable(out)
    with WriterLock(out, "segmentation folder"):
        classes = {
            task: label_order([g for t in trials for g in set(t.truth.tolist()) if g != UNLABELLED])
            for task, trials in tasks.items()
        }
        notes: list[str] = []
        jobs, folds = _plan(tasks, store, settings, notes)
        if not folds:
            raise SurgemeError(f"{table or store.root}: no protocol can be run ({'; '.join(notes)})")
        for task, trials in tasks.items():
            log.info(f"{task}: {len(trials)} trials, {len(classes[task])} gestures")
        log.info(f"training {len(jobs)} models ({settings.jobs} processes)")
        trained = _train_all(jobs, tasks, classes, settings, progress)
        fitted = {job.key: (job, result) for job, result in zip(jobs, trained, strict=True)}
        training_s = time.perf_counter() - started

        results, frames = _score(tasks, classes, folds, fitted, settings)
        predictions = pd.concat(frames, ignore_index=True)
        with atomic_path(out / PREDICTIONS_FILE) as temporary:
            predictions.to_parquet(temporary, index=False)
        primary = _primary(settings)
        drawn = _timelines(tasks, predictions, settings, out, progress)
        _recordings(tasks, classes, fitted, predictions, primary, settings, info, store, out)
        models = _save_models(tasks, classes, fitted, settings, table, info, store, out)
        everything = {
            "surgeme_version": surgeme.__version__,
            "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "settings": settings.to_json(),
            "method": {
                "time_base": f"one step per sliding window (every {settings.hop} frames), at its centre"
            }
            | METHOD,
            "inputs": {
                "table": None if table is None else str(table),
                "table_metadata": {} if info is None else info.to_metadata(),
                "store": str(store.root),
                "store_identity": store.identity(),
                "checkpoints": checkpoints,
            },
            "tasks": {
                task: {
                    "trials": len(trials),
                    "classes": classes[task],
                    "frames": int(sum(t.n_frames for t in trials)),
                    "unlabelled_frames": int(sum((t.truth == UNLABELLED).sum() for t in trials)),
                    "steps": int(sum(len(t.centres) for t in trials)),
                }
                for task, trials in tasks.items()
            },
            "primary": dict(zip(("features", "protocol", "model"), primary, strict=True)),
            "results": results,
            "models": models,
            "figures": drawn,
            "warnings": notes,
            "seconds": {"training": round(training_s, 1), "total": round(time.perf_counter() - started, 1)},
        }
        write_results(out, everything, report.EARLIER_RESULTS_FILE)
        report.write(everything, out)
        return everything


def _score(
    tasks: dict[str, list[TrialSequence]],
    classes: dict[str, list[str]],
    folds: dict,
    fitted: dict[tuple, tuple[Job, dict]],
    settings: SegmentSettings,
) -> tuple[list[dict], list[pd.DataFrame]]:
    """One result per (task, features, protocol, model), and every frame's prediction."""
    results, frames = [], []
    for (task, protocol), plan in folds.items():
        trials, names = tasks[task], np.array(classes[task], dtype=object)
        for features in settings.features:
            for model in settings.models:
                per_fold = []
                for split in plan["splits"]:
                    job, result = fitted[task, features, protocol, split.name, model]
                    scored = []
                    for i, step_probabilities in zip(job.test, result["probabilities"], strict=True):
                        trial = trials[i]
                        p = to_frames(trial.centres, step_probabilities, trial.n_frames, model == "causal")
                        predicted = names[p.argmax(1)]
                        scored.append({"trial": trial.trial, **score_trial(trial.truth, predicted)})
                        frames.append(
                            pd.DataFrame(
                                {
                                    "task": task,
                                    "trial": trial.trial,
                                    "frame": np.arange(trial.n_frames, dtype=np.int32),
                                    "gesture": trial.truth.astype(str),
                                    "predicted": predicted.astype(str),
                                    "probability": p.max(1).astype(np.float32),
                                    "fold": split.name,
                                    "features": features,
                                    "protocol": protocol,
                                    "model": model,
                                }
                            )
                        )
                    per_fold.append(
                        {
                            "name": split.name,
                            "test_trials": [trials[i].trial for i in job.test],
                            "n_train_trials": len(job.train),
                            "metrics": score_fold(scored),
                            "trials": scored,
                            "seconds": round(result["seconds"], 2),
                        }
                    )
                results.append(
                    {
                        "task": task,
                        "features": features,
                        "protocol": protocol,
                        "model": model,
                        "folds_origin": plan["origin"],
                        "n_folds": len(per_fold),
                        "n_trials": sum(len(f["test_trials"]) for f in per_fold),
                        "metrics": mean_std([f["metrics"] for f in per_fold]),
                        "folds": per_fold,
                    }
                )
    return results, frames


def _primary(settings: SegmentSettings) -> tuple[str, str, str]:
    """The predictions shown on /gesture/predicted: the learned features' when measured, held-out by the
    first protocol, offline when trained."""
    features = "embeddings" if "embeddings" in settings.features else settings.features[0]
    model = "offline" if "offline" in settings.models else settings.models[0]
    return features, settings.protocols[0], model


def _timelines(
    tasks: dict[str, list[TrialSequence]],
    predictions: pd.DataFrame,
    settings: SegmentSettings,
    out: Path,
    progress: bool,
) -> list[dict]:
    """A timeline of every trial under the first protocol it was measured with; the first of each task
    goes in the report."""
    drawn = []
    trials = [t for task in tasks.values() for t in task]
    by_trial = dict(list(predictions.groupby("trial", sort=False)))
    with show_progress(len(trials), "timelines", "trials", enabled=progress) as bar:
        for trial in trials:
            bar.update()
            mine = by_trial.get(trial.trial)
            if mine is None:
                continue
            protocol = next(p for p in settings.protocols if (mine["protocol"] == p).any())
            mine = mine[mine["protocol"] == protocol]
            rows = {
                f"{features}, {model}": part["predicted"].to_numpy(dtype=object)
                for (features, model), part in mine.groupby(["features", "model"], sort=False)
            }
            fold = str(mine["fold"].iloc[0])
            path = f"timelines/{trial.task}/{trial.trial}.png"
            title = f"{trial.trial}: held out by {protocol.upper()} fold {fold}"
            timeline_figure(trial.truth, rows, trial.fps, title, out / path)
            first = not any(d["task"] == trial.task for d in drawn)
            drawn.append({"path": path, "task": trial.task, "trial": trial.trial, "in_report": first})
    return drawn


def _recordings(
    tasks: dict[str, list[TrialSequence]],
    classes: dict[str, list[str]],
    fitted: dict[tuple, tuple[Job, dict]],
    predictions: pd.DataFrame,
    primary: tuple[str, str, str],
    settings: SegmentSettings,
    table_info: TableInfo | None,
    store: Store,
    out: Path,
) -> None:
    """``mcap/<Task>/<trial>.predicted.mcap``: the primary model's predictions and probabilities on
    /gesture/predicted, every other model's on /gesture/predicted/<features>/<protocol>/<model>."""
    features, protocol, model = primary
    by_trial = dict(list(predictions.groupby("trial", sort=False)))
    for task, trials in tasks.items():
        names = classes[task]
        for index, trial in enumerate(trials):
            mine = by_trial.get(trial.trial)
            if mine is None:
                continue
            others, main = {}, None
            for (f, p, m), part in mine.groupby(["features", "protocol", "model"], sort=False):
                description = f"{f} features, {p} fold {part['fold'].iloc[0]}, {m} MS-TCN"
                labels = part["predicted"].to_numpy(dtype=object)
                if (f, p, m) == primary:
                    main = (description, labels, part["fold"].iloc[0])
                else:
                    others[f"{f}/{p}/{m}"] = (description, labels)
            if main is None:
                continue
            job, result = fitted[task, features, protocol, main[2], model]
            steps = result["probabilities"][job.test.index(index)]
            probabilities = to_frames(trial.centres, steps, trial.n_frames, model == "causal")
            info = {
                "task": task,
                "trial": trial.trial,
                "store": str(store.root),
                "store_identity": store.identity(),
                "store_file": str(store.trials.loc[trial.trial, "file"]),
                "checkpoint": str(table_info.run or "") if table_info else "",
                "weights": str(table_info.weights or "") if table_info else "",
                "primary": f"{features}/{protocol}/{model}",
                "fold": str(main[2]),
                "hop": str(settings.hop),
            }
            path = out / "mcap" / task / f"{trial.trial}.predicted.mcap"
            path.parent.mkdir(parents=True, exist_ok=True)
            write_trial(path, trial.fps, names, (main[0], main[1], probabilities), others, info)


def _save_models(
    tasks: dict[str, list[TrialSequence]],
    classes: dict[str, list[str]],
    fitted: dict[tuple, tuple[Job, dict]],
    settings: SegmentSettings,
    table: Path | None,
    info: TableInfo | None,
    store: Store,
    out: Path,
) -> dict | None:
    """``models.pt``: the embeddings models of every fold and the causal one trained on every trial, with
    what ``recognise`` needs to feed them (the table's encoder, the store's flow); None if none trained."""
    chosen = [(job, result) for job, result in fitted.values() if job.features == "embeddings"]
    if not chosen:
        (out / MODELS_FILE).unlink(missing_ok=True)  # an earlier run's models would not match this one
        return None
    flows = store.trials[["flow_algorithm", "flow_params", "width", "height"]].drop_duplicates()
    flow = None
    if len(flows) == 1:
        row = flows.iloc[0]
        flow = flow_settings(
            str(row["flow_algorithm"]), json.loads(row["flow_params"]), int(row["width"]), int(row["height"])
        )
    models: dict[str, TaskModels] = {}
    for job, result in chosen:
        entry = models.setdefault(job.task, TaskModels(tuple(classes[job.task]), {}))
        test_trials = tuple(tasks[job.task][i].trial for i in job.test)
        fold = entry.folds.setdefault(job.protocol, {}).setdefault(job.fold, FoldModels(test_trials, {}))
        fold.models[job.model] = result["model"]
    content = ModelsFile(
        hop=settings.hop,
        encoder=info,
        flow=flow,
        tasks=models,
        settings=settings.to_json(),
        table=str(table),
        store={"root": str(store.root), "identity": store.identity()},
    )
    write_models(out / MODELS_FILE, content)
    return {
        "file": MODELS_FILE,
        "features": "embeddings",
        "flow": flow,
        "every_trial": [t for t, e in models.items() if EVERY_TRIAL in e.folds],
    }
