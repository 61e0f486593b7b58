"""Evaluation end to end on fabricated embeddings tables: results, report, figures, bad inputs, CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from surgeme import cli
from surgeme.errors import SurgemeError
from surgeme.evaluation import paper
from surgeme.evaluation.baselines import kinematics_table, window_features, window_rows
from surgeme.evaluation.run import evaluate
from surgeme.evaluation.settings import EvaluateSettings
from surgeme.store import make_windows, open_store
from surgeme.store.embeddings import TableInfo, write_embeddings
from tests.synthetic import ingest, make_tree

SKILL = dict(zip("BCDE", "EINN", strict=True))
FAST = {"n_estimators": 10}


def fabricate(
    path: Path,
    tasks: tuple[str, ...] = ("Knot_Tying", "Suturing"),
    surgeons: str = "BCDE",
    encoder_tasks: str | None = None,
    checkpoint: str = "run@epoch10",
    separation: float = 3.0,
    skill: dict[str, str] | None = None,
    seed: int = 0,
    store_identity: str = "f00dfeedf00dfeed",
) -> Path:
    """Gaussian clusters per gesture (4 gestures), 2 windows per gesture per trial, 3 trials a surgeon."""
    rng = np.random.default_rng(seed)
    gestures = ("G1", "G2", "G3", "G4")
    centres = {g: rng.normal(size=16) * separation for g in gestures}
    rows, features = [], []
    for task in tasks:
        for surgeon in surgeons:
            for number in (1, 2, 3):
                for g, gesture in enumerate(gestures):
                    for k in range(2):
                        rows.append(
                            {
                                "task": task,
                                "trial": f"{task}_{surgeon}{number:03d}",
                                "surgeon": surgeon,
                                "skill": (skill or SKILL)[surgeon],
                                "gesture": gesture,
                                "start_frame": 1000 * g + 100 * k,
                                "encoder_tasks": task if encoder_tasks is None else encoder_tasks,
                                "checkpoint": checkpoint,
                                "fold_louo": f"{surgeon}_Out",
                                "fold_loso": f"{number}_Out",
                            }
                        )
                        features.append(centres[gesture] + rng.normal(size=16))
    info = TableInfo(store="fabricated", store_identity=store_identity)
    write_embeddings(path, pd.DataFrame(rows), np.array(features), info)
    return path


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("evaluation")
    tables = [
        fabricate(folder / "learned.parquet"),
        fabricate(folder / "untrained.parquet", checkpoint="untrained", separation=0.2, seed=1),
        fabricate(folder / "transfer.parquet", tasks=("Knot_Tying",), encoder_tasks="Suturing", seed=2),
        fabricate(folder / "kinematics.parquet", encoder_tasks="", checkpoint="kinematics", seed=3),
    ]
    run = folder / "run"
    run.mkdir()
    pd.DataFrame(
        {
            "epoch": [1, 2, 3],
            "train_loss": [1.0, 0.7, 0.5],
            "val_loss": [1.1, 0.9, np.nan],
            "trivial_val_loss": 1.0,
        }
    ).to_csv(run / "metrics.csv", index=False)
    out = folder / "out"
    return out, evaluate(tables, out, run=run, classifier=FAST)


def test_every_combination_is_measured_with_folds(evaluated):
    out, results = evaluated
    assert json.loads((out / "results.json").read_text())["results"] == json.loads(
        json.dumps(results["results"], allow_nan=False)
    )
    # (2 tasks x 3 representations + 1 transfer) x 2 targets x 3 protocols
    assert len(results["results"]) == 7 * 2 * 3
    assert all(r["status"] == "ok" for r in results["results"])
    n_folds = {"random": 5, "louo": 4, "loso": 3}
    for r in results["results"]:
        assert r["n_folds"] == n_folds[r["protocol"]] == len(r["folds"])
        assert r["n_windows"] == 96 and set(r["folds"][0]["metrics"]) >= {"accuracy", "f1_macro"}
        assert np.sum(r["confusion"]["matrix"]) == sum(f["n_test"] for f in r["folds"])
        if r["protocol"] != "random":  # every window tested exactly once per round
            assert sum(f["n_test"] for f in r["folds"]) == 96
    kinds = {(r["representation"], r["kind"], r["encoder_tasks"], r["task"]) for r in results["results"]}
    assert ("learned", "transfer", "Suturing", "Knot_Tying") in kinds
    assert ("kinematics", "in-task", "", "Suturing") in kinds


def test_learned_clusters_beat_the_random_encoder_and_majority(evaluated):
    _, results = evaluated

    def accuracy(representation: str, protocol: str) -> float:
        (r,) = [
            r
            for r in results["results"]
            if (r["representation"], r["task"], r["target"], r["protocol"], r["kind"])
            == (representation, "Suturing", "gesture", protocol, "in-task")
        ]
        return r["metrics"]["accuracy"]["mean"]

    def majority(protocol: str) -> float:
        (r,) = [
            r
            for r in results["results"]
            if (r["representation"], r["task"], r["target"], r["protocol"], r["kind"])
            == ("learned", "Suturing", "gesture", protocol, "in-task")
        ]
        return r["majority_accuracy"]

    for protocol in ("random", "louo", "loso"):
        assert accuracy("learned", protocol) > 0.8 > 0.6 > accuracy("random-encoder", protocol)
        assert accuracy("learned", protocol) > 2 * majority(protocol)
        assert 0.2 <= majority(protocol) <= 0.3  # four balanced gestures


def test_report_has_every_table_the_paper_numbers_and_the_leakage_note(evaluated):
    out, results = evaluated
    markdown = (out / "report.md").read_text()
    for heading in ("Gesture recognition per task", "Skill (N/I/E) per task", "Transfer between tasks"):
        assert f"## {heading}" in markdown
    for value in [*paper.GESTURE.values(), *paper.SKILL.values(), *paper.TRANSFER.values()]:
        assert f"| {value:.3f} |" in markdown
    assert "| Suturing (SU) → Knot_Tying (KT) | learned (run@epoch10) | 96 |" in markdown
    assert "| Needle_Passing (NP) | not evaluated |" in markdown
    assert "surgeon identification" in markdown and "LOUO" in markdown
    assert "| Suturing (SU) | random-encoder | untrained | 96 |" in markdown
    for representation in ("learned (run@epoch10)", "random-encoder", "kinematics"):
        assert f"| Suturing (SU) | {representation} |" in markdown
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(results["figures"]) == 3  # 2 UMAPs, 1 loss curve
    assert "Gesture recognition per task" in html and "0.778" in html


def test_every_referenced_figure_exists(evaluated):
    out, _ = evaluated
    referenced = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", (out / "report.md").read_text())
    assert "figures/loss.png" in referenced and sum("umap" in r for r in referenced) == 2
    for path in referenced:
        assert (out / path).is_file() and (out / path).read_bytes()[:4] == b"\x89PNG"
    assert not list(out.rglob(".*.tmp*"))


def test_a_single_class_and_a_single_surgeon_are_skipped_with_a_reason(tmp_path, caplog):
    table = fabricate(tmp_path / "one.parquet", tasks=("Suturing",), surgeons="B", skill={"B": "E"})
    results = evaluate(
        [table], tmp_path / "out", EvaluateSettings(baselines=(), umap="none"), classifier=FAST
    )
    by = {(r["target"], r["protocol"]): r for r in results["results"]}
    assert by["skill", "random"]["status"] == "skipped"
    assert "only one skill class (E)" in by["skill", "random"]["reason"]
    assert by["gesture", "louo"]["status"] == "skipped" and "single fold" in by["gesture", "louo"]["reason"]
    assert by["gesture", "random"]["status"] == by["gesture", "loso"]["status"] == "ok"
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 4 and all("skipped:" in w for w in warnings)  # skill x 3, gesture louo
    markdown = (tmp_path / "out" / "report.md").read_text()
    assert "skipped: only one skill class (E)" in markdown


def test_bad_inputs_are_one_line_errors(tmp_path):
    table = fabricate(tmp_path / "ok.parquet", tasks=("Suturing",))
    rows = pd.read_parquet(table).drop(columns=["skill"])
    rows.to_parquet(tmp_path / "bad.parquet")
    with pytest.raises(SurgemeError, match="lacks column"):
        evaluate([tmp_path / "bad.parquet"], tmp_path / "out")
    with pytest.raises(SurgemeError, match="unknown protocol"):
        evaluate([table], tmp_path / "out", EvaluateSettings(protocols=("kfold",)))
    with pytest.raises(SurgemeError, match=r"metrics\.csv"):
        evaluate([table], tmp_path / "out", run=tmp_path / "no-run")


def test_cli_end_to_end(tmp_path, capsys):
    table = fabricate(tmp_path / "learned.parquet", tasks=("Suturing",))
    out = tmp_path / "out"
    argv = [
        "evaluate",
        str(table),
        str(out),
        "--protocols",
        "random,louo",
        "--targets",
        "gesture",
        "--umap",
        "none",
    ]
    assert cli.main(argv) == 0
    assert {p.name for p in out.iterdir()} >= {"report.md", "report.html", "results.json"}
    results = json.loads((out / "results.json").read_text())
    assert {r["protocol"] for r in results["results"]} == {"random", "louo"}
    assert "report at" in capsys.readouterr().out


def test_cli_reports_a_bad_table_in_one_line(tmp_path, capsys):
    (tmp_path / "bad.parquet").write_text("not parquet")
    assert cli.main(["evaluate", str(tmp_path / "bad.parquet"), str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("surgeme evaluate: error:")


def test_window_features_take_every_other_row():
    kinematics = np.arange(60 * 76, dtype=np.float64).reshape(60, 76)
    rows = window_rows(kinematics, 10)
    assert rows[0, 0] == kinematics[10, 0] and rows[-1, -1] == kinematics[58, -1]
    np.testing.assert_array_equal(window_features(rows, "raw"), rows.reshape(-1))
    stats = window_features(rows, "stats").reshape(5, 76)
    np.testing.assert_allclose(stats[0], rows.mean(0))
    np.testing.assert_allclose(stats[4], rows[-1] - rows[0])
    with pytest.raises(SurgemeError, match="runs past"):
        window_rows(kinematics, 12)


def test_kinematics_baseline_reads_the_store_windows(tmp_path):
    root, store = tmp_path / "jigsaws", tmp_path / "store"
    make_tree(
        root, tasks=["Suturing"], surgeons=["B", "C"], trials=1, seconds=4, size=(160, 120), progress=False
    )
    assert ingest(root, store, size=(80, 60)).exit_status == 0
    rows, features = kinematics_table(open_store(store), features="raw")
    windows = make_windows(open_store(store))
    pd.testing.assert_frame_equal(rows[windows.columns], windows)
    assert features.shape == (len(windows), 25 * 76) and (rows["checkpoint"] == "kinematics").all()
    first = rows.iloc[-1]
    expected = open_store(store).kinematics(first["trial"])[
        first["start_frame"] : first["start_frame"] + 50 : 2
    ]
    np.testing.assert_array_equal(features[-1].reshape(25, 76), expected.astype(np.float32))
    identity = open_store(store).identity()
    table = fabricate(tmp_path / "learned.parquet", tasks=("Suturing",), store_identity=identity)
    settings = EvaluateSettings(protocols=("random",), umap="none", kinematics_features="raw")
    results = evaluate([table], tmp_path / "out", settings, store=store, classifier=FAST)
    (kinematics,) = [
        r for r in results["results"] if r["representation"] == "kinematics" and r["target"] == "gesture"
    ]
    assert kinematics["n_features"] == 1900 and kinematics["source"] == f"{store} (kinematics)"
