"""The segmentation report: OUT/segmentation.md and OUT/segmentation.html (``surgeme.document`` renders
them, as it renders the evaluation report), and the section the evaluation report shows of it."""

from __future__ import annotations

import json
import os
from pathlib import Path

from surgeme.document import (
    Block,
    Figure,
    Heading,
    Paragraph,
    Table,
    task_label,
    to_html,
    to_markdown,
    with_contents,
)
from surgeme.errors import SurgemeError
from surgeme.files import results_path, write_atomic
from surgeme.segmentation.metrics import METRICS
from surgeme.segmentation.references import REFERENCES
from surgeme.vocabulary import PROTOCOL_NAMES

HEADERS = {"accuracy": "Acc.", "edit": "Edit", "f1@10": "F1@10", "f1@25": "F1@25", "f1@50": "F1@50"}
FEATURE_NAMES = {
    "embeddings": "embeddings (self-supervised, video only)",
    "kinematics": "kinematics (76 raw columns)",
    "both": "embeddings + kinematics",
}

EARLIER_RESULTS_FILE = "segmentation.json"
"""The name of a segment folder's ``results.json`` before 0.3.0, still read, and written beside it until
0.4.0."""


def _cell(value: dict) -> str:
    return f"{value['mean']:.1f} ± {value['std']:.1f}"


def _number(value: float | None) -> str:
    return "—" if value is None else f"{value:.1f}"


def results_table(results: list[dict]) -> Table:
    """One row per feature set and model: every metric as mean ± std over the folds."""
    rows = [
        [
            FEATURE_NAMES[r["features"]],
            r["model"],
            str(r["n_folds"]),
            *(_cell(r["metrics"][m]) for m in METRICS),
        ]
        for r in results
    ]
    return Table(["Features", "Model", "Folds", *(HEADERS[m] for m in METRICS)], rows)


def timeline(figure: dict) -> Figure:
    """A trial's timeline picture with its caption, in this report and in the evaluation report."""
    caption = (
        f"{figure['trial']}: annotated gestures (top) and each model's prediction, one colour per gesture "
        "(the colours of the UMAP pictures); light grey is unlabelled"
    )
    return Figure(figure["path"], caption)


def references_table() -> Table:
    rows = [
        [
            r.method,
            r.inputs,
            r.protocol,
            _number(r.accuracy),
            _number(r.edit),
            *(("—",) * 3 if r.f1 is None else tuple(_number(v) for v in r.f1)),
            r.source,
        ]
        for r in REFERENCES
    ]
    return Table(["Method", "Input", "Protocol", "Acc.", "Edit", "F1@10", "F1@25", "F1@50", "Source"], rows)


def _method(results: dict) -> str:
    s, inputs = results["settings"], results["inputs"]
    return (
        f"surgeme {results['surgeme_version']}, {results['created']}. Every frame of every trial of "
        f"{inputs['table'] or inputs['store']} labelled by a small MS-TCN (Abu Farha and Gall, CVPR 2019): "
        f"{s['stages']} stages of {s['layers']} dilated residual layers with {s['channels']} channels "
        f"(dropout {s['dropout']:g}), trained per fold on the training trials with Adam (learning rate "
        f"{s['lr']:g}, {s['epochs']} epochs, {s['batch_size']} trials a step) on cross-entropy plus "
        f"{s['smoothing']:g} times the truncated MSE smoothing loss (tau {s['tau']:g}), summed over the "
        f"stages. Two variants: offline (each convolution sees both sides of a step) and causal (only the "
        f"past: the model surgeme recognise runs on a live stream). {_features(s, inputs['table_metadata'])}"
    )


def _features(settings: dict, table: dict) -> str:
    """What the models were fed, in words: only the feature sets this run used."""
    said = []
    if {"embeddings", "both"} & set(settings["features"]):
        if table.get("untrained"):
            how = "an encoder with random weights (the untrained baseline), which learned nothing"
        else:
            how = "the frozen encoder, which learned from the optical flow to regress the kinematics"
        said.append(
            f"Embeddings come from {how} of {table.get('run', 'the run')} (sliding windows every "
            f"{settings['hop']} frames) and never saw a gesture label."
        )
    if {"kinematics", "both"} & set(settings["features"]):
        said.append(
            "Kinematics are the store's 76 raw columns at the centre frame of a window every "
            f"{settings['hop']} frames."
        )
    return " ".join(said)


def _measured(results: dict) -> str:
    excluded = sum(t["unlabelled_frames"] for t in results["tasks"].values())
    frames = sum(t["frames"] for t in results["tasks"].values())
    hop = results["settings"]["hop"]
    return (
        f"The models step once per sliding window, every {hop} frames, at the window's centre frame: its "
        "embedding, the kinematics row of that frame, or both side by side, each column standardised on "
        "the fold's training trials. Back to frames, the offline model's class probabilities are "
        "interpolated between window centres and the causal model's held from the last centre at or before "
        "the frame. Frames outside every annotated segment are excluded from scoring: from the accuracy, and "
        f"from both label sequences before segments are formed ({excluded} of {frames} frames here). "
        "Accuracy pools the scored frames of a fold's test trials; F1@k (k = 10, 25, 50 % IoU, each "
        "predicted segment matched to the unused best-IoU true segment of its gesture) sums true and false "
        "positives and false negatives over them; the edit score (1 - Levenshtein distance between the "
        "segment label sequences / the longer one's length) is the mean over its trials. Cells are "
        "percent, mean ± std over the folds. LOUO holds out one surgeon, LOSO one trial number; no fold "
        "has a surgeon (LOUO) or trial number (LOSO) on both sides. Every fold's numbers are in "
        "results.json, every frame's prediction in predictions.parquet."
    )


REFERENCES_NOTE = (
    "Published numbers on the real JIGSAWS Suturing task, for orientation only. Most use kinematics or "
    "video features trained with the gesture labels; the embeddings above come from a self-supervised "
    "encoder that never saw a gesture label, and the numbers above are on the store given (a synthetic "
    "set is not the real release). Compare a LOUO row with LOUO numbers. Where a number was read in "
    "another paper's table or in a copy of the table, the source column says so. MS-TCN's own paper "
    "reports no JIGSAWS results."
)


def blocks_of(results: dict) -> list[Block]:
    protocols = results["settings"]["protocols"]
    blocks: list[Block] = [
        Heading("surgeme segmentation", 1),
        Paragraph(_method(results)),
        Heading("How it is measured"),
        Paragraph(_measured(results)),
    ]
    for task, info in results["tasks"].items():
        blocks += [
            Heading(task_label(task)),
            Paragraph(
                f"{info['trials']} trials, {info['frames']} frames ({info['unlabelled_frames']} unlabelled), "
                f"{len(info['classes'])} gestures: {', '.join(info['classes'])}."
            ),
        ]
        for protocol in protocols:
            mine = [r for r in results["results"] if r["task"] == task and r["protocol"] == protocol]
            if mine:
                title = f"{task_label(task)}, {PROTOCOL_NAMES[protocol]} ({protocol.upper()})"
                blocks += [Heading(title, 3), results_table(mine)]
        for figure in results["figures"]:
            if figure["task"] == task and figure["in_report"]:
                blocks.append(timeline(figure))
    blocks += [
        Heading("Published numbers (JIGSAWS Suturing)"),
        Paragraph(REFERENCES_NOTE),
        references_table(),
    ]
    if results["warnings"]:
        blocks += [Heading("Skipped and warnings"), Table(["Message"], [[w] for w in results["warnings"]])]
    return with_contents(blocks)


def section(folder: Path | str, report: Path | str) -> dict:
    """What the evaluation report shows of the ``surgeme segment`` output in ``folder``: its results and
    the first timeline of each task, with paths relative to the report's folder ``report``."""
    folder = Path(folder)
    path = results_path(folder, EARLIER_RESULTS_FILE)
    try:
        results = json.loads(path.read_text())
        relative = Path(os.path.relpath(folder.resolve(), Path(report).resolve()))
        return {
            "folder": str(folder),
            "report": str(relative / "segmentation.html"),
            "settings": results["settings"],
            "tasks": {task: info["trials"] for task, info in results["tasks"].items()},
            "results": results["results"],
            "figures": [
                {**f, "path": str(relative / f["path"])} for f in results["figures"] if f["in_report"]
            ],
        }
    except FileNotFoundError:
        raise SurgemeError(f"{path}: not found (is {folder} a surgeme segment output folder?)") from None
    except (ValueError, KeyError, TypeError) as error:
        raise SurgemeError(f"{path}: not a surgeme segment results file ({error!r})") from None


def section_blocks(sections: list[dict]) -> list[Block]:
    """The evaluation report's frame-wise segmentation section: per task and protocol the results table,
    and a timeline picture."""
    blocks: list[Block] = [
        Heading("Frame-wise segmentation"),
        Paragraph(
            "Every frame labelled by a small MS-TCN trained per fold on per-frame features (surgeme "
            "segment); cells are percent, mean ± std over folds; frames outside every annotated segment "
            "are excluded from scoring. The full report, with the method, every trial's timeline and "
            "published numbers: " + ", ".join(s["report"] for s in sections) + "."
        ),
    ]
    for part in sections:
        for task in part["tasks"]:
            for protocol in part["settings"]["protocols"]:
                mine = [r for r in part["results"] if r["task"] == task and r["protocol"] == protocol]
                if mine:
                    blocks += [
                        Heading(f"Segmentation: {task_label(task)}, {protocol.upper()}", 3),
                        results_table(mine),
                    ]
            for figure in part["figures"]:
                if figure["task"] == task:
                    blocks.append(timeline(figure))
    return blocks


def write(results: dict, out: Path | str) -> None:
    """``segmentation.md`` and ``segmentation.html`` in ``out``, each atomically."""
    out = Path(out)
    blocks = blocks_of(results)
    write_atomic(out / "segmentation.md", to_markdown(blocks))
    write_atomic(out / "segmentation.html", to_html(blocks, out, title="surgeme segmentation"))
