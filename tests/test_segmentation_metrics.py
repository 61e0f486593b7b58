"""The segmentation metrics against hand-computed examples, and the parts of the temporal model they rest
on: segments, edit score, F1@k (greedy best-IoU matching), excluded frames, pooling over a fold."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from surgeme.segmentation import model as tcn
from surgeme.segmentation.features import to_frames
from surgeme.segmentation.metrics import (
    edit_score,
    levenshtein,
    overlap_counts,
    score_fold,
    score_trial,
    segments,
)


def labels(text: str) -> list[str]:
    """``"AA-B"`` -> ["A", "A", "", "B"]: one letter a frame, ``-`` an unlabelled frame."""
    return ["" if c == "-" else c for c in text]


def test_segments_are_runs_and_excluded_runs_are_dropped_after_splitting():
    assert segments(labels("AAB-BBA")) == [("A", 0, 2), ("B", 2, 3), ("B", 4, 6), ("A", 6, 7)]
    assert segments(labels("A-A"), excluded=None) == [("A", 0, 1), ("", 1, 2), ("A", 2, 3)]
    assert segments([]) == []


def test_levenshtein_and_edit_score():
    assert levenshtein("kitten", "sitting") == 3
    assert levenshtein([], ["A"]) == 1
    # A B A B against A B: two deletions, over the longer's 4 segments.
    predicted, truth = segments(labels("AABAAABBBB")), segments(labels("AAAAAABBBB"))
    assert edit_score(predicted, truth) == pytest.approx(50.0)
    assert edit_score([], []) == 100.0


def test_f1_matches_each_prediction_to_the_best_unused_segment_of_its_label():
    truth = segments(labels("AAAAAABBBB"))  # A [0, 6), B [6, 10)
    predicted = segments(labels("AABAAABBBB"))  # A [0, 2), B [2, 3), A [3, 6), B [6, 10)
    # At 10%: A [0,2) hits A (IoU 1/3); B [2,3) overlaps no B (best same-label IoU < 0): false positive;
    # A [3,6) has IoU 1/2 with A, already used: false positive; B [6,10) hits B.
    assert overlap_counts(predicted, truth, 0.10) == (2, 2, 0)
    # At 50%: A [0,2) (1/3) misses; A [3,6) reaches 1/2 exactly (>= counts) and takes A.
    assert overlap_counts(predicted, truth, 0.50) == (2, 2, 0)
    # IoU 1/2 for B [2,6) against B [3,5): a hit at 50%, not above it.
    assert overlap_counts(segments(labels("AABBBBCC")), segments(labels("AAABBCCC")), 0.5) == (3, 0, 0)
    assert overlap_counts(segments(labels("AABBBBCC")), segments(labels("AAABBCCC")), 0.51) == (2, 1, 1)
    assert overlap_counts(segments(labels("AB")), [], 0.1) == (0, 2, 0)


def test_unlabelled_frames_are_excluded_from_every_metric():
    truth, predicted = labels("--AAA-BB"), labels("BBAABBBB")
    scored = score_trial(truth, predicted)
    # Scored frames 2, 3, 4, 6, 7: frame 4 is wrong. The predictions at the unlabelled frames are dropped,
    # so the leading B B is no segment, and B at frame 4 and B at 6-7 are two segments: A B B against A B.
    assert (scored["frames"], scored["correct"]) == (5, 4)
    assert scored["edit"] == pytest.approx(100 * (1 - 1 / 3))
    assert scored["counts"]["f1@10"] == [2, 1, 0]  # A [2,4) and B [6,8) hit, B [4,5) does not
    assert score_fold([scored])["f1@10"] == pytest.approx(80.0)  # P 2/3, R 1


def test_a_fold_pools_frames_and_counts_and_averages_edit_scores():
    first = score_trial(labels("--AAA-BB"), labels("BBAABBBB"))  # 4 of 5 frames, edit 66.7
    second = score_trial(labels("AAAAABBBBB"), labels("AAAAABBBBB"))  # 10 of 10, edit 100
    fold = score_fold([first, second])
    assert fold["accuracy"] == pytest.approx(100 * 14 / 15)  # pooled, not (80 + 100) / 2
    assert fold["edit"] == pytest.approx((100 * 2 / 3 + 100) / 2)
    assert fold["f1@10"] == pytest.approx(100 * 2 * (4 / 5) / (4 / 5 + 1))  # TP 4, FP 1, FN 0


def test_frames_between_window_centres_are_interpolated_offline_and_held_causally():
    centres = np.array([2, 6])
    steps = np.array([[1.0, 0.0], [0.0, 1.0]])
    offline = to_frames(centres, steps, 9, causal=False)
    causal = to_frames(centres, steps, 9, causal=True)
    np.testing.assert_allclose(offline[:, 1], [0, 0, 0, 0.25, 0.5, 0.75, 1, 1, 1])
    np.testing.assert_allclose(causal[:, 1], [0, 0, 0, 0, 0, 0, 1, 1, 1])


def test_a_causal_model_streamed_step_by_step_equals_it_over_the_whole_sequence():
    torch.manual_seed(0)
    causal = tcn.MSTCN(6, 4, stages=2, layers=4, channels=8, causal=True).eval()
    x = np.random.default_rng(0).normal(size=(40, 6)).astype(np.float32)
    whole = tcn.predict(causal, x)
    streaming = tcn.Streaming(causal)
    np.testing.assert_allclose(np.stack([streaming.step(row) for row in x]), whole, atol=1e-5)
    np.testing.assert_array_equal(tcn.predict(causal, x[:25]), whole[:25])  # the future changes nothing
    offline = tcn.MSTCN(6, 4, stages=2, layers=4, channels=8, causal=False).eval()
    assert not np.allclose(tcn.predict(offline, x[:25]), tcn.predict(offline, x)[:25])
    with pytest.raises(ValueError):
        tcn.Streaming(offline)


def test_a_padded_batch_computes_what_each_sequence_alone_would():
    torch.manual_seed(0)
    model = tcn.MSTCN(5, 3, stages=2, layers=3, channels=8).eval()
    long, short = (
        np.random.default_rng(i).normal(size=(n, 5)).astype(np.float32) for i, n in ((0, 30), (1, 17))
    )
    x, mask, _ = tcn._batch([long, short])
    with torch.no_grad():
        batched = torch.softmax(model(x, mask)[-1], dim=2).numpy()
    np.testing.assert_allclose(batched[1, :17], tcn.predict(model, short), atol=1e-6)


def test_the_loss_ignores_unlabelled_steps_and_training_learns_separable_classes():
    rng = np.random.default_rng(0)
    sequences, targets = [], []
    for _ in range(6):
        y = np.repeat(rng.integers(0, 3, 8), 10)
        sequences.append((np.eye(3)[y] + 0.3 * rng.normal(size=(80, 3))).astype(np.float32))
        y = y.copy()
        y[:5] = tcn.IGNORE
        targets.append(y)
    settings = dict(
        stages=2, layers=4, channels=16, dropout=0.1, lr=5e-3, batch_size=2, smoothing=0.15, tau=4.0
    )
    model = tcn.fit(sequences, targets, 3, causal=False, epochs=30, seed=0, **settings)
    accuracy = np.mean(
        [(tcn.predict(model, s).argmax(1) == t)[5:].mean() for s, t in zip(sequences, targets, strict=True)]
    )
    assert accuracy > 0.9
