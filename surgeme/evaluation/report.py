"""The report: OUT/report.md, OUT/report.html (figures inlined) and OUT/results.json (every number).

Both documents render the same list of blocks (``surgeme.document``). Each figure sits in the section of
the table it illustrates: a task's UMAP pictures below the per-task table, the loss curve in the learner
run's section, a segment folder's timelines in its section (``surgeme.segmentation.report``).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from surgeme.document import (
    Block,
    Figure,
    Heading,
    Paragraph,
    Table,
    finite_json,
    task_label,
    to_html,
    to_markdown,
    with_contents,
)
from surgeme.evaluation import paper
from surgeme.evaluation.metrics import METRICS
from surgeme.files import write_atomic, write_results
from surgeme.segmentation.report import section_blocks
from surgeme.vocabulary import PROTOCOL_NAMES, TASKS

PROTOCOL_HEADERS = {"random": "Random 75/25", "louo": "LOUO", "loso": "LOSO"}
METRIC_HEADERS = {
    "precision_weighted": "P (w)",
    "recall_weighted": "R (w)",
    "f1_weighted": "F1 (w)",
    "f1_macro": "F1 (macro)",
}
LEAKAGE_NOTE = (
    "Random 75/25 splits (the paper's protocol) put windows of the same trial, and so of the same "
    "surgeon, on both sides of the split. Neighbouring windows of one trial look alike, so gesture "
    "accuracy under random splits is partly recognising the trial; and every JIGSAWS surgeon has a single "
    "skill level, so skill accuracy under random splits is largely surgeon identification, not skill "
    "assessment. Leave-one-user-out (LOUO) tests every fold on a surgeon never seen in training, and "
    "leave-one-super-trial-out (LOSO) on a trial number never seen in training; the code refuses any "
    "fold with a surgeon (LOUO) or trial number (LOSO) on both sides. LOUO is the honest number for "
    "skill and for gestures of new surgeons. The paper's published numbers are random-split numbers: "
    "compare them with the Random 75/25 column only."
)


def _cell(result: dict | None, metric: str = "accuracy") -> str:
    if result is None:
        return "—"
    if result["status"] != "ok":
        return "skipped"
    value = result["metrics"][metric]
    return f"{value['mean']:.3f} ± {value['std']:.3f}"


def _paper(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def _number(value: float | None) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:.4f}"


def _key(result: dict) -> tuple:
    """(representation, encoder, checkpoint, source, task, kind, target, store) of a result."""
    return (
        result["representation"],
        result["encoder_tasks"],
        result["checkpoint"],
        result["source"],
        result["task"],
        result["kind"],
        result["target"],
        result.get("store", ""),
    )


def _subjects(results: list[dict]) -> dict[tuple, dict[str, dict]]:
    """Key (``_key``) -> protocol -> result."""
    grouped: dict[tuple, dict[str, dict]] = {}
    for r in results:
        grouped.setdefault(_key(r), {})[r["protocol"]] = r
    return grouped


def _windows(by_protocol: dict[str, dict]) -> str:
    return str(max(r["n_windows"] for r in by_protocol.values()))


def _representation(key: tuple) -> str:
    representation, _, checkpoint = key[:3]
    name = f"learned ({Path(checkpoint).name})" if representation == "learned" else representation
    return f"{name}, store {key[7]}" if key[7] else name


def in_task_table(results: list[dict], target: str, protocols: list[str]) -> Table:
    """One row per task and representation, accuracy per protocol, the paper's number beside it."""
    grouped = _subjects(results)
    tasks = list(TASKS) + sorted({k[4] for k in grouped} - set(TASKS))
    rows = []
    for task in tasks:
        published = _paper(paper.IN_TASK[target].get(task))
        found = [(k, v) for k, v in grouped.items() if k[4] == task and k[5] == "in-task" and k[6] == target]
        if not found:
            rows.append([task_label(task), "not evaluated", "—", "—", *["—" for _ in protocols], published])
        for key, by_protocol in found:
            cells = [_cell(by_protocol.get(p)) for p in protocols]
            encoder = "untrained" if key[0] == "random-encoder" else key[1] or "—"
            rows.append(
                [task_label(task), _representation(key), encoder, _windows(by_protocol), *cells, published]
            )
    header = ["Task", "Features", "Encoder trained on", "Windows"]
    return Table([*header, *(PROTOCOL_HEADERS[p] for p in protocols), "Paper (random)"], rows)


def transfer_table(results: list[dict], protocols: list[str]) -> Table:
    """Gesture accuracy of encoders trained on one task and evaluated on another."""
    found: dict[tuple[str, str], list[tuple[tuple, dict[str, dict]]]] = {}
    for key, by_protocol in _subjects(results).items():
        if key[5] == "transfer" and key[6] == "gesture":
            found.setdefault((key[1], key[4]), []).append((key, by_protocol))
    pairs = list(paper.TRANSFER) + sorted(set(found) - set(paper.TRANSFER))
    rows = []
    for source, target in pairs:
        label = f"{task_label(source)} → {task_label(target)}"
        published = _paper(paper.TRANSFER.get((source, target)))
        if (source, target) not in found:
            rows.append([label, "not evaluated", "—", *["—" for _ in protocols], published])
        for key, by_protocol in found.get((source, target), []):
            cells = [_cell(by_protocol.get(p)) for p in protocols]
            rows.append([label, _representation(key), _windows(by_protocol), *cells, published])
    header = ["Encoder task → evaluated task", "Features", "Windows"]
    return Table([*header, *(PROTOCOL_HEADERS[p] for p in protocols), "Paper (random)"], rows)


def _folds_note(result: dict) -> str:
    skipped = result["n_folds_skipped"]
    if not skipped:
        return ""
    reasons = "; ".join(sorted({f["skipped"] for f in result["folds"] if "skipped" in f}))
    return f"{skipped} of {result['n_folds'] + skipped} folds skipped: {reasons}"


RESULT_HEADER = ["Features", "Encoder", "Task", "Target", "Protocol"]
"""The columns that name a result in the tables of every result."""


def _result(r: dict) -> list[str]:
    return [_representation(_key(r)), r["encoder_tasks"] or "—", r["task"], r["target"], r["protocol"]]


def all_results_table(results: list[dict]) -> Table:
    """One row per result: its windows, folds, majority floor and accuracy, or "—" and in Note why the
    result is missing; Note also says why folds are missing."""
    rows = []
    for r in results:
        if r["status"] != "ok":
            rows.append([*_result(r), str(r["n_windows"]), "—", "—", "—", r["reason"]])
            continue
        majority = f"{r['majority_accuracy']:.3f}"
        rows.append([*_result(r), str(r["n_windows"]), str(r["n_folds"]), majority, _cell(r), _folds_note(r)])
    return Table([*RESULT_HEADER, "Windows", "Folds", "Majority acc.", "Acc.", "Note"], rows)


def scores_table(results: list[dict]) -> Table:
    """Every measured result's precision, recall and F1 (its accuracy is in ``all_results_table``)."""
    scores = [m for m in METRICS if m != "accuracy"]
    rows = [[*_result(r), *(_cell(r, m) for m in scores)] for r in results if r["status"] == "ok"]
    return Table([*RESULT_HEADER, *(METRIC_HEADERS[m] for m in scores)], rows)


def short_names(paths: list[str]) -> list[str]:
    """Each input path relative to the inputs' common folder: as unique as the paths, and short (the
    file's name where every input lies in one folder). ``results.json`` keeps the paths as given."""
    absolute = [os.path.abspath(p) for p in paths]
    common = os.path.commonpath([os.path.dirname(p) for p in absolute]) if absolute else ""
    return [os.path.relpath(p, common) for p in absolute]


def umap_blocks(figures: list[dict]) -> list[Block]:
    """The UMAP pictures under one heading per task, in the per-task tables' order of tasks."""
    umaps = [f for f in figures if f["kind"] == "umap"]
    tasks = list(TASKS) + sorted({f["task"] for f in umaps} - set(TASKS))
    blocks: list[Block] = []
    for task in tasks:
        pictures = [Figure(f["path"], f["caption"]) for f in umaps if f["task"] == task]
        if pictures:
            blocks += [Heading(f"UMAP of {task_label(task)}", 3), *pictures]
    return blocks


def confusion_blocks(results: list[dict]) -> list[Block]:
    blocks: list[Block] = []
    for r in results:
        if r["status"] != "ok" or r["representation"] != "learned":
            continue
        labels, matrix = r["confusion"]["labels"], r["confusion"]["matrix"]
        subject = f"{_representation(_key(r))}, encoder {r['encoder_tasks']}, {r['kind']}"
        title = f"{r['task']}, {r['target']}, {r['protocol']}: {subject}"
        blocks.append(Heading(title, 3))
        rows = [
            [f"true {label}", *(str(n) for n in counts)] for label, counts in zip(labels, matrix, strict=True)
        ]
        blocks.append(Table(["", *(f"pred. {label}" for label in labels)], rows))
    return blocks


def blocks_of(results: dict) -> list[Block]:
    settings = results["settings"]
    protocols = settings["protocols"]
    measured = results["results"]
    names = ", ".join(f"{PROTOCOL_HEADERS[p]} = {PROTOCOL_NAMES[p]}" for p in protocols)
    classifier = settings["classifier"]
    inputs = results["inputs"]
    input_names = short_names([i["path"] for i in inputs])
    blocks: list[Block] = [
        Heading("surgeme evaluation", 1),
        Paragraph(
            f"surgeme {results['surgeme_version']}, {results['created']}. XGBoost (hist, "
            f"{classifier['n_estimators']} trees, depth {classifier['max_depth']}, seed {settings['seed']}) "
            f"on frozen features of 50-frame windows. Cells are accuracy, mean ± std ({settings['std']}) "
            f"over {settings['n_random_splits']} random splits or over the folds. {names}."
        ),
        Table(
            ["Input", "Windows", "Dimensions"],
            [[name, str(i["rows"]), str(i["dim"])] for name, i in zip(input_names, inputs, strict=True)],
        ),
        Heading("What each protocol measures"),
        Paragraph(LEAKAGE_NOTE),
    ]
    # The UMAP pictures, coloured by gesture and by skill, follow the first per-task table.
    umaps = umap_blocks(results["figures"])
    targets = settings["targets"]
    if "gesture" in targets:
        blocks += [Heading("Gesture recognition per task"), in_task_table(measured, "gesture", protocols)]
        blocks += [*umaps, Heading("Transfer between tasks (gesture)"), transfer_table(measured, protocols)]
    if "skill" in targets:
        blocks += [Heading("Skill (N/I/E) per task"), in_task_table(measured, "skill", protocols)]
        blocks += umaps if "gesture" not in targets else []
    blocks += [
        Heading("Every result"),
        Paragraph(
            "Majority acc. is the accuracy of always predicting the training side's most frequent class: "
            "the floor the features must clear."
        ),
        all_results_table(measured),
        Heading("Precision, recall and F1", 3),
        Paragraph(
            "Weighted precision, recall and F1 weight classes by their test support (so weighted recall "
            "equals accuracy); macro F1 averages every class present."
        ),
        scores_table(measured),
    ]
    if results["warnings"]:
        blocks += [Heading("Skipped and warnings"), Table(["Message"], [[w] for w in results["warnings"]])]
    if results["run"]:
        epochs = results["run"]["epochs"]
        blocks += [
            Heading("Learner run"),
            Paragraph(
                f"{Path(results['run']['path']).name}: mean squared error per epoch; the decoder learns "
                "something only where the validation loss is below the trivial predictor's."
            ),
            Table(
                ["Epoch", "Train", "Validation", "Trivial (validation)"],
                [
                    [
                        str(e["epoch"]),
                        *(_number(e[c]) for c in ("train_loss", "val_loss", "trivial_val_loss")),
                    ]
                    for e in epochs
                ],
            ),
            *(Figure(f["path"], f["caption"]) for f in results["figures"] if f["kind"] == "loss"),
        ]
    if results.get("segmentation"):
        blocks += section_blocks(results["segmentation"])
    confusions = confusion_blocks(measured)
    if confusions:
        blocks += [
            Heading("Confusion matrices of the learned representations (summed over folds)"),
            *confusions,
        ]
    return with_contents(blocks)


def write_report(results: dict, out: Path | str) -> None:
    """Write results.json, report.md and report.html into ``out``, each atomically."""
    out = Path(out)
    write_results(out, finite_json(results))
    blocks = blocks_of(results)
    write_atomic(out / "report.md", to_markdown(blocks))
    write_atomic(out / "report.html", to_html(blocks, out))
