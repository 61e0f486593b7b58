"""The report: OUT/report.md, OUT/report.html (figures inlined) and OUT/results.json (every number).

Both documents render the same list of blocks (headings, a table of contents, paragraphs, tables,
figures), so the HTML needs no Markdown parser and the two never disagree. Each figure sits in the
section of the table it illustrates: a task's UMAP pictures below the per-task table, the loss curve
in the learner run's section.
"""

from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

from surgeme.evaluation import paper
from surgeme.evaluation.metrics import METRICS
from surgeme.evaluation.settings import PROTOCOL_NAMES
from surgeme.files import write_atomic, write_results
from surgeme.vocabulary import TASK_SHORT, TASKS

PROTOCOL_HEADERS = {"random": "Random 75/25", "louo": "LOUO", "loso": "LOSO"}
METRIC_HEADERS = {
    "accuracy": "Acc.",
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


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2
    anchor: str = ""
    """The heading's id in HTML and its link target in Markdown; ``with_contents`` sets it."""


@dataclass(frozen=True)
class Contents:
    """Links to the sections (the level-2 headings)."""

    sections: list[Heading]


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Table:
    header: list[str]
    rows: list[list[str]]


@dataclass(frozen=True)
class Figure:
    path: str
    caption: str


Block = Heading | Contents | Paragraph | Table | Figure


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


def task_label(task: str) -> str:
    """``Suturing (SU)``: a task with its short name, as every report table writes it."""
    short = TASK_SHORT.get(task)
    return f"{task} ({short})" if short else task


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
    header = ["Task", "Representation", "Encoder trained on", "Windows"]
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
    header = ["Encoder task → evaluated task", "Representation", "Windows"]
    return Table([*header, *(PROTOCOL_HEADERS[p] for p in protocols), "Paper (random)"], rows)


def _folds_note(result: dict) -> str:
    skipped = result["n_folds_skipped"]
    if not skipped:
        return ""
    reasons = "; ".join(sorted({f["skipped"] for f in result["folds"] if "skipped" in f}))
    return f"{skipped} of {result['n_folds'] + skipped} folds skipped: {reasons}"


def all_results_table(results: list[dict]) -> Table:
    """One row per result: numbers or "—" in the metric columns, why a result or a fold is missing in Note."""
    rows = []
    for r in results:
        head = [_representation(_key(r)), r["encoder_tasks"] or "—", r["task"], r["target"], r["protocol"]]
        if r["status"] != "ok":
            rows.append([*head, str(r["n_windows"]), "—", "—", *["—" for _ in METRICS], r["reason"]])
            continue
        metrics = [_cell(r, m) for m in METRICS]
        majority = f"{r['majority_accuracy']:.3f}"
        rows.append([*head, str(r["n_windows"]), str(r["n_folds"]), majority, *metrics, _folds_note(r)])
    header = ["Representation", "Encoder", "Task", "Target", "Protocol", "Windows", "Folds", "Majority acc."]
    return Table([*header, *(METRIC_HEADERS[m] for m in METRICS), "Note"], rows)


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


def _slug(text: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-") or "section"


def with_contents(blocks: list[Block]) -> list[Block]:
    """Give every heading a unique anchor and put the sections' table of contents after the title."""
    used: set[str] = set()
    anchored: list[Block] = []
    for block in blocks:
        if isinstance(block, Heading):
            slug = anchor = _slug(block.text)
            n = 0
            while anchor in used:
                n += 1
                anchor = f"{slug}-{n}"
            used.add(anchor)
            block = replace(block, anchor=anchor)
        anchored.append(block)
    sections = [b for b in anchored if isinstance(b, Heading) and b.level == 2]
    return [anchored[0], Contents(sections), *anchored[1:]]


def blocks_of(results: dict) -> list[Block]:
    settings = results["settings"]
    protocols = settings["protocols"]
    measured = results["results"]
    names = ", ".join(f"{PROTOCOL_HEADERS[p]} = {PROTOCOL_NAMES[p]}" for p in protocols)
    classifier = settings["classifier"]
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
            [[i["path"], str(i["rows"]), str(i["dim"])] for i in results["inputs"]],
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
            "Weighted precision, recall and F1 weight classes by their test support; macro F1 averages "
            "every class present. Majority acc. is the accuracy of always predicting the training "
            "side's most frequent class: the floor each representation must clear."
        ),
        all_results_table(measured),
    ]
    if results["warnings"]:
        blocks += [Heading("Skipped and warnings"), Table(["Message"], [[w] for w in results["warnings"]])]
    if results["run"]:
        epochs = results["run"]["epochs"]
        blocks += [
            Heading("Learner run"),
            Paragraph(
                f"{results['run']['path']}: mean squared error per epoch; the decoder learns something "
                "only where the validation loss is below the trivial predictor's."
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
        from surgeme.segmentation.report import section_blocks  # it imports this module

        blocks += section_blocks(results["segmentation"])
    confusions = confusion_blocks(measured)
    if confusions:
        blocks += [
            Heading("Confusion matrices of the learned representations (summed over folds)"),
            *confusions,
        ]
    return with_contents(blocks)


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(blocks: list[Block]) -> str:
    lines: list[str] = []
    for block in blocks:
        if isinstance(block, Heading):
            lines += ["#" * block.level + " " + block.text, ""]
        elif isinstance(block, Contents):
            lines += ["Contents:", "", *(f"- [{h.text}](#{h.anchor})" for h in block.sections), ""]
        elif isinstance(block, Paragraph):
            lines += [block.text, ""]
        elif isinstance(block, Table):
            lines.append("| " + " | ".join(_md_cell(h) for h in block.header) + " |")
            lines.append("|" + "---|" * len(block.header))
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in block.rows]
            lines.append("")
        else:
            alt = block.caption.replace("[", "(").replace("]", ")")
            lines += [f"![{alt}]({block.path})", "", f"*{block.caption}*", ""]
    return "\n".join(lines)


# A wide table scrolls inside its own box, never the page; numbers stay on one line, right-aligned, and
# long text (a skip reason, a path) keeps a readable width instead of one word a line.
STYLE = (
    "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222;"
    "line-height:1.4}h1,h2,h3,p,li,figcaption{overflow-wrap:anywhere}"
    "nav{background:#f7f7f7;border:1px solid #ddd;padding:0.5em 1em;margin:1em 0}nav ul{margin:0.3em 0}"
    ".table{overflow-x:auto;margin:1em 0}table{border-collapse:collapse;font-size:0.9em}"
    "th,td{border:1px solid #ccc;padding:0.3em 0.6em;text-align:left;vertical-align:top}"
    "th{background:#f3f3f3}.num{text-align:right;font-variant-numeric:tabular-nums}td.num{white-space:nowrap}"
    "td.long{min-width:20em}"
    "figure{margin:1.5em 0}img{max-width:100%;height:auto}figcaption{color:#555;font-size:0.9em}"
)
NUMBER = re.compile(r"—|[-+]?\d+(\.\d+)?( ± \d+(\.\d+)?)?")
"""A numeric cell: a count, a value, a mean ± std, or "—" where there is none."""
LONG_TEXT = 30
"""Characters from which a text cell gets the width of a short paragraph."""


def _cell_html(tag: str, text: str, kind: str) -> str:
    attributes = f" class='{kind}'" if kind else ""
    return f"<{tag}{attributes}>{html.escape(text)}</{tag}>"


def _kind(text: str) -> str:
    if NUMBER.fullmatch(text):
        return "num"
    return "long" if len(text) >= LONG_TEXT else ""


def _table_html(table: Table) -> str:
    """The table in a box that scrolls sideways; a column mostly of numbers gets a right-aligned header."""
    kinds = [[_kind(c) for c in row] for row in table.rows]
    mostly_numbers = [
        2 * sum(row[i] == "num" for row in kinds) > len(kinds) for i in range(len(table.header))
    ]
    header = "".join(
        _cell_html("th", h, "num" if n else "") for h, n in zip(table.header, mostly_numbers, strict=True)
    )
    body = "".join(
        "<tr>" + "".join(_cell_html("td", c, k) for c, k in zip(row, row_kinds, strict=True)) + "</tr>"
        for row, row_kinds in zip(table.rows, kinds, strict=True)
    )
    return f"<div class='table'><table><thead><tr>{header}</tr></thead><tbody>{body}</tbody></table></div>"


def to_html(blocks: list[Block], root: Path, title: str = "surgeme evaluation") -> str:
    """Self-contained HTML titled ``title``: the PNGs under ``root`` are inlined as base64."""
    head = (
        "<meta charset='utf-8'><meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{STYLE}</style>"
    )
    parts = [f"<!DOCTYPE html><html lang='en'><head>{head}</head><body>"]
    for block in blocks:
        if isinstance(block, Heading):
            text = html.escape(block.text)
            parts.append(f"<h{block.level} id='{block.anchor}'>{text}</h{block.level}>")
        elif isinstance(block, Contents):
            links = "".join(
                f"<li><a href='#{h.anchor}'>{html.escape(h.text)}</a></li>" for h in block.sections
            )
            parts.append(f"<nav aria-label='Contents'><strong>Contents</strong><ul>{links}</ul></nav>")
        elif isinstance(block, Paragraph):
            parts.append(f"<p>{html.escape(block.text)}</p>")
        elif isinstance(block, Table):
            parts.append(_table_html(block))
        else:
            data = base64.b64encode((root / block.path).read_bytes()).decode()
            caption = html.escape(block.caption)
            parts.append(
                f"<figure><img src='data:image/png;base64,{data}' alt='{caption}'><figcaption>{caption}"
                "</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts)


def finite_json(value: object) -> object:
    """JSON has no NaN: missing losses and undefined numbers become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


def write_report(results: dict, out: Path | str) -> None:
    """Write results.json, report.md and report.html into ``out``, each atomically."""
    out = Path(out)
    write_results(out, finite_json(results))
    blocks = blocks_of(results)
    write_atomic(out / "report.md", to_markdown(blocks))
    write_atomic(out / "report.html", to_html(blocks, out))
