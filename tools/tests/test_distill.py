"""Distillation from an offline teacher (recipe field `distill_weight`, tools/distill.py)."""

import dataclasses
import hashlib
import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from tools import distill, jigsaws
from tools.model import ModelConfig, MRGNet
from tools.recipe import PAPER, Recipe
from tools.tests.synthetic import SMALL


def matrix_trials(n=8, t=48, seed=0):
    """Synthetic trials of four users with the 19 arm inputs the live recipes take."""
    rng = np.random.default_rng(seed)
    arm = lambda: rng.standard_normal((t, jigsaws.ARM_INPUTS["matrix"]))  # noqa: E731
    return [jigsaws.Trial(f"Suturing_{'BCDE'[i % 4]}00{i}", np.arange(t) * 3, rng.standard_normal((t, 12)).astype(np.float32), arm(), arm(), np.arange(t) * 4 // t)
            for i in range(n)]


def test_the_recipe_fields_go_together_and_old_keys_read_the_same():
    assert "distill_weight" not in PAPER.to_dict() and "teacher" not in PAPER.training()
    kd = Recipe(name="kd", distill_weight=0.5, teacher="paper")
    assert kd.training()["distill_weight"] == 0.5 and kd.training()["teacher"] == "paper" and kd.training()["distill_temperature"] == 2.0
    assert Recipe(**kd.to_dict()) == kd
    for bad, says in [(dict(distill_weight=0.5), "a teacher"), (dict(teacher="paper"), "a teacher"), (dict(teacher_variant="mrgnet"), "a teacher"),
                      (dict(distill_weight=1.0, teacher="paper"), "distill_weight must be in .0, 1."), (dict(distill_weight=0.5, teacher="paper", distill_temperature=0.0), "temperature positive"),
                      (dict(distill_weight=0.5, teacher="paper", teacher_variant="resnet"), "teacher_variant must be one of"),
                      (dict(distill_weight=0.5, teacher="paper", future=2), "a look-ahead")]:
        with pytest.raises(ValueError, match=says):
            Recipe(name="bad", **bad)


def test_the_distillation_loss_by_hand():
    rng = np.random.default_rng(1)
    student = torch.tensor(rng.standard_normal((6, 5)), dtype=torch.float32)
    teacher = rng.standard_normal((6, 5)).astype(np.float32)
    trial = dataclasses.replace(matrix_trials(1, 6)[0], teacher=teacher)
    t = 2.0
    q = np.exp(teacher / t) / np.exp(teacher / t).sum(1, keepdims=True)
    p = np.exp(student.numpy() / t) / np.exp(student.numpy() / t).sum(1, keepdims=True)
    by_hand = (q * (np.log(q) - np.log(p))).sum() * t * t
    from tools.train import distill_loss

    assert float(distill_loss(student, trial, t, "cpu")) == pytest.approx(by_hand, rel=1e-5)
    # Nothing to learn from a teacher that says what the model says.
    assert float(distill_loss(torch.from_numpy(teacher), trial, t, "cpu")) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="carry their teacher's logits"):
        distill_loss(student, matrix_trials(1, 6)[0], t, "cpu")
    with pytest.raises(ValueError, match="must be finite, one row per model output"):
        distill_loss(student[:5], trial, t, "cpu")
    teacher[2, 1] = np.nan
    with pytest.raises(ValueError, match="must be finite"):
        distill_loss(student, trial, t, "cpu")


def test_the_loss_mixes_the_labels_and_the_teacher_by_the_weight():
    from tools.train import accumulate_batch

    torch.manual_seed(0)
    # Eval mode, so that no dropout draws differ between the runs compared.
    model = MRGNet(ModelConfig(**SMALL, arm_inputs="matrix", arm_dim=19)).eval()
    trials = matrix_trials(2, 16)
    norm = jigsaws.normalisation(trials)
    ones = torch.ones(5)
    with torch.no_grad():
        from tools.train import batch_tensors

        own = [model(**{k: batch_tensors([t], norm, "cpu")[k] for k in ("video", "left", "right", "lengths")})[0, :16].numpy() for t in trials]
    plain = accumulate_batch(model, trials, ones, Recipe(name="ce"), norm, "cpu")
    kd = Recipe(name="kd", distill_weight=0.25, teacher="paper")
    # A teacher that agrees with the model adds nothing: the loss is (1 - w) times the labels'.
    same = accumulate_batch(model, [dataclasses.replace(t, teacher=o) for t, o in zip(trials, own)], ones, kd, norm, "cpu")
    assert same == pytest.approx(0.75 * plain, rel=1e-5)
    # One that disagrees adds its KL divergence, mean over the batch's samples.
    other = [np.roll(o, 1, axis=1) for o in own]
    from tools.train import distill_loss

    kl = sum(float(distill_loss(torch.from_numpy(o), dataclasses.replace(t, teacher=x), 2.0, "cpu")) for o, t, x in zip(own, trials, other)) / 32
    assert accumulate_batch(model, [dataclasses.replace(t, teacher=x) for t, x in zip(trials, other)], ones, kd, norm, "cpu") == pytest.approx(0.75 * plain + 0.25 * kl, rel=1e-4)


def test_the_teachers_logits_cover_every_sample_from_its_phases():
    from tools.inference import predict

    torch.manual_seed(0)
    model = MRGNet(ModelConfig(**SMALL, arm_inputs="matrix", arm_dim=19)).eval()
    (trial,) = matrix_trials(1, 47)
    norm = jigsaws.normalisation([trial])
    got = distill.teacher_logits(model, trial, norm, "cpu", 3)
    assert got.shape == (47, 5) and np.isfinite(got).all()
    for p in range(3):
        np.testing.assert_array_equal(got[p::3], predict(model, trial.every(3, p), norm, "cpu")[1])
    np.testing.assert_array_equal(distill.teacher_logits(model, trial, norm, "cpu", 1), predict(model, trial, norm, "cpu")[1])
    # A trial's samples carry their teacher's rows wherever they are taken.
    taught = dataclasses.replace(trial, teacher=got)
    np.testing.assert_array_equal(taught.every(3, 1).teacher, got[1::3])
    np.testing.assert_array_equal(taught.take(np.array([4, 4, 9])).teacher, got[[4, 4, 9]])


def test_a_teacher_must_be_a_declared_single_offline_trained_model():
    from tools.search_live import LIVE_5_TEACHER, LIVE_5_TRAIN

    kin, mrg = LIVE_5_TRAIN
    assert distill.teacher_of(kin, "pure_kin") == (LIVE_5_TEACHER, "pure_kin")
    assert distill.teacher_of(mrg, "pure_kin") == (LIVE_5_TEACHER, "mrgnet")
    with pytest.raises(ValueError, match="unknown recipe"):
        distill.teacher_of(dataclasses.replace(kin, teacher="nobody"), "pure_kin")
    with pytest.raises(ValueError, match="must be a single model"):
        distill.teacher_of(dataclasses.replace(kin, teacher=f"{LIVE_5_TEACHER.name.replace('_stretch25', '_x3_stretch25')}"), "pure_kin")
    with pytest.raises(ValueError, match="takes arm inputs matrix, the student euler"):
        distill.teacher_of(dataclasses.replace(kin, arm_inputs="euler"), "pure_kin")


def test_a_distilled_validation_run_trains_its_teacher_first_and_learns_from_it(tmp_path, monkeypatch):
    import tools.fold_runs as fr
    from tools.search_live import LIVE_5_TEACHER, LIVE_5_TRAIN

    monkeypatch.setattr(fr, "ALLOW_DIRTY", True)  # undone with the rest (conftest.py)
    monkeypatch.setattr(fr.jigsaws, "load_fold", lambda root, split, vocab, features_split=None, **kw: (matrix_trials(), [], []))
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    real = fr.train_and_score
    trained = []

    def small(cfg, train, scored, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        # A small model, one epoch, the same path.
        trained.append((recipe.name, cfg.variant, cfg.causal, all(t.teacher is not None for t in train)))
        small_cfg = ModelConfig(**SMALL | dict(variant=cfg.variant, causal=cfg.causal, zero_delay=cfg.zero_delay))
        return real(small_cfg, train, scored, norm, seed, device, dataclasses.replace(recipe, epochs=1), skipped, log, checkpoint, **kw)

    monkeypatch.setattr(fr, "train_and_score", small)
    torch.set_num_threads(1)
    kw = dict(results=tmp_path / "results", runs=tmp_path / "runs", log=lambda _: None, features="unseen")
    student = LIVE_5_TRAIN[1]  # Pure-Kin taught by MRG-Net
    rec = fr.tune_fold(tmp_path, 1, "pure_kin", student, 2, torch.device("cpu"), zero_delay=True, **kw)
    # The teacher first: offline MRG-Net, seed 0, on the same training trials, its record and weights kept.
    assert trained == [(LIVE_5_TEACHER.name, "mrgnet", False, False), (student.name, "pure_kin", True, True)]
    t_rec = json.loads(fr.tune_path(kw["results"], "mrgnet", LIVE_5_TEACHER, 1, 0, "unseen").read_text())
    t_weights = fr.validation_weights_path(kw["runs"], "mrgnet", LIVE_5_TEACHER, 1, 0, "unseen")
    assert t_weights.is_file() and t_rec["training_users"] == rec["training_users"]
    assert rec["teacher"] == {"recipe": LIVE_5_TEACHER.name, "variant": "mrgnet", "seed": 0, "file": t_weights.name, "commit": t_rec["commit"], "mean": t_rec["mean"],
                              "sha256": hashlib.sha256(t_weights.read_bytes()).hexdigest()}
    assert rec["recipe"]["distill_weight"] == 0.5 and rec["zero_delay"]
    # Another student of the same fold takes the same teacher, trained once.
    fr.tune_fold(tmp_path, 1, "pure_kin", student, 3, torch.device("cpu"), zero_delay=True, **kw)
    assert [name for name, *_ in trained].count(LIVE_5_TEACHER.name) == 1
    # An ensemble of the distilled members says whose teacher they learnt from.
    from tools.search_live import LIVE_5

    x3 = LIVE_5[0].candidates[1]
    ens = fr.tune_fold(tmp_path, 1, "pure_kin", x3, 0, torch.device("cpu"), zero_delay=True, **kw)
    assert ens["teacher"] == rec["teacher"] and ens["weights_of"]["member_seeds"] == [0, 1, 2]
    assert [name for name, *_ in trained].count(LIVE_5_TEACHER.name) == 1


def test_the_fifth_live_search_sets_each_choice_against_its_filter_on_distilled_members():
    from tools.recipe_index import get, training_twin
    from tools.search_live import LIVE_4_INCUMBENTS, LIVE_5, LIVE_5_TRAIN, LIVE_BUDGETS, LIVE_WINNER_1

    for stage, budget in zip(LIVE_5, LIVE_BUDGETS):
        assert stage.incumbent.name == LIVE_4_INCUMBENTS["pure_kin"][budget] and stage.variant == "pure_kin" and stage.zero_delay
        assert stage.features == "unseen" and stage.seeds == (0, 1, 2)
        for cand, student in zip(stage.candidates, LIVE_5_TRAIN, strict=True):
            # The incumbent's filter and member count on the distilled training, nothing else.
            changed = {k for k, v in cand.to_dict().items() if v != stage.incumbent.to_dict().get(k)}
            assert changed == {"name", "distill_weight", "distill_temperature", "teacher", "teacher_variant"}, cand
            assert training_twin(get(cand.name)) is student and stage.seeds_of(cand) == (0,)
    # Each student is the first search's winner with a teacher and nothing else.
    for student in LIVE_5_TRAIN:
        assert {k for k, v in student.to_dict().items() if v != LIVE_WINNER_1.to_dict().get(k)} == {"name", "distill_weight", "distill_temperature", "teacher", "teacher_variant"}


def test_the_fifth_search_ships_the_training_that_wins_more_budgets(monkeypatch):
    from tools import live_results
    from tools.search_live import LIVE_5, LIVE_BUDGETS

    def decide(winner_of):
        def table(title, stage, runs, text, labels):
            return [], winner_of(stage)
        monkeypatch.setattr(live_results, "stage_table", table)
        monkeypatch.setattr(live_results, "protocol_runs", lambda recs, competing, stage: {})
        lines, chosen, decided = live_results.fifth_search([])
        assert decided == any("budgets (the incumbent's training" in x for x in lines)
        return lines, chosen

    kin = {b: st.candidates[0].name for b, st in zip(LIVE_BUDGETS, LIVE_5)}
    mrg = {b: st.candidates[1].name for b, st in zip(LIVE_BUDGETS, LIVE_5)}
    # The MRG-Net teacher's students win 2 budgets, the Pure-Kin one's 1: every budget takes the
    # MRG-Net teacher's training, even those it lost.
    order = iter(["mrg", "kin", "mrg", "inc"])
    lines, chosen = decide(lambda st: {"mrg": st.candidates[1].name, "kin": st.candidates[0].name, "inc": st.incumbent.name}[next(order)])
    assert chosen == {"pure_kin": mrg} and "so the training of `live_s3_k9_kd_mrgnet` is chosen" in lines[-1]
    # A tie between the teachers goes to the earlier; a tie with the incumbent, to the incumbent.
    order = iter(["mrg", "kin", "inc", "inc"])
    assert decide(lambda st: {"mrg": st.candidates[1].name, "kin": st.candidates[0].name, "inc": st.incumbent.name}[next(order)])[1] == {}
    order = iter(["mrg", "kin", "mrg", "kin"])
    assert decide(lambda st: {"mrg": st.candidates[1].name, "kin": st.candidates[0].name}[next(order)])[1] == {"pure_kin": kin}
    # A stage undecided: no choice yet.
    assert decide(lambda st: None)[1] == {}


def test_a_shipped_live_file_takes_the_training_the_choices_train_as(monkeypatch):
    from pathlib import Path

    from tools import live_results
    from tools.recipe_index import get
    from tools.search_live import LIVE_5, LIVE_5_TRAIN, LIVE_BUDGETS, LIVE_WINNER_1

    kd = {b: st.candidates[1].name for b, st in zip(LIVE_BUDGETS, LIVE_5)}
    monkeypatch.setattr(live_results, "live_search", lambda r: ([], {"pure_kin": kd}, {"pure_kin": "live_s3_k9"}, {}, {}, {}))
    delays, members = live_results.chosen_delays(Path("results"), "pure_kin", LIVE_5_TRAIN[1])
    assert members == 3 and delays == tuple(get(kd[b]).delay for b in LIVE_BUDGETS)
    # The members were distilled: the undistilled training would ship other weights under its filters.
    with pytest.raises(ValueError, match="choices for pure_kin train as live_s3_k9_kd_mrgnet"):
        live_results.chosen_delays(Path("results"), "pure_kin", LIVE_WINNER_1)
    # Budgets of two trainings make no one file.
    monkeypatch.setattr(live_results, "live_search", lambda r: ([], {"pure_kin": kd | {0.0: LIVE_5[0].incumbent.name}}, {"pure_kin": "live_s3_k9"}, {}, {}, {}))
    with pytest.raises(ValueError, match="train as live_s3_k9, live_s3_k9_kd_mrgnet"):
        live_results.chosen_delays(Path("results"), "pure_kin", LIVE_5_TRAIN[1])


def test_an_all_trials_student_takes_its_teacher_where_an_offline_ensemble_keeps_that_member(tmp_path, monkeypatch):
    import tools.fold_runs as fr
    from tools.search_live import LIVE_5_TEACHER, LIVE_5_TRAIN

    trials = matrix_trials()
    feats = {t.name: t for t in trials}
    monkeypatch.setattr(fr.jigsaws, "load_features", lambda root, split: feats)
    monkeypatch.setattr(fr.jigsaws, "load_trial", lambda root, name, feats, vocab, arm_inputs: feats[name])
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    real = fr.train_model
    trained = []

    def small(cfg, trials, norm, seed, device, recipe, **kw):
        trained.append((recipe.name, cfg.variant, all(t.teacher is not None for t in trials)))
        return real(ModelConfig(**SMALL | dict(variant=cfg.variant, causal=cfg.causal, zero_delay=cfg.zero_delay)), trials, norm, seed, device, dataclasses.replace(recipe, epochs=1), **kw)

    monkeypatch.setattr(fr, "train_model", small)
    torch.set_num_threads(1)
    runs = tmp_path / "runs"
    fr.train_all_trials(tmp_path, tmp_path / "live.safetensors", 0, "cpu", LIVE_5_TRAIN[0], "pure_kin", True, True, runs=runs, log=lambda _: None)
    teacher = runs / f"all_trials_pure_kin@{LIVE_5_TEACHER.name}_seed0.safetensors"
    assert trained == [(LIVE_5_TEACHER.name, "pure_kin", False), (LIVE_5_TRAIN[0].name, "pure_kin", True)] and teacher.is_file()
    from tools import export

    assert export.read_config(tmp_path / "live.safetensors")["teacher"]["file"] == teacher.name
    # A second student takes it; one of another training in its place is refused.
    fr.train_all_trials(tmp_path, tmp_path / "live2.safetensors", 1, "cpu", LIVE_5_TRAIN[0], "pure_kin", True, True, runs=runs, log=lambda _: None)
    assert [n for n, *_ in trained].count(LIVE_5_TEACHER.name) == 1
    fr.train_all_trials(tmp_path, teacher, 0, "cpu", dataclasses.replace(LIVE_5_TEACHER, name="other", epochs=2), "pure_kin", runs=runs, log=lambda _: None)
    with pytest.raises(ValueError, match="not this member's training"):
        fr.train_all_trials(tmp_path, tmp_path / "live3.safetensors", 0, "cpu", LIVE_5_TRAIN[0], "pure_kin", True, True, runs=runs, log=lambda _: None)


def test_a_checkpoint_resumes_only_with_the_same_teachers_logits(tmp_path):
    from tools.train import train_model

    torch.set_num_threads(1)
    trials = matrix_trials(4, 24)
    norm = jigsaws.normalisation(trials)
    taught = [dataclasses.replace(t, teacher=np.zeros((24, 5), np.float32)) for t in trials]
    kd = Recipe(name="kd", epochs=6, distill_weight=0.5, teacher="paper", sample_stride=3, time_stretch=0.25, arm_inputs="matrix")
    cfg = ModelConfig(**SMALL)
    checkpoint = tmp_path / "run.pt"
    said = []
    unbroken = train_model(cfg, taught, norm, 0, "cpu", kd, log=said.append, checkpoint=checkpoint)
    assert checkpoint.is_file()  # after epoch 5
    again = train_model(cfg, taught, norm, 0, "cpu", kd, log=said.append, checkpoint=checkpoint)
    assert any("resumed" in s for s in said) and again.losses == unbroken.losses[5:]
    other = [dataclasses.replace(t, teacher=np.ones((24, 5), np.float32) * np.arange(5)) for t in trials]
    said.clear()
    train_model(cfg, other, norm, 0, "cpu", kd, log=said.append, checkpoint=checkpoint)
    assert any("of another run" in s for s in said)
