"""Train/test splits for the three protocols, the check that no fold leaks, and the summary over folds.

Evaluation (per window) and segmentation (per trial) both split with these and summarise with
``mean_std``.

- ``random``: the paper's protocol, 5 random 75/25 splits of the windows, stratified by label where every
  class has at least two windows. Windows of one trial (and one surgeon) land on both sides.
- ``louo``: leave one user (surgeon) out; one fold per surgeon (8 in JIGSAWS).
- ``loso``: leave one super trial (trial number) out; one fold per trial number (5 in JIGSAWS).

LOUO/LOSO folds come from the table's ``fold_louo``/``fold_loso`` columns (the store copied them from
Experimental_setup when the tree had it) or, where those are missing, from the trial names. Every fold
is checked: a surgeon (LOUO) or trial number (LOSO) on both sides raises ``LeakageError``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.model_selection import ShuffleSplit, StratifiedShuffleSplit

from surgeme.errors import SurgemeError
from surgeme.vocabulary import PROTOCOLS, folds_from_names, parse_trial_name

MIN_RANDOM_WINDOWS = 8
"""Fewer windows than this leave a 25% test set of one or two windows: the protocol is skipped."""


class Unsupported(SurgemeError):
    """The data cannot support this protocol or target; the evaluation skips it with this reason."""


class LeakageError(SurgemeError):
    """A fold with the same surgeon (LOUO) or trial number (LOSO) in training and test."""


@dataclass(frozen=True)
class Split:
    name: str
    train: np.ndarray
    test: np.ndarray


def random_splits(
    labels: np.ndarray, n_splits: int = 5, test_size: float = 0.25, seed: int = 0
) -> tuple[list[Split], str]:
    """The paper's splits, and how they were drawn (stratified, or why not)."""
    labels = np.asarray(labels)
    n = len(labels)
    if n < MIN_RANDOM_WINDOWS:
        raise Unsupported(f"too few windows ({n}) for 75/25 splits (need {MIN_RANDOM_WINDOWS})")
    classes, counts = np.unique(labels, return_counts=True)
    n_test = math.ceil(test_size * n)
    if counts.min() < 2:
        how = f"unstratified: class {classes[counts.argmin()]} has a single window"
        splitter = ShuffleSplit(n_splits=n_splits, test_size=test_size, random_state=seed)
    elif n_test < len(classes) or n - n_test < len(classes):
        how = f"unstratified: {len(classes)} classes do not fit a test set of {n_test}"
        splitter = ShuffleSplit(n_splits=n_splits, test_size=test_size, random_state=seed)
    else:
        how = "stratified by label"
        splitter = StratifiedShuffleSplit(n_splits=n_splits, test_size=test_size, random_state=seed)
    splits = [
        Split(f"split {i + 1}", train, test)
        for i, (train, test) in enumerate(splitter.split(np.zeros(n), labels))
    ]
    return splits, how


def fold_groups(rows: pd.DataFrame, protocol: str) -> tuple[np.ndarray, str]:
    """Each window's LOUO or LOSO fold, and where the folds came from."""
    column = f"fold_{protocol}"
    if column in rows.columns:
        values = rows[column]
        if values.notna().all() and (values.astype(str).str.len() > 0).all():
            return values.astype(str).to_numpy(), f"folds from {column}"
    try:
        folds = folds_from_names([str(t) for t in rows["trial"].unique()])[protocol]
    except ValueError as error:
        raise Unsupported(f"no {column} column and {error}") from None
    return rows["trial"].map(folds).to_numpy(dtype=str), "folds from trial names"


def leave_one_group_out(groups: np.ndarray) -> list[Split]:
    names = sorted(set(groups.tolist()))
    if len(names) < 2:
        raise Unsupported(f"a single fold ({names[0] if names else 'none'}): nothing to leave out")
    return [Split(name, np.flatnonzero(groups != name), np.flatnonzero(groups == name)) for name in names]


def leakage_key(rows: pd.DataFrame, protocol: str) -> np.ndarray:
    """What must never be on both sides of a fold: the surgeon (LOUO) or the trial number (LOSO)."""
    if protocol == "louo":
        return rows["surgeon"].astype(str).to_numpy()
    try:
        return np.array([parse_trial_name(str(t))[2] for t in rows["trial"]])
    except ValueError as error:
        raise Unsupported(f"cannot check LOSO folds: {error}") from None


def check_no_leakage(key: np.ndarray, split: Split, protocol: str) -> None:
    shared = set(key[split.train].tolist()) & set(key[split.test].tolist())
    if shared:
        what = "surgeon(s)" if protocol == "louo" else "trial number(s)"
        raise LeakageError(
            f"{protocol} fold {split.name}: {what} {sorted(shared)} on both sides; the fold columns are wrong"
        )


def make_splits(
    protocol: str, rows: pd.DataFrame, labels: np.ndarray, n_splits: int = 5, seed: int = 0
) -> tuple[list[Split], str]:
    """The splits of ``protocol`` over ``rows`` (one per window), checked for leakage, and their origin."""
    if protocol == "random":
        return random_splits(labels, n_splits=n_splits, seed=seed)
    if protocol not in PROTOCOLS:
        raise SurgemeError(f"unknown protocol {protocol!r} (expected one of {', '.join(PROTOCOLS)})")
    return group_splits(rows, protocol)


def group_splits(rows: pd.DataFrame, protocol: str) -> tuple[list[Split], str]:
    """The LOUO or LOSO folds over ``rows`` (indices into them), checked for leakage, and their origin."""
    groups, origin = fold_groups(rows, protocol)
    splits = leave_one_group_out(groups)
    key = leakage_key(rows, protocol)
    for split in splits:
        check_no_leakage(key, split, protocol)
    return splits, origin


def mean_std(per_fold: Sequence[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Mean and population standard deviation (ddof=0) of each metric over the folds."""
    names = per_fold[0].keys()
    return {
        name: {
            "mean": float(np.mean([fold[name] for fold in per_fold])),
            "std": float(np.std([fold[name] for fold in per_fold])),
        }
        for name in names
    }
