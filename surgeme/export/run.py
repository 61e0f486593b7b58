"""``export``: a store's trials in another tool's format (``surgeme.export.parquet``, ``hdf5``, ``lerobot``).

Every check that can fail (the store, the tasks, the cameras, OUT) is made before anything is written.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from surgeme import console
from surgeme.export import common
from surgeme.export.settings import ExportSettings
from surgeme.store import open_store

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExportReport:
    """What an export wrote."""

    format: str
    out: Path
    trials: int
    frames: int
    seconds: float

    def summary(self) -> str:
        return (
            f"export: {self.trials} trial{'s' * (self.trials != 1)}, {self.frames} frames as {self.format} "
            f"-> {self.out} "
            f"({console.duration(self.seconds)})"
        )


def export(
    store_path: Path | str, out: Path | str, settings: ExportSettings | None = None, *, progress: bool = True
) -> ExportReport:
    """Export the store's trials of ``settings.tasks`` to ``out`` in ``settings.format``."""
    settings = settings or ExportSettings()
    settings.check()
    started = time.perf_counter()
    out = Path(out)
    store = open_store(store_path)
    cameras = settings.cameras if settings.format in ("hdf5", "lerobot") else ()
    trials = common.select_trials(store, settings.tasks, cameras)
    total = int(store.trials.loc[trials, "n_frames"].sum())
    description = {
        "format": settings.format,
        "store": str(Path(store_path).resolve()),
        "tasks": sorted(set(store.trials.loc[trials, "task"])),
        "cameras": list(cameras),
        "trials": len(trials),
        "frames": total,
    }
    if settings.format == "hdf5":
        common.check_file(out)
        common.remove_leftovers(out)
    else:
        common.check_folder(out)
    with console.progress(total, "export", "frames", enabled=progress) as shown:
        if settings.format == "hdf5":
            from surgeme.export import hdf5

            frames = hdf5.write(store, trials, out, settings, shown)
        else:
            with common.folder_output(out, description) as folder:
                if settings.format == "parquet":
                    from surgeme.export import parquet

                    frames = parquet.write(store, trials, folder, shown)
                else:
                    from surgeme.export import lerobot

                    frames = lerobot.write(store, trials, folder, settings, shown)
    return ExportReport(settings.format, out, len(trials), frames, time.perf_counter() - started)
