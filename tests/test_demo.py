"""`surgeme demo` end to end on a tiny set: every stage runs, the report appears, a second run reuses."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from surgeme.cli import main

TINY = [
    "--tasks", "Suturing,Knot_Tying",
    "--surgeons", "B,C,D",
    "--trials", "2",
    "--seconds", "6",
    "--video-size", "160x120",
    "--store-size", "160x120",
    "--learner-size", "40x30",
    "--epochs", "1",
    "--embedding-dim", "16",
    "--workers", "1",
    "--trees", "10",
    "--segment-hop", "10",
]  # fmt: skip


def test_demo_runs_end_to_end_and_reuses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    workdir = tmp_path / "demo"
    assert main(["demo", str(workdir), *TINY]) == 0
    out = capsys.readouterr().out
    report = (workdir / "report" / "report.md").read_text()
    assert "Gesture recognition" in report and "Skill" in report and "Transfer" in report
    assert (workdir / "report" / "report.html").is_file()
    results = json.loads((workdir / "report" / "results.json").read_text())
    ok = [r for r in results["results"] if r["status"] == "ok"]
    assert {r["representation"] for r in ok} >= {"learned", "random-encoder", "kinematics"}
    timings = json.loads((workdir / "timings.json").read_text())
    assert {"synth", "ingest", "train Suturing", "train Knot_Tying", "segment Suturing", "evaluate"} <= set(
        timings
    )
    assert "Frame-wise segmentation" in report and "Segmentation: Suturing" in report
    assert out.strip().splitlines()[-1].endswith("report.html")

    assert main(["demo", str(workdir), *TINY]) == 0
    again = capsys.readouterr().out
    assert "synth: up to date, reused" in again
    assert "evaluate: up to date, reused" in again
    assert "ingest: 0 ingested" in again
