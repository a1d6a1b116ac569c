"""A distilled recipe's teacher (recipe field `distill_weight`): an offline model trained on the
student's own training trials, whose logits at every sample of each of those trials the
student's loss takes (`train.distill_loss`). The teacher sees the samples after each one, which
a causal student cannot: what it passes on is how the gestures it knows from the whole trial
look from the part of it before each sample."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from . import export, jigsaws
from .inference import predict
from .recipe import Recipe

# The teacher's seed: one teacher per fold, whichever the student's seed (an ensemble's members
# share it), as seed 0 is the one every declared recipe's rows have.
TEACHER_SEED = 0


def teacher_of(recipe: Recipe, variant: str) -> tuple[Recipe, str]:
    """The declared recipe and variant of `recipe`'s teacher, which the callers train offline (a
    causal teacher would pass on nothing a causal student lacks). It must train on its own: a
    single model, nothing done after its outputs, no teacher of its own."""
    from .recipe_index import get

    teacher = get(recipe.teacher)
    if teacher.members != 1 or teacher.post_processed or teacher.distill_weight or teacher.future:
        raise ValueError(f"recipe {recipe.name}: its teacher {teacher.name} must be a single model trained on its own, with nothing done after its outputs")
    # It labels the student's trials, read with the student's arm inputs.
    if teacher.arm_inputs != recipe.arm_inputs:
        raise ValueError(f"recipe {recipe.name}: its teacher {teacher.name} takes arm inputs {teacher.arm_inputs}, the student {recipe.arm_inputs}")
    return teacher, recipe.teacher_variant or variant


def teacher_logits(model, trial: jigsaws.Trial, norm: dict | None, device, stride: int) -> np.ndarray:
    """[T, classes] the teacher's logits at every sample of `trial`: at a sample stride k it
    runs k times, from offsets 0 to k - 1, so that every sample is one it took (as the recipe
    field `upsample` "phases" does), each at the rate it was trained at."""
    n = len(trial.labels)
    out = None
    for phase in range(min(stride, n)):
        _, logits = predict(model, trial.every(stride, phase), norm, device)
        if out is None:
            # NaN until a phase fills it: a sample no phase took would fail the loss, not train on noise.
            out = np.full((n, logits.shape[1]), np.nan, np.float32)
        out[phase::stride] = logits
    return out


def taught(trials: list[jigsaws.Trial], weights: Path, vocab: list[str], device) -> list[jigsaws.Trial]:
    """`trials`, each carrying the logits at its every sample of the teacher in `weights`."""
    from .fold_runs import weights_norm  # fold_runs calls this module

    model, cfg = export.load(weights)
    if list(cfg["gestures"]) != list(vocab):
        raise ValueError(f"{weights}: the teacher's gestures {cfg['gestures']} are not the student's {vocab}")
    model.to(device)
    norm = weights_norm(model, cfg)
    stride = export.sample_stride(cfg)
    return [dataclasses.replace(t, teacher=teacher_logits(model, t, norm, device, stride)) for t in trials]


def provenance(teacher: Recipe, variant: str, weights: Path, record: dict | None = None) -> dict:
    """What a distilled run's record and weights say of their teacher: its file and that file's
    hash, and of its run's record, where it has one, the code and the scores on the users it
    was scored on (a file trained again for its weights may not reproduce them: the hash says
    which file it was)."""
    scored = {} if record is None else {"commit": record.get("commit"), "mean": record.get("mean")}
    # The file's hash names the weights used, also where they were trained again after the record.
    digest = hashlib.sha256(weights.read_bytes()).hexdigest()
    return {"teacher": {"recipe": teacher.name, "variant": variant, "seed": TEACHER_SEED, "file": weights.name, "sha256": digest} | scored}
