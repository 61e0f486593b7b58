"""The raw-kinematics baseline: XGBoost on the kinematics rows a window's encoder would have seen.

Two feature sets per window (its 25 rows: frames start, start+2, ..., start+48, 76 columns each):
- ``stats``: per column the mean, std, min, max and net change (last row minus first) over the window:
  380 values. XGBoost fits five times faster than on the raw values, at the same accuracy within noise
  on the synthetic demo set of 3 trials per surgeon (docs/benchmarks.md).
- ``raw``: the 1,900 values flattened, the information the decoder regresses, with no summary.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from surgeme.errors import SurgemeError
from surgeme.store import DEFAULT_HOP, KINEMATICS, N_FIELDS, Store, make_windows, window_frames
from surgeme.vocabulary import N_KINEMATICS

STATISTICS = ("mean", "std", "min", "max", "change")


def window_rows(kinematics: np.ndarray, start_frame: int) -> np.ndarray:
    """The (25, 76) kinematics of the window starting at ``start_frame``."""
    frames = window_frames(start_frame)
    if start_frame < 0 or frames[-1] >= len(kinematics):
        raise SurgemeError(
            f"window at frame {start_frame} runs past the trial's {len(kinematics)} kinematics rows"
        )
    return np.asarray(kinematics[frames], dtype=np.float32)


def window_features(rows: np.ndarray, features: str = "stats") -> np.ndarray:
    """One window's features: ``stats`` (380) or ``raw`` (1,900); see the module docstring."""
    if features == "raw":
        return rows.reshape(-1)
    return np.concatenate([rows.mean(0), rows.std(0), rows.min(0), rows.max(0), rows[-1] - rows[0]])


def kinematics_table(
    store: Store,
    policy: str = "segment",
    tasks: list[str] | None = None,
    hop: int = DEFAULT_HOP,
    features: str = "stats",
) -> tuple[pd.DataFrame, np.ndarray]:
    """Rows shaped like an embeddings table (checkpoint ``kinematics``) and their features."""
    windows = make_windows(store, policy=policy, tasks=tasks, hop=hop).reset_index(drop=True)
    width = N_FIELDS * N_KINEMATICS if features == "raw" else len(STATISTICS) * N_KINEMATICS
    out = np.empty((len(windows), width), dtype=np.float32)
    starts = windows["start_frame"].to_numpy()
    for trial, index in windows.groupby("trial").indices.items():
        kinematics = store.kinematics(trial)
        for i in index:
            out[i] = window_features(window_rows(kinematics, int(starts[i])), features)
    return windows.assign(encoder_tasks="", checkpoint=KINEMATICS), out
