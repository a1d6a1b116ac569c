"""How well each graph fits a small training set: causal ED-TCNs against offline ones.

Trains one configuration on 7 Suturing trials (every 6th of the sorted features, those with
kinematics) for 60 epochs, seed 0, and prints the training loss at epochs 1, 10, 20, ..., 60.
It measured, on 2026-12-17 (1 thread), why the zero-delay model with the arm LSTMs at the
bottleneck did not fit its training trials (weights/README.md):

    python -m tools.experiments.causal_fit zd_mid     # 1.36 at epoch 60
    python -m tools.experiments.causal_fit off_mid    # 0.80
    python -m tools.experiments.causal_fit causal_mid # 1.32 (delay up to 7 samples)
    python -m tools.experiments.causal_fit zd_par     # 0.77 (the arm LSTMs beside, full rate)
    python -m tools.experiments.causal_fit vis_off    # 1.29 (video ED-TCN alone)
    python -m tools.experiments.causal_fit vis_zd     # 1.69
    python -m tools.experiments.causal_fit vis_causal # 1.70 (delay up to 7 samples)
    python -m tools.experiments.causal_fit vis_zd_paper # 1.63 (the paper's recipe: no smoothing, constant rate)
    python -m tools.experiments.causal_fit vis_off_k9 # 1.19 (kernel 9 instead of 51)
    python -m tools.experiments.causal_fit vis_zd_k9  # 1.21

So the causal ED-TCN fits as the offline one does with kernel 9, not with the paper's 51.
Each takes 1 to 7 minutes on one CPU thread.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import torch

from .. import jigsaws
from ..model import ModelConfig
from ..recipe import PAPER
from ..recipe_index import get
from ..train import train_model

EPOCHS = 60
MID = dataclasses.replace(get("smooth_cosine_lstmdrop_mid"), epochs=EPOCHS)
PAR = dataclasses.replace(get("smooth_cosine_lstmdrop"), epochs=EPOCHS)
ZERO_DELAY = dict(causal=True, zero_delay=True)
CONFIGS = {
    "off_mid": ({}, MID),
    "zd_mid": (ZERO_DELAY, MID),
    "causal_mid": (dict(causal=True), MID),
    "zd_par": (ZERO_DELAY, PAR),
    "vis_off": (dict(variant="pure_vis"), PAR),
    "vis_zd": (dict(variant="pure_vis", **ZERO_DELAY), PAR),
    "vis_causal": (dict(variant="pure_vis", causal=True), PAR),
    "vis_zd_paper": (dict(variant="pure_vis", **ZERO_DELAY), dataclasses.replace(PAPER, epochs=EPOCHS)),
    "vis_off_k9": (dict(variant="pure_vis", kernel=9), PAR),
    "vis_zd_k9": (dict(variant="pure_vis", kernel=9, **ZERO_DELAY), PAR),
}


def main(name: str) -> None:
    root = jigsaws.DEFAULT_ROOT
    vocab = jigsaws.vocabulary(root)
    feats = jigsaws.load_features(root, 1)
    trials = [jigsaws.load_trial(root, n, feats, vocab) for n in sorted(feats)[:40:6]]
    trials = [t for t in trials if t.has_kinematics]
    kw, recipe = CONFIGS[name]
    logs: list[str] = []
    start = time.time()
    train_model(ModelConfig(num_classes=len(vocab), **kw), trials, jigsaws.normalisation(trials), 0, torch.device("cpu"), recipe, log=logs.append)
    losses = [line.split("loss")[1].split()[0] for line in logs if "loss" in line]
    print(f"{name}: {len(trials)} trials, training loss at epochs 1, 10, ..., {EPOCHS}: {' '.join(losses)} ({time.time() - start:.0f} s)")


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in CONFIGS:
        sys.exit(f"usage: python -m tools.experiments.causal_fit {{{','.join(CONFIGS)}}}")
    main(sys.argv[1])
