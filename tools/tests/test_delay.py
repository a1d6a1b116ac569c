"""The delay filter: its rule by hand, that no label depends on a probability later than its
look-ahead, and the live search's declared grid."""

from pathlib import Path

import numpy as np
import pytest

from tools import export
from tools.delay import NO_DELAY, delay_filter, delay_seconds, lookahead_within
from tools.recipe import Recipe
from tools.recipe_index import RECIPES, training_twin
from tools.search_live import LIVE_3_INCUMBENTS, LIVE_BUDGETS, LIVE_MARGINS, LIVE_TRAIN, LIVE_WINDOWS_S, LIVE_WINNER_1, SEARCHES, live_filters, live_late_filters


def test_no_filter_is_the_argmax():
    p = np.random.default_rng(0).dirichlet(np.ones(5), size=200)
    assert (delay_filter(p, *NO_DELAY) == p.argmax(axis=1)).all()


def test_the_rule_by_hand():
    # Two classes; class 1 leads at samples 2 and 5 only, by 0.2 and 0.6.
    p = np.array([[0.9, 0.1], [0.8, 0.2], [0.4, 0.6], [0.9, 0.1], [0.7, 0.3], [0.2, 0.8], [0.1, 0.9]])
    assert delay_filter(p, 0, 0, 0.0).tolist() == [0, 0, 1, 0, 0, 1, 1]
    # A margin of 0.3 keeps class 0 through sample 2's doubt (0.6 - 0.4 = 0.2), not sample 5's.
    assert delay_filter(p, 0, 0, 0.3).tolist() == [0, 0, 0, 0, 0, 1, 1]
    # A look-ahead of 1: sample 1's mean is (0.6, 0.4) with sample 2's, sample 4's (0.45, 0.55).
    assert delay_filter(p, 1, 0, 0.0).tolist() == [0, 0, 0, 0, 1, 1, 1]
    # A window of 1 sample before: sample 2's mean is (0.6, 0.4), sample 5's (0.45, 0.55).
    assert delay_filter(p, 0, 1, 0.0).tolist() == [0, 0, 0, 0, 0, 1, 1]
    # A mean from 1 sample after to the look-ahead of 1: sample j takes sample j + 1's
    # probabilities (the last sample its own).
    assert delay_filter(p, 1, -1, 0.0).tolist() == [0, 1, 0, 0, 1, 1, 1]
    # From 1 after to 2 after: sample 0's mean is (0.6, 0.4), sample 3's (0.45, 0.55); the last
    # two start at the last sample.
    assert delay_filter(p, 2, -1, 0.0).tolist() == [0, 0, 0, 1, 1, 1, 1]
    with pytest.raises(ValueError, match="past the look-ahead"):
        delay_filter(p, 1, -2, 0.0)


@pytest.mark.parametrize("ahead,window,margin", [(0, 0, 0.0), (1, 0, 0.1), (3, 6, 0.2), (6, 13, 0.4), (1, -1, 0.0), (3, -2, 0.2), (6, -3, 0.1)])
def test_no_label_depends_on_a_probability_past_its_look_ahead(ahead, window, margin):
    rng = np.random.default_rng(ahead + window)
    p = rng.dirichlet(np.ones(4) * 0.3, size=300)
    base = delay_filter(p, ahead, window, margin)
    moved = 0
    for t in (0, 17, 150, 250):
        # Everything after t + ahead changes: no label up to t may move.
        q = p.copy()
        q[t + ahead + 1:] = rng.dirichlet(np.ones(4) * 0.3, size=len(q) - t - ahead - 1)
        assert (delay_filter(q, ahead, window, margin)[:t + 1] == base[:t + 1]).all()
        # Sample t + ahead itself is read: one class made certain from there on can move label t.
        for c in range(4):
            r = p.copy()
            r[t + ahead:] = np.eye(4)[c]
            moved += delay_filter(r, ahead, window, margin)[t] != base[t]
    assert moved > 0, "no label moved with the sample its look-ahead reads: the test shows nothing"


def test_budgets_in_samples():
    assert [lookahead_within(b, 3) for b in LIVE_BUDGETS] == [0, 1, 3, 6]
    assert [lookahead_within(b, 1) for b in LIVE_BUDGETS] == [0, 5, 10, 20]
    assert delay_seconds(3, 3) == pytest.approx(0.9) and delay_seconds(6, 3) <= 2.0


def test_the_live_searches_are_declared_whole():
    for name, variant in (("live-kin", "pure_kin"), ("live-mrgnet", "mrgnet")):
        (first, *_) = SEARCHES[name]
        assert first.variant == variant and first.zero_delay and first.features == "unseen"
        assert first.candidates == LIVE_TRAIN
    for model in LIVE_TRAIN:
        assert model.upsample == "hold" and not model.delay_filtered
        for b in LIVE_BUDGETS:
            grid = live_filters(model, b)
            assert len(grid) == len(LIVE_WINDOWS_S) * len(LIVE_MARGINS) and len({r.name for r in grid}) == len(grid)
            assert all(r.lookahead == lookahead_within(b, model.sample_stride) for r in grid)
            # Every filter is scored from the model's weights, with no training.
            assert all(training_twin(r) is model for r in grid[1:] if r.delay_filtered)
            assert (grid[0] is model) == (b == 0)


@pytest.mark.parametrize("bad", [dict(lookahead=-1), dict(hold_window=61), dict(hold_margin=1.5), dict(lookahead=1, hold_window=-2), dict(hold_window=-1), dict(lookahead=2, upsample="nearest", sample_stride=3), dict(lookahead=1, min_segment=5)])
def test_bad_filters_are_refused(bad):
    with pytest.raises(ValueError):
        Recipe(name="bad", **bad)


def test_a_weights_files_delays_are_checked():
    assert export.delays_problem([{"lookahead": 0, "window": 3, "margin": 0.1}, {"lookahead": 3, "window": 3, "margin": 0.2}], True, 1, "hold") is None
    assert export.delays_problem([{"lookahead": 3, "window": -3, "margin": 0.1}], True, 1, "hold") is None
    assert "minus the lookahead" in export.delays_problem([{"lookahead": 3, "window": -4, "margin": 0.1}], True, 1, "hold")
    ok = [{"seconds": 0.0, "lookahead": 0, "window": 0, "margin": 0}, {"seconds": 0.9, "lookahead": 3, "window": 0, "margin": 0}]
    assert export.delays_problem(ok, True, 1, "hold", stride=3) is None
    assert "is 0.9 s" in export.delays_problem([ok[0], ok[1] | {"seconds": 1.0}], True, 1, "hold", stride=3)
    assert "live model" in export.delays_problem([{"lookahead": 0, "window": 0, "margin": 0}], False, 1, "hold")
    assert "increasing" in export.delays_problem([{"lookahead": 3, "window": 0, "margin": 0}, {"lookahead": 1, "window": 0, "margin": 0}], True, 1, "hold")
    assert "margin" in export.delays_problem([{"lookahead": 0, "window": 0, "margin": 2}], True, 1, "hold")


def test_the_filter_stages_take_stage_ones_winner_and_the_declared_grid():
    from tools.search_live import LIVE_WINNER_1

    for name in ("live-kin", "live-mrgnet"):
        first, *filters = SEARCHES[name]
        assert LIVE_WINNER_1 in first.candidates and len(filters) == len(LIVE_BUDGETS)
        for stage, budget in zip(filters, LIVE_BUDGETS):
            assert (stage.incumbent,) + stage.candidates == live_filters(LIVE_WINNER_1, budget)
            assert stage.variant == first.variant and stage.zero_delay and stage.features == "unseen"
            # Every entrant can be named on the command line (`tune --recipes`, `train --recipe`).
            assert all(RECIPES[r.name] == r for r in (stage.incumbent,) + stage.candidates)


def test_the_third_live_search_is_declared_whole():
    for name, variant in (("live-3-kin", "pure_kin"), ("live-3-mrgnet", "mrgnet")):
        stages = SEARCHES[name][:3]
        assert [st.incumbent.name for st in stages] == [LIVE_3_INCUMBENTS[variant][b] for b in (0.5, 1.0, 2.0)]
        for st, b, n in zip(stages, (0.5, 1.0, 2.0), (1, 3, 3), strict=True):
            assert st.variant == variant and st.zero_delay and st.features == "unseen"
            # Starts 1 to 3 samples after, within the look-ahead, each with every margin.
            assert len(st.candidates) == n * len(LIVE_MARGINS) == len({r.name for r in st.candidates})
            assert {(r.lookahead, r.hold_window) for r in st.candidates} == {(lookahead_within(b, 3), -a) for a in range(1, n + 1)}
            assert all(training_twin(r) is LIVE_WINNER_1 and RECIPES[r.name] == r for r in st.candidates)
    assert live_late_filters(LIVE_WINNER_1, 0.0) == ()


def test_the_third_searchs_ensembles_take_each_budgets_choice():
    from tools.recipe_index import training_twin
    from tools.search_live import LIVE_3_CHOSEN_KIN

    stages = SEARCHES["live-3-kin"][3:]
    assert len(stages) == len(LIVE_BUDGETS) and not SEARCHES["live-3-mrgnet"][3:]
    for st, b in zip(stages, LIVE_BUDGETS, strict=True):
        (x3,) = st.candidates
        assert st.incumbent.name == LIVE_3_CHOSEN_KIN[b] and st.seeds == (0, 1, 2) and st.variant == "pure_kin"
        # The same filter on the mean of members 0 to 2, each trained as stage 1's winner.
        assert x3.delay == st.incumbent.delay and x3.members == 3 and training_twin(x3) is LIVE_WINNER_1
        assert st.seeds_of(x3) == (0,) and st.seeds_of(st.incumbent) == (0, 1, 2)


def test_a_shipped_live_file_takes_each_budgets_choice_and_its_members(monkeypatch):
    from pathlib import Path

    from tools import live_results
    from tools.recipe_index import get
    from tools.search_live import LIVE_3_CHOSEN_KIN

    # The committed records' decisions: an ensemble of 3 at every budget for both (MRG-Net's from
    # the fourth search, with the third's filters).
    results = Path(__file__).parents[2] / "results"
    delays, members = live_results.chosen_delays(results, "pure_kin", LIVE_WINNER_1)
    assert members == 3 and delays == tuple(get(LIVE_3_CHOSEN_KIN[b]).delay for b in LIVE_BUDGETS)
    delays, members = live_results.chosen_delays(results, "mrgnet", LIVE_WINNER_1)
    assert members == 3 and delays[2] == get("live_s3_k9_d1_a2_m04").delay
    with pytest.raises(ValueError, match="choices for mrgnet train as live_s3_k9"):
        live_results.chosen_delays(results, "mrgnet", LIVE_TRAIN[1])
    # Choices that average different numbers of members make no one file.
    mixed = {"pure_kin": {0.0: "live_s3_k9_d0_w0_m02_x3", 0.5: "live_s3_k9_d05_a1_m02", 1.0: "live_s3_k9_d1_a1_m02_x3", 2.0: "live_s3_k9_d2_w0_m02_x3"}}
    monkeypatch.setattr(live_results, "live_search", lambda r: ([], mixed, {"pure_kin": "live_s3_k9"}, {}, {}, {}))
    with pytest.raises(ValueError, match="different numbers of members"):
        live_results.chosen_delays(results, "pure_kin", LIVE_WINNER_1)


def test_the_fourth_live_search_sets_each_choice_against_its_filter_on_more_members():
    from tools.recipe_index import get
    from tools.search_live import LIVE_3_CHOSEN_KIN, LIVE_4, LIVE_4_INCUMBENTS, LIVE_BUDGETS

    for variant, members in (("mrgnet", 3), ("pure_kin", 5)):
        for stage, budget in zip(LIVE_4[variant], LIVE_BUDGETS):
            (cand,) = stage.candidates
            assert stage.incumbent.name == LIVE_4_INCUMBENTS[variant][budget] and stage.variant == variant
            assert cand.members == members and stage.seeds == tuple(range(members))
            # The same training and filter: only the member count differs.
            single = get(LIVE_3_CHOSEN_KIN[budget]) if variant == "pure_kin" else stage.incumbent
            changed = {k for k, v in cand.to_dict().items() if v != single.to_dict()[k]}
            assert changed == {"name", "members"}, cand
            # Each entrant is scored at ensemble seed 0 (or, a single model, its members' seeds).
            assert stage.seeds_of(cand) == (0,)


def test_the_fourth_search_ships_the_member_count_that_wins_more_budgets(monkeypatch):
    from tools import live_results
    from tools.search_live import LIVE_4

    def decide(winners: set[str], undecided: str = ""):
        def table(title, stage, runs, text, labels):
            cand = stage.candidates[0].name
            if cand == undecided:
                return [], None
            return [], cand if cand in winners else stage.incumbent.name
        monkeypatch.setattr(live_results, "stage_table", table)
        monkeypatch.setattr(live_results, "protocol_runs", lambda recs, competing, stage: {})
        return live_results.fourth_search([])[1]

    mrg = [st.candidates[0].name for st in LIVE_4["mrgnet"]]
    kin = [st.candidates[0].name for st in LIVE_4["pure_kin"]]
    # MRG-Net's ensemble wins 3 of 4 budgets: every budget takes it, even the one it lost.
    # Pure-Kin's ensemble of 5 wins 2 of 4: a tie keeps the incumbent's 3 at every budget.
    chosen = decide(set(mrg[1:]) | set(kin[:2]))
    assert chosen["mrgnet"] == dict(zip(LIVE_BUDGETS, mrg))
    assert chosen["pure_kin"] == {b: st.incumbent.name for b, st in zip(LIVE_BUDGETS, LIVE_4["pure_kin"])}
    # A model with a stage undecided has no choice yet.
    assert "mrgnet" not in decide(set(mrg), undecided=mrg[2])


def test_the_rows_quoted_are_the_newest_that_have_run_whole():
    from tools import live_results

    def row(seeds, folds=range(1, 9)):
        return [{"seed": s, "split": k} for s in seeds for k in folds]

    chosen = {"mrgnet": {1.0: "new"}}
    earlier = {"mrgnet": {1.0: [("third search", "mid"), ("first search", "old")]}}
    # The newest choice has not run: the newest earlier one that ran whole is quoted.
    runs = {"mrgnet_zero_delay@mid": row((0, 1, 2)), "mrgnet_zero_delay@old": row((0, 1, 2))}
    assert live_results.shipped(runs, chosen, earlier) == {"mrgnet": {1.0: "mid"}}
    # A row part way (two seeds, or a seed short of a fold) is not yet quoted.
    runs["mrgnet_zero_delay@new"] = row((0, 1))
    assert live_results.shipped(runs, chosen, earlier)["mrgnet"][1.0] == "mid"
    runs["mrgnet_zero_delay@new"] = row((0, 1)) + row((2,), range(1, 8))
    assert live_results.shipped(runs, chosen, earlier)["mrgnet"][1.0] == "mid"
    runs["mrgnet_zero_delay@new"] = row((0, 1, 2))
    assert live_results.shipped(runs, chosen, earlier)["mrgnet"][1.0] == "new"


def test_the_rows_quoted_are_those_of_the_shipped_files_member_count(tmp_path):
    from tools import live_results

    def row(seeds):
        return [{"seed": s, "split": k} for s in seeds for k in range(1, 9)]

    # The fourth search's ensemble of 3 at 1 s, whole, against the third search's single model.
    chosen = {"mrgnet": {1.0: "live_s3_k9_d1_a2_m04_x3"}}
    earlier = {"mrgnet": {1.0: [("third search", "live_s3_k9_d1_a2_m04")]}}
    runs = {f"mrgnet_zero_delay@{n}": row((0, 1, 2)) for n in ("live_s3_k9_d1_a2_m04_x3", "live_s3_k9_d1_a2_m04")}
    assert live_results.shipped(runs, chosen, earlier)["mrgnet"][1.0] == "live_s3_k9_d1_a2_m04_x3"
    # A shipped file of one model quotes the single model's row, and the goal says the ensemble's.
    quoted = live_results.shipped(runs, chosen, earlier, {"mrgnet": 1})
    assert quoted["mrgnet"][1.0] == "live_s3_k9_d1_a2_m04"
    assert live_results.shipped(runs, chosen, earlier, {"mrgnet": 3}) == {"mrgnet": {1.0: "live_s3_k9_d1_a2_m04_x3"}}
    for r, (acc, edit) in (("live_s3_k9_d1_a2_m04_x3", (80.0, 85.0)), ("live_s3_k9_d1_a2_m04", (77.0, 81.0))):
        for x in runs[f"mrgnet_zero_delay@{r}"]:
            x["mean"] = {"accuracy": acc, "edit": edit}
    said = " ".join(live_results.against_goal(runs, quoted, {}, {}, chosen))
    assert "the best row (1 s) reaches 77.00 / 81.00" in said, said
    assert "The latest choice within 1 s, `live_s3_k9_d1_a2_m04_x3` (1 s), reaches 80.00 / 85.00" in said, said
    assert "(1 member against its 3;" in said, said
    # The files' member counts, read from their headers; a missing file says nothing.
    assert live_results.shipped_members(tmp_path) == {}
    # The committed files: shipping another member count changes this, and the page with it.
    weights = Path(__file__).resolve().parents[2] / "weights"
    assert live_results.shipped_members(weights) == {"pure_kin": 3, "mrgnet": 3}
