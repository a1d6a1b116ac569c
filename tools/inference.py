"""Labelling a trial with trained models: class probabilities, the recipe's inference settings
(a sampling phase's mean, other speeds, an ensemble's mean) and the merge of short segments."""

from __future__ import annotations

import numpy as np
import torch

from . import jigsaws
from .model import MRGNet
from .delay import delay_filter
from .recipe import NO_DELAY
from .train import batch_tensors


def predict(model: MRGNet, trial: jigsaws.Trial, norm: dict | None, device) -> tuple[np.ndarray, np.ndarray]:
    """Labels and logits of one trial, run alone (as the engine runs it)."""
    model.eval()
    b = batch_tensors([trial], norm, device)
    t = len(trial.labels)
    with torch.inference_mode():
        logits = model(b["video"][:, :t], None if norm is None else b["left"][:, :t], None if norm is None else b["right"][:, :t])
    logits = logits[0].float().cpu().numpy()
    if model.cfg.future:
        # Sample j's label is the output `future` steps later; the last ones take the last.
        logits = logits[np.minimum(np.arange(t) + model.cfg.future, t - 1)]
    return logits.argmax(axis=1), logits


def held(labels: np.ndarray, stride: int, n: int) -> np.ndarray:
    """`n` samples' labels from the labels of every `stride`-th: each sample gets the label of
    the last one taken at or before it, as the engine's segments hold a label until the next."""
    return np.repeat(labels, stride)[:n]


def nearest(labels: np.ndarray, stride: int, n: int) -> np.ndarray:
    """`n` samples' labels from the labels of every `stride`-th: each sample gets the label of
    the nearest one taken, the later of two as near."""
    return labels[np.minimum((np.arange(n) + stride // 2) // stride, len(labels) - 1)]


def merge_short(labels: np.ndarray, probs: np.ndarray, min_len: int) -> np.ndarray:
    """`labels` with every segment shorter than `min_len` samples relabelled (recipe field
    `min_segment`): the shortest first (the earliest of equals), with the label of the
    neighbour whose class has the larger sum of `probs` over the segment's samples (the left
    one of equals); a trial's first and last segments have one neighbour. Each step leaves a
    segment fewer, so it ends; one segment is left as it is, however short."""
    out = np.array(labels, copy=True)
    while True:
        starts = np.flatnonzero(np.r_[True, out[1:] != out[:-1]])
        ends = np.r_[starts[1:], len(out)]
        lengths = ends - starts
        short = np.flatnonzero(lengths < min_len)
        if len(starts) < 2 or not len(short):
            return out
        i = short[np.argmin(lengths[short])]
        s, e = starts[i], ends[i]
        sides = ([out[s - 1]] if i > 0 else []) + ([out[e]] if i + 1 < len(starts) else [])
        out[s:e] = sides[int(np.argmax([probs[s:e, c].sum() for c in sides]))]


def phase_mean(probs: list[np.ndarray], k: int, n: int) -> np.ndarray:
    """Labels of `n` samples from the class probabilities of a model at stride `k` run from each
    phase: `probs[p][j]` is sample p + k j's (a trial shorter than k has fewer phases). Each
    sample takes the mean over the k samples nearest it, one per phase: itself, (k - 1) // 2
    before and k // 2 after, fewer at a trial's ends."""
    every = np.empty((n, probs[0].shape[1]), dtype=np.float64)
    for p, pr in enumerate(probs):
        every[p::k] = pr
    sums = np.concatenate([np.zeros((1, every.shape[1])), np.cumsum(every, axis=0)])
    t = np.arange(n)
    lo, hi = np.maximum(t - (k - 1) // 2, 0), np.minimum(t + k // 2 + 1, n)
    return ((sums[hi] - sums[lo]) / (hi - lo)[:, None]).argmax(axis=1)


def speed_rows(n: int, step: float) -> np.ndarray:
    """The rows a model whose samples are `step` rows apart takes from a trial of `n` rows, from
    row 0 (`time_stretch`'s rows, `stretched`, from offset 0)."""
    rows = np.floor(np.arange(0.0, n, step)).astype(np.int64)
    return rows[rows < n]


def nearest_samples(taken: np.ndarray, at: np.ndarray) -> np.ndarray:
    """For each row in `at`, the index of the row in `taken` (increasing) nearest it, the later
    of two as near (as `nearest` upsamples)."""
    hi = np.minimum(np.searchsorted(taken, at, side="left"), len(taken) - 1)
    lo = np.maximum(hi - 1, 0)
    return np.where(np.abs(taken[hi] - at) <= np.abs(at - taken[lo]), hi, lo)


def speed_probs(members: list[MRGNet], trial: jigsaws.Trial, norm: dict | None, device, stride: int, speeds: tuple[float, ...], run=None) -> np.ndarray:
    """Class probabilities at every `stride`-th sample of `trial` (recipe field `speeds`): the
    mean over each member run at each speed f, on the samples `stride * f` rows apart from row
    0, of the probabilities of its sample nearest each (at f = 1, the sample itself). `run`
    runs one member on one trial, as `predict` (tools/bench.py passes ONNX Runtime's)."""
    run = run or predict
    own = np.arange(0, len(trial.labels), stride)
    probs = []
    for m in members:
        for f in speeds:
            rows = own if f == 1.0 else speed_rows(len(trial.labels), stride * f)
            logits = run(m, trial.take(rows), norm, device)[1]
            probs.append(torch.softmax(torch.from_numpy(logits).double(), dim=1)[nearest_samples(rows, own)])
    return torch.stack(probs).mean(dim=0).numpy()


def predict_rows(model: MRGNet | list[MRGNet], trial: jigsaws.Trial, norm: dict | None, device, stride: int = 1, upsample: str = "hold", min_segment: int = 0, speeds: tuple[float, ...] = (1.0,), run=None, delay: tuple[int, int, float] = NO_DELAY) -> np.ndarray:
    """A label for every sample of `trial` from a model that takes every `stride`-th, the
    samples it skips labelled as `upsample` says (tools/recipe.py, UPSAMPLES). A list of models
    is an ensemble (recipe field `members`): each sample's class probabilities are their mean.
    With `speeds`, that mean takes in each model's runs at those speeds (`speed_probs`). With
    `min_segment`, the labels of the samples taken go through `merge_short` first; with `delay`
    (look-ahead, window, margin), through the delay filter (tools/delay.py). `run` runs one
    member on one trial (`predict`, or another runtime's, as in tools/bench.py)."""
    run = run or predict
    members = model if isinstance(model, list) else [model]
    n = len(trial.labels)
    if delay != NO_DELAY:
        if upsample != "hold" or min_segment > 1 or len(speeds) > 1:
            raise ValueError("the delay filter is for a live model: upsample hold, no min_segment or speeds")
        if len(members) > 1:
            probs = predict_ensemble(members, trial.every(stride), norm, device, run)[1]
        else:
            logits = run(members[0], trial.every(stride), norm, device)[1]
            probs = torch.softmax(torch.from_numpy(logits).double(), dim=1).numpy()
        return held(delay_filter(probs, *delay), stride, n)
    if upsample == "phases" and stride > 1:
        if len(members) > 1 or len(speeds) > 1:
            raise ValueError("an ensemble, or a model with speeds, is run from the first phase only (upsample hold or nearest)")
        if min_segment > 1:
            raise ValueError("min_segment merges one run's segments; upsample phases labels rows from several")
        runs = [run(members[0], trial.every(stride, p), norm, device)[1] for p in range(min(stride, n))]
        return phase_mean([torch.softmax(torch.from_numpy(lg).double(), dim=1).numpy() for lg in runs], stride, n)
    if len(speeds) > 1:
        probs = speed_probs(members, trial, norm, device, stride, speeds, run)
        labels = probs.argmax(axis=1)
    elif len(members) == 1:
        labels, logits = run(members[0], trial.every(stride), norm, device)
        probs = torch.softmax(torch.from_numpy(logits).double(), dim=1).numpy() if min_segment > 1 else None
    else:
        labels, probs = predict_ensemble(members, trial.every(stride), norm, device, run)
    if min_segment > 1:
        labels = merge_short(labels, probs, min_segment)
    return nearest(labels, stride, n) if upsample == "nearest" else held(labels, stride, n)


def predict_ensemble(members: list[MRGNet], trial: jigsaws.Trial, norm: dict | None, device, run=None) -> tuple[np.ndarray, np.ndarray]:
    """Labels and class probabilities of one trial from an ensemble: the members' mean."""
    run = run or predict
    probs = [torch.softmax(torch.from_numpy(run(m, trial, norm, device)[1]).double(), dim=1) for m in members]
    mean = torch.stack(probs).mean(dim=0)
    return mean.argmax(dim=1).numpy(), mean.numpy()
