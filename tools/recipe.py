"""Training recipes: every choice of how a model is trained, and the graph options the
validation searches compare (where each arm's LSTM sits, `arm_lstm`, and the ED-TCNs' kernel,
`kernel`), which the engine runs too.

`paper` is the recipe as the paper states it (Adam 5e-3, 100 epochs, batch 8, no schedule).
The other named recipes are the candidates compared on validation users (`python -m tools
tune`, protocol in docs/results-appendix.md), declared stage by stage in tools/search_offline.py
and tools/search_live.py before any of them was run; tools/recipe_index.py finds any by name.

Selection, on validation users only: the criterion is the mean of validation accuracy and edit
score over the protocol's folds; the highest wins, ties to the cheaper recipe. Successive
halving (declared after the first fold of `smooth` and `smooth_cosine`, before any other
result, because a run took about 90 minutes on the 2-core machine): after a fold, a candidate
whose mean criterion so far trails the best by more than HALVING_MARGIN points, over the same
folds, is dropped; the paper's recipe runs on the first fold only, as the reference.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

# The engine's ranges: an ensemble's members (each a whole model's work at inference),
# min_segment and the speeds.
from .delay import MAX_FILTER_SAMPLES, MAX_HOLD_MARGIN, NO_DELAY
from .export import MAX_MEMBERS, MAX_MIN_SEGMENT, SPEED_RANGE
from .jigsaws import ARM_INPUTS
from .model import ARM_LSTMS, MAX_FUTURE, VARIANTS

SCHEDULES = ("constant", "cosine")
# "adam", as the paper; "rmsprop", as Lea et al.'s ED-TCN (Keras' RMSprop: rho 0.9, epsilon 1e-7).
OPTIMIZERS = ("adam", "rmsprop")
# How a model at a sample stride k labels the 10 Hz samples (recipe field `upsample`):
# "hold", each takes the label of the last sample the model took at or before it; "nearest",
# of the nearest one taken (ties to the later); "phases", the model runs k times, from offsets
# 0 to k - 1, so that every sample is one it took, and each sample's probabilities are the mean
# of the k nearest samples' (itself and its neighbours, one per phase).
UPSAMPLES = ("hold", "nearest", "phases")
# 10 Hz / 10 = 1 Hz, below which a gesture (about 5 s on average) spans a handful of samples.
MAX_SAMPLE_STRIDE = 10
# A shift of 2 log-frequencies already turns a gesture 10 times rarer than another into one 10
# times likelier; more is no longer a correction.
MAX_PRIOR_ADJUST = 2.0
# A distilled recipe's fields (`Recipe.distill_weight`).
DISTILL_FIELDS = ("distill_weight", "distill_temperature", "teacher", "teacher_variant")
# The fields that change only what is done with a trained model's outputs.
INFERENCE_FIELDS = ("upsample", "members", "min_segment", "prior_adjust", "speeds", "lookahead", "hold_window", "hold_margin")



@dataclass(frozen=True)
class Recipe:
    name: str = "paper"
    epochs: int = 100
    batch_size: int = 8
    lr: float = 5e-3
    weight_decay: float = 5e-4
    # "cosine": the rate falls from `lr` to 0 over the epochs (one step per epoch).
    schedule: str = "constant"
    # OPTIMIZERS; `weight_decay` is an L2 term in either.
    optimizer: str = "adam"
    # Largest gradient norm before a step (0: no clipping).
    clip_norm: float = 0.0
    # MS-TCN's truncated MSE over frame-to-frame log-probabilities (Farha & Gall, CVPR 2019):
    # weight lambda (0: off) and truncation tau.
    smooth_weight: float = 0.0
    smooth_tau: float = 4.0
    # Dropout on each arm LSTM's output while training (the inference graph has none).
    lstm_dropout: float = 0.0
    # The model's arm_lstm (tools/model.py): "parallel" as in the paper, or "bottleneck".
    arm_lstm: str = "parallel"
    # The kernel of every ED-TCN convolution; None keeps the model's (the paper's 51).
    kernel: int | None = None
    # The model takes every `sample_stride`-th 10 Hz sample (3: 3.3 Hz), as Lea et al.'s ED-TCN
    # runs below 10 Hz; each 10 Hz sample is scored with the label of the last one taken at or
    # before it, so rows at any stride are scored on the same samples.
    sample_stride: int = 1
    # With a sample stride k: each epoch takes every k-th sample of each training trial from
    # an offset drawn in [0, k), so every sample is trained on (inference starts at the first).
    random_phase: bool = False
    # Each epoch, each training trial as if performed at another speed: samples
    # `sample_stride * f` 10 Hz rows apart from a random offset, f drawn uniformly in
    # [1 - time_stretch, 1 + time_stretch] (0: off). Users' mean trial lengths span 76 to 135 s
    # over the trials the models use (python -m tools.experiments.user_speed). Training only: the inference graph and its
    # inputs are unchanged.
    time_stretch: float = 0.0
    # The model's spatial_dropout (0: its element-wise dropout of 0.2).
    spatial_dropout: float = 0.0
    # Cross entropy weighted by inverse class frequency (False: unweighted, as Lea et al.).
    class_weights: bool = True
    # Every ED-TCN's widths, both or neither; None keeps the model's (64, 96, 128 / 96, 64, 64).
    # Lea et al.'s two levels: (64, 96) / (96, 64).
    encoder: tuple[int, ...] | None = None
    decoder: tuple[int, ...] | None = None
    # How the 10 Hz samples a model at a stride above 1 skips are labelled (UPSAMPLES). Inference
    # only: training is the same whatever it is, so a recipe that differs from another only here
    # is scored from that one's weights (`training_twin`).
    upsample: str = "hold"
    # What each arm's branch takes of its 19 recorded variables (tools/jigsaws.py, ARM_INPUTS).
    arm_inputs: str = "euler"
    # How many models, trained alike from consecutive seeds, the prediction is made by: each
    # sample's class probabilities are the members' mean (before `upsample`). Inference only, as
    # `upsample` is: a recipe that differs from another only here is scored from that one's
    # weights (`training_twin`). Ensemble seed s takes the members' seeds s * members to
    # s * members + members - 1, so that ensembles of one row share no member.
    members: int = 1
    # Segments of the labels at the model's samples shorter than this many samples are
    # relabelled, the shortest first, with the label of the neighbour that has more probability
    # over them (`inference.merge_short`; 0 and 1: off). Inference only, as `upsample` is (and before
    # it): a recipe that differs from another only here is scored from that one's weights.
    min_segment: int = 0
    # Each model's logits less `prior_adjust` times the log of its training frames' class
    # frequencies (add-one smoothed; Menon et al., "Long-tail learning via logit adjustment",
    # ICLR 2021; 0: off), which favours the rarer gestures. Inference only, as `upsample` is: a
    # recipe that differs from another only here is scored from that one's weights, and the
    # shift is folded into each model's output bias (`train.adjust_priors`), so the engine runs
    # it as any model.
    prior_adjust: float = 0.0
    # Test-time speeds: each model also runs on the trial as if performed at each of these
    # speeds (samples `sample_stride * f` 10 Hz rows apart from row 0, as `time_stretch` trains
    # on), and each of the model's samples takes the mean class probabilities of every model and
    # speed, each run's from its sample nearest in time (`inference.speed_probs`); 1 is the model's
    # own samples. Before `min_segment` and `upsample`. Inference only, as `upsample` is: a
    # recipe that differs from another only here is scored from that one's weights.
    speeds: tuple[float, ...] = (1.0,)
    # The delay filter of a live model (tools/delay.py): each sample's label is decided from the
    # mean class probabilities of the `hold_window` samples before it, itself and the
    # `lookahead` after it (the delay, in the model's samples: the label is final that many
    # samples late), and it changes from the label before only where the new class's mean
    # beats the old one's by more than `hold_margin`. A negative `hold_window` -a (a up to the
    # look-ahead) starts the mean a samples after the sample: a causal model's labels lag.
    # All 0: argmax, as the model gives it.
    # Inference only, as `upsample` is (and before it).
    lookahead: int = 0
    hold_window: int = 0
    hold_margin: float = 0.0
    # A bounded look-ahead inside the model (`ModelConfig.future`): output t is trained on the
    # label of the sample `future` model samples before it, so a label sees that many samples
    # after its own and is final that many samples late (before the delay filter's own
    # look-ahead). Zero-delay models only. Training, unlike the filter's fields.
    future: int = 0
    # Distillation from an offline teacher (tools/distill.py; Hinton et al., 2015): the loss is
    # (1 - distill_weight) times the labels' cross entropy plus distill_weight times T^2 times
    # the KL divergence of the model's class probabilities from the teacher's, both at
    # temperature T (`distill_temperature`), at every training sample. The teacher is the
    # declared offline recipe `teacher` of `teacher_variant` (empty: the student's), seed 0,
    # trained on the student's training trials, so that it sees the samples after each one
    # that a causal student cannot. 0: off. Training, unlike the filter's fields.
    distill_weight: float = 0.0
    distill_temperature: float = 2.0
    teacher: str = ""
    teacher_variant: str = ""

    def __post_init__(self):
        if self.schedule not in SCHEDULES:
            raise ValueError(f"recipe {self.name}: schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"recipe {self.name}: optimizer must be one of {', '.join(OPTIMIZERS)}, got {self.optimizer!r}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(f"recipe {self.name}: epochs and batch_size must be at least 1")
        if not (self.lr > 0 and self.weight_decay >= 0 and self.clip_norm >= 0 and self.smooth_weight >= 0 and self.smooth_tau > 0):
            raise ValueError(f"recipe {self.name}: lr and smooth_tau must be positive; weight_decay, clip_norm, smooth_weight non-negative")
        if not 0 <= self.lstm_dropout < 1:
            raise ValueError(f"recipe {self.name}: lstm_dropout must be in [0, 1), got {self.lstm_dropout}")
        if self.arm_lstm not in ARM_LSTMS:
            raise ValueError(f"recipe {self.name}: arm_lstm must be one of {', '.join(ARM_LSTMS)}, got {self.arm_lstm!r}")
        # The engine takes kernels up to 1025 (src/config/mod.rs).
        if self.kernel is not None and not 2 <= self.kernel <= 1025:
            raise ValueError(f"recipe {self.name}: kernel must be None or 2 to 1025, got {self.kernel}")
        if not 0 <= self.spatial_dropout < 1:
            raise ValueError(f"recipe {self.name}: spatial_dropout must be in [0, 1), got {self.spatial_dropout}")
        if (self.encoder is None) != (self.decoder is None):
            raise ValueError(f"recipe {self.name}: encoder and decoder are set together")
        if self.encoder is not None:
            # Lists (a checkpoint's or record's JSON) read as the tuples they were written from.
            object.__setattr__(self, "encoder", tuple(self.encoder))
            object.__setattr__(self, "decoder", tuple(self.decoder))
            if not (1 <= len(self.encoder) == len(self.decoder) <= 3 and all(w >= 1 for w in self.encoder + self.decoder)):
                raise ValueError(f"recipe {self.name}: encoder and decoder need the same 1 to 3 levels of positive widths")
        if not 0 <= self.time_stretch < 1:
            raise ValueError(f"recipe {self.name}: time_stretch must be in [0, 1), got {self.time_stretch}")
        if self.time_stretch and self.random_phase:
            raise ValueError(f"recipe {self.name}: time_stretch draws each trial's offset itself; random_phase adds nothing to it; leave it False")
        if self.random_phase and self.sample_stride == 1:
            raise ValueError(f"recipe {self.name}: random_phase needs a sample_stride above 1")
        if not 1 <= self.sample_stride <= MAX_SAMPLE_STRIDE:
            raise ValueError(f"recipe {self.name}: sample_stride must be 1 to {MAX_SAMPLE_STRIDE}, got {self.sample_stride}")
        if self.upsample not in UPSAMPLES:
            raise ValueError(f"recipe {self.name}: upsample must be one of {', '.join(UPSAMPLES)}, got {self.upsample!r}")
        if self.arm_inputs not in ARM_INPUTS:
            raise ValueError(f"recipe {self.name}: arm_inputs must be one of {', '.join(ARM_INPUTS)}, got {self.arm_inputs!r}")
        if self.upsample != "hold" and self.sample_stride == 1:
            raise ValueError(f"recipe {self.name}: upsample {self.upsample} needs a sample_stride above 1")
        if not 1 <= self.members <= MAX_MEMBERS:
            raise ValueError(f"recipe {self.name}: members must be 1 to {MAX_MEMBERS}, got {self.members}")
        if self.members > 1 and self.upsample == "phases":
            raise ValueError(f"recipe {self.name}: members and upsample phases both average runs; take one")
        if type(self.min_segment) is not int or not 0 <= self.min_segment <= MAX_MIN_SEGMENT:
            raise ValueError(f"recipe {self.name}: min_segment must be an integer from 0 to {MAX_MIN_SEGMENT} samples, got {self.min_segment!r}")
        if self.min_segment > 1 and self.upsample == "phases":
            raise ValueError(f"recipe {self.name}: min_segment merges one run's segments; upsample phases labels rows from several")
        if not 0 <= self.prior_adjust <= MAX_PRIOR_ADJUST:
            raise ValueError(f"recipe {self.name}: prior_adjust must be from 0 to {MAX_PRIOR_ADJUST}, got {self.prior_adjust!r}")
        # A checkpoint's or record's JSON list reads as the tuple it was written from.
        object.__setattr__(self, "speeds", tuple(float(f) for f in self.speeds))
        lo, hi = SPEED_RANGE
        if 1.0 not in self.speeds or list(self.speeds) != sorted(set(self.speeds)) or not all(lo <= f <= hi for f in self.speeds):
            raise ValueError(f"recipe {self.name}: speeds must be increasing, distinct, from {lo} to {hi}, and hold 1; got {self.speeds!r}")
        if len(self.speeds) > 1 and (self.sample_stride == 1 or self.upsample == "phases"):
            raise ValueError(f"recipe {self.name}: speeds other than 1 need a sample_stride above 1, and upsample hold or nearest")
        if type(self.lookahead) is not int or not 0 <= self.lookahead <= MAX_FILTER_SAMPLES:
            raise ValueError(f"recipe {self.name}: lookahead must be an integer from 0 to {MAX_FILTER_SAMPLES} samples, got {self.lookahead!r}")
        if type(self.hold_window) is not int or not -self.lookahead <= self.hold_window <= MAX_FILTER_SAMPLES:
            raise ValueError(f"recipe {self.name}: hold_window must be an integer from -lookahead ({-self.lookahead}) to {MAX_FILTER_SAMPLES} samples, got {self.hold_window!r}")
        if type(self.future) is not int or not 0 <= self.future <= MAX_FUTURE:
            raise ValueError(f"recipe {self.name}: future must be an integer from 0 to {MAX_FUTURE} samples, got {self.future!r}")
        if not 0 <= self.hold_margin <= MAX_HOLD_MARGIN:
            raise ValueError(f"recipe {self.name}: hold_margin must be from 0 to {MAX_HOLD_MARGIN}, got {self.hold_margin!r}")
        if not 0 <= self.distill_weight < 1 or not self.distill_temperature > 0:
            raise ValueError(f"recipe {self.name}: distill_weight must be in [0, 1) and distill_temperature positive, got {self.distill_weight!r}, {self.distill_temperature!r}")
        if bool(self.distill_weight) != bool(self.teacher) or (self.teacher_variant and not self.teacher):
            raise ValueError(f"recipe {self.name}: a teacher (and teacher_variant) goes with a distill_weight above 0, and one with none")
        if self.teacher_variant and self.teacher_variant not in VARIANTS:
            raise ValueError(f"recipe {self.name}: teacher_variant must be one of {', '.join(VARIANTS)}, got {self.teacher_variant!r}")
        if self.distill_weight and self.future:
            raise ValueError(f"recipe {self.name}: distillation matches each output with its own sample's teacher; a look-ahead (future) shifts them apart")
        if self.delay_filtered and (self.upsample != "hold" or self.min_segment > 1 or len(self.speeds) > 1):
            raise ValueError(f"recipe {self.name}: the delay filter is for a live model: upsample hold, no min_segment or speeds")

    def to_dict(self) -> dict:
        # Tuples as lists, as a record's or checkpoint's JSON reads them back; `future` and
        # the distillation's fields only where set, so records and keys written before them
        # read the same.
        later = {"future": self.future} | dict.fromkeys(DISTILL_FIELDS, self.distill_weight)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items() if later.get(k, True)}

    def training(self) -> dict:
        """The fields that decide the trained weights: all but the name and the inference fields
        (`upsample`, `members`, `min_segment`, `prior_adjust`, `speeds`)."""
        return {k: v for k, v in self.to_dict().items() if k not in ("name",) + INFERENCE_FIELDS}

    @property
    def delay(self) -> tuple[int, int, float]:
        """Its delay filter: look-ahead, window, margin (NO_DELAY: none)."""
        return (self.lookahead, self.hold_window, float(self.hold_margin))

    @property
    def delay_filtered(self) -> bool:
        """Whether its labels go through the delay filter (any of its fields set)."""
        return self.delay != NO_DELAY

    @property
    def post_processed(self) -> bool:
        """Whether its outputs are changed after the model's (`min_segment`, `prior_adjust`,
        `speeds`, the delay filter): it is then scored from the weights of the declared single
        model without that."""
        return self.min_segment > 1 or self.prior_adjust > 0 or len(self.speeds) > 1 or self.delay_filtered

    def member_seeds(self, seed: int) -> list[int]:
        """The seeds of ensemble seed `seed`'s members (`seed` itself for a single model)."""
        return list(range(seed * self.members, (seed + 1) * self.members))

    def lr_at(self, epoch: int) -> float:
        """The learning rate of 0-based `epoch`."""
        if self.schedule == "cosine":
            return self.lr * 0.5 * (1 + math.cos(math.pi * epoch / self.epochs))
        return self.lr


PAPER = Recipe()

FEATURES = ("outer", "unseen")


@dataclass(frozen=True)
class Stage:
    incumbent: Recipe | None
    candidates: tuple[Recipe, ...]
    # Whose features a validation run takes: "outer", the outer fold's (a CNN that saw the
    # validation user), or "unseen", the split that tests the validation user (one that never
    # saw them). Records are kept per choice, so a stage reuses only runs of its own kind.
    features: str = "outer"
    # Earlier stages' recipes that run again because this stage changed the protocol.
    reentered: tuple[Recipe, ...] = ()
    # Whether the runs train MRG-Net causal with zero decision delay (what `mrgnet stream` runs).
    zero_delay: bool = False
    # The seeds each entrant runs on each fold; the criterion takes their mean (from stage 10).
    seeds: tuple[int, ...] = (0,)
    # The variant whose runs the protocol counts.
    variant: str = "mrgnet"

    def __post_init__(self):
        if self.features not in FEATURES:
            raise ValueError(f"stage features must be one of {', '.join(FEATURES)}, got {self.features!r}")
        for r in (self.incumbent,) * bool(self.incumbent) + self.reentered + self.candidates:
            if r.min_segment > 1 and self.zero_delay:
                raise ValueError(f"recipe {r.name}: min_segment waits for a segment's end, so it is offline, not for a zero-delay stage")
            if not self.seeds_of(r):
                raise ValueError(f"recipe {r.name}: no ensemble of {r.members} members takes only the stage's seeds {self.seeds}")

    def seeds_of(self, recipe: Recipe) -> tuple[int, ...]:
        """The seeds `recipe` runs on each fold: the stage's, or for an ensemble, the ensemble
        seeds whose members take only the stage's seeds (with seeds 0 to 2 and 3 members: 0),
        so that it is scored from the same trained runs the single models are."""
        top = max(self.seeds) + 1
        return tuple(s for s in range(top) if set(recipe.member_seeds(s)) <= set(self.seeds))


HALVING_MARGIN = 10.0


# The validation protocol (docs/results-appendix.md), fixed before any candidate ran: outer folds 1, 4
# and 7 (test users B, E, H); in each, the user after the test user (C, F, I) is the
# validation user and the other six train. The test user's trials are neither trained on nor scored.
TUNE_FOLDS = (1, 4, 7)
USERS = "BCDEFGHI"  # LOUO split k leaves out the k-th


def validation_user(split: int) -> str:
    return USERS[split % len(USERS)]


def unseen_features_split(split: int) -> int:
    """The LOUO split whose test user is outer fold `split`'s validation user: its features
    come from a CNN that never saw that user."""
    return USERS.index(validation_user(split)) + 1


def entrants(stage: Stage) -> tuple[Recipe, ...]:
    """Whom a stage compares: its incumbent, if it has one, the recipes it re-enters, then its
    candidates."""
    return ((stage.incumbent,) if stage.incumbent else ()) + stage.reentered + stage.candidates


def smoothing_loss(logits: torch.Tensor, lengths: torch.Tensor, tau: float, reduction: str = "mean") -> torch.Tensor:
    """min((log p_t - log p_{t-1})^2, tau^2) over real neighbouring steps and classes: their
    mean, or (reduction "sum") their sum, for a caller that divides by a larger count.

    logits [B, T, C]. The earlier step is detached, as in MS-TCN, so the loss pulls each step
    towards its past. Pairs reaching past a trial's length are left out.
    """
    logp = F.log_softmax(logits, dim=2)
    diff = (logp[:, 1:] - logp[:, :-1].detach()) ** 2
    diff = diff.clamp(max=tau * tau)
    t = logits.shape[1]
    valid = (torch.arange(1, t, device=logits.device)[None, :] < lengths[:, None]).to(logits.dtype)
    total = (diff * valid[:, :, None]).sum()
    if reduction == "sum":
        return total
    pairs = valid.sum() * logits.shape[2]
    return total / pairs if pairs > 0 else total


def smoothing_pairs(lengths: torch.Tensor, classes: int) -> int:
    """How many terms `smoothing_loss` averages over."""
    return int((lengths - 1).clamp(min=0).sum()) * classes
