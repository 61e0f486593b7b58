"""The store's tables and self-description, rebuilt from its files at the end of every ingest.

``index.parquet`` (one row per trial), ``segments.parquet`` (one row per gesture segment),
``stats.parquet`` (kinematics statistics per trial and per task, which the learner's standardiser reads
instead of recomputing) and ``info.json`` (format version, topics and schemas, flow and video settings,
the window definition, counts). All come from the ``trial`` metadata and summaries of the complete MCAP
files, so they always describe exactly the files that exist, whichever runs wrote them.
"""

from __future__ import annotations

import datetime as dt
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import surgeme
from surgeme.files import atomic_path, write_atomic
from surgeme.store.format import (
    INDEX_FILE,
    INDEX_SCHEMA,
    INFO_FILE,
    SEGMENTS_FILE,
    SEGMENTS_SCHEMA,
    STATS_FILE,
    STATS_SCHEMA,
    StoreCounts,
    StoreInfo,
    TrialInfo,
)
from surgeme.store.mcap_reader import read_trial_summary
from surgeme.store.stats import pooled
from surgeme.store.store import store_files
from surgeme.vocabulary import KINEMATICS_COLUMNS


def _index_row(file: str, info: TrialInfo) -> dict[str, Any]:
    row = {name: getattr(info, name) for name in INDEX_SCHEMA.names if hasattr(info, name)}
    row["file"] = file
    row["flow_params"] = json.dumps(info.flow_params, sort_keys=True)
    return row


def _stats_rows(task: str, trial: str, counts: np.ndarray, stats: dict[str, np.ndarray]) -> list[dict]:
    return [
        {
            "task": task,
            "trial": trial,
            "column": column,
            "count": int(counts[i]),
            **{key: float(stats[key][i]) for key in ("mean", "std", "min", "max")},
        }
        for i, column in enumerate(KINEMATICS_COLUMNS)
    ]


def build_tables(store: Path) -> tuple[dict[str, pa.Table], StoreInfo, list[str]]:
    """({file name: table}, info.json's record, problems): one problem line per unreadable file."""
    infos: list[tuple[str, TrialInfo, dict[str, str]]] = []
    problems = []
    for path in store_files(store):
        try:
            info, topics = read_trial_summary(path)
        except Exception as error:  # a damaged file must not stop the index of the others
            problems.append(f"{path}: cannot read its trial metadata ({' '.join(str(error).split())})")
            continue
        infos.append((path.relative_to(store).as_posix(), info, topics))
    infos.sort(key=lambda item: (item[1].task, item[1].trial))
    index = [_index_row(file, info) for file, info, _ in infos]
    segments = [
        {
            "task": info.task,
            "trial": info.trial,
            "surgeon": info.surgeon,
            "skill": info.skill,
            "gesture": gesture,
            "start_frame": start,
            "end_frame": end,
            "n_frames": end - start + 1,
        }
        for _, info, _ in infos
        for gesture, start, end in info.segments
    ]
    stats, by_task = [], {}
    for _, info, _ in infos:
        part = {key: np.asarray(values) for key, values in info.kinematics_stats.items()}
        by_task.setdefault(info.task, []).append((info.n_frames, part))
        stats += _stats_rows(info.task, info.trial, np.full(len(KINEMATICS_COLUMNS), info.n_frames), part)
    for task, parts in sorted(by_task.items()):
        total = np.full(len(KINEMATICS_COLUMNS), sum(n for n, _ in parts))
        stats += _stats_rows(task, "", total, pooled(parts))
    tables = {
        INDEX_FILE: pa.Table.from_pylist(index, schema=INDEX_SCHEMA),
        SEGMENTS_FILE: pa.Table.from_pylist(segments, schema=SEGMENTS_SCHEMA),
        STATS_FILE: pa.Table.from_pylist(stats, schema=STATS_SCHEMA),
    }
    return tables, describe(infos), problems


def describe(infos: list[tuple[str, TrialInfo, dict[str, str]]]) -> StoreInfo:
    """``info.json``'s record: what the store is, for people and for readers that must refuse another
    format (its format, flow quantisation, window and file names are this surgeme's own)."""
    topics: dict[str, str] = {}
    for _, _, found in infos:
        topics.update(found)
    settings = Counter(json.dumps(info.settings, sort_keys=True) for _, info, _ in infos)
    tasks = Counter(info.task for _, info, _ in infos)
    return StoreInfo(
        surgeme_version=surgeme.__version__,
        written=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        tasks=dict(sorted(tasks.items())),
        fps=tuple(sorted({info.fps for _, info, _ in infos})),
        counts=StoreCounts(
            trials=len(infos),
            frames=sum(info.n_frames for _, info, _ in infos),
            segments=sum(len(info.segments) for _, info, _ in infos),
        ),
        topics=dict(sorted(topics.items())),
        settings=tuple({"trials": n, **json.loads(text)} for text, n in settings.most_common()),
    )


def write_tables(store: Path) -> tuple[int, int, list[str]]:
    """Rebuild every table and info.json; returns (trials, segments, problems)."""
    tables, info, problems = build_tables(store)
    for name, table in tables.items():
        with atomic_path(store / name, durable=True) as temporary:
            pq.write_table(table, temporary)
    write_atomic(store / INFO_FILE, json.dumps(info.to_dict(), indent=1) + "\n", durable=True)
    return tables[INDEX_FILE].num_rows, tables[SEGMENTS_FILE].num_rows, problems
