"""A look-ahead inside the model (`ModelConfig.future`, recipe field `future`): output t is
trained on label t - future, sample j is labelled from output j + future (the last ones from the
last output), and no label reads input after its own sample's look-ahead."""

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import tools.inference as inf
import tools.train as tr
from tools.jigsaws import Trial
from tools.model import MAX_FUTURE, ModelConfig, MRGNet
from tools.recipe import Recipe
from tools.recipe_index import trained_as, training_twin
from tools.search_live import AHEAD_CANDIDATES, AHEAD_INCUMBENTS, AHEAD_TRAIN, LIVE_WINNER_1, SEARCHES

SMALL = dict(variant="pure_kin", hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5, arm_inputs="matrix", arm_dim=19)
NORM = {"left_mean": [0.0] * 19, "left_std": [1.0] * 19, "right_mean": [0.0] * 19, "right_std": [1.0] * 19}


def trial(t: int, seed: int = 0) -> Trial:
    rng = np.random.default_rng(seed)
    arm = lambda: rng.standard_normal((t, 19)).astype(np.float32)  # noqa: E731
    return Trial("S_T001", np.arange(t) * 3, rng.standard_normal((t, 12)).astype(np.float32), arm(), arm(), rng.integers(0, 5, t))


def model(future: int) -> MRGNet:
    torch.manual_seed(3)
    return MRGNet(ModelConfig(causal=True, zero_delay=True, future=future, **SMALL)).eval()


def test_targets_are_the_labels_future_steps_back_and_none_past_the_end():
    labels = torch.tensor([[1, 2, 3, 4, 0, -100, -100]])
    got = tr.shifted(labels, torch.tensor([5]), 2)
    assert got.tolist() == [[-100, -100, 1, 2, 3, -100, -100]]
    assert tr.shifted(labels, torch.tensor([5]), 0) is labels


def test_the_loss_pairs_output_t_with_label_t_less_future():
    m, x = model(3), trial(40)
    m.train()
    torch.manual_seed(0)
    tr.accumulate_batch(m, [x], torch.ones(5), Recipe(), NORM, "cpu")
    got = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    torch.manual_seed(0)
    b = tr.batch_tensors([x], NORM, "cpu")
    logits = m(b["video"], b["left"], b["right"], b["lengths"])[0, :40]
    F.cross_entropy(logits[3:], torch.from_numpy(x.labels[:-3])).backward()
    for g, p in zip(got, m.parameters()):
        torch.testing.assert_close(g, p.grad)


def test_sample_j_takes_output_j_plus_future_and_the_last_the_last():
    plain, ahead = model(0), model(4)
    ahead.load_state_dict(plain.state_dict())
    x = trial(30)
    _, lp = inf.predict(plain, x, NORM, "cpu")
    labels, la = inf.predict(ahead, x, NORM, "cpu")
    np.testing.assert_array_equal(la[:26], lp[4:])
    np.testing.assert_array_equal(la[26:], np.repeat(lp[-1:], 4, axis=0))
    np.testing.assert_array_equal(labels, la.argmax(axis=1))


def test_no_label_reads_input_after_its_look_ahead():
    m, x = model(2), trial(33)
    base = inf.predict(m, x, NORM, "cpu")[1]
    for j in (0, 5, 17, 28):
        y = dataclasses.replace(x, left=x.left.copy(), video=x.video.copy())
        y.left[j + 3 :] += 4
        moved = inf.predict(m, y, NORM, "cpu")[1]
        np.testing.assert_array_equal(moved[: j + 1], base[: j + 1])
        assert not np.allclose(moved[j + 1 : 30], base[j + 1 : 30])


@pytest.mark.parametrize("bad", [dict(future=-1), dict(future=MAX_FUTURE + 1), dict(future=2.0), dict(future=2, zero_delay=False)])
def test_a_bad_look_ahead_is_refused(bad):
    kw = dict(causal=True, zero_delay=True, **SMALL) | bad
    with pytest.raises(ValueError, match="future"):
        ModelConfig(**kw)
    if "zero_delay" not in bad:
        with pytest.raises(ValueError, match="future"):
            Recipe(name="x", future=bad["future"])


def test_records_and_files_without_a_look_ahead_read_as_before():
    assert "future" not in ModelConfig().to_dict() and "future" not in Recipe().to_dict()
    assert ModelConfig(causal=True, zero_delay=True, future=3).to_dict()["future"] == 3
    assert AHEAD_TRAIN.to_dict()["future"] == 3 and "future" in AHEAD_TRAIN.training()


def test_the_look_ahead_search_is_declared_whole():
    assert AHEAD_TRAIN == dataclasses.replace(LIVE_WINNER_1, name=AHEAD_TRAIN.name, future=3)
    for name, variant in (("live-ahead-kin", "pure_kin"), ("live-ahead-mrgnet", "mrgnet")):
        (stage,) = SEARCHES[name]
        assert stage.variant == variant and stage.zero_delay and stage.features == "unseen" and stage.seeds == (0,)
        assert stage.incumbent.name == AHEAD_INCUMBENTS[variant] and stage.incumbent.lookahead == 3
        assert stage.candidates == AHEAD_CANDIDATES
    assert [r.hold_margin for r in AHEAD_CANDIDATES] == [0.0, 0.1, 0.2, 0.4]
    # A margin adds no delay, and is scored from the look-ahead model's weights.
    assert all(r.lookahead == 0 and r.hold_window == 0 for r in AHEAD_CANDIDATES)
    assert all(trained_as(r) is AHEAD_TRAIN for r in AHEAD_CANDIDATES) and training_twin(AHEAD_TRAIN) is AHEAD_TRAIN


def test_a_look_ahead_model_is_written_in_format_10_its_filters_delays_counting_it(tmp_path):
    from tools import export

    m = model(3)
    path = tmp_path / "ahead.safetensors"
    export.save(m, path, [f"G{i}" for i in range(5)], NORM, sample_stride=3, delays=((0, 0, 0.2), (1, 0, 0.1)))
    cfg = export.read_config(path)
    assert cfg["version"] == 10 and cfg["model"]["future"] == 3
    assert [d["seconds"] for d in cfg["delays"]] == [pytest.approx(0.9), pytest.approx(1.2)]
    members, _ = export.load_members(path)
    assert members[0].cfg.future == 3
    # Without a look-ahead, a file is what it was.
    export.save(model(0), path, [f"G{i}" for i in range(5)], NORM, sample_stride=3, delays=((0, 0, 0.2),))
    cfg = export.read_config(path)
    assert cfg["version"] == 9 and "future" not in cfg["model"] and cfg["delays"][0]["seconds"] == 0
    assert "is 0.9 s" in export.delays_problem([{"seconds": 0, "lookahead": 0, "window": 0, "margin": 0}], True, 1, "hold", stride=3, future=3)
