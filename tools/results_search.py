"""The appendix's record of the offline and zero-delay recipe searches on validation users:
each stage's table, its halving and its choice (docs/results-appendix.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .rows import TEST_USER


TUNING_HEAD = """## Choosing a recipe on validation users

The recipe as the paper states it over-segments (the rows above). Candidate recipes, declared in
`tools/search_offline.py` before any was run, are compared on **validation users only**: in outer folds
{folds} (test users {tests}), the user after the test user ({vals}) is held out and scored, the
other six train; the test user's trials are neither trained on nor scored. The criterion, fixed in
advance: the mean of validation accuracy and edit over the folds; ties go to the cheaper recipe.
Runs took about 90 minutes each on the 2-core machine, so the search uses successive halving,
declared after the first fold of two candidates and before any other result: after a fold, a
candidate whose criterion trails the best by more than {margin:.0f} points over the same folds is
dropped, and the paper's recipe runs on the first fold only, as the reference. A later stage is
declared, like the first, before any of its runs. In stages 1 and 2 the features of fold k come
from a CNN trained without fold k's test user but with its validation user, so validation
scores of video models are optimistic; stage 3 takes features no CNN saw the validation user in.
This is the cheaper design, and it has a cost: the validation users {vals} are also the test
users of LOUO folds {val_folds}, so the choice of recipe saw them, and a tuned row's scores on
those folds are not of users unseen by every choice. The test users of folds {clean_folds}
({clean}) were seen by no choice of stages 1 and 2. Stage 3's features come from CNNs trained
with the outer folds' test users ({tests}: never trained on or scored by a validation run, but
their videos and labels shaped the features the runs were scored on), and it was declared
after the stage-2 winner's LOUO folds {prompted} had been seen, so no fold is clean for stage
3's choice.
Reproduce: `python -m tools tune --stage N --recipes NAME` (without them: the last stage's
entrants; a run skips folds already in `results/tuning/`, or `results/tuning-unseen/` from
stage 3 on, and candidates the halving has dropped, and a fold cut off goes on from its last checkpoint in `runs/checkpoints/`, saved every 5 epochs)."""

# Stages 16 and 17 quoted users' mean trial lengths over every transcribed trial.
SPEED_ERRATUM = """ (Erratum, written after both stages were declared: those means counted
Suturing_G001, which has no kinematics and is in no run; over the trials the models use, G's mean
is 113 s and the users span 76 s, D, to 135 s, I, a ratio of 1.8.)"""

STAGE_TEXT = {
    1: "Each candidate adds one idea to an earlier one (`tools/search_offline.py`).",
    2: """Declared after stage 1 named its winner and before any stage-2 run, because that winner still
over-segments on validation users (mean edit {edit:.1f} against the goal's 85; {low_edit:.1f} on user {low_user}). Each
candidate changes one thing of stage 1's winner, the incumbent, whose stage-1 runs are reused
(same folds, seed and criterion): a stronger smoothing term, or each arm's LSTM moved from
beside its ED-TCN at the full rate to the ED-TCN's 1/8-rate bottleneck (an inference-graph
change, which the engine runs offline and streamed: weights format 3). The moved LSTM keeps
the winner's output dropout of 0.5, which there acts on the arm's only path into its decoder
rather than on one half of an average: a stronger regulariser, so that candidate tests the
place and this dropout together.""",
    3: """Declared after stage 2 named its winner and after that winner's first LOUO folds had been
seen (folds {prompted}), before any stage-3 run.{gaps} Validation runs of stages 1 and 2 take fold k's features,
from a CNN that saw the validation user, so they may reward leaning on video; stage 2's winner
has its arm dropout of 0.5 on the arms' only path, which we suspect pushes it that way. Stage 3 changes the
protocol, not the criterion: each validation run takes the features of the split whose test
user is its validation user, from a CNN that never saw them (`results/tuning-unseen/`). No
earlier run is reused, so the incumbent and stage 1's winner run again, and the candidates
lower the incumbent's arm dropout to 0.2 and to none. The choice is still made on validation
users only, but the change of protocol and which candidates to declare were both prompted by
those test users' scores.""",
    4: """Declared after stage 3 named its winner and before any stage-4 run, when none of that
winner's LOUO folds had finished (stage 1's and stage 2's winners' LOUO rows had been seen).
Lea et al.'s ED-TCN, whose committed predictions for these folds reach 81-83% accuracy and edit
84-85 from either modality alone, runs at 2 to 3 Hz with a kernel of 5 to 10 s; ours runs at
10 Hz (`docs/model.md`, "How Lea's own ED-TCN differs"). Each candidate changes one thing of
the incumbent, the sample rate, and keeps the kernel's span in seconds (51 samples at 10 Hz,
5.1 s): every 3rd 10 Hz sample (3.3 Hz) with kernel 17, and every 5th (2 Hz, Lea's video rate)
with kernel 11. A 10 Hz sample the model skips is scored with the label of the last sample it
took, so every stage scores the same samples. Stage 3's protocol; the incumbent's stage-3 runs
are reused.""",
    5: """Declared after stage 4 named its winner and before any stage-5 run, when no 3.3 Hz model
had been tested on a LOUO fold (stage 3's winner's LOUO fold 1 had finished). Each candidate changes
one thing of that winner: a random sample phase (each epoch takes every 3rd sample of a trial
from an offset drawn in 0 to 2, so that a run trains on every sample rather than on a third of
them; inference still starts at the first), and two of Lea et al.'s choices it does not make:
spatial dropout of 0.3 after each ED-TCN convolution (whole channels, in place of single values
at 0.2) and unweighted cross entropy. Stage 3's protocol; the incumbent's stage-4 runs are
reused.""",
    6: """Declared after stage 5 named its winner and after that winner's LOUO rows (3 seeds x 8 folds,
accuracy short of the goal's 84), GCN-KV's and TCN-KV's first folds with it had been seen,
before any stage-6 run. Each candidate changes one thing of that winner, taking three more of
Lea et al.'s choices it does not make: two levels (encoder 64, 96; decoder 96, 64, so the
arms' LSTMs run at 1/4 of the sample rate rather than 1/8), 200 epochs, and their optimiser's
rate of 1e-3 (still Adam, cosine schedule). Stage 3's protocol; the incumbent's stage-5 runs are
reused.""",
    7: """Declared after stage 6 kept its incumbent (its runner-up, the rate of 1e-3, close behind)
and before any stage-7 run; the LOUO rows seen were stage 6's and TCN-KV's folds 4 and 5 with the
incumbent. Each candidate changes one thing of the incumbent. Two are Lea et al.'s: no
smoothing term (chosen in stage 1 at 10 Hz against over-segmentation; at 3.3 Hz the incumbent
already predicts about as many segments as there are, and the term's pull at boundaries may
cost accuracy), and their video kernel's span of 10 s (kernel 33 at 3.3 Hz). The third is a
rate halfway to stage 6's runner-up, 2.5e-3. Stage 3's protocol; the incumbent's stage-5 runs are
reused.""",
    8: """Declared after stage 7 named its winner and after that winner's LOUO rows (3 seeds x 8
folds, accuracy 76.8 against the goal's 84) and GCN-KV's folds 1-5 with it had been seen, before
any stage-8 run; the stage was prompted by that accuracy. A 3.3 Hz model labels each 10 Hz sample
it skips with the last label it took, so a gesture change reaches the 10 Hz samples up to 2
samples late (1 on average); about 19 changes in 1,100 samples make that worth up to 1.7 points
of accuracy. Each candidate changes only how the skipped samples are labelled, so it is scored
from the incumbent's weights (trained again with the same seed where they had not been kept;
each record says whether they reproduce the incumbent's record): with the label of the nearest
sample taken, or with the model run from each of the 3 phases and each sample's probabilities
the mean of the 3 nearest samples' (3 times the work). Stage 3's protocol; the incumbent's
stage-7 runs are reused.""",
    9: """Declared after stage 8 named its winner and before any stage-9 run and any LOUO fold of that
winner; the LOUO rows seen were those seen at stage 8 (and GCN-KV's fold 8 with stage 7's winner,
glimpsed in a lane's log). Each arm's 13
inputs (the paper's) hold 3 Euler angles from its rotation matrix, and in fold 1's training
trials the yaw wraps, jumping by 2 pi between two samples, 588 times in 35 of the 66 arm trials:
a jump of several standard deviations in a z-scored input where the arm barely turns. Each
candidate changes only what the arms take of their 19 recorded variables (a change of the
engine's input path, weights format 4): all 19 as recorded (the rotation matrix, which does not
wrap, in place of the angles), or no rotation at all (position, linear velocity and gripper
angle, 7). Stage 3's protocol; the incumbent's stage-8 runs are reused.""",
    10: """Declared after stage 9 named its winner and before any stage-10 run and any LOUO fold of that
winner (the LOUO rows seen were those seen at stage 9, and stage 8's winner's). Two choices of the
paper's recipe that no stage had varied, each changed alone: one trial per batch (8 times the
optimiser steps of batches of 8, from as many gradient evaluations), and no weight decay (the
paper's 5e-4 is an L2 term, which Adam scales per parameter). Stage 3's protocol, but each
entrant runs seeds 0, 1 and 2 on every fold and the criterion is their mean (the incumbent's
seed-0 runs are reused, its seeds 1 and 2 run). That change was made before any stage-10 run
and after stage 9's winner's first LOUO seed (8 folds) came out 2.0 points below stage 8's in
accuracy (75.2 against 77.2) and 2.5 in edit, where the validation users had put it 0.6 ahead:
stages 5 to 9 were decided by 0.1 to 0.8 points, less than a seed moves a fold ("Each seed on
its own", below), and two of their winners (7 and 9) lost on the LOUO test users what they had
gained on the validation users. So it was prompted by test users' scores, as stage 3's was.""",
    11: """Declared after stage 10 kept its incumbent and before any stage-11 run; the LOUO rows seen
were those seen at stage 10, and one fold of the candidate's, run as a check of the engine's
ensemble path before the stage was declared: LOUO fold 1 (test user B), the incumbent's three
fold models (seeds 0 to 2) averaged, 83.6% / edit 87.7 over B's 5 trials. Stage 10 measured
what a seed moves a validation fold: the incumbent's accuracy on C spans 68.6 to 81.3 over seeds
0 to 2. The one candidate changes only inference: the incumbent as an ensemble of 3 (`members`,
weights format 5), each sample's class probabilities the mean of 3 models trained alike from
seeds 0, 1 and 2, 3 times the work at inference. It is scored from the incumbent's own stage-10
runs, with no training, so both are judged on the same 9 trained models: the ensemble's
criterion over one ensemble per fold, the incumbent's over the mean of its 3 single runs (the
incumbent's training time is the sum of its 3 seeds' runs, the ensemble's that of its
members). Stage 3's protocol otherwise; ties go to the incumbent, the cheaper.""",
    12: """Declared after stage 11 chose the ensemble and after its LOUO row (one ensemble per fold:
79.0% / edit 87.4 / F1@50 78.1, accuracy 5.0 short of the goal's 84), before any stage-12 run.
Lea et al.'s optimiser, RMSprop at Keras' defaults (rate 1e-3, rho 0.9), is the one choice of
their ED-TCN's training that no stage had tried (stage 6 tried their rate with Adam, their 200
epochs and their two levels). The candidates change only the optimiser, with its rate (the
cosine schedule, clipping and weight decay stay): the ensemble of 3 so trained, and one such
model, which the ensemble is scored from and which is an entrant too. Seeds 0 to 2 per fold, as
in stages 10 and 11; the incumbent's stage-11 runs are reused.""",
    13: """Declared after stage 12 kept its incumbent (criterion 85.9; the ensemble trained with RMSprop
85.0) and before any stage-13 run; the LOUO rows seen were those seen at stage 12. Two changes
of the incumbent, each alone, each as one model and as the ensemble of 3 scored from its runs
(as in stage 12). The arms' LSTMs back beside their ED-TCNs at the model's rate (`arm_lstm`
parallel, the paper's place): stage 2 moved them to the bottleneck at 10 Hz, where beside they
jittered, and every choice since has them there; at 3.3 Hz, with the smoothing term and kernel
33, that may no longer hold, and the LOUO rows with them beside had the higher accuracy (81.4
against 76.1 at 10 Hz, stage 1's and stage 2's winners). And each arm's pose centred on its
trial's mean (`arm_inputs` matrix_centred, weights format 6): over fold 1's training trials the
std over users of a user's mean rotation element is 1.1 to 1.2 times the std within a user
(`python -m tools pose-offsets`), so a new user's grip shifts the inputs about as much as the
motion does. Seeds 0 to 2 per fold, as in stages 10 to 12; the incumbent's stage-11 runs are
reused.""",
    14: """Declared after stage 13 kept its incumbent (criterion 85.9; the centred ensemble 84.1, the
ensemble with the LSTMs beside 82.1) and before any stage-14 run; the LOUO rows seen were those
seen at stage 12 (GCN-KV's folds 3 to 6 with stage 9's recipe ran meanwhile, unread). With the
LSTMs beside, the ensemble had the best validation accuracy of the stage (82.5 against the
incumbent's 80.6, the mean over C, F, I) but lost in edit, most on I (70.4 against 86.1), as the
LSTMs beside lost edit on I at 10 Hz in stage 1 until stage 1's dropout of 0.5 on their output
(edit on I 58.0 to 69.9). The one candidate is stage 13's with that dropout, as one model and as
the ensemble of 3 scored from its runs: two changes of the incumbent (the LSTMs' place and their
dropout), one of stage 13's candidate. Seeds 0 to 2 per fold; the incumbent's stage-11 runs are
reused.""",
    15: """Declared after stage 14 kept its incumbent (criterion 85.9; the candidate's ensemble 84.0)
and before any stage-15 run; the LOUO rows seen were those seen at stage 14 and GCN-KV's folds 1
to 4 with stage 9's recipe. With stage 1's dropout the ensemble with the LSTMs beside kept the
accuracy (83.1 against the incumbent's 80.6, the mean over C, F, I) and gained edit on I (75.3
against 70.4 without it), still short of the incumbent's (86.1). Stage 2 raised the smoothing
weight from 0.15 to 0.5 with the LSTMs beside at 10 Hz and gained edit on I (69.9 to 76.4). The
one candidate is stage 14's with that weight, as one model and as the ensemble of 3 scored from
its runs. Seeds 0 to 2 per fold; the incumbent's stage-11 runs are reused.""",
    16: """Declared after stage 15 named its winner (criterion 87.0 against 85.9) and after that
winner's first LOUO folds (fold 1: the ensemble 82.2% / edit 83.5; fold 2's single models), before
any stage-16 run. The winner's validation accuracy is 84.0 (C, F, I), and the former choice lost 2.1
points of accuracy from validation to LOUO; the LOUO goal is 84. Users differ in speed (mean trial
length 76 s for D, 151 s for G: `python -m tools.experiments.user_speed`), so the one candidate
trains each trial, each epoch, as if performed at another speed (`time_stretch` 0.25: its samples
2.25 to 3.75 rows apart in place of 3), as one model and as the ensemble of 3 scored from its runs.
Training only: the inference graph is the winner's. Seeds 0 to 2 per fold; the incumbent's stage-15
runs are reused.""" + SPEED_ERRATUM,
    17: """Declared after stage 16 named its winner (criterion 88.9 against 87.0) and before any
stage-17 run or LOUO fold of that winner; the LOUO rows seen were those seen at stage 16 and the
stage-15 winner's folds 2 and 3. The stretch of 0.25 spans speeds 0.75 to 1.25 (a ratio of 1.7),
less than the users' mean trial lengths do (76 to 151 s, a ratio of 2.0). The one candidate
stretches by 0.4 (speeds 0.6 to 1.4; its samples 1.8 to 4.2 rows apart), as one model and as the
ensemble of 3 scored from its runs. Seeds 0 to 2 per fold; the incumbent's stage-16 runs are
reused.""" + SPEED_ERRATUM,
    18: """Declared while stage 17 ran (before its decision and before any stage-18 run); the LOUO rows
seen were those seen at stage 17, the stage-16 winner's fold 1 (its ensemble 82.9% / edit 76.5,
25.2 segments per trial against 20.4 true) and its fold 2's single models. Both candidates change
only inference, so they need no training: stage 17's winner with `min_segment` 3 and 5 (each
segment of its labels shorter than 0.9 s or 1.5 s at 3.3 Hz merged into the neighbour with more
probability over it, after the ensemble's mean and before the upsampling), scored from its
members' runs. Of the 793 gestures transcribed in the Suturing trials, 9 last under 1 s and 29
under 1.5 s (`python -m tools.experiments.user_speed`), so the merge can lose few true segments.
Seeds 0 to 2 per fold; the incumbent's runs are reused. When it was declared the weights format
had no field for `min_segment`; format 7 and the engine's merge came after, before any stage-18
run. Seen after the declaration and before any stage-18 run: the engine's parity check of the
merge, on the stage-16 winner's fold-1 ensemble with `min_segment` 5, printed test user B's
scores with it.""",
    19: """Declared after stage 18 named its winner (criterion 89.4) and before any stage-19 scoring;
the LOUO rows seen were those seen at stage 18, that winner's folds 1 to 3, the stage-16 single
model's folds 1 to 4 with and without the merge, and the confusion of that winner's folds 1 to 3
("Which gestures are confused", below, as drawn at commit edbba2c; it has since taken in more
folds): G9, 4.2% of their frames, is never predicted, and the gestures recalled least (G9, G8,
G2) are among the rarer ones. That prompt came from test users,
as stage 18's did; the choice is made on C, F and I alone. The cross entropy has been unweighted
since stage 5. Both candidates change only inference, so they need no training: stage 18's winner
with each member's logits less tau times the log of its training frames' class shares (add-one
smoothed; logit adjustment, Menon et al., ICLR 2021), tau 0.5 and 1, scored from its members'
runs; the shift is folded into each member's output bias, so the engine runs such a file as any
other. Seeds 0 to 2 per fold; the incumbent's runs are reused.""",
    20: """Declared after stage 19 kept its incumbent and before any stage-20 scoring; the LOUO rows
seen were that incumbent's over all 8 folds (83.3% / edit 89.0 / F1@50 84.8: accuracy 0.7 short
of the goal's 84, test user D, the fastest, at 67.6), its members' with and without the merge,
the confusion over its 8 folds, and GCN-KV's folds 1 to 3 with the stage-16 single model's
recipe. That prompt came from test users, as stages 18's and 19's did; the choice is made on C, F
and I alone. The members are trained on each trial at speeds 0.75 to 1.25 (`time_stretch`) and
run at 1 alone. The one candidate changes only inference, so it needs no training: stage 19's
winner with each member also run at speeds 0.75 and 1.25 (its samples 2.25 and 3.75 rows apart;
test-time augmentation by the training's own stretch), each of its samples taking the mean
probabilities of the 9 runs, each run's from its sample nearest in time, before the merge
(`speeds`; 3 times the work at inference). When the stage was declared the engine did not run
it: should it win, it would ship once the engine did. Seeds 0 to 2 per fold; the incumbent's runs are reused, and ties go
to it, the cheaper. Written after the decision: weights format 8 and the engine's runs at other
speeds came after it and after the tool's LOUO scores of its winner; on validation user C the
engine's labels and probabilities equal the tool's (4815 of 4815 rows, largest probability
difference 8.4e-7).""",
}


def validation_against_test(recs: dict[str, list[dict]], louo: dict[str, list[dict]], recipes) -> str:
    """Each recipe's accuracy on a validation user (seed 0, outer-fold features) beside its LOUO
    accuracy on the same user as a test user (seed 0), on the LOUO folds seen when stage 3 was
    declared, where both records exist."""
    from .recipe import TUNE_FOLDS, USERS, validation_user
    from .search_offline import STAGE_3_PROMPTED_BY

    parts = []
    for r in recipes:
        row = louo.get(f"mrgnet@{r.name}", [])
        for k in TUNE_FOLDS:
            user = validation_user(k)
            val = [x for x in recs.get(r.name, []) if x["split"] == k and x["seed"] == 0 and x["variant"] == "mrgnet"]
            test = [x for x in row if x["split"] == USERS.index(user) + 1 and x["split"] in STAGE_3_PROMPTED_BY and x["seed"] == 0]
            if val and test:
                parts.append(f"`{r.name}` on user {user}, {val[0]['mean']['accuracy']:.1f}% as a validation user and {test[0]['mean']['accuracy']:.1f}% as a test user")
    if not parts:
        return ""
    return " Each earlier winner's accuracy on a user it was validated on (stage 1 and 2 runs) and on the same user as a LOUO test user: " + "; ".join(parts) + "."


def tuning_records(results: Path, features: str = "outer", zero_delay: bool = False) -> dict[str, list[dict]]:
    """The validation runs of one kind (results/tuning, tuning-unseen, tuning-unseen-zero-delay),
    by recipe name."""
    from .fold_runs import tuning_dir

    root = Path(results) / tuning_dir(features, zero_delay)
    recs = {}
    for f in sorted(root.glob("*/seed*/split_*.json")) if root.is_dir() else []:
        r = json.loads(f.read_text())
        recs.setdefault(r["recipe"]["name"], []).append(r)
    return recs


def protocol_runs(recs: dict[str, list[dict]], entrants, stage=None) -> dict[str, list[dict]]:
    """Each entrant's runs that the protocol counts: the stage's variant (MRG-Net), one per fold, in the protocol's
    order of folds. A stage with several seeds (`Stage.seeds_of`; none: seed 0) counts a fold
    once each of them has run, as one run whose scores are their means (training time: their sum)."""
    from .recipe import TUNE_FOLDS

    def fold(rs: list[dict]) -> dict:
        if len(rs) == 1:
            return rs[0]
        return rs[0] | {"seeds": len(rs), "train_seconds": sum(r["train_seconds"] for r in rs),
                        "seconds_per_epoch": float(np.median([r["seconds_per_epoch"] for r in rs])),
                        "mean": {k: float(np.mean([r["mean"][k] for r in rs])) for k in rs[0]["mean"]}}

    out = {}
    for c in entrants:
        seeds = stage.seeds_of(c) if stage else (0,)
        by_fold = {}
        for r in recs.get(c.name, []):
            if r["variant"] == (stage.variant if stage else "mrgnet") and r["seed"] in seeds and r["split"] in TUNE_FOLDS:
                by_fold.setdefault(r["split"], {})[r["seed"]] = r
        out[c.name] = [fold([by_fold[k][s] for s in seeds]) for k in TUNE_FOLDS if len(by_fold.get(k, {})) == len(seeds)]
    return out


def criterion(rs: list[dict]) -> float:
    """The declared criterion: the mean of validation accuracy and edit over the runs."""
    return float(np.mean([(r["mean"]["accuracy"] + r["mean"]["edit"]) / 2 for r in rs]))


def halving(runs: dict[str, list[dict]]) -> set[str]:
    """The entrants successive halving has dropped, fold by fold in the protocol's order: after
    the first j folds, among the entrants that have run all of them, those whose criterion over
    exactly those folds trails the best by more than the margin (never the paper's recipe, the
    reference). Once dropped, an entrant stays so."""
    from .recipe import HALVING_MARGIN, PAPER, TUNE_FOLDS

    dropped = set()
    for j in range(1, len(TUNE_FOLDS) + 1):
        folds = set(TUNE_FOLDS[:j])
        so_far = {n: criterion([r for r in rs if r["split"] in folds]) for n, rs in runs.items() if n not in dropped and folds <= {r["split"] for r in rs}}
        if so_far:
            top = max(so_far.values())
            dropped |= {n for n, v in so_far.items() if top - v > HALVING_MARGIN and n != PAPER.name}
    return dropped


def changes(recipe, base) -> str:
    """What `recipe` sets otherwise than `base`, as "field value" pairs."""
    was = base.to_dict()
    return ", ".join(f"{k} {getattr(recipe, k)}" for k, v in recipe.to_dict().items() if k != "name" and v != was.get(k, getattr(base, k)))


def stage_table(title: str, stage, runs: dict[str, list[dict]], text: str, labels: dict[str, str]) -> tuple[list[str], str | None]:
    """One stage: its text, each entrant's scores per fold, criterion, state and training time
    (what it changes from the incumbent, or the paper's recipe, unless `labels` names it), and
    its winner once every entrant still racing has run all folds (None before, or if none is
    left)."""
    from .recipe import PAPER, TUNE_FOLDS, entrants

    incumbent, competing = stage.incumbent, entrants(stage)
    base = incumbent or PAPER
    lines = ["", f"### {title}", "", text, "",
             f"| recipe | what it changes from `{base.name}` | fold (validation user): accuracy / edit / F1@50 | criterion | training, s/epoch |",
             "|---|---|---|---:|---|"]
    crit = {n: criterion(rs) for n, rs in runs.items() if rs}
    dropped = halving(runs)
    # The folds every entrant other than the incumbent that has run shares, for a like-for-like
    # look at the incumbent while they catch up.
    ran = [{r["split"] for r in runs[c.name]} for c in competing if runs[c.name] and c is not PAPER and c is not incumbent]
    common = sorted(set.intersection(*ran), key=TUNE_FOLDS.index) if ran else []
    for c in competing:
        rs = runs[c.name]
        what = labels.get(c.name) or changes(c, base) or "the paper's recipe"
        seeds = f", mean of {rs[0]['seeds']} seeds" if rs and rs[0].get("seeds", 1) > 1 else ""
        folds = "; ".join(f"{r['split']} ({r['validation_user']}): {r['mean']['accuracy']:.1f} / {r['mean']['edit']:.1f} / {r['mean']['f1_50']:.1f}" for r in rs) + seeds or "not run yet"
        if rs:
            cell = f"{crit[c.name]:.1f} over {len(rs)} fold{'s' if len(rs) > 1 else ''}{' (dropped)' if c.name in dropped else ''}"
            if c is incumbent and common and len(common) < len(rs):
                same = criterion([r for r in rs if r["split"] in common])
                cell += f"; {same:.1f} over fold{'s' if len(common) > 1 else ''} {', '.join(map(str, common))}"
            time_s = f"{sum(r['train_seconds'] for r in rs) / 60:.0f} min, {np.median([r['seconds_per_epoch'] for r in rs]):.1f}"
        else:
            cell, time_s = "—", "—"
        lines.append(f"| `{c.name}` | {what} | {folds} | {cell} | {time_s} |")
    # The paper's recipe is the reference, run on the first fold only.
    racing = [c.name for c in competing if c.name not in dropped and c.name != PAPER.name]
    if not racing:
        return lines + ["", f"{title}: every candidate was dropped; no winner."], None
    if not all(len(runs[n]) == len(TUNE_FOLDS) for n in racing):
        return lines + ["", f"{title} has not finished: no winner yet."], None
    # Ties go to the cheaper recipe (fewer epochs).
    epochs = {c.name: c.epochs for c in competing}
    winner = max(racing, key=lambda n: (crit[n], -epochs[n]))
    verdict = f"**{title} winner: `{winner}`** (criterion {crit[winner]:.1f})."
    others = sorted((n for n in racing if n != winner), key=lambda n: -crit[n])
    if others:
        # How close the choice was, in the units seeds move a fold by ("Each seed on its own").
        verdict += (f" The runner-up, `{others[0]}`, is {crit[winner] - crit[others[0]]:.2f} points behind over "
                    "the same folds.")
    return lines + ["", verdict], winner

# The stages declared after, and in answer to, LOUO (test-user) scores, with what prompted each, as
# its text says; within each the choice is still made on the validation users alone.
LOUO_PROMPTED = {
    3: "the stage-2 winner's first LOUO folds",
    6: "the stage-5 winner's LOUO accuracy, short of the goal's 84",
    8: "the stage-7 winner's LOUO accuracy, 76.8",
    10: "the stage-7 and stage-9 winners losing on the LOUO test users what they had gained on the validation users",
    11: "one LOUO fold of its candidate, run as a check of the engine's ensemble path",
    12: "the stage-11 ensemble's LOUO accuracy, 5.0 short of the goal's 84",
    13: "the higher LOUO accuracy of the LSTMs beside their ED-TCNs at 10 Hz",
    16: "the former choice losing 2.1 points of accuracy from validation to LOUO",
    18: "the stage-16 winner's over-segmentation on LOUO fold 1",
    19: "the gestures the incumbent confused over its LOUO folds",
    20: "the incumbent's LOUO accuracy, 0.7 short of the goal's 84",
}

PROMPTED_LABEL = "*Prompted by test users' scores: {what}. The choice among its entrants is made on the validation users alone.*"


def validation_test_folds() -> list[int]:
    """The outer folds whose test user was a validation user of the search."""
    from .recipe import TUNE_FOLDS, validation_user

    return sorted(k for k, u in TEST_USER.items() if u in {validation_user(j) for j in TUNE_FOLDS})


def tuning(results: Path, louo: dict[str, list[dict]]) -> tuple[list[str], str | None, str | None]:
    """The validation search, stage by stage: each entrant's scores per fold, its criterion, its
    state, and the stage's winner once every entrant has run all folds or been dropped. Also
    returns the search's current choice, the last decided stage's winner, and the zero-delay
    search's (None before one)."""
    from .recipe import HALVING_MARGIN, TUNE_FOLDS, entrants, validation_user
    from .search_live import SEARCHES
    from .search_offline import STAGE_3_PROMPTED_BY, STAGES
    from .recipe import PAPER as PAPER_RECIPE

    recs = {features: tuning_records(results, features) for features in {st.features for st in STAGES}}
    (zd_stage,) = SEARCHES["zero-delay"]
    zd_recs = tuning_records(results, zd_stage.features, zero_delay=True)
    if not any(recs.values()) and not zd_recs:
        return [], None, None
    seen = validation_test_folds()
    clean = sorted(k for k in TEST_USER if k not in seen)
    prompted = f"{STAGE_3_PROMPTED_BY[0]}-{STAGE_3_PROMPTED_BY[-1]}"
    lines = ["", TUNING_HEAD.format(folds=", ".join(map(str, TUNE_FOLDS)), tests=", ".join(TEST_USER[k] for k in TUNE_FOLDS),
                                    vals=", ".join(validation_user(k) for k in TUNE_FOLDS), margin=HALVING_MARGIN,
                                    val_folds=", ".join(map(str, seen)), clean_folds=", ".join(map(str, clean)),
                                    clean=", ".join(TEST_USER[k] for k in clean),
                                    prompted=prompted)]
    standing = None  # the winner of the last stage decided
    glance = []  # one row per stage judged, for the overview above the stages
    for number, stage in enumerate(STAGES, 1):
        incumbent = stage.incumbent
        if incumbent and incumbent.name != standing:
            # A stage was declared against the winner the last one had then.
            lines += ["", f"Stage {number} is declared against `{incumbent.name}`, which is not stage {number - 1}'s winner on these records: it is not judged."]
            break
        runs = protocol_runs(recs[stage.features], entrants(stage), stage)
        text = STAGE_TEXT[number]
        if number == 2:
            low = min(runs[incumbent.name], key=lambda r: r["mean"]["edit"])
            text = text.format(edit=np.mean([r["mean"]["edit"] for r in runs[incumbent.name]]), low_edit=low["mean"]["edit"], low_user=low["validation_user"])
        if number == 3:
            text = text.format(gaps=validation_against_test(recs["outer"], louo, (stage.reentered[0], incumbent)),
                               prompted=prompted)
        if number in LOUO_PROMPTED:
            text = PROMPTED_LABEL.format(what=LOUO_PROMPTED[number]) + "\n\n" + text
        labels = {}
        if incumbent:
            labels[incumbent.name] = f"the incumbent, stage {number - 1}'s winner" + (", run again" if stage.features != STAGES[number - 2].features else "")
        for c in stage.reentered:
            labels[c.name] = f"{changes(c, incumbent)}: stage {next(i for i, st in enumerate(STAGES, 1) if c in st.candidates)}'s winner, run again"
        table, winner = stage_table(f"Stage {number}", stage, runs, text, labels)
        lines += table
        tried = "; ".join(changes(c, incumbent or PAPER_RECIPE) or "the paper's recipe" for c in stage.candidates)
        if winner is None:
            decision = "not decided yet"
        elif incumbent and winner == incumbent.name:
            decision = f"kept the incumbent ({criterion(runs[winner]):.1f})"
        else:
            won = next(c for c in entrants(stage) if c.name == winner)
            decision = f"{changes(won, incumbent or PAPER_RECIPE) or 'the paper recipe'} ({criterion(runs[winner]):.1f})"
        glance.append(f"| {number} | {tried} | {decision} | {LOUO_PROMPTED.get(number, 'no')} |")
        if winner is None:
            break
        standing = winner
    lines[2:2] = ["", GLANCE_HEAD, "", "| stage | candidates (each one's change from the incumbent) | decision (criterion) | prompted by test users' scores |",
                  "|---:|---|---|---|"] + glance
    if standing:
        once = "" if f"mrgnet@{standing}" in louo else " (once run)"
        lines += ["", f"The search's current choice is `{standing}`: its LOUO rows are the `@{standing}` rows of the table above{once}."]
    else:
        lines += ["", "No LOUO row uses a tuned recipe yet."]
    table, zd_winner = stage_table("Zero-delay search, stage 1", zd_stage, protocol_runs(zd_recs, entrants(zd_stage)), ZERO_DELAY_TEXT,
                                   {zd_stage.incumbent.name: "the incumbent, the zero-delay default's recipe when the search was declared"})
    lines += ["", ZERO_DELAY_HEAD.format(folds=", ".join(map(str, TUNE_FOLDS)), vals=", ".join(validation_user(k) for k in TUNE_FOLDS))] + table
    if zd_winner:
        once = "" if f"mrgnet_zero_delay@{zd_winner}" in louo else " (once run)"
        lines += ["", f"The zero-delay search's current choice is `{zd_winner}`: its LOUO rows are `mrgnet_zero_delay@{zd_winner}` and `mrgnet_causal@{zd_winner}` in the table above{once}."]
    return lines, standing, zd_winner

GLANCE_HEAD = """### The stages at a glance

Each stage's candidates, as their change from the incumbent, and its decision with the winner's
criterion; the stages below give each entrant's scores, and why each stage was declared."""

ZERO_DELAY_HEAD = """## Choosing a zero-delay recipe on validation users

The model `mrgnet stream` runs is causal with zero decision delay, and a recipe chosen for the
offline model need not suit it (`weights/README.md`: the offline winner's graph did not fit its
training trials zero-delay). So it has a search of its own, with stage 3's protocol: outer folds
{folds}, validation users {vals}, features from the split that tests the validation user, the
same criterion and halving; records in `results/tuning-unseen-zero-delay/`. As there, the
feature CNNs were trained with the outer folds' test users, and no fold is clean: no
zero-delay MRG-Net had been tested on any LOUO fold when the search was declared, but the
incumbent's offline LOUO folds 1-5 had been seen. Reproduce:
`python -m tools tune --search zero-delay --recipes NAME`."""

ZERO_DELAY_TEXT = """Declared after the offline search's stage 3 and before any of its own runs. The incumbent is
the recipe of the zero-delay default shipped then (stage 1's winner, the arm LSTMs beside the
ED-TCNs at the full rate, kernel 51). On a small training set the video ED-TCN alone fitted zero-delay as
it does offline with kernel 9, and not with 51 (`python -m tools.experiments.causal_fit`; no
kernel-9 MRG-Net was tried), so both
candidates take kernel 9: with the arm LSTMs at the bottleneck (the offline winner's graph),
and beside, as the incumbent."""
