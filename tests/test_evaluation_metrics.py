"""Metrics against values worked out by hand, and the XGBoost wrapper on easy and awkward labels."""

from __future__ import annotations

import numpy as np
import pytest

from surgeme.evaluation.classifier import BoostedTrees
from surgeme.evaluation.metrics import classification_metrics, confusion
from surgeme.protocols import mean_std


def test_metrics_match_hand_computation():
    # true a a a b b c, predicted a a b b c c. Per class (precision, recall, F1):
    # a (2/2, 2/3, 0.8), b (1/2, 1/2, 0.5), c (1/2, 1/1, 2/3); supports 3, 2, 1.
    y_true = ["a", "a", "a", "b", "b", "c"]
    y_pred = ["a", "a", "b", "b", "c", "c"]
    m = classification_metrics(y_true, y_pred)
    assert m["accuracy"] == pytest.approx(4 / 6)
    assert m["precision_weighted"] == pytest.approx((3 * 1 + 2 * 0.5 + 1 * 0.5) / 6)  # 0.75
    assert m["recall_weighted"] == pytest.approx((3 * 2 / 3 + 2 * 0.5 + 1 * 1) / 6)  # 4/6
    assert m["f1_weighted"] == pytest.approx((3 * 0.8 + 2 * 0.5 + 1 * 2 / 3) / 6)  # 0.6778
    assert m["f1_macro"] == pytest.approx((0.8 + 0.5 + 2 / 3) / 3)  # 0.6556
    assert confusion(y_true, y_pred, ["a", "b", "c"]).tolist() == [[2, 1, 0], [0, 1, 1], [0, 0, 1]]


def test_a_predicted_class_absent_from_the_truth_counts_zero_not_undefined():
    # true a a b b, predicted a d b b: a (1, 1/2, 2/3), b (1, 1, 1), d (0, 0, 0) with no support.
    m = classification_metrics(["a", "a", "b", "b"], ["a", "d", "b", "b"])
    assert m["accuracy"] == pytest.approx(0.75)
    assert m["precision_weighted"] == pytest.approx(1.0)
    assert m["f1_weighted"] == pytest.approx((2 * 2 / 3 + 2 * 1) / 4)
    assert m["f1_macro"] == pytest.approx((2 / 3 + 1 + 0) / 3)


def test_mean_std_is_over_folds():
    summary = mean_std([{"accuracy": 0.5}, {"accuracy": 0.7}])
    assert summary["accuracy"]["mean"] == pytest.approx(0.6)
    assert summary["accuracy"]["std"] == pytest.approx(0.1)


def test_classifier_beats_chance_on_separable_clusters_and_keeps_string_labels():
    rng = np.random.default_rng(0)
    labels = np.repeat(["G1", "G2", "G3", "G4"], 30)
    centres = {g: rng.normal(size=16) * 3 for g in np.unique(labels)}
    features = np.stack([centres[g] + rng.normal(size=16) for g in labels])
    order = rng.permutation(len(labels))
    train, test = order[:90], order[90:]
    predicted = BoostedTrees(n_estimators=20).fit(features[train], labels[train]).predict(features[test])
    assert predicted.dtype.kind == "U"
    assert np.mean(predicted == labels[test]) > 0.8  # chance is 0.25


def test_classes_unseen_in_training_are_never_predicted_and_one_class_is_refused():
    features = np.arange(20, dtype=np.float32).reshape(10, 2)
    model = BoostedTrees(n_estimators=5).fit(features, np.array(["N"] * 5 + ["E"] * 5))
    assert set(model.predict(features)) <= {"N", "E"}
    with pytest.raises(ValueError, match="two classes"):
        BoostedTrees().fit(features, np.array(["N"] * 10))
