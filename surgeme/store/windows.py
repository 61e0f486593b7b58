"""Windows: (trial, start frame) pairs covering 50 frames sampled every other frame (25 flow fields).

The window definition (sizes, policies, columns) is part of the store's format (``surgeme.store.format``).
A window starting at frame ``s`` reads the flow fields ``s, s+2, ..., s+48`` (field i is the flow from
frame i to i+1) and the kinematics rows of those same frames. The last flow field of a trial is frame
``n_frames - 2``, so a window fits when ``s + 48 <= n_frames - 2``, i.e. ``s <= n_frames - WINDOW_FRAMES``.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pandas as pd

from surgeme.errors import SurgemeError
from surgeme.store.format import CENTRE, COLUMNS, DEFAULT_HOP, OFFSETS, POLICIES, WINDOW_FRAMES
from surgeme.store.store import Store
from surgeme.vocabulary import UNLABELLED


def window_frames(start_frame: int) -> np.ndarray:
    """The frame indices of a window's 25 flow fields and kinematics rows."""
    return start_frame + OFFSETS


def make_windows(
    store: Store, policy: str = "segment", tasks: Iterable[str] | None = None, hop: int = DEFAULT_HOP
) -> pd.DataFrame:
    """The windows of the store's trials of ``tasks`` (all tasks when None), in trial then frame order.

    ``segment``: the first 50 frames of every gesture segment at least 50 frames long (the paper's).
    ``sliding``: a window every ``hop`` frames, labelled by the gesture of its centre field's frame, or
    ``""`` where that frame lies in no segment.
    """
    if policy not in POLICIES:
        raise SurgemeError(f"window policy must be one of {', '.join(POLICIES)}, not {policy!r}")
    if hop < 1:
        raise SurgemeError(f"--hop must be at least 1, not {hop}")
    trials = store.trials[store.trials["task"].isin(store.select_tasks(tasks))].sort_values("trial")
    segments = store.segments[store.segments["trial"].isin(trials["trial"])]
    by_trial = dict(list(segments.groupby("trial")))
    parts = []
    for trial, row in trials.iterrows():
        last_start = int(row["n_frames"]) - WINDOW_FRAMES
        trial_segments = by_trial.get(trial, segments.iloc[:0]).sort_values("start_frame")
        if policy == "segment":
            long = trial_segments[trial_segments["n_frames"] >= WINDOW_FRAMES]
            long = long[long["start_frame"] <= last_start]
            starts, gestures = long["start_frame"].to_numpy(), long["gesture"].to_numpy()
        else:
            starts = np.arange(0, last_start + 1, hop)
            gestures = frame_labels(starts + CENTRE, trial_segments)
        parts.append(
            pd.DataFrame(
                {
                    "task": row["task"],
                    "trial": trial,
                    "surgeon": row["surgeon"],
                    "skill": row["skill"],
                    "gesture": pd.Series(gestures, dtype=object),
                    "start_frame": starts.astype(np.int64),
                    "fold_louo": row["fold_louo"],
                    "fold_loso": row["fold_loso"],
                }
            )
        )
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in COLUMNS})
    return pd.concat(parts, ignore_index=True)[list(COLUMNS)]


def frame_labels(frames: np.ndarray, segments: pd.DataFrame) -> np.ndarray:
    """The gesture of each of ``frames`` from a trial's rows of ``segments.parquet`` (0-based inclusive
    ends), ``""`` where a frame lies in no segment."""
    labels = np.full(len(frames), UNLABELLED, dtype=object)
    for segment in segments.itertuples():
        labels[(frames >= segment.start_frame) & (frames <= segment.end_frame)] = segment.gesture
    return labels


def with_future(store: Store, windows: pd.DataFrame, shift: int) -> pd.DataFrame:
    """The windows whose frames ``shift`` later are still in the trial (for learners that predict them)."""
    if shift <= 0:
        return windows
    last_frame = windows["trial"].map(store.trials["n_frames"]).to_numpy() - 1
    keep = windows["start_frame"].to_numpy() + shift + OFFSETS[-1] <= last_frame
    return windows[keep].reset_index(drop=True)
