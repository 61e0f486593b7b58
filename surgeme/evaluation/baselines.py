"""The raw-kinematics baseline: XGBoost on the 25 kinematics rows a window's encoder would have seen.

Features are the window's 25 rows (frames start, start+2, ..., start+48) x 76 columns, flattened to
1,900 values: no summary, so the baseline is the information the decoder regresses, not a hand-made
feature set. Measured on 2 busy cores, 750 training windows and 10 classes: 6.7 s a fit against 1.9 s for
512-D embeddings, so a task's 36 fits (3 protocols, 2 targets) take about 4 minutes; slow, not too slow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from surgeme import store as store_api
from surgeme.errors import SurgemeError
from surgeme.ingest.jigsaws import N_KINEMATICS
from surgeme.store.embeddings import KINEMATICS
from surgeme.store.windows import DEFAULT_HOP


def window_features(kinematics: np.ndarray, start_frame: int) -> np.ndarray:
    """The flattened (25 x 76) kinematics of the window starting at ``start_frame``."""
    frames = store_api.window_frames(start_frame)
    if start_frame < 0 or frames[-1] >= len(kinematics):
        raise SurgemeError(
            f"window at frame {start_frame} runs past the trial's {len(kinematics)} kinematics rows"
        )
    return np.asarray(kinematics[frames], dtype=np.float32).reshape(-1)


def kinematics_table(
    store_path: Path | str,
    policy: str = "segment",
    tasks: list[str] | None = None,
    hop: int = DEFAULT_HOP,
) -> tuple[pd.DataFrame, np.ndarray]:
    """Rows shaped like an embeddings table (checkpoint ``kinematics``) and their (N, 1900) features."""
    store = store_api.open_store(store_path)
    windows = store_api.make_windows(store, policy=policy, tasks=tasks, hop=hop).reset_index(drop=True)
    features = np.empty((len(windows), store_api.N_FIELDS * N_KINEMATICS), dtype=np.float32)
    starts = windows["start_frame"].to_numpy()
    for trial, index in windows.groupby("trial").indices.items():
        kinematics = store.kinematics(trial)
        for i in index:
            features[i] = window_features(kinematics, int(starts[i]))
    return windows.assign(encoder_tasks="", checkpoint=KINEMATICS), features
