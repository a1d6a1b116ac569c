"""Records keep their predictions, `rescore` scores them again from the transcriptions alone,
training refuses uncommitted code, and the CPU pin holds losses to committed values."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tools import jigsaws, pin, predictions
from tools.metrics import METRICS_VERSION, segments, trial_metrics

FIXTURES = Path(__file__).parents[2] / "tests" / "fixtures"


def write_data(root: Path, trial: str, segs: list[tuple[int, int, str]]) -> None:
    d = root / "Suturing" / "transcriptions"
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{trial}.txt").write_text("".join(f"{a} {b} {g}\n" for a, b, g in segs))


def test_predictions_round_trip_and_rescore(tmp_path):
    vocab = ["G1", "G2", "G3"]
    frames = 30 + 3 * np.arange(40)
    truth_segs = [(30, 80, "G1"), (81, 120, "G3"), (121, 200, "G2")]
    write_data(tmp_path, "Suturing_B001", truth_segs)
    truth = jigsaws.labels_at(truth_segs, frames, vocab, "t")
    rng = np.random.default_rng(0)
    labels = np.where(rng.random(40) < 0.2, rng.integers(0, 3, 40), truth)
    enc = predictions.encode(labels, frames, vocab)
    assert enc["frames"] == {"first": 30, "step": 3, "count": 40}
    got_frames, got = predictions.decode(enc, "x")
    assert (got_frames == frames).all() and got == [vocab[i] for i in labels]
    # Irregular frames are kept as a list.
    odd = np.r_[frames[:10], frames[11:]]
    assert predictions.encode(labels[:39], odd, vocab)["frames"] == odd.tolist()
    rec = {"trials": {"Suturing_B001": trial_metrics(labels, truth)}, "predictions": {"Suturing_B001": enc}, "metrics": METRICS_VERSION}
    path = tmp_path / "split_1.json"
    path.write_text(json.dumps(rec))
    rows = predictions.rescore(path, tmp_path)
    assert len(rows) == 1 and rows[0]["same"]
    assert predictions.main([path], tmp_path) == 0
    # A changed score is found.
    rec["trials"]["Suturing_B001"]["edit"] += 1
    path.write_text(json.dumps(rec))
    assert not predictions.rescore(path, tmp_path)[0]["same"] and predictions.main([path], tmp_path) == 1


@pytest.mark.parametrize("bad, says", [
    ({"frames": {"first": 0, "step": 0, "count": 3}, "segments": [["G1", 0, 0]]}, "step"),
    ({"frames": [0, 3, 6], "segments": [["G1", 0, 3]]}, "cover 2 of 3"),
    ({"frames": [0, 3, 6], "segments": [["G1", 0, 4], ["G2", 6, 6]]}, "does not end"),
    ({"frames": [0, 3, 6], "segments": [["G1", 3, 6]]}, "does not begin"),
    ({"frames": [0, 3, 6], "segments": [["G1", 0]]}, "segment 0"),
    ({"frames": [6, 3], "segments": [["G1", 6, 3]]}, "increasing"),
])
def test_bad_predictions_are_named(bad, says):
    with pytest.raises(ValueError, match=says):
        predictions.decode(bad, "rec: predictions of X")


def test_a_record_without_predictions_says_so(tmp_path):
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"trials": {"Suturing_B001": {}}}))
    with pytest.raises(ValueError, match="keeps no predictions"):
        predictions.rescore(path, tmp_path)
    assert predictions.main([path], tmp_path) == 2


def test_a_run_record_keeps_predictions_that_rescore(tmp_path):
    from tools.model import ModelConfig
    from tools.recipe import Recipe
    from tools.tests.synthetic import SMALL, synthetic_trials
    from tools.fold_runs import train_and_score, write_record

    trials = synthetic_trials()
    vocab = ["G1", "G2", "G3", "G4"]
    # Each trial's truth as a transcription, so that rescore reads it back.
    for t in trials:
        segs = [(int(t.frames[s]), int(t.frames[e - 1]) + 2, vocab[g]) for g, s, e in segments(t.labels.tolist())]
        write_data(tmp_path, t.name, segs)
    torch.set_num_threads(1)
    _, rec = train_and_score(ModelConfig(**SMALL), trials[:3], trials[3:], jigsaws.normalisation(trials), 0, torch.device("cpu"), Recipe(name="tiny", epochs=1, batch_size=2), [], lambda _: None, vocab=vocab)
    assert rec["metrics"] == METRICS_VERSION and set(rec["predictions"]) == {trials[3].name}
    assert pin.pinned(rec["cpu_pin"]) and rec["cpu_pin"]["threads"] == 1
    write_record(tmp_path / "r.json", rec)
    assert all(r["same"] for r in predictions.rescore(tmp_path / "r.json", tmp_path))


def test_training_refuses_uncommitted_code(monkeypatch):
    import tools.fold_runs as fr

    monkeypatch.setattr(fr, "ALLOW_DIRTY", False)
    monkeypatch.setattr(fr, "tool_commit", lambda: "abc1234-dirty")
    with pytest.raises(ValueError, match="uncommitted changes"):
        fr.run_fold(Path("nowhere"), 1, "mrgnet", 0, "cpu", Path("r"), Path("runs"))
    with pytest.raises(ValueError, match="uncommitted changes"):
        fr.tune_fold(Path("nowhere"), 1, "mrgnet", fr.PAPER, 0, "cpu", Path("r"))
    monkeypatch.setattr(fr, "ALLOW_DIRTY", True)
    fr.refuse_dirty()
    monkeypatch.setattr(fr, "ALLOW_DIRTY", False)
    monkeypatch.setattr(fr, "tool_commit", lambda: "abc1234")
    fr.refuse_dirty()


PINNED = FIXTURES / "pinned_losses.json"


def pinned_run() -> list[float]:
    """A small model of the full one's widths on random trials, a few epochs: enough vector work
    that another kernel path rounds differently."""
    from tools.model import ModelConfig
    from tools.recipe import Recipe
    from tools.train import train_model

    rng = np.random.default_rng(5)
    trials = [jigsaws.Trial(f"Suturing_{'BCDE'[i]}00{i}", np.arange(96) * 3, rng.standard_normal((96, 128)).astype(np.float32),
                            rng.standard_normal((96, 19)), rng.standard_normal((96, 19)), rng.integers(0, 10, 96)) for i in range(4)]
    recipe = Recipe(name="pin", epochs=3, batch_size=2, schedule="cosine", clip_norm=1.0, smooth_weight=0.5, lstm_dropout=0.5, kernel=33, arm_inputs="matrix")
    return train_model(ModelConfig(num_classes=10), trials, jigsaws.normalisation(trials), 0, torch.device("cpu"), recipe, log=lambda _: None).losses


def test_the_pin_holds_training_to_committed_losses():
    """With the CPU pin (AVX2 kernels) and one thread, under the torch every record used, the
    losses are bit for bit those committed (`python -m tools.tests.test_predictions` writes them).
    A machine or torch that breaks the pin fails here, before any record is trained on it."""
    want = json.loads(PINNED.read_text())
    assert pin.pinned(pin.settings() | {"threads": 1}), pin.settings()
    if torch.__version__.split("+")[0] != want["torch"]:
        pytest.fail(f"torch {torch.__version__}: the committed losses are torch {want['torch']}'s (tools/requirements.txt pins it)")
    torch.set_num_threads(1)
    assert pinned_run() == want["losses"]


if __name__ == "__main__":
    torch.set_num_threads(1)
    PINNED.write_text(json.dumps({"torch": torch.__version__.split("+")[0], "cpu_pin": pin.settings(), "losses": pinned_run()}, indent=1) + "\n")
    print(f"wrote {PINNED}")


def test_renew_makes_an_old_record_again_only_if_reproduced(tmp_path, monkeypatch):
    import dataclasses

    import tools.fold_runs as fr
    from tools.model import ModelConfig
    from tools.tests.synthetic import SMALL, synthetic_trials

    monkeypatch.setattr(fr.jigsaws, "load_fold", lambda root, split, vocab, **kw: (synthetic_trials(n=6, t=24)[:4], synthetic_trials(n=6, t=24)[4:], []))
    monkeypatch.setattr(fr.jigsaws, "vocabulary", lambda root: ["G1", "G2", "G3", "G4", "G5"])
    real, trained = fr.train_and_score, []

    def small(cfg, train, scored, norm, seed, device, recipe, skipped, log, checkpoint, **kw):
        trained.append(seed)
        return real(ModelConfig(**SMALL), train, scored, norm, seed, device, dataclasses.replace(recipe, epochs=1), skipped, log, checkpoint, **kw)

    monkeypatch.setattr(fr, "train_and_score", small)
    torch.set_num_threads(1)
    results, runs, cpu = tmp_path / "results", tmp_path / "runs", torch.device("cpu")
    first = fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=lambda _: None)
    out = fr.result_path(results, "mrgnet", 0, 1, False)
    weights = fr.fold_weights_path(runs, "mrgnet", 0, 1)
    # As an old record: no predictions, F1 by another rule; runs/ lost.
    old = json.loads(json.dumps({k: v for k, v in first.items() if k not in ("predictions", "metrics")}))
    for m in old["trials"].values():
        m["f1_10"] = 1.5
    out.write_text(json.dumps(old))
    weights.unlink()
    # Without --renew it stands.
    assert fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=lambda _: None) == old and trained == [0]
    monkeypatch.setattr(fr, "RENEW", True)
    new = fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=lambda _: None)
    assert trained == [0, 0] and weights.exists()
    assert new["predictions"] == first["predictions"] and new["trials"] == first["trials"] and new["metrics"] == METRICS_VERSION
    assert all(v["f1_10"] == 1.5 for v in new["renewed"]["f1_before"].values())
    assert new["renewed"]["retrained"] and new["renewed"]["reproduces"] == ["accuracy", "edit", "segments", "true_segments"]
    assert json.loads(out.read_text()) == new and new["train_seconds"] == first["train_seconds"]
    # Renewed once is done: no third run.
    fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=lambda _: None)
    assert trained == [0, 0]
    # A record the weights do not reproduce is left as it is (the kept weights are scored, not
    # trained again).
    bad = dict(old, trials={n: dict(m, accuracy=m["accuracy"] - 1) for n, m in old["trials"].items()})
    out.write_text(json.dumps(bad))
    logs = []
    fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=logs.append)
    assert json.loads(out.read_text()) == bad and trained == [0, 0]
    assert any("does not reproduce" in line for line in logs)
    # One the kept weights do reproduce is renewed from them, and says it was not trained again.
    out.write_text(json.dumps(old))
    kept = fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=lambda _: None)
    assert trained == [0, 0] and kept["renewed"]["retrained"] is False and kept["predictions"] == first["predictions"]
    # With --replace, one that kept weights do not reproduce still stands: their training is not known.
    monkeypatch.setattr(fr, "REPLACE", True)
    out.write_text(json.dumps(bad))
    assert fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=lambda _: None) == bad and trained == [0, 0]
    # Trained again by committed code and still not reproduced, it is replaced, the old scores kept.
    weights.unlink()
    logs = []
    replaced = fr.run_fold(tmp_path, 1, "mrgnet", 0, cpu, results, runs, log=logs.append)
    assert trained == [0, 0, 0] and json.loads(out.read_text()) == replaced and any("replaced" in line for line in logs)
    assert replaced["trials"] == first["trials"] and replaced["predictions"] == first["predictions"] and "renewed" not in replaced
    assert replaced["replaced"]["mean"] == bad["mean"] and "did not reproduce" in replaced["replaced"]["why"]
    from tools import rows

    assert rows.provenance([replaced, first])["replaced"] == 1
    assert "1 of 2 records trained again" in rows.marks(rows.provenance([replaced, first]))
