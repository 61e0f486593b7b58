"""The benches' shared verdict: a missed target, or no target at all, fails the bench."""

from __future__ import annotations

import importlib.util
import json
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def common(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    spec = importlib.util.spec_from_file_location("bench_common", ROOT / "bench" / "common.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench_common", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "RESULTS", tmp_path)
    return module


def test_a_missed_target_fails_and_is_recorded(common, tmp_path: Path) -> None:
    targets = [common.Target("fast", 2.0, 1.0), common.Target("small", 5.0, 4.0, at_least=False)]
    assert common.finish("demo-bench", "table", targets, {}, time.perf_counter()) == 1
    written = json.loads((tmp_path / "demo-bench.json").read_text())
    assert [t["passed"] for t in written["targets"]] == [True, False]


def test_every_target_met_passes_and_none_fails(common) -> None:
    assert common.finish("ok", "table", [common.Target("fast", 2.0, 1.0)], {}, time.perf_counter()) == 0
    assert common.finish("empty", "table", [], {}, time.perf_counter()) == 1
