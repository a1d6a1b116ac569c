"""Training of MRG-Net and its ablations on JIGSAWS: batches, class weights, the optimiser and
checkpoints. A run saves a checkpoint every CHECKPOINT_EVERY epochs under runs/, and one cut off
goes on from its last one with the same result as an unbroken run. Labelling a trial is
tools/inference.py's; LOUO folds, validation runs and their records are tools/fold_runs.py's.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import jigsaws
from .model import TIME_MULTIPLE, ModelConfig, MRGNet
from .recipe import PAPER, Recipe, smoothing_loss, smoothing_pairs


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
        left = np.zeros((n, t_pad, trials[0].left.shape[1]), np.float32)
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


def class_counts(trials: list[jigsaws.Trial], classes: int) -> np.ndarray:
    """How many of the trials' frames each class labels."""
    return np.bincount(np.concatenate([t.labels for t in trials]), minlength=classes).astype(np.float64)


def class_weights(trials: list[jigsaws.Trial], classes: int) -> torch.Tensor:
    """Inverse frequency, normalised to mean 1 over the classes present (absent classes: 0)."""
    counts = class_counts(trials, classes)
    w = np.where(counts > 0, counts.sum() / (np.count_nonzero(counts) * np.maximum(counts, 1)), 0.0)
    return torch.tensor(w, dtype=torch.float32)


def class_prior(trials: list[jigsaws.Trial], classes: int) -> np.ndarray:
    """Each class's share of the trials' frames, add-one smoothed so that a class absent from
    them has a finite log (recipe field `prior_adjust`)."""
    counts = class_counts(trials, classes)
    return (counts + 1) / (counts.sum() + classes)


def adjust_priors(models: list[MRGNet], prior: np.ndarray, tau: float) -> list[MRGNet]:
    """Copies of `models` whose logits are less `tau` * log(prior): the shift folded into each
    one's output bias, so a saved file carries it and the engine needs nothing new."""
    out = []
    for m in models:
        m = copy.deepcopy(m)
        with torch.no_grad():
            m.fc.bias -= torch.from_numpy(tau * np.log(prior)).to(m.fc.bias)
        out.append(m)
    return out


def accumulate_batch(model: MRGNet, batch: list[jigsaws.Trial], weights: torch.Tensor, recipe: Recipe, norm: dict | None, device) -> float:
    """Backpropagate the batch's loss (cross entropy with the given class weights, mean over its frames,
    with a teacher mixed with `distill_loss`'s mean over them as the recipe's `distill_weight`
    says, plus the smoothing term, mean over its neighbouring pairs) trial by trial, adding up gradients.
    The same gradient as one padded batch, without computing the padding, which adds about half
    to a random batch of 8: about 1.2x faster on one CPU thread (docs/model.md). Returns the loss."""
    future = model.cfg.future
    lengths = torch.tensor([len(t.labels) for t in batch])
    # With a look-ahead, the labels that are targets: all but each trial's last `future`.
    labels = torch.from_numpy(np.concatenate([t.labels[: max(len(t.labels) - future, 0)] for t in batch]))
    ce_denominator = float(weights.cpu()[labels].sum())
    pairs = smoothing_pairs(lengths, weights.numel())
    alpha = recipe.distill_weight
    total = 0.0
    for trial in batch:
        b = batch_tensors([trial], norm, device)
        logits = model(b["video"], b["left"], b["right"], b["lengths"])
        loss = F.cross_entropy(logits.flatten(0, 1), shifted(b["labels"], b["lengths"], future).flatten(), weight=weights, ignore_index=IGNORE, reduction="sum") / ce_denominator
        if alpha:
            loss = (1 - alpha) * loss + alpha * distill_loss(logits[0, : len(trial.labels)], trial, recipe.distill_temperature, device) / len(labels)
        if recipe.smooth_weight and pairs:
            loss = loss + recipe.smooth_weight * smoothing_loss(logits, b["lengths"], recipe.smooth_tau, reduction="sum") / pairs
        loss.backward()
        total += float(loss.detach())
    return total


def distill_loss(logits: torch.Tensor, trial: jigsaws.Trial, temperature: float, device) -> torch.Tensor:
    """T^2 times the KL divergence of the model's class probabilities from the teacher's, both
    at temperature T, summed over the trial's samples (`Recipe.distill_weight`); logits [T, C].
    T^2 keeps the gradient's scale as T changes (Hinton et al., 2015)."""
    teacher = torch.from_numpy(teacher_rows(trial)).to(device)
    if teacher.shape != logits.shape or not torch.isfinite(teacher).all():
        raise ValueError(f"trial {trial.name}: the teacher's logits (shape {tuple(teacher.shape)}) must be finite, one row per model output (shape {tuple(logits.shape)})")
    t = temperature
    return F.kl_div(F.log_softmax(logits / t, dim=1), F.log_softmax(teacher / t, dim=1), log_target=True, reduction="sum") * t * t


def teacher_fingerprint(trials: list[jigsaws.Trial]) -> str:
    """A hash of the trials' teacher logits, in order."""
    h = hashlib.sha256()
    for t in trials:
        h.update(t.name.encode())
        h.update(teacher_rows(t).tobytes())
    return h.hexdigest()


def teacher_rows(trial: jigsaws.Trial) -> np.ndarray:
    """The teacher's logits the trial carries, as contiguous float32; refused where it has none."""
    if trial.teacher is None:
        raise ValueError(f"trial {trial.name}: a distilled recipe trains on trials that carry their teacher's logits (tools/distill.py); this one has none")
    return np.ascontiguousarray(trial.teacher, dtype=np.float32)


def shifted(labels: torch.Tensor, lengths: torch.Tensor, future: int) -> torch.Tensor:
    """The targets of a model with a look-ahead of `future` steps (`ModelConfig.future`):
    output t is trained on label t - future, the first `future` outputs and the padding past
    each trial's length on none."""
    if not future:
        return labels
    out = torch.full_like(labels, IGNORE)
    out[:, future:] = labels[:, :-future]
    out[torch.arange(labels.shape[1], device=labels.device)[None, :] >= lengths[:, None]] = IGNORE
    return out


# A run saves its state every CHECKPOINT_EVERY epochs, so a run cut off (a session's end) goes on
# from there: model, optimiser, both random generators and the seconds spent, so that the
# resumed run gives the same numbers as one that was never stopped.
CHECKPOINT_EVERY = 5


def optimizer(recipe: Recipe, params) -> torch.optim.Optimizer:
    """The recipe's optimiser at its rate (the schedule sets each epoch's)."""
    if recipe.optimizer == "rmsprop":
        return torch.optim.RMSprop(params, lr=recipe.lr, alpha=0.9, eps=1e-7, weight_decay=recipe.weight_decay)
    return torch.optim.Adam(params, lr=recipe.lr, weight_decay=recipe.weight_decay)


def checkpoint_path(runs: Path, name: str) -> Path:
    return Path(runs) / "checkpoints" / f"{name}.pt"


def save_checkpoint(path: Path, state: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def normalised_key(key) -> dict | None:
    """A checkpoint's key with the fields added to the config and recipe since it was written
    at their defaults, which is what the code that wrote it ran."""
    try:
        return key | {"config": ModelConfig(**key["config"]).to_dict(), "recipe": Recipe(**key["recipe"]).to_dict()}
    except (TypeError, KeyError, ValueError):
        return None


def load_checkpoint(path: Path | None, key: dict, log) -> dict | None:
    """The saved state of the same run (same model, recipe, seed and trials), or None."""
    if path is None or not path.exists():
        return None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a torn or foreign file: start over rather than fail the queue
        log(f"    checkpoint {path} unreadable ({err}); starting from epoch 1")
        return None
    if normalised_key(state.get("key")) != key:
        log(f"    checkpoint {path} is of another run; starting from epoch 1")
        return None
    return state


@dataclasses.dataclass
class Trained:
    model: MRGNet
    # Training time over every part of a resumed run.
    seconds: float
    # None, or the epoch it went on after and the commit of the code that began it.
    resumed: dict | None = None
    # Each epoch's mean training loss, from this run's first epoch (a resumed run's are after
    # its checkpoint).
    losses: list[float] = dataclasses.field(default_factory=list)


def stretched(trial: jigsaws.Trial, stride: int, amount: float, rng: np.random.Generator) -> jigsaws.Trial:
    """`trial` as if performed at another speed: its samples `stride * f` rows apart, f drawn
    uniformly in [1 - amount, 1 + amount], from an offset drawn in [0, that step) (within the
    trial, so that one sample at least is taken)."""
    t = len(trial.labels)
    step = stride * rng.uniform(1 - amount, 1 + amount)
    offset = rng.uniform(0, min(step, t))
    rows = np.floor(np.arange(offset, t, step)).astype(np.int64)
    # Float steps can round the last row up to t.
    return trial.take(rows[rows < t])


def train_model(cfg: ModelConfig, trials, norm, seed: int, device, recipe: Recipe = PAPER, log=print, checkpoint: Path | None = None, commit: str = "") -> Trained:
    """Train from `seed`, or go on from `checkpoint` if it holds this same run; `commit` (the
    code's) is kept in the checkpoint so that a record can name both parts' code. The recipe
    sets the model's `lstm_dropout`, `arm_lstm`, `spatial_dropout` and, if it names them,
    `kernel` and the ED-TCN widths (the checkpoint's key holds them in its recipe part), and
    which samples it trains on (`sample_stride`, `random_phase`, `time_stretch`)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    # With a random phase or a time stretch each epoch draws its samples (below); the class
    # weights and the checkpoint's key come from the trials from their first sample either way.
    full = trials
    trials = [t.every(recipe.sample_stride) for t in trials]
    widths = {} if recipe.encoder is None else {"encoder": list(recipe.encoder), "decoder": list(recipe.decoder)}
    arms = {"arm_inputs": recipe.arm_inputs, "arm_dim": jigsaws.ARM_INPUTS[recipe.arm_inputs]}
    model = MRGNet(dataclasses.replace(cfg, lstm_dropout=recipe.lstm_dropout, arm_lstm=recipe.arm_lstm, kernel=recipe.kernel or cfg.kernel, spatial_dropout=recipe.spatial_dropout, future=recipe.future, **widths, **arms)).to(device)
    opt = optimizer(recipe, model.parameters())
    weights = (class_weights(trials, cfg.num_classes) if recipe.class_weights else torch.ones(cfg.num_classes)).to(device)
    use_norm = norm if cfg.uses_kinematics else None
    epochs = recipe.epochs
    key = {"config": cfg.to_dict(), "recipe": recipe.to_dict(), "seed": seed, "trials": [t.name for t in trials]}
    if recipe.distill_weight:
        # A checkpoint resumes only with the same teacher's logits (a teacher trained again
        # elsewhere could give others).
        key["teacher"] = teacher_fingerprint(full)
    first, spent, resumed, losses = 1, 0.0, None, []
    state = load_checkpoint(checkpoint, key, log)
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        first, spent = state["epoch"] + 1, state["seconds"]
        resumed = {"after_epoch": state["epoch"], "begun_by_commit": state["commit"]}
        commit = state["commit"]
        log(f"    resumed from {checkpoint} after epoch {state['epoch']}")
    for epoch in range(first, epochs + 1):
        start = time.perf_counter()
        for group in opt.param_groups:
            group["lr"] = recipe.lr_at(epoch - 1)
        model.train()
        order = rng.permutation(len(trials))
        if recipe.time_stretch:
            trials = [stretched(t, recipe.sample_stride, recipe.time_stretch, rng) for t in full]
        elif recipe.random_phase:
            phase = rng.integers(recipe.sample_stride, size=len(full))
            trials = [t.every(recipe.sample_stride, int(p)) for t, p in zip(full, phase)]
        total, frames = 0.0, 0
        for i in range(0, len(order), recipe.batch_size):
            batch = [trials[j] for j in order[i : i + recipe.batch_size]]
            opt.zero_grad()
            batch_loss = accumulate_batch(model, batch, weights, recipe, use_norm, device)
            if recipe.clip_norm:
                torch.nn.utils.clip_grad_norm_(model.parameters(), recipe.clip_norm)
            opt.step()
            n = sum(len(t.labels) for t in batch)
            total += batch_loss * n
            frames += n
        spent += time.perf_counter() - start
        losses.append(total / frames)
        if epoch == 1 or epoch % 10 == 0 or epoch == epochs:
            log(f"    epoch {epoch:3d}/{epochs}  loss {total / frames:.4f}  {time.perf_counter() - start:.1f} s/epoch")
        if checkpoint is not None and epoch % CHECKPOINT_EVERY == 0 and epoch < epochs:
            save_checkpoint(
                checkpoint,
                {
                    "key": key,
                    "epoch": epoch,
                    "seconds": spent,
                    "commit": commit,
                    "model": model.state_dict(),
                    "optimizer": opt.state_dict(),
                    "numpy_rng": rng.bit_generator.state,
                    "torch_rng": torch.get_rng_state(),
                },
            )
    return Trained(model, spent, resumed, losses)


def set_threads(n: int) -> None:
    """Training's thread count (tools/pin.py): the records ran at 1, but for the paper recipe's
    rows trained first (seed 0 of each variant, and MRG-Net's seed 1 on fold 7), at 2 (each
    record's device field says so)."""
    if n < 1:
        raise ValueError(f"--threads must be at least 1, got {n}")
    torch.set_num_threads(n)


def log_stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
