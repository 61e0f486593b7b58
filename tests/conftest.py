"""The suite's shared fixtures, and how ``make test`` shares the cores.

Shared data: the tiny synthetic store (and its tree, a two-camera store, and one tiny train -> embed ->
segment run on it) is built once per test run, whichever pytest-xdist worker asks first, under a file
lock in the folder every worker of the run shares (the pattern pytest-xdist documents); the other
workers wait for it and then read it. Tests only read these folders; a test that changes a store copies
it first (``copy_store``).

Cores: ``make test`` runs the suite on every core, a file per worker at a time (``-n auto --dist
loadfile``). Each worker gets its share of the cores for torch's and OpenMP's threads (set before torch
is imported, so the processes the tests start inherit it), because workers that each use every core slow
each other down. The longest files start first, so that none runs alone at the end: pytest-xdist hands
out files in collection order only with ``--no-loadscope-reorder`` (otherwise the files with the most
tests go first, and a one-test file such as the demo's ran last, alone, for 50 s).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from filelock import FileLock

from surgeme.files import is_temporary

_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // _WORKERS)))

LONGEST_FIRST = (
    "test_faults.py",
    "test_learn.py",
    "test_robustness.py",
    "test_demo.py",
    "test_objectives.py",
    "test_ingest.py",
    "test_synth.py",
    "test_report_page.py",
    "test_evaluation_run.py",
)
"""The slowest files on 2 cores, slowest first (200, 130, 73, 50, 40, 34, 28, 26 and 24 s of a 6-minute
run on an AMD EPYC)."""

ROOT = Path(__file__).parent.parent

TASKS = ("Suturing", "Knot_Tying")
SURGEONS = ("B", "C", "D")

TINY_MODEL = {"stages": 2, "layers": 4, "channels": 8, "epochs": 2, "batch_size": 2, "jobs": 1}
"""A temporal model small enough that segmenting the tiny store takes seconds."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        name = item.path.name
        return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)


def shared_folder(factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]) -> Path:
    """``name``, built by ``build(folder)`` once per test run and then only read.

    Under pytest-xdist every worker's base folder sits in one folder of the run: the first worker to ask
    builds there while holding a lock, the others wait and find it done. Outside xdist the base folder is
    the run's own.
    """
    base = factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    folder = root / name
    with FileLock(f"{folder}.lock"):
        if not (folder / ".done").exists():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            build(folder)
            (folder / ".done").touch()
    return folder


SURGEME = [sys.executable, "-m", "surgeme.cli"]


def surgeme(*argv: str | Path, **kwargs) -> subprocess.CompletedProcess:
    """The command line in a process of its own, as a user runs it."""
    return subprocess.run(
        [*SURGEME, *map(str, argv)], capture_output=True, text=True, cwd=ROOT, timeout=600, **kwargs
    )


def start(*argv: str | Path) -> subprocess.Popen:
    """The command line started in a process of its own, not waited for."""
    return subprocess.Popen(
        [*SURGEME, *map(str, argv)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )


def error_line(result: subprocess.CompletedProcess) -> str:
    """The one error line of a failed command (no traceback)."""
    lines = result.stderr.strip().splitlines()
    assert "Traceback" not in result.stderr, result.stderr
    errors = [line for line in lines if ": error: " in line]
    assert len(errors) == 1, result.stderr
    return errors[0]


def no_temporaries(folder: Path) -> bool:
    """Whether no temporary file or folder of a writer is left anywhere under ``folder``."""
    return not [p for p in folder.rglob("*") if is_temporary(p)]


def copy_store(store: Path, to: Path) -> Path:
    """A private copy of a shared store, for a test that changes it (without its cache and lock)."""
    shutil.copytree(store, to, ignore=shutil.ignore_patterns(".cache", ".surgeme.lock*"))
    return to


_BUILD = """
import sys
from tests.synthetic import ingest, make_tree
tree, store, tasks, surgeons, trials, cameras = sys.argv[1:]
make_tree(tree, tasks=tasks.split(","), surgeons=surgeons.split(","), trials=int(trials), seconds=6,
          size=(160, 120), seed=0)
report = ingest(tree, store, flow="dis", cameras=("left", "right") if cameras == "both" else ("left",),
                workers=2)
sys.exit(report.exit_status)
"""


def _synthetic_store(tasks: tuple[str, ...], surgeons: tuple[str, ...], trials: int, cameras: str):
    """A builder of ``tree/`` and ``store/``. Synthesis and ingest run in a subprocess: ingest forks its
    workers, which must not inherit this process's state (OpenCV and torch threads)."""

    def build(folder: Path) -> None:
        command = [sys.executable, "-c", _BUILD, str(folder / "tree"), str(folder / "store")]
        command += [",".join(tasks), ",".join(surgeons), str(trials), cameras]
        subprocess.run(command, check=True, capture_output=True, cwd=ROOT)

    return build


def _tiny(factory: pytest.TempPathFactory) -> Path:
    return shared_folder(factory, "surgeme-tiny", _synthetic_store(TASKS, SURGEONS, 2, "left"))


@pytest.fixture(scope="session")
def tiny_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic JIGSAWS tree the tiny store was ingested from."""
    return _tiny(tmp_path_factory) / "tree"


@pytest.fixture(scope="session")
def tiny_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Suturing and Knot_Tying, surgeons B, C, D, two 6 s trials each, 160x120, DIS flow, left camera."""
    return _tiny(tmp_path_factory) / "store"


@pytest.fixture(scope="session")
def stereo_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 6 s Needle_Passing trial of surgeon E with both cameras, 160x120, DIS flow."""
    build = _synthetic_store(("Needle_Passing",), ("E",), 1, "both")
    return shared_folder(tmp_path_factory, "surgeme-stereo", build) / "store"


def _segmentation(store: Path) -> Callable[[Path], None]:
    """A builder of a tiny run on the store's Suturing trials (``run/``), its sliding-window table at hop 5
    (``sliding.parquet``), and a tiny ``segment`` output of it (``segmented/``)."""

    def build(folder: Path) -> None:
        from surgeme.learners.embed import embed
        from surgeme.learners.settings import EmbedSettings, TrainSettings
        from surgeme.learners.train import train
        from surgeme.segmentation.run import segment
        from surgeme.segmentation.settings import SegmentSettings

        run, table = folder / "run", folder / "sliding.parquet"
        settings = TrainSettings(
            tasks=("Suturing",), size=(32, 24), epochs=1, batch_size=8, embedding_dim=8, policy="sliding"
        )
        train(store, run, dataclasses.replace(settings, hop=5), progress=False)
        embed(run, store, table, EmbedSettings(policy="sliding", hop=5, tasks=("Suturing",)), progress=False)
        segment(store, table, folder / "segmented", SegmentSettings(**TINY_MODEL), progress=False)

    return build


@pytest.fixture(scope="session")
def segmentation_folder(tiny_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shared_folder(tmp_path_factory, "surgeme-segmentation", _segmentation(tiny_store))


@pytest.fixture(scope="session")
def segment_run(segmentation_folder: Path) -> Path:
    """A tiny run (32x24, 1 epoch, embedding 8) on the tiny store's Suturing trials."""
    return segmentation_folder / "run"


@pytest.fixture(scope="session")
def sliding_table(segmentation_folder: Path) -> Path:
    """The run's sliding-window embeddings of the tiny store's Suturing trials, hop 5."""
    return segmentation_folder / "sliding.parquet"


@pytest.fixture(scope="session")
def segmented(segmentation_folder: Path) -> tuple[Path, dict]:
    """(the output folder, what its machine-readable results hold) of every feature set, protocol and
    model of ``segment`` with ``TINY_MODEL``."""
    out = segmentation_folder / "segmented"
    return out, json.loads((out / "results.json").read_text())
