"""Engine vs PyTorch on real data: run `mrgnet predict` and the reference model on the same
trials with the same weights, and compare sample by sample."""

from __future__ import annotations

import csv
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from . import export
from .metrics import trial_metrics
from .fold_runs import weights_norm, weights_test_trials
from .inference import held, merge_short, nearest, predict_ensemble, speed_probs
from .train import pick_device


def compare(weights: Path, root: Path, split: int, engine: Path, device: str = "cpu", log=print) -> dict:
    """The engine against PyTorch on fold `split`'s test trials (an ensemble's file: its
    members' mean probabilities, with `speeds` over every member's run at each; a file with
    `min_segment`: the labels merged from them)."""
    members, cfg = export.load_members(weights)
    dev = pick_device(device)
    for m in members:
        m.to(dev)
    vocab = cfg["gestures"]
    test, skipped = weights_test_trials(root, split, cfg)
    norm = weights_norm(members[0], cfg)
    total = same = 0
    max_prob_diff = 0.0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        # The engine takes every stride-th sample of the features, as the model was trained;
        # labels are compared there (or at every row, below), metrics at every sample, as
        # training scores them.
        stride = export.sample_stride(cfg)
        # With upsample nearest the engine gives every row the nearest sample's outputs.
        every_row = export.upsample(cfg) == "nearest"
        for full in test:
            t = full.every(stride)
            out = Path(tmp) / t.name
            cmd = [str(engine), "predict", "--weights", str(weights), "--data", str(root), "--trial", t.name, "--split", str(split), "--out", str(out)]
            subprocess.run(cmd, check=True, capture_output=True, text=True)
            with open(out / "predictions.csv") as f:
                rec = list(csv.DictReader(f))
            engine_labels = np.array([vocab.index(r["gesture"]) for r in rec])
            engine_probs = np.array([[float(r[f"p_{g}"]) for g in vocab] for r in rec])
            if len(export.speeds(cfg)) > 1:
                torch_probs = speed_probs(members, full, norm, dev, stride, export.speeds(cfg))
                torch_labels = torch_probs.argmax(axis=1)
            else:
                torch_labels, torch_probs = predict_ensemble(members, t, norm, dev)
            if export.min_segment(cfg) > 1:
                torch_labels = merge_short(torch_labels, torch_probs, export.min_segment(cfg))
            n = len(full.labels)
            if every_row:
                pick = nearest(np.arange(len(torch_labels)), stride, n)
                torch_labels, torch_probs = torch_labels[pick], torch_probs[pick]
            n_same = int((engine_labels == torch_labels).sum())
            total += len(torch_labels)
            same += n_same
            max_prob_diff = max(max_prob_diff, float(np.abs(engine_probs - torch_probs).max()))
            if every_row:
                me, mt = trial_metrics(engine_labels, full.labels), trial_metrics(torch_labels, full.labels)
            else:
                me, mt = trial_metrics(held(engine_labels, stride, n), full.labels), trial_metrics(held(torch_labels, stride, n), full.labels)
            rows.append((t.name, me, mt, n_same, len(torch_labels)))
    log(f"{'trial':<16} {'engine acc':>10} {'torch acc':>10} {'engine edit':>11} {'torch edit':>10} {'same labels':>14}")
    for name, me, mt, n, tot in rows:
        log(f"{name:<16} {me['accuracy']:10.2f} {mt['accuracy']:10.2f} {me['edit']:11.2f} {mt['edit']:10.2f} {n:>7}/{tot:<6}")
    log(f"identical predictions: {same}/{total} = {100 * same / total:.3f}%; max |prob difference| {max_prob_diff:.2e}")
    if skipped:
        log(f"(no kinematics, skipped: {', '.join(skipped)})")
    return {"same": same, "total": total, "max_prob_diff": max_prob_diff}
