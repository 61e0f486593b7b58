"""``surgeme experiment``: the plan parser's one-line errors, a whole run, and resuming a half-done one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from surgeme.cli import main
from surgeme.errors import SurgemeError
from surgeme.experiment.plan import read_plan
from surgeme.experiment.run import paired

RECIPE = 'size = "32x24"\nepochs = 1\nbatch-size = 8\nembedding_dim = 8\nlr = 1e-4\n'
EVALUATE = (
    '[evaluate]\ntrees = 5\nprotocols = ["random", "louo"]\ntargets = ["gesture"]\n'
    'baselines = ["kinematics", "random-encoder"]\n'
)


def plan(folder: Path, store: Path, *recipes: str) -> Path:
    body = f'store = "{store}"\ntasks = ["Suturing"]\n{EVALUATE}'
    for recipe in recipes:
        body += f"[[recipe]]\n{recipe}"
    path = folder / "plan.toml"
    path.write_text(body)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('name = "a"\nlrate = 0.1\n', "recipe 1 (a): unknown setting 'lrate'"),
        ('name = "a"\nepochs = "four"\n', "bad value for 'epochs'"),
        ('name = "a"\nsize = "big"\n', "bad value for 'size'"),
        ('name = "a"\nobjective = "guess"\n', "--objective must be one of"),
        ("epochs = 2\n", "needs a 'name'"),
        ('name = "a"\ntasks = ["Suturing"]\n', "unknown setting 'tasks'"),
    ],
)
def test_a_bad_plan_is_one_line_naming_the_file_and_key(tmp_path, text, message):
    path = plan(tmp_path, tmp_path / "store", text)
    with pytest.raises(SurgemeError, match=r"plan\.toml") as error:
        read_plan(path)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_two_recipes_of_one_name_and_unknown_top_level_keys(tmp_path):
    with pytest.raises(SurgemeError, match="a second recipe named 'a'"):
        read_plan(plan(tmp_path, tmp_path, 'name = "a"\n', 'name = "a"\n'))
    (tmp_path / "plan.toml").write_text('store = "x"\nrecipes = []\n')
    with pytest.raises(SurgemeError, match="unknown key 'recipes'"):
        read_plan(tmp_path / "plan.toml")


def test_an_experiment_ranks_its_recipes_and_resumes(tiny_store, tmp_path, capsys):
    out = tmp_path / "out"
    first = plan(
        tmp_path, tiny_store, f'name = "small"\n{RECIPE}', f'name = "motion"\n{RECIPE}targets = "motion"\n'
    )
    assert main(["experiment", str(first), str(out), "--quiet"]) == 0
    assert "report at" in capsys.readouterr().out
    ranking = json.loads((out / "results.json").read_text())["ranking"]
    names = {row["recipe"] for row in ranking}
    assert {"small", "motion", "small (untrained)", "motion (untrained)", "raw kinematics"} == names
    louo = [row["louo_mean"] for row in ranking if row["louo_mean"] is not None]
    assert louo == sorted(louo, reverse=True) and all(0 <= v <= 1 for v in louo)
    recipes = [row for row in ranking if row["kind"] == "recipe"]
    assert all(row["train_seconds"] > 0 and row["samples_per_second"] > 0 for row in recipes)
    versus = {row["recipe"]: row["louo_versus_first"] for row in ranking}
    assert versus.pop("small") is None  # the plan's first recipe is the reference
    for v in versus.values():
        assert v["folds"] >= 2 and v["higher"] + v["same"] + v["lower"] == v["folds"]
    markdown = (out / "report.md").read_text()
    assert "## Recipes ranked" in markdown and "| 1 |" in markdown
    assert (out / "evaluation" / "report.html").is_file()

    def mtimes(pattern: str) -> dict[str, int]:
        return {p.relative_to(out).as_posix(): p.stat().st_mtime_ns for p in out.glob(pattern)}

    done = mtimes("runs/*/checkpoint.pt") | mtimes("embeddings/*.parquet")
    assert len(done) == 2 + 4
    longer = 'name = "longer"\n' + RECIPE.replace("epochs = 1", "epochs = 2")
    recipes = (f'name = "small"\n{RECIPE}', f'name = "motion"\n{RECIPE}targets = "motion"\n', longer)
    assert main(["experiment", str(plan(tmp_path, tiny_store, *recipes)), str(out), "--quiet"]) == 0
    again = mtimes("runs/*/checkpoint.pt") | mtimes("embeddings/*.parquet")
    assert {k: again[k] for k in done} == done  # the finished recipes are reused, only the new one runs
    assert len(json.loads((out / "results.json").read_text())["ranking"]) == 7


def test_recipes_are_compared_surgeon_by_surgeon_over_the_folds_both_have():
    ours = {("SU", "B"): 0.6, ("SU", "C"): 0.5, ("KT", "B"): 0.7}
    reference = {("SU", "B"): 0.5, ("SU", "C"): 0.5, ("KT", "B"): 0.6, ("KT", "C"): 0.9}
    difference = paired(ours, reference)
    counts = [difference[k] for k in ("higher", "same", "lower", "folds")]
    assert counts == [2, 1, 0, 3]
    assert difference["mean"] == pytest.approx(0.2 / 3)
    assert difference["standard_error"] == pytest.approx((1 / 300) ** 0.5 / 3**0.5)
    assert paired({("SU", "B"): 0.6}, reference) is None  # one common fold says nothing about spread
