"""Share the cores between pytest-xdist's workers, and start the longest test files first.

`make test` runs the suite on every core, a file per worker at a time (``-n auto --dist loadfile``).
Each worker gets its share of the cores for torch's and OpenMP's threads (set before torch is imported,
so the processes the tests start inherit it), because workers that each use every core slow each other
down. Files are handed out in collection order, so the four-epoch recipe test, more than a quarter of
the suite's time on 2 cores, would otherwise start last and run alone at the end.
"""

from __future__ import annotations

import os

import pytest

_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // _WORKERS)))

LONGEST_FIRST = ("test_recipe.py", "test_demo.py", "test_faults.py", "test_learn.py", "test_objectives.py")
"""The slowest files on 2 cores (``pytest --durations``), slowest first."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        name = item.path.name
        return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)
