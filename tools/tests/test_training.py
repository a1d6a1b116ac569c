"""Training: each recipe option does what it says, repeats at a seed, and a run cut off resumes
to the same result."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from tools import jigsaws
from tools.model import ModelConfig, MRGNet
from tools.recipe import PAPER, Recipe, smoothing_loss
from tools.search_offline import WINNER_1
from tools.train import IGNORE, accumulate_batch, batch_tensors, train_model
from tools.tests.synthetic import SMALL, synthetic_trials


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
