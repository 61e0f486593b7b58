"""``surgeme export STORE OUT --format parquet``: per-frame tables, one Parquet file per trial.

``OUT/<task>/<trial>.parquet`` (the store's own layout, e.g. ``OUT/Suturing/Suturing_B001.parquet``),
one row per frame, every file with the same schema (``SCHEMA``)::

    task trial surgeon skill grs_total frame time_s gesture <76 kinematics columns> fold_louo fold_loso

``frame`` is 0-based, ``time_s`` is ``frame / fps``, ``gesture`` the frame's gesture (``""`` outside every
segment), and the kinematics columns are named as the store and ``surgeme.vocabulary`` name them
(``mtml_x`` .. ``psmr_gripper``), float32.

Why a folder of files rather than one file: it is what pandas and pyarrow read as one dataset
(``pd.read_parquet(OUT)`` reads every trial, ``pd.read_parquet(OUT / "Suturing")`` one task, and
``pyarrow.dataset.dataset(OUT)`` filters without reading the rest), while a user who wants one trial opens
just its file, a trial at a time is all the export holds in memory, and every file is complete or absent.
The folders are plain task names rather than Hive partitions (``task=Suturing``): the task is a column of
every file already, and a Hive key of the same name would clash with it. The folder holds nothing else
that pyarrow would try to read (its marker file is hidden).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import surgeme
from surgeme.console import Progress
from surgeme.export.common import Trial, read_trial
from surgeme.files import atomic_path
from surgeme.store import Store
from surgeme.vocabulary import KINEMATICS_COLUMNS

SCHEMA = pa.schema(
    [
        pa.field("task", pa.string()),
        pa.field("trial", pa.string()),
        pa.field("surgeon", pa.string()),
        pa.field("skill", pa.string()),
        pa.field("grs_total", pa.int32()),
        pa.field("frame", pa.int32()),
        pa.field("time_s", pa.float64()),
        pa.field("gesture", pa.string()),
        *(pa.field(column, pa.float32()) for column in KINEMATICS_COLUMNS),
        pa.field("fold_louo", pa.string()),
        pa.field("fold_loso", pa.string()),
    ]
)
COMPRESSION = "zstd"


def trial_path(folder: Path, task: str, trial: str) -> Path:
    return folder / task / f"{trial}.parquet"


def frame_table(trial: Trial) -> pa.Table:
    """One row per frame of ``trial`` (``SCHEMA``)."""
    n, row = trial.n_frames, trial.row
    frames = np.arange(n)

    def repeated(key: str) -> pa.Array:
        return pa.repeat(pa.scalar(str(row[key]), pa.string()), n)

    columns = {
        **{key: repeated(key) for key in ("task", "trial", "surgeon", "skill", "fold_louo", "fold_loso")},
        "grs_total": pa.repeat(pa.scalar(int(row["grs_total"]), pa.int32()), n),
        "frame": pa.array(frames, pa.int32()),
        "time_s": pa.array(frames / trial.fps, pa.float64()),
        "gesture": pa.array(trial.gestures.tolist(), pa.string()),
        **{column: pa.array(trial.kinematics[:, i]) for i, column in enumerate(KINEMATICS_COLUMNS)},
    }
    metadata = {
        "surgeme": json.dumps({"surgeme_version": surgeme.__version__, "fps": trial.fps, **trial.labels()})
    }
    return pa.table([columns[name] for name in SCHEMA.names], schema=SCHEMA.with_metadata(metadata))


def write(store: Store, trials: list[str], folder: Path, shown: Progress) -> int:
    """Write each trial's table under ``folder``; returns the frames written."""
    frames = 0
    for name in trials:
        trial = read_trial(store, name)
        with atomic_path(trial_path(folder, str(trial.row["task"]), name)) as temporary:
            pq.write_table(frame_table(trial), temporary, compression=COMPRESSION)
        frames += trial.n_frames
        shown.update(trial.n_frames)
    return frames
