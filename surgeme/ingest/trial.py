"""One JIGSAWS trial -> one MCAP file of the store (see docs/store.md), and whether a file is up to date.

Frame i of the video and row i of the kinematics are the same instant: the file holds the common
length ``n_frames = min(video frames, kinematics rows)``, every topic logged at ``frame / fps``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

import surgeme
from surgeme.errors import SurgemeError
from surgeme.ingest.flow import make_flow
from surgeme.ingest.jigsaws import Segment, Trial, read_kinematics
from surgeme.ingest.settings import IngestSettings
from surgeme.ingest.topics import write_calibration, write_gestures, write_kinematics, write_video
from surgeme.ingest.video import VideoError, VideoReader
from surgeme.store.format import TRANSCRIPTION_ATTACHMENT, TRIAL_METADATA, TrialInfo
from surgeme.store.inspect import check_file
from surgeme.store.mcap_reader import read_trial_info
from surgeme.store.mcap_writer import GroupedMcapWriter
from surgeme.vocabulary import GRS_ELEMENTS, UNLABELLED


def trial_path(store: Path, task: str, name: str) -> Path:
    """Where a trial's file lives in the store: ``<store>/<Task>/<Task>_<U><NNN>.mcap``."""
    return store / task / f"{name}.mcap"


def source_files(trial: Trial, cameras: tuple[str, ...]) -> dict[str, Path]:
    """role -> source path of everything a trial file is made from."""
    files = {"kinematics": trial.kinematics, "transcription": trial.transcription}
    for camera in cameras:
        if camera not in trial.videos:
            raise VideoError(f"{trial.name}: no {camera} camera video")
        files[f"video_{camera}"] = trial.videos[camera]
    return files


def sha256(path: Path) -> str:
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def describe_sources(
    files: dict[str, Path], known: dict[str, dict[str, Any]] | None = None
) -> dict[str, Any]:
    """role -> file name, size, mtime and sha256; a hash in ``known`` is reused when size and mtime match."""
    described = {}
    for role, path in files.items():
        stat = path.stat()
        entry = {"file": path.name, "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}
        previous = (known or {}).get(role, {})
        same = all(previous.get(k) == entry[k] for k in entry) and "sha256" in previous
        entry["sha256"] = previous["sha256"] if same else sha256(path)
        described[role] = entry
    return described


def labels(trial: Trial, folds: tuple[str, str]) -> dict[str, Any]:
    """The trial's labels that come from outside its own files (meta file, Experimental_setup)."""
    return {
        "skill": trial.meta.skill,
        "grs_total": trial.meta.grs_total,
        "grs_scores": list(trial.meta.grs_scores),
        "fold_louo": folds[0],
        "fold_loso": folds[1],
    }


def file_settings(settings: IngestSettings) -> dict[str, Any]:
    """What shapes the file, as its metadata records it (JSON-normalised, so that it compares equal)."""
    algorithm = make_flow(settings.flow, settings.dis_preset)
    return json.loads(json.dumps(settings.file_settings(algorithm.params)))


def stale_reason(
    path: Path, trial: Trial, settings: IngestSettings, folds: tuple[str, str], verify: bool = False
) -> str | None:
    """Why ``path`` must be (re)written from ``trial``, or None when it is complete, intact and made from
    these very sources, labels and settings. ``verify`` checks every chunk's CRC, not only the summary's."""
    if not path.is_file():
        return "new"
    try:
        check_file(path, full=verify)
        info = read_trial_info(path)
    except (SurgemeError, ValueError, OSError) as error:
        return f"damaged ({' '.join(str(error).split())})"
    if info.settings != file_settings(settings):
        return "settings changed"
    if any(getattr(info, key) != value for key, value in labels(trial, folds).items()):
        return "labels changed"
    try:
        files = source_files(trial, settings.cameras)
    except VideoError as error:
        return str(error)
    if set(files) != set(info.sources):
        return "cameras changed"
    current = describe_sources(files, info.sources)
    if any(current[r]["sha256"] != info.sources[r]["sha256"] for r in files):
        return "sources changed"
    return None


def clip_segments(
    segments: tuple[Segment, ...], n_frames: int
) -> tuple[list[Segment], list[Segment], list[Segment]]:
    """(kept and clipped to the last frame, those whose end was cut, those dropped entirely)."""
    kept, clipped, dropped = [], [], []
    for segment in segments:
        if segment.start >= n_frames:
            dropped.append(segment)
        elif segment.end >= n_frames:
            clipped.append(segment)
            kept.append(Segment(segment.gesture, segment.start, n_frames - 1))
        else:
            kept.append(segment)
    return kept, clipped, dropped


def runs(segments: list[Segment], n_frames: int) -> list[Segment]:
    """Segments plus the unlabelled stretches between them, covering frames 0..n_frames-1 in order."""
    covered: list[Segment] = []
    cursor = 0
    for segment in segments:
        if segment.start > cursor:
            covered.append(Segment(UNLABELLED, cursor, segment.start - 1))
        covered.append(segment)
        cursor = segment.end + 1
    if cursor < n_frames:
        covered.append(Segment(UNLABELLED, cursor, n_frames - 1))
    return covered


def kinematics_stats(rows: np.ndarray) -> dict[str, list[float]]:
    """Per column: mean, std (ddof 0), min and max of the stored rows."""
    return {
        "mean": rows.mean(0).tolist(),
        "std": rows.std(0).tolist(),
        "min": rows.min(0).tolist(),
        "max": rows.max(0).tolist(),
    }


def ingest_trial(
    trial: Trial,
    path: Path,
    settings: IngestSettings,
    folds: tuple[str, str],
    progress: Callable[[int], None] | None = None,
    limit: int | None = None,
) -> TrialInfo:
    """Write ``trial`` to ``path`` (atomically) and return what its metadata says; ``limit``: only its
    first ``limit`` frames (what an estimate of the whole run times).

    Raises ``SurgemeError`` subclasses (``VideoError``, ``JigsawsFormatError``) for bad input; nothing
    appears at ``path`` unless the whole file was written, and a file already there is replaced only by
    a complete new one. ``progress(n)`` is called with frames done.
    """
    kinematics = read_kinematics(trial.kinematics)
    transcription = trial.transcription.read_bytes()
    files = source_files(trial, settings.cameras)
    sources = describe_sources(files)
    algorithm = make_flow(settings.flow, settings.dis_preset)
    path.parent.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        readers = {c: stack.enter_context(VideoReader(files[f"video_{c}"])) for c in settings.cameras}
        first = readers[settings.cameras[0]]
        fps = first.fps
        n_frames = min(len(kinematics), *(r.header_frames for r in readers.values()))
        if limit is not None:
            n_frames = min(n_frames, limit)
        kept, clipped, dropped = clip_segments(trial.segments, n_frames)
        out = stack.enter_context(GroupedMcapWriter(path))
        video = write_video(out, readers, algorithm, settings, fps, n_frames, progress)
        # A limited run reads no further than its frames: checking the video's length decodes it all.
        video_frames = {c: r.decoded if limit else r.finish() for c, r in readers.items()}
        write_calibration(out, settings.cameras, video.video_size, fps, n_frames)
        write_kinematics(out, kinematics[:n_frames], fps, settings.cameras, trial.task)
        write_gestures(out, runs(kept, n_frames), fps)
        info = TrialInfo(
            task=trial.task,
            trial=trial.name,
            surgeon=trial.surgeon,
            trial_number=trial.number,
            grs_elements=list(GRS_ELEMENTS),
            **labels(trial, folds),
            fps=fps,
            n_frames=n_frames,
            n_video_frames=min(video_frames.values()),
            video_frames=video_frames,
            n_kinematics_rows=len(kinematics),
            width=settings.size[0],
            height=settings.size[1],
            source_width=first.source_size[0],
            source_height=first.source_size[1],
            video_width=video.video_size[0],
            video_height=video.video_size[1],
            video_format=settings.video_format,
            cameras=list(settings.cameras),
            flow_algorithm=algorithm.name,
            flow_params=algorithm.params,
            flow_preview={
                "every": settings.preview_every,
                "step": settings.preview_step,
                "percentile": settings.preview_percentile,
                "full_scale_px": video.full_scale_px,
            },
            flow_speed_percentiles=video.speed_percentiles,
            kinematics_stats=kinematics_stats(kinematics[:n_frames]),
            segments=[[s.gesture, s.start, s.end] for s in kept],
            dropped_segments=[[s.gesture, s.start, s.end] for s in dropped],
            clipped_segments=[[s.gesture, s.start, s.end] for s in clipped],
            sources=sources,
            settings=file_settings(settings),
            surgeme_version=surgeme.__version__,
        )
        out.add_metadata(TRIAL_METADATA, info.to_metadata())
        out.add_attachment(TRANSCRIPTION_ATTACHMENT, "text/plain", transcription)
    return info
