"""Atomic writes: a reader never sees half a report (temporary file in the same folder, then rename)."""

from __future__ import annotations

import os
from pathlib import Path


def write_atomic(path: Path | str, data: bytes | str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp")
    if isinstance(data, str):
        temporary.write_text(data, encoding="utf-8")
    else:
        temporary.write_bytes(data)
    os.replace(temporary, path)
    return path
