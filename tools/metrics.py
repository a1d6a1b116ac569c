"""Frame accuracy, edit score and segmental F1@k, per trial. The engine computes the same
(src/metrics.rs); both are tested on the cases of tests/fixtures/metrics_cases.json (hand-made
ones where F1 rules differ, and random ones scored by a plain reference of the standard rule)."""

from __future__ import annotations

import numpy as np


def segments(seq) -> list[tuple[int, int, int]]:
    """Runs of equal labels as (label, start, end) with `end` exclusive."""
    seq = list(seq)
    out = []
    start = 0
    for i in range(1, len(seq) + 1):
        if i == len(seq) or seq[i] != seq[start]:
            out.append((seq[start], start, i))
            start = i
    return out


def accuracy(pred, true) -> float:
    pred, true = np.asarray(pred), np.asarray(true)
    if pred.shape != true.shape or pred.size == 0:
        raise ValueError(f"accuracy: {pred.shape} predictions vs {true.shape} labels")
    return float((pred == true).mean() * 100)


def levenshtein(a, b) -> int:
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i]
        for j, y in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (x != y)))
        prev = cur
    return prev[-1]


def edit_score(pred, true) -> float:
    """(1 - Levenshtein(segment labels) / max(#segments)) * 100."""
    p = [s[0] for s in segments(pred)]
    t = [s[0] for s in segments(true)]
    return (1 - levenshtein(p, t) / max(len(p), len(t))) * 100


def f1_at(pred, true, overlap: float) -> float:
    """Segmental F1 at IoU threshold `overlap` (0.1, 0.25, 0.5), in %, as Lea et al. and MS-TCN
    define it: each predicted segment, in order, takes the true segment of its label with the
    highest IoU among all of them (the first on a tie); a true positive when that IoU >= overlap
    and that true segment is not matched yet, else a false positive. Unmatched true segments are
    false negatives."""
    ps, ts = segments(pred), segments(true)
    hit = [False] * len(ts)
    tp = fp = 0
    for label, s, e in ps:
        best, best_iou = -1, 0.0
        for j, (tl, ts_, te) in enumerate(ts):
            if tl != label:
                continue
            inter = min(e, te) - max(s, ts_)
            iou = inter / (max(e, te) - min(s, ts_)) if inter > 0 else 0.0
            if iou > best_iou:
                best, best_iou = j, iou
        if best >= 0 and best_iou >= overlap and not hit[best]:
            tp += 1
            hit[best] = True
        else:
            fp += 1
    fn = len(ts) - sum(hit)
    if tp == 0:
        return 0.0
    precision, recall = tp / (tp + fp), tp / (tp + fn)
    return 2 * precision * recall / (precision + recall) * 100


def trial_metrics(pred, true) -> dict[str, float]:
    """The metrics, and how many segments the prediction and the truth have (over-segmentation
    shows there before it is read off the edit score)."""
    return {
        "accuracy": accuracy(pred, true),
        "edit": edit_score(pred, true),
        "f1_10": f1_at(pred, true, 0.10),
        "f1_25": f1_at(pred, true, 0.25),
        "f1_50": f1_at(pred, true, 0.50),
        "segments": len(segments(pred)),
        "true_segments": len(segments(true)),
    }


METRICS = ("accuracy", "edit", "f1_10", "f1_25", "f1_50")
# A record's "metrics": the rules its scores follow. Records without it score F1 by the old
# rule (a predicted segment matched among the unused true segments only), which inflates F1@10
# and F1@25; `python -m tools rescore` scores any record with predictions by this one.
METRICS_VERSION = "f1-standard"


def mean_std(rows: list[dict]) -> dict[str, tuple[float, float]]:
    return {k: (float(np.mean([r[k] for r in rows])), float(np.std([r[k] for r in rows]))) for k in METRICS}
