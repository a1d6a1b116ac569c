"""Metrics on hand-made sequences (the engine's metrics are tested on the same cases)."""

import json
from pathlib import Path

import numpy as np
import pytest

from tools.golden import f1_reference
from tools.metrics import accuracy, edit_score, f1_at, segments, trial_metrics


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


def test_f1_standard_rule_on_the_audit_case():
    # Truth A[0,10) B[10,12) A[12,14); prediction A[0,6) B[6,7) A[7,13) C[13,14). The third
    # predicted segment's best A (IoU 3/13 with A[0,10)) is matched already: a false positive
    # under the standard rule, though it overlaps the unmatched A[12,14) by 1/7 >= 0.1.
    true, pred = "AAAAAAAAAABBAA", "AAAAAABAAAAAAC"
    # tp 1, fp 3, fn 2: precision 1/4, recall 1/3.
    assert f1_at(list(pred), list(true), 0.1) == pytest.approx(2 / 7 * 100)


def load_cases():
    return json.loads((Path(__file__).parents[2] / "tests" / "fixtures" / "metrics_cases.json").read_text())


def test_metrics_match_the_shared_cases():
    doc = load_cases()
    assert doc["hand_made"] >= 5 and len(doc["cases"]) > 3000
    for c in doc["cases"]:
        got = trial_metrics(list(c["pred"]), list(c["truth"]))
        for k, v in got.items():
            assert v == pytest.approx(c[k], abs=1e-9), (c["truth"], c["pred"], k)


def test_f1_agrees_with_the_plain_reference_on_random_sequences():
    rng = np.random.default_rng(7)
    for _ in range(3000):
        t = int(rng.integers(1, 60))
        a, b = (np.repeat(rng.integers(0, 4, size=t), np.minimum(rng.geometric(0.3, size=t), 9))[:t] for _ in range(2))
        for o in (0.1, 0.25, 0.5):
            assert f1_at(a, b, o) == pytest.approx(f1_reference(a, b, o), abs=1e-9)


def test_the_reference_is_the_standard_rule_not_the_old_one():
    # A fixture written by the old rule would fail here: the audit case's F1@10 is 2/7.
    c = load_cases()["cases"][0]
    assert (c["truth"], c["pred"]) == ("AAAAAAAAAABBAA", "AAAAAABAAAAAAC")
    assert c["f1_10"] == pytest.approx(2 / 7 * 100)
