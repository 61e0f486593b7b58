"""Per-trial feature sequences for the temporal models, from an embeddings table and its store, or (for
the kinematics alone) from the store.

Time base: the temporal models step once per sliding window of the table, every ``hop`` frames. A
window starting at frame s stands for its centre frame ``s + CENTRE`` (s + 24), so step k of a trial is
frame ``24 + k * hop``; its features are the window's embedding, the kinematics row of that frame, or
both side by side, and its label is that frame's gesture. MS-TCN itself runs below the frame rate on
some data sets (50Salads at 15 fps); at hop 5 the models see 6 steps a second, several per gesture.

Back to frames: the offline model's class probabilities are interpolated linearly between neighbouring
centres; the causal model's are held from the last centre at or before a frame (interpolating would read
the next centre, which a causal model has not seen). Frames before the first centre take the first step,
frames after the last centre the last. Every frame is scored this way, against its own annotation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from surgeme.errors import SurgemeError
from surgeme.store import WINDOW_FRAMES, Store, TableInfo, frame_labels
from surgeme.store.format import CENTRE
from surgeme.vocabulary import UNLABELLED


@dataclass
class TrialSequence:
    """One trial's steps (window centres), their features, and the gesture of every frame."""

    task: str
    trial: str
    fps: float
    centres: np.ndarray
    """The frame of every step, (K,)."""
    embeddings: np.ndarray
    """(K, D) float32, the table's rows of this trial in frame order."""
    kinematics: np.ndarray
    """(K, 76) float32: the kinematics rows of the centre frames."""
    truth: np.ndarray
    """(n_frames,) gesture of every frame, ``""`` outside every annotated segment."""

    @property
    def n_frames(self) -> int:
        return len(self.truth)

    def features(self, name: str) -> np.ndarray:
        """The (K, D) inputs of feature set ``embeddings``, ``kinematics`` or ``both``."""
        if name == "embeddings":
            return self.embeddings
        if name == "kinematics":
            return self.kinematics
        return np.concatenate([self.embeddings, self.kinematics], axis=1)


def check_table(path: Path, info: TableInfo, store: Store, hop: int | None) -> int:
    """The table is of this store's sliding windows (at ``hop``, when one is asked for); returns the
    table's hop. Otherwise one line says what differs."""
    if info.policy != "sliding":
        raise SurgemeError(
            f"{path}: a table of {info.policy} windows; segment needs sliding windows "
            "(surgeme embed RUN STORE OUT.parquet --policy sliding)"
        )
    table_hop = info.hop
    if not isinstance(table_hop, int) or table_hop < 1:
        raise SurgemeError(f"{path}: the table records no hop between its windows; embed it again")
    if hop is not None and table_hop != hop:
        raise SurgemeError(
            f"{path}: windows every {table_hop} frames, not every {hop} (--hop); embed with --hop {hop} "
            "or leave --hop out"
        )
    identity = store.identity()
    if info.store_identity != identity:
        raise SurgemeError(
            f"{path}: embedded from another store (identity {str(info.store_identity)[:8]}, "
            f"{store.root} is {identity[:8]}); embed {store.root} again"
        )
    return table_hop


def load_sequences(
    store: Store, rows: pd.DataFrame, embeddings: np.ndarray, path: Path, hop: int
) -> dict[str, list[TrialSequence]]:
    """Task -> its trials' sequences (in trial order), for every trial of the table."""
    rows = rows.reset_index(drop=True)
    checkpoints = rows.groupby("task")["checkpoint"].nunique()
    if (checkpoints > 1).any():
        raise SurgemeError(f"{path}: task {checkpoints.idxmax()} is embedded by several encoders")
    out: dict[str, list[TrialSequence]] = {}
    for trial, index in sorted(rows.groupby("trial").indices.items()):
        if trial not in store.trials.index:
            raise SurgemeError(f"{path}: trial {trial} is not in the store {store.root}")
        info = store.trials.loc[trial]
        n_frames = int(info["n_frames"])
        part = rows.iloc[index].sort_values("start_frame")
        starts = part["start_frame"].to_numpy()
        expected = np.arange(0, n_frames - WINDOW_FRAMES + 1, hop)
        if not np.array_equal(starts, expected):
            raise SurgemeError(
                f"{path}: trial {trial} has {len(starts)} windows, not its {len(expected)} sliding windows "
                f"every {hop} frames; embed it again"
            )
        sequence = _sequence(store, str(trial), starts + CENTRE, embeddings[part.index.to_numpy()])
        if sequence is None:
            raise SurgemeError(
                f"{store.root}: trial {trial} has no annotated gesture; segmentation needs annotated "
                "trials (embed only the annotated ones, e.g. with --tasks)"
            )
        out.setdefault(sequence.task, []).append(sequence)
    if not out:
        raise SurgemeError(f"{path}: no windows")
    return out


def store_sequences(store: Store, hop: int) -> dict[str, list[TrialSequence]]:
    """Task -> the sequences of its annotated trials, the steps at the centres of the sliding windows
    every ``hop`` frames, with no embeddings: the kinematics alone need no table."""
    out: dict[str, list[TrialSequence]] = {}
    for trial, info in store.trials.sort_index().iterrows():
        starts = np.arange(0, int(info["n_frames"]) - WINDOW_FRAMES + 1, hop)
        sequence = (
            _sequence(store, str(trial), starts + CENTRE, np.empty((len(starts), 0))) if len(starts) else None
        )
        if sequence is not None:
            out.setdefault(sequence.task, []).append(sequence)
    if not out:
        raise SurgemeError(f"{store.root}: no annotated trial long enough for a window")
    return out


def _sequence(store: Store, trial: str, centres: np.ndarray, embeddings: np.ndarray) -> TrialSequence | None:
    """One trial's sequence at ``centres``; None when the trial has no annotated gesture."""
    info = store.trials.loc[trial]
    n_frames = int(info["n_frames"])
    truth = frame_labels(np.arange(n_frames), store.segments[store.segments["trial"] == trial])
    if not (truth != UNLABELLED).any():
        return None
    return TrialSequence(
        task=str(info["task"]),
        trial=trial,
        fps=float(info["fps"]),
        centres=centres,
        embeddings=np.asarray(embeddings, dtype=np.float32),
        kinematics=store.kinematics(trial)[centres].astype(np.float32),
        truth=truth,
    )


def standardiser(sequences: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-column mean and std over the steps of (training) sequences; a constant column gets std 1."""
    steps = np.concatenate(sequences)
    mean, std = steps.mean(0), steps.std(0)
    return mean.astype(np.float32), np.where(std > 1e-8, std, 1.0).astype(np.float32)


def to_frames(centres: np.ndarray, probabilities: np.ndarray, n_frames: int, causal: bool) -> np.ndarray:
    """(K, C) step probabilities -> (n_frames, C): held (causal) or interpolated (offline) between centres."""
    frames = np.arange(n_frames)
    if causal:
        return probabilities[np.clip(np.searchsorted(centres, frames, side="right") - 1, 0, None)]
    return np.stack([np.interp(frames, centres, column) for column in probabilities.T], axis=1)
