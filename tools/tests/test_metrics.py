"""Metrics on hand-made sequences (the engine's metrics are tested on the same cases)."""

import pytest

from tools.metrics import accuracy, edit_score, f1_at, segments


def test_segments_are_runs():
    assert segments([1, 1, 2, 2, 2, 1]) == [(1, 0, 2), (2, 2, 5), (1, 5, 6)]


def test_accuracy():
    assert accuracy([1, 2, 3, 4], [1, 2, 0, 4]) == 75.0
    with pytest.raises(ValueError):
        accuracy([1, 2], [1])


def test_edit_score_counts_segment_edits():
    true = [1, 1, 2, 2, 3, 3]
    assert edit_score(true, true) == 100.0
    # Prediction has an extra segment (1 2 1 2 3): one insertion over max(5, 3) segments.
    assert edit_score([1, 2, 1, 2, 2, 3], true) == pytest.approx((1 - 2 / 5) * 100)
    # Over-segmentation within the same label does not exist: runs merge.
    assert edit_score([1, 1, 1, 2, 3, 3], true) == 100.0


def test_f1_iou_thresholds():
    true = [0] * 10 + [1] * 10
    # Predicted segment 0 covers [0, 14): IoU with true 0 ([0, 10)) = 10 / 14 = 0.714;
    # predicted 1 covers [14, 20): IoU with true 1 ([10, 20)) = 6 / 10 = 0.6.
    pred = [0] * 14 + [1] * 6
    assert f1_at(pred, true, 0.5) == 100.0
    # At 0.65 only the first matches: precision 1/2, recall 1/2.
    assert f1_at(pred, true, 0.65) == pytest.approx(50.0)
    assert f1_at(pred, true, 0.75) == 0.0


def test_f1_each_true_segment_matches_once():
    true = [0] * 10
    pred = [0] * 5 + [1] + [0] * 4  # two predicted 0-segments, one true
    # The first (IoU 0.5) matches, the second (IoU 0.4) finds the true segment used: FP.
    # The 1-segment is a FP. precision 1/3, recall 1/1 -> F1 = 0.5.
    assert f1_at(pred, true, 0.1) == pytest.approx(50.0)
