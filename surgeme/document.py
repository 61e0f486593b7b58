"""Documents as blocks (headings, a table of contents, paragraphs, tables, figures), rendered to Markdown
and to self-contained HTML: every report (evaluation, segmentation, experiment) builds its list of blocks
and renders it here, so the HTML needs no Markdown parser, the two forms never disagree, and the reports
read alike. A new report section is a function returning blocks in the report's own module.
"""

from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

from surgeme.vocabulary import TASK_SHORT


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


def task_label(task: str) -> str:
    """``Suturing (SU)``: a task with its short name, as every report table writes it."""
    short = TASK_SHORT.get(task)
    return f"{task} ({short})" if short else task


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


# A table fits an 800 px window: text cells wrap, also after "_", "/" and "," (a task name or a path need
# not set a column's width), and share the width by their length; numbers stay on one line, right-aligned;
# a table of many columns takes a smaller font. Only a word wider than the window scrolls, inside the
# table's own box, never the page.
STYLE = (
    "body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222;"
    "line-height:1.4}h1,h2,h3,p,li,figcaption{overflow-wrap:anywhere}"
    "nav{background:#f7f7f7;border:1px solid #ddd;padding:0.5em 1em;margin:1em 0}nav ul{margin:0.3em 0}"
    ".table{overflow-x:auto;margin:1em 0}table{border-collapse:collapse;font-size:0.85em}"
    "table.wide{font-size:0.75em}.wide th,.wide td{padding:0.25em 0.35em}"
    "th,td{border:1px solid #ccc;padding:0.3em 0.5em;text-align:left;vertical-align:top}"
    "th{background:#f3f3f3}.num{text-align:right;font-variant-numeric:tabular-nums}td.num{white-space:nowrap}"
    "figure{margin:1.5em 0}img{max-width:100%;height:auto}figcaption{color:#555;font-size:0.9em}"
)
NUMBER = re.compile(r"—|[-+]?\d+(\.\d+)?( ± \d+(\.\d+)?)?")
"""A numeric cell: a count, a value, a mean ± std, or "—" where there is none."""
WIDE = 8
"""Columns from which a table takes the smaller font."""
_BREAK = re.compile(r"(?<=[_/,])(?=\S)")
"""Where a text cell may break inside a word: after an underscore, a slash or a comma."""


def _cell_html(tag: str, text: str, number: bool) -> str:
    if number:
        return f"<{tag} class='num'>{html.escape(text)}</{tag}>"
    return f"<{tag}>{_BREAK.sub('<wbr>', html.escape(text))}</{tag}>"


def _table_html(table: Table) -> str:
    """The table in its box; a column mostly of numbers gets a right-aligned header."""
    numbers = [[bool(NUMBER.fullmatch(c)) for c in row] for row in table.rows]
    mostly_numbers = [2 * sum(row[i] for row in numbers) > len(numbers) for i in range(len(table.header))]
    header = "".join(_cell_html("th", h, n) for h, n in zip(table.header, mostly_numbers, strict=True))
    body = "".join(
        "<tr>" + "".join(_cell_html("td", c, n) for c, n in zip(row, row_numbers, strict=True)) + "</tr>"
        for row, row_numbers in zip(table.rows, numbers, strict=True)
    )
    wide = " class='wide'" if len(table.header) >= WIDE else ""
    return (
        f"<div class='table'><table{wide}><thead><tr>{header}</tr></thead><tbody>{body}</tbody></table></div>"
    )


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
