"""Training recipes: each option does what it says, and the validation protocol keeps the test
user out."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from tools import jigsaws
from tools.delay import delay_filter
from tools.jigsaws import user_of
from tools.model import ModelConfig, MRGNet
from tools.recipe import PAPER, Recipe, Stage, smoothing_loss, unseen_features_split, validation_user
from tools.recipe_index import CANDIDATES, RECIPES, ROWS, get
from tools.search_offline import STAGES, WINNER_1, WINNER_2
from tools.fold_runs import row_name, split_validation
from tools.train import IGNORE, accumulate_batch, batch_tensors, train_model

SMALL = dict(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5)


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


def test_cosine_schedule_falls_to_zero():
    r = Recipe(name="c", schedule="cosine", epochs=10, lr=1.0)
    rates = [r.lr_at(e) for e in range(10)]
    assert rates[0] == 1.0 and all(a > b for a, b in zip(rates, rates[1:]))
    assert rates[5] == pytest.approx(0.5) and rates[-1] == pytest.approx(0.5 * (1 + math.cos(math.pi * 0.9)))
    assert PAPER.lr_at(99) == PAPER.lr


def test_smoothing_loss_by_hand():
    # Two classes; the log-probabilities change by log(3) between the two steps (0.5/0.5 ->
    # 0.75/0.25 in class 0, 0.25 in class 1): ((log 1.5)^2 + (log 0.5)^2) / 2.
    logits = torch.tensor([[[0.0, 0.0], [math.log(3.0), 0.0]]])
    got = smoothing_loss(logits, torch.tensor([2]), tau=4.0)
    assert got.item() == pytest.approx((math.log(1.5) ** 2 + math.log(0.5) ** 2) / 2, rel=1e-6)


def test_smoothing_loss_truncates_and_ignores_padding():
    logits = torch.zeros(1, 4, 3)
    logits[0, 1, 0] = 50.0  # a huge jump: each class's squared change is capped at tau^2
    assert smoothing_loss(logits[:, :2], torch.tensor([2]), tau=1.0).item() == pytest.approx(1.0)
    # Constant logits cost nothing; steps past the length do not count, wherever they jump.
    flat = torch.zeros(1, 4, 3)
    flat[0, 3, 0] = 9.0
    assert smoothing_loss(flat, torch.tensor([3]), tau=4.0).item() == 0.0
    assert smoothing_loss(flat, torch.tensor([4]), tau=4.0).item() > 0


def test_smoothing_loss_pulls_towards_the_past_only():
    logits = torch.randn(1, 5, 3, requires_grad=True)
    smoothing_loss(logits, torch.tensor([5]), tau=4.0).backward()
    # The last step's gradient comes only from its own (non-detached) term.
    assert logits.grad[0, 0].abs().sum() == 0
    assert logits.grad[0, 4].abs().sum() > 0


def test_lstm_dropout_acts_in_training_only():
    m = MRGNet(ModelConfig(**SMALL, lstm_dropout=0.5, dropout=0.0))
    x = torch.randn(1, 16, 13)
    branch = m.left
    branch.train()
    torch.manual_seed(0)
    a = branch(x, torch.ones(1, 1, 16))
    branch.eval()
    b, c = branch(x, torch.ones(1, 1, 16)), branch(x, torch.ones(1, 1, 16))
    torch.testing.assert_close(b, c)
    assert not torch.allclose(a, b)


def synthetic_trials(n=4, t=24, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        out.append(
            jigsaws.Trial(
                f"Suturing_{'BCDE'[i % 4]}00{i}",
                np.arange(t) * 3,
                rng.standard_normal((t, 12)).astype(np.float32),
                rng.standard_normal((t, 13)),
                rng.standard_normal((t, 13)),
                np.repeat(np.arange(4), t // 4),
            )
        )
    return out


def test_every_option_trains_and_repeats():
    trials = synthetic_trials()
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(**SMALL)
    r = Recipe(name="all", epochs=2, batch_size=2, schedule="cosine", clip_norm=0.5, smooth_weight=0.15, lstm_dropout=0.3)
    torch.set_num_threads(1)
    a = train_model(cfg, trials, norm, 3, torch.device("cpu"), r, log=lambda _: None).model
    b = train_model(cfg, trials, norm, 3, torch.device("cpu"), r, log=lambda _: None).model
    assert a.cfg.lstm_dropout == 0.3
    for (name, p), q in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(p, q), name
    plain = train_model(cfg, trials, norm, 3, torch.device("cpu"), Recipe(name="p", epochs=2, batch_size=2), log=lambda _: None).model
    assert not torch.equal(plain.fc.weight, a.fc.weight)
    # The recipe's graph option reaches the model it trains.
    mid = train_model(cfg, trials, norm, 3, torch.device("cpu"), dataclasses.replace(r, arm_lstm="bottleneck"), log=lambda _: None).model
    assert mid.cfg.arm_lstm == "bottleneck" and mid.left.lstm is None and mid.left.tcn.mid_lstm is not None


@pytest.mark.parametrize("drawn", [{}, {"sample_stride": 3, "time_stretch": 0.25}])
def test_a_resumed_run_equals_an_unbroken_one(tmp_path, monkeypatch, drawn):
    import tools.train as tr

    trials = synthetic_trials(t=48)
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(**SMALL)
    # Dropout and shuffling both draw random numbers, so both generators must be restored (and
    # a time stretch draws each trial's samples every epoch).
    r = Recipe(name="r", epochs=4, batch_size=2, schedule="cosine", lstm_dropout=0.3, **drawn)
    monkeypatch.setattr(tr, "CHECKPOINT_EVERY", 2)
    torch.set_num_threads(1)
    whole = train_model(cfg, trials, norm, 5, torch.device("cpu"), r, log=lambda _: None).model

    ckpt = tmp_path / "run.pt"
    saves = []

    def save_then_stop(path, state):
        tr_save(path, state)
        saves.append(state["epoch"])
        raise KeyboardInterrupt  # the session ends right after the first checkpoint

    tr_save = tr.save_checkpoint
    monkeypatch.setattr(tr, "save_checkpoint", save_then_stop)
    with pytest.raises(KeyboardInterrupt):
        train_model(cfg, trials, norm, 5, torch.device("cpu"), r, log=lambda _: None, checkpoint=ckpt, commit="first")
    assert saves == [2] and ckpt.exists()
    monkeypatch.setattr(tr, "save_checkpoint", tr_save)
    logs = []
    resumed = train_model(cfg, trials, norm, 5, torch.device("cpu"), r, log=logs.append, checkpoint=ckpt, commit="second")
    assert any("resumed" in m and "epoch 2" in m for m in logs) and resumed.seconds > 0
    # The record names the code that began the run, not only the code that finished it.
    assert resumed.resumed == {"after_epoch": 2, "begun_by_commit": "first"}
    for (name, p), q in zip(whole.state_dict().items(), resumed.model.state_dict().values()):
        assert torch.equal(p, q), name
    # A checkpoint written before a config or recipe field existed holds that field's default.
    state = torch.load(ckpt, weights_only=True)
    del state["key"]["config"]["arm_lstm"], state["key"]["recipe"]["arm_lstm"]
    torch.save(state, ckpt)
    logs.clear()
    again = train_model(cfg, trials, norm, 5, torch.device("cpu"), r, log=logs.append, checkpoint=ckpt)
    assert any("resumed" in m for m in logs) and torch.equal(again.model.fc.weight, whole.fc.weight)
    # Another run's checkpoint (here: another seed) is not taken for this one's.
    logs.clear()
    train_model(cfg, trials, norm, 6, torch.device("cpu"), r, log=logs.append, checkpoint=ckpt)
    assert any("another run" in m for m in logs)


def test_clipping_bounds_the_first_step():
    # Adam's first step is nearly scale-free (m / sqrt(v) = sign(g)), but its weight decay is
    # added after clipping: clipped to a tiny norm, the decay dominates and the step changes.
    trials = synthetic_trials()
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(**SMALL)
    base = dict(epochs=1, batch_size=4, lr=1e-2)
    clipped = train_model(cfg, trials, norm, 0, torch.device("cpu"), Recipe(name="c", clip_norm=1e-6, **base), log=lambda _: None).model
    free = train_model(cfg, trials, norm, 0, torch.device("cpu"), Recipe(name="f", **base), log=lambda _: None).model
    assert all(torch.isfinite(p).all() for p in clipped.parameters())
    assert not torch.equal(clipped.fc.weight, free.fc.weight)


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


def test_trial_by_trial_gradient_is_the_padded_batchs():
    trials = synthetic_trials(n=3, t=24)
    trials[1] = jigsaws.Trial(trials[1].name, trials[1].frames[:13], trials[1].video[:13], trials[1].left[:13], trials[1].right[:13], trials[1].labels[:13])
    norm = jigsaws.normalisation(trials)
    model = MRGNet(ModelConfig(**SMALL, dropout=0.0))
    weights = torch.tensor([0.5, 1.0, 2.0, 1.5, 0.0])
    r = Recipe(name="s", smooth_weight=0.15)
    model.zero_grad()
    got_loss = accumulate_batch(model, trials, weights, r, norm, "cpu")
    got = [p.grad.clone() for p in model.parameters()]
    model.zero_grad()
    b = batch_tensors(trials, norm, "cpu")
    logits = model(b["video"], b["left"], b["right"], b["lengths"])
    want_loss = torch.nn.functional.cross_entropy(logits.flatten(0, 1), b["labels"].flatten(), weight=weights, ignore_index=IGNORE)
    want_loss = want_loss + 0.15 * smoothing_loss(logits, b["lengths"], 4.0)
    want_loss.backward()
    assert got_loss == pytest.approx(want_loss.item(), rel=1e-5)
    for g, p in zip(got, model.parameters()):
        torch.testing.assert_close(g, p.grad, rtol=1e-4, atol=1e-6)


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


def test_a_recipes_kernel_sets_the_models_and_old_checkpoint_keys_still_match(tmp_path):
    from tools import export
    from tools.train import normalised_key

    trials = synthetic_trials()
    norm = jigsaws.normalisation(trials)
    ck = tmp_path / "ck.pt"
    got = train_model(ModelConfig(**SMALL), trials, norm, 0, torch.device("cpu"), Recipe(name="k3", epochs=6, kernel=3), log=lambda _: None, checkpoint=ck)
    assert {m.kernel_size[0] for m in got.model.modules() if isinstance(m, torch.nn.Conv1d)} == {3}
    # The checkpoint's key holds the caller's config (the recipe part says what it overrides),
    # so runs begun before a recipe field existed keep resuming.
    assert torch.load(ck, weights_only=True)["key"]["config"] == ModelConfig(**SMALL).to_dict()
    export.save(got.model, tmp_path / "k3.safetensors", ["G1", "G2", "G3", "G4", "G5"], norm)
    assert export.load(tmp_path / "k3.safetensors")[1]["model"]["kernel"] == 3
    kept = train_model(ModelConfig(**SMALL), trials, norm, 0, torch.device("cpu"), Recipe(name="same", epochs=1), log=lambda _: None)
    assert {m.kernel_size[0] for m in kept.model.modules() if isinstance(m, torch.nn.Conv1d)} == {SMALL["kernel"]}
    # A checkpoint written before recipes had a kernel resumes: its key reads as kernel None.
    old = {"config": ModelConfig(**SMALL).to_dict(), "recipe": {k: v for k, v in WINNER_1.to_dict().items() if k != "kernel"}, "seed": 0, "trials": []}
    assert normalised_key(old) == old | {"recipe": WINNER_1.to_dict()}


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


def test_a_sample_stride_trains_on_every_kth_sample_and_scores_every_sample():
    from tools.metrics import trial_metrics
    from tools.fold_runs import score
    from tools.inference import predict, predict_rows

    trials = synthetic_trials(t=48)
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(**SMALL)
    r = Recipe(name="s3", epochs=2, batch_size=2, sample_stride=3)
    torch.set_num_threads(1)
    strided = train_model(cfg, trials, norm, 4, torch.device("cpu"), r, log=lambda _: None).model
    # The same as training at the full rate on trials cut to every 3rd sample beforehand.
    cut = [t.every(3) for t in trials]
    assert [len(t.labels) for t in cut] == [16] * 4 and np.array_equal(cut[0].frames, np.arange(16) * 9)
    direct = train_model(cfg, cut, norm, 4, torch.device("cpu"), dataclasses.replace(r, sample_stride=1), log=lambda _: None).model
    for (name, p), q in zip(strided.state_dict().items(), direct.state_dict().values()):
        assert torch.equal(p, q), name
    # Every 10 Hz sample gets the label of the last sample the model took.
    t = dataclasses.replace(trials[0], labels=trials[0].labels[:47], video=trials[0].video[:47], left=trials[0].left[:47], right=trials[0].right[:47], frames=trials[0].frames[:47])
    rows = predict_rows(strided, t, norm, torch.device("cpu"), 3)
    taken, _ = predict(strided, t.every(3), norm, torch.device("cpu"))
    assert len(rows) == 47 and np.array_equal(rows, np.repeat(taken, 3)[:47])
    assert score(strided, [t], norm, torch.device("cpu"), 3)[t.name] == trial_metrics(rows, t.labels)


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


def test_a_random_phase_trains_on_every_offset_and_repeats(monkeypatch):
    import tools.train as tr

    trials = synthetic_trials(t=48)
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(**SMALL)
    r = Recipe(name="rp", epochs=4, batch_size=2, sample_stride=3, random_phase=True)
    torch.set_num_threads(1)
    seen = []
    real = tr.accumulate_batch
    monkeypatch.setattr(tr, "accumulate_batch", lambda model, batch, *a: seen.extend(int(t.frames[0]) // 3 for t in batch) or real(model, batch, *a))
    a = tr.train_model(cfg, trials, norm, 2, torch.device("cpu"), r, log=lambda _: None).model
    # Each trial's samples start at an offset in [0, 3), all three drawn over the epochs, and
    # each batch holds every 3rd sample from there.
    assert len(seen) == 16 and set(seen) == {0, 1, 2}
    b = tr.train_model(cfg, trials, norm, 2, torch.device("cpu"), r, log=lambda _: None).model
    for (name, p), q in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(p, q), name
    fixed = tr.train_model(cfg, trials, norm, 2, torch.device("cpu"), dataclasses.replace(r, random_phase=False), log=lambda _: None).model
    assert not torch.equal(fixed.fc.weight, a.fc.weight)


def test_spatial_dropout_drops_whole_channels_and_class_weights_can_be_off():
    cfg = ModelConfig(**SMALL, spatial_dropout=0.5)
    m = MRGNet(cfg).train()
    out = m.video_tcn.drop(torch.ones(1, 16, 30))
    # Every channel is all zeros or all 2 (scaled by 1 / (1 - 0.5)).
    assert set(out[0].amax(dim=1).tolist()) <= {0.0, 2.0} and torch.equal(out[0].amax(dim=1), out[0].amin(dim=1))
    assert isinstance(MRGNet(ModelConfig(**SMALL)).video_tcn.drop, torch.nn.Dropout)
    trials = synthetic_trials()
    norm = jigsaws.normalisation(trials)
    r = Recipe(name="sd", epochs=1, batch_size=2, spatial_dropout=0.3)
    got = train_model(ModelConfig(**SMALL), trials, norm, 0, torch.device("cpu"), r, log=lambda _: None).model
    assert got.cfg.spatial_dropout == 0.3 and isinstance(got.left.tcn.drop, torch.nn.Dropout1d)
    # Unweighted cross entropy trains another model than the class-weighted one.
    imbalanced = [dataclasses.replace(t, labels=np.where(np.arange(len(t.labels)) < 20, 0, t.labels)) for t in trials]
    w = train_model(ModelConfig(**SMALL), imbalanced, norm, 0, torch.device("cpu"), Recipe(name="w", epochs=1, batch_size=2), log=lambda _: None).model
    u = train_model(ModelConfig(**SMALL), imbalanced, norm, 0, torch.device("cpu"), Recipe(name="u", epochs=1, batch_size=2, class_weights=False), log=lambda _: None).model
    assert not torch.equal(w.fc.weight, u.fc.weight)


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


def test_skipped_samples_by_hand():
    from tools.inference import held, nearest, phase_mean

    labels = np.array([4, 5, 6])
    assert held(labels, 3, 8).tolist() == [4, 4, 4, 5, 5, 5, 6, 6]
    # Offsets 1 and 2 of stride 3 are nearer the sample before and the one after; past the last
    # sample taken, the last. Stride 2's ties go to the later sample.
    assert nearest(labels, 3, 8).tolist() == [4, 4, 5, 5, 5, 6, 6, 6]
    assert nearest(labels, 2, 6).tolist() == [4, 5, 5, 6, 6, 6]
    # Three phases of 8 samples (3, 3 and 2 of them); each sample averages itself and its two
    # neighbours, one from each phase, and two at the ends.
    one = np.eye(2)
    probs = [one[[0, 0, 1]], one[[1, 1, 1]], one[[0, 0]]]
    every = np.array([[1, 0], [0, 1], [1, 0], [1, 0], [0, 1], [1, 0], [0, 1], [0, 1]], dtype=float)
    assert np.array_equal(np.concatenate([probs[t % 3][t // 3][None] for t in range(8)]), every)
    want = [np.mean(every[max(t - 1, 0):t + 2], axis=0).argmax() for t in range(8)]
    assert phase_mean(probs, 3, 8).tolist() == want == [0, 0, 0, 0, 0, 1, 1, 1]
    # A trial shorter than the stride has fewer phases.
    assert phase_mean([np.array([[0.2, 0.8]]), np.array([[0.6, 0.4]])], 3, 2).tolist() == [1, 1]


def test_phases_run_the_model_from_every_offset():
    from tools.inference import phase_mean, predict, predict_rows

    trials = synthetic_trials(t=48)
    norm = jigsaws.normalisation(trials)
    torch.manual_seed(0)
    model = MRGNet(ModelConfig(**SMALL))
    cpu = torch.device("cpu")
    t = trials[0]
    logits = [predict(model, t.every(3, p), norm, cpu)[1] for p in range(3)]
    probs = [torch.softmax(torch.from_numpy(lg).double(), dim=1).numpy() for lg in logits]
    assert np.array_equal(predict_rows(model, t, norm, cpu, 3, "phases"), phase_mean(probs, 3, 48))
    taken, _ = predict(model, t.every(3), norm, cpu)
    assert np.array_equal(predict_rows(model, t, norm, cpu, 3, "nearest"), taken[np.minimum((np.arange(48) + 1) // 3, 15)])


def test_a_recipes_widths_set_the_models_levels_and_resume_from_a_checkpoint(tmp_path):
    from tools.train import normalised_key

    trials = synthetic_trials()
    norm = jigsaws.normalisation(trials)
    r = Recipe(name="two", epochs=6, batch_size=2, encoder=[4, 8], decoder=(6, 8), arm_lstm="bottleneck")
    assert r.encoder == (4, 8) and r.decoder == (6, 8)
    ck = tmp_path / "ck.pt"
    got = train_model(ModelConfig(**SMALL), trials, norm, 0, torch.device("cpu"), r, log=lambda _: None, checkpoint=ck).model
    assert (got.cfg.encoder, got.cfg.decoder) == ([4, 8], [6, 8]) and len(got.video_tcn.enc) == 2
    # A checkpoint's key, with the widths as JSON lists, is the same run's.
    key = torch.load(ck, weights_only=True)["key"]
    as_json = key | {"recipe": key["recipe"] | {"encoder": [4, 8], "decoder": [6, 8]}}
    assert normalised_key(as_json) == normalised_key(key)
    with pytest.raises(ValueError, match="encoder and decoder are set together"):
        Recipe(name="x", encoder=(4, 8))
    with pytest.raises(ValueError, match="same 1 to 3 levels"):
        Recipe(name="x", encoder=(4, 8), decoder=(6,))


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


def test_an_ensemble_averages_its_members_probabilities():
    from tools.inference import nearest, predict, predict_rows

    trials = synthetic_trials(t=48)
    norm = jigsaws.normalisation(trials)
    cpu, t = torch.device("cpu"), trials[0]
    members = []
    for seed in range(3):
        torch.manual_seed(seed)
        members.append(MRGNet(ModelConfig(**SMALL)))
    probs = [torch.softmax(torch.from_numpy(predict(m, t.every(3), norm, cpu)[1]).double(), dim=1).numpy() for m in members]
    mean = np.mean(probs, axis=0).argmax(axis=1)
    assert np.array_equal(predict_rows(members, t, norm, cpu, 3, "nearest"), nearest(mean, 3, 48))
    # Members that disagree: the mean decides, not a vote (and not the first member).
    assert not all(np.array_equal(p.argmax(axis=1), mean) for p in probs)
    # A list of one is the model alone.
    assert np.array_equal(predict_rows(members[:1], t, norm, cpu, 3), predict_rows(members[0], t, norm, cpu, 3))
    with pytest.raises(ValueError, match="first phase only"):
        predict_rows(members, t, norm, cpu, 3, "phases")
    with pytest.raises(ValueError, match="members must be 1 to 8"):
        Recipe(name="x", members=0)
    with pytest.raises(ValueError, match="take one"):
        Recipe(name="x", sample_stride=3, upsample="phases", members=3)
    assert Recipe(name="x", members=3).member_seeds(1) == [3, 4, 5] and PAPER.member_seeds(2) == [2]


def one_hot_probs(labels, classes=4, p=0.7):
    """Probabilities that favour each sample's label by `p` (the rest spread evenly)."""
    out = np.full((len(labels), classes), (1 - p) / (classes - 1))
    out[np.arange(len(labels)), labels] = p
    return out


def test_short_segments_take_the_likelier_neighbours_label():
    from tools.inference import merge_short

    a = np.array([0, 0, 0, 1, 2, 2, 2])
    probs = one_hot_probs(a)
    # The neighbour whose class has more probability over the short segment wins...
    probs[3, 2] = 0.25
    assert merge_short(a, probs, 2).tolist() == [0, 0, 0, 2, 2, 2, 2]
    probs[3, 0] = 0.3
    assert merge_short(a, probs, 2).tolist() == [0, 0, 0, 0, 2, 2, 2]
    # ...the left one of equals; the input is not changed.
    probs[3, 0] = probs[3, 2]
    assert merge_short(a, probs, 2).tolist() == [0, 0, 0, 0, 2, 2, 2] and a.tolist() == [0, 0, 0, 1, 2, 2, 2]
    # Shortest first: the 1-sample segment joins its neighbour before the 2-sample ones are
    # looked at; then the earlier of the two short ones, at the trial's start, joins the only
    # neighbour it has, and the last one its left neighbour.
    b = np.array([0, 0, 1, 3, 3, 2, 2, 2, 3, 3])
    pb = one_hot_probs(b)
    pb[2, 3] = 0.2  # the 1 goes right, to the 3s
    assert merge_short(b, pb, 3).tolist() == [3, 3, 3, 3, 3, 2, 2, 2, 2, 2]
    pb[2, 0] = 0.3  # now left, to the 0s; the 3s after them, with equal sums for 0 and 2, go left too
    assert merge_short(b, pb, 3).tolist() == [0, 0, 0, 0, 0, 2, 2, 2, 2, 2]
    # The trial's ends have one neighbour each; a segment that is the whole trial stays.
    c = np.array([1, 0, 0, 0, 0, 2])
    assert merge_short(c, one_hot_probs(c), 2).tolist() == [0] * 6
    assert merge_short(np.array([1, 1]), one_hot_probs([1, 1]), 5).tolist() == [1, 1]
    # The earliest of equally short segments goes first: the first, which takes its one neighbour.
    assert merge_short(np.array([0, 1]), one_hot_probs([0, 1]), 5).tolist() == [1, 1]
    # Where the order decides: earliest first, the 1 goes to the 2s and nothing short is left;
    # latest first would have sent the 2 to the 1s.
    e = np.array([0, 0, 0, 1, 2, 3, 3, 3])
    pe = one_hot_probs(e)
    pe[3, 2], pe[4, 1] = 0.2, 0.2
    assert merge_short(e, pe, 2).tolist() == [0, 0, 0, 2, 2, 3, 3, 3]
    # 0 and 1 leave the labels as they are.
    rng = np.random.default_rng(0)
    d = rng.integers(4, size=50)
    assert merge_short(d, one_hot_probs(d), 0).tolist() == merge_short(d, one_hot_probs(d), 1).tolist() == d.tolist()
    # On random labels no short segment is left.
    out = merge_short(d, rng.dirichlet(np.ones(4), size=50), 4)
    starts = np.flatnonzero(np.r_[True, out[1:] != out[:-1]])
    assert np.diff(np.r_[starts, 50]).min() >= 4


def test_the_engines_merge_fixture_is_what_the_tool_merges_now(tmp_path):
    """tests/golden.rs holds the engine's merge to tests/fixtures/merge_short.golden.safetensors;
    this holds that file to the tool's rule as it is, so a change to either shows."""
    from pathlib import Path

    from safetensors.numpy import load_file

    from tools.golden import MERGE_CASE, MERGES, write_merge_case
    from tools.inference import merge_short

    kept = load_file(str(Path(__file__).resolve().parents[2] / "tests" / "fixtures" / f"{MERGE_CASE}.golden.safetensors"))
    assert sorted(kept) == sorted(["input.labels", "input.probs"] + [f"out.min{n}" for n in MERGES])
    # The kept inputs, not fresh ones: NumPy's random streams may change between its versions.
    labels, probs = kept["input.labels"].astype(np.int64), kept["input.probs"].astype(np.float64)
    for n in MERGES:
        np.testing.assert_array_equal(merge_short(labels, probs, n), kept[f"out.min{n}"], err_msg=f"min_segment {n}")
    # The writer makes such a file, with ties of probability sums in it (quarters add exactly).
    write_merge_case(tmp_path)
    fresh = load_file(str(tmp_path / f"{MERGE_CASE}.golden.safetensors"))
    assert sorted(fresh) == sorted(kept) and np.all(fresh["input.probs"] * 4 == np.round(fresh["input.probs"] * 4))


def test_min_segment_is_an_inference_field_scored_from_its_twins_weights(monkeypatch):
    import tools.fold_runs as fr
    import tools.inference as inf
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_16, WINNER_8

    t, cpu = synthetic_trials(t=48)[0], torch.device("cpu")
    # Models whose logits flicker between classes (random small models all give one label):
    # member m gives the logits of `flicker[m]`, 16 samples at stride 3.
    rng = np.random.default_rng(1)
    flicker = [rng.normal(size=(16, 5)) * 3 for _ in range(3)]
    monkeypatch.setattr(inf, "predict", lambda m, trial, norm, device: (flicker[m].argmax(axis=1), flicker[m].astype(np.float32)))
    softmax = [torch.softmax(torch.from_numpy(f.astype(np.float32)).double(), dim=1).numpy() for f in flicker]
    # A single model's labels are merged on its own probabilities, before the upsampling...
    merged = inf.merge_short(flicker[0].argmax(axis=1), softmax[0], 4)
    assert not np.array_equal(merged, flicker[0].argmax(axis=1))
    assert np.array_equal(inf.predict_rows(0, t, None, cpu, 3, "hold", 4), np.repeat(merged, 3)[:48])
    assert np.array_equal(inf.predict_rows(0, t, None, cpu, 3, "hold"), np.repeat(flicker[0].argmax(axis=1), 3)[:48])
    # ...an ensemble's on its members' mean.
    mean = np.mean(softmax, axis=0)
    assert np.array_equal(inf.predict_rows([0, 1, 2], t, None, cpu, 3, "nearest", 4), inf.nearest(inf.merge_short(mean.argmax(axis=1), mean, 4), 3, 48))
    with pytest.raises(ValueError, match="min_segment merges"):
        inf.predict_rows(0, t, None, cpu, 3, "phases", 4)
    for bad in (-1, 101, 3.0):
        with pytest.raises(ValueError, match="min_segment must be an integer from 0 to 100"):
            Recipe(name="x", min_segment=bad)
    # 1, like 0, merges nothing, so it goes with anything.
    Recipe(name="x", sample_stride=3, upsample="phases", min_segment=1)
    with pytest.raises(ValueError, match="not for a zero-delay stage"):
        Stage(PAPER, (dataclasses.replace(PAPER, name="m", min_segment=3),), zero_delay=True)
    with pytest.raises(ValueError, match="min_segment merges"):
        Recipe(name="x", sample_stride=3, upsample="phases", min_segment=3)
    # Training does not see it: an ensemble or a single model with it is scored from the weights
    # of the declared single model without it.
    single, ensemble = STAGE_16
    merged = dataclasses.replace(ensemble, name="m", min_segment=3)
    assert merged.training() == ensemble.training() and training_twin(merged) is single
    assert training_twin(dataclasses.replace(single, name="m1", min_segment=3)) is single
    # A single model's twin is the one it merges, even where that one is scored from another's
    # weights; the weights themselves are those of the runs at the end of that chain.
    from tools.recipe_index import trained_as
    from tools.search_offline import WINNER_7

    merging8 = dataclasses.replace(WINNER_8, name="m2", min_segment=3)
    assert training_twin(merging8) is WINNER_8 and training_twin(WINNER_8) is WINNER_7
    assert trained_as(merging8) is WINNER_7 and trained_as(single) is single and trained_as(WINNER_7) is WINNER_7
    # It needs the whole trial's labels: a causal row or default refuses it before training.
    for run in (lambda: fr.run_fold(None, 1, "mrgnet", 0, cpu, None, None, causal=True, recipe=dataclasses.replace(single, name="m1", upsample="hold", min_segment=3)),
                lambda: fr.train_all_trials(None, None, 0, cpu, dataclasses.replace(single, name="m1", upsample="hold", min_segment=3), causal=True)):
        with pytest.raises(ValueError, match="offline models only"):
            run()


def test_an_ensemble_is_scored_from_its_members_runs_on_the_stages_seeds(tmp_path, monkeypatch):
    import json

    import tools.fold_runs as fr
    from tools.recipe_index import training_twin
    from tools.search_offline import STAGE_10, WINNER_7, WINNER_8

    # An ensemble of stage 8's winner, which is itself scored from stage 7's weights.
    ensemble = dataclasses.replace(WINNER_8, name="x3", members=3)
    assert training_twin(ensemble) is WINNER_8 and training_twin(WINNER_8) is WINNER_7
    with pytest.raises(ValueError, match="no declared single model"):
        training_twin(dataclasses.replace(ensemble, lr=1.0))
    # With seeds 0 to 2 the ensemble is scored once a fold, from the single models' three runs.
    stage = Stage(WINNER_8, (ensemble,), features="unseen", seeds=(0, 1, 2))
    assert stage.seeds_of(WINNER_8) == (0, 1, 2) and stage.seeds_of(ensemble) == (0,)
    with pytest.raises(ValueError, match="no ensemble of 3 members"):
        Stage(WINNER_8, (ensemble,), features="unseen")
    assert all(r.members == 1 for r in STAGE_10)

    monkeypatch.setattr(fr.jigsaws, "load_fold", lambda root, split, vocab, features_split=None, **kw: (synthetic_trials(n=8, t=48), [], []))
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    real, trained = fr.train_and_score, []

    def small(cfg, train, scored, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        trained.append((recipe.name, seed))
        return real(ModelConfig(**SMALL), train, scored, norm, seed, device, dataclasses.replace(recipe, epochs=1), skipped, log, checkpoint, **kw)

    monkeypatch.setattr(fr, "train_and_score", small)
    torch.set_num_threads(1)
    results, runs, cpu = tmp_path / "results", tmp_path / "runs", torch.device("cpu")
    kw = dict(results=results, runs=runs, log=lambda _: None, features="unseen")
    rec = fr.tune_fold(tmp_path, 1, "mrgnet", ensemble, 0, cpu, **kw)
    assert trained == [(WINNER_7.name, s) for s in range(3)]
    singles = [json.loads(fr.tune_path(results, "mrgnet", WINNER_8, 1, s, "unseen").read_text()) for s in range(3)]
    assert rec["seed"] == 0 and rec["weights_of"]["member_seeds"] == [0, 1, 2] and rec["weights_of"]["reproduces_record"]
    assert rec["train_seconds"] == round(sum(r["train_seconds"] for r in singles), 1) and rec["recipe"]["members"] == 3
    # The members' weights, loaded again, give the record's scores; they differ from each member's.
    loaded = [fr.export.load(runs / "validation" / f) for f in rec["weights_of"]["files"]]
    val = [t for t in synthetic_trials(n=8, t=48) if user_of(t.name) == "C"]
    assert fr.score([m for m, _ in loaded], val, loaded[0][1]["normalisation"], cpu, 3, "nearest") == rec["trials"]
    assert any(r["trials"] != rec["trials"] for r in singles)
    # Scored again: nothing trains again, and the members' own records stay as they were (a
    # mark in one must survive), although they are scored from another's weights.
    single = fr.tune_path(results, "mrgnet", WINNER_8, 1, 1, "unseen")
    single.write_text(json.dumps(json.loads(single.read_text()) | {"mark": 1}))
    fr.tune_path(results, "mrgnet", ensemble, 1, 0, "unseen").unlink()
    assert fr.tune_fold(tmp_path, 1, "mrgnet", ensemble, 0, cpu, **kw)["trials"] == rec["trials"] and len(trained) == 3
    assert json.loads(single.read_text())["mark"] == 1
    with pytest.raises(ValueError, match="an ensemble must be an offline or zero-delay model"):
        fr.train_all_trials(tmp_path, tmp_path / "w.safetensors", 0, cpu, dataclasses.replace(ensemble, upsample="hold"), causal=True)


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


def test_arm_inputs_by_hand(tmp_path):
    from tools import export
    from tools.train import arm_inputs

    row = np.arange(76, dtype=np.float64)[None].repeat(2, axis=0)
    # The identity rotation, so the Euler angles are 0.
    row[:, 41:50] = np.eye(3).ravel()
    a = jigsaws.arm_features(row, jigsaws.SLAVE_LEFT, "matrix")
    assert a.shape == (2, 19) and np.array_equal(a[0], row[0, 38:57])
    e = jigsaws.arm_features(row, jigsaws.SLAVE_LEFT, "euler")
    assert e.shape == (2, 13) and np.array_equal(e[0], np.r_[38, 39, 40, 0, 0, 0, 50, 51, 52, 53, 54, 55, 56])
    n = jigsaws.arm_features(row, jigsaws.SLAVE_RIGHT, "no_rotation")
    assert n.shape == (2, 7) and n[0].tolist() == [57, 58, 59, 69, 70, 71, 75]
    with pytest.raises(ValueError, match="arm inputs must be one of"):
        jigsaws.arm_features(row, jigsaws.SLAVE_LEFT, "quaternion")
    with pytest.raises(ValueError, match="arm_inputs 'matrix' with arm_dim 13"):
        ModelConfig(arm_inputs="matrix")
    # A recipe's arm inputs set the model's, and the weights file says so (format 4).
    trials = [dataclasses.replace(t, left=np.tile(t.left, (1, 2))[:, :19], right=np.tile(t.right, (1, 2))[:, :19]) for t in synthetic_trials()]
    norm = jigsaws.normalisation(trials)
    assert len(norm["left_mean"]) == 19 and arm_inputs(trials[0], norm)[0].shape == (24, 19)
    got = train_model(ModelConfig(**SMALL), trials, norm, 0, torch.device("cpu"), Recipe(name="m", epochs=1, arm_inputs="matrix"), log=lambda _: None).model
    assert got.cfg.arm_inputs == "matrix" and got.cfg.arm_dim == 19
    export.save(got, tmp_path / "m.safetensors", ["G1", "G2", "G3", "G4", "G5"], norm, sample_stride=3, upsample="nearest")
    cfg = export.read_config(tmp_path / "m.safetensors")
    assert cfg["version"] == 4 and cfg["model"]["arm_inputs"] == "matrix" and export.upsample(cfg) == "nearest"
    assert cfg["kinematics"]["inputs"].startswith("position(3) rotation_matrix_row_major(9)")
    export.save(got, tmp_path / "h.safetensors", ["G1", "G2", "G3", "G4", "G5"], norm)
    assert export.upsample(export.read_config(tmp_path / "h.safetensors")) == "hold"


def test_centred_arm_inputs_take_the_trials_mean_pose_off(tmp_path):
    import json

    from safetensors.torch import save_file

    from tools import export

    rng = np.random.default_rng(0)
    rows = rng.normal(size=(5, 76))
    c = jigsaws.arm_features(rows, jigsaws.SLAVE_RIGHT, "matrix_centred")
    raw = rows[:, 57:76]
    # Position and rotation lose their mean over the rows; velocities and gripper stay as read.
    assert np.allclose(c[:, :12], raw[:, :12] - raw[:, :12].mean(axis=0)) and np.allclose(c[:, :12].mean(axis=0), 0)
    assert np.array_equal(c[:, 12:], raw[:, 12:])
    with pytest.raises(ValueError, match="offline models only"):
        ModelConfig(arm_inputs="matrix_centred", arm_dim=19, causal=True)
    # The engine centres too, from format 6 on; an older version with it is refused.
    cfg = ModelConfig(arm_inputs="matrix_centred", arm_dim=19, **SMALL)
    norm = {f"{a}_{s}": [0.0 if s == "mean" else 1.0] * 19 for a in ("left", "right") for s in ("mean", "std")}
    export.save(MRGNet(cfg), tmp_path / "c.safetensors", ["G1", "G2", "G3", "G4", "G5"], norm)
    assert export.read_config(tmp_path / "c.safetensors")["version"] == 6
    meta = json.loads(export.metadata(cfg, ["G1", "G2", "G3", "G4", "G5"], norm)["mrgnet"])
    meta["version"] = 5
    path = tmp_path / "old.safetensors"
    save_file({"x": torch.zeros(1)}, str(path), metadata={"mrgnet": json.dumps(meta)})
    with pytest.raises(ValueError, match="'matrix_centred' needs format version 6"):
        export.read_config(path)
    meta["version"], meta["model"]["causal"] = 6, True
    save_file({"x": torch.zeros(1)}, str(path), metadata={"mrgnet": json.dumps(meta)})
    with pytest.raises(ValueError, match="offline models only; this one is causal"):
        export.read_config(path)


def test_pose_spread_sets_users_offsets_against_the_spread_within_a_user():
    rng = np.random.default_rng(1)
    trials = []
    # R11: user C holds the instrument turned by 4 on average; each trial of a user by 2 more or less.
    for user, offsets in (("B", (-2.0, 2.0)), ("C", (2.0, 6.0))):
        for k, offset in enumerate(offsets):
            arm = rng.normal(size=(2000, 19))
            arm[:, 3] += offset
            trials.append(jigsaws.Trial(f"Suturing_{user}00{k}", np.arange(2000), np.zeros((2000, 1)), arm, arm, np.zeros(2000, np.int64)))
    ratio = jigsaws.pose_spread(trials)["left"]
    # Users' means 0 and 4: std 2 over users, against sqrt(1 + 4) within each (by trial it
    # would be 2.8 against 1).
    assert abs(ratio[3] - 2 / 5**0.5) < 0.05 and (np.delete(ratio, 3) < 0.1).all()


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


def test_the_prior_adjustment_shifts_each_logit_by_the_log_of_its_class_share():
    from tools.train import adjust_priors, class_prior

    trials = synthetic_trials(n=2, t=8)
    trials[1] = dataclasses.replace(trials[1], labels=np.zeros(8, dtype=np.int64))
    # Classes 0..3 over 16 frames: 0 has 2 + 8, the others 2 each; class 4 none, so add-one.
    prior = class_prior(trials, 5)
    np.testing.assert_allclose(prior, np.array([11, 3, 3, 3, 1]) / 21)
    torch.manual_seed(0)
    model = MRGNet(ModelConfig(**SMALL)).eval()
    bias = model.fc.bias.detach().clone()
    (adjusted,) = adjust_priors([model], prior, 0.5)
    t = trials[0]
    with torch.no_grad():
        args = (torch.from_numpy(t.video)[None], torch.randn(1, 8, 13), torch.randn(1, 8, 13))
        before, after = model(*args), adjusted(*args)
    torch.testing.assert_close(after - before, -0.5 * torch.from_numpy(np.log(prior)).float().expand_as(before))
    # The model handed in is unchanged: its twin's record is scored from it as it was.
    assert torch.equal(model.fc.bias, bias)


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


def test_a_time_stretch_trains_each_trial_at_its_own_speed_and_repeats(monkeypatch):
    import tools.train as tr

    trials = synthetic_trials(t=60)
    norm = jigsaws.normalisation(trials)
    cfg = ModelConfig(**SMALL)
    r = Recipe(name="ts", epochs=4, batch_size=2, sample_stride=3, time_stretch=0.25)
    torch.set_num_threads(1)
    seen, batches = [], []
    real = tr.accumulate_batch
    monkeypatch.setattr(tr, "accumulate_batch", lambda model, batch, *a: seen.extend(t.frames // 3 for t in batch) or batches.extend(batch) or real(model, batch, *a))
    a = tr.train_model(cfg, trials, norm, 2, torch.device("cpu"), r, log=lambda _: None).model
    assert len(seen) == 16
    # Every array of a stretched trial is taken at the same rows of the whole trial.
    whole = {t.name: t for t in trials}
    for t in batches:
        rows = t.frames // 3
        full = whole[t.name]
        assert np.array_equal(t.labels, full.labels[rows]) and np.array_equal(t.video, full.video[rows])
        assert np.array_equal(t.left, full.left[rows]) and np.array_equal(t.right, full.right[rows])
    for rows in seen:
        gaps = np.diff(rows)
        # One step, 2.25 to 3.75 rows, floored: every gap is the step's floor or ceiling, and
        # the samples run to the trial's end.
        assert gaps.min() >= 2 and gaps.max() <= 4 and gaps.max() - gaps.min() <= 1, gaps
        assert 0 <= rows[0] < 4 and rows[-1] >= 60 - 4
    # The trials' speeds differ over the epochs (their sample counts, 60 rows at 2.25 to 3.75).
    assert len({len(rows) for rows in seen}) > 3 and all(16 <= len(rows) <= 27 for rows in seen)
    b = tr.train_model(cfg, trials, norm, 2, torch.device("cpu"), r, log=lambda _: None).model
    for (name, p), q in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(p, q), name
    plain = tr.train_model(cfg, trials, norm, 2, torch.device("cpu"), dataclasses.replace(r, time_stretch=0.0), log=lambda _: None).model
    assert not torch.equal(plain.fc.weight, a.fc.weight)


def test_a_stretch_of_a_short_trial_keeps_a_sample():
    from tools.train import stretched

    one = synthetic_trials(n=1, t=4)[0].take(np.arange(1))
    rng = np.random.default_rng(0)
    assert len(one.labels) == 1 and all(len(stretched(one, 3, 0.5, rng).labels) == 1 for _ in range(50))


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


def test_a_speeds_rows_are_the_stretchs_from_row_zero_and_each_sample_takes_the_nearest():
    from tools.inference import nearest_samples, speed_rows

    assert speed_rows(10, 2.25).tolist() == [0, 2, 4, 6, 9] and speed_rows(10, 3.0).tolist() == [0, 3, 6, 9]
    assert speed_rows(10, 3.75).tolist() == [0, 3, 7] and speed_rows(1, 3.75).tolist() == [0]
    taken = np.array([0, 3, 7])
    # 5 is 2 from 3 and from 7: the later; 9 is past the last.
    assert nearest_samples(taken, np.array([0, 1, 2, 5, 6, 9])).tolist() == [0, 0, 1, 2, 2, 2]


def test_speeds_average_each_members_runs_at_each_speed_before_the_merge():
    from tools.inference import merge_short, nearest, predict, predict_ensemble, predict_rows, speed_probs

    trials = synthetic_trials(t=48)
    norm = jigsaws.normalisation(trials)
    cpu, t = torch.device("cpu"), trials[0]
    members = []
    for seed in range(2):
        torch.manual_seed(seed)
        members.append(MRGNet(ModelConfig(**SMALL)))
    # Speed 1 alone is the ensemble as it was.
    assert np.array_equal(speed_probs(members, t, norm, cpu, 3, (1.0,)), predict_ensemble(members, t.every(3), norm, cpu)[1])
    own = np.arange(0, 48, 3)
    # By hand: at 0.75 the samples are rows 0, 2, 4, 6, 9, ... (2.25 apart); own sample 3 (row 9)
    # takes row 9's, own sample 1 (row 3) row 4's (as near as 2, the later).
    runs = []
    for m in members:
        for rows in (np.floor(np.arange(0, 48, 2.25)).astype(int), own, np.floor(np.arange(0, 48, 3.75)).astype(int)):
            p = torch.softmax(torch.from_numpy(predict(m, t.take(rows), norm, cpu)[1]).double(), dim=1).numpy()
            near = np.array([max(np.flatnonzero(np.abs(rows - r) == np.abs(rows - r).min())) for r in own])
            runs.append(p[near])
    mean = np.mean(runs, axis=0)
    got = speed_probs(members, t, norm, cpu, 3, (0.75, 1.0, 1.25))
    assert np.allclose(got, mean, atol=1e-12) and not np.allclose(got, speed_probs(members, t, norm, cpu, 3, (1.0,)))
    assert np.array_equal(predict_rows(members, t, norm, cpu, 3, "nearest", 3, (0.75, 1.0, 1.25)), nearest(merge_short(mean.argmax(axis=1), mean, 3), 3, 48))
    with pytest.raises(ValueError, match="first phase only"):
        predict_rows(members[0], t, norm, cpu, 3, "phases", 0, (1.0, 1.25))

