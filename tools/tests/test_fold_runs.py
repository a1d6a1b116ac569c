"""LOUO folds, validation runs and all-trials models: the records they write, runs scored from
another's weights, the lanes' shared runs, and the refusal of uncommitted code."""

import dataclasses

import numpy as np
import pytest
import torch

from tools import jigsaws
from tools.delay import delay_filter
from tools.jigsaws import user_of
from tools.model import ModelConfig
from tools.recipe import PAPER, Recipe
from tools.recipe_index import RECIPES
from tools.search_offline import STAGES, WINNER_1, WINNER_2
from tools.fold_runs import row_name
from tools.tests.synthetic import SMALL, synthetic_trials


def test_a_run_record_names_its_recipe_code_and_scores(tmp_path):
    from tools.fold_runs import train_and_score, write_record

    trials = synthetic_trials()
    norm = jigsaws.normalisation(trials)
    r = Recipe(name="tiny", epochs=1, batch_size=2)
    _, rec = train_and_score(ModelConfig(**SMALL), trials[:3], trials[3:], norm, 0, torch.device("cpu"), r, [], lambda _: None)
    assert rec["recipe"]["name"] == "tiny" and rec["commit"] and set(rec["trials"]) == {trials[3].name}
    assert set(rec["mean"]) >= {"accuracy", "edit", "f1_50"} and rec["seconds_per_epoch"] > 0
    write_record(tmp_path / "a" / "b.json", rec)
    assert (tmp_path / "a" / "b.json").read_text().endswith("}\n")


def test_tune_skips_a_candidate_halving_dropped(tmp_path, monkeypatch, capsys):
    import json

    import tools.fold_runs as fr
    from tools.__main__ import main

    def record(name, split, acc, edit):
        p = tmp_path / "tuning" / f"mrgnet@{name}" / "seed0" / f"split_{split}.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        rec = {"recipe": RECIPES[name].to_dict(), "variant": "mrgnet", "seed": 0, "split": split, "mean": {"accuracy": acc, "edit": edit}}
        p.write_text(json.dumps(rec))

    # After fold 1, smooth (70) trails smooth_cosine (86) by more than the margin.
    record("smooth", 1, 80.0, 60.0)
    record("smooth_cosine", 1, 88.0, 84.0)
    ran = []
    monkeypatch.setattr(fr, "tune_fold", lambda root, k, variant, r, *args, **kw: ran.append((r.name, k)))
    assert main(["tune", "--stage", "1", "--recipes", "smooth,smooth_cosine", "--splits", "4", "--results", str(tmp_path)]) == 0
    assert ran == [("smooth_cosine", 4)]
    assert "smooth split 4: dropped by successive halving" in capsys.readouterr().err
    # The paper's recipe is the reference on the first fold only.
    ran.clear()
    assert main(["tune", "--stage", "1", "--recipes", "paper", "--splits", "1,4", "--results", str(tmp_path)]) == 0
    assert ran == [("paper", 1)]
    # The halving is the protocol's (MRG-Net, seed 0): other variants and seeds are not skipped.
    ran.clear()
    assert main(["tune", "--stage", "1", "--recipes", "smooth", "--splits", "4", "--seeds", "1", "--results", str(tmp_path)]) == 0
    assert main(["tune", "--stage", "1", "--recipes", "smooth", "--splits", "4", "--variant", "pure_kin", "--results", str(tmp_path)]) == 0
    assert ran == [("smooth", 4), ("smooth", 4)]
    # An ensemble stage's seeds are its members': the ensemble runs at its own seed 0 only.
    ran.clear()
    from tools.search_live import SEARCHES

    stage = SEARCHES["live-3-kin"][5]
    assert main(["tune", "--search", "live-3-kin", "--stage", "6", "--variant", "pure_kin", "--splits", "1", "--seeds", "0,1,2", "--results", str(tmp_path)]) == 0
    assert ran == [(stage.incumbent.name, 1), (stage.candidates[0].name, 1), (stage.incumbent.name, 1), (stage.incumbent.name, 1)]
    assert "seed 1 is not one the stage counts for it (0), skipped" in capsys.readouterr().err


def test_tune_runs_a_stages_entrants_with_its_features(tmp_path, monkeypatch, capsys):
    import tools.fold_runs as fr
    from tools.__main__ import main

    ran = []
    monkeypatch.setattr(fr, "tune_fold", lambda root, k, variant, r, *args, features, **kw: ran.append((r.name, k, features)))
    assert main(["tune", "--stage", "3", "--splits", "1", "--results", str(tmp_path)]) == 0
    assert ran == [(r.name, 1, "unseen") for r in (WINNER_2, WINNER_1) + STAGES[2].candidates]
    ran.clear()
    # Without --stage, the last stage.
    assert main(["tune", "--splits", "1", "--results", str(tmp_path)]) == 0
    assert ran == [(r.name, 1, "unseen") for r in (STAGES[-1].incumbent,) + STAGES[-1].candidates]
    ran.clear()
    # Records of stage 2's features are no runs of stage 3's: on them the halving would drop
    # smooth_cosine_mid after fold 1, but stage 3 runs it.
    import json

    def record(kind, name, acc):
        p = tmp_path / kind / f"mrgnet@{name}" / "seed0" / "split_1.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"recipe": RECIPES[name].to_dict(), "variant": "mrgnet", "seed": 0, "split": 1, "mean": {"accuracy": acc, "edit": acc}}))

    record("tuning", WINNER_2.name, 95.0)
    record("tuning", "smooth_cosine_mid", 50.0)
    assert main(["tune", "--stage", "3", "--recipes", "smooth_cosine_mid", "--splits", "4", "--results", str(tmp_path)]) == 0
    assert ran == [("smooth_cosine_mid", 4, "unseen")]
    ran.clear()
    record("tuning-unseen", WINNER_2.name, 95.0)
    record("tuning-unseen", "smooth_cosine_mid", 50.0)
    assert main(["tune", "--stage", "3", "--recipes", "smooth_cosine_mid", "--splits", "4", "--results", str(tmp_path)]) == 0
    assert ran == [] and "smooth_cosine_mid split 4: dropped by successive halving" in capsys.readouterr().err
    assert main(["tune", "--stage", "3", "--recipes", "smooth", "--results", str(tmp_path)]) == 2
    assert "not an entrant of the offline search's stage 3: smooth; its entrants: smooth_cosine_lstmdrop_mid, smooth_cosine_lstmdrop," in capsys.readouterr().err
    n = len(STAGES)
    assert main(["tune", "--stage", str(n + 1), "--results", str(tmp_path)]) == 2
    assert f"no stage {n + 1}: the offline search has stages 1 to {n}" in capsys.readouterr().err
    assert main(["tune", "--stage", "0", "--results", str(tmp_path)]) == 2
    assert f"no stage 0: the offline search has stages 1 to {n}" in capsys.readouterr().err


def test_unseen_features_come_from_the_split_that_tests_the_validation_user(tmp_path, monkeypatch):
    import tools.fold_runs as fr

    asked = []
    pool = synthetic_trials()  # users B, C, D, E: outer split 1 tests B, C validates

    def load_fold(root, split, vocab, features_split=None, **kw):
        asked.append((split, features_split))
        return pool, [], []

    monkeypatch.setattr(fr.jigsaws, "load_fold", load_fold)
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4"])
    checkpoints = []

    def train_and_score(cfg, train, val, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        checkpoints.append(checkpoint.name)
        return None, {"recipe": {}, "mean": {"accuracy": 1.0, "edit": 2.0, "f1_50": 3.0}, "train_seconds": 1.0, "scored": sorted(t.name for t in val)}

    monkeypatch.setattr(fr, "train_and_score", train_and_score)
    saved = []
    monkeypatch.setattr(fr.export, "save", lambda model, path, *a, **kw: saved.append(path.name))
    rec = fr.tune_fold(tmp_path, 1, "mrgnet", WINNER_2, 0, "cpu", tmp_path / "results", tmp_path / "runs", log=lambda _: None, features="unseen")
    assert asked == [(1, 2)] and rec["features"] == "split_2" and rec["validation_user"] == "C"
    assert rec["scored"] == [t.name for t in pool if user_of(t.name) == "C"]
    assert (tmp_path / "results" / "tuning-unseen" / f"mrgnet@{WINNER_2.name}" / "seed0" / "split_1.json").is_file()
    fr.tune_fold(tmp_path, 1, "mrgnet", WINNER_2, 0, "cpu", tmp_path / "results", tmp_path / "runs", log=lambda _: None)
    assert asked[-1] == (1, 1) and (tmp_path / "results" / "tuning" / f"mrgnet@{WINNER_2.name}" / "seed0" / "split_1.json").is_file()
    # The checkpoint names of stages 1 and 2 are the ones their cut-off runs left.
    assert checkpoints == [f"tuning-unseen_mrgnet@{WINNER_2.name}_seed0_split1.pt", f"tuning_mrgnet@{WINNER_2.name}_seed0_split1.pt"]
    # Each run's weights are kept, for recipes scored from them.
    assert saved == [f"tuning-unseen_mrgnet@{WINNER_2.name}_seed0_split1.safetensors", f"tuning_mrgnet@{WINNER_2.name}_seed0_split1.safetensors"]


def test_the_zero_delay_search_trains_zero_delay_models_on_unseen_features(tmp_path, monkeypatch):
    import tools.fold_runs as fr
    from tools.__main__ import main
    from tools.search_live import SEARCHES
    from tools.search_offline import ZERO_DELAY_1

    (stage,) = SEARCHES["zero-delay"]
    assert stage.incumbent is WINNER_1 and stage.zero_delay and stage.features == "unseen"
    for c in ZERO_DELAY_1:
        assert c.kernel == 9 and {k for k, v in c.to_dict().items() if v != WINNER_1.to_dict()[k]} - {"name"} <= {"kernel", "arm_lstm"}
    ran = []
    monkeypatch.setattr(fr, "tune_fold", lambda root, k, variant, r, *args, features, zero_delay, **kw: ran.append((r.name, k, features, zero_delay)))
    assert main(["tune", "--search", "zero-delay", "--splits", "4", "--results", str(tmp_path)]) == 0
    assert ran == [(r.name, 4, "unseen", True) for r in (WINNER_1,) + ZERO_DELAY_1]
    # tune_fold itself: a causal zero-delay model, its own records and checkpoints.
    monkeypatch.undo()
    monkeypatch.setattr(fr, "ALLOW_DIRTY", True)  # undone with the rest (conftest.py)
    seen = {}
    monkeypatch.setattr(fr.jigsaws, "load_fold", lambda root, split, vocab, features_split=None, **kw: (synthetic_trials(), [], []))
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4"])

    def train_and_score(cfg, train, val, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        seen.update(cfg=cfg, checkpoint=checkpoint)
        return None, {"recipe": recipe.to_dict(), "mean": {"accuracy": 1.0, "edit": 2.0, "f1_50": 3.0}, "train_seconds": 1.0}

    monkeypatch.setattr(fr, "train_and_score", train_and_score)
    monkeypatch.setattr(fr.export, "save", lambda *a, **kw: None)
    rec = fr.tune_fold(tmp_path, 1, "mrgnet", ZERO_DELAY_1[0], 0, "cpu", tmp_path / "results", tmp_path / "runs", log=lambda _: None, features="unseen", zero_delay=True)
    assert seen["cfg"].causal and seen["cfg"].zero_delay and rec["zero_delay"] and rec["features"] == "split_2"
    assert seen["checkpoint"].name.startswith("tuning-unseen-zero-delay_mrgnet@smooth_cosine_lstmdrop_mid_k9")
    assert (tmp_path / "results" / "tuning-unseen-zero-delay" / "mrgnet@smooth_cosine_lstmdrop_mid_k9" / "seed0" / "split_1.json").is_file()


def test_a_recipe_that_trains_as_another_is_scored_from_its_weights(tmp_path, monkeypatch):
    import json

    import tools.fold_runs as fr
    from tools.search_offline import STAGE_8, WINNER_7

    monkeypatch.setattr(fr.jigsaws, "load_fold", lambda root, split, vocab, features_split=None, **kw: (synthetic_trials(n=8, t=48), [], []))
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    real = fr.train_and_score
    trained = []

    def small(cfg, train, scored, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        # The full-size model would take minutes; a small one, one epoch, the same path.
        trained.append(recipe.name)
        return real(ModelConfig(**SMALL), train, scored, norm, seed, device, dataclasses.replace(recipe, epochs=1), skipped, log, checkpoint, **kw)

    monkeypatch.setattr(fr, "train_and_score", small)
    torch.set_num_threads(1)
    args = (tmp_path, 1, "mrgnet")
    kw = dict(results=tmp_path / "results", runs=tmp_path / "runs", log=lambda _: None, features="unseen")
    cpu = torch.device("cpu")
    nearest = fr.tune_fold(*args, STAGE_8[0], 0, cpu, **kw)
    # The twin trained first, with its own record and kept weights; the candidate trained nothing.
    assert trained == [WINNER_7.name]
    twin = json.loads(fr.tune_path(kw["results"], "mrgnet", WINNER_7, 1, 0, "unseen").read_text())
    assert fr.validation_weights_path(kw["runs"], "mrgnet", WINNER_7, 1, 0, "unseen").is_file()
    assert nearest["weights_of"] == {"recipe": WINNER_7.name, "file": f"tuning-unseen_mrgnet@{WINNER_7.name}_seed0_split1.safetensors", "reproduces_record": True}
    assert nearest["recipe"]["upsample"] == "nearest" and nearest["train_seconds"] == twin["train_seconds"]
    assert sorted(nearest["trials"]) == sorted(twin["trials"]) and nearest["validation_user"] == "C"
    # The second candidate loads the same weights.
    fr.tune_fold(*args, STAGE_8[1], 0, cpu, **kw)
    assert trained == [WINNER_7.name]
    # Weights that were not kept are trained again (the same seed), and the twin's record stays.
    fr.validation_weights_path(kw["runs"], "mrgnet", WINNER_7, 1, 0, "unseen").unlink()
    fr.tune_path(kw["results"], "mrgnet", STAGE_8[0], 1, 0, "unseen").unlink()
    again = fr.tune_fold(*args, STAGE_8[0], 0, cpu, **kw)
    assert trained == [WINNER_7.name] * 2 and again["weights_of"]["reproduces_record"]
    assert json.loads(fr.tune_path(kw["results"], "mrgnet", WINNER_7, 1, 0, "unseen").read_text()) == twin
    assert again["trials"] == nearest["trials"]


def test_a_lane_that_needs_a_run_another_is_training_waits_and_takes_its_weights(tmp_path, monkeypatch):
    import json
    import threading

    import tools.fold_runs as fr

    checkpoint = tmp_path / "checkpoints" / "run.pt"
    weights, out = tmp_path / "run.safetensors", tmp_path / "split_1.json"
    held, record = threading.Event(), {"mean": {"accuracy": 1.0}}

    def other_lane():
        # Holds the run's lock, and finishes the run only after this lane has come to it.
        with fr.member_lock(checkpoint):
            held.set()
            threading.Event().wait(0.2)
            weights.write_bytes(b"weights")
            out.write_text(json.dumps(record))

    def train_again(*a, **kw):
        raise AssertionError("trained a run that another lane was training")

    monkeypatch.setattr(fr, "train_and_score", train_again)
    lane = threading.Thread(target=other_lane)
    lane.start()
    held.wait()
    said = []
    got = fr.train_and_keep(None, [], [], None, 0, "cpu", PAPER, [], said.append, checkpoint, weights, [], {}, out, {})
    lane.join()
    assert got == (record, False) and said == [f"    {weights}: trained by another process while this one waited"]


def test_an_ensembles_louo_row_gets_a_file_of_its_members(tmp_path, monkeypatch):
    import tools.fold_runs as fr
    import tools.inference as inf
    import tools.train as tr
    from tools import export
    from tools.search_offline import WINNER_7, WINNER_8

    trials = synthetic_trials(n=8, t=48)
    monkeypatch.setattr(fr.jigsaws, "load_fold", lambda root, split, vocab, **kw: (trials[:6], trials[6:], []))
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    real = fr.train_and_score

    def small(cfg, train, scored, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        return real(ModelConfig(**SMALL), train, scored, norm, seed, device, dataclasses.replace(recipe, epochs=1), skipped, log, checkpoint, **kw)

    monkeypatch.setattr(fr, "train_and_score", small)
    torch.set_num_threads(1)
    ensemble = dataclasses.replace(WINNER_8, name="x2", members=2)
    results, runs, cpu = tmp_path / "results", tmp_path / "runs", torch.device("cpu")
    # Ensemble seed 1: members of seeds 2 and 3.
    rec = fr.run_fold(tmp_path, 1, "mrgnet", 1, cpu, results, runs, recipe=ensemble, log=lambda _: None)
    assert rec["seed"] == 1 and rec["weights_of"]["member_seeds"] == [2, 3] and rec["weights_of"]["reproduces_record"]
    assert [f.name for f in sorted(runs.glob(f"mrgnet@{WINNER_7.name}_seed*"))] == [f"mrgnet@{WINNER_7.name}_seed{s}_split1.safetensors" for s in (2, 3)]
    members, cfg = export.load_members(runs / "mrgnet@x2_seed1_split1.safetensors")
    assert len(members) == 2 and cfg["members"] == 2 and cfg["version"] == 5 and cfg["member_seeds"] == [2, 3]
    assert export.upsample(cfg) == "nearest" and fr.score(members, trials[6:], cfg["normalisation"], cpu, 3, "nearest") == rec["trials"]
    # With prior_adjust, from the same members: the record names the prior, and the row's file,
    # its members' output biases shifted, scores as the record does with nothing else applied.
    adjusted = dataclasses.replace(ensemble, name="x2p", prior_adjust=1.0)
    arec = fr.run_fold(tmp_path, 1, "mrgnet", 1, cpu, results, runs, recipe=adjusted, log=lambda _: None)
    prior = tr.class_prior(trials[:6], 5)
    assert arec["class_prior"] == pytest.approx(prior.tolist()) and arec["weights_of"]["member_seeds"] == [2, 3]
    amembers, acfg = export.load_members(runs / "mrgnet@x2p_seed1_split1.safetensors")
    assert acfg["class_prior"] == pytest.approx(prior.tolist())
    torch.testing.assert_close(amembers[1].fc.bias, members[1].fc.bias - torch.from_numpy(np.log(prior)).float())
    assert fr.score(amembers, trials[6:], acfg["normalisation"], cpu, 3, "nearest") == arec["trials"]
    # An ensemble with a delay filter: the members' mean probabilities, then the filter.
    live = dataclasses.replace(ensemble, name="x2d", upsample="hold", lookahead=2, hold_window=-1, hold_margin=0.1)
    members = [export.load(runs / f"mrgnet@{WINNER_7.name}_seed{s}_split1.safetensors")[0] for s in (2, 3)]
    want = {}
    for t in trials[6:]:
        probs = np.mean([torch.softmax(torch.from_numpy(inf.predict(m, t.every(3), cfg["normalisation"], cpu)[1]).double(), dim=1).numpy() for m in members], axis=0)
        want[t.name] = inf.held(delay_filter(probs, 2, -1, 0.1), 3, len(t.labels))
    got = fr.labelled(members, trials[6:], cfg["normalisation"], cpu, 3, "hold", delay=live.delay)
    assert all((got[k] == want[k]).all() for k in want)


def test_a_louo_row_that_trains_as_another_is_scored_from_its_fold_weights(tmp_path, monkeypatch):
    import json

    import tools.fold_runs as fr
    from tools.search_offline import STAGE_8, WINNER_7

    trials = synthetic_trials(n=8, t=48)
    monkeypatch.setattr(fr.jigsaws, "load_fold", lambda root, split, vocab, **kw: (trials[:6], trials[6:], []))
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    real, trained = fr.train_and_score, []

    def small(cfg, train, scored, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        trained.append(recipe.name)
        return real(ModelConfig(**SMALL), train, scored, norm, seed, device, dataclasses.replace(recipe, epochs=1), skipped, log, checkpoint, **kw)

    monkeypatch.setattr(fr, "train_and_score", small)
    torch.set_num_threads(1)
    results, runs, cpu = tmp_path / "results", tmp_path / "runs", torch.device("cpu")
    rec = fr.run_fold(tmp_path, 1, "tcn_kv", 0, cpu, results, runs, recipe=STAGE_8[0], log=lambda _: None)
    twin = json.loads(fr.result_path(results, "tcn_kv", 0, 1, False, WINNER_7).read_text())
    assert trained == [WINNER_7.name] and rec["weights_of"]["reproduces_record"]
    assert rec["weights_of"]["file"] == f"tcn_kv@{WINNER_7.name}_seed0_split1.safetensors" and (runs / rec["weights_of"]["file"]).is_file()
    assert rec["variant"] == "tcn_kv" and rec["recipe"]["upsample"] == "nearest" and sorted(rec["trials"]) == sorted(twin["trials"])
    # The row gets a weights file of its own, which says how the engine is to label the rows.
    from tools import export

    own = runs / f"tcn_kv@{STAGE_8[0].name}_seed0_split1.safetensors"
    assert export.upsample(export.read_config(own)) == "nearest" and export.read_config(own)["recipe"]["name"] == STAGE_8[0].name
    # Done already: nothing trains or is scored again; a missing file of its own is written again.
    own.unlink()
    assert fr.run_fold(tmp_path, 1, "tcn_kv", 0, cpu, results, runs, recipe=STAGE_8[0], log=lambda _: None) == rec and trained == [WINNER_7.name]
    assert own.is_file()
    with pytest.raises(ValueError, match="offline models only"):
        fr.run_fold(tmp_path, 1, "tcn_kv", 0, cpu, results, runs, causal=True, recipe=STAGE_8[0], log=lambda _: None)


def small_all_trials(monkeypatch, trials: dict) -> list:
    """`train_all_trials` on synthetic `trials` with a small model trained one epoch; the seeds
    it trains, in order."""
    import tools.fold_runs as fr

    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    monkeypatch.setattr(fr.jigsaws, "load_features", lambda root, split: dict.fromkeys(trials))
    monkeypatch.setattr(fr.jigsaws, "load_trial", lambda root, name, feats, vocab, **kw: trials[name])
    real, trained = fr.train_model, []

    def small(cfg, trials, norm, seed, device, recipe, **kw):
        trained.append(seed)
        return real(ModelConfig(**SMALL), trials, norm, seed, device, dataclasses.replace(recipe, epochs=1), **kw)

    # The name the all-trials run calls (fold_runs' own).
    monkeypatch.setattr(fr, "train_model", small)
    torch.set_num_threads(1)
    return trained


def test_an_ensemble_default_reuses_members_trained_alone_and_refuses_foreign_ones(tmp_path, monkeypatch):
    import tools.fold_runs as fr
    import tools.train as tr
    from tools import export
    from tools.search_offline import WINNER_8

    trials = {t.name: t for t in synthetic_trials(n=6, t=48)}
    trained = small_all_trials(monkeypatch, trials)
    cpu, runs = torch.device("cpu"), tmp_path / "runs"
    ensemble = dataclasses.replace(WINNER_8, name="x3", members=3)
    # Seed 1 trained alone, as a lane would, on the member's path.
    alone = runs / f"all_trials_{row_name('mrgnet', False, WINNER_8)}_seed1.safetensors"
    fr.train_all_trials(tmp_path, alone, 1, cpu, WINNER_8, runs=runs, log=lambda _: None)
    fr.train_all_trials(tmp_path, tmp_path / "e.safetensors", 0, cpu, ensemble, runs=runs, log=lambda _: None)
    assert trained == [1, 0, 2]
    members, cfg = export.load_members(tmp_path / "e.safetensors")
    assert len(members) == 3 and cfg["member_seeds"] == [0, 1, 2] and cfg["recipe"]["members"] == 3
    torch.testing.assert_close(members[1].state_dict(), export.load(alone)[0].state_dict(), rtol=0, atol=0)
    # The members trained here are kept as the single model's, as a lane would have made them.
    kept = export.read_config(runs / f"all_trials_{row_name('mrgnet', False, WINNER_8)}_seed2.safetensors")
    assert kept["recipe"]["name"] == WINNER_8.name and kept["seed"] == 2 and "members" not in kept
    # A single model with min_segment is the plain one trained alone, with the merge.
    merging = dataclasses.replace(WINNER_8, name="m5", min_segment=5)
    fr.train_all_trials(tmp_path, tmp_path / "m.safetensors", 1, cpu, merging, runs=runs, log=lambda _: None)
    model, cfg = export.load(tmp_path / "m.safetensors")
    assert trained == [1, 0, 2] and export.min_segment(cfg) == 5 and cfg["recipe"]["name"] == "m5"
    torch.testing.assert_close(model.state_dict(), export.load(alone)[0].state_dict(), rtol=0, atol=0)
    # So is one with prior_adjust, its output bias shifted by the log of all trials' class shares.
    adjusting = dataclasses.replace(WINNER_8, name="p5", prior_adjust=0.5)
    fr.train_all_trials(tmp_path, tmp_path / "p.safetensors", 1, cpu, adjusting, runs=runs, log=lambda _: None)
    model, cfg = export.load(tmp_path / "p.safetensors")
    prior = tr.class_prior(list(trials.values()), 5)
    assert trained == [1, 0, 2] and cfg["class_prior"] == pytest.approx(prior.tolist()) and "min_segment" not in cfg
    plain = export.load(alone)[0].state_dict()
    torch.testing.assert_close(model.fc.bias, plain["fc.bias"] - torch.from_numpy(0.5 * np.log(prior)).float())
    assert all(torch.equal(v, plain[k]) for k, v in model.state_dict().items() if k != "fc.bias")
    # A file on a member's path trained otherwise is refused, not taken.
    fr.train_all_trials(tmp_path, alone, 1, cpu, dataclasses.replace(WINNER_8, lr=1e-3), runs=runs, log=lambda _: None)
    with pytest.raises(ValueError, match="not this member's training"):
        fr.train_all_trials(tmp_path, tmp_path / "e.safetensors", 0, cpu, ensemble, runs=runs, log=lambda _: None)


def test_an_ensemble_default_waits_for_a_member_another_lane_trains_alone(tmp_path, monkeypatch):
    import threading

    import tools.fold_runs as fr
    import tools.train as tr
    from tools import export
    from tools.search_offline import WINNER_8

    trials = {t.name: t for t in synthetic_trials(n=6, t=48)}
    trained = small_all_trials(monkeypatch, trials)
    cpu, runs = torch.device("cpu"), tmp_path / "runs"
    ensemble = dataclasses.replace(WINNER_8, name="x3", members=3)
    name = f"all_trials_{row_name('mrgnet', False, WINNER_8)}_seed1"
    alone = runs / f"{name}.safetensors"
    # Another lane trains seed 1 alone on the member's path, holding its run's lock; the ensemble
    # comes to seed 1 meanwhile, waits, and takes that lane's file rather than train it again.
    fr.train_all_trials(tmp_path, tmp_path / "seed1.safetensors", 1, cpu, WINNER_8, runs=runs, log=lambda _: None)
    held, at_seed1 = threading.Event(), threading.Event()

    def other_lane():
        with fr.member_lock(tr.checkpoint_path(runs, name)):
            held.set()
            # Finishes only once the ensemble has come to seed 1 (and a moment more).
            at_seed1.wait(60)
            threading.Event().wait(0.3)
            (tmp_path / "seed1.safetensors").rename(alone)

    def log(msg):
        if msg.endswith("seed 1"):
            at_seed1.set()

    lane = threading.Thread(target=other_lane)
    lane.start()
    held.wait()
    fr.train_all_trials(tmp_path, tmp_path / "e.safetensors", 0, cpu, ensemble, runs=runs, log=log)
    lane.join()
    assert trained == [1, 0, 2]
    members, _ = export.load_members(tmp_path / "e.safetensors")
    torch.testing.assert_close(members[1].state_dict(), export.load(alone)[0].state_dict(), rtol=0, atol=0)


def test_a_record_names_its_code_dirty_only_for_changes_to_code(tmp_path):
    import subprocess

    from tools.fold_runs import tool_commit

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    for d in ("tools", "results", "docs"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "f.txt").write_text("a")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    head = tool_commit(tmp_path)
    assert head and not head.endswith("-dirty") and head != "unknown"
    # The lanes' records and queue, and the pages drawn from them, change no score...
    (tmp_path / "results" / "f.txt").write_text("b")
    (tmp_path / "docs" / "f.txt").write_text("b")
    assert tool_commit(tmp_path) == head
    # ...the code does.
    (tmp_path / "tools" / "f.txt").write_text("b")
    assert tool_commit(tmp_path) == head + "-dirty"
    # From a folder below the top, as the tool calls it, the same.
    assert tool_commit(tmp_path / "tools") == head + "-dirty"
    assert tool_commit(tmp_path.parent / "no-such-repo") == "unknown"


def test_replace_needs_renew(capsys):
    from tools.__main__ import main

    assert main(["train", "--replace", "--splits", "1"]) == 2
    assert "--replace replaces records that --renew makes again" in capsys.readouterr().err
