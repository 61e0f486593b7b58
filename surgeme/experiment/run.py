"""``run_plan``: train every recipe of a plan, embed each (and its untrained twin) on every task, evaluate
them all in one run, and rank the recipes by leave-one-user-out gesture accuracy.

OUT holds ``runs/<recipe>/`` (``surgeme train`` run folders), ``embeddings/<recipe>.parquet`` and
``<recipe>-untrained.parquet``, ``evaluation/`` (the full evaluate report) and the experiment's own
``report.md``, ``report.html`` and ``results.json``, whose first table ranks the recipes. A second run
resumes: a recipe whose run has all its epochs is not trained again (an unfinished one resumes from its
checkpoint), a table made from the current weights is not embedded again.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

from surgeme import document
from surgeme.errors import SurgemeError
from surgeme.evaluation.run import evaluate
from surgeme.experiment.plan import Plan, Recipe, read_plan
from surgeme.files import check_writable, write_atomic, write_results
from surgeme.learners.checkpoint import read_checkpoint
from surgeme.learners.embed import embed, weights_identity
from surgeme.learners.run_folder import CHECKPOINT, SETTINGS_FILE, read_metrics
from surgeme.learners.settings import EmbedSettings, TrainSettings, read_settings
from surgeme.learners.train import train
from surgeme.locks import WriterLock
from surgeme.store import open_store, read_embeddings
from surgeme.vocabulary import TASK_SHORT

EARLIER_RESULTS_FILE = "experiment.json"
"""The name of an experiment's ``results.json`` before 0.3.0, written beside it until 0.4.0."""

log = logging.getLogger(__name__)

RANKED_BY = ("gesture", "louo")


def _train(recipe: Recipe, store: Path, run: Path, progress: bool, ignore_free_space: bool) -> None:
    checkpoint = run / CHECKPOINT
    if checkpoint.is_file():
        done = read_checkpoint(checkpoint).epoch
        if done >= recipe.settings.epochs:
            log.info(f"{recipe.name}: trained ({done} epochs), reused")
            return
        log.info(f"{recipe.name}: resuming at epoch {done + 1}")
    else:
        log.info(f"{recipe.name}: training")
    train(
        store,
        run,
        recipe.settings,
        resume=checkpoint.is_file(),
        progress=progress,
        ignore_free_space=ignore_free_space,
    )


def _embed(
    run: Path,
    store: Path,
    out: Path,
    tasks: tuple[str, ...],
    untrained: bool,
    progress: bool,
    ignore_free_space: bool,
) -> Path:
    """Embed unless ``out`` already holds a table of these very weights."""
    if out.is_file():
        current = weights_identity(run, read_settings(run / SETTINGS_FILE), untrained)
        if read_embeddings(out)[2].weights == current:
            return out
    settings = EmbedSettings(tasks=tasks, untrained=untrained)
    embed(run, store, out, settings, progress=progress, ignore_free_space=ignore_free_space)
    return out


def _accuracy(result: dict | None) -> float:
    return result["metrics"]["accuracy"]["mean"] if result and result["status"] == "ok" else math.nan


def _selected(results: list[dict], source: str | None, representation: str, protocol: str) -> list[dict]:
    """The in-task gesture results of one table (every table when ``source`` is None) and representation."""
    return [
        r
        for r in results
        if r["target"] == "gesture" and r["protocol"] == protocol and r["kind"] == "in-task"
        and r["representation"] == representation and (source is None or r["source"] == source)
    ]  # fmt: skip


def _fold_accuracies(results: list[dict]) -> dict[tuple[str, str], float]:
    """Accuracy of every scored fold, by (task, fold): under LOUO a fold is a held-out surgeon, the same
    for every table of the run, so two recipes can be compared surgeon by surgeon."""
    return {
        (r["task"], fold["name"]): fold["metrics"]["accuracy"]
        for r in results
        if r["status"] == "ok"
        for fold in r["folds"]
        if "metrics" in fold
    }


def paired(ours: dict[tuple[str, str], float], reference: dict[tuple[str, str], float]) -> dict | None:
    """Fold-by-fold difference from the reference over the folds both have: mean, its standard error
    and how many folds were higher, the same and lower. Recipes that differ by less than the fold
    spread can still differ consistently surgeon by surgeon; this says whether they do."""
    common = sorted(set(ours) & set(reference))
    if len(common) < 2:
        return None
    differences = [ours[k] - reference[k] for k in common]
    mean = sum(differences) / len(differences)
    variance = sum((d - mean) ** 2 for d in differences) / (len(differences) - 1)
    return {
        "mean": mean,
        "standard_error": math.sqrt(variance / len(differences)),
        "higher": sum(d > 0 for d in differences),
        "same": sum(d == 0 for d in differences),
        "lower": sum(d < 0 for d in differences),
        "folds": len(differences),
    }


def ranking(plan: Plan, results: list[dict], tasks: list[str], sources: dict[str, str]) -> list[dict]:
    """One row per recipe (and its untrained twin), plus the kinematics baseline: accuracy per task under
    LOUO and random splits, their means, the LOUO difference from the plan's first recipe paired by
    held-out surgeon, and the cost, best LOUO gesture accuracy first."""
    rows = []

    def accuracies(source: str | None, representation: str, protocol: str) -> dict[str, float]:
        return {r["task"]: _accuracy(r) for r in _selected(results, source, representation, protocol)}

    reference = _fold_accuracies(_selected(results, sources[plan.recipes[0].name], "learned", "louo"))

    def versus(source: str | None, representation: str) -> dict | None:
        return paired(_fold_accuracies(_selected(results, source, representation, "louo")), reference)

    for recipe in plan.recipes:
        metrics = read_metrics(Path(sources["runs"]) / recipe.name)
        for representation, source in (
            ("learned", sources[recipe.name]),
            ("random-encoder", sources[f"{recipe.name}-untrained"]),
        ):
            louo, rand = (
                accuracies(source, representation, "louo"),
                accuracies(source, representation, "random"),
            )
            learned = representation == "learned"
            first = learned and recipe is plan.recipes[0]
            rows.append(
                {
                    "recipe": recipe.name if learned else f"{recipe.name} (untrained)",
                    "kind": "recipe" if learned else "untrained",
                    "louo": louo,
                    "random": rand,
                    "louo_mean": _mean(louo.values()),
                    "random_mean": _mean(rand.values()),
                    "louo_versus_first": None if first else versus(source, representation),
                    "train_seconds": float(metrics["seconds"].sum()) if learned else None,
                    "samples_per_second": float(metrics["samples_per_second"].iloc[-1]) if learned else None,
                    "val_loss": float(metrics["val_loss"].iloc[-1]) if learned else None,
                    "trivial_val_loss": float(metrics["trivial_val_loss"].iloc[-1]) if learned else None,
                    "settings": dataclasses.asdict(recipe.settings) if learned else None,
                }
            )
    louo, rand = accuracies(None, "kinematics", "louo"), accuracies(None, "kinematics", "random")
    if louo:
        rows.append({"recipe": "raw kinematics", "kind": "baseline", "louo": louo, "random": rand,
                     "louo_mean": _mean(louo.values()), "random_mean": _mean(rand.values()),
                     "louo_versus_first": versus(None, "kinematics"),
                     "train_seconds": None, "samples_per_second": None, "val_loss": None,
                     "trivial_val_loss": None, "settings": None})  # fmt: skip
    rows.sort(key=lambda r: -r["louo_mean"] if not math.isnan(r["louo_mean"]) else math.inf)
    return rows


def _mean(values) -> float:
    values = [v for v in values if not math.isnan(v)]
    return sum(values) / len(values) if values else math.nan


def _number(value: float | None, digits: int = 3) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def blocks(plan: Plan, rows: list[dict], tasks: list[str]) -> list:
    names = [TASK_SHORT.get(t, t) for t in tasks]
    first = plan.recipes[0].name
    header = ["Rank", "Recipe", "LOUO gesture (mean)", *(f"LOUO {n}" for n in names),
              f"LOUO minus {first}, paired (higher / same / lower)", "Random (mean)",
              "Validation / trivial loss", "Train s", "Samples/s"]  # fmt: skip
    table = []
    for rank, row in enumerate(rows, start=1):
        loss = "—"
        if row["val_loss"] is not None and row["trivial_val_loss"]:
            loss = _number(row["val_loss"] / row["trivial_val_loss"])
        per_task = [_number(row["louo"].get(t)) for t in tasks]
        cost = [_number(row["train_seconds"], 0), _number(row["samples_per_second"], 1)]
        versus = _versus(row["louo_versus_first"])
        table.append([str(rank), row["recipe"], _number(row["louo_mean"]), *per_task, versus,
                      _number(row["random_mean"]), loss, *cost])  # fmt: skip
    settings = [
        [r.name, ", ".join(f"{k}={v}" for k, v in _changed(r).items()) or "defaults"] for r in plan.recipes
    ]
    return document.with_contents(
        [
            document.Heading("surgeme experiment", 1),
            document.Paragraph(
                f"Plan {plan.path}: {len(plan.recipes)} recipes on store {plan.store}, tasks "
                f"{', '.join(tasks)}. Each recipe's encoder was trained on these tasks, embedded the segment "
                "windows of every task, and XGBoost measured what the embeddings know; its untrained twin "
                "(same architecture and seed, no training) and the raw kinematics are the baselines. "
                "Ranked by leave-one-user-out gesture accuracy (mean over tasks): the honest number for "
                f"new surgeons. Beside it, each row's difference from {first} held-out surgeon by held-out "
                "surgeon (every task's folds pooled): the mean, its standard error and the folds where "
                "the row was higher, the same and lower. A difference within about two standard errors "
                "is not a ranking the set can resolve. Validation / trivial is the learner's "
                "held-out-surgeon loss as a share of the trivial predictor's (below 1: it learned "
                "something that carries over)."
            ),
            document.Heading("Recipes ranked"),
            document.Table(header, table),
            document.Heading("Recipes"),
            document.Table(["Recipe", "Settings (beside the defaults)"], settings),
            document.Heading("Everything else"),
            document.Paragraph(
                "The full evaluation (every protocol, target and metric) is in evaluation/report.html."
            ),
        ]
    )


def _versus(difference: dict | None) -> str:
    if difference is None:
        return "—"
    counts = f"{difference['higher']} / {difference['same']} / {difference['lower']}"
    return f"{difference['mean']:+.3f} ± {difference['standard_error']:.3f} ({counts})"


def _changed(recipe: Recipe) -> dict:
    defaults = dataclasses.asdict(TrainSettings(tasks=recipe.settings.tasks))
    return {k: v for k, v in dataclasses.asdict(recipe.settings).items() if defaults[k] != v}


def run_plan(
    plan_path: Path | str, out: Path | str, *, progress: bool = True, ignore_free_space: bool = False
) -> dict:
    """Run (or resume) the plan at ``plan_path`` into ``out``; returns what ``results.json`` holds."""
    plan = read_plan(plan_path)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SurgemeError(f"{out}: exists and is not a folder")
    store = open_store(plan.store)
    tasks = store.select_tasks(plan.tasks)
    check_writable(out)
    with WriterLock(out, "experiment"):
        sources = {"runs": str(out / "runs")}
        tables = []
        for recipe in plan.recipes:
            run = out / "runs" / recipe.name
            _train(recipe, plan.store, run, progress, ignore_free_space)
            for untrained in (False, True):
                name = f"{recipe.name}-untrained" if untrained else recipe.name
                path = out / "embeddings" / f"{name}.parquet"
                table = _embed(run, plan.store, path, tuple(tasks), untrained, progress, ignore_free_space)
                sources[name] = str(table)
                tables.append(table)
        results = evaluate(tables, out / "evaluation", plan.evaluate, store=plan.store, progress=progress)
        rows = ranking(plan, results["results"], tasks, sources)
        page = blocks(plan, rows, tasks)
        write_atomic(out / "report.md", document.to_markdown(page))
        write_atomic(out / "report.html", document.to_html(page, out))
        everything = {"plan": str(plan.path), "store": str(plan.store), "tasks": tasks, "ranking": rows}
        write_results(out, document.finite_json(everything), EARLIER_RESULTS_FILE)
    return everything
