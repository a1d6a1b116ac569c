"""Labelling and scoring a trained model: skipped samples, phases, ensembles' means, the merge of
short segments and other speeds."""

import dataclasses

import numpy as np
import pytest
import torch

from tools import jigsaws
from tools.jigsaws import user_of
from tools.model import ModelConfig, MRGNet
from tools.recipe import PAPER, Recipe, Stage
from tools.tests.synthetic import SMALL, synthetic_trials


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
