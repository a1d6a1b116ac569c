"""LOUO training and evaluation of MRG-Net and its ablations on JIGSAWS.

Each finished fold writes results/<variant>/seed<s>/split_<k>.json (metrics per trial, wall
time, device, epochs, seed); a run skips folds whose file exists, so a table can be built over
several runs. Fold weights go to runs/ (not committed).
"""

from __future__ import annotations

import json
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import export, jigsaws
from .metrics import mean_std, trial_metrics
from .model import TIME_MULTIPLE, ModelConfig, MRGNet

IGNORE = -100


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def arm_inputs(trial: jigsaws.Trial, norm: dict) -> tuple[np.ndarray, np.ndarray]:
    def z(x, arm):
        return ((x - np.asarray(norm[f"{arm}_mean"])) / np.asarray(norm[f"{arm}_std"])).astype(np.float32)

    return z(trial.left, "left"), z(trial.right, "right")


def batch_tensors(trials: list[jigsaws.Trial], norm: dict | None, device) -> dict:
    """Pad trials to a common length (a multiple of 8) with per-trial lengths."""
    t_max = max(len(t.labels) for t in trials)
    t_pad = -(-t_max // TIME_MULTIPLE) * TIME_MULTIPLE
    n = len(trials)
    video = np.zeros((n, t_pad, trials[0].video.shape[1]), np.float32)
    labels = np.full((n, t_pad), IGNORE, np.int64)
    left = right = None
    if norm is not None:
        left = np.zeros((n, t_pad, jigsaws.ARM_FEATURES), np.float32)
        right = np.zeros_like(left)
    for i, t in enumerate(trials):
        length = len(t.labels)
        video[i, :length] = t.video
        labels[i, :length] = t.labels
        if norm is not None:
            left[i, :length], right[i, :length] = arm_inputs(t, norm)

    def dev(a):
        return None if a is None else torch.from_numpy(a).to(device)

    return {
        "video": dev(video),
        "left": dev(left),
        "right": dev(right),
        "labels": dev(labels),
        "lengths": torch.tensor([len(t.labels) for t in trials], device=device),
    }


def class_weights(trials: list[jigsaws.Trial], classes: int) -> torch.Tensor:
    """Inverse frequency, normalised to mean 1 over the classes present (absent classes: 0)."""
    counts = np.bincount(np.concatenate([t.labels for t in trials]), minlength=classes).astype(np.float64)
    w = np.where(counts > 0, counts.sum() / (np.count_nonzero(counts) * np.maximum(counts, 1)), 0.0)
    return torch.tensor(w, dtype=torch.float32)


def predict(model: MRGNet, trial: jigsaws.Trial, norm: dict | None, device) -> tuple[np.ndarray, np.ndarray]:
    """Labels and logits of one trial, run alone (as the engine runs it)."""
    model.eval()
    b = batch_tensors([trial], norm, device)
    t = len(trial.labels)
    with torch.inference_mode():
        logits = model(b["video"][:, :t], None if norm is None else b["left"][:, :t], None if norm is None else b["right"][:, :t])
    logits = logits[0].float().cpu().numpy()
    return logits.argmax(axis=1), logits


def train_model(cfg: ModelConfig, trials, norm, epochs: int, seed: int, device, batch_size: int = 8, lr: float = 5e-3, weight_decay: float = 5e-4, log=print) -> MRGNet:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = MRGNet(cfg).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    weights = class_weights(trials, cfg.num_classes).to(device)
    use_norm = norm if cfg.uses_kinematics else None
    for epoch in range(1, epochs + 1):
        start = time.perf_counter()
        model.train()
        order = rng.permutation(len(trials))
        total, frames = 0.0, 0
        for i in range(0, len(order), batch_size):
            b = batch_tensors([trials[j] for j in order[i : i + batch_size]], use_norm, device)
            logits = model(b["video"], b["left"], b["right"], b["lengths"])
            loss = F.cross_entropy(logits.flatten(0, 1), b["labels"].flatten(), weight=weights, ignore_index=IGNORE)
            opt.zero_grad()
            loss.backward()
            opt.step()
            n = int((b["labels"] != IGNORE).sum())
            total += float(loss.detach()) * n
            frames += n
        if epoch == 1 or epoch % 10 == 0 or epoch == epochs:
            log(f"    epoch {epoch:3d}/{epochs}  loss {total / frames:.4f}  {time.perf_counter() - start:.1f} s/epoch")
    return model


def tool_commit() -> str:
    """The repository's commit (with -dirty for local changes), so a record names its code."""
    try:
        p = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return p.stdout.strip() if p.returncode == 0 and p.stdout.strip() else "unknown"


# Fold weights of a LOUO run, runs/<variant>_seed<s>_split<k>.safetensors (not committed).
FOLD_WEIGHTS = re.compile(r"^(?P<variant>[a-z_]+)_seed(?P<seed>\d+)_split(?P<split>\d+)\.safetensors$")


def fold_weights_path(runs: Path, name: str, seed: int, split: int) -> Path:
    return Path(runs) / f"{name}_seed{seed}_split{split}.safetensors"


def weights_test_trials(root: Path, split: int, cfg: dict) -> tuple[list[jigsaws.Trial], list[str]]:
    """Fold `split`'s test trials for a weights file (and the names skipped), read by the
    engine's rule: the weights' own features if recorded, else the fold's; labels in the
    weights' gesture order."""
    _, test, skipped = jigsaws.load_fold(root, split, cfg["gestures"], features_split=jigsaws.features_split_of(cfg))
    return test, skipped


def weights_norm(model: MRGNet, cfg: dict) -> dict | None:
    """The arm-input normalisation a loaded model needs (None without kinematics)."""
    return cfg["normalisation"] if model.cfg.uses_kinematics else None


def result_path(results: Path, variant: str, seed: int, split: int, causal: bool) -> Path:
    name = variant + ("_causal" if causal else "")
    return Path(results) / name / f"seed{seed}" / f"split_{split}.json"


def run_fold(root: Path, split: int, variant: str, seed: int, epochs: int, device, results: Path, runs: Path, causal: bool = False, log=print) -> dict | None:
    out = result_path(results, variant, seed, split, causal)
    if out.exists():
        log(f"  split {split}: done already ({out}), skipped")
        return json.loads(out.read_text())
    vocab = jigsaws.vocabulary(root)
    cfg = ModelConfig(variant=variant, num_classes=len(vocab), causal=causal)
    # Every variant trains and tests on the trials with both modalities, so rows compare.
    train, test, skipped = jigsaws.load_fold(root, split, vocab)
    norm = jigsaws.normalisation(train)
    log(f"  split {split}: {len(train)} training, {len(test)} test trials (no kinematics, skipped: {skipped or 'none'})")
    start = time.perf_counter()
    model = train_model(cfg, train, norm, epochs, seed, device, log=log)
    train_s = time.perf_counter() - start
    per_trial = {}
    for t in test:
        pred, _ = predict(model, t, norm if cfg.uses_kinematics else None, device)
        per_trial[t.name] = trial_metrics(pred, t.labels)
    record = {
        "variant": variant,
        "causal": causal,
        "split": split,
        "seed": seed,
        "epochs": epochs,
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else f"cpu ({platform.processor() or platform.machine()}, {torch.get_num_threads()} threads)",
        "torch": torch.__version__,
        "commit": tool_commit(),
        "train_seconds": round(train_s, 1),
        "seconds_per_epoch": round(train_s / max(epochs, 1), 2),
        "skipped_trials": skipped,
        "trials": per_trial,
        "mean": {k: v[0] for k, v in mean_std(list(per_trial.values())).items()},
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=1) + "\n")
    runs.mkdir(parents=True, exist_ok=True)
    export.save(model, fold_weights_path(runs, out.parent.parent.name, seed, split), vocab, norm, {"trained_on": f"split {split} train", "features": f"split_{split}", "epochs": epochs, "seed": seed})
    m = record["mean"]
    log(f"  split {split}: accuracy {m['accuracy']:.1f}  edit {m['edit']:.1f}  F1@50 {m['f1_50']:.1f}  ({train_s:.0f} s)")
    return record


def train_all_trials(root: Path, out: Path, epochs: int, seed: int, device, features_split: int = 1, log=print) -> None:
    """The shipped default: MRG-Net trained on every trial with both modalities."""
    vocab = jigsaws.vocabulary(root)
    feats = jigsaws.load_features(root, features_split)
    trials = [jigsaws.load_trial(root, n, feats, vocab) for n in sorted(feats)]
    skipped = [t.name for t in trials if not t.has_kinematics]
    trials = [t for t in trials if t.has_kinematics]
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(num_classes=len(vocab))
    log(f"training on {len(trials)} trials (features of split {features_split}; skipped {skipped})")
    model = train_model(cfg, trials, norm, epochs, seed, device, log=log)
    export.save(model, out, vocab, norm, {"trained_on": f"all {len(trials)} trials with kinematics", "features": f"split_{features_split}", "epochs": epochs, "seed": seed})
    log(f"wrote {out}")


def log_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
