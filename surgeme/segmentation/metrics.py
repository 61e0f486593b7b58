"""The field's segmentation metrics: frame accuracy, segmental edit score and F1@k, as the reference code
computes them (Lea et al.'s TCN ``code/metrics.py`` and MS-TCN's ``eval.py``, which adapts it).

- Segments are maximal runs of one label (start inclusive, end exclusive); runs of an excluded label are
  dropped *after* splitting, so two runs of one gesture on either side of an excluded stretch stay two.
- Edit score: ``(1 - Levenshtein(predicted segment labels, true segment labels) / max(lengths)) * 100``,
  unit costs.
- F1@k: predicted segments in order; each is matched to the single true segment of the same label with
  the highest IoU (intersection not clipped at zero, as in the reference code); a true positive only if
  that IoU >= k and that true segment is not already used, otherwise a false positive (no fall-back to the
  second best). False negatives are the true segments never used.

Frames outside every annotated segment (gesture ``""``) are excluded from scoring: from the accuracy's
frames, and from both label sequences before segments are formed (the prediction at an excluded frame is
replaced by the excluded label), so a model is neither rewarded nor punished for what it says there.

Averaging (MS-TCN's): a fold's accuracy pools the scored frames of all its test trials, its F1@k sums the
true/false positives and false negatives over them, its edit score is the mean over its trials.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from surgeme.vocabulary import UNLABELLED

OVERLAPS: tuple[float, ...] = (0.10, 0.25, 0.50)
METRICS: tuple[str, ...] = ("accuracy", "edit", *(f"f1@{round(100 * k)}" for k in OVERLAPS))


def segments(labels: Sequence[str], excluded: str | None = UNLABELLED) -> list[tuple[str, int, int]]:
    """(label, start, end exclusive) of every maximal run of one label, runs of ``excluded`` dropped
    (none with ``excluded=None``)."""
    labels = np.asarray(labels, dtype=object)
    if len(labels) == 0:
        return []
    changes = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], changes])
    ends = np.concatenate([changes, [len(labels)]])
    return [
        (str(labels[s]), int(s), int(e)) for s, e in zip(starts, ends, strict=True) if labels[s] != excluded
    ]


def levenshtein(a: Sequence[str], b: Sequence[str]) -> int:
    """Edit distance with unit insertion, deletion and substitution costs."""
    previous = list(range(len(b) + 1))
    for i, x in enumerate(a, start=1):
        current = [i]
        for j, y in enumerate(b, start=1):
            current.append(min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + (x != y)))
        previous = current
    return previous[-1]


def edit_score(predicted: list[tuple[str, int, int]], truth: list[tuple[str, int, int]]) -> float:
    """The segmental edit score (0-100) of two segment lists; 100 when both are empty."""
    longest = max(len(predicted), len(truth))
    if longest == 0:
        return 100.0
    distance = levenshtein([s[0] for s in predicted], [s[0] for s in truth])
    return (1 - distance / longest) * 100


def overlap_counts(
    predicted: list[tuple[str, int, int]], truth: list[tuple[str, int, int]], overlap: float
) -> tuple[int, int, int]:
    """(true positives, false positives, false negatives) at IoU threshold ``overlap``."""
    if not truth:
        return 0, len(predicted), 0
    labels = np.array([s[0] for s in truth], dtype=object)
    starts = np.array([s[1] for s in truth])
    ends = np.array([s[2] for s in truth])
    hits = np.zeros(len(truth), dtype=bool)
    tp = fp = 0
    for label, start, end in predicted:
        intersection = np.minimum(end, ends) - np.maximum(start, starts)
        union = np.maximum(end, ends) - np.minimum(start, starts)
        iou = intersection / union * (labels == label)
        best = int(np.argmax(iou))
        if iou[best] >= overlap and not hits[best]:
            tp += 1
            hits[best] = True
        else:
            fp += 1
    return tp, fp, len(truth) - int(hits.sum())


def f1(tp: int, fp: int, fn: int) -> float:
    """F1 in percent from counts; 0 where precision or recall is undefined."""
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    return 200 * precision * recall / (precision + recall) if precision + recall else 0.0


def score_trial(
    truth: Sequence[str], predicted: Sequence[str], excluded: str = UNLABELLED
) -> dict[str, object]:
    """One trial's counts: scored and correct frames, edit score, and (tp, fp, fn) per overlap."""
    truth = np.asarray(truth, dtype=object)
    predicted = np.asarray(predicted, dtype=object)
    if truth.shape != predicted.shape:
        raise ValueError(f"{len(predicted)} predicted frames for {len(truth)} true ones")
    scored = truth != excluded
    predicted = np.where(scored, predicted, excluded)
    true_segments, predicted_segments = segments(truth, excluded), segments(predicted, excluded)
    return {
        "frames": int(scored.sum()),
        "correct": int(np.sum(scored & (predicted == truth))),
        "edit": edit_score(predicted_segments, true_segments),
        "counts": {
            f"f1@{round(100 * k)}": list(overlap_counts(predicted_segments, true_segments, k))
            for k in OVERLAPS
        },
    }


def score_fold(trials: Sequence[dict]) -> dict[str, float]:
    """A fold's metrics (percent) from its trials' ``score_trial`` counts (see the module docstring)."""
    frames = sum(t["frames"] for t in trials)
    out = {
        "accuracy": 100 * sum(t["correct"] for t in trials) / frames if frames else 0.0,
        "edit": float(np.mean([t["edit"] for t in trials])),
    }
    for name in METRICS[2:]:
        tp, fp, fn = (sum(t["counts"][name][i] for t in trials) for i in range(3))
        out[name] = f1(tp, fp, fn)
    return out
