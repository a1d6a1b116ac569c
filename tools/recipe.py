"""Training recipes: every choice of how a model is trained, and the graph options the
validation searches compare (where each arm's LSTM sits, `arm_lstm`, and the ED-TCNs' kernel,
`kernel`), which the engine runs too.

`paper` is the recipe as the paper states it (Adam 5e-3, 100 epochs, batch 8, no schedule).
The other named recipes are the candidates compared on validation users (`python -m tools
tune`, protocol in docs/results-appendix.md); they were declared here before any of them was run.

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
from .model import ARM_LSTMS, MAX_FUTURE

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
        if self.delay_filtered and (self.upsample != "hold" or self.min_segment > 1 or len(self.speeds) > 1):
            raise ValueError(f"recipe {self.name}: the delay filter is for a live model: upsample hold, no min_segment or speeds")

    def to_dict(self) -> dict:
        # Tuples as lists, as a record's or checkpoint's JSON reads them back; `future` only
        # where set, so records and keys written before it read the same.
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items() if k != "future" or self.future}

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
# Stage 1 of the validation search, declared before any run. Each adds one idea to the last:
# the smoothing loss; then a decaying rate and clipping (Adam at a constant 5e-3 on full-trial
# batches is high); then dropout on the LSTM, the branch the diagnosis blames; and a cheaper
# schedule of half the epochs.
WINNER_1 = Recipe(name="smooth_cosine_lstmdrop", smooth_weight=0.15, schedule="cosine", clip_norm=1.0, lstm_dropout=0.5)
STAGE_1 = (
    PAPER,
    Recipe(name="smooth", smooth_weight=0.15),
    Recipe(name="smooth_cosine", smooth_weight=0.15, schedule="cosine", clip_norm=1.0),
    WINNER_1,
    Recipe(name="smooth_cosine_50ep", epochs=50, smooth_weight=0.15, schedule="cosine", clip_norm=1.0),
)
# Stage 2, declared after stage 1 had its winner and before any stage-2 run, because that
# winner's mean validation edit (79.0) is short of the goal's 85, with user I at 69.9: it still
# over-segments. Each candidate changes one thing of the winner, which is the incumbent (its
# stage-1 runs are reused; same folds, seed and criterion): a stronger smoothing term; and the
# arm LSTM, where the diagnosis found the jitter, moved to the ED-TCN's 1/8-rate bottleneck,
# whose output the decoder's wide convolutions smooth (it keeps the winner's dropout of 0.5,
# which there is on the arm's only path to its decoder: the two are tested together). Halving
# as in stage 1.
STAGE_2 = (
    dataclasses.replace(WINNER_1, name="smooth05_cosine_lstmdrop", smooth_weight=0.5),
    dataclasses.replace(WINNER_1, name="smooth_cosine_lstmdrop_mid", arm_lstm="bottleneck"),
)
WINNER_2 = STAGE_2[1]
# Stage 3, declared after stage 2 had its winner and after that winner's LOUO folds 1-6 had
# been seen, before any stage-3 run. Those folds showed what stages 1 and 2 could not: on user
# C, the stage-2 winner scored 84.3% as a validation user and 72.8% as a test user, where the
# stage-1 winner went from 87.1 to 90.8 (on F: 84.9 to 79.2, and 88.1 to 84.7). Validation runs
# took fold k's features, from a CNN that had seen the validation user, so they may reward
# leaning on video; we suspect the stage-2 winner's dropout of 0.5, on its arms' only path,
# pushes it that way. Stage 3 changes the protocol, not the criterion: every validation run
# takes the features of the split whose test user is its validation user, from a CNN that never
# saw them (but that saw the outer fold's test user, who is still never trained on or scored).
# No earlier record is reused, so the incumbent and stage 1's winner run again; the candidates
# lower the arm dropout of the incumbent (0.2, and none). Halving as before. The choice is
# still made on validation users only, but the change of protocol and the candidates were
# prompted by test users' scores, and the page says so.
STAGE_3 = (
    dataclasses.replace(WINNER_2, name="smooth_cosine_lstmdrop02_mid", lstm_dropout=0.2),
    dataclasses.replace(WINNER_2, name="smooth_cosine_mid", lstm_dropout=0.0),
)
WINNER_3 = STAGE_3[1]
# Stage 4, declared after stage 3 had its winner and before any stage-4 run, when none of that
# winner's LOUO folds had finished. Lea et al.'s ED-TCN, whose committed predictions for these
# folds reach 81-83% and edit 84-85 from either modality alone, runs at 2 to 3 Hz with a kernel
# of 5 to 10 s, where ours runs at 10 Hz; docs/model.md, "How Lea's own ED-TCN differs". Each
# candidate changes one thing of the incumbent, the sample rate, keeping the kernel's span in
# seconds (51 samples at 10 Hz, 5.1 s): 3.3 Hz with kernel 17, and Lea's video rate, 2 Hz, with
# kernel 11. The same number of optimiser steps at a third or a fifth of the samples. Stage 3's
# protocol (unseen features, same folds, criterion and halving); the incumbent's stage-3 runs
# are reused.
STAGE_4 = (
    dataclasses.replace(WINNER_3, name="smooth_cosine_mid_s3", sample_stride=3, kernel=17),
    dataclasses.replace(WINNER_3, name="smooth_cosine_mid_s5", sample_stride=5, kernel=11),
)
WINNER_4 = STAGE_4[0]
# Stage 5, declared after stage 4 had its winner (3.3 Hz: criterion 82.7 against the
# incumbent's 79.7) and before any stage-5 run, when no 3.3 Hz model had been tested on a LOUO
# fold (stage 3's winner's LOUO fold 1 had finished). Each candidate changes one thing of that
# winner: a random sample phase, so that a run trains on every sample rather than a third of
# them; and two of Lea et al.'s choices it does not make, spatial dropout of 0.3 after each
# ED-TCN convolution (in place of element-wise 0.2) and unweighted cross entropy. Stage 3's
# protocol; the incumbent's stage-4 runs are reused.
STAGE_5 = (
    dataclasses.replace(WINNER_4, name="smooth_cosine_mid_s3_phase", random_phase=True),
    dataclasses.replace(WINNER_4, name="smooth_cosine_mid_s3_sdrop", spatial_dropout=0.3),
    dataclasses.replace(WINNER_4, name="smooth_cosine_mid_s3_unweighted", class_weights=False),
)
WINNER_5 = STAGE_5[2]
# Stage 6, declared after stage 5 had its winner and after that winner's LOUO rows (3 seeds x 8
# folds: 78.8% / edit 84.5, accuracy short of the goal's 84), GCN-KV's (8 folds) and TCN-KV's
# folds 1-3 had been seen, before any stage-6 run. Each candidate changes one thing of that
# winner, and takes three more of Lea et al.'s choices it does not make: two levels (64, 96 /
# 96, 64; the bottleneck at 1/4 of the rate), 200 epochs, and their optimiser's rate of 1e-3.
# Stage 3's protocol; the incumbent's stage-5 runs are reused.
STAGE_6 = (
    dataclasses.replace(WINNER_5, name="smooth_cosine_mid_s3_unweighted_2lv", encoder=(64, 96), decoder=(96, 64)),
    dataclasses.replace(WINNER_5, name="smooth_cosine_mid_s3_unweighted_200ep", epochs=200),
    dataclasses.replace(WINNER_5, name="smooth_cosine_mid_s3_unweighted_lr1e3", lr=1e-3),
)
# Stage 7, declared after stage 6 kept its incumbent (criterion 83.5; its runner-up, the rate of
# 1e-3, 0.34 behind) and before any stage-7 run; LOUO rows seen as at stage 6, and TCN-KV's
# folds 4-5. Each candidate changes one thing of the incumbent. Two are Lea et al.'s: no
# smoothing term (chosen in stage 1 at 10 Hz against over-segmentation; at 3.3 Hz the
# incumbent's LOUO segments are within 7% of the truth, and the term's pull at boundaries may
# cost accuracy), and their video kernel's span of 10 s (kernel 33 at 3.3 Hz). The third is a
# rate halfway to stage 6's runner-up, 2.5e-3. Stage 3's protocol; the incumbent's runs reused.
STAGE_7 = (
    dataclasses.replace(WINNER_5, name="cosine_mid_s3_unweighted", smooth_weight=0.0),
    dataclasses.replace(WINNER_5, name="smooth_cosine_mid_s3_unweighted_k33", kernel=33),
    dataclasses.replace(WINNER_5, name="smooth_cosine_mid_s3_unweighted_lr25e4", lr=2.5e-3),
)
# Stage 8, declared after stage 7 had its winner and after that winner's LOUO rows (3 seeds x 8
# folds: 76.8% / edit 86.3, accuracy 7.2 short of the goal's 84) and GCN-KV's folds 1-5 with it
# had been seen, before any stage-8 run. A 3.3 Hz model labels each skipped 10 Hz sample with
# the last label it took, so each gesture change it finds reaches the 10 Hz samples up to 2
# samples late (1 on average); about 19 changes in about 1,100 samples make that worth up to
# 1.7 points of accuracy. Each candidate changes only how the skipped samples are labelled, so
# it is scored from the incumbent's weights (trained again where they were not kept, with the
# same seed): from the nearest sample taken; or with the model run from each of the 3 phases and
# the probabilities of the 3 nearest samples averaged, 3 times the work. The choice is still
# made on validation users only; the stage was prompted by the LOUO rows' accuracy.
WINNER_7 = STAGE_7[1]
STAGE_8 = (
    dataclasses.replace(WINNER_7, name="smooth_cosine_mid_s3_unweighted_k33_nearest", upsample="nearest"),
    dataclasses.replace(WINNER_7, name="smooth_cosine_mid_s3_unweighted_k33_phases", upsample="phases"),
)
WINNER_8 = STAGE_8[0]
# Stage 9, declared after stage 8 had its winner (criterion 83.8, 0.11 ahead of its incumbent)
# and before any stage-9 run; LOUO rows seen as at stage 8, and GCN-KV's fold 8 with stage 7's
# winner, glimpsed in a lane's log. The arms' inputs, the paper's 13 per
# arm, have 3 Euler angles from each rotation matrix, and in fold 1's training trials the yaw
# wraps (jumps by 2 pi) 588 times, in 35 of the 66 arm trials: a z-scored input that jumps by
# several standard deviations between two samples where the arm barely turns. Each candidate
# changes only the arms' inputs (a change of the engine's input path): the 19 variables as
# recorded (the matrix, which does not wrap, in place of the angles), and no rotation at all
# (position, linear velocity, gripper angle). Stage 3's protocol; the incumbent's runs reused.
STAGE_9 = (
    dataclasses.replace(WINNER_8, name="smooth_cosine_mid_s3_unweighted_k33_nearest_matrix", arm_inputs="matrix"),
    dataclasses.replace(WINNER_8, name="smooth_cosine_mid_s3_unweighted_k33_nearest_norot", arm_inputs="no_rotation"),
)
WINNER_9 = STAGE_9[0]
# Stage 10, declared after stage 9 had its winner (criterion 84.4, 0.58 ahead of its incumbent:
# up on user I, 77.9% / edit 86.6 against 75.1 / 79.8, down on C and F) and before any stage-10
# run and any LOUO fold of that winner. Two choices of the paper's recipe no stage has
# varied, each changed alone: one trial per batch (8 times the optimiser steps of batches of 8,
# as many gradient evaluations), and no weight decay (the paper's 5e-4 is an L2 term that Adam
# scales per parameter). Stage 3's protocol, but with seeds 0, 1 and 2 on every fold (the
# incumbent's seed-0 runs reused, seeds 1 and 2 run), the criterion their mean: amended before
# any stage-10 run, after stage 9's winner's LOUO seed 0 (8 folds) came out 2.0 points below
# stage 8's in accuracy (75.2 against 77.2) and 2.5 in edit, where the validation users had put it ahead. Stages 5 to 9 were
# decided by 0.1 to 0.8 points, under what a seed moves a fold, and two of their winners (7 and
# 9) lost on the LOUO test users what they had gained on the validation users: one seed per
# fold is too few to choose by.
STAGE_10 = (
    dataclasses.replace(WINNER_9, name="smooth_cosine_mid_s3_unweighted_k33_nearest_matrix_b1", batch_size=1),
    dataclasses.replace(WINNER_9, name="smooth_cosine_mid_s3_unweighted_k33_nearest_matrix_wd0", weight_decay=0.0),
)
WINNER_10 = WINNER_9
# Stage 11, declared after stage 10 kept its incumbent (criterion 83.0 over 3 seeds per fold;
# the runner-up, no weight decay, 3.2 behind) and before any stage-11 run; the LOUO rows seen
# were those seen at stage 10, and one fold of the candidate's, as a check of the engine's
# ensemble path before the stage: LOUO fold 1 (test user B), the incumbent's three fold models
# (seeds 0 to 2) averaged, 83.6% / edit 87.7 over B's 5 trials. Stage 10 measured what a seed
# moves a validation fold: the incumbent's accuracy on C spans 68.6 to 81.3 over seeds 0 to 2.
# The one candidate changes only inference: the incumbent as an ensemble of 3, each sample's
# class probabilities the mean of 3 models trained alike from seeds 0, 1 and 2 (`members`; 3
# times the work at inference, weights format 5). It is scored from the incumbent's own stage-10
# runs, with no training, so both are judged on the same 9 trained models (3 folds x 3 seeds): the
# ensemble's criterion over one ensemble per fold, the incumbent's over the mean of its 3
# single runs. Stage 3's protocol otherwise; ties go to the incumbent, the cheaper.
STAGE_11 = (dataclasses.replace(WINNER_10, name="smooth_cosine_mid_s3_unweighted_k33_nearest_matrix_x3", members=3),)
WINNER_11 = STAGE_11[0]
# Stage 12, declared after stage 11 chose the ensemble and after its LOUO row (one ensemble per
# fold: 79.0% / edit 87.4 / F1@50 78.1, accuracy 5.0 short of the goal's 84), before any
# stage-12 run. Lea et al.'s optimiser, RMSprop at Keras' defaults (rate 1e-3, rho 0.9), is the
# one choice of their ED-TCN's training that no stage has tried (stage 6 tried their rate with
# Adam, their 200 epochs and their two levels). The candidates change only the optimiser, with
# its rate (the cosine schedule, clipping and weight decay stay): the ensemble of 3 so trained,
# and one such model, which the ensemble is scored from and which runs as an entrant too.
# Seeds 0 to 2 per fold, as stages 10 and 11; the incumbent's stage-11 runs are reused.
STAGE_12 = (
    dataclasses.replace(WINNER_9, name="smooth_cosine_mid_s3_unweighted_k33_nearest_matrix_rmsprop", optimizer="rmsprop", lr=1e-3),
    dataclasses.replace(WINNER_11, name="smooth_cosine_mid_s3_unweighted_k33_nearest_matrix_x3_rmsprop", optimizer="rmsprop", lr=1e-3),
)
WINNER_12 = WINNER_11
# Stage 13, declared after stage 12 kept its incumbent (criterion 85.9; the ensemble trained
# with RMSprop 85.0) and before any stage-13 run; the LOUO rows seen were those seen at stage
# 12. Two changes of the incumbent, each alone, each as one model and as the ensemble of 3
# scored from its runs (as in stage 12). The arms' LSTMs back
# beside their ED-TCNs, at the model's rate (the paper's place): stage 2 moved them to the
# bottleneck at 10 Hz, where beside they jittered, and every row since has them there; at 3.3 Hz
# with the smoothing term and kernel 33 that may no longer hold, and the LOUO rows with them
# beside had the higher accuracy (81.4 against 76.1 at 10 Hz, stage 1's and 2's winners). And each
# arm's pose centred on its trial's mean (`arm_inputs` "matrix_centred", weights format 6): over
# fold 1's training trials the std over users of a user's mean rotation element is 1.1 to 1.2
# times the std within a user (`python -m tools pose-offsets`), so a new user's grip shifts the
# inputs about as much as the motion does. Seeds 0 to 2 per fold, as stages 10 to 12; the
# incumbent's stage-11 runs are reused.
STAGE_13 = (
    dataclasses.replace(WINNER_9, name="smooth_cosine_s3_unweighted_k33_nearest_matrix", arm_lstm="parallel"),
    dataclasses.replace(WINNER_9, name="smooth_cosine_mid_s3_unweighted_k33_nearest_centred", arm_inputs="matrix_centred"),
    dataclasses.replace(WINNER_12, name="smooth_cosine_s3_unweighted_k33_nearest_matrix_x3", arm_lstm="parallel"),
    dataclasses.replace(WINNER_12, name="smooth_cosine_mid_s3_unweighted_k33_nearest_centred_x3", arm_inputs="matrix_centred"),
)
WINNER_13 = WINNER_12
# Stage 14, declared after stage 13 kept its incumbent (criterion 85.9; the centred ensemble 84.1,
# the ensemble with the LSTMs beside 82.1) and before any stage-14 run; the LOUO rows seen were
# those seen at stage 12 (GCN-KV's folds 3 to 6 with stage 9's recipe ran meanwhile, unread). With
# the LSTMs beside, the ensemble had the best validation accuracy of the stage (82.5 against the
# incumbent's 80.6, the mean over C, F, I) but lost in edit, most on I (70.4 against 86.1), as the
# LSTMs beside lost edit on I at 10 Hz in stage 1 until stage 1's dropout of 0.5 on their output
# (edit on I 58.0 to 69.9). The one candidate is stage 13's with that dropout, as one model and as
# the ensemble of 3 scored from its runs: two changes of the incumbent (the LSTMs' place and their
# dropout), one of stage 13's candidate. Seeds 0 to 2 per fold; the incumbent's stage-11 runs are
# reused.
STAGE_14 = (
    dataclasses.replace(STAGE_13[0], name="smooth_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix", lstm_dropout=0.5),
    dataclasses.replace(STAGE_13[2], name="smooth_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix_x3", lstm_dropout=0.5),
)
WINNER_14 = WINNER_13
# Stage 15, declared after stage 14 kept its incumbent (criterion 85.9; the candidate's ensemble
# 84.0) and before any stage-15 run; the LOUO rows seen were those seen at stage 14 and GCN-KV's
# folds 1 to 4 with stage 9's recipe. With stage 1's dropout the ensemble with the LSTMs beside
# kept the accuracy (83.1 against the incumbent's 80.6, the mean over C, F, I) and gained edit
# on I (75.3 against 70.4 without it), still short of the incumbent's (86.1). Stage 2 raised the
# smoothing weight from 0.15 to 0.5 with the LSTMs beside at 10 Hz and gained edit on I (69.9 to
# 76.4). The one candidate is stage 14's with that weight, as one model and as the ensemble of 3
# scored from its runs. Seeds 0 to 2 per fold; the incumbent's stage-11 runs are reused.
STAGE_15 = (
    dataclasses.replace(STAGE_14[0], name="smooth05_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix", smooth_weight=0.5),
    dataclasses.replace(STAGE_14[1], name="smooth05_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix_x3", smooth_weight=0.5),
)
WINNER_15 = STAGE_15[1]
# Stage 16, declared after stage 15 named its winner (criterion 87.0 against 85.9) and after that
# winner's first LOUO folds (fold 1: the ensemble 82.2% / edit 83.5; fold 2's single models),
# before any stage-16 run. The winner's validation accuracy is 84.0 (C, F, I), and the former
# choice lost 2.1 points of accuracy from validation to LOUO; the LOUO goal is 84. Users differ in
# speed (mean trial length 76 s for D, 151 s for G: python -m tools.experiments.user_speed), so the
# one candidate trains each trial, each epoch, as if performed at another speed (`time_stretch`
# 0.25: its samples 2.25 to 3.75 rows apart in place of 3), as one model and as the ensemble of 3
# scored from its runs. Training only: the inference graph is the winner's. Seeds 0 to 2 per fold;
# the incumbent's stage-15 runs are reused.
STAGE_16 = (
    dataclasses.replace(STAGE_15[0], name="smooth05_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix_stretch25", time_stretch=0.25),
    dataclasses.replace(WINNER_15, name="smooth05_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix_x3_stretch25", time_stretch=0.25),
)
WINNER_16 = STAGE_16[1]
# Stage 17, declared after stage 16 named its winner (criterion 88.9 against 87.0) and before any
# stage-17 run or LOUO fold of that winner; the LOUO rows seen were those seen at stage 16 and
# the stage-15 winner's folds 2 and 3. The stretch of 0.25 spans speeds 0.75 to 1.25 (a ratio of
# 1.7), less than the users' mean trial lengths do (76 to 151 s, a ratio of 2.0). The one
# candidate stretches by 0.4 (speeds 0.6 to 1.4; its samples 1.8 to 4.2 rows apart), as one model
# and as the ensemble of 3 scored from its runs. Seeds 0 to 2 per fold; the incumbent's stage-16
# runs are reused.
# Erratum, written after stages 16 and 17 were declared: the mean trial lengths above counted
# Suturing_G001, which has no kinematics and is in no run; over the trials the models use, G's
# mean is 113 s and the users span 76 s (D) to 135 s (I), a ratio of 1.8.
STAGE_17 = (
    dataclasses.replace(STAGE_16[0], name="smooth05_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix_stretch40", time_stretch=0.4),
    dataclasses.replace(WINNER_16, name="smooth05_cosine_lstmdrop_s3_unweighted_k33_nearest_matrix_x3_stretch40", time_stretch=0.4),
)
# Stage 18, declared while stage 17 runs (before its decision and before any stage-18 run); the
# LOUO rows seen were those seen at stage 17 and the stage-16 winner's fold 1 (its ensemble
# 82.9% / edit 76.5, 25.2 segments per trial against 20.4 true) and fold 2's single models. The
# candidates change only inference, so they need no training: stage 17's winner (an ensemble of
# 3) with `min_segment` 3 and 5 (segments shorter than 0.9 s and 1.5 s at 3.3 Hz merged into a
# neighbour), scored from its ensemble's runs. Of the 793 gestures transcribed in the Suturing
# trials, 9 last under 1 s and 29 under 1.5 s (python -m tools.experiments.user_speed), so such
# a filter can lose few true segments.
# Seeds 0 to 2 per fold; the incumbent's runs are reused. Its code (the candidates, made from
# stage 17's winner) is written when stage 17 names that winner. (When it was declared, the
# weights format had no field for `min_segment`; format 7 and the engine's merge were added
# after, before any stage-18 run.)
WINNER_17 = WINNER_16
STAGE_18 = tuple(dataclasses.replace(WINNER_17, name=f"{WINNER_17.name}_min{k}", min_segment=k) for k in (3, 5))
# Stage 19, declared after stage 18 named its winner (criterion 89.4) and before any stage-19
# scoring; the LOUO rows seen were those seen at stage 18, that winner's folds 1 to 3, the
# stage-16 single model's folds 1 to 4 with and without the merge, and the confusion of that
# winner's folds 1 to 3 (python -m tools.experiments.confusion at edbba2c): G9, 4.2% of their
# frames, is never predicted, and the gestures recalled least (G9, G8, G2) are among the rarer
# ones (the page's confusion section has since taken in more folds). A prompt from test users,
# said here as stage 18's was; the choice is still made on C, F and I alone. The cross entropy
# has been unweighted since stage 5. Both candidates change only inference, so
# they need no training: stage 18's winner with each member's logits less tau times the log of
# its training frames' class frequencies (logit adjustment), tau 0.5 and 1, scored from its
# members' runs. Seeds 0 to 2 per fold; the incumbent's runs are reused.
WINNER_18 = STAGE_18[1]
STAGE_19 = tuple(dataclasses.replace(WINNER_18, name=f"{WINNER_18.name}_prior{int(10 * t):02d}", prior_adjust=t) for t in (0.5, 1.0))
# Stage 19 kept its incumbent (criterion 89.4 against 88.7 for tau 0.5 and 86.2 for tau 1): its
# winner is WINNER_18.
WINNER_19 = WINNER_18
# Stage 20, declared after stage 19 kept its incumbent and before any stage-20 scoring; the LOUO
# rows seen were that incumbent's over all 8 folds (83.3% / edit 89.0 / F1@50 84.8; accuracy 0.7
# short of the goal's 84, test user D, the fastest, at 67.6), its members' with and without the
# merge, the confusion over its 8 folds, and GCN-KV's folds 1 to 3 with the stage-16 single
# model's recipe. A prompt from test users, as stages 18 and 19 had; the choice is made on C, F
# and I alone. The members are trained on each trial at speeds 0.75 to 1.25 (`time_stretch`),
# and run at 1 alone. The one candidate changes only inference, so it needs no training: stage
# 19's winner with each member also run at speeds 0.75 and 1.25 (its samples 2.25 and 3.75 rows
# apart; test-time augmentation by the training's own stretch), each of its samples taking the
# mean probabilities of the 9 runs, each run's from its sample nearest in time, before the merge
# (`speeds`; 3 times the work at inference). Seeds 0 to 2 per fold; the incumbent's runs are
# reused, and ties go to it, the cheaper.
STAGE_20 = (dataclasses.replace(WINNER_19, name=f"{WINNER_19.name}_speeds3", speeds=(0.75, 1.0, 1.25)),)
# Stage 20 chose its candidate (criterion 90.3 against 89.4; edit up on C and I, accuracy on F and I).
# Weights format 8 and the engine's runs at other speeds came after the decision and after the
# tool's LOUO scores of the winner.
WINNER_20 = STAGE_20[0]
FEATURES = ("outer", "unseen")
# The LOUO folds of the stage-2 winner seen when stage 3 was declared.
STAGE_3_PROMPTED_BY = range(1, 7)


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


STAGES = (
    Stage(None, STAGE_1),
    Stage(WINNER_1, STAGE_2),
    Stage(WINNER_2, STAGE_3, features="unseen", reentered=(WINNER_1,)),
    Stage(WINNER_3, STAGE_4, features="unseen"),
    Stage(WINNER_4, STAGE_5, features="unseen"),
    Stage(WINNER_5, STAGE_6, features="unseen"),
    Stage(WINNER_5, STAGE_7, features="unseen"),
    Stage(WINNER_7, STAGE_8, features="unseen"),
    Stage(WINNER_8, STAGE_9, features="unseen"),
    Stage(WINNER_9, STAGE_10, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_10, STAGE_11, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_11, STAGE_12, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_12, STAGE_13, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_13, STAGE_14, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_14, STAGE_15, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_15, STAGE_16, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_16, STAGE_17, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_17, STAGE_18, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_18, STAGE_19, features="unseen", seeds=(0, 1, 2)),
    Stage(WINNER_19, STAGE_20, features="unseen", seeds=(0, 1, 2)),
)
# A second search, for the zero-delay model, declared before any of its runs (after stage 3 was
# declared). Its incumbent is the recipe of the zero-delay default shipped then, stage 1's winner with the
# LSTMs beside the ED-TCNs. The offline winner's graph, the LSTMs at the bottleneck, did not fit
# its training trials zero-delay with the paper's kernel of 51, and on a small set the video
# ED-TCN alone fits zero-delay as it does offline with kernel 9 (tools/experiments/causal_fit.py;
# no kernel-9 MRG-Net was tried).
# So the candidates take kernel 9: with the LSTMs at the bottleneck, and beside as the
# incumbent. Protocol of stage 3 (unseen features, same folds, criterion and halving).
ZERO_DELAY_1 = (
    dataclasses.replace(WINNER_2, name="smooth_cosine_lstmdrop_mid_k9", kernel=9),
    dataclasses.replace(WINNER_1, name="smooth_cosine_lstmdrop_k9", kernel=9),
)
# The live search (issue #42), declared whole on 2026-12-24 before any of its runs, for two live
# models: Pure-Kin (kinematics only: what a robot's logger has) and MRG-Net, each its own search
# ("live-kin", "live-mrgnet"), both causal with zero delay, the delay spent by the delay filter
# (tools/delay.py) on the zero-delay model's probabilities. Protocol of the zero-delay search:
# outer folds 1, 4, 7, validation users C, F, I, unseen features, criterion the mean of
# validation accuracy and edit, successive halving with HALVING_MARGIN; seed 0 only (a third of
# the cost of 3 seeds; the rows are 3 seeds x 8 folds).
# Stage 1, training: the offline recipe's components made causal, the 3.3 Hz sampling, the
# stretch augmentation, matrix inputs, unweighted loss and smoothing 0.5 (its labels held, not
# nearest, which waits for the next sample), with the zero-delay search's kernel 9 and with 17
# (kernel size is the component the issue names; 33 is the offline one, 9 the zero-delay one).
# MRG-Net's incumbent is the zero-delay default's recipe, whose validation runs exist; Pure-Kin
# has none run (its 10 Hz runs cost 3 times a candidate's), so its stage has no incumbent.
# Ensembles are not tried: the engine's stream runs one model, and 3 would triple a push's
# cost against the 10 ms p99 budget. Merging is tried as the filter's window and margin.
# Stages 2 to 5, filters (no training, from stage 1's winner's validation weights), one per
# latency budget in LIVE_BUDGETS: the look-ahead is the longest within the budget, and the
# entrants are every window in LIVE_WINDOWS_S (seconds before the sample, in the model's
# samples) x margin in LIVE_MARGINS, the first (no window, no margin) the incumbent; ties go to
# the earlier entrant (shorter window, then smaller margin). Each stage is added here once
# stage 1 has its winner (`live_filter_stage`), the grid as declared now.
# The LOUO rows run after every stage is decided: stage 1's winner, seeds 0 to 2 on all 8 folds,
# and each budget's chosen filter scored from those weights (no training).
LIVE_TRAIN = (
    dataclasses.replace(STAGE_16[0], name="live_s3_k9", kernel=9, upsample="hold"),
    dataclasses.replace(STAGE_16[0], name="live_s3_k17", kernel=17, upsample="hold"),
)
LIVE_BUDGETS = (0.0, 0.5, 1.0, 2.0)
LIVE_WINDOWS_S = (0.0, 1.0, 2.0, 4.0)
LIVE_MARGINS = (0.0, 0.1, 0.2, 0.4)


def live_filters(model: Recipe, budget_s: float) -> tuple[Recipe, ...]:
    """The filter stage's entrants for `model` (a live training recipe) at a latency budget:
    the declared grid, in the declared order."""
    from .delay import lookahead_within

    ahead = lookahead_within(budget_s, model.sample_stride)
    out = []
    for w in LIVE_WINDOWS_S:
        for m in LIVE_MARGINS:
            window = round(w * 10 / model.sample_stride)
            if (ahead, window, m) == NO_DELAY:
                out.append(model)
                continue
            name = f"{model.name}_d{budget_s:g}_w{w:g}_m{m:g}".replace(".", "")
            out.append(dataclasses.replace(model, name=name, lookahead=ahead, hold_window=window, hold_margin=m))
    return tuple(out)


def live_filter_stage(model: Recipe, budget_s: float, variant: str) -> Stage:
    entrants = live_filters(model, budget_s)
    return Stage(entrants[0], entrants[1:], features="unseen", zero_delay=True, variant=variant)


LIVE_STAGES = {
    "pure_kin": (Stage(None, LIVE_TRAIN, features="unseen", zero_delay=True, variant="pure_kin"),),
    "mrgnet": (Stage(ZERO_DELAY_1[1], LIVE_TRAIN, features="unseen", zero_delay=True, variant="mrgnet"),),
}
# Stage 1 chose live_s3_k9 for both (2026-12-24; criterion 79.1 against 75.8 for Pure-Kin, 79.9
# against 75.3 and the incumbent's 71.5 for MRG-Net): its filter stages, the grid as declared.
LIVE_WINNER_1 = LIVE_TRAIN[0]
LIVE_STAGES = {v: st + tuple(live_filter_stage(LIVE_WINNER_1, b, v) for b in LIVE_BUDGETS) for v, st in LIVE_STAGES.items()}
SEARCHES = {"offline": STAGES, "zero-delay": (Stage(WINNER_1, ZERO_DELAY_1, features="unseen", zero_delay=True),),
            "live-kin": LIVE_STAGES["pure_kin"], "live-mrgnet": LIVE_STAGES["mrgnet"]}
# Each filter once: both live models' stages may hold the same recipes.
LIVE_FILTERS = tuple({r.name: r for st in SEARCHES["live-kin"][1:] + SEARCHES["live-mrgnet"][1:] for r in (st.incumbent,) + st.candidates if r.delay_filtered}.values())
# A second live search (issue #42), declared on 2026-12-24 before any of its runs, and after the
# first live search's LOUO rows had been seen: they missed the goals at 1 s (Pure-Kin
# 76.7 / 79.7 against 80 / 80, MRG-Net 76.2 / 81.8 against 82 / 82), which prompted it. The
# page reports it as a search that came after test scores were seen.
# The idea: a look-ahead inside the model (recipe field `future`; Bounded-Future MS-TCN++,
# Goldbraikh et al. 2022), where the first search spent the budget outside it, on the
# probabilities of a model that had seen nothing after the sample. The goals' budget only, 1 s:
# `future` 3 (0.9 s at 3.3 Hz), the first search's stage-1 winner otherwise. One stage per live
# model, the first search's protocol (outer folds 1, 4, 7, validation users C, F, I, unseen
# features, the mean of validation accuracy and edit, successive halving by HALVING_MARGIN,
# seed 0). The incumbent is the first search's choice at 1 s for that model (its validation
# runs exist); the candidates are the look-ahead model with its own labels and with each of the
# first search's margins (0.1, 0.2, 0.4) at no further look-ahead or window (a margin adds no
# delay), those scored from its weights. Ties go to the incumbent. The LOUO rows (seeds 0 to 2
# on all 8 folds) run only for a winning candidate, after both stages are decided.
AHEAD_FUTURE = 3
AHEAD_TRAIN = dataclasses.replace(LIVE_WINNER_1, name=f"{LIVE_WINNER_1.name}_f{AHEAD_FUTURE}", future=AHEAD_FUTURE)
AHEAD_CANDIDATES = (AHEAD_TRAIN,) + tuple(
    dataclasses.replace(AHEAD_TRAIN, name=f"{AHEAD_TRAIN.name}_m{m:g}".replace(".", ""), hold_margin=m) for m in LIVE_MARGINS if m
)
# The first search's choices at 1 s (docs/results-appendix.md).
AHEAD_INCUMBENTS = {"pure_kin": "live_s3_k9_d1_w0_m02", "mrgnet": "live_s3_k9_d1_w0_m04"}
SEARCHES |= {
    name: (Stage(next(r for r in LIVE_FILTERS if r.name == AHEAD_INCUMBENTS[v]), AHEAD_CANDIDATES, features="unseen", zero_delay=True, variant=v),)
    for name, v in (("live-ahead-kin", "pure_kin"), ("live-ahead-mrgnet", "mrgnet"))
}
# A third live search (issue #42), declared on 2026-12-24 before any of its runs, after both
# earlier searches' results and the first one's LOUO rows had been seen. It was prompted by a
# look at the first search's validation weights (seed 0, folds 1, 4, 7), read at every output
# shift from 0 to 5 samples: the zero-delay model's labels are most accurate 1 to 2 samples
# after their own (Pure-Kin C / F / I at shift 1: 85.1 / 81.1 / 80.5, against 84.3 / 76.5 /
# 80.1 at 0). The page reports it as a search that came after test scores were seen.
# Stages 1 to 3, filters (no training, from the first search's stage-1 weights), one per budget
# that has a look-ahead, 0.5, 1 and 2 s: the incumbent is the first search's choice at that
# budget (LIVE_3_INCUMBENTS); the candidates start the filter's mean after the sample (a
# negative `hold_window`: samples j + a to j + lookahead, a = 1, 2, 3 within the look-ahead),
# each with every margin of LIVE_MARGINS. Ties go to the incumbent, then to the earlier entrant.
# Stages 4 to 7, Pure-Kin only, one per budget of LIVE_BUDGETS: the incumbent is that budget's
# winner (stages 1 to 3, at 0 s the first search's choice), the candidate the same filter on
# the mean class probabilities of an ensemble of 3 (member seeds 0, 1, 2, trained as stage 1's
# winner). Added once stages 1 to 3 are decided (`live_ensemble_stage`). MRG-Net's ensemble is
# not tried: a push of 3 of its members would cost about what 3 to 4 separate streams do, whose
# tick p99 was 14.8 ms (docs/performance.md), past the 10 ms; Pure-Kin's 4 took 9.2 ms.
# Protocol of the first search: outer folds 1, 4, 7, validation users C, F, I, unseen features,
# criterion the mean of validation accuracy and edit, successive halving by HALVING_MARGIN,
# seed 0 (the ensemble's seed 0: members 0 to 2). The LOUO rows run after every stage is
# decided, for each budget whose choice changed: 3 seeds x 8 folds (an ensemble's seeds 0 to 2,
# members 0 to 8).
LIVE_3_INCUMBENTS = {
    "pure_kin": {0.0: "live_s3_k9_d0_w0_m02", 0.5: "live_s3_k9_d05_w0_m02", 1.0: "live_s3_k9_d1_w0_m02", 2.0: "live_s3_k9_d2_w0_m02"},
    "mrgnet": {0.0: "live_s3_k9_d0_w0_m02", 0.5: "live_s3_k9_d05_w0_m04", 1.0: "live_s3_k9_d1_w0_m04", 2.0: "live_s3_k9_d2_w1_m01"},
}
LIVE_3_STARTS = (1, 2, 3)


def live_late_filters(model: Recipe, budget_s: float) -> tuple[Recipe, ...]:
    """The third search's filter candidates for `model` at a latency budget, in the declared
    order: the mean from a samples after the sample to the look-ahead, every margin."""
    from .delay import lookahead_within

    ahead = lookahead_within(budget_s, model.sample_stride)
    return tuple(
        dataclasses.replace(model, name=f"{model.name}_d{budget_s:g}_a{a}_m{m:g}".replace(".", ""), lookahead=ahead, hold_window=-a, hold_margin=m)
        for a in LIVE_3_STARTS if a <= ahead for m in LIVE_MARGINS
    )


def live_ensemble(single: Recipe, members: int = 3) -> Recipe:
    """`single` (a live recipe, its filter or none) on the mean probabilities of an ensemble."""
    return dataclasses.replace(single, name=f"{single.name}_x{members}", members=members)


LIVE_3 = {
    v: tuple(Stage(next(r for r in LIVE_FILTERS if r.name == LIVE_3_INCUMBENTS[v][b]), live_late_filters(LIVE_WINNER_1, b), features="unseen", zero_delay=True, variant=v)
             for b in LIVE_BUDGETS if b > 0)
    for v in ("pure_kin", "mrgnet")
}
LIVE_3_FILTERS = tuple({r.name: r for st in LIVE_3["pure_kin"] + LIVE_3["mrgnet"] for r in st.candidates}.values())


def live_ensemble_stage(single: Recipe) -> Stage:
    return Stage(single, (live_ensemble(single),), features="unseen", zero_delay=True, variant="pure_kin", seeds=(0, 1, 2))


# Stages 1 to 3 chose for Pure-Kin (2026-12-24, docs/results-appendix.md): at 0.5 s and 1 s the
# mean from the sample after (criterion 82.9 against 82.4, 84.0 against 83.9), at 2 s the
# incumbent: its ensemble stages, as declared, with one change made before any of their runs:
# the incumbent's criterion is its mean over seeds 0, 1 and 2, the ensemble's members, as the
# offline search's ensemble stages had it (`Stage.seeds`), not seed 0's alone, which would have
# set the ensemble against one of its members.
LIVE_3_CHOSEN_KIN = {0.0: "live_s3_k9_d0_w0_m02", 0.5: "live_s3_k9_d05_a1_m02", 1.0: "live_s3_k9_d1_a1_m02", 2.0: "live_s3_k9_d2_w0_m02"}
_FILTERS = {r.name: r for r in LIVE_FILTERS + LIVE_3_FILTERS}
LIVE_3["pure_kin"] += tuple(live_ensemble_stage(_FILTERS[LIVE_3_CHOSEN_KIN[b]]) for b in LIVE_BUDGETS)
LIVE_3_ENSEMBLES = tuple(st.candidates[0] for st in LIVE_3["pure_kin"][3:])
SEARCHES |= {"live-3-kin": LIVE_3["pure_kin"], "live-3-mrgnet": LIVE_3["mrgnet"]}
# A fourth live search (issue #42), declared on 2026-12-25 before any of its runs, after the third
# search's LOUO rows had been seen (Pure-Kin's ensemble of 3 missed 80 accuracy at 1 s by 0.72;
# MRG-Net missed 82 / 82). It was prompted by the engine's change that steps an ensemble's
# members together, one dispatch per step for all (`model::stream::batch`): the third search left
# MRG-Net's ensemble out only because 3 of its members stepped one after another would pass the
# 10 ms p99 budget. The page reports it as a search that came after test scores were seen.
# `live-4-mrgnet`, one stage per budget of LIVE_BUDGETS: the incumbent is that budget's current
# choice (the third search's at 0.5, 1 and 2 s, the first search's at 0 s), the candidate the same
# filter on an ensemble of 3 (member seeds 0 to 2, trained as the first search's stage-1 winner);
# the stage's seeds are 0 to 2, so the incumbent's criterion is its mean over the members' seeds.
# `live-4-kin`, one stage per budget: the incumbent is the third search's choice (an ensemble
# of 3, scored at its ensemble seed 0: members 0 to 2), the candidate the same filter on an
# ensemble of 5 (members 0 to 4). The first search's protocol: outer folds 1, 4, 7, validation
# users C, F, I, unseen features, criterion the mean of validation accuracy and edit; each stage
# has one candidate, which wins only with a higher criterion (ties go to the incumbent).
# One shipped file holds one ensemble, so a model's member count is the count that wins more of
# its four budgets (a tie keeps the incumbent's), at every budget with that budget's filter.
# A count is shipped only if its push meets the 10 ms p99 budget (`mrgnet bench stream`,
# medians of alternating rounds, on an ensemble of that many members of this model); else the
# model keeps its incumbent's. The LOUO rows of a model whose count changed run after every stage
# is decided: 3 ensemble seeds x 8 folds (members 0 to 3 * members - 1).
LIVE_4_INCUMBENTS = {
    "mrgnet": {0.0: "live_s3_k9_d0_w0_m02", 0.5: "live_s3_k9_d05_a1_m04", 1.0: "live_s3_k9_d1_a2_m04", 2.0: "live_s3_k9_d2_a1_m04"},
    "pure_kin": {b: f"{LIVE_3_CHOSEN_KIN[b]}_x3" for b in LIVE_BUDGETS},
}
_CHOSEN = {r.name: r for r in LIVE_FILTERS + LIVE_3_FILTERS + LIVE_3_ENSEMBLES}


def _live_4_stage(variant: str, budget: float, members: int) -> Stage:
    """The fourth search's stage of `variant` at `budget`: its choice against its filter on an
    ensemble of `members` (a recipe declared before, such as MRG-Net's ensemble of 3 at 0 s,
    which is Pure-Kin's of the third search, is that one)."""
    incumbent = _CHOSEN[LIVE_4_INCUMBENTS[variant][budget]]
    single = _FILTERS[LIVE_3_CHOSEN_KIN[budget]] if variant == "pure_kin" else incumbent
    candidate = live_ensemble(single, members)
    return Stage(incumbent, (_CHOSEN.get(candidate.name, candidate),), features="unseen", zero_delay=True, variant=variant, seeds=tuple(range(members)))


LIVE_4 = {"mrgnet": tuple(_live_4_stage("mrgnet", b, 3) for b in LIVE_BUDGETS), "pure_kin": tuple(_live_4_stage("pure_kin", b, 5) for b in LIVE_BUDGETS)}
LIVE_4_ENSEMBLES = tuple(st.candidates[0] for v in ("mrgnet", "pure_kin") for st in LIVE_4[v] if st.candidates[0].name not in _CHOSEN)
SEARCHES |= {"live-4-mrgnet": LIVE_4["mrgnet"], "live-4-kin": LIVE_4["pure_kin"]}
CANDIDATES = STAGE_1 + STAGE_2 + STAGE_3 + STAGE_4 + STAGE_5 + STAGE_6 + STAGE_7 + STAGE_8 + STAGE_9 + STAGE_10 + STAGE_11 + STAGE_12 + STAGE_13 + STAGE_14 + STAGE_15 + STAGE_16 + STAGE_17 + STAGE_18 + STAGE_19 + STAGE_20 + ZERO_DELAY_1 + LIVE_TRAIN + LIVE_FILTERS + AHEAD_CANDIDATES + LIVE_3_FILTERS + LIVE_3_ENSEMBLES + LIVE_4_ENSEMBLES
# Recipes for LOUO rows that no stage compares, declared after stage 18 named its winner: that
# winner's (stage 19's too) training and inference less the ensemble, a single model with
# `min_segment` 5, scored from the single models' fold weights with no training. The variants'
# Table III ordering can then be checked with the chosen merge on one seed's runs per variant,
# a third of what the ensemble of 3 costs.
ROWS = (dataclasses.replace(STAGE_16[0], name=f"{STAGE_16[0].name}_min5", min_segment=5),)
RECIPES = {r.name: r for r in CANDIDATES + ROWS}


def training_twin(recipe: Recipe) -> Recipe:
    """The declared recipe whose weights `recipe` is scored from: for an ensemble, the declared
    single model it averages (same training and `upsample`, no `min_segment` or `prior_adjust`);
    for a single model with `min_segment` or `prior_adjust`, the declared one whose labels it
    merges or whose logits it adjusts (the same); for one that changes only `upsample` of a
    declared recipe that holds labels, that one; else itself."""
    plain = [r for r in CANDIDATES if r.members == 1 and not r.post_processed and r.training() == recipe.training()]
    singles = [r for r in plain if r.upsample == recipe.upsample]
    if recipe.members > 1:
        if not singles:
            raise ValueError(f"recipe {recipe.name}: no declared single model trains as its members do")
        return singles[0]
    if recipe.post_processed and singles:
        return singles[0]
    twins = [r for r in plain if r.upsample == "hold"]
    return twins[0] if recipe.upsample != "hold" and twins else recipe


def trained_as(recipe: Recipe) -> Recipe:
    """The declared recipe whose runs wrote the weights `recipe` is scored from: its training
    twin's, and that one's in turn (a single model with `min_segment` merges the labels of one
    that may itself be scored from another's weights)."""
    while (twin := training_twin(recipe)) is not recipe:
        recipe = twin
    return recipe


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


def stage_named(number: int, search: str = "offline") -> Stage:
    """Stage `number` of `search`, counted from 1."""
    stages = SEARCHES[search]
    if not 1 <= number <= len(stages):
        raise ValueError(f"no stage {number}: the {search} search has stages 1 to {len(stages)}")
    return stages[number - 1]


def get(name: str) -> Recipe:
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}; expected one of {', '.join(RECIPES)}")
    return RECIPES[name]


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


def show(name: str) -> str:
    """`python -m tools recipe show NAME`: every setting of the recipe, resolved (no chain of
    WINNER definitions to walk), those that differ from the paper's marked, where it was
    declared, and the recipe whose runs train its weights."""
    recipe = RECIPES[name]
    where = [f"{search} search, stage {i}" for search, stages in SEARCHES.items() for i, st in enumerate(stages, 1)
             if any(c.name == name for c in st.candidates) or (st.incumbent and st.incumbent.name == name and search.startswith("live") and recipe.delay_filtered)]
    if not where and any(r.name == name for r in ROWS):
        where = ["a LOUO row no stage compares (ROWS)"]
    lines = [f"recipe {name}", f"  declared in: {', '.join(where) or 'the paper'}"]
    paper = PAPER.to_dict()
    for k, v in recipe.to_dict().items():
        if k == "name":
            continue
        was = paper.get(k, getattr(PAPER, k))
        lines.append(f"  {k:<16} {v!r}" + (f"   (paper: {was!r})" if v != was else ""))
    twin = trained_as(recipe)
    if twin.name != name:
        lines.append(f"  weights: trained as {twin.name}" + (f", members of seeds s*{recipe.members} to s*{recipe.members}+{recipe.members - 1} for ensemble seed s" if recipe.members > 1 else ""))
    return "\n".join(lines)
