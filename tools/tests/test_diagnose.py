"""The over-segmentation probes: jitter, the LSTM smoothing hook, the picture, the rendered section."""

import json
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from tools import diagnose, export, fold_runs, jigsaws, results
from tools.metrics import segments, trial_metrics
from tools.model import ModelConfig, MRGNet
from tools.inference import predict
from tools.train import arm_inputs, batch_tensors

SMALL = dict(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5)
NORM = {f"{arm}_{s}": [v] * 13 for arm in ("left", "right") for s, v in (("mean", 0.1), ("std", 2.0))}


def trial(t=45, seed=0, name="Suturing_X001"):
    rng = np.random.default_rng(seed)
    labels = np.repeat(rng.integers(0, 5, size=5), 9)[:t]
    video, left, right = (rng.standard_normal((t, c)).astype(np.float32) for c in (12, 13, 13))
    return jigsaws.Trial(name, np.arange(t) * 3, video, left, right, labels)


def model(variant="mrgnet"):
    torch.manual_seed(0)
    return MRGNet(ModelConfig(variant=variant, **SMALL)).eval()


def test_change_spread_and_moving_average():
    assert diagnose.change(torch.ones(10, 3)) == 0.0 and diagnose.spread(torch.ones(10, 3)) == 0.0
    alternating = torch.tensor([[1.0], [-1.0], [1.0], [-1.0]])
    assert diagnose.change(alternating) == pytest.approx(2.0) and diagnose.spread(alternating) == pytest.approx(1.0)
    ramp = torch.arange(20.0).view(1, 20, 1).repeat(1, 1, 2)
    smooth = diagnose.moving_average(ramp, 5)
    assert smooth.shape == ramp.shape
    assert torch.allclose(smooth[:, 2:-2], ramp[:, 2:-2])  # a ramp is its own centred mean
    assert smooth[0, 0, 0] == pytest.approx((0 + 0 + 0 + 1 + 2) / 5)  # ends repeat the end value
    assert diagnose.moving_average(ramp, 1) is ramp
    with pytest.raises(ValueError, match="odd"):
        diagnose.moving_average(ramp, 4)


def test_smoothing_changes_only_while_active():
    m, t = model(), trial()
    _, plain = predict(m, t, NORM, "cpu")
    with diagnose.smoothed(m, "arm_lstm", 1, len(t.labels)):
        assert np.array_equal(predict(m, t, NORM, "cpu")[1], plain)
    for part in ("arm_lstm", "arm_tcn", "video_tcn", "logits"):
        with diagnose.smoothed(m, part, 9, len(t.labels)):
            assert not np.allclose(predict(m, t, NORM, "cpu")[1], plain), part
    assert np.array_equal(predict(m, t, NORM, "cpu")[1], plain)  # hooks removed on exit
    with pytest.raises(ValueError, match="unknown part"):
        diagnose.parts(m, "gcn")


def test_smoothing_averages_the_real_steps_only():
    # 45 samples pad to 48: the LSTM also runs over 3 zero steps, which must stay out of the
    # average. The LSTM is causal, so run alone on the real steps it gives the real outputs.
    m, t = model(), trial(t=45)
    store = {}
    with diagnose.smoothed(m, "arm_lstm", 9, 45), diagnose.captured(m, store):
        predict(m, t, NORM, "cpu")
    left, _ = arm_inputs(t, NORM)
    with torch.inference_mode():
        want = diagnose.moving_average(m.left.lstm(torch.from_numpy(left)[None])[0], 9)[0]
    assert store["arm_lstm"][0].shape[1] == 48
    torch.testing.assert_close(store["arm_lstm"][0][0, :45], want, rtol=1e-5, atol=1e-6)


def test_probe_trial_measures_the_branches_it_names():
    m, t = model(), trial()
    n = len(t.labels)
    p, preds = diagnose.probe_trial(m, t, NORM, lstm_windows=(5, 9), window=9)
    pred, _ = predict(m, t, NORM, "cpu")
    assert np.array_equal(preds["as_trained"], pred)
    assert p["segments_true"] == len(segments(t.labels)) and p["as_trained"]["segments"] == len(segments(pred))
    assert p["as_trained"]["accuracy"] == trial_metrics(pred, t.labels)["accuracy"]
    assert {k: set(v) for k, v in p["smoothed"].items()} == {"arm_lstm": {"5", "9"}, "arm_tcn": {"9"}, "video_tcn": {"9"}, "logits": {"9"}}
    with diagnose.smoothed(m, "logits", 9, n):
        assert np.array_equal(preds["logits_9"], predict(m, t, NORM, "cpu")[0])
    # Each captured branch is the model's own: the video ED-TCN is the intermediate s, each arm's
    # LSTM runs alone on its normalised inputs, and its ED-TCN is then 2 k - LSTM.
    b = batch_tensors([t], NORM, "cpu")
    with torch.inference_mode():
        _, inter = m(b["video"][:, :n], b["left"][:, :n], b["right"][:, :n], intermediates=True)
        left, right = arm_inputs(t, NORM)
        lstm = {arm: getattr(m, arm).lstm(torch.from_numpy(x)[None])[0][0] for arm, x in (("left", left), ("right", right))}
    tcn = {arm: 2 * inter[f"k_{arm}"][0] - lstm[arm] for arm in lstm}
    assert p["branches"]["video_tcn"]["change"] == pytest.approx(diagnose.change(inter["s"][0]), rel=1e-5)
    for kind, xs in (("arm_lstm", lstm), ("arm_tcn", tcn)):
        for stat in ("change", "spread"):
            want = np.mean([getattr(diagnose, stat)(x) for x in xs.values()])
            assert p["branches"][kind][stat] == pytest.approx(want, rel=1e-4, abs=1e-6), (kind, stat)
    vis, _ = diagnose.probe_trial(model("pure_vis"), t, None, window=9)
    assert set(vis["branches"]) == {"video_tcn"} and set(vis["smoothed"]) == {"video_tcn", "logits"}


def read_png(path: Path) -> np.ndarray:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, {}
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + n]
        assert struct.unpack(">I", data[pos + 8 + n : pos + 12 + n])[0] == zlib.crc32(kind + body)
        chunks[kind] = body
        pos += 12 + n
    w, h = struct.unpack(">II", chunks[b"IHDR"][:8])
    raw = np.frombuffer(zlib.decompress(chunks[b"IDAT"]), np.uint8).reshape(h, 1 + 3 * w)
    assert (raw[:, 0] == 0).all()
    return raw[:, 1:].reshape(h, w, 3)


def test_png_draws_one_band_per_row(tmp_path):
    path = tmp_path / "img" / "r.png"
    diagnose.png(path, [np.array([0, 0, 1, 1]), np.array([3, 3, 3, 2])], min_width=40, band=6, gap=2)
    img = read_png(path)
    assert img.shape == (2 * 6 + 3 * 2, 40 + 2 * 2, 3)
    assert tuple(img[2, 2]) == diagnose.PALETTE[0] and tuple(img[2, 41]) == diagnose.PALETTE[1]
    assert tuple(img[10, 2]) == diagnose.PALETTE[3] and tuple(img[10, 41]) == diagnose.PALETTE[2]
    assert tuple(img[0, 0]) == (255, 255, 255)
    # Longer than the minimum width: one pixel column per sample, so a one-sample segment shows.
    long = np.zeros(50, int)
    long[17] = 4
    diagnose.png(path, [long], min_width=40, band=6, gap=2)
    img = read_png(path)
    assert img.shape[1] == 50 + 2 * 2 and tuple(img[2, 2 + 17]) == diagnose.PALETTE[4]


def test_palette_is_the_engines():
    src = (Path(__file__).resolve().parents[2] / "src/io/ribbon.rs").read_text()
    start = src.index("const PALETTE")
    block = src[src.index("= [", start) : src.index("\n];", start)]
    engine = [tuple(map(int, m)) for m in re.findall(r"\[(\d+), (\d+), (\d+)\]", block)]
    assert engine == diagnose.PALETTE


def test_fold_weights_by_name_and_clear_errors(tmp_path):
    for n in ("mrgnet_seed0_split2.safetensors", "pure_kin_seed1_split8.safetensors", "other.safetensors"):
        (tmp_path / n).write_bytes(b"")
    found = diagnose.fold_weights(tmp_path)
    assert found == {"mrgnet": [(0, 2, tmp_path / "mrgnet_seed0_split2.safetensors")], "pure_kin": [(1, 8, tmp_path / "pure_kin_seed1_split8.safetensors")]}
    with pytest.raises(jigsaws.DataError, match="no such folder"):
        diagnose.fold_weights(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(jigsaws.DataError, match="no fold weights"):
        diagnose.fold_weights(tmp_path / "empty")


def test_summary_weighs_every_fold_once():
    def row(v):
        return {"segments_true": v, "smoothed": {"arm_lstm": {"5": {"edit": 2 * v}}}}

    s = diagnose.summarise([(1, "a", row(1.0)), (1, "b", row(1.0)), (1, "b", row(1.0)), (2, "c", row(5.0))])
    assert s["trials"] == 3  # trial b of fold 1 under two seeds is one trial
    assert s["segments_true"] == [3.0, 2.0] and s["smoothed"]["arm_lstm"]["5"]["edit"] == [6.0, 4.0]


def test_diagnose_end_to_end_and_its_section_of_the_results_page(tmp_path, monkeypatch):
    runs, vocab = tmp_path / "runs", ["G1", "G2", "G3", "G4", "G5"]
    for name, split in (("mrgnet", 1), ("mrgnet", 2), ("pure_vis", 1), ("pure_kin", 2)):
        export.save(model(name), fold_runs.fold_weights_path(runs, name, 0, split), vocab, NORM, {"features": f"split_{split}"})
    # A model with the LSTM in its ED-TCN has none of the parts probed: left out, said so.
    mid = MRGNet(ModelConfig(arm_lstm="bottleneck", **SMALL)).eval()
    export.save(mid, fold_runs.fold_weights_path(runs, "mrgnet@mid", 0, 1), vocab, NORM, {"features": "split_1"})
    folds = {1: [trial(seed=1, name="Suturing_B001"), trial(seed=2)], 2: [trial(seed=3)]}
    monkeypatch.setattr(diagnose, "weights_test_trials", lambda root, split, cfg: (folds[split], []))
    logs = []
    d = diagnose.diagnose(tmp_path / "data", runs, tmp_path / "results" / "diagnosis.json", tmp_path / "docs", log=logs.append)
    assert "mrgnet@mid" not in d["variants"] and any(m.startswith("mrgnet@mid: skipped") for m in logs)
    assert d["variants"]["mrgnet"]["trials"] == 3 and d["variants"]["pure_vis"]["trials"] == 2
    assert d["variants"]["mrgnet"]["folds"] == [1, 2] and d["variants"]["pure_vis"]["seeds"] == [0]
    assert d["figure"] == {"variant": "mrgnet", "seed": 0, "split": 1, "trial": "Suturing_B001", "window": 21, "png": diagnose.FIGURE_PNG}
    assert read_png(tmp_path / "docs" / diagnose.FIGURE_PNG).shape[1] == 1200 + 20

    out = tmp_path / "docs" / "results.md"  # the section is in its appendix
    results.write(tmp_path / "results", out)
    text = results.appendix_path(out).read_text()
    mrg = d["variants"]["mrgnet"]
    assert f"| mrgnet | 0 | 1, 2 | 3 | {mrg['as_trained']['segments'][0]:.1f} ± {mrg['as_trained']['segments'][1]:.1f} / {mrg['segments_true'][0]:.1f} |" in text
    assert "| pure_vis | 0 | 1 | 2 |" in text and "| — | — |" in text
    lstm21 = mrg["smoothed"]["arm_lstm"]["21"]
    assert f"| mrgnet | arm LSTMs | 21 | {lstm21['accuracy'][0]:.1f} ± {lstm21['accuracy'][1]:.1f} |" in text
    assert f"moves MRG-Net's edit score from {mrg['as_trained']['edit'][0]:.1f} to {lstm21['edit'][0]:.1f} (the paper: 89.3)" in text
    assert "Pure-Vis, the only variant without kinematics" in text
    kin = d["variants"]["pure_kin"]
    assert f"spread is {mrg['branches']['arm_tcn']['spread'][0]:.2f} in MRG-Net against {kin['branches']['arm_tcn']['spread'][0]:.2f} in Pure-Kin" in text
    assert f"]({diagnose.FIGURE_PNG})" in text and "Suturing_B001 (split 1 test trial, mrgnet seed 0)" in text
    assert results.CAUSE_PROBED.split()[0] in text


def test_results_page_without_a_diagnosis_says_so(tmp_path):
    (tmp_path / "results").mkdir()
    out = tmp_path / "docs" / "results.md"  # the section is in its appendix
    results.write(tmp_path / "results", out)
    text = results.appendix_path(out).read_text()
    assert "## Where the spurious segments come from" not in text
    assert "it has not been run on these results" in " ".join(text.split())
