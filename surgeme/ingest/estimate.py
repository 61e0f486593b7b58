"""What an ingest will take, measured before it starts: the store's bytes and the time on this machine.

The first ``SAMPLE_FRAMES`` frames of one trial to ingest are written, with the run's settings, to a
temporary file exactly as a worker would write them (single-threaded OpenCV): the CPU seconds (of every
thread: the video encoder has its own) and bytes per frame of that sample, times the frames to ingest,
spread over the workers' cores, are the estimate. It costs a
few seconds and holds to the content it sampled: a trial with more motion than the sample compresses
less well, so read it as good to a few tens of percent.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cv2

from surgeme.console import duration
from surgeme.disk import format_bytes
from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import Trial
from surgeme.ingest.settings import IngestSettings
from surgeme.ingest.trial import ingest_trial

SAMPLE_FRAMES = 90
"""Three seconds of video: enough for the encoder and flow to settle, short beside any trial."""
ESTIMATE_FROM_FRAMES = 10_000
"""Ingest estimates runs of at least this many frames (about 5 minutes of video); smaller ones take
minutes and a few hundred MiB at most."""
SAMPLES_TRIED = 3
"""Trials tried in turn for a sample when one cannot be read."""


@dataclass(frozen=True)
class IngestEstimate:
    """The store bytes and wall seconds of ingesting ``frames`` frames of ``trials`` trials."""

    trials: int
    frames: int
    bytes: float
    seconds: float
    workers: int
    sample: str
    """The trial whose first frames were timed."""

    def describe(self) -> str:
        return (
            f"{self.trials} trial(s), {self.frames} frames: about {format_bytes(self.bytes)} of store files "
            f"and {duration(self.seconds)} with {self.workers} worker(s) on this machine "
            f"(measured on the first frames of {self.sample})"
        )


def estimate_ingest(
    trials: list[Trial], settings: IngestSettings, folds: dict[str, tuple[str, str]] | None = None
) -> IngestEstimate | None:
    """Time and weigh a sample of the first of ``trials`` that can be read (of the first few); None when
    there is nothing to ingest or none of them reads (ingest then reports each such trial's fault)."""
    frames = sum(t.n_kinematics_rows for t in trials)
    workers = max(1, min(settings.workers, len(trials), os.cpu_count() or 1))
    for sample in trials[:SAMPLES_TRIED]:
        try:
            seconds, size, n_frames = _sample(sample, settings, (folds or {}).get(sample.name, ("", "")))
        except SurgemeError:
            continue
        return IngestEstimate(
            trials=len(trials),
            frames=frames,
            bytes=size / n_frames * frames,
            seconds=seconds / n_frames * frames / workers,
            workers=workers,
            sample=sample.name,
        )
    return None


def _sample(trial: Trial, settings: IngestSettings, folds: tuple[str, str]) -> tuple[float, int, int]:
    """(CPU seconds, bytes, frames) of writing the first ``SAMPLE_FRAMES`` frames of ``trial``."""
    with tempfile.TemporaryDirectory(prefix="surgeme-estimate-") as folder:
        path = Path(folder) / f"{trial.name}.mcap"
        threads = cv2.getNumThreads()
        cv2.setNumThreads(1)  # as in a worker
        try:
            started = time.process_time()
            info = ingest_trial(trial, path, settings, folds, limit=SAMPLE_FRAMES)
            seconds = time.process_time() - started
        finally:
            cv2.setNumThreads(threads)
        return seconds, path.stat().st_size, info.n_frames
