"""``index.parquet`` (one row per trial) and ``segments.parquet`` (one row per gesture segment).

Both are rebuilt from the ``trial`` metadata of every complete MCAP file in the store, so they always
describe exactly the files that exist, whichever runs wrote them. Later stages read only these two
tables and the MCAP files; the column names below are part of the store's format.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from surgeme.files import atomic_path
from surgeme.store.mcap_reader import TrialInfo, read_trial_info
from surgeme.store.schemas import INDEX_FILE, SEGMENTS_FILE

INDEX_SCHEMA = pa.schema(
    [
        ("task", pa.string()),
        ("trial", pa.string()),
        ("surgeon", pa.string()),
        ("trial_number", pa.int32()),
        ("skill", pa.string()),
        ("grs_total", pa.int32()),
        ("grs_scores", pa.list_(pa.int32())),
        ("n_frames", pa.int32()),
        ("n_video_frames", pa.int32()),
        ("n_kinematics_rows", pa.int32()),
        ("fps", pa.float64()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("cameras", pa.list_(pa.string())),
        ("file", pa.string()),
        ("flow_algorithm", pa.string()),
        ("flow_params", pa.string()),
        ("fold_louo", pa.string()),
        ("fold_loso", pa.string()),
    ]
)
SEGMENTS_SCHEMA = pa.schema(
    [
        ("task", pa.string()),
        ("trial", pa.string()),
        ("surgeon", pa.string()),
        ("skill", pa.string()),
        ("gesture", pa.string()),
        ("start_frame", pa.int32()),
        ("end_frame", pa.int32()),
        ("n_frames", pa.int32()),
    ]
)


def store_files(store: Path) -> list[Path]:
    """Every complete trial file of the store (temporary files end in ``.tmp`` and are not listed)."""
    return sorted(store.glob("*/*.mcap"))


def build_tables(store: Path) -> tuple[pa.Table, pa.Table, list[str]]:
    """(index, segments, problems): one line per file that could not be read."""
    infos: list[tuple[str, TrialInfo]] = []
    problems = []
    for path in store_files(store):
        try:
            infos.append((path.relative_to(store).as_posix(), read_trial_info(path)))
        except Exception as error:  # a damaged file must not stop the index of the others
            problems.append(f"{path}: cannot read trial metadata: {error}")
    infos.sort(key=lambda item: (item[1].task, item[1].trial))
    index = [
        {
            "task": info.task,
            "trial": info.trial,
            "surgeon": info.surgeon,
            "trial_number": info.trial_number,
            "skill": info.skill,
            "grs_total": info.grs_total,
            "grs_scores": info.grs_scores,
            "n_frames": info.n_frames,
            "n_video_frames": info.n_video_frames,
            "n_kinematics_rows": info.n_kinematics_rows,
            "fps": info.fps,
            "width": info.width,
            "height": info.height,
            "cameras": info.cameras,
            "file": file,
            "flow_algorithm": info.flow_algorithm,
            "flow_params": json.dumps(info.flow_params, sort_keys=True),
            "fold_louo": info.fold_louo,
            "fold_loso": info.fold_loso,
        }
        for file, info in infos
    ]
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
        for _, info in infos
        for gesture, start, end in info.segments
    ]
    return (
        pa.Table.from_pylist(index, schema=INDEX_SCHEMA),
        pa.Table.from_pylist(segments, schema=SEGMENTS_SCHEMA),
        problems,
    )


def write_tables(store: Path) -> tuple[int, int, list[str]]:
    """Rebuild both tables; returns (trials, segments, problems)."""
    index, segments, problems = build_tables(store)
    for table, name in ((index, INDEX_FILE), (segments, SEGMENTS_FILE)):
        with atomic_path(store / name, durable=True) as temporary:
            pq.write_table(table, temporary)
    return index.num_rows, segments.num_rows, problems
