"""Frame accuracy, edit score and segmental F1@k, per trial. The engine computes the same
(src/metrics.rs) and both are tested on the same hand-made sequences."""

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
    """Segmental F1 at IoU threshold `overlap` (0.1, 0.25, 0.5), in %. Each predicted segment, in
    order, is matched to the unused true segment of the same label with the highest IoU; a
    true positive when that IoU >= overlap, else a false positive."""
    ps, ts = segments(pred), segments(true)
    used = [False] * len(ts)
    tp = fp = 0
    for label, s, e in ps:
        best, best_iou = -1, 0.0
        for j, (tl, ts_, te) in enumerate(ts):
            if tl != label or used[j]:
                continue
            inter = min(e, te) - max(s, ts_)
            iou = inter / (max(e, te) - min(s, ts_)) if inter > 0 else 0.0
            if iou > best_iou:
                best, best_iou = j, iou
        if best >= 0 and best_iou >= overlap:
            tp += 1
            used[best] = True
        else:
            fp += 1
    fn = len(ts) - sum(used)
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


def mean_std(rows: list[dict]) -> dict[str, tuple[float, float]]:
    return {k: (float(np.mean([r[k] for r in rows])), float(np.std([r[k] for r in rows]))) for k in METRICS}
