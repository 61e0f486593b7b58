"""What every bench shares: the machine it ran on, targets as data, the table, the JSON and the exit status.

A bench measures the simple way and surgeme's way in one run, prints a table with the ratios, checks
each ``Target`` and exits non-zero when one is missed, writing everything to ``bench/results/<name>.json``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
sys.path.insert(0, str(ROOT))

from surgeme.files import write_atomic  # noqa: E402  (after the repository is on the path)


@dataclass(frozen=True)
class Target:
    """``measured`` must be at least (``at_least``) or at most (``at_most``) ``bound``."""

    name: str
    measured: float
    bound: float
    at_least: bool = True
    unit: str = ""

    @property
    def passed(self) -> bool:
        return self.measured >= self.bound if self.at_least else self.measured <= self.bound

    def line(self) -> str:
        relation = ">=" if self.at_least else "<="
        unit = f" {self.unit}" if self.unit else ""
        verdict = "PASS" if self.passed else "FAIL"
        return f"{verdict}  {self.name}: {self.measured:.3g}{unit} (target {relation} {self.bound:g}{unit})"


def machine() -> dict:
    """The CPU, its bf16 units, the cores and the load: what a reader needs to compare numbers."""
    flags, model, mhz = set(), platform.processor(), None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key == "flags" and not flags:
                flags = set(value.split())
            elif key == "model name":
                model = value.strip()
            elif key == "cpu MHz" and mhz is None:
                mhz = float(value)
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "mhz": mhz,
        "avx512f": "avx512f" in flags,
        "avx512_bf16": "avx512_bf16" in flags,
        "amx_bf16": "amx_bf16" in flags,
        "load_average": os.getloadavg(),
        "python": platform.python_version(),
    }


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table; floats with three significant digits."""

    def cell(value) -> str:
        if isinstance(value, float):
            return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.0f}"
        return "" if value is None else str(value)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def finish(name: str, text: str, targets: list[Target], data: dict, started: float) -> int:
    """Print the table and the targets, write ``bench/results/<name>.json``; 1 when a target is missed,
    or when there is none (a bench that checked nothing has not passed)."""
    print(text)
    print()
    for target in targets:
        print(target.line())
    result = {
        "bench": name,
        "machine": machine(),
        "seconds": round(time.perf_counter() - started, 1),
        "targets": [asdict(t) | {"passed": t.passed} for t in targets],
        **data,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = write_atomic(RESULTS / f"{name}.json", json.dumps(result, indent=1, default=str) + "\n")
    print(f"\n{name}: {sum(t.passed for t in targets)} of {len(targets)} targets met; {path}")
    return 0 if targets and all(t.passed for t in targets) else 1
