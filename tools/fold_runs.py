"""LOUO folds, validation-user runs and the all-trials models, and the records they write.

Each finished fold writes results/<variant>/seed<s>/split_<k>.json (metrics and predictions per
trial, wall time, device, epochs, seed, the tool's commit); a run skips folds whose file exists,
so a table can be built over several runs. Fold weights go to runs/ (not committed).
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import json
import os
import platform
import re
import subprocess
from pathlib import Path

import numpy as np
import torch

from . import distill, export, jigsaws, pin, predictions
from .jigsaws import user_of
from .metrics import METRICS, METRICS_VERSION, mean_std, trial_metrics
from .model import ModelConfig, MRGNet
from .recipe import NO_DELAY, PAPER, Recipe, unseen_features_split, validation_user
from .recipe_index import trained_as, training_twin
from .inference import predict_rows
from .train import adjust_priors, checkpoint_path, class_prior, train_model


# What a record's "-dirty" does not count: the records and the queue (which the lanes change
# while they run) and the pages drawn from them, none of which changes a score.
NOT_CODE = ("results", "docs")


def tool_commit(repo: Path | None = None) -> str:
    """The repository's commit (with -dirty for local changes to its code), so a record names
    its code. The tool's own is taken once per process: the code it runs is what it loaded
    first, whatever the checkout does meanwhile (a lane trains for minutes while the tree is
    edited)."""
    return loaded_commit() if repo is None else describe(repo)


@functools.cache
def loaded_commit() -> str:
    return describe(Path(__file__).parent)


def describe(repo: Path) -> str:
    def git(*args):
        return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, timeout=10)

    try:
        head = git("describe", "--always")
        changed = git("status", "--porcelain", "--untracked-files=no", "--", ".", *(f":(top,exclude){d}" for d in NOT_CODE))
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    if head.returncode or not head.stdout.strip() or changed.returncode:
        return "unknown"
    return head.stdout.strip() + ("-dirty" if changed.stdout.strip() else "")


# `--allow-dirty`: write records from a tree with uncommitted changes to tracked code.
ALLOW_DIRTY = False


def refuse_dirty() -> None:
    """Before any training: a record must name committed code (the page marks rows with
    records written otherwise, `--allow-dirty`)."""
    commit = tool_commit()
    if commit == "unknown" and not ALLOW_DIRTY:
        raise ValueError("the tool's commit cannot be read (no git, or not a checkout): a record must name its code; pass --allow-dirty to write it anyway (the page then marks the row)")
    if commit.endswith("-dirty") and not ALLOW_DIRTY:
        raise ValueError(f"the tree has uncommitted changes to tracked code ({commit}): commit them first, so that the record names its code, or pass --allow-dirty (the page then marks the row)")


# `--renew`: a LOUO record written before records kept predictions is made again from its
# fold's weights, trained again where runs/ lost them (training is deterministic under the pin),
# and replaced if those reproduce it (`renewed`).
RENEW = False
# `--replace`, with `--renew`: where the fold, trained again by committed code, does not
# reproduce its record (one written by code whose numerics have changed since), the new record
# takes its place, the old one's provenance and scores kept under `replaced` (git history keeps
# the whole of it). Never from kept weights, whose training is not known.
REPLACE = False


# What a renewed record must reproduce, per trial. F1 is not among them: the record's was
# scored by the old rule, and the renewed record's is the standard one.
REPRODUCED = ("accuracy", "edit", "segments", "true_segments")


def needs_renewal(out: Path) -> bool:
    return RENEW and out.exists() and "predictions" not in json.loads(out.read_text())


def renewed(old: dict, new: dict, retrained: bool) -> dict | None:
    """`old` with the scores, predictions and pin of `new` (scored again from weights of the
    same run, `retrained` where they were trained again rather than kept), if `new` reproduces
    every `REPRODUCED` metric that every trial of `old` has, accuracy and edit at least; the F1
    values `old` had are kept under `renewed`. None if not reproduced."""
    compared = [k for k in REPRODUCED if all(k in m for m in old["trials"].values())]
    same = bool(old["trials"]) and {"accuracy", "edit"} <= set(compared) and set(old["trials"]) == set(new["trials"]) and all(
        abs(new["trials"][n][k] - m[k]) < 1e-9 for n, m in old["trials"].items() for k in compared)
    if not same:
        return None
    before = {n: {k: m[k] for k in ("f1_10", "f1_25", "f1_50") if k in m} for n, m in old["trials"].items()}
    return old | {k: new[k] for k in ("metrics", "trials", "mean", "predictions")} | {
        "renewed": {"commit": tool_commit(), "cpu_pin": new.get("cpu_pin") or pin.settings(), "retrained": retrained, "reproduces": compared, "f1_before": before}}


# Fold weights of a LOUO run, runs/<row>_seed<s>_split<k>.safetensors (not committed), where
# <row> is the results folder's name: variant, "_causal", "@recipe" unless the paper's.
FOLD_WEIGHTS = re.compile(r"^(?P<variant>[a-z_]+(?:@[a-z0-9_]+)?)_seed(?P<seed>\d+)_split(?P<split>\d+)\.safetensors$")


def fold_weights_path(runs: Path, name: str, seed: int, split: int) -> Path:
    return Path(runs) / f"{name}_seed{seed}_split{split}.safetensors"


def weights_test_trials(root: Path, split: int, cfg: dict) -> tuple[list[jigsaws.Trial], list[str]]:
    """Fold `split`'s test trials for a weights file (and the names skipped), read by the
    engine's rule: the weights' own features if recorded, else the fold's; labels in the
    weights' gesture order."""
    _, test, skipped = jigsaws.load_fold(root, split, cfg["gestures"], features_split=jigsaws.features_split_of(cfg), arm_inputs=cfg["model"].get("arm_inputs", "euler"))
    return test, skipped


def weights_norm(model: MRGNet, cfg: dict) -> dict | None:
    """The arm-input normalisation a loaded model needs (None without kinematics)."""
    return cfg["normalisation"] if model.cfg.uses_kinematics else None


def row_name(variant: str, causal: bool, recipe: Recipe = PAPER, zero_delay: bool = False) -> str:
    """A results row's folder: the variant, `_causal` (or `_zero_delay`, causal with zero
    decision delay), and `@recipe` for any recipe but the paper's."""
    timing = "_zero_delay" if zero_delay else "_causal" if causal else ""
    return variant + timing + ("" if recipe.name == PAPER.name else f"@{recipe.name}")


def record_path(results: Path, row: str, seed: int, split: int) -> Path:
    """Where row `row`'s record of a LOUO fold and seed lives."""
    return Path(results) / row / f"seed{seed}" / f"split_{split}.json"


def result_path(results: Path, variant: str, seed: int, split: int, causal: bool, recipe: Recipe = PAPER, zero_delay: bool = False) -> Path:
    return record_path(results, row_name(variant, causal, recipe, zero_delay), seed, split)


def device_name(device) -> str:
    return torch.cuda.get_device_name(device) if device.type == "cuda" else f"cpu ({platform.processor() or platform.machine()}, {torch.get_num_threads()} threads)"


def labelled(model: MRGNet | list[MRGNet], trials: list[jigsaws.Trial], norm: dict | None, device, stride: int = 1, upsample: str = "hold", min_segment: int = 0, speeds: tuple[float, ...] = (1.0,), delay: tuple[int, int, float] = NO_DELAY) -> dict[str, np.ndarray]:
    """Each trial's labels at all its 10 Hz samples, each trial run alone as the engine runs it
    (taking every `stride`-th sample; `predict_rows`; a list of models is an ensemble)."""
    kinematics = (model[0] if isinstance(model, list) else model).cfg.uses_kinematics
    return {t.name: predict_rows(model, t, norm if kinematics else None, device, stride, upsample, min_segment, speeds, delay=delay) for t in trials}


def score(model: MRGNet | list[MRGNet], trials: list[jigsaws.Trial], norm: dict | None, device, stride: int = 1, upsample: str = "hold", min_segment: int = 0, speeds: tuple[float, ...] = (1.0,), delay: tuple[int, int, float] = NO_DELAY) -> dict:
    """Metrics per trial over all its 10 Hz samples (`labelled`)."""
    labels = labelled(model, trials, norm, device, stride, upsample, min_segment, speeds, delay)
    return {t.name: trial_metrics(labels[t.name], t.labels) for t in trials}


def scored_fields(labels: dict[str, np.ndarray], trials: list[jigsaws.Trial], vocab: list[str] | None) -> dict:
    """A record's scores and what they were computed from: per-trial metrics, their means, and
    each trial's predictions (`predictions.encode`), so that `python -m tools rescore` can
    compute every metric again from the record and the transcriptions alone."""
    per_trial = {t.name: trial_metrics(labels[t.name], t.labels) for t in trials}
    return {
        "metrics": METRICS_VERSION,
        "trials": per_trial,
        "mean": {k: v[0] for k, v in mean_std(list(per_trial.values())).items()},
        "predictions": {t.name: predictions.encode(labels[t.name], t.frames, vocab or [str(i) for i in range(1 + max(int(labels[t.name].max()), int(t.labels.max())))]) for t in trials},
    }


def train_and_score(cfg: ModelConfig, train, scored, norm, seed: int, device, recipe: Recipe, skipped: list[str], log, checkpoint: Path | None = None, vocab: list[str] | None = None) -> tuple[MRGNet, dict]:
    """Train on `train`, score `scored`: the model and the fields every run record has
    (predictions name the gestures of `vocab`, or give their indices without it)."""
    commit = tool_commit()  # the code that trains, even if the checkout moves on meanwhile
    trained = train_model(cfg, train, norm, seed, device, recipe, log=log, checkpoint=checkpoint, commit=commit)
    model, train_s = trained.model, trained.seconds
    labels = labelled(model, scored, norm, device, recipe.sample_stride, recipe.upsample, recipe.min_segment)
    return model, {
        "recipe": recipe.to_dict(),
        "seed": seed,
        "device": device_name(device),
        "torch": torch.__version__,
        "cpu_pin": pin.settings(),
        "commit": commit,
        "resumed": trained.resumed,
        "train_seconds": round(train_s, 1),
        "seconds_per_epoch": round(train_s / recipe.epochs, 2),
        "skipped_trials": skipped,
    } | scored_fields(labels, scored, vocab)


def same_scores(fresh: dict, record: dict) -> bool:
    """Whether scores made again (`score`'s, per trial) are `record`'s: the same trials, and every
    metric the record has the same; F1 only where the record scored it by the current rule (an
    older record's F1 follows another)."""
    recorded = record["trials"]
    skip = () if record.get("metrics") == METRICS_VERSION else ("f1_10", "f1_25", "f1_50")
    return set(fresh) == set(recorded) and all(
        abs(fresh[n][k] - v) < 1e-9 for n, m in recorded.items() for k, v in m.items() if k in fresh[n] and k not in skip)


def add_segment_counts(results: Path, runs: Path, root: Path, device, log=print) -> int:
    """Give the LOUO records written before segment counts were recorded their counts, from the
    fold weights the run wrote to runs/, scored again on the fold's test trials. Every metric the
    record has must come out the same, or the weights are not that run's and the record is left
    as it is. Returns how many records were completed."""
    done, missing = 0, {}
    for f in sorted(Path(results).glob("*/seed*/split_*.json")):
        rec = json.loads(f.read_text())
        if all("segments" in m for m in rec["trials"].values()):
            continue
        weights = fold_weights_path(runs, f.parent.parent.name, rec["seed"], rec["split"])
        if not weights.exists():
            missing[f.parent.parent.name] = missing.get(f.parent.parent.name, 0) + 1
            continue
        # Every recorded trial must have every metric, and each must come out the same.
        if not rec["trials"] or any(set(METRICS) - set(m) for m in rec["trials"].values()):
            log(f"  {f}: its trials do not all record {', '.join(METRICS)}; left as it is")
            continue
        try:
            model, cfg = export.load(weights)
        except ValueError as err:
            log(f"  {f}: {err}; left as it is")
            continue
        model.to(device)
        test, _ = weights_test_trials(root, rec["split"], cfg)
        fresh = score(model, test, weights_norm(model, cfg), device, export.sample_stride(cfg), export.upsample(cfg), export.min_segment(cfg), export.speeds(cfg), export.delay(cfg))
        if not same_scores(fresh, rec):
            log(f"  {f}: {weights} does not reproduce the record's scores; left as it is")
            continue
        for n, m in rec["trials"].items():
            m.update(segments=fresh[n]["segments"], true_segments=fresh[n]["true_segments"])
        write_record(f, rec)
        done += 1
        log(f"  {f}: segment counts added")
    for row, n in missing.items():
        log(f"  {row}: {n} record(s) without segment counts and without fold weights in {runs}")
    return done


def write_record(out: Path, record: dict) -> None:
    """Written whole or not at all (a record may be rewritten, by count-segments)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(tmp, out)


def refuse_online(recipe: Recipe, online: bool) -> None:
    """Refuse, for a causal or zero-delay model, what needs the whole trial: the merge of short
    segments. (An ensemble's mean of causal models' probabilities is causal too.)"""
    if online and recipe.min_segment > 1:
        raise ValueError(f"recipe {recipe.name}: min_segment relabels a segment after later samples have come, so it applies to offline models only")


def run_fold(root: Path, split: int, variant: str, seed: int, device, results: Path, runs: Path, causal: bool = False, recipe: Recipe = PAPER, zero_delay: bool = False, log=print, need_weights: bool = False) -> dict | None:
    """One LOUO fold: train, score the test user, write the record and the fold weights. A
    recipe that trains as another (`training_twin`) is scored from that one's fold weights,
    trained again where they are missing (`need_weights`; the record stays as it was)."""
    if causal and recipe.upsample != "hold":
        raise ValueError(f"recipe {recipe.name}: upsample {recipe.upsample} waits for later samples, so it applies to offline models only")
    refuse_online(recipe, causal)
    refuse_dirty()
    out = result_path(results, variant, seed, split, causal, recipe, zero_delay)
    weights = fold_weights_path(runs, out.parent.parent.name, seed, split)
    twin = training_twin(recipe)
    # A row scored from its twin's weights gets its own file too, as the engine runs it (an
    # ensemble's holds its members), but one the engine cannot run (phases) does not.
    own_file = recipe.upsample != "phases"
    if out.exists() and (not need_weights or weights.exists()) and (twin.name == recipe.name or weights.exists() or not own_file) and not needs_renewal(out):
        log(f"  split {split}: done already ({out}), skipped")
        return json.loads(out.read_text())
    vocab = jigsaws.vocabulary(root)
    cfg = ModelConfig(variant=variant, num_classes=len(vocab), causal=causal, zero_delay=zero_delay)
    # Every variant trains and tests on the trials with both modalities, so rows compare.
    train, test, skipped = jigsaws.load_fold(root, split, vocab, arm_inputs=recipe.arm_inputs)
    fields = {"variant": variant, "causal": causal, "zero_delay": zero_delay, "split": split, "epochs": recipe.epochs}
    if twin.name != recipe.name:
        seeds = recipe.member_seeds(seed)
        twin_records = [run_fold(root, split, variant, s, device, results, runs, causal, twin, zero_delay, log, need_weights=True) for s in seeds]
        twin_weights = [fold_weights_path(runs, row_name(variant, causal, twin, zero_delay), s, split) for s in seeds]
        prior = class_prior(train, len(vocab))
        if out.exists() and not needs_renewal(out):
            record = json.loads(out.read_text())
        else:
            record = fields | scored_from_twin(recipe, twin, twin_records, twin_weights, test, device, seed, prior)
            # Its runs were trained again where every member's renewal says so.
            retrained = all((r.get("renewed") or {}).get("retrained", False) for r in twin_records)
            record = keep_or_renew(out, record, log, retrained)
        if own_file:
            loaded = [export.load(w) for w in twin_weights]
            cfg = loaded[0][1]
            provenance = {k: cfg[k] for k in ("trained_on", "features", "epochs", "seed") if k in cfg} | {"recipe": recipe.to_dict()}
            if len(loaded) > 1:
                provenance |= {"seed": seed, "member_seeds": seeds}
            models = [m for m, _ in loaded]
            if recipe.prior_adjust:
                models = adjust_priors(models, prior, recipe.prior_adjust)
                provenance |= {"class_prior": prior.tolist()}
            export.save(models, weights, cfg["gestures"], cfg["normalisation"], provenance, recipe.sample_stride, recipe.upsample, recipe.min_segment, recipe.speeds,
                        (recipe.delay,) if recipe.delay_filtered else ())
        m = record["mean"]
        log(f"  split {split}: accuracy {m['accuracy']:.1f}  edit {m['edit']:.1f}  F1@50 {m['f1_50']:.1f}  (scored from {', '.join(str(w) for w in twin_weights)})")
        return record
    if recipe.distill_weight:
        teacher, t_variant = distill.teacher_of(recipe, variant)
        t_record = run_fold(root, split, t_variant, distill.TEACHER_SEED, device, results, runs, False, teacher, False, log, need_weights=True)
        t_weights = fold_weights_path(runs, row_name(t_variant, False, teacher), distill.TEACHER_SEED, split)
        train = distill.taught(train, t_weights, vocab, device)
        fields |= distill.provenance(teacher, t_variant, t_weights, t_record)
    norm = jigsaws.normalisation(train)
    log(f"  split {split}: {len(train)} training, {len(test)} test trials (no kinematics, skipped: {skipped or 'none'}), recipe {recipe.name}")
    checkpoint = checkpoint_path(runs, f"{out.parent.parent.name}_seed{seed}_split{split}")
    provenance = {"trained_on": f"split {split} train", "features": f"split_{split}", "epochs": recipe.epochs, "seed": seed, "recipe": recipe.to_dict()}
    record, fresh = train_and_keep(cfg, train, test, norm, seed, device, recipe, skipped, log, checkpoint, weights, vocab, provenance, out, fields)
    m = record["mean"]
    log(f"  split {split}: accuracy {m['accuracy']:.1f}  edit {m['edit']:.1f}  F1@50 {m['f1_50']:.1f}  " + (f"({record['train_seconds']:.0f} s)" if fresh else f"(the record's; trained again for {weights})"))
    return record


def train_and_keep(cfg: ModelConfig, train, scored, norm, seed: int, device, recipe: Recipe, skipped: list[str], log, checkpoint: Path, weights: Path, vocab: list[str], provenance: dict, out: Path, fields: dict) -> tuple[dict, bool]:
    """`train_and_score`, keeping the weights; the record, and whether it is new. Where `out`
    exists the run was made again for its weights: the record stays as it is (whether the
    weights reproduce it is checked where they are scored, `scored_from_twin`), or is renewed
    (`--renew`, `keep_or_renew`)."""
    with member_lock(checkpoint):
        # Another lane finished this run while this one waited: its weights and record stand.
        if weights.exists() and out.exists() and not needs_renewal(out):
            log(f"    {weights}: trained by another process while this one waited")
            return json.loads(out.read_text()), False
        retrained = not (weights.exists() and needs_renewal(out))
        if not retrained:
            # Kept weights of a record to renew: scored, not trained again.
            model = export.load(weights)[0].to(device)
            run = {"cpu_pin": pin.settings()} | scored_fields(labelled(model, scored, norm, device, recipe.sample_stride, recipe.upsample, recipe.min_segment), scored, vocab)
        else:
            model, run = train_and_score(cfg, train, scored, norm, seed, device, recipe, skipped, log, checkpoint, vocab=vocab)
            export.save(model, weights, vocab, norm, provenance, recipe.sample_stride, recipe.upsample, recipe.min_segment)
            checkpoint.unlink(missing_ok=True)
        if out.exists():
            return keep_or_renew(out, fields | run, log, retrained), False
        record = fields | run
        write_record(out, record)
        return record, True


def keep_or_renew(out: Path, record: dict, log, retrained: bool) -> dict:
    """Write `record` to `out`, or where `out` holds a record to renew (`needs_renewal`), that
    one renewed from it (`retrained`: whether its runs were trained again, not kept); one that
    `record` does not reproduce is left as it is, and said so, or with `REPLACE` and runs
    trained again, replaced by `record`."""
    if not out.exists():
        write_record(out, record)
        return record
    old = json.loads(out.read_text())
    if not needs_renewal(out):
        return old
    new = renewed(old, record, retrained)
    if new is None and REPLACE and retrained:
        new = record | {"replaced": {k: old.get(k) for k in ("commit", "device", "torch", "train_seconds", "mean")} | {"why": f"trained again, it did not reproduce the record's {', '.join(REPRODUCED)}"}}
        write_record(out, new)
        log(f"    {out}: trained again, it does not reproduce the record; replaced (--replace), the old one's scores kept under `replaced`")
        return new
    if new is None:
        log(f"    {out}: scored again, it does not reproduce the record's {', '.join(REPRODUCED)}; left as it is")
        return old
    write_record(out, new)
    log(f"    {out}: renewed (predictions kept, F1 by the standard rule)")
    return new


@contextlib.contextmanager
def member_lock(checkpoint: Path):
    """Held while one run trains. Two lanes can need the same run at once (two ensembles
    scored from a member whose weights were lost): without it both would train it, into the
    same checkpoint. The lock file stays; removing it could let a third process lock another."""
    lock = checkpoint.with_suffix(".lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        yield


def split_validation(pool: list[jigsaws.Trial], split: int) -> tuple[list[jigsaws.Trial], list[jigsaws.Trial]]:
    """Fold `split`'s training trials as (training, validation): the validation user's apart."""
    val_user = validation_user(split)
    train = [t for t in pool if user_of(t.name) != val_user]
    val = [t for t in pool if user_of(t.name) == val_user]
    if not val or not train:
        raise jigsaws.DataError(f"split {split}: validation user {val_user} leaves {len(train)} training and {len(val)} validation trials")
    return train, val


def tuning_dir(features: str = "outer", zero_delay: bool = False) -> str:
    """Where one kind of validation runs is kept: `tuning`, `tuning-unseen`, `tuning-unseen-zero-delay`."""
    return "tuning" + ("-unseen" if features == "unseen" else "") + ("-zero-delay" if zero_delay else "")


TUNING_DIRS = {tuning_dir(f, z) for f in ("outer", "unseen") for z in (False, True)}


def tune_path(results: Path, variant: str, recipe: Recipe, split: int, seed: int, features: str = "outer", zero_delay: bool = False) -> Path:
    return record_path(Path(results) / tuning_dir(features, zero_delay), f"{variant}@{recipe.name}", seed, split)


def validation_weights_path(runs: Path, variant: str, recipe: Recipe, split: int, seed: int, features: str = "outer", zero_delay: bool = False) -> Path:
    """Where a validation run's weights go (not committed), for recipes scored from them: a
    folder of their own, so that nothing takes them for a LOUO fold's (`FOLD_WEIGHTS`)."""
    return fold_weights_path(Path(runs) / "validation", f"{tuning_dir(features, zero_delay)}_{variant}@{recipe.name}", seed, split)


def tune_fold(root: Path, split: int, variant: str, recipe: Recipe, seed: int, device, results: Path, runs: Path = Path("runs"), log=print, features: str = "outer", zero_delay: bool = False, need_weights: bool = False) -> dict:
    """Train `recipe` without fold `split`'s test user and its validation user; score the latter.
    `features`: the outer fold's ("outer") or those of the split that tests the validation user
    ("unseen"; tools/search_offline.py, stage 3). `zero_delay`: the model causal with zero delay. A
    recipe that trains as another (`training_twin`) is scored from that one's weights, which
    are trained again where they were not kept (`need_weights`; the record stays as it was)."""
    refuse_online(recipe, zero_delay)
    refuse_dirty()
    out = tune_path(results, variant, recipe, split, seed, features, zero_delay)
    # A validation run scored from another's weights keeps no file: the file is the trained one's.
    trained = trained_as(recipe) if recipe.members == 1 else recipe
    weights = validation_weights_path(runs, variant, trained, split, seed, features, zero_delay)
    if out.exists() and (not need_weights or weights.exists()):
        log(f"  {recipe.name} split {split}: done already ({out}), skipped")
        return json.loads(out.read_text())
    vocab = jigsaws.vocabulary(root)
    cfg = ModelConfig(variant=variant, num_classes=len(vocab), causal=zero_delay, zero_delay=zero_delay)
    features_split = unseen_features_split(split) if features == "unseen" else split
    # load_fold's "test" list is the test user's; only the training list is used.
    pool, _, skipped = jigsaws.load_fold(root, split, vocab, features_split=features_split, arm_inputs=recipe.arm_inputs)
    train, val = split_validation(pool, split)
    val_user = validation_user(split)
    fields = {"variant": variant, "split": split, "validation_user": val_user, "training_users": sorted({user_of(t.name) for t in train}),
              "features": f"split_{features_split}", "zero_delay": zero_delay}
    twin = training_twin(recipe)
    if twin.name != recipe.name:
        seeds = recipe.member_seeds(seed)
        twin_records = [tune_fold(root, split, variant, twin, s, device, results, runs, log, features, zero_delay, need_weights=True) for s in seeds]
        twin_weights = [validation_weights_path(runs, variant, trained_as(twin), split, s, features, zero_delay) for s in seeds]
        # Run again for its weights only (`need_weights`), a record stays as it was.
        if out.exists():
            return json.loads(out.read_text())
        record = fields | scored_from_twin(recipe, twin, twin_records, twin_weights, val, device, seed, class_prior(train, len(vocab)))
        write_record(out, record)
        m = record["mean"]
        log(f"  {recipe.name} split {split}: validation accuracy {m['accuracy']:.1f}  edit {m['edit']:.1f}  F1@50 {m['f1_50']:.1f}  (scored from {', '.join(str(w) for w in twin_weights)})")
        return record
    if recipe.distill_weight:
        teacher, t_variant = distill.teacher_of(recipe, variant)
        t_record = tune_fold(root, split, t_variant, teacher, distill.TEACHER_SEED, device, results, runs, log, features, need_weights=True)
        t_weights = validation_weights_path(runs, t_variant, teacher, split, distill.TEACHER_SEED, features)
        train = distill.taught(train, t_weights, vocab, device)
        fields |= distill.provenance(teacher, t_variant, t_weights, t_record)
    norm = jigsaws.normalisation(train)
    log(f"  {recipe.name} split {split}: {len(train)} training trials, validation user {val_user} ({len(val)} trials), features of split {features_split}")
    checkpoint = checkpoint_path(runs, f"{tuning_dir(features, zero_delay)}_{variant}@{recipe.name}_seed{seed}_split{split}")
    provenance = {"trained_on": f"split {split} train without validation user {val_user}", "features": f"split_{features_split}", "epochs": recipe.epochs, "seed": seed, "recipe": recipe.to_dict()}
    record, fresh = train_and_keep(cfg, train, val, norm, seed, device, recipe, skipped, log, checkpoint, weights, vocab, provenance, out, fields)
    m = record["mean"]
    log(f"  {recipe.name} split {split}: validation accuracy {m['accuracy']:.1f}  edit {m['edit']:.1f}  F1@50 {m['f1_50']:.1f}  " + (f"({record['train_seconds']:.0f} s)" if fresh else f"(the record's; trained again for {weights})"))
    return record


def scored_from_twin(recipe: Recipe, twin: Recipe, twin_records: list[dict], weights: list[Path], trials: list[jigsaws.Trial], device, seed: int, prior: np.ndarray | None = None) -> dict:
    """The run fields of `recipe` at `seed` scored on `trials` from `weights`, written by runs of
    its training twin whose records are `twin_records` (one, or an ensemble's members, in
    order): the training fields are theirs. Whether each file reproduces its twin's record
    (scored as the twin scores) is recorded too. `prior`: the training frames' class shares,
    which a recipe with `prior_adjust` needs."""
    models, reproduces = [], []
    for rec, w in zip(twin_records, weights, strict=True):
        model, cfg = export.load(w)
        model.to(device)
        norm = weights_norm(model, cfg)
        as_twin = score(model, trials, norm, device, twin.sample_stride, twin.upsample, twin.min_segment)
        reproduces.append(same_scores(as_twin, rec))
        models.append(model)
    if recipe.prior_adjust:
        models = adjust_priors(models, prior, recipe.prior_adjust)
    # The members were trained on the same trials, so their normalisations are the same.
    labels = labelled(models, trials, norm, device, recipe.sample_stride, recipe.upsample, recipe.min_segment, recipe.speeds, recipe.delay)
    first = twin_records[0]
    kept = {k: first.get(k) for k in ("device", "torch", "cpu_pin", "commit", "resumed", "skipped_trials")}
    # A distilled ensemble's members share their teacher (distill.TEACHER_SEED).
    kept |= {"teacher": first["teacher"]} if "teacher" in first else {}
    if len(twin_records) == 1:
        kept |= {k: first.get(k) for k in ("train_seconds", "seconds_per_epoch")}
        weights_of = {"recipe": twin.name, "file": weights[0].name, "reproduces_record": reproduces[0]}
    else:
        kept |= {"train_seconds": round(sum(r["train_seconds"] for r in twin_records), 1),
                 "seconds_per_epoch": float(np.median([r["seconds_per_epoch"] for r in twin_records])),
                 "resumed": next((r["resumed"] for r in twin_records if r.get("resumed")), None)}
        weights_of = {"recipe": twin.name, "member_seeds": [r["seed"] for r in twin_records], "files": [w.name for w in weights], "reproduces_record": all(reproduces)}
    adjusted = {"class_prior": prior.tolist()} if recipe.prior_adjust else {}
    return {"recipe": recipe.to_dict(), "seed": seed} | kept | adjusted | {
        "weights_of": weights_of,
        "scoring_commit": tool_commit(),
    } | scored_fields(labels, trials, cfg["gestures"])


def kept_model(path: Path, recipe: Recipe, seed: int, provenance: dict) -> MRGNet:
    """The all-trials model kept at `path`, refused unless it is `recipe`'s training at `seed`
    on the trials and features `provenance` names."""
    model, kcfg = export.load(path)
    try:
        same = Recipe(**kcfg["recipe"]).training() == recipe.training()
    except (KeyError, TypeError, ValueError):
        same = False
    if not (same and kcfg.get("seed") == seed and kcfg.get("features") == provenance["features"] and kcfg.get("trained_on") == provenance["trained_on"]):
        raise ValueError(f"{path}: not this member's training (seed {seed}, recipe {recipe.name}'s fields, {provenance['trained_on']}, features {provenance['features']}); move it away")
    return model


def train_all_trials(root: Path, out: Path, seed: int, device, recipe: Recipe = PAPER, variant: str = "mrgnet", causal: bool = False, zero_delay: bool = False, features_split: int = 1, runs: Path = Path("runs"), log=print, delays: tuple = ()) -> None:
    """A shipped default: the model trained on every trial with both modalities (an ensemble,
    `recipe.members`: each member so, from its seed). A recipe scored from a single twin (an
    ensemble, or one with `min_segment` or `prior_adjust`) keeps each model it trains in `runs`
    under the twin's name, and takes one already there. `delays`: a live model's delay filters
    (look-ahead, window, margin each), written into the file."""
    if recipe.upsample == "phases" or (causal and recipe.upsample != "hold"):
        raise ValueError(f"recipe {recipe.name}: the engine runs upsample {recipe.upsample} only for offline models, and never phases")
    refuse_online(recipe, causal)
    if causal and not zero_delay and recipe.members > 1:
        raise ValueError(f"recipe {recipe.name}: an ensemble must be an offline or zero-delay model (the engine's)")
    vocab = jigsaws.vocabulary(root)
    feats = jigsaws.load_features(root, features_split)
    trials = [jigsaws.load_trial(root, n, feats, vocab, arm_inputs=recipe.arm_inputs) for n in sorted(feats)]
    skipped = [t.name for t in trials if not t.has_kinematics]
    trials = [t for t in trials if t.has_kinematics]
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(variant=variant, num_classes=len(vocab), causal=causal, zero_delay=zero_delay)
    row = row_name(variant, causal, recipe, zero_delay)
    provenance = {"trained_on": f"all {len(trials)} trials with kinematics", "features": f"split_{features_split}", "epochs": recipe.epochs, "recipe": recipe.to_dict()}
    if recipe.distill_weight:
        # The teacher trained on the same trials, kept in `runs` for every member and budget
        # where an offline ensemble keeps its member of that seed (the same run).
        teacher, t_variant = distill.teacher_of(recipe, variant)
        t_weights = Path(runs) / f"all_trials_{row_name(t_variant, False, teacher)}_seed{distill.TEACHER_SEED}.safetensors"
        with member_lock(t_weights):
            if t_weights.exists():
                kept_model(t_weights, teacher, distill.TEACHER_SEED, provenance)
            else:
                train_all_trials(root, t_weights, distill.TEACHER_SEED, device, teacher, t_variant, features_split=features_split, runs=runs, log=log)
        trials = distill.taught(trials, t_weights, vocab, device)
        provenance |= distill.provenance(teacher, t_variant, t_weights)
    members, seconds = [], 0.0
    # An ensemble's members, or the one model of a post-processed single recipe, are its single
    # twin's models, kept under that one's name and trained with its recipe, so that a single
    # model trained on all trials (one lane each: `--all-trials` on that path) is a member, and
    # a checkpoint of either run resumes in the other.
    member = training_twin(recipe) if recipe.members > 1 or recipe.post_processed else recipe
    keep = member.name != recipe.name
    single = row_name(variant, causal, member, zero_delay)
    # Each member's run is locked (`member_lock`) until the file is written, so a lane that needs
    # a member another lane is training alone, on the member's path, waits for it and takes it.
    # The locks are taken in seed order, and a single model's run holds one: no two lanes wait
    # on each other.
    with contextlib.ExitStack() as locks:
        for s in recipe.member_seeds(seed):
            log(f"training {row} on {len(trials)} trials (features of split {features_split}; skipped {skipped}), seed {s}")
            kept = Path(runs) / f"all_trials_{single}_seed{s}.safetensors"
            checkpoint = checkpoint_path(runs, f"all_trials_{single}_seed{s}")
            locks.enter_context(member_lock(checkpoint))
            if keep and kept.exists():
                model = kept_model(kept, recipe, s, provenance)
                members.append(model)
                log(f"  seed {s}: trained already ({kept})")
                continue
            trained = train_model(cfg, trials, norm, s, device, member, log=log, checkpoint=checkpoint, commit=tool_commit())
            seconds += trained.seconds
            if keep:
                export.save(trained.model, kept, vocab, norm, provenance | {"seed": s, "recipe": member.to_dict()}, member.sample_stride, member.upsample)
            checkpoint.unlink(missing_ok=True)
            members.append(trained.model)
        seeds = {"seed": seed} if recipe.members == 1 else {"seed": seed, "member_seeds": recipe.member_seeds(seed)}
        if recipe.prior_adjust:
            prior = class_prior(trials, len(vocab))
            members = adjust_priors(members, prior, recipe.prior_adjust)
            seeds |= {"class_prior": prior.tolist()}
        export.save(members, out, vocab, norm, provenance | seeds, recipe.sample_stride, recipe.upsample, recipe.min_segment, recipe.speeds, delays)
        log(f"wrote {out} ({seconds:.0f} s of training)")
