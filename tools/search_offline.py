"""The offline search's stages (the paper's recipe against candidates on validation users, 20
stages) and the zero-delay search's, each declared here before any of its runs; the protocol is
tools/recipe.py's and docs/results-appendix.md's."""

from __future__ import annotations

import dataclasses

from .recipe import PAPER, Recipe, Stage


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

# The LOUO folds of the stage-2 winner seen when stage 3 was declared.
STAGE_3_PROMPTED_BY = range(1, 7)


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
