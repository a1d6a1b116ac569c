"""Loading the real JIGSAWS files, and clear errors on malformed ones."""

import gzip
import os

import numpy as np
import pytest

from tools import jigsaws

ROOT = jigsaws.DEFAULT_ROOT
# Skipped where the data is missing, except in CI (`CI` set), which must have it: there the
# tests run and fail on the missing folder.
IN_CI = os.environ.get("CI", "") not in ("", "false")
needs_data = pytest.mark.skipif(not (ROOT / "Suturing").is_dir() and not IN_CI, reason="no JIGSAWS data at ../shared/jigsaws")


@needs_data
def test_vocabulary_comes_from_the_data():
    assert jigsaws.vocabulary(ROOT) == ["G1", "G2", "G3", "G4", "G5", "G6", "G8", "G9", "G10", "G11"]


@needs_data
def test_fold_1_loads_aligned_modalities():
    vocab = jigsaws.vocabulary(ROOT)
    train, test, skipped = jigsaws.load_fold(ROOT, 1, vocab)
    assert skipped == ["Suturing_G001"]
    assert len(train) + len(test) == 38 and {t.name[:10] for t in test} == {"Suturing_B"}
    t = test[0]
    assert t.video.shape == (len(t.labels), 128) and t.left.shape == (len(t.labels), 13)
    assert (np.diff(t.frames) == 3).all()
    # The first sample is the first transcribed frame (B001 starts at 80, gesture G1).
    assert t.frames[0] == 80 and vocab[t.labels[0]] == "G1"


@needs_data
def test_feature_rows_outside_the_transcription_are_dropped_as_the_engine_drops_them():
    vocab = jigsaws.vocabulary(ROOT)
    feats = jigsaws.load_features(ROOT, 1)
    t = jigsaws.load_trial(ROOT, "Suturing_B001", feats, vocab)
    video, frames = feats["Suturing_B001"]
    # A whole video's rows: one before the transcription's first frame (80), two past its last.
    wider = {"Suturing_B001": (np.concatenate([video[:1], video, video[:2]]), np.concatenate([[77], frames, frames[-1] + [3, 6]]))}
    w = jigsaws.load_trial(ROOT, "Suturing_B001", wider, vocab)
    assert np.array_equal(w.frames, t.frames) and np.array_equal(w.video, t.video) and np.array_equal(w.left, t.left)
    late = {"Suturing_B001": (video[:2], np.array([900000, 900003]))}
    with pytest.raises(jigsaws.DataError, match=r"none of its 2 feature rows \(frames 900000 to 900003\) lies within"):
        jigsaws.load_trial(ROOT, "Suturing_B001", late, vocab)


@needs_data
def test_a_centred_trial_is_centred_over_every_feature_row_before_any_stride():
    vocab = jigsaws.vocabulary(ROOT)
    feats = jigsaws.load_features(ROOT, 1)
    raw = jigsaws.load_trial(ROOT, "Suturing_B001", feats, vocab, arm_inputs="matrix")
    t = jigsaws.load_trial(ROOT, "Suturing_B001", feats, vocab, arm_inputs="matrix_centred")
    for arm in ("left", "right"):
        c, r = getattr(t, arm), getattr(raw, arm)
        assert np.allclose(c[:, :12].mean(axis=0), 0, atol=1e-9) and np.array_equal(c[:, 12:], r[:, 12:])
        assert np.allclose(c[:, :12], r[:, :12] - r[:, :12].mean(axis=0))
    # A model at a third of the rate takes every 3rd row of the trial so centred (what the
    # engine reads: the mean over the features' rows, not over the rows taken).
    assert np.array_equal(t.every(3).left, t.left[::3]) and not np.allclose(t.every(3).left[:, :12].mean(axis=0), 0, atol=1e-6)


def test_euler_angles_of_known_rotations():
    c, s = np.cos(0.3), np.sin(0.3)
    rz = np.array([c, -s, 0, s, c, 0, 0, 0, 1.0])
    np.testing.assert_allclose(jigsaws.rotation_to_euler(rz), [0, 0, 0.3], atol=1e-12)
    rx = np.array([1, 0, 0, 0, c, -s, 0, s, c])
    np.testing.assert_allclose(jigsaws.rotation_to_euler(rx), [0.3, 0, 0], atol=1e-12)


def test_kinematics_errors_name_file_and_line(tmp_path):
    good = " ".join(["0.5"] * 76)
    p = tmp_path / "k.txt.gz"
    with gzip.open(p, "wt") as f:
        f.write(good + "\n" + " ".join(["0.5"] * 75) + "\n")
    with pytest.raises(jigsaws.DataError, match=r"k.txt.gz:2: 75 columns, expected 76"):
        jigsaws.read_kinematics(p)
    p = tmp_path / "n.txt"
    p.write_text(good + "\n" + good.replace("0.5", "nan", 1) + "\n")
    with pytest.raises(jigsaws.DataError, match=r"n.txt:2: NaN"):
        jigsaws.read_kinematics(p)
    p.write_text("")
    with pytest.raises(jigsaws.DataError, match="no kinematics rows"):
        jigsaws.read_kinematics(p)
    # Blank lines may end the file, but a gap between rows would shift every row after it.
    p.write_text(good + "\n" + good + "\n\n \n")
    assert jigsaws.read_kinematics(p).shape == (2, 76)
    p.write_text(good + "\n\n" + good + "\n")
    with pytest.raises(jigsaws.DataError, match=r"n.txt:2: a blank line before more rows"):
        jigsaws.read_kinematics(p)


def test_transcription_errors(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("10 20 G1\n15 30 G2\n")
    with pytest.raises(jigsaws.DataError, match=r"t.txt:2: .*overlaps"):
        jigsaws.read_transcription(p)
    p.write_text("10 x G1\n")
    with pytest.raises(jigsaws.DataError, match=r"t.txt:1: frame numbers"):
        jigsaws.read_transcription(p)
    # A field past the gesture is refused, as the engine refuses it; the release's lines end
    # with a space and CRLF, which are no field.
    p.write_text("10 20 G1 extra\n")
    with pytest.raises(jigsaws.DataError, match=r"t.txt:1: expected 'start end gesture'"):
        jigsaws.read_transcription(p)
    p.write_bytes(b"10 20 G1 \r\n")
    assert jigsaws.read_transcription(p) == [(10, 20, "G1")]


def test_missing_data_folder_says_what_is_expected(tmp_path):
    with pytest.raises(jigsaws.DataError, match="JIGSAWS download"):
        jigsaws.vocabulary(tmp_path)


@needs_data
def test_segment_counts_are_added_only_where_the_fold_weights_reproduce_the_record(tmp_path):
    import json

    import torch

    from tools import export
    from tools.model import ModelConfig, MRGNet
    from tools.fold_runs import add_segment_counts, fold_weights_path, score, write_record

    vocab = jigsaws.vocabulary(ROOT)
    _, test, _ = jigsaws.load_fold(ROOT, 1, vocab)
    norm = jigsaws.normalisation(test)
    torch.manual_seed(0)
    model = MRGNet(ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], num_classes=len(vocab))).eval()
    runs, results = tmp_path / "runs", tmp_path / "results"
    export.save(model, fold_weights_path(runs, "mrgnet", 0, 1), vocab, norm, {"features": "split_1"})
    scored = score(model, test, norm, torch.device("cpu"))
    old = {n: {k: v for k, v in m.items() if "segments" not in k} for n, m in scored.items()}
    good, bad = results / "mrgnet" / "seed0" / "split_1.json", results / "mrgnet" / "seed1" / "split_1.json"
    write_record(good, {"seed": 0, "split": 1, "trials": old})
    # A record its fold's weights do not reproduce.
    export.save(model, fold_weights_path(runs, "mrgnet", 1, 1), vocab, norm, {"features": "split_1"})
    tampered = {n: m | {"accuracy": m["accuracy"] + 1} for n, m in old.items()}
    write_record(bad, {"seed": 1, "split": 1, "trials": tampered})
    logs = []
    assert add_segment_counts(results, runs, ROOT, torch.device("cpu"), log=logs.append) == 1
    assert json.loads(good.read_text())["trials"] == scored
    assert json.loads(bad.read_text())["trials"] == tampered
    assert any("does not reproduce" in m for m in logs)
    # A record already counted is not scored again.
    assert add_segment_counts(results, runs, ROOT, torch.device("cpu"), log=logs.append) == 0
    # Nothing recorded to compare, or weights that do not load: left as they are, the rest go on.
    bare = results / "mrgnet" / "seed2" / "split_1.json"
    write_record(bare, {"seed": 2, "split": 1, "trials": {n: {} for n in old}})
    export.save(model, fold_weights_path(runs, "mrgnet", 2, 1), vocab, norm, {"features": "split_1"})
    foreign = results / "mrgnet" / "seed3" / "split_1.json"
    write_record(foreign, {"seed": 3, "split": 1, "trials": old})
    fold_weights_path(runs, "mrgnet", 3, 1).write_bytes(b"not a weights file")
    logs.clear()
    assert add_segment_counts(results, runs, ROOT, torch.device("cpu"), log=logs.append) == 0
    assert json.loads(bare.read_text())["trials"] == {n: {} for n in old} and json.loads(foreign.read_text())["trials"] == old
    assert any("do not all record" in m for m in logs) and any(str(foreign) in m and "left as it is" in m for m in logs)


def test_a_trial_listed_twice_in_a_fold_is_refused(tmp_path):
    d = tmp_path / "Suturing" / "splits" / "split_1"
    d.mkdir(parents=True)
    (d / "train.txt").write_text("Suturing_C001\nSuturing_D001\n")
    (d / "test.txt").write_text("Suturing_B001\n\nSuturing_B002\n")
    assert jigsaws.read_split(tmp_path, 1) == (["Suturing_C001", "Suturing_D001"], ["Suturing_B001", "Suturing_B002"])
    (d / "test.txt").write_text("Suturing_B001\nSuturing_B002\nSuturing_B001\n")
    with pytest.raises(jigsaws.DataError, match=r"test.txt: trial 'Suturing_B001' is listed twice"):
        jigsaws.read_split(tmp_path, 1)
