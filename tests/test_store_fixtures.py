"""Session fixtures shared by the store, learner and embedding tests: one tiny synthetic store.

Modules that use them import them; the store is built once per session (later requests find it on disk).
Synthesis and ingest run in a subprocess: ingest forks its workers, which must not inherit this process's
state (OpenCV and torch threads).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

TASKS = ("Suturing", "Knot_Tying")
SURGEONS = ("B", "C", "D")
SIZE = "160x120"

_BUILD = """
import argparse, sys
from surgeme.synth import generate
from surgeme.ingest import command
tree, store = sys.argv[1], sys.argv[2]
generate(tree, tasks=["Suturing", "Knot_Tying"], surgeons=["B", "C", "D"], trials=2, seconds=6,
         size=(160, 120), seed=0, progress=False)
parser = argparse.ArgumentParser()
command.configure(parser)
sys.exit(command.run(parser.parse_args([tree, store, "--size", "160x120", "--flow", "dis"])))
"""


def _build(base: Path) -> tuple[Path, Path]:
    tree, store = base / "tree", base / "store"
    if not (base / "done").exists():
        base.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-c", _BUILD, str(tree), str(store)], check=True, capture_output=True)
        (base / "done").touch()
    return tree, store


@pytest.fixture(scope="session")
def tiny_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic JIGSAWS tree the tiny store was ingested from."""
    return _build(tmp_path_factory.getbasetemp() / "surgeme-tiny")[0]


@pytest.fixture(scope="session")
def tiny_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Suturing and Knot_Tying, surgeons B, C, D, two 6 s trials each, 160x120, DIS flow."""
    return _build(tmp_path_factory.getbasetemp() / "surgeme-tiny")[1]
