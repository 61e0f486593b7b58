"""Orchestration: tables in, one result per (representation, task, target, protocol), figures, report out.

Each input table is cut into *subjects*: the windows of one evaluated task under one representation
(a checkpoint, ``untrained`` for the random-encoder baseline, ``kinematics`` for the raw baseline).
A learned subject whose task is not among its ``encoder_tasks`` is a transfer result. Rows are sorted
by (trial, start_frame) before splitting, so every representation of the same windows gets the same
random splits and the same folds, and differences between rows of the report are the representation's.

Tables must come from one store (their metadata names its identity); a mix is refused unless asked
for, and then every row names its store. The folds of every combination are fitted in parallel
processes, one XGBoost thread each: on a few cores that beats one fit at a time with all of them.
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import surgeme
from surgeme.console import progress as show_progress
from surgeme.errors import SurgemeError
from surgeme.evaluation import figures, report
from surgeme.evaluation.baselines import kinematics_table
from surgeme.evaluation.classifier import BoostedTrees
from surgeme.evaluation.metrics import classification_metrics, confusion
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.files import check_writable
from surgeme.learners.run_folder import loss_curve, read_metrics
from surgeme.locks import WriterLock
from surgeme.pictures import label_order
from surgeme.protocols import Split, Unsupported, make_splits, mean_std
from surgeme.store import DEFAULT_HOP, KINEMATICS, UNTRAINED, TableInfo, open_store, read_embeddings

REPRESENTATIONS: tuple[str, ...] = ("learned", "random-encoder", "kinematics")

log = logging.getLogger(__name__)


def warn(notes: list[str], message: str) -> None:
    """One warning line on stderr, kept in ``notes`` for the report."""
    notes.append(message)
    log.warning(message)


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
    store: str = ""
    """The store's name, set only when tables of several stores are evaluated together."""

    @property
    def kind(self) -> str:
        """``transfer`` when the encoder learned other tasks; empty ``encoder_tasks`` means every task."""
        trained_on = [t for t in self.encoder_tasks.split(",") if t]
        transfer = self.representation == "learned" and trained_on and self.task not in trained_on
        return "transfer" if transfer else "in-task"

    def describe(self) -> str:
        encoder = f"encoder {self.encoder_tasks}" if self.encoder_tasks else "no encoder"
        store = f", store {self.store}" if self.store else ""
        return f"{self.task} ({self.representation}, {encoder}, {self.kind}{store})"


def representation_of(checkpoint: str) -> str:
    return {UNTRAINED: "random-encoder", KINEMATICS: "kinematics"}.get(checkpoint, "learned")


def subjects_of(source: str, rows: pd.DataFrame, features: np.ndarray, store: str = "") -> list[Subject]:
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
                store=store,
            )
        )
    return subjects


def _labels(rows: pd.DataFrame, target: str) -> tuple[np.ndarray, np.ndarray]:
    """The windows that carry a label for ``target`` (sliding windows may not), and those labels."""
    values = rows[target]
    keep = values.notna().to_numpy() & (values.astype(str).str.len() > 0).to_numpy()
    return np.flatnonzero(keep), values[keep].astype(str).to_numpy()


@dataclass
class _Plan:
    """One (subject, target, protocol): its labelled windows and folds, before any fitting."""

    result: dict
    features: np.ndarray
    labels: np.ndarray
    classes: list[str]
    splits: list[Split]
    origin: str


def plan_subject(subject: Subject, target: str, protocol: str, n_splits: int, seed: int) -> _Plan:
    """The labelled windows and folds of one combination; ``Unsupported`` when the data cannot support it
    (a single class, a single surgeon for LOUO, ...)."""
    keep, labels = _labels(subject.rows, target)
    classes = label_order(labels)
    if len(classes) < 2:
        only = classes[0] if classes else "none"
        raise Unsupported(f"only one {target} class ({only}) among {len(labels)} labelled windows")
    rows = subject.rows.iloc[keep].reset_index(drop=True)
    splits, origin = make_splits(protocol, rows, labels, n_splits=n_splits, seed=seed)
    return _Plan({}, subject.features[keep], labels, classes, splits, origin)


def fit_fold(features: np.ndarray, labels: np.ndarray, split: Split, params: dict) -> np.ndarray | str:
    """The fold's test predictions, or why the fold is skipped (a single class on the training side)."""
    train = labels[split.train]
    if len(set(train.tolist())) < 2:
        return f"training side has a single class ({train[0]})"
    model = BoostedTrees(**params).fit(features[split.train], train)
    return model.predict(features[split.test])


def score(plan: _Plan, target: str, predictions: list[np.ndarray | str]) -> dict:
    """One result from a combination's fold predictions: metrics per fold, mean and std, confusion."""
    classes, labels = plan.classes, plan.labels
    folds, scored, total = [], [], np.zeros((len(classes), len(classes)), dtype=np.int64)
    for split, predicted in zip(plan.splits, predictions, strict=True):
        train, test = labels[split.train], labels[split.test]
        fold = {"name": split.name, "n_train": len(train), "n_test": len(test)}
        if isinstance(predicted, str):
            fold["skipped"] = predicted
            folds.append(fold)
            continue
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
        "splits": plan.origin,
        "classes": classes,
        "metrics": mean_std([f["metrics"] for f in scored]),
        "majority_accuracy": float(np.mean([f["majority_accuracy"] for f in scored])),
        "folds": folds,
        "confusion": {"labels": classes, "matrix": total.tolist()},
    }


def evaluate_subject(
    subject: Subject, target: str, protocol: str, params: dict, n_splits: int = 5, seed: int = 0
) -> dict:
    """One result, fitted in this process (see ``evaluate`` for the parallel path)."""
    plan = plan_subject(subject, target, protocol, n_splits, seed)
    return score(plan, target, [fit_fold(plan.features, plan.labels, s, params) for s in plan.splits])


def _store_label(info: TableInfo) -> str:
    if info.store is None:
        return "unknown store"
    return f"{Path(info.store).name} ({(info.store_identity or '?')[:8]})"


def load_subjects(
    tables: Sequence[Path | str],
    settings: EvaluateSettings,
    store: Path | str | None,
    notes: list[str],
) -> tuple[list[Subject], list[dict]]:
    """Every table cut into subjects, plus the kinematics baseline from ``store``; refuses a mix of stores
    (and a ``store`` that is not the tables' own) unless ``settings.allow_mixed_stores``."""
    loaded, inputs, policies = [], [], set()
    for path in tables:
        rows, embeddings, info = read_embeddings(path)
        policies.add((info.policy, info.hop))
        inputs.append(
            {
                "path": str(path),
                "rows": len(rows),
                "dim": int(embeddings.shape[1]),
                "metadata": info.to_metadata(),
            }
        )
        loaded.append((str(path), rows, embeddings, info))
    identities = {m.store_identity for *_, m in loaded}
    if None in identities:
        unknown = [p for p, *_, m in loaded if m.store_identity is None]
        warn(notes, f"{unknown[0]}: the table does not name its store (an older surgeme wrote it)")
    identities.discard(None)
    mixed = len(identities) > 1
    if mixed and not settings.allow_mixed_stores:
        stores = sorted({f"{_store_label(m)}: {p}" for p, *_, m in loaded})
        raise SurgemeError(
            f"the tables come from {len(identities)} different stores ({'; '.join(stores[:4])}); "
            "evaluate one store's tables, or pass --allow-mixed-stores to label every row with its store"
        )
    subjects = []
    for path, rows, embeddings, info in loaded:
        subjects.extend(subjects_of(path, rows, embeddings, _store_label(info) if mixed else ""))
    baselines = settings.baselines
    if "random-encoder" not in baselines:
        subjects = [s for s in subjects if s.representation != "random-encoder"]
    elif not any(s.representation == "random-encoder" for s in subjects):
        warn(notes, "random-encoder baseline skipped: no table with checkpoint 'untrained' among the inputs")
    if "kinematics" in baselines:
        if store is not None:
            subjects += _kinematics_subjects(store, subjects, policies, identities, settings, inputs, notes)
        elif not any(s.representation == "kinematics" for s in subjects):
            warn(
                notes,
                "kinematics baseline skipped: no --store given and no 'kinematics' table among the inputs",
            )
    else:
        subjects = [s for s in subjects if s.representation != "kinematics"]
    order = {name: i for i, name in enumerate(REPRESENTATIONS)}
    subjects.sort(
        key=lambda s: (s.kind, s.task, order[s.representation], s.store, s.encoder_tasks, s.checkpoint)
    )
    return subjects, inputs


def _kinematics_subjects(
    store: Path | str,
    subjects: list[Subject],
    policies: set,
    identities: set,
    settings: EvaluateSettings,
    inputs: list[dict],
    notes: list[str],
) -> list[Subject]:
    if len(policies) > 1:
        raise SurgemeError(
            f"the tables embed windows of different policies {sorted(policies, key=str)}; "
            "the kinematics baseline needs one set of windows"
        )
    opened = open_store(store)
    identity = opened.identity()
    if identities and identity not in identities:
        message = (
            f"--store {store} is not the store the tables were embedded from (its identity {identity[:8]}, "
            f"theirs {', '.join(sorted(i[:8] for i in identities))})"
        )
        if not settings.allow_mixed_stores:
            raise SurgemeError(message + "; its kinematics baseline would use other windows")
        warn(notes, message)
    policy, hop = policies.pop() if policies else ("segment", None)
    tasks = sorted({s.task for s in subjects})
    rows, features = kinematics_table(opened, policy, tasks, hop or DEFAULT_HOP, settings.kinematics_features)
    source = f"{store} (kinematics)"
    inputs.append({"path": source, "rows": len(rows), "dim": int(features.shape[1])})
    label = f"{Path(store).name} ({identity[:8]})" if settings.allow_mixed_stores and identities else ""
    return subjects_of(source, rows, features, label)


def draw_umaps(
    subjects: list[Subject], mode: str, out: Path, seed: int, notes: list[str], progress: bool
) -> list[dict]:
    chosen = [s for s in subjects if mode == "all" or (s.representation == "learned" and s.kind == "in-task")]
    chosen = chosen if mode != "none" else []
    drawn = []
    with show_progress(len(chosen), "umap", "pictures", enabled=progress) as bar:
        for n, subject in enumerate(chosen):
            name = f"figures/umap-{n + 1:02d}-{subject.representation}-{subject.task}.png"
            colourings = {t: subject.rows[t].fillna("").astype(str).to_numpy() for t in ("gesture", "skill")}
            try:
                figures.umap_figure(subject.features, colourings, subject.describe(), out / name, seed=seed)
            except SurgemeError as error:
                warn(notes, f"UMAP skipped: {error}")
                continue
            finally:
                bar.update()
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
    settings: EvaluateSettings | None = None,
    *,
    store: Path | str | None = None,
    run: Path | str | None = None,
    segmentation: Sequence[Path | str] = (),
    classifier: dict | None = None,
    progress: bool = True,
) -> dict:
    """Evaluate every table under every protocol and target; write OUT/report.{md,html}, results.json.

    ``segmentation``: ``surgeme segment`` output folders whose results the report shows in a section of
    their own. ``classifier`` overrides ``BoostedTrees`` parameters (tests use fewer trees). Returns the
    results dict that ``results.json`` holds.
    """
    settings = settings or EvaluateSettings()
    settings.check()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SurgemeError(f"{out}: exists and is not a folder")
    if not tables:
        raise SurgemeError("no embeddings table given")
    run_metrics = read_metrics(run) if run is not None else None
    params = {"random_state": settings.seed, "n_estimators": settings.trees, **(classifier or {})}
    notes: list[str] = []
    check_writable(out)
    with WriterLock(out, "report folder"):
        segmentation_sections = _segmentation_sections(segmentation, out)
        subjects, inputs = load_subjects(tables, settings, store, notes)
        results = _results(subjects, settings, params, notes, progress)
        drawn = draw_umaps(subjects, settings.umap, out, settings.seed, notes, progress)
        if run_metrics is not None:
            loss_curve(run_metrics, out / "figures" / "loss.png", title=f"learner loss ({Path(run).name})")
            drawn.append({"path": "figures/loss.png", "kind": "loss", "caption": "Learner loss per epoch"})
        everything = {
            "surgeme_version": surgeme.__version__,
            "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "settings": {
                "protocols": list(settings.protocols),
                "targets": list(settings.targets),
                "baselines": list(settings.baselines),
                "kinematics_features": settings.kinematics_features,
                "n_random_splits": settings.n_splits,
                "random_test_fraction": 0.25,
                "seed": settings.seed,
                "classifier": BoostedTrees(**params).get_params(),
                "std": "population std over folds, ddof=0",
            },
            "inputs": inputs,
            "results": results,
            "warnings": notes,
            "figures": drawn,
            "run": None
            if run_metrics is None
            else {"path": str(run), "epochs": run_metrics.to_dict("records")},
            "segmentation": segmentation_sections,
        }
        report.write_report(everything, out)
        return everything


def _segmentation_sections(folders: Sequence[Path | str], out: Path) -> list[dict]:
    if not folders:
        return []
    from surgeme.segmentation.report import section  # segmentation renders with this package's report

    return [section(folder, out) for folder in folders]


def _results(
    subjects: list[Subject], settings: EvaluateSettings, params: dict, notes: list[str], progress: bool
) -> list[dict]:
    """Every combination's result; the folds of all of them fitted over ``settings.jobs`` processes."""
    plans: list[_Plan | None] = []
    for subject in subjects:
        for target in settings.targets:
            for protocol in settings.protocols:
                result = {
                    "representation": subject.representation,
                    "encoder_tasks": subject.encoder_tasks,
                    "checkpoint": subject.checkpoint,
                    "store": subject.store,
                    "task": subject.task,
                    "kind": subject.kind,
                    "source": subject.source,
                    "target": target,
                    "protocol": protocol,
                    "n_features": int(subject.features.shape[1]),
                }
                try:
                    plan = plan_subject(subject, target, protocol, settings.n_splits, settings.seed)
                except Unsupported as reason:
                    result |= {"status": "skipped", "reason": str(reason), "n_windows": len(subject.rows)}
                    warn(notes, f"{subject.describe()} {target} {protocol}: skipped: {reason}")
                    plan = _Plan(result, np.empty(0), np.empty(0), [], [], "")
                plan.result = result
                plans.append(plan)
    folds = [(i, split) for i, plan in enumerate(plans) for split in plan.splits]
    predictions = _fit_all(plans, folds, settings.jobs, params, progress)
    results = []
    for i, plan in enumerate(plans):
        if plan.result.get("status") == "skipped":
            results.append(plan.result)
            continue
        mine = [p for (j, _), p in zip(folds, predictions, strict=True) if j == i]
        try:
            plan.result |= score(plan, plan.result["target"], mine)
        except Unsupported as reason:
            plan.result |= {"status": "skipped", "reason": str(reason), "n_windows": len(plan.labels)}
            warn(notes, f"{plan.result['task']} {plan.result['target']} {plan.result['protocol']}: {reason}")
        results.append(plan.result)
    return results


def _fit_all(
    plans: list[_Plan], folds: list[tuple[int, Split]], jobs: int, params: dict, progress: bool
) -> list[np.ndarray | str]:
    """Fit every fold: in this process for one job, else over ``jobs`` worker processes (joblib)."""
    # A fit's time grows with its training rows, features and classes (XGBoost grows a tree per class).
    weights = [
        len(split.train) * plans[i].features.shape[1] * len(np.unique(plans[i].labels[split.train]))
        for i, split in folds
    ]
    with show_progress(len(folds), "evaluate", "fits", enabled=progress, weights=weights) as bar:
        if jobs <= 1 or len(folds) < 2:
            out = []
            for i, split in folds:
                out.append(fit_fold(plans[i].features, plans[i].labels, split, params))
                bar.update()
            return out
        from joblib import Parallel, delayed

        single = {**params, "n_jobs": 1}
        parallel = Parallel(n_jobs=jobs, return_as="generator", backend="loky")
        out = []
        for predicted in parallel(
            delayed(fit_fold)(plans[i].features, plans[i].labels, split, single) for i, split in folds
        ):
            out.append(predicted)
            bar.update()
        return out
