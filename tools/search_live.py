"""The live searches (issue #42), each declared here before any of its runs, and `SEARCHES`, every
search's stages by name: the first live search's training and filter stages, the look-ahead
search, and the later searches' filters and ensembles."""

from __future__ import annotations

import dataclasses

from .delay import NO_DELAY
from .recipe import Recipe, Stage
from .search_offline import STAGE_16, STAGES, WINNER_1, ZERO_DELAY_1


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
# A fifth live search (issue #42), declared on 2026-12-25 before any of its runs, after the fourth
# search's LOUO rows had been seen (Pure-Kin's ensemble of 3 misses 80 accuracy at 1 s by 0.72,
# 79.28 / 82.05 against 80 / 80), which prompted it. The page reports it as a search that came
# after test scores were seen.
# The idea: distillation from an offline teacher (recipe field `distill_weight`, tools/distill.py),
# which sees the samples after each one that the causal student cannot, as streaming speech
# recognisers learn from full-context ones. The teacher is the offline search's single model
# (STAGE_16[0], what the shipped offline ensemble's members train as), seed 0, trained on the
# student's own training trials; two teachers: Pure-Kin's own (kinematics), and MRG-Net's
# (kinematics and video features: the student never sees video, only what the teacher made of
# it). One weight and temperature, Hinton et al.'s usual ones: distill_weight 0.5, T 2. The
# student is the first search's stage-1 winner otherwise.
# `live-5-kin`, one stage per budget of LIVE_BUDGETS: the incumbent is the fourth search's
# choice at that budget (the third search's ensemble of 3 with its filter); the candidates the
# same filter on an ensemble of 3 distilled members (seeds 0 to 2), one per teacher. The first
# search's protocol: outer folds 1, 4, 7, validation users C, F, I, unseen features, criterion
# the mean of validation accuracy and edit, successive halving by HALVING_MARGIN; a candidate
# wins only with a higher criterion (ties go to the incumbent, then to the earlier candidate).
# One file holds one ensemble, so the shipped training is the one whose entrants win more of the
# four budgets (ties to the incumbent's, then the earlier teacher's), each budget with its
# filter. The LOUO rows of a changed training run after every stage is decided: 3 ensemble seeds
# x 8 folds (members 0 to 8), each fold's teacher the offline row's seed-0 fold run.
# MRG-Net's live model is not tried: its shipped single model is 5.2 points short of 82 accuracy
# at 1 s, and its ensemble of 3, whose push is past the 10 ms p99 budget, 2.3; a gain of that
# size is not what distillation is expected to give, and the lanes' hours go to Pure-Kin.
LIVE_5_TEACHER = STAGE_16[0]
LIVE_5_TRAIN = tuple(
    dataclasses.replace(LIVE_WINNER_1, name=f"{LIVE_WINNER_1.name}_kd_{tag}", distill_weight=0.5, distill_temperature=2.0, teacher=LIVE_5_TEACHER.name, teacher_variant=variant)
    for tag, variant in (("kin", ""), ("mrgnet", "mrgnet"))
)


def _live_5_candidate(student: Recipe, chosen: Recipe) -> Recipe:
    """`chosen`'s filter and ensemble (a recipe of LIVE_WINNER_1's training) on `student`'s."""
    suffix = chosen.name.removeprefix(LIVE_WINNER_1.name)
    return dataclasses.replace(student, name=student.name + suffix, lookahead=chosen.lookahead, hold_window=chosen.hold_window, hold_margin=chosen.hold_margin, members=chosen.members)


def _live_5_stage(budget: float) -> Stage:
    incumbent = _CHOSEN[LIVE_4_INCUMBENTS["pure_kin"][budget]]
    return Stage(incumbent, tuple(_live_5_candidate(s, incumbent) for s in LIVE_5_TRAIN), features="unseen", zero_delay=True, variant="pure_kin", seeds=(0, 1, 2))


LIVE_5 = tuple(_live_5_stage(b) for b in LIVE_BUDGETS)
LIVE_5_ENSEMBLES = tuple(c for st in LIVE_5 for c in st.candidates)
SEARCHES |= {"live-5-kin": LIVE_5}
