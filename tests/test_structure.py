"""The package's shape: stages import one another in one direction only, and nothing after ingest
imports it. Imports inside functions count as much as those at the top of a module."""

from __future__ import annotations

import ast
from pathlib import Path

import surgeme

PACKAGE = Path(surgeme.__file__).parent
DOWNSTREAM_OF_INGEST = ("store", "learners", "evaluation", "segmentation", "experiment", "export")
"""Stages that read the store, never the JIGSAWS tree: none of them may import ``surgeme.ingest``."""


def _unit(module: str) -> str:
    """``surgeme.evaluation.report`` -> ``evaluation``; a top-level module is a unit of its own."""
    return module.split(".")[1] if module.count(".") else module


def _is_module(name: str) -> bool:
    """Whether ``name`` is a module or package of surgeme (not a name imported from one)."""
    path = PACKAGE.parent / name.replace(".", "/")
    return name.startswith("surgeme.") and (path.with_suffix(".py").is_file() or path.is_dir())


def imports() -> dict[str, set[str]]:
    """Unit -> the other units its modules import (``surgeme.X`` imports only)."""
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        targets = graph.setdefault(_unit(module), set())
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
            targets.update(_unit(name) for name in names if _is_module(name))
        targets.discard(_unit(module))
    return graph


def test_the_stages_import_each_other_without_a_cycle():
    graph = imports()
    state: dict[str, str] = {}

    def visit(unit: str, path: list[str]) -> None:
        state[unit] = "open"
        for other in sorted(graph.get(unit, ())):
            assert state.get(other) != "open", f"import cycle: {' -> '.join([*path, unit, other])}"
            if other not in state:
                visit(other, [*path, unit])
        state[unit] = "done"

    for unit in sorted(graph):
        if unit not in state:
            visit(unit, [])


def test_nothing_downstream_of_ingest_imports_it():
    graph = imports()
    offenders = [unit for unit in DOWNSTREAM_OF_INGEST if "ingest" in graph.get(unit, set())]
    assert offenders == []
