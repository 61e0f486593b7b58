"""The report page as a person sees it, in a real headless browser (Debian's Chromium driven by Playwright).

Every figure loads, an 800 px wide window never scrolls sideways and no table scrolls inside its box,
the page names no absolute path, the UMAP legends are readable there, numbers are right-aligned on one
line, skip reasons have their own column, a table of contents links every section, and each figure sits
in the section of the table it illustrates. The browser tests skip, saying why, where Chromium or the
``playwright`` package is missing, and fail instead where ``SURGEME_REQUIRE_BROWSER`` is set (as CI
sets it); the tests of the report's text and pictures run everywhere.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from surgeme.evaluation.figures import umap_picture
from surgeme.evaluation.report import short_names, transfer_table
from surgeme.evaluation.run import evaluate
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.pictures import DPI, NARROW_PX, SMALLEST_TEXT_PX, save_png
from surgeme.vocabulary import GESTURES, TASK_SHORT
from tests.test_evaluation_run import FAST, fabricate

CHROMIUM = shutil.which("chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
WIDTH = 800
NUMBER = re.compile(r"—|[-+]?\d+(\.\d+)?( ± \d+(\.\d+)?)?")
ONE_SKILL = "only one skill class (E) among 24 labelled windows"
TRANSFER = "Suturing (SU) → Knot_Tying (KT)"
INPUTS = ["learned.parquet", "epoch10.parquet", "epoch20.parquet", "one.parquet"]
"""The report's Input column: the tables' names, as they lie in one folder."""


def task_label(task: str) -> str:
    return f"{task} ({TASK_SHORT[task]})"


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """Three tasks with a UMAP each, two checkpoints of one transfer pair, skipped results, a learner run."""
    folder = tmp_path_factory.mktemp("report")
    tables = [
        fabricate(folder / "learned.parquet"),
        fabricate(folder / "epoch10.parquet", tasks=("Knot_Tying",), encoder_tasks="Suturing", seed=2),
        fabricate(
            folder / "epoch20.parquet",
            tasks=("Knot_Tying",),
            encoder_tasks="Suturing",
            checkpoint="run@epoch20",
            seed=3,
        ),
        # One surgeon of one skill: every skill result and the LOUO gesture result are skipped.
        fabricate(folder / "one.parquet", tasks=("Needle_Passing",), surgeons="B", skill={"B": "E"}, seed=4),
    ]
    run = folder / "run"
    run.mkdir()
    losses = {"train_loss": [1.0, 0.7, 0.5], "val_loss": [1.1, 0.9, np.nan], "trivial_val_loss": 1.0}
    pd.DataFrame({"epoch": [1, 2, 3], **losses}).to_csv(run / "metrics.csv", index=False)
    out = folder / "out"
    settings = EvaluateSettings(baselines=(), n_splits=2)
    return out, evaluate(tables, out, settings, run=run, classifier=FAST, progress=False)


# --- the report's text, everywhere ---------------------------------------------------------------


def test_the_transfer_table_shows_every_checkpoint(report):
    out, results = report
    rows = [row for row in transfer_table(results["results"], ["random"]).rows if row[0] == TRANSFER]
    assert [row[1] for row in rows] == ["learned (run@epoch10)", "learned (run@epoch20)"]
    markdown = (out / "report.md").read_text()
    for checkpoint in ("run@epoch10", "run@epoch20"):
        assert f"| {TRANSFER} | learned ({checkpoint}) | 96 |" in markdown
        assert f"| learned ({checkpoint}) | Suturing | Knot_Tying | gesture | random | 96 | 2 |" in markdown


def test_the_markdown_has_the_contents_the_note_column_and_figures_in_their_sections(report):
    out, results = report
    markdown = (out / "report.md").read_text()
    sections = re.findall(r"^## (.+)$", markdown, flags=re.MULTILINE)
    links = re.findall(r"^- \[(.+)\]\(#([\w-]+)\)$", markdown, flags=re.MULTILINE)
    assert [text for text, _ in links] == sections and "Figures" not in sections
    assert ("Skill (N/I/E) per task", "skill-nie-per-task") in links  # the anchor GitHub gives it
    assert markdown.index("- [") < markdown.index("## ")
    metrics_skipped = "| — " * 3  # folds, majority and accuracy
    assert f"| 24 {metrics_skipped}| {ONE_SKILL} |" in markdown
    assert "skipped:" not in markdown.split("## Every result")[1].split("## Skipped and warnings")[0]
    by_section = {s.split("\n", 1)[0]: s for s in markdown.split("\n## ")}
    for figure in results["figures"]:
        section = "Gesture recognition per task" if figure["kind"] == "umap" else "Learner run"
        assert f"]({figure['path']})" in by_section[section]


def test_inputs_are_named_relative_to_their_common_folder(report):
    out, results = report
    inputs = [i["path"] for i in results["inputs"]]
    assert all(Path(p).is_absolute() for p in inputs)  # as given, in results.json
    assert short_names(inputs) == INPUTS
    markdown = (out / "report.md").read_text()
    assert all(f"| {name} | " in markdown for name in INPUTS)
    assert str(out.parent) not in markdown
    # Tables of one name in two folders stay apart; a store's kinematics keep their note.
    paths = ["/data/a/embeddings.parquet", "/data/b/embeddings.parquet", "/data/store (kinematics)"]
    assert short_names(paths) == ["a/embeddings.parquet", "b/embeddings.parquet", "store (kinematics)"]
    assert short_names(["runs/x.parquet", os.path.abspath("runs/y/z.parquet")]) == [
        "x.parquet",
        "y/z.parquet",
    ]


def umap_of(colourings: int) -> Figure:
    """A UMAP picture of ``colourings`` colourings, each of every gesture and unlabelled windows."""
    rng = np.random.default_rng(0)
    labels = {f"labels {n}": rng.choice([*GESTURES, ""], 200) for n in range(colourings)}
    return umap_picture(rng.normal(size=(200, 2)), labels, "a title")


def legend_points(figure: Figure) -> float:
    """The font size in points of every legend entry of ``figure``."""
    sizes = {text.get_fontsize() for axis in figure.axes for text in axis.get_legend().get_texts()}
    assert len(sizes) == 1
    return sizes.pop()


@pytest.mark.parametrize("colourings", [1, 2, 3])
def test_umap_legends_are_readable_in_an_800_px_window(colourings, tmp_path):
    figure = umap_of(colourings)
    png = save_png(figure, tmp_path / "umap.png")
    shown = min(1.0, NARROW_PX / imread(png).shape[1])  # a picture wider than the page is shrunk to it
    assert legend_points(figure) / 72 * DPI * shown >= SMALLEST_TEXT_PX


# --- the page in a browser -----------------------------------------------------------------------


def cannot_run(reason: str) -> None:
    """Skip a browser test, or fail it where ``SURGEME_REQUIRE_BROWSER`` is set (CI sets it)."""
    if os.environ.get("SURGEME_REQUIRE_BROWSER"):
        pytest.fail(f"SURGEME_REQUIRE_BROWSER is set but the browser tests cannot run: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def page(report: tuple[Path, dict]) -> Iterator[Any]:
    if CHROMIUM is None:
        cannot_run("no Chromium on PATH (Debian: apt-get install chromium)")
    try:
        from playwright import sync_api
    except ImportError:
        cannot_run("the playwright package is not installed")
    out, _ = report
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": WIDTH, "height": 900})
        page.goto((out / "report.html").as_uri())  # returns once the page and its figures have loaded
        yield page
        browser.close()


def test_every_figure_loads(page, report):
    _, results = report
    images = page.eval_on_selector_all("img", "all => all.map(i => [i.complete, i.naturalWidth])")
    assert len(images) == len(results["figures"]) == 4  # three UMAPs and the loss curve
    assert all(complete and width > 0 for complete, width in images)


def test_an_800_px_window_never_scrolls_sideways_nor_does_any_table(page, report):
    out, _ = report
    assert page.evaluate("document.documentElement.scrollWidth") <= WIDTH
    boxes = page.eval_on_selector_all(
        ".table", "all => all.map(b => [b.scrollWidth, b.clientWidth, b.querySelector('table').offsetWidth])"
    )
    assert len(boxes) == (out / "report.md").read_text().count("\n|---|")
    wider = [box for box in boxes if max(box[0], box[2]) > box[1]]
    assert not wider, f"{len(wider)} of {len(boxes)} tables scroll at {WIDTH} px: {wider}"


def test_the_page_names_no_absolute_path(page, report):
    out, _ = report
    text = page.inner_text("body")
    assert str(out.parent) not in text and not re.search(r"(^|[\s(])/\w", text)
    inputs = page.evaluate(
        "[...document.querySelector('.table table').tBodies[0].rows].map(r => r.cells[0].textContent)"
    )
    assert inputs == INPUTS


def test_umap_legends_are_readable_on_the_page(page, report):
    _, results = report
    shown = page.eval_on_selector_all(
        "img[alt^='UMAP']", "all => all.map(i => i.getBoundingClientRect().width / i.naturalWidth)"
    )
    assert len(shown) == sum(f["kind"] == "umap" for f in results["figures"]) == 3
    points = legend_points(umap_of(2))  # the report's: coloured by gesture and by skill
    assert all(points / 72 * DPI * scale >= SMALLEST_TEXT_PX for scale in shown), (points, shown)


def test_numbers_are_right_aligned_and_on_one_line(page):
    cells = page.evaluate(
        """() => [...document.querySelectorAll('td')].map(td => {
            const style = getComputedStyle(td);
            const range = document.createRange();
            range.selectNodeContents(td);
            const tops = new Set([...range.getClientRects()].map(r => Math.round(r.top)));
            return {text: td.textContent, align: style.textAlign, space: style.whiteSpace,
                    lines: tops.size, height: range.getBoundingClientRect().height,
                    line: parseFloat(style.lineHeight) || 1.2 * parseFloat(style.fontSize)};
        })"""
    )
    numbers = [c for c in cells if NUMBER.fullmatch(c["text"])]
    assert len(numbers) > 500 and any("±" in c["text"] for c in numbers)
    for cell in numbers:
        assert (cell["align"], cell["space"], cell["lines"]) == ("right", "nowrap", 1), cell
        assert cell["height"] < 1.5 * cell["line"], cell
    texts = [c for c in cells if c["text"] and not NUMBER.fullmatch(c["text"])]
    assert texts and all(c["align"] == "left" for c in texts)


def test_skip_reasons_have_their_own_column(page):
    header, rows = page.evaluate(
        """() => {
            const table = document.querySelector('#every-result ~ .table table');
            const texts = row => [...row.cells].map(c => c.textContent);
            return [texts(table.tHead.rows[0]), [...table.tBodies[0].rows].map(texts)];
        }"""
    )
    assert header[-1] == "Note"
    metrics = slice(header.index("Windows"), -1)
    assert all(NUMBER.fullmatch(cell) for row in rows for cell in row[metrics])
    skipped = [row for row in rows if row[-1]]
    assert len(skipped) == 4 and all(set(row[metrics][1:]) == {"—"} for row in skipped)
    assert sum(row[-1] == ONE_SKILL for row in skipped) == 3


def test_contents_link_every_section(page):
    sections = page.eval_on_selector_all("h2", "all => all.map(h => [h.id, h.textContent])")
    links = page.eval_on_selector_all(
        "nav a", "all => all.map(a => [a.getAttribute('href').slice(1), a.textContent])"
    )
    assert links == sections and all(anchor for anchor, _ in sections)
    assert page.evaluate("document.querySelector('body > :nth-child(2)').tagName") == "NAV"
    headings = page.eval_on_selector_all("h1, h2, h3", "all => all.map(h => h.id)")
    assert all(headings) and len(set(headings)) == len(headings)
    page.click("nav a[href='#learner-run']")
    page.wait_for_function("Math.abs(document.getElementById('learner-run').getBoundingClientRect().top) < 2")
    page.evaluate("window.scrollTo(0, 0)")


def test_each_figure_sits_beside_the_table_it_illustrates(page, report):
    _, results = report
    placed = page.evaluate(
        """() => [...document.querySelectorAll('body > figure')].map(figure => {
            const found = {};
            for (let e = figure.previousElementSibling; e && !found.section; e = e.previousElementSibling) {
                if (e.tagName === 'H2') found.section = e.textContent;
                else if (e.tagName === 'H3' && !found.table) found.heading ??= e.textContent;
                else if (e.matches('.table') && !found.table)
                    found.table = [...e.querySelectorAll('tr')].map(r => r.cells[0].textContent);
            }
            return found;
        })"""
    )
    assert len(placed) == len(results["figures"])
    for figure, where in zip(results["figures"], placed, strict=True):
        if figure["kind"] == "umap":
            task = task_label(figure["task"])
            assert (
                where["section"] == "Gesture recognition per task" and where["heading"] == f"UMAP of {task}"
            )
            assert task in where["table"]
        else:
            assert where["section"] == "Learner run" and where["table"][0] == "Epoch"
            assert "heading" not in where
