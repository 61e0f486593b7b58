"""Splits: the paper's random 75/25 splits, and LOUO/LOSO folds that never leak."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from surgeme.protocols import (
    LeakageError,
    Split,
    Unsupported,
    check_no_leakage,
    make_splits,
    random_splits,
)


def windows(surgeons: str = "BCDE", trials: int = 3, per_trial: int = 4, folds: bool = True) -> pd.DataFrame:
    rows = [
        {
            "trial": f"Suturing_{s}{t:03d}",
            "surgeon": s,
            "gesture": f"G{k % 3 + 1}",
            "start_frame": 100 * k,
            **({"fold_louo": f"{s}_Out", "fold_loso": f"{t}_Out"} if folds else {}),
        }
        for s in surgeons
        for t in range(1, trials + 1)
        for k in range(per_trial)
    ]
    return pd.DataFrame(rows)


def test_random_splits_are_five_stratified_75_25_splits():
    labels = np.repeat(["G1", "G2", "G3", "G4"], 12)
    splits, how = random_splits(labels, seed=0)
    assert len(splits) == 5 and how == "stratified by label"
    for split in splits:
        assert len(split.test) == 12 and len(split.train) == 36
        assert set(split.train) | set(split.test) == set(range(48)) and not set(split.train) & set(split.test)
        assert sorted(np.unique(labels[split.test], return_counts=True)[1]) == [3, 3, 3, 3]
    assert len({tuple(sorted(s.test)) for s in splits}) == 5


def test_random_splits_fall_back_to_unstratified_with_a_singleton_class_and_refuse_tiny_tables():
    labels = np.array(["G1"] * 10 + ["G2"] * 9 + ["G3"])
    splits, how = random_splits(labels)
    assert "unstratified" in how and "G3" in how and len(splits[0].test) == 5
    with pytest.raises(Unsupported, match="too few windows"):
        random_splits(np.array(["G1", "G2"] * 3))


@pytest.mark.parametrize("folds", [True, False], ids=["fold columns", "trial names"])
@pytest.mark.parametrize(("protocol", "n_folds"), [("louo", 4), ("loso", 3)])
def test_group_folds_never_leak_and_test_every_window_once(protocol, n_folds, folds):
    rows = windows(folds=folds)
    splits, origin = make_splits(protocol, rows, rows["gesture"].to_numpy())
    assert len(splits) == n_folds
    assert origin == (f"folds from fold_{protocol}" if folds else "folds from trial names")
    tested = np.concatenate([s.test for s in splits])
    assert sorted(tested) == list(range(len(rows)))
    numbers = rows["trial"].str[-3:].astype(int).to_numpy()
    key = rows["surgeon"].to_numpy() if protocol == "louo" else numbers
    for split in splits:
        assert not set(key[split.train]) & set(key[split.test])
        assert len(split.train) + len(split.test) == len(rows)


def test_one_surgeon_cannot_be_left_out():
    rows = windows(surgeons="B")
    with pytest.raises(Unsupported, match="single fold"):
        make_splits("louo", rows, rows["gesture"].to_numpy())
    assert len(make_splits("loso", rows, rows["gesture"].to_numpy())[0]) == 3


def test_fold_columns_that_put_a_surgeon_on_both_sides_are_refused():
    rows = windows()
    rows["fold_louo"] = np.where(rows["trial"].str.endswith("001"), "first", "rest")
    with pytest.raises(LeakageError, match="on both sides"):
        make_splits("louo", rows, rows["gesture"].to_numpy())
    with pytest.raises(LeakageError, match="trial number"):
        check_no_leakage(np.array([1, 1, 2]), Split("x", np.array([0]), np.array([1, 2])), "loso")
