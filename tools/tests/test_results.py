"""docs/results.md generation from per-fold JSON records."""

import json

from tools import results
from tools.metrics import METRICS
from tools.rows import reference_row


def record(variant, seed, split, acc, edit, device="cpu (x86_64, 2 threads)", trials=None):
    mean = {k: 50.0 for k in METRICS} | {"accuracy": acc, "edit": edit}
    return {"variant": variant, "causal": False, "split": split, "seed": seed, "epochs": 100, "device": device,
            "train_seconds": 600.0, "seconds_per_epoch": 6.0, "trials": trials or {}, "mean": mean}


def page(out):
    """The results page and its appendix, as one text."""
    return out.read_text() + results.appendix_path(out).read_text()


def write_records(root, recs):
    for r in recs:
        p = root / r["variant"] / f"seed{r['seed']}" / f"split_{r['split']}.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(r))


def test_table_means_gaps_and_per_fold_rows(tmp_path):
    write_records(tmp_path / "results", [
        record("pure_kin", 0, 1, 80.0, 60.0),
        record("mrgnet", 0, 1, 80.0, 50.0, trials={"Suturing_B001": {"accuracy": 79.59, "edit": 30.43}}),
        record("mrgnet", 0, 2, 90.0, 70.0, device="NVIDIA H100"),
        record("mrgnet", 1, 1, 84.0, 58.0),
    ])
    (tmp_path / "results" / "bench").mkdir()  # other result kinds are ignored
    out = tmp_path / "docs" / "results.md"
    results.write(tmp_path / "results", out)
    text = page(out)
    rows = [line for line in text.splitlines() if line.startswith("| mrgnet") or line.startswith("| pure_kin")]
    # MRG-Net first (the paper's model), then the ablations in their run order. Seeds average
    # within fold 1 (82 / 54) before the mean over folds, so its two seeds weigh as one fold.
    assert rows[0].startswith("| mrgnet | 2 (folds per seed: 2, 1) | 2 of 8 | 86.0 ± 4.0 | 62.0 ± 8.0 |")
    assert "| — | 87.9 / 89.3 | -1.9 / -27.3 | 6.0, 30 min, NVIDIA H100, cpu (x86_64, 2 threads) |" in rows[0]
    assert rows[1].startswith("| pure_kin | 1 | 1 of 8 | 80.0 ± 0.0 |")
    # Each seed on its own: seed 0 over folds 1 and 2, seed 1 over fold 1; one-seed rows have none.
    assert rows[2] == "| mrgnet | 0 | 1, 2 | 85.0 ± 5.0 | 60.0 ± 10.0 | 50.0 ± 0.0 |"
    assert rows[3] == "| mrgnet | 1 | 1 | 84.0 ± 0.0 | 58.0 ± 0.0 | 50.0 ± 0.0 |"
    # Seed 1 lacks fold 2, so the seed means are not compared; fold 1 has both seeds.
    assert "| mrgnet | 2 | — | — | 4.0 over 1 fold (largest 4.0, fold 1) | 8.0 over 1 fold (largest 8.0, fold 1) |" in text
    # The paired comparison follows, on the runs both have: MRG-Net's seed 0 alone on fold 1 (80),
    # not the mean of its two seeds there (82).
    assert rows[5].startswith("| pure_kin | mrgnet | 0 | 1 | 80.0 vs 80.0 (+0.0) | 60.0 vs 50.0 (+10.0) |")
    assert "--variant mrgnet --splits 1-8 --seeds 0,1` (100 epochs; folds done: 1, 2)" in text
    assert "| 1 | 1 (B) | 84.0 | 58.0 | 50.0 | 50.0 | 50.0 | 10 min |" in text
    assert "| 0 | 2 (C) | 90.0 | 70.0 |" in text
    assert "img/" not in text.replace(results.ROWS_SVG, "")  # no ribbon unless it exists next to the page
    # The rows as points, drawn with the page: one per row, its means as the table gives them.
    assert f"]({results.ROWS_SVG})" in text
    svg = (out.parent / results.ROWS_SVG).read_text()
    assert svg.count("<circle") == 2 and "mrgnet: 86.0 / 62.0" in svg and "pure_kin: 80.0 / 60.0" in svg


def test_segment_counts_are_over_the_runs_that_count_them(tmp_path):
    counted = {"Suturing_B001": {"accuracy": 80.0, "edit": 50.0, "segments": 30, "true_segments": 20},
               "Suturing_B002": {"accuracy": 80.0, "edit": 50.0, "segments": 20, "true_segments": 18}}
    write_records(tmp_path / "results", [
        record("mrgnet", 0, 1, 80.0, 50.0, trials=counted),
        record("mrgnet", 0, 2, 80.0, 50.0, trials={"Suturing_C001": {"accuracy": 80.0, "edit": 50.0}}),
        record("pure_kin", 0, 1, 80.0, 50.0, trials=counted),
    ])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    table = page(out).split("| variant | seeds | folds |")[1].split("\n\n")[0].splitlines()  # the main table
    rows = {line.split(" | ")[0]: line for line in table if line.startswith("| mrgnet |") or line.startswith("| pure_kin |")}
    assert "| 25.0 / 19.0 (1 of 2 runs) |" in rows["| mrgnet"]
    assert "| 25.0 / 19.0 |" in rows["| pure_kin"]


def test_seed_spread_is_stated_once_every_seed_has_the_same_folds(tmp_path):
    write_records(tmp_path / "results", [
        record("mrgnet", 0, 1, 80.0, 50.0), record("mrgnet", 0, 2, 90.0, 70.0),
        record("mrgnet", 1, 1, 84.0, 58.0), record("mrgnet", 1, 2, 82.0, 56.0),
    ])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    # Seed means: 85.0 / 60.0 and 83.0 / 57.0.
    text = page(out)
    # Within a fold: accuracy ranges 4 and 8, edit 8 and 14.
    assert ("| mrgnet | 2 | 83.0 to 85.0 (2.0) | 57.0 to 60.0 (3.0) | 6.0 over 2 folds (largest 8.0, fold 2) "
            "| 11.0 over 2 folds (largest 14.0, fold 2) |") in text


def test_figure_caption_reads_its_numbers_from_the_fold_record(tmp_path):
    write_records(tmp_path / "results", [record("mrgnet", 0, 1, 80.0, 43.3, trials={"Suturing_B001": {"accuracy": 79.59, "edit": 30.43}})])
    out = tmp_path / "docs" / "results.md"
    (out.parent / "img").mkdir(parents=True)
    (out.parent / results.FIGURE_PNG).write_bytes(b"png")
    results.write(tmp_path / "results", out)
    text = page(out)
    assert f"]({results.FIGURE_PNG})" in text
    assert "79.6% accuracy and edit 30.4 (the fold's mean edit: 43.3)" in text


def test_recipe_figure_needs_its_picture_and_every_record_it_cites(tmp_path):
    b001 = {"Suturing_B001": {"accuracy": 79.59, "edit": 30.43}}
    recs = [record("mrgnet", 0, 1, 80.0, 43.3, trials=b001),
            record("mrgnet@smooth_cosine_lstmdrop", 0, 1, 81.0, 67.7, trials={"Suturing_B001": {"accuracy": 77.05, "edit": 43.33}})]
    write_records(tmp_path / "results", recs)
    out = tmp_path / "docs" / "results.md"
    (out.parent / "img").mkdir(parents=True)
    (out.parent / results.RECIPE_FIGURE_PNG).write_bytes(b"png")
    (out.parent / results.FIGURE_PNG).write_bytes(b"png")
    results.write(tmp_path / "results", out)
    assert results.RECIPE_FIGURE_PNG not in page(out)  # the stage-2 record is missing
    write_records(tmp_path / "results", [record("mrgnet@smooth_cosine_lstmdrop_mid", 0, 1, 85.0, 80.0, trials={"Suturing_B001": {"accuracy": 90.0, "edit": 85.54}})])
    results.write(tmp_path / "results", out)
    text = page(out)
    assert f"]({results.RECIPE_FIGURE_PNG})" in text
    assert "B001 77.0% / edit 43.3 and 90.0% / edit 85.5 (the paper's recipe, picture\nabove: 79.6% / edit 30.4)" in text
    assert '--model "stage 2 winner=runs/mrgnet@smooth_cosine_lstmdrop_mid_seed0_split1.safetensors"' in text
    (out.parent / results.FIGURE_PNG).unlink()  # the caption points to it
    results.write(tmp_path / "results", out)
    assert results.RECIPE_FIGURE_PNG not in page(out)


def test_variants_compare_with_mrgnet_on_common_folds(tmp_path):
    write_records(tmp_path / "results", [
        record("mrgnet", 0, 1, 80.0, 50.0),
        record("mrgnet", 0, 2, 90.0, 70.0),
        record("mrgnet", 0, 3, 60.0, 40.0),
        record("pure_kin", 0, 2, 85.0, 80.0),
        record("pure_kin", 0, 3, 75.0, 60.0),
    ])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    text = page(out)
    # Folds 2 and 3 only: MRG-Net's fold 1 does not count against Pure-Kin.
    # Pure-Kin is above on fold 3 only in accuracy (85 < 90, 75 > 60), on both in edit.
    assert "| pure_kin | mrgnet | 0 | 2, 3 | 80.0 vs 75.0 (+5.0) | 70.0 vs 55.0 (+15.0) | 50.0 vs 50.0 (+0.0) | 1 of 2 / 2 of 2 |" in text
    assert "- `mrgnet`: Table III's ordering does not hold. pure_kin is ahead by 5.0 in accuracy and ahead by 15.0 in edit (2 of 8 folds)." in text


def test_each_recipe_and_delay_setting_compares_with_its_own_mrgnet_row(tmp_path):
    write_records(tmp_path / "results", [
        record("mrgnet", 0, 1, 80.0, 50.0),
        record("gcn_kv", 0, 1, 81.0, 60.0),
        record("mrgnet@smooth_cosine", 0, 1, 88.0, 86.0),
        record("gcn_kv@smooth_cosine", 0, 1, 86.0, 86.0),
        record("tcn_kv@smooth_cosine", 0, 1, 85.0, 84.0),
        record("pure_kin_causal@smooth_cosine", 0, 1, 70.0, 60.0),  # no causal MRG-Net row: not compared
    ])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    text = page(out)
    assert "| gcn_kv@smooth_cosine | mrgnet@smooth_cosine | 0 | 1 | 86.0 vs 88.0 (-2.0) | 86.0 vs 86.0 (+0.0) |" in text
    assert "| gcn_kv | mrgnet | 0 | 1 | 81.0 vs 80.0 (+1.0) |" in text
    assert "| pure_kin_causal@smooth_cosine |" not in text.split("## Each variant against")[1].split("##")[0]
    assert "- `mrgnet@smooth_cosine`: Table III's ordering does not hold. gcn_kv@smooth_cosine is level in edit (1 of 8 folds)." in text
    # Once MRG-Net is ahead of the ablations in both, the page says the ordering holds, and of how many.
    write_records(tmp_path / "results", [record("gcn_kv@smooth_cosine", 0, 1, 86.0, 85.0)])
    results.write(tmp_path / "results", out)
    assert "- `mrgnet@smooth_cosine`: above the 2 of 5 ablations run here in accuracy and edit, as in Table III (so far: at least 1 of 8 folds)." in page(out)


def test_rows_pair_with_the_mrgnet_row_of_their_delay_and_recipe(tmp_path):
    assert reference_row("tcn_kv_nosplit") == "mrgnet"
    assert reference_row("gcn_kv_causal@smooth_cosine") == "mrgnet_causal@smooth_cosine"
    assert reference_row("pure_kin_zero_delay@smooth_cosine") == "mrgnet_zero_delay@smooth_cosine"
    write_records(tmp_path / "results", [
        record("mrgnet", 0, 1, 80.0, 50.0),
        record("mrgnet_causal", 0, 1, 78.0, 48.0),  # MRG-Net rows are references, never ablations
        record("mrgnet@smooth_cosine", 0, 1, 88.0, 86.0),
        record("pure_kin_causal", 0, 1, 78.0, 47.0),  # a tie in accuracy counts as not above
        record("pure_kin_zero_delay", 0, 1, 70.0, 60.0),  # no zero-delay MRG-Net row: left out
    ])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    section = page(out).split("## Each variant against")[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| variant")]
    assert rows == ["| pure_kin_causal | mrgnet_causal | 0 | 1 | 78.0 vs 78.0 (+0.0) | 47.0 vs 48.0 (-1.0) | 50.0 vs 50.0 (+0.0) | 0 of 1 / 0 of 1 |"]
    assert "- `mrgnet_causal`: Table III's ordering does not hold. pure_kin_causal is level in accuracy (1 of 8 folds)." in section


def tuning_record(recipe, split, acc, edit):
    from tools.recipe import validation_user
    from tools.recipe_index import RECIPES

    mean = {k: 50.0 for k in METRICS} | {"accuracy": acc, "edit": edit}
    return {"recipe": RECIPES[recipe].to_dict(), "variant": "mrgnet", "split": split, "validation_user": validation_user(split), "seed": 0,
            "train_seconds": 600.0, "seconds_per_epoch": 6.0, "trials": {}, "mean": mean}


def write_tuning(root, recs, kind="tuning"):
    for r in recs:
        p = root / kind / f"mrgnet@{r['recipe']['name']}" / "seed0" / f"split_{r['split']}.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(r))


def test_tuning_drops_trailing_candidates_and_names_the_winner_only_when_done(tmp_path):
    root = tmp_path / "results"
    write_records(root, [record("mrgnet", 0, 1, 80.0, 50.0)])
    write_tuning(root, [tuning_record("paper", 1, 80.0, 50.0), tuning_record("smooth", 1, 85.0, 55.0), tuning_record("smooth_cosine", 1, 88.0, 84.0)])
    out = tmp_path / "results.md"
    results.write(root, out)
    text = page(out)
    # Criterion (acc + edit) / 2: smooth 70 trails 86 by 16 > 10, dropped; the paper is the reference.
    assert "| `smooth` | smooth_weight 0.15 | 1 (C): 85.0 / 55.0 / 50.0 | 70.0 over 1 fold (dropped) |" in text
    assert "| `paper` | the paper's recipe | 1 (C): 80.0 / 50.0 / 50.0 | 65.0 over 1 fold |" in text
    assert "Stage 1 has not finished: no winner yet." in text and "winner:" not in text and "Stage 2" not in text
    # The validation users are test users of other LOUO folds, and the page says which.
    assert "users of LOUO folds 2, 5, 8, so the choice of recipe saw them" in text
    assert "The test users of folds 1, 3, 4, 6, 7\n(B, D, E, G, H) were seen by no choice of stages 1 and 2." in text
    assert "tuning" not in [line.split(" | ")[0] for line in text.splitlines() if line.startswith("| ")]
    # Every candidate still in the race done on all three folds: the best is named. Stage 2
    # was declared against another winner, so it is not judged on these records.
    recs = [tuning_record(n, k, 88.0 + (n == "smooth_cosine_50ep"), 84.0) for n in ("smooth_cosine", "smooth_cosine_lstmdrop", "smooth_cosine_50ep") for k in (1, 4, 7)]
    write_tuning(root, recs)
    results.write(root, out)
    text = page(out)
    assert "**Stage 1 winner: `smooth_cosine_50ep`** (criterion 86.5)" in text
    assert "is 0.50 points behind over the same folds." in text  # the runner-up's 86.0
    assert "rows of the table above (once run)." in text  # no LOUO row of it yet
    assert "Stage 2 is declared against `smooth_cosine_lstmdrop`, which is not stage 1's winner on these records" in text
    assert "The search's current choice is `smooth_cosine_50ep`" in text
    # The declared incumbent wins stage 1: stage 2 is judged against it, with what each
    # candidate changes from it.
    write_tuning(root, [tuning_record("smooth_cosine_lstmdrop", k, 90.0, 84.0) for k in (1, 4, 7)])
    results.write(root, out)
    text = page(out)
    assert "| `smooth_cosine_lstmdrop_mid` | arm_lstm bottleneck | not run yet | — | — |" in text
    assert "Stage 2 has not finished: no winner yet." in text and "The search's current choice is `smooth_cosine_lstmdrop`" in text
    assert "(mean edit 84.0 against the goal's 85; 84.0 on user C)" in text
    # One candidate dropped after a fold, the other done on all three and ahead: it wins. A
    # second seed's run of a fold is not a fold more.
    write_tuning(root, [tuning_record("smooth05_cosine_lstmdrop", 1, 80.0, 60.0)]
                 + [tuning_record("smooth_cosine_lstmdrop_mid", k, 90.0, 88.0) for k in (1, 4)])
    extra = tuning_record("smooth_cosine_lstmdrop_mid", 1, 10.0, 10.0) | {"seed": 1}
    p = root / "tuning" / "mrgnet@smooth_cosine_lstmdrop_mid" / "seed1" / "split_1.json"
    p.parent.mkdir(parents=True)
    p.write_text(json.dumps(extra))
    results.write(root, out)
    text = page(out)
    assert "| `smooth05_cosine_lstmdrop` | smooth_weight 0.5 | 1 (C): 80.0 / 60.0 / 50.0 | 70.0 over 1 fold (dropped) |" in text
    assert "Stage 2 has not finished" in text
    write_tuning(root, [tuning_record("smooth_cosine_lstmdrop_mid", 7, 90.0, 88.0)])
    results.write(root, out)
    text = page(out)
    assert "**Stage 2 winner: `smooth_cosine_lstmdrop_mid`** (criterion 89.0)" in text
    assert "The search's current choice is `smooth_cosine_lstmdrop_mid`" in text


def test_halving_compares_entrants_over_the_same_folds():
    from tools.results_search import halving

    def runs(*crits):
        return [{"split": k, "mean": {"accuracy": c, "edit": c}} for k, c in zip((1, 4, 7), crits)]

    # The incumbent has all three folds; the candidate only fold 1, 4 points behind there: not
    # dropped, though it trails the incumbent's 3-fold mean (91.7) by more than 10.
    assert halving({"incumbent": runs(80.0, 100.0, 95.0), "candidate": runs(76.0)}) == set()
    # Over fold 1 alone it is 11 behind: dropped.
    assert halving({"incumbent": runs(87.0, 95.0, 80.0), "candidate": runs(76.0)}) == {"candidate"}


def test_halving_drops_for_good_and_a_stage_without_candidates_has_no_winner(tmp_path):
    root, out = tmp_path / "results", tmp_path / "results.md"
    # After fold 1, smooth trails smooth_cosine by 12 and is dropped; smooth_cosine then falls
    # on folds 4 and 7, but smooth stays dropped.
    write_tuning(root, [tuning_record("smooth", 1, 80.0, 60.0), tuning_record("smooth_cosine", 1, 90.0, 74.0),
                        tuning_record("smooth_cosine", 4, 70.0, 60.0), tuning_record("smooth_cosine", 7, 70.0, 60.0)])
    results.write(root, out)
    text = page(out)
    assert "| `smooth` | smooth_weight 0.15 | 1 (C): 80.0 / 60.0 / 50.0 | 70.0 over 1 fold (dropped) |" in text
    # The paper leading by more than the margin drops every candidate.
    from tools.search_offline import STAGE_1

    write_tuning(tmp_path / "r2", [tuning_record("paper", 1, 95.0, 95.0)] + [tuning_record(c.name, 1, 60.0, 60.0) for c in STAGE_1[1:]])
    results.write(tmp_path / "r2", out)
    assert "Stage 1: every candidate was dropped; no winner." in page(out)


def test_zero_delay_is_compared_with_its_causal_twin_on_common_folds(tmp_path):
    zd, causal = "pure_kin_zero_delay@smooth_cosine", "pure_kin_causal@smooth_cosine"
    write_records(tmp_path / "results", [
        record(zd, 0, 1, 80.0, 70.0),
        record(zd, 0, 2, 78.0, 66.0),
        record(causal, 0, 1, 81.0, 71.0),
        record(causal, 0, 2, 79.5, 69.0),
        record(causal, 0, 3, 50.0, 10.0),  # no zero-delay twin yet: left out
        record("mrgnet_zero_delay", 0, 1, 70.0, 60.0),  # no causal row at all: not compared
    ])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    text = page(out)
    assert "## What zero decision delay costs" in text
    assert (f"| {zd} vs {causal} | 1, 2 | 79.0 vs 80.2 (-1.2) | 68.0 vs 70.0 (-2.0) | 50.0 vs 50.0 (+0.0) "
            "| over the budget by 0.2 so far (2 of 8 folds) |") in text
    assert "| mrgnet_zero_delay vs" not in text


def test_recipe_rows_are_compared_with_their_variants_other_rows_on_common_folds(tmp_path):
    write_records(tmp_path / "results", [
        record("mrgnet", 0, 1, 80.0, 50.0),
        record("mrgnet", 0, 2, 82.0, 54.0),
        record("mrgnet@a", 0, 1, 78.0, 80.0),
        record("mrgnet@b", 0, 1, 76.0, 84.0),
        record("mrgnet@b", 0, 2, 74.0, 86.0),
        record("mrgnet_causal@a", 0, 1, 70.0, 70.0),  # another delay setting: not compared with mrgnet's
        record("pure_kin@b", 0, 3, 70.0, 70.0),  # no pure_kin row shares a fold: left out
        record("pure_kin", 0, 1, 70.0, 70.0),
    ])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    section = page(out).split("## Recipes against each other on the same folds")[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| row")]
    assert rows == [
        "| mrgnet@a | mrgnet | 1 | 78.0 vs 80.0 (-2.0) | 80.0 vs 50.0 (+30.0) | 50.0 vs 50.0 (+0.0) |",
        "| mrgnet@b | mrgnet | 1, 2 | 75.0 vs 81.0 (-6.0) | 85.0 vs 52.0 (+33.0) | 50.0 vs 50.0 (+0.0) |",
        "| mrgnet@b | mrgnet@a | 1 | 76.0 vs 78.0 (-2.0) | 84.0 vs 80.0 (+4.0) | 50.0 vs 50.0 (+0.0) |",
    ]


def test_stage_three_is_judged_on_unseen_features_only_and_quotes_the_validation_test_gap(tmp_path):
    root, out = tmp_path / "results", tmp_path / "results.md"
    w1, w2 = "smooth_cosine_lstmdrop", "smooth_cosine_lstmdrop_mid"
    # Stages 1 and 2 decided on outer-fold features: w2 wins stage 2.
    write_tuning(root, [tuning_record("paper", 1, 80.0, 50.0), tuning_record("smooth", 1, 50.0, 50.0)]
                 + [tuning_record(n, k, 80.0, 70.0) for n in ("smooth_cosine", "smooth_cosine_50ep") for k in (1, 4, 7)]
                 + [tuning_record(w1, k, 85.0, 80.0) for k in (1, 4, 7)] + [tuning_record(w2, k, 85.0, 90.0) for k in (1, 4, 7)]
                 + [tuning_record("smooth05_cosine_lstmdrop", k, 85.0, 81.0) for k in (1, 4, 7)])
    # Fold 8 (user I) was not seen when stage 3 was declared: not quoted as what prompted it.
    write_records(root, [record(f"mrgnet@{w2}", 0, 2, 70.0, 80.0), record(f"mrgnet@{w1}", 0, 2, 90.0, 95.0), record(f"mrgnet@{w2}", 0, 8, 60.0, 80.0)])
    results.write(root, out)
    text = page(out)
    assert "**Stage 2 winner: `smooth_cosine_lstmdrop_mid`**" in text and "Stage 3 has not finished" in text
    # Outer-feature records of stage 3's entrants are not stage 3's runs.
    assert f"| `{w2}` | the incumbent, stage 2's winner, run again | not run yet | — | — |" in text
    assert f"| `{w1}` | arm_lstm parallel: stage 1's winner, run again | not run yet | — | — |" in text
    assert (f"`{w1}` on user C, 85.0% as a validation user and 90.0% as a test user; "
            f"`{w2}` on user C, 85.0% as a validation user and 70.0% as a test user.") in text
    assert "on user I" not in text
    # The discussion quotes the row of the recipe in use, and the tuned folds' training times.
    assert ("- **With the search's current choice, the gap is accuracy.** `mrgnet@smooth_cosine_lstmdrop_mid` (2 of 8 folds, 1 seed):\n"
            "  edit 80.0 against the paper's 89.3 (-9.3) and — segments per\n  trial (predicted / true), but accuracy 65.0 against 87.9 (-22.9).") in text
    assert "Folds of the tuned MRG-Net rows took 10 minutes each (cpu (x86_64, 2 threads); an ensemble's fold adds its members' training)." in text
    assert "after the stage-2 winner's LOUO folds 1-6 had been seen, so no fold is clean for stage\n3's choice." in text
    assert f"| mrgnet@{w2} **(chosen)** | 1 | 2 of 8 |" in text and f"| mrgnet@{w1} | 1 |" in text
    assert "The search's current choice is `smooth_cosine_lstmdrop_mid`" in text
    # Every entrant on unseen features, on all three folds: the best wins and is in use.
    write_tuning(root, [tuning_record(n, k, 80.0 + 2 * (n == "smooth_cosine_mid"), 80.0) for n in (w2, w1, "smooth_cosine_lstmdrop02_mid", "smooth_cosine_mid") for k in (1, 4, 7)], kind="tuning-unseen")
    results.write(root, out)
    text = page(out)
    assert "| `smooth_cosine_mid` | lstm_dropout 0.0 | 1 (C): 82.0 / 80.0 / 50.0; 4 (F): 82.0 / 80.0 / 50.0; 7 (I): 82.0 / 80.0 / 50.0 | 81.0 over 3 folds |" in text
    assert "**Stage 3 winner: `smooth_cosine_mid`** (criterion 81.0)" in text and "The search's current choice is `smooth_cosine_mid`" in text
    assert "With the search's current choice" not in text and "**(chosen)**" not in text  # it has no LOUO row yet
    # The overview has a row per stage judged, and a stage prompted by test users says so.
    assert "| 3 | lstm_dropout 0.2; lstm_dropout 0.0 | lstm_dropout 0.0 (81.0) | the stage-2 winner's first LOUO folds |" in text
    assert "| 2 | smooth_weight 0.5; arm_lstm bottleneck | arm_lstm bottleneck (87.5) | no |" in text
    assert "*Prompted by test users' scores: the stage-2 winner's first LOUO folds. The choice among its entrants" in text
    assert text.count("*Prompted by test users' scores") == 1


def test_the_zero_delay_search_has_its_own_section_records_and_winner(tmp_path):
    root, out = tmp_path / "results", tmp_path / "results.md"
    write_tuning(root, [tuning_record("paper", 1, 80.0, 50.0)])
    # A record of the offline search is no run of the zero-delay one.
    write_tuning(root, [tuning_record("smooth_cosine_lstmdrop", k, 99.0, 99.0) for k in (1, 4, 7)], kind="tuning-unseen")
    results.write(root, out)
    section = page(out).split("## Choosing a zero-delay recipe on validation users")[1].split("\n## ")[0]
    assert "| `smooth_cosine_lstmdrop` | the incumbent, the zero-delay default's recipe when the search was declared | not run yet | — | — |" in section
    assert "| `smooth_cosine_lstmdrop_mid_k9` | arm_lstm bottleneck, kernel 9 | not run yet | — | — |" in section
    assert "Zero-delay search, stage 1 has not finished: no winner yet." in section
    write_tuning(root, [tuning_record(n, k, 80.0 + (n == "smooth_cosine_lstmdrop_k9"), 70.0) for n in ("smooth_cosine_lstmdrop", "smooth_cosine_lstmdrop_mid_k9", "smooth_cosine_lstmdrop_k9") for k in (1, 4, 7)],
                 kind="tuning-unseen-zero-delay")
    results.write(root, out)
    text = page(out)
    assert "**Zero-delay search, stage 1 winner: `smooth_cosine_lstmdrop_k9`** (criterion 75.5)." in text
    assert "The zero-delay search's current choice is `smooth_cosine_lstmdrop_k9`" in text
    assert "tuning-unseen-zero-delay" not in [line.split(" | ")[0].strip("| ") for line in text.splitlines() if line.startswith("| ")]


def test_the_recognition_lag_record_gets_its_section(tmp_path):
    write_records(tmp_path / "results", [record("pure_kin_zero_delay@k9", 0, 1, 80.0, 70.0)])
    out = tmp_path / "results.md"
    results.write(tmp_path / "results", out)
    assert "## How late the online models recognise" not in page(out)
    row = {"folds": [1, 2], "trials": 10, "changes": 180, "lag_median": 2.0, "lag_mean": 3.25, "missed": 0.06,
           "accuracy": 74.8, "best_shift": 1, "accuracy_at_best_shift": 75.3}
    (tmp_path / "results" / "recognition_lag.json").write_text(json.dumps({"commit": "abc1234", "max_shift": 30, "rows": {"pure_kin_zero_delay@k9": row}}))
    results.write(tmp_path / "results", out)
    text = page(out)
    assert "commit abc1234" in text and "for the k in 0..30" in text
    assert "| pure_kin_zero_delay@k9 | 1, 2 | 10 | 180 | 2 / 3.2 | 6% | 74.8 | 1 | 75.3 (+0.5) |" in text


def test_tuned_fold_times_are_given_per_sample_rate_where_they_differ():
    rec = lambda stride, s: {"recipe": {"sample_stride": stride}, "train_seconds": s, "device": "cpu"}
    assert results.tuned_minutes({"mrgnet@a": [rec(1, 1200), rec(1, 2400)], "mrgnet@b": [rec(3, 300)], "pure_kin@a": [rec(5, 60)]}) == (
        " Folds of the tuned MRG-Net rows took 20-40 minutes each at 10 Hz and 5 at 3.33 Hz (cpu; an ensemble's fold adds its members' training).")
    assert results.tuned_minutes({"mrgnet@a": [rec(1, 600)]}) == " Folds of the tuned MRG-Net rows took 10 minutes each (cpu; an ensemble's fold adds its members' training)."


def test_a_stage_with_several_seeds_counts_a_fold_once_all_have_run():
    from tools.search_offline import STAGES
    from tools.results_search import criterion, protocol_runs

    def val(seed, split, acc):
        return {"variant": "mrgnet", "seed": seed, "split": split, "validation_user": "CFI"[(split - 1) // 3], "train_seconds": 60.0,
                "seconds_per_epoch": 0.6, "mean": {"accuracy": acc, "edit": acc + 10, "f1_50": acc}}

    stage = STAGES[9]
    assert stage.seeds == (0, 1, 2) and all(st.seeds == (0,) for st in STAGES[:9])
    name = stage.incumbent.name
    recs = {name: [val(0, 1, 70.0), val(1, 1, 80.0), val(2, 1, 90.0), val(0, 4, 50.0), val(1, 4, 60.0)]}
    runs = protocol_runs(recs, [stage.incumbent], stage)[name]
    # Fold 4 lacks seed 2, so only fold 1 counts, as the mean of its three seeds.
    assert [r["split"] for r in runs] == [1] and runs[0]["seeds"] == 3 and runs[0]["train_seconds"] == 180.0
    assert runs[0]["mean"]["accuracy"] == 80.0 and criterion(runs) == 85.0
    # A one-seed stage counts seed 0 alone.
    assert [r["mean"]["accuracy"] for r in protocol_runs(recs, [stage.incumbent])[name]] == [70.0, 50.0]


def test_summary_judges_the_chosen_recipe_against_the_goal_and_table_three_on_matched_seeds():
    chosen = "smooth_cosine"
    trials = {"Suturing_B001": {"accuracy": 85.0, "edit": 88.0, "segments": 21, "true_segments": 20}}
    mrg = [record(f"mrgnet@{chosen}", s, k, 84.0 + s, 88.0, trials=trials) | {"mean": {"accuracy": 83.0 + s, "edit": 88.0, "f1_50": 80.0}}
           for s in range(3) for k in range(1, 9)]
    tcn = [record(f"tcn_kv@{chosen}", 0, k, 0, 0) | {"mean": {"accuracy": 84.0, "edit": 87.0, "f1_50": 80.0}} for k in range(1, 9)]
    runs = {f"mrgnet@{chosen}": mrg, f"tcn_kv@{chosen}": tcn, "pure_kin": [record("pure_kin", 0, 1, 80.0, 60.0)]}
    text = "\n".join(results.summary(runs, chosen))
    # Seed means 83, 84, 85: the row's 84.0 meets the goal, but seed 0 alone does not.
    assert "MRG-Net over 8 of 8 folds and 3 seeds reaches accuracy 84.00 (meets ≥ 84 by 0.00), edit 88.00 (meets ≥ 85 by 3.00)" in text
    assert "21.0 segments per trial against 20.0 true (+5%; the goal: within ±25%). It meets every part of the goal." in text
    assert "seed 0 alone reaches 83.0 accuracy, below the goal" in text
    assert "stages 3, 6, 8, 10, 11, 12, 13, 16, 18, 19 and 20 were declared in answer to test users' scores" in text
    assert "test users of LOUO folds 2, 5, 8" in text
    # TCN-KV's seed 0 against MRG-Net's seed 0 (83.0), not its three seeds' mean (84.0).
    assert ("TCN-KV is ahead by 1.0 in accuracy and behind by 1.0 in edit (seed 0, 8 of 8 folds; "
            "above MRG-Net on 8 of 8 folds in accuracy and 0 in edit)") in text
    assert "does not hold here. MRG-Net's own seeds span 2.0 points in accuracy and 0.0 points in edit" in text
    # Pure-Kin has rows, but none with the chosen recipe.
    assert "Not run with this recipe yet: Pure-Kin, Pure-Vis, TCN-KV-nosplit, GCN-KV." in text
    # Fewer seeds than the goal asks for: not judged.
    one_seed = {f"mrgnet@{chosen}": [r for r in mrg if r["seed"] == 0]}
    assert "Not judged yet: the goal asks for 8 folds and 3 seeds." in "\n".join(results.summary(one_seed, chosen))
    assert results.summary(runs, None) == [] and results.summary(runs, "other") == []


def test_the_readme_block_is_rewritten_between_its_markers_and_nowhere_else(tmp_path):
    chosen = "smooth_cosine"
    trials = {"Suturing_B001": {"accuracy": 85.0, "edit": 88.0, "segments": 21, "true_segments": 20}}
    runs = {f"mrgnet@{chosen}": [record(f"mrgnet@{chosen}", s, k, 84.0, 88.0, trials=trials) for s in range(2) for k in (1, 2)],
            "mrgnet": [record("mrgnet", 0, 1, 80.0, 50.0)]}
    for r in runs[f"mrgnet@{chosen}"]:
        r["metrics"] = "f1-standard"
    rows = results.headline(runs, chosen, None)
    # The paper-recipe row's records score F1 by the old rule: marked, and said so below.
    assert rows[2] == "| MRG-Net, the paper's recipe as written | 1 x 1 | 80.0 | 50.0 | 50.0† | — | 87.9 / 89.3 |"
    assert rows[-1].startswith("† F1 by the project's old rule")
    assert rows[3].startswith("| **MRG-Net, the chosen recipe** (the offline default's recipe) | 2 x 2 | 84.0 | 88.0 | 50.0 | 21.0 (20.0) |")
    assert rows[4].startswith("| MRG-Net, the chosen recipe, ensemble seed 0 | 1 x 2 |")
    assert "| Pure-Kin, the chosen recipe | not run yet | | | | | 82.6 / 86.6 |" in rows
    assert not any("zero delay" in r for r in rows)  # no zero-delay choice given
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{results.README_BEGIN}\nold\n{results.README_END}\nafter\n")
    results.update_readme(readme, ["new", "lines"])
    results.update_readme(readme, ["new", "lines"])  # again: the same file
    assert readme.read_text() == f"# x\n\nbefore\n{results.README_BEGIN}\nnew\nlines\n{results.README_END}\nafter\n"
    readme.write_text("no markers\n")
    try:
        results.update_readme(readme, ["new"])
        raise AssertionError("a README without markers was accepted")
    except ValueError as e:
        assert str(readme) in str(e) and results.README_END in str(e)
    assert readme.read_text() == "no markers\n"


def test_the_goal_is_judged_on_unrounded_means():
    chosen = "smooth_cosine"
    trials = {"Suturing_B001": {"accuracy": 85.0, "edit": 88.0, "segments": 21, "true_segments": 20}}
    # 83.95 prints as 84.0 at one decimal, and misses 84.
    mrg = [record(f"mrgnet@{chosen}", s, k, 0, 0, trials=trials) | {"mean": {"accuracy": 83.95, "edit": 88.0, "f1_50": 80.0}}
           for s in range(3) for k in range(1, 9)]
    text = "\n".join(results.summary({f"mrgnet@{chosen}": mrg}, chosen))
    assert "accuracy 83.95 (misses ≥ 84 by 0.05)" in text and "The goal is not met." in text


def test_summary_json_and_the_page_mark_what_cannot_be_checked(tmp_path):
    from tools.metrics import METRICS_VERSION

    trials = {"Suturing_B001": {"accuracy": 80.0, "edit": 50.0, "segments": 30, "true_segments": 20}}
    checked = {"metrics": METRICS_VERSION, "predictions": {"Suturing_B001": {}}, "commit": "abc1234"}
    recs = [record("mrgnet", 0, k, 70.0 + k, 60.0, trials=trials) | checked for k in range(1, 9)]
    recs += [record("pure_kin", 0, k, 70.0, 60.0, trials=trials) | {"commit": "abc-dirty" if k == 1 else "abc"} for k in (1, 2)]
    # Renewed by committed code, a record written from a dirty tree counts as committed code's.
    recs += [record("pure_kin", 0, 3, 70.0, 60.0, trials=trials) | {"commit": "abc-dirty", "renewed": {"commit": "def"}}]
    # Renewed from kept weights, it stays the dirty code's.
    recs += [record("pure_kin", 0, 4, 70.0, 60.0, trials=trials) | {"commit": "abc-dirty", "renewed": {"commit": "def", "retrained": False}}]
    recs += [record("mrgnet_zero_delay@smooth_cosine_lstmdrop_k9", 0, 1, 70.0, 60.0, trials=trials) | {"recipe": {"sample_stride": 1}}]
    recs += [record("mrgnet_causal@smooth_cosine_lstmdrop_k9", 0, 1, 70.0, 60.0, trials=trials) | {"recipe": {"sample_stride": 1}}]
    write_records(tmp_path / "results", recs)
    out = tmp_path / "docs" / "results.md"
    results.write(tmp_path / "results", out)
    doc = json.loads((tmp_path / "results" / "summary.json").read_text())
    rows = {r["row"]: r for r in doc["rows"]}
    keys = {"row", "variant", "recipe", "inputs", "online", "delay_s", "seeds", "folds", "accuracy", "edit", "f1_10", "f1_25", "f1_50",
            "segments_per_trial", "true_segments_per_trial", "clean"}
    assert all(keys <= set(r) for r in rows.values()) and doc["clean_folds"] == [1, 3, 4, 6, 7]
    m = rows["mrgnet"]
    assert m["inputs"] == "features+kinematics" and not m["online"] and m["delay_s"] is None and m["folds"] == list(range(1, 9))
    assert m["accuracy"] == 74.5 and m["segments_per_trial"] == 30.0 and m["true_segments_per_trial"] == 20.0
    # The clean folds alone: 1, 3, 4, 6, 7 (71, 73, 74, 76, 77).
    assert m["clean"]["count"] == 5 and m["clean"]["accuracy"] == 74.2 and m["clean"]["folds"] == [1, 3, 4, 6, 7]
    assert m["f1_rule"] == "standard" and m["with_predictions"] == 8 and m["from_uncommitted_code"] == 0
    assert rows["pure_kin"]["inputs"] == "kinematics" and rows["pure_kin"]["f1_rule"] == "old" and rows["pure_kin"]["from_uncommitted_code"] == 2
    assert rows["mrgnet_zero_delay@smooth_cosine_lstmdrop_k9"]["delay_s"] == 0.0 and rows["mrgnet_causal@smooth_cosine_lstmdrop_k9"]["delay_s"] == 0.7
    assert rows["mrgnet_causal@smooth_cosine_lstmdrop_k9"]["online"]
    text = out.read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("| `mrgnet` |"))
    assert line.endswith("| 5 of 5 | 74.2 / 60.0 / 50.0 | checkable |")
    kin = next(ln for ln in text.splitlines() if ln.startswith("| `pure_kin` |"))
    assert kin.endswith("| no predictions kept; F1 by the old rule; 2 of 4 records from uncommitted code |")
    # The page is for a reader; the search log and per-fold tables are in the appendix.
    assert "## Per fold" not in text and "## Per fold" in results.appendix_path(out).read_text()
    assert "## The protocol" in text and "## How to reproduce each row" in text


def test_the_real_page_stays_short():
    from pathlib import Path

    page_path = Path(__file__).parents[2] / "docs" / "results.md"
    assert len(page_path.read_text().splitlines()) <= 300


def test_the_live_rows_take_each_budgets_filter_and_draw_delay_against_scores(tmp_path):
    from tools.live_results import LIVE_SVG, live_rows
    from tools.recipe_index import get

    def live(row, recipe, split, acc, edit):
        r = record(row, 0, split, acc, edit)
        r["recipe"] = get(recipe).to_dict()
        return r

    runs = {"pure_kin_zero_delay@live_s3_k9": [live("x", "live_s3_k9", k, 70.0, 60.0) for k in range(1, 9)],
            "pure_kin_zero_delay@live_s3_k9_d1_w0_m02": [live("x", "live_s3_k9_d1_w0_m02", k, 80.0 + k % 2, 82.0) for k in range(1, 9)],
            "pure_kin@chosen": [record("pure_kin", 0, k, 85.0, 88.0) for k in range(1, 9)]}
    chosen = {"pure_kin": {1.0: "live_s3_k9_d1_w0_m02", 2.0: "live_s3_k9_d2_w0_m02"}}
    lines = "\n".join(live_rows(runs, chosen, {"pure_kin": "live_s3_k9"}, {"pure_kin": "pure_kin@chosen"}, tmp_path))
    assert "| Pure-Kin (kinematics only) | no filter | `live_s3_k9` (0 s) | 8 of 8, 1 seed | 70.0 / 60.0 / 50.0 |" in lines
    # Clean folds 1, 3, 4, 6, 7: accuracy 81, 81, 80, 80, 81.
    assert "| 1 s | `live_s3_k9_d1_w0_m02` (0.9 s) | 8 of 8, 1 seed | 80.5 / 82.0 / 50.0 | 80.6 / 82.0 / 50.0 |" in lines
    assert "| 2 s | `live_s3_k9_d2_w0_m02` | not run yet |" in lines
    assert "within 1 s the best row (1 s) reaches 80.50 / 82.00 against the goal of 80 / 80: it meets it." in lines
    assert "A second search" not in lines, "no verdict before the second search has one"
    ahead = "\n".join(live_rows(runs, chosen, {"pure_kin": "live_s3_k9"}, {"pure_kin": "pure_kin@chosen"}, tmp_path, {"pure_kin": "live_s3_k9_d1_w0_m02"}))
    assert "On validation users: for Pure-Kin (kinematics only), the first search's filter stayed." in ahead
    ahead = "\n".join(live_rows(runs, chosen, {"pure_kin": "live_s3_k9"}, {"pure_kin": "pure_kin@chosen"}, tmp_path, {"pure_kin": "live_s3_k9_f3_m01"}))
    assert "for Pure-Kin (kinematics only), its `live_s3_k9_f3_m01` won." in ahead
    # A later search's choice at 1 s: its row first, the one it replaced after, marked; the
    # verdict and the figure take the latest choice only.
    later = {"pure_kin": {1.0: "live_s3_k9_d1_a1_m02", 2.0: "live_s3_k9_d2_w0_m02"}}
    runs["pure_kin_zero_delay@live_s3_k9_d1_a1_m02"] = [live("x", "live_s3_k9_d1_a1_m02", k, 79.0, 81.0) for k in range(1, 9)]
    earlier = {"pure_kin": {1.0: [("first search", "live_s3_k9_d1_w0_m02")]}}
    third = "\n".join(live_rows(runs, later, {"pure_kin": "live_s3_k9"}, {"pure_kin": "pure_kin@chosen"}, tmp_path, None, earlier, {"third": {"pure_kin": {1.0: "live_s3_k9_d1_a1_m02"}}}))
    assert "| 1 s | `live_s3_k9_d1_a1_m02` (0.9 s) | 8 of 8, 1 seed | 79.0 / 81.0 / 50.0 |" in third
    assert third.index("`live_s3_k9_d1_a1_m02`") < third.index("| 1 s (first search) | `live_s3_k9_d1_w0_m02` (0.9 s) | 8 of 8, 1 seed | 80.5 / 82.0 / 50.0 |")
    assert "reaches 79.00 / 81.00 against the goal of 80 / 80: it misses it by 1.00 / 0.00." in third
    assert "it chose for Pure-Kin (kinematics only), `live_s3_k9_d1_a1_m02` at 1 s." in third
    assert "folds: 8)" in (tmp_path / LIVE_SVG).read_text(), "one point: the latest choice's"
    svg = (tmp_path / LIVE_SVG).read_text()
    assert svg.startswith("<svg") and "offline ceiling" in svg and "85.0 / 88.0" in svg
    # Once the replaced choice's row is whole (3 seeds on 8 folds) and the newest one's is not,
    # the verdict and the figure quote the replaced one until the newest has run.
    runs["pure_kin_zero_delay@live_s3_k9_d1_w0_m02"] = [live("x", "live_s3_k9_d1_w0_m02", k, 80.0 + k % 2, 82.0) | {"seed": s} for s in range(3) for k in range(1, 9)]
    whole = "\n".join(live_rows(runs, later, {"pure_kin": "live_s3_k9"}, {"pure_kin": "pure_kin@chosen"}, tmp_path, None, earlier))
    assert "within 1 s the best row (1 s) reaches 80.50 / 82.00 against the goal of 80 / 80: it meets it." in whole
