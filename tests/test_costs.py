"""What a run will take, said before it starts: the estimates against what the runs wrote, and the
refusal of a run that would not fit the free disk."""

from __future__ import annotations

import shutil

import pytest

import surgeme.ingest.pipeline as pipeline
from surgeme.disk import IGNORE_FLAG, format_bytes
from surgeme.errors import SurgemeError
from surgeme.ingest.estimate import estimate_ingest
from surgeme.ingest.jigsaws import discover
from surgeme.ingest.settings import IngestSettings
from surgeme.store import open_cache, open_store
from surgeme.store.cache import cache_need
from tests.conftest import surgeme
from tests.synthetic import ingest

TINY_INGEST = IngestSettings(size=(160, 120), flow="dis", workers=1)
"""How the shared tiny store was ingested."""


def _no_space(monkeypatch: pytest.MonkeyPatch, free: int = 4096) -> None:
    monkeypatch.setattr("surgeme.disk.free_bytes", lambda folder: free)


def test_the_ingest_estimate_weighs_the_store_the_run_writes(tiny_tree, tiny_store):
    trials = [t for t in discover(tiny_tree).trials if t.task == "Suturing"]
    estimate = estimate_ingest(trials, TINY_INGEST)
    written = sum(open_store(tiny_store).path(t.name).stat().st_size for t in trials)
    assert estimate.trials == len(trials) and estimate.frames == sum(t.n_kinematics_rows for t in trials)
    assert 0.75 < estimate.bytes / written < 1.33, (estimate.bytes, written)
    assert estimate.seconds > 0 and estimate.sample == trials[0].name


def test_summary_says_what_ingest_will_take(tiny_tree):
    result = surgeme("summary", tiny_tree, "--tasks", "Knot_Tying", "--size", "160x120", "--flow", "dis")
    assert result.returncode == 0, result.stderr
    line = result.stdout.splitlines()[-1]
    assert "ingest at these settings: 6 trial(s)" in line and "of store files" in line and "worker" in line


def test_an_ingest_that_would_not_fit_is_refused_before_any_work(tiny_tree, tmp_path, monkeypatch):
    monkeypatch.setattr(pipeline, "ESTIMATE_FROM_FRAMES", 0)
    _no_space(monkeypatch)
    with pytest.raises(SurgemeError, match=rf"ingesting needs about .* and 4\.0 KiB is free.*{IGNORE_FLAG}"):
        ingest(tiny_tree, tmp_path / "store", flow="dis", tasks=("Knot_Tying",))
    assert not list((tmp_path / "store").rglob("*.mcap"))


def test_the_cache_estimate_and_its_refusal(tiny_store, tmp_path, monkeypatch):
    copy = tmp_path / "store"
    shutil.copytree(tiny_store, copy, ignore=shutil.ignore_patterns(".cache"))
    store = open_store(copy)
    trials = sorted(store.trials.index[store.trials["task"] == "Knot_Tying"])
    need = cache_need(store, trials, ("left",), images=False)
    _no_space(monkeypatch)
    with pytest.raises(SurgemeError, match=rf"{copy / '.cache'}: the decoded cache needs about"):
        open_cache(store, ["Knot_Tying"], progress=False)
    assert not [p for p in (copy / ".cache").glob("*") if not p.name.startswith(".")]
    built = open_cache(store, ["Knot_Tying"], progress=False, ignore_free_space=True)
    assert 0.8 < need / built.nbytes < 1.25, (format_bytes(need), format_bytes(built.nbytes))
