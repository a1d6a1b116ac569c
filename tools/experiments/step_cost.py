"""What one training step costs on this CPU, the figures docs/model.md quotes.

On fold 1's training trials: their lengths, how much a random batch of 8 would be padded, and
the time of one batch of 8 (forward and backward, MRG-Net as in the paper, the paper's loss)
three ways: trial by trial as training runs it, as one padded batch, and trial by trial with
PyTorch's own conv1d backward instead of `_CpuConv1d`. Medians of `--repeats` runs, taken in
one run and alternating, so a slow phase of a noisy machine hits all three.

    python -m tools.experiments.step_cost [--repeats 5]
    OMP_NUM_THREADS=1 python -m tools.experiments.step_cost   # one thread, as the training lanes run

Pause other work first: the timings share the CPU with whatever else runs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .. import jigsaws, model
from ..model import TIME_MULTIPLE, ModelConfig, MRGNet
from ..recipe import PAPER
from ..train import IGNORE, accumulate_batch, batch_tensors, class_weights


def padded_step(net: MRGNet, batch, weights: torch.Tensor, norm: dict) -> None:
    b = batch_tensors(batch, norm, "cpu")
    logits = net(b["video"], b["left"], b["right"], b["lengths"])
    F.cross_entropy(logits.flatten(0, 1), b["labels"].flatten(), weight=weights, ignore_index=IGNORE).backward()


def stock_conv_forward(self, x):
    return nn.Conv1d.forward(self, F.pad(x, self.pad))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m tools.experiments.step_cost")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)
    root = jigsaws.DEFAULT_ROOT
    vocab = jigsaws.vocabulary(root)
    train, _, _ = jigsaws.load_fold(root, 1, vocab)
    lengths = np.array([len(t.labels) for t in train])
    rng = np.random.default_rng(0)
    pads = []
    for _ in range(1000):
        chosen = lengths[rng.choice(len(train), 8, replace=False)]
        padded = 8 * -(-chosen.max() // TIME_MULTIPLE) * TIME_MULTIPLE
        pads.append((padded - chosen.sum()) / chosen.sum())
    print(f"fold 1: {len(train)} training trials of {lengths.min()} to {lengths.max()} samples; "
          f"a random batch of 8 padded to its longest adds {100 * np.mean(pads):.0f}% to its real samples (mean of 1000 batches)")

    torch.manual_seed(0)
    net = MRGNet(ModelConfig(num_classes=len(vocab)))
    net.train()
    norm = jigsaws.normalisation(train)
    weights = class_weights(train, len(vocab))
    batch = [train[i] for i in rng.choice(len(train), 8, replace=False)]
    own_forward = model.TemporalConv.forward

    def per_trial():
        accumulate_batch(net, batch, weights, PAPER, norm, "cpu")

    def stock_per_trial():
        model.TemporalConv.forward = stock_conv_forward
        try:
            accumulate_batch(net, batch, weights, PAPER, norm, "cpu")
        finally:
            model.TemporalConv.forward = own_forward

    ways = {"trial by trial (as training runs)": per_trial, "one padded batch": lambda: padded_step(net, batch, weights, norm),
            "trial by trial, stock conv1d backward": stock_per_trial}
    times = {name: [] for name in ways}
    for _ in range(a.repeats):
        for name, step in ways.items():
            net.zero_grad()
            start = time.perf_counter()
            step()
            times[name].append(time.perf_counter() - start)
    print(f"one batch of 8 trials ({sum(len(t.labels) for t in batch)} samples), forward + backward, {torch.get_num_threads()} threads, median of {a.repeats}:")
    for name, ts in times.items():
        print(f"  {name:<40} {np.median(ts):6.2f} s  (min {min(ts):.2f}, max {max(ts):.2f})")


if __name__ == "__main__":
    main()
