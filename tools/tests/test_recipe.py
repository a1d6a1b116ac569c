"""Training recipes and the searches declared with them: each recipe is what its stage says it
changes, bad settings are refused, and the validation protocol keeps the test user out."""

import dataclasses

import pytest
import torch

from tools import jigsaws
from tools.jigsaws import user_of
from tools.model import ModelConfig
from tools.recipe import PAPER, Recipe, Stage, unseen_features_split, validation_user
from tools.recipe_index import CANDIDATES, RECIPES, ROWS, get
from tools.search_offline import STAGES, WINNER_1, WINNER_2
from tools.fold_runs import row_name, split_validation
from tools.train import train_model
from tools.tests.synthetic import SMALL, synthetic_trials


def test_paper_recipe_is_the_papers():
    assert (PAPER.epochs, PAPER.batch_size, PAPER.lr, PAPER.schedule) == (100, 8, 5e-3, "constant")
    assert PAPER.smooth_weight == PAPER.clip_norm == PAPER.lstm_dropout == 0
    assert CANDIDATES[0] is PAPER and len(RECIPES) == len(CANDIDATES) + len(ROWS)


def test_each_later_candidate_changes_one_thing_of_its_incumbent():
    first, second, third, *_ = STAGES
    assert first.incumbent is None and first.candidates[0] is PAPER and WINNER_1 in first.candidates
    assert second.incumbent is WINNER_1 and WINNER_2 in second.candidates and third.incumbent is WINNER_2
    for stage in (second, third):
        for c in stage.candidates:
            changed = {k for k, v in c.to_dict().items() if v != stage.incumbent.to_dict()[k]}
            assert len(changed - {"name"}) == 1, c
    assert {c.arm_lstm for c in second.candidates} == {"parallel", "bottleneck"}
    assert {c.lstm_dropout for c in third.candidates} == {0.2, 0.0}
    assert len({c.name for c in CANDIDATES}) == len(CANDIDATES)


def test_stage_three_changes_the_features_and_runs_earlier_winners_again():
    assert [st.features for st in STAGES] == ["outer", "outer"] + ["unseen"] * (len(STAGES) - 2)
    assert STAGES[2].reentered == (WINNER_1,)
    # The split that tests the validation user: its CNN never saw them.
    assert [unseen_features_split(k) for k in (1, 4, 7, 8)] == [2, 5, 8, 1]
    assert all(validation_user(k) == "BCDEFGHI"[unseen_features_split(k) - 1] for k in range(1, 9))
    with pytest.raises(ValueError, match="stage features must be one of outer, unseen"):
        Stage(None, (PAPER,), features="all")


@pytest.mark.parametrize("bad", [dict(schedule="step"), dict(epochs=0), dict(lr=0), dict(lstm_dropout=1.0), dict(smooth_tau=0), dict(clip_norm=-1), dict(arm_lstm="mid"), dict(kernel=1), dict(kernel=1026)])
def test_bad_recipe_is_refused(bad):
    with pytest.raises(ValueError, match="recipe"):
        Recipe(name="x", **bad)


def test_unknown_recipe_names_the_choices():
    with pytest.raises(ValueError, match="paper"):
        get("nope")


def test_validation_protocol_keeps_users_apart():
    assert [validation_user(k) for k in (1, 4, 7, 8)] == ["C", "F", "I", "B"]
    assert user_of("Suturing_C003") == "C"
    pool = synthetic_trials()  # users B, C, D, E
    train, val = split_validation(pool, 1)  # split 1 tests B; C validates
    assert {user_of(t.name) for t in val} == {"C"} and "C" not in {user_of(t.name) for t in train}
    with pytest.raises(jigsaws.DataError, match="validation user F"):
        split_validation(pool, 4)


def test_row_names():
    assert row_name("mrgnet", False) == "mrgnet"
    assert row_name("pure_kin", True, get("smooth")) == "pure_kin_causal@smooth"
    assert row_name("mrgnet", True, zero_delay=True) == "mrgnet_zero_delay"


@pytest.mark.parametrize("stride", [0, 11])
def test_a_sample_stride_out_of_range_is_refused(stride):
    with pytest.raises(ValueError, match="sample_stride must be 1 to 10"):
        Recipe(name="x", sample_stride=stride)


def test_stage_four_lowers_the_rate_and_keeps_the_kernels_span_in_seconds():
    from tools.search_offline import STAGE_4, WINNER_3

    fourth = STAGES[3]
    assert fourth.incumbent is WINNER_3 and WINNER_3.name == "smooth_cosine_mid" and fourth.features == "unseen"
    span = 51 / 10  # seconds of the incumbent's kernel at 10 Hz
    for c in STAGE_4:
        changed = {k for k, v in c.to_dict().items() if v != WINNER_3.to_dict()[k]}
        assert changed == {"name", "sample_stride", "kernel"}, c
        assert c.kernel % 2 == 1 and abs(c.kernel * c.sample_stride / 10 - span) <= c.sample_stride / 10, c
    assert {c.sample_stride for c in STAGE_4} == {3, 5}


@pytest.mark.parametrize("bad, message", [(dict(random_phase=True), "random_phase needs a sample_stride above 1"), (dict(spatial_dropout=1.0), "spatial_dropout must be in")])
def test_lea_options_out_of_range_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        Recipe(name="x", **bad)


def test_stage_five_changes_one_thing_of_stage_fours_winner():
    from tools.search_offline import STAGE_5, WINNER_4

    assert STAGES[4].incumbent is WINNER_4 and WINNER_4.name == "smooth_cosine_mid_s3" and STAGES[4].features == "unseen"
    changed = [{k for k, v in c.to_dict().items() if v != WINNER_4.to_dict()[k]} - {"name"} for c in STAGE_5]
    assert changed == [{"random_phase"}, {"spatial_dropout"}, {"class_weights"}]


def test_stage_six_changes_one_thing_of_stage_fives_winner():
    from tools.search_offline import STAGE_6, WINNER_5

    assert STAGES[5].incumbent is WINNER_5 and WINNER_5.name == "smooth_cosine_mid_s3_unweighted" and STAGES[5].features == "unseen"
    changed = [{k for k, v in c.to_dict().items() if v != WINNER_5.to_dict()[k]} - {"name"} for c in STAGE_6]
    assert changed == [{"encoder", "decoder"}, {"epochs"}, {"lr"}]
    assert STAGE_6[0].encoder == (64, 96) and STAGE_6[0].decoder == (96, 64)


def test_stage_seven_changes_one_thing_of_the_incumbent_stage_six_kept():
    from tools.search_offline import STAGE_7, WINNER_5

    assert STAGES[6].incumbent is WINNER_5 and STAGES[6].features == "unseen"
    changed = [{k: v for k, v in c.to_dict().items() if v != WINNER_5.to_dict()[k] and k != "name"} for c in STAGE_7]
    assert changed == [{"smooth_weight": 0.0}, {"kernel": 33}, {"lr": 2.5e-3}]


def test_stage_eight_changes_only_how_skipped_samples_are_labelled():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_7, STAGE_8, WINNER_7

    assert WINNER_7 is STAGE_7[1] and STAGES[7].incumbent is WINNER_7 and STAGES[7].features == "unseen"
    changed = [{k: v for k, v in c.to_dict().items() if v != WINNER_7.to_dict()[k] and k != "name"} for c in STAGE_8]
    assert changed == [{"upsample": "nearest"}, {"upsample": "phases"}]
    # Each is scored from the incumbent's weights; a recipe that trains otherwise is its own.
    assert [training_twin(c) for c in STAGE_8] == [WINNER_7, WINNER_7] and training_twin(WINNER_7) is WINNER_7
    # One no declared recipe trains as with labels held trains itself.
    own = Recipe(name="x", sample_stride=4, upsample="nearest")
    assert training_twin(own) is own
    with pytest.raises(ValueError, match="upsample must be one of hold, nearest, phases"):
        Recipe(name="x", sample_stride=3, upsample="linear")
    with pytest.raises(ValueError, match="upsample nearest needs a sample_stride above 1"):
        Recipe(name="x", upsample="nearest")


def test_stage_nine_changes_only_the_arms_inputs():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_8, STAGE_9, WINNER_8

    assert WINNER_8 is STAGE_8[0] and STAGES[8].incumbent is WINNER_8 and STAGES[8].features == "unseen"
    changed = [{k: v for k, v in c.to_dict().items() if v != WINNER_8.to_dict()[k] and k != "name"} for c in STAGE_9]
    assert changed == [{"arm_inputs": "matrix"}, {"arm_inputs": "no_rotation"}]
    # They train as no earlier recipe does, so each trains its own weights.
    assert [training_twin(c) for c in STAGE_9] == list(STAGE_9)
    with pytest.raises(ValueError, match="arm_inputs must be one of euler, matrix, no_rotation"):
        Recipe(name="x", arm_inputs="quaternion")


def test_stage_ten_changes_one_choice_of_the_papers_recipe():
    from tools.search_offline import STAGE_9, STAGE_10, WINNER_9

    assert WINNER_9 is STAGE_9[0] and STAGES[9].incumbent is WINNER_9 and STAGES[9].features == "unseen"
    changed = [{k: v for k, v in c.to_dict().items() if v != WINNER_9.to_dict()[k] and k != "name"} for c in STAGE_10]
    assert changed == [{"batch_size": 1}, {"weight_decay": 0.0}]
    assert (PAPER.batch_size, PAPER.weight_decay) == (WINNER_9.batch_size, WINNER_9.weight_decay) == (8, 5e-4)


def test_stage_eleven_changes_only_how_many_models_predict():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_10, STAGE_11, WINNER_10, WINNER_9

    assert WINNER_10 is WINNER_9 and WINNER_10 not in STAGE_10 and STAGES[10].incumbent is WINNER_10
    (ensemble,) = STAGE_11
    assert {k: v for k, v in ensemble.to_dict().items() if v != WINNER_10.to_dict()[k] and k != "name"} == {"members": 3}
    # Scored from the incumbent's stage-10 runs: one ensemble of seeds 0 to 2 per fold.
    assert training_twin(ensemble) is WINNER_10 and STAGES[10].seeds_of(ensemble) == (0,) and STAGES[10].seeds_of(WINNER_10) == (0, 1, 2)


def test_stage_twelve_changes_only_the_optimiser_and_its_rate():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_12, WINNER_9, WINNER_11
    from tools.train import optimizer

    single, ensemble = STAGE_12
    assert STAGES[11].incumbent is WINNER_11 and STAGES[11].seeds == (0, 1, 2)
    for c, base in ((single, WINNER_9), (ensemble, WINNER_11)):
        assert {k: v for k, v in c.to_dict().items() if v != base.to_dict()[k] and k != "name"} == {"optimizer": "rmsprop", "lr": 1e-3}
    # The ensemble is scored from the single model's runs, one ensemble of seeds 0 to 2 a fold.
    assert training_twin(ensemble) is single and STAGES[11].seeds_of(ensemble) == (0,) and STAGES[11].seeds_of(single) == (0, 1, 2)
    w = [torch.nn.Parameter(torch.ones(2))]
    opt = optimizer(single, w)
    assert isinstance(opt, torch.optim.RMSprop) and opt.defaults["alpha"] == 0.9 and opt.defaults["eps"] == 1e-7
    assert opt.defaults["lr"] == 1e-3 and opt.defaults["weight_decay"] == 5e-4
    assert isinstance(optimizer(WINNER_9, w), torch.optim.Adam)
    # It trains, and not as Adam does.
    trials = synthetic_trials()
    norm = jigsaws.normalisation(trials)
    torch.set_num_threads(1)
    got = [train_model(ModelConfig(**SMALL), trials, norm, 0, torch.device("cpu"), Recipe(name=o, optimizer=o, epochs=2), log=lambda _: None).model for o in ("adam", "rmsprop")]
    assert not torch.equal(got[0].fc.weight, got[1].fc.weight)
    with pytest.raises(ValueError, match="optimizer must be one of adam, rmsprop"):
        Recipe(name="x", optimizer="sgd")


def test_stage_thirteen_moves_the_arms_lstm_back_or_centres_the_arms_pose():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_13, WINNER_9, WINNER_12

    assert STAGES[12].incumbent is WINNER_12 and STAGES[12].seeds == (0, 1, 2) and STAGES[12].features == "unseen"
    parallel, centred, parallel_x3, centred_x3 = STAGE_13
    for c, base, change in (
        (parallel, WINNER_9, {"arm_lstm": "parallel"}),
        (centred, WINNER_9, {"arm_inputs": "matrix_centred"}),
        (parallel_x3, WINNER_12, {"arm_lstm": "parallel"}),
        (centred_x3, WINNER_12, {"arm_inputs": "matrix_centred"}),
    ):
        assert {k: v for k, v in c.to_dict().items() if v != base.to_dict()[k] and k != "name"} == change
    # Each ensemble is scored from its single model's runs; the singles train their own.
    assert training_twin(parallel_x3) is parallel and training_twin(centred_x3) is centred
    assert training_twin(parallel) is parallel and training_twin(centred) is centred
    assert STAGES[12].seeds_of(centred_x3) == (0,) and STAGES[12].seeds_of(centred) == (0, 1, 2)


def test_stage_fourteen_gives_the_lstms_beside_stage_ones_dropout():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_13, STAGE_14, WINNER_13

    assert STAGES[13].incumbent is WINNER_13 and STAGES[13].seeds == (0, 1, 2) and STAGES[13].features == "unseen"
    single, ensemble = STAGE_14
    for c, base in ((single, STAGE_13[0]), (ensemble, STAGE_13[2])):
        assert {k: v for k, v in c.to_dict().items() if v != base.to_dict()[k] and k != "name"} == {"lstm_dropout": 0.5}
    assert single.arm_lstm == "parallel" and ensemble.members == 3
    assert training_twin(ensemble) is single and training_twin(single) is single


def test_stage_fifteen_smooths_stage_fourteens_candidate_more():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_14, STAGE_15, WINNER_14

    assert STAGES[14].incumbent is WINNER_14 and STAGES[14].seeds == (0, 1, 2) and STAGES[14].features == "unseen"
    single, ensemble = STAGE_15
    for c, base in ((single, STAGE_14[0]), (ensemble, STAGE_14[1])):
        assert {k: v for k, v in c.to_dict().items() if v != base.to_dict()[k] and k != "name"} == {"smooth_weight": 0.5}
    assert training_twin(ensemble) is single and training_twin(single) is single


def test_stage_nineteen_adjusts_the_logits_of_stage_eighteens_winner_by_the_class_prior():
    from tools.recipe import MAX_PRIOR_ADJUST
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_16, STAGE_18, STAGE_19, WINNER_18

    stage = STAGES[18]
    assert WINNER_18 is STAGE_18[1] and stage.incumbent is WINNER_18 and stage.candidates == STAGE_19 and stage.seeds == (0, 1, 2) and stage.features == "unseen"
    assert [c.prior_adjust for c in STAGE_19] == [0.5, 1.0] and [c.name for c in STAGE_19] == [f"{WINNER_18.name}_prior05", f"{WINNER_18.name}_prior10"]
    for c in STAGE_19:
        # Inference only: the same training, scored from the same single models' runs.
        assert c.training() == WINNER_18.training() and training_twin(c) is STAGE_16[0] and stage.seeds_of(c) == (0,)
        assert dataclasses.replace(c, name="x", prior_adjust=0.0) == dataclasses.replace(WINNER_18, name="x")
    assert training_twin(dataclasses.replace(STAGE_16[0], name="p", prior_adjust=0.5)) is STAGE_16[0]
    for bad in (-0.1, MAX_PRIOR_ADJUST + 0.1):
        with pytest.raises(ValueError, match="prior_adjust must be from 0"):
            Recipe(name="x", prior_adjust=bad)


def test_the_rows_recipe_is_the_choice_less_the_ensemble_scored_from_the_single_models():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_16, WINNER_17

    (row,) = ROWS
    assert row.members == 1 and row.min_segment == 5 == RECIPES[WINNER_17.name + "_min5"].min_segment
    assert dataclasses.replace(row, name="x", min_segment=0) == dataclasses.replace(STAGE_16[0], name="x")
    assert training_twin(row) is STAGE_16[0] and row.training() == RECIPES[WINNER_17.name + "_min5"].training()
    # No stage compares it: it was declared after stage 18's decision, for rows only.
    assert all(row not in s.candidates + s.reentered + ((s.incumbent,) if s.incumbent else ()) for s in STAGES)


@pytest.mark.parametrize("number, stretch", [(16, 0.25), (17, 0.4)])
def test_stages_sixteen_and_seventeen_stretch_the_last_winner_in_time(number, stretch):
    from tools import search_offline
    from tools.recipe_index import training_twin

    before, stage = getattr(search_offline, f"STAGE_{number - 1}"), STAGES[number - 1]
    assert stage.incumbent is getattr(search_offline, f"WINNER_{number - 1}") is before[1] and stage.seeds == (0, 1, 2) and stage.features == "unseen"
    single, ensemble = stage.candidates
    for c, base in ((single, before[0]), (ensemble, before[1])):
        assert {k: v for k, v in c.to_dict().items() if v != base.to_dict()[k] and k != "name"} == {"time_stretch": stretch}
    assert training_twin(ensemble) is single and training_twin(single) is single


@pytest.mark.parametrize("bad, message", [(dict(time_stretch=1.0), "time_stretch must be in"), (dict(time_stretch=-0.1), "time_stretch must be in"), (dict(time_stretch=0.2, sample_stride=3, random_phase=True), "random_phase adds nothing to it")])
def test_time_stretch_out_of_range_or_with_a_random_phase_is_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        Recipe(name="x", **bad)


def test_stage_twenty_runs_stage_nineteens_winner_at_the_training_stretchs_ends_too():
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_16, STAGE_20, WINNER_18, WINNER_19, WINNER_20

    stage = STAGES[19]
    assert WINNER_19 is WINNER_18 and WINNER_20 is STAGE_20[0] and stage.incumbent is WINNER_19 and stage.candidates == STAGE_20 and stage.seeds == (0, 1, 2) and stage.features == "unseen"
    (c,) = STAGE_20
    assert c.name == f"{WINNER_19.name}_speeds3" and c.speeds == (0.75, 1.0, 1.25) and c.speeds[0] == 1 - c.time_stretch
    # Inference only: the same training, scored from the same single models' runs.
    assert c.training() == WINNER_19.training() and training_twin(c) is STAGE_16[0] and stage.seeds_of(c) == (0,)
    assert dataclasses.replace(c, name="x", speeds=(1.0,)) == dataclasses.replace(WINNER_19, name="x") and c.post_processed
    # A record's JSON list reads back as the recipe it was written from.
    assert Recipe(**(c.to_dict() | {"speeds": [0.75, 1, 1.25]})) == c


@pytest.mark.parametrize(
    "bad",
    [dict(speeds=()), dict(speeds=(0.75,)), dict(speeds=(1.25, 1.0)), dict(speeds=(1.0, 1.0)), dict(speeds=(0.4, 1.0)), dict(speeds=(1.0, 1.6)),
     dict(speeds=(1.0, 1.25), sample_stride=1), dict(speeds=(1.0, 1.25), sample_stride=3, upsample="phases")],
)
def test_bad_speeds_are_refused(bad):
    with pytest.raises(ValueError, match="speeds"):
        Recipe(name="x", **bad)
