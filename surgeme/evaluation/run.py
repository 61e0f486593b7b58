"""Orchestration: tables in, one result per (representation, task, target, protocol), figures, report out.

Each input table is cut into *subjects*: the windows of one evaluated task under one representation
(a checkpoint, ``untrained`` for the random-encoder baseline, ``kinematics`` for the raw baseline).
A learned subject whose task is not among its ``encoder_tasks`` is a transfer result. Rows are sorted
by (trial, start_frame) before splitting, so every representation of the same windows gets the same
random splits and the same folds, and differences between rows of the report are the representation's.
"""

from __future__ import annotations

import datetime as dt
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

import surgeme
from surgeme.errors import SurgemeError
from surgeme.evaluation import figures, report
from surgeme.evaluation.baselines import kinematics_table
from surgeme.evaluation.classifier import BoostedTrees
from surgeme.evaluation.metrics import classification_metrics, confusion, mean_std
from surgeme.evaluation.protocols import PROTOCOLS, Unsupported, make_splits
from surgeme.learners.metrics import loss_curve
from surgeme.store.embeddings import KINEMATICS, UNTRAINED, read_embeddings
from surgeme.store.windows import DEFAULT_HOP

TARGETS: tuple[str, ...] = ("gesture", "skill")
BASELINES: tuple[str, ...] = ("kinematics", "random-encoder")
REPRESENTATIONS: tuple[str, ...] = ("learned", "random-encoder", "kinematics")
UMAP_MODES: tuple[str, ...] = ("learned", "all", "none")


def warn(notes: list[str], message: str) -> None:
    """One line on stderr that does not tear the progress bar, kept in ``notes`` for the report."""
    notes.append(message)
    tqdm.write(f"surgeme evaluate: warning: {message}", file=sys.stderr)


@dataclass
class Subject:
    """The windows of one evaluated task under one representation."""

    representation: str
    encoder_tasks: str
    checkpoint: str
    task: str
    source: str
    rows: pd.DataFrame
    features: np.ndarray

    @property
    def kind(self) -> str:
        """``transfer`` when the encoder learned other tasks; empty ``encoder_tasks`` means every task."""
        trained_on = [t for t in self.encoder_tasks.split(",") if t]
        transfer = self.representation == "learned" and trained_on and self.task not in trained_on
        return "transfer" if transfer else "in-task"

    def describe(self) -> str:
        encoder = f"encoder {self.encoder_tasks}" if self.encoder_tasks else "no encoder"
        return f"{self.task} ({self.representation}, {encoder}, {self.kind})"


def representation_of(checkpoint: str) -> str:
    return {UNTRAINED: "random-encoder", KINEMATICS: "kinematics"}.get(checkpoint, "learned")


def subjects_of(source: str, rows: pd.DataFrame, features: np.ndarray) -> list[Subject]:
    rows = rows.reset_index(drop=True).fillna({"encoder_tasks": "", "checkpoint": ""})
    subjects = []
    keys = ["task", "encoder_tasks", "checkpoint"]
    for (task, encoder_tasks, checkpoint), index in rows.groupby(keys, sort=True).indices.items():
        part = rows.iloc[index].sort_values(["trial", "start_frame"], kind="stable")
        subjects.append(
            Subject(
                representation=representation_of(str(checkpoint)),
                encoder_tasks=str(encoder_tasks),
                checkpoint=str(checkpoint),
                task=str(task),
                source=source,
                rows=part.reset_index(drop=True),
                features=features[part.index.to_numpy()],
            )
        )
    return subjects


def _labels(rows: pd.DataFrame, target: str) -> tuple[np.ndarray, np.ndarray]:
    """The windows that carry a label for ``target`` (sliding windows may not), and those labels."""
    values = rows[target]
    keep = values.notna().to_numpy() & (values.astype(str).str.len() > 0).to_numpy()
    return np.flatnonzero(keep), values[keep].astype(str).to_numpy()


def evaluate_subject(
    subject: Subject, target: str, protocol: str, params: dict, n_splits: int = 5, seed: int = 0
) -> dict:
    """One result: metrics per fold, their mean and std, and the confusion matrix summed over folds.

    Raises ``Unsupported`` when the data cannot support the combination (a single class, a single
    surgeon for LOUO, ...); a fold whose training side has a single class is skipped and recorded.
    """
    keep, labels = _labels(subject.rows, target)
    classes = figures.label_order(labels)
    if len(classes) < 2:
        only = classes[0] if classes else "none"
        raise Unsupported(f"only one {target} class ({only}) among {len(labels)} labelled windows")
    rows, features = subject.rows.iloc[keep].reset_index(drop=True), subject.features[keep]
    splits, origin = make_splits(protocol, rows, labels, n_splits=n_splits, seed=seed)
    folds, scored, total = [], [], np.zeros((len(classes), len(classes)), dtype=np.int64)
    for split in splits:
        train, test = labels[split.train], labels[split.test]
        fold = {"name": split.name, "n_train": len(train), "n_test": len(test)}
        if len(set(train.tolist())) < 2:
            fold["skipped"] = f"training side has a single {target} class ({train[0]})"
            folds.append(fold)
            continue
        predicted = BoostedTrees(**params).fit(features[split.train], train).predict(features[split.test])
        values, counts = np.unique(train, return_counts=True)
        majority = values[counts.argmax()]
        fold["metrics"] = classification_metrics(test, predicted)
        fold["majority_accuracy"] = float(np.mean(test == majority))
        fold["test_windows_of_unseen_classes"] = int(np.sum(~np.isin(test, values)))
        total += confusion(test, predicted, classes)
        scored.append(fold)
        folds.append(fold)
    if not scored:
        raise Unsupported(f"every fold skipped ({folds[0]['skipped']})")
    return {
        "status": "ok",
        "n_windows": len(labels),
        "n_folds": len(scored),
        "n_folds_skipped": len(folds) - len(scored),
        "splits": origin,
        "classes": classes,
        "metrics": mean_std([f["metrics"] for f in scored]),
        "majority_accuracy": float(np.mean([f["majority_accuracy"] for f in scored])),
        "folds": folds,
        "confusion": {"labels": classes, "matrix": total.tolist()},
    }


def _choice(values: Sequence[str], allowed: Sequence[str], what: str) -> tuple[str, ...]:
    unknown = [v for v in values if v not in allowed]
    if unknown or not values:
        raise SurgemeError(f"unknown {what} {', '.join(unknown) or '(none)'} (expected {', '.join(allowed)})")
    return tuple(dict.fromkeys(values))


def load_subjects(
    tables: Sequence[Path | str], baselines: Sequence[str], store: Path | str | None, notes: list[str]
) -> tuple[list[Subject], list[dict]]:
    subjects, inputs, policies = [], [], set()
    for path in tables:
        rows, embeddings, metadata = read_embeddings(path)
        policies.add((metadata.get("policy", "segment"), metadata.get("hop")))
        inputs.append(
            {"path": str(path), "rows": len(rows), "dim": int(embeddings.shape[1]), "metadata": metadata}
        )
        subjects.extend(subjects_of(str(path), rows, embeddings))
    if "random-encoder" not in baselines:
        subjects = [s for s in subjects if s.representation != "random-encoder"]
    elif not any(s.representation == "random-encoder" for s in subjects):
        warn(notes, "random-encoder baseline skipped: no table with checkpoint 'untrained' among the inputs")
    if "kinematics" in baselines:
        if store is not None:
            if len(policies) > 1:
                raise SurgemeError(
                    f"the tables embed windows of different policies {sorted(policies, key=str)}; "
                    "the kinematics baseline needs one set of windows"
                )
            policy, hop = policies.pop() if policies else ("segment", None)
            tasks = sorted({s.task for s in subjects})
            rows, features = kinematics_table(store, policy, tasks, hop or DEFAULT_HOP)
            inputs.append({"path": f"{store} (kinematics)", "rows": len(rows), "dim": int(features.shape[1])})
            subjects.extend(subjects_of(f"{store} (kinematics)", rows, features))
        elif not any(s.representation == "kinematics" for s in subjects):
            warn(
                notes,
                "kinematics baseline skipped: no --store given and no 'kinematics' table among the inputs",
            )
    else:
        subjects = [s for s in subjects if s.representation != "kinematics"]
    order = {name: i for i, name in enumerate(REPRESENTATIONS)}
    subjects.sort(key=lambda s: (s.kind, s.task, order[s.representation], s.encoder_tasks, s.checkpoint))
    return subjects, inputs


def draw_umaps(subjects: list[Subject], mode: str, out: Path, seed: int, notes: list[str]) -> list[dict]:
    chosen = [s for s in subjects if mode == "all" or (s.representation == "learned" and s.kind == "in-task")]
    drawn = []
    for n, subject in enumerate(tqdm(chosen, desc="umap", disable=None) if mode != "none" else []):
        name = f"figures/umap-{n + 1:02d}-{subject.representation}-{subject.task}.png"
        colourings = {t: subject.rows[t].fillna("").astype(str).to_numpy() for t in ("gesture", "skill")}
        try:
            figures.umap_figure(subject.features, colourings, subject.describe(), out / name, seed=seed)
        except SurgemeError as error:
            warn(notes, f"UMAP skipped: {error}")
            continue
        drawn.append(
            {
                "path": name,
                "kind": "umap",
                "task": subject.task,
                "representation": subject.representation,
                "caption": f"UMAP of {subject.describe()}, coloured by gesture and by skill",
            }
        )
    return drawn


def evaluate(
    tables: Sequence[Path | str],
    out: Path | str,
    protocols: Sequence[str] = PROTOCOLS,
    targets: Sequence[str] = TARGETS,
    baselines: Sequence[str] = BASELINES,
    store: Path | str | None = None,
    run: Path | str | None = None,
    umap: str = "learned",
    classifier: dict | None = None,
    n_splits: int = 5,
    seed: int = 0,
) -> dict:
    """Evaluate every table under every protocol and target; write OUT/report.{md,html}, results.json.

    ``classifier`` overrides ``BoostedTrees`` parameters (tests use fewer trees). Returns the results
    dict that ``results.json`` holds.
    """
    protocols = _choice(protocols, PROTOCOLS, "protocol(s)")
    targets = _choice(targets, TARGETS, "target(s)")
    baselines = _choice(baselines, BASELINES, "baseline(s)") if baselines else ()
    _choice([umap], UMAP_MODES, "UMAP mode")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SurgemeError(f"{out}: exists and is not a folder")
    if not tables:
        raise SurgemeError("no embeddings table given")
    run_metrics = figures.read_run_metrics(run) if run is not None else None
    params = {"random_state": seed, **(classifier or {})}
    notes: list[str] = []
    subjects, inputs = load_subjects(tables, baselines, store, notes)
    results: list[dict] = []
    combinations = [(s, t, p) for s in subjects for t in targets for p in protocols]
    for subject, target, protocol in tqdm(combinations, desc="evaluate", unit="combination", disable=None):
        result = {
            "representation": subject.representation,
            "encoder_tasks": subject.encoder_tasks,
            "checkpoint": subject.checkpoint,
            "task": subject.task,
            "kind": subject.kind,
            "source": subject.source,
            "target": target,
            "protocol": protocol,
            "n_features": int(subject.features.shape[1]),
        }
        try:
            result.update(evaluate_subject(subject, target, protocol, params, n_splits=n_splits, seed=seed))
        except Unsupported as reason:
            result.update({"status": "skipped", "reason": str(reason), "n_windows": len(subject.rows)})
            warn(notes, f"{subject.describe()} {target} {protocol}: skipped: {reason}")
        results.append(result)
    out.mkdir(parents=True, exist_ok=True)
    drawn = draw_umaps(subjects, umap, out, seed, notes)
    if run_metrics is not None:
        loss_curve(run_metrics, out / "figures" / "loss.png", title=f"learner loss ({Path(run).name})")
        drawn.append({"path": "figures/loss.png", "kind": "loss", "caption": "Learner loss per epoch"})
    everything = {
        "surgeme_version": surgeme.__version__,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "settings": {
            "protocols": list(protocols),
            "targets": list(targets),
            "baselines": list(baselines),
            "n_random_splits": n_splits,
            "random_test_fraction": 0.25,
            "seed": seed,
            "classifier": BoostedTrees(**params).get_params(),
            "std": "population std over folds, ddof=0",
        },
        "inputs": inputs,
        "results": results,
        "warnings": notes,
        "figures": drawn,
        "run": None if run_metrics is None else {"path": str(run), "epochs": run_metrics.to_dict("records")},
    }
    report.write_report(everything, out)
    return everything
