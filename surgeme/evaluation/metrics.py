"""Scores of one fold's predictions (``surgeme.protocols.mean_std`` summarises them over folds).

Weighted precision/recall/F1 weight each class by its support in the true labels (as the paper reports);
macro F1 averages over every class present in the true or predicted labels. A class never predicted has
precision 0, not undefined, so that folds stay comparable.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.metrics import accuracy_score, confusion_matrix, f1_score, precision_recall_fscore_support

METRICS: tuple[str, ...] = ("accuracy", "precision_weighted", "recall_weighted", "f1_weighted", "f1_macro")


def classification_metrics(y_true: Sequence, y_pred: Sequence) -> dict[str, float]:
    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    precision, recall, f1, _ = precision_recall_fscore_support(
        y_true, y_pred, average="weighted", zero_division=0
    )
    return {
        "accuracy": float(accuracy_score(y_true, y_pred)),
        "precision_weighted": float(precision),
        "recall_weighted": float(recall),
        "f1_weighted": float(f1),
        "f1_macro": float(f1_score(y_true, y_pred, average="macro", zero_division=0)),
    }


def confusion(y_true: Sequence, y_pred: Sequence, labels: Sequence[str]) -> np.ndarray:
    """Counts with true labels as rows and predictions as columns, in the order of ``labels``."""
    return confusion_matrix(np.asarray(y_true), np.asarray(y_pred), labels=list(labels))
