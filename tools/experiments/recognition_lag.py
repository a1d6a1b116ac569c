"""How late an online model recognises a gesture change.

The decision delay says how long a label waits before it is final: 0 samples for a zero-delay
model, up to 7 for a causal one. The recognition lag is another thing: how many samples after a
true gesture change the prediction first names the new gesture. A model that sees nothing ahead
has to see some of a gesture before it can name it, so its lag is above 0 even at 0 delay.

    python -m tools.experiments.recognition_lag [--runs runs] [--data ../shared/jigsaws] [ROW ...]

reads the LOUO fold weights of each row in runs/ (default: the four kernel-9 online rows), runs
every fold's test trials, writes `results/recognition_lag.json` (`--json`; `python -m tools
results` renders it into docs/results.md) and prints per row:

- the lag over the true gesture changes (the first of each trial is not a change): median and
  mean, in samples at 10 Hz, and the share missed, where the new gesture is not predicted
  anywhere in its true segment (a missed change has no lag and counts in neither figure);
- accuracy as predicted, and with every label moved k samples earlier, for the k in 0..30 that
  scores best: what accuracy the same labels would have if they came on time.

A few seconds per fold on one CPU thread.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .. import export
from ..diagnose import fold_weights
from ..metrics import segments
from ..fold_runs import tool_commit, weights_norm, weights_test_trials
from ..inference import predict_rows
from . import write_record

ROWS = (
    "mrgnet_zero_delay@smooth_cosine_lstmdrop_k9",
    "mrgnet_causal@smooth_cosine_lstmdrop_k9",
    "pure_kin_zero_delay@smooth_cosine_lstmdrop_k9",
    "pure_kin_causal@smooth_cosine_lstmdrop_k9",
)
MAX_SHIFT = 30


def change_lags(pred: np.ndarray, true: np.ndarray) -> tuple[list[int], int]:
    """Lags (samples) of the true gesture changes the prediction caught, and how many it missed.

    For the true segment [s, e) of gesture g, the change is caught at the first t in [s, e)
    with pred[t] == g; its lag is the start of the predicted run of g holding t, minus s, so a
    switch predicted early gives a negative lag, at most back to the previous true segment.
    """
    lags, missed = [], 0
    segs = segments(true)
    for (_, prev_start, _), (g, s, e) in zip(segs, segs[1:]):
        hits = np.flatnonzero(pred[s:e] == g)
        if hits.size == 0:
            missed += 1
            continue
        t = s + int(hits[0])
        while t > prev_start and pred[t - 1] == g:
            t -= 1
        lags.append(t - s)
    return lags, missed


def shifted_accuracy(pred: np.ndarray, true: np.ndarray, k: int) -> float:
    """Accuracy (%) with each label moved k samples earlier: pred[t + k] against true[t]."""
    n = len(true) - k
    return 100.0 * float(np.mean(pred[k:] == true[:n]))


def row_report(files: list[tuple[int, int, Path]], root: Path, log=print) -> dict:
    lags, missed, changes = [], 0, 0
    preds, trues = [], []
    for seed, split, path in files:
        model, cfg = export.load(path)
        for trial in weights_test_trials(root, split, cfg)[0]:
            # Lags in 10 Hz samples, whatever the model's rate.
            pred = predict_rows(model, trial, weights_norm(model, cfg), "cpu", export.sample_stride(cfg), export.upsample(cfg), export.min_segment(cfg), export.speeds(cfg))
            true = np.asarray(trial.labels)
            got, miss = change_lags(pred, true)
            lags += got
            missed += miss
            changes += len(got) + miss
            preds.append(pred)
            trues.append(true)
        log(f"  seed {seed} split {split}: {len(preds)} trials so far")
    # Accuracy per trial, then the mean over trials (the results page's table averages folds).
    acc = [[shifted_accuracy(p, t, k) for p, t in zip(preds, trues)] for k in range(MAX_SHIFT + 1)]
    means = [float(np.mean(a)) for a in acc]
    best = int(np.argmax(means))
    return {
        "folds": sorted({s for _, s, _ in files}),
        "trials": len(preds),
        "changes": changes,
        "lag_median": float(np.median(lags)) if lags else float("nan"),
        "lag_mean": float(np.mean(lags)) if lags else float("nan"),
        "missed": missed / changes if changes else float("nan"),
        "accuracy": means[0],
        "best_shift": best,
        "accuracy_at_best_shift": means[best],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.experiments.recognition_lag", description=__doc__.split("\n\n")[0])
    ap.add_argument("rows", nargs="*", default=list(ROWS), help="rows of the results page (default: the kernel-9 online rows)")
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--data", type=Path, default=Path("../shared/jigsaws"))
    ap.add_argument("--json", type=Path, default=Path("results/recognition_lag.json"))
    a = ap.parse_args(argv)
    weights = fold_weights(a.runs)
    record = {"commit": tool_commit(), "max_shift": MAX_SHIFT, "rows": {}}
    print("| row | folds | trials | changes | lag median / mean (samples) | missed | accuracy | best shift | accuracy moved earlier by it |")
    print("|---|---|---:|---:|---|---:|---:|---:|---:|")
    for row in a.rows:
        if row not in weights:
            print(f"{row}: no fold weights in {a.runs}", file=sys.stderr)
            continue
        r = record["rows"][row] = row_report(weights[row], a.data, log=lambda m: print(m, file=sys.stderr))
        print(
            f"| {row} | {', '.join(map(str, r['folds']))} | {r['trials']} | {r['changes']} | "
            f"{r['lag_median']:.0f} / {r['lag_mean']:.1f} | {100 * r['missed']:.0f}% | {r['accuracy']:.1f} | "
            f"{r['best_shift']} | {r['accuracy_at_best_shift']:.1f} |"
        )
    write_record(a.json, record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
