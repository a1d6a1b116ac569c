import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import tools.experiments.confusion as conf
from tools.export import FEATURE_FRAMES, SOURCE_RATE_HZ
from tools.jigsaws import DataError
from tools.results_studies import confusion


def config(gestures=("G1", "G2", "G3")) -> dict:
    """What a stage-20 fold file says of its inference: every third sample, nearest, merged, at
    three speeds."""
    return {"gestures": list(gestures), "normalisation": {}, "source_rate_hz": SOURCE_RATE_HZ, "sample_rate_hz": SOURCE_RATE_HZ / FEATURE_FRAMES / 3,
            "upsample": "nearest", "min_segment": 5, "speeds": [0.75, 1.0, 1.25]}


def fake_fold(monkeypatch, trials, preds):
    """Fold files whose test trials are `trials` [(name, labels)] and whose predictions are
    `preds` {name: labels}; what predict_rows is handed is kept in `calls`."""
    calls = []
    monkeypatch.setattr(conf.export, "load_members", lambda path: (["m"], config()))
    monkeypatch.setattr(conf, "weights_test_trials", lambda root, split, cfg: ([SimpleNamespace(name=n, labels=np.array(l)) for n, l in trials[split]], []))
    monkeypatch.setattr(conf, "weights_norm", lambda model, cfg: None)

    def predict_rows(members, trial, norm, device, stride, upsample, min_segment, speeds):
        calls.append((stride, upsample, min_segment, speeds))
        return np.array(preds[trial.name])

    monkeypatch.setattr(conf, "predict_rows", predict_rows)
    return calls


def write_record(results: Path, row: str, seed: int, split: int, accuracies: dict) -> None:
    p = results / row / f"seed{seed}" / f"split_{split}.json"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps({"trials": {n: {"accuracy": a} for n, a in accuracies.items()}}))


def test_counts_add_up_over_folds_and_a_trial_unlike_its_record_is_named(tmp_path, monkeypatch):
    trials = {1: [("A", [0, 0, 1, 1])], 2: [("B", [2, 2, 2, 1])]}
    preds = {"A": [0, 1, 1, 1], "B": [2, 2, 0, 1]}
    calls = fake_fold(monkeypatch, trials, preds)
    write_record(tmp_path, "row", 0, 1, {"A": 75.0})
    write_record(tmp_path, "row", 0, 2, {"B": 50.0})  # the trial scores 75: it is named
    r = conf.row_confusion([(0, 2, Path("b")), (0, 1, Path("a"))], tmp_path, tmp_path, "row", log=lambda _: None)
    assert r["counts"] == [[1, 1, 0], [0, 3, 0], [1, 0, 2]]
    assert r["runs"] == [[0, 1], [0, 2]] and r["trials"] == 2 and r["gestures"] == ["G1", "G2", "G3"]
    assert r["mismatched_trials"] == ["seed 0 split 2 B"]
    # The file's own inference: sample rate, upsampling and merge, as the export reads them.
    assert calls == [(3, "nearest", 5, (0.75, 1.0, 1.25))] * 2


def test_a_fold_without_its_record_or_with_other_gestures_is_refused(tmp_path, monkeypatch):
    fake_fold(monkeypatch, {1: [("A", [0])]}, {"A": [0]})
    with pytest.raises(DataError, match="no record"):
        conf.row_confusion([(0, 1, Path("a"))], tmp_path, tmp_path, "row")
    write_record(tmp_path, "row", 0, 1, {"A": 100.0})
    write_record(tmp_path, "row", 1, 1, {"A": 100.0})
    loads = iter([(["m"], config()), (["m"], config(("G1", "G3", "G2")))])
    monkeypatch.setattr(conf.export, "load_members", lambda path: next(loads))
    with pytest.raises(DataError, match="differ from the row's other folds"):
        conf.row_confusion([(0, 1, Path("a")), (1, 1, Path("b"))], tmp_path, tmp_path, "row", log=lambda _: None)


def test_gesture_names_come_from_the_datasets_definitions(tmp_path):
    (tmp_path / conf.DEFINITIONS).write_text('gestures = {\n    "Reaching for needle with right hand"   : "G1",\n    "Positioning needle" : "G2"\n    }\n')
    assert conf.gesture_names(tmp_path) == {"G1": "Reaching for needle with right hand", "G2": "Positioning needle"}
    assert conf.gesture_names(tmp_path / "none") == {}


def test_the_page_gives_recall_precision_and_the_commonest_mistake(tmp_path):
    rec = {"names": {"G1": "one"}, "rows": {"mrgnet@x": {"runs": [[0, 1], [0, 2]], "trials": 2, "gestures": ["G1", "G2", "G3"],
                                                          "counts": [[3, 1, 0], [1, 3, 0], [0, 0, 0]], "mismatched_trials": [], "commit": "abc"}}}
    lines = "\n".join(confusion(rec, tmp_path))
    assert "Folds 1, 2, 2 trials, 8 frames; accuracy over the frames pooled 75.0%" in lines
    assert "| G1 | one | 4 (50.0%) | 75% | 75% | G2 (25%) |" in lines
    # A gesture with no frames in these folds and never predicted is shown as such.
    assert "| G3 |  | 0 | — | — | — |" in lines
    svg = (tmp_path / "img" / "confusion_mrgnet_x.svg").read_text()
    assert svg.startswith("<svg") and ">75</text>" in svg and ">25</text>" in svg
    assert confusion(None, tmp_path) == [] and confusion({"rows": {}}, tmp_path) == []
    # A trial unlike its record is named on the page.
    rec["rows"]["mrgnet@x"]["mismatched_trials"] = ["seed 0 split 2 B"]
    assert "**1 trials differ from their records**: seed 0 split 2 B." in "\n".join(confusion(rec, tmp_path))


def test_the_discussion_points_at_the_choices_confusion_once_it_has_one():
    from tools.results import in_use

    rec = {"split": 1, "seed": 0, "recipe": {"members": 3}, "mean": {"accuracy": 80.0, "edit": 85.0}, "trials": {}}
    runs = {"mrgnet@x": [rec]}
    line = in_use(runs, "x")
    assert "(1 of 8 folds, 1 seed of an ensemble of 3)" in line and "Which gestures are confused" not in line
    assert '"Which gestures are confused", above.' in in_use(runs, "x", {"mrgnet@x"})
    assert in_use(runs, None) == in_use(runs, "y") == ""
