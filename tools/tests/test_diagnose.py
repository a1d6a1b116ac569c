"""The over-segmentation probes: jitter, the LSTM smoothing hook, the picture, the rendered section."""

import json
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from tools import diagnose, jigsaws, results
from tools.metrics import segments, trial_metrics
from tools.model import ModelConfig, MRGNet
from tools.train import arm_inputs, predict

SMALL = dict(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5)
NORM = {f"{arm}_{s}": [v] * 13 for arm in ("left", "right") for s, v in (("mean", 0.1), ("std", 2.0))}


def trial(t=45, seed=0):
    rng = np.random.default_rng(seed)
    labels = np.repeat(rng.integers(0, 5, size=5), 9)[:t]
    video, left, right = (rng.standard_normal((t, c)).astype(np.float32) for c in (12, 13, 13))
    return jigsaws.Trial("Suturing_X001", np.arange(t) * 3, video, left, right, labels)


def model(variant="mrgnet"):
    torch.manual_seed(0)
    return MRGNet(ModelConfig(variant=variant, **SMALL)).eval()


def test_jitter_and_moving_average():
    assert diagnose.jitter(torch.ones(10, 3)) == 0.0
    assert diagnose.jitter(torch.tensor([[1.0], [-1.0], [1.0], [-1.0]])) == pytest.approx(2.0)
    ramp = torch.arange(20.0).view(1, 20, 1).repeat(1, 1, 2)
    smooth = diagnose.moving_average(ramp, 5)
    assert smooth.shape == ramp.shape
    assert torch.allclose(smooth[:, 2:-2], ramp[:, 2:-2])  # a ramp is its own centred mean
    assert smooth[0, 0, 0] == pytest.approx((0 + 0 + 0 + 1 + 2) / 5)  # ends repeat the end value
    assert diagnose.moving_average(ramp, 1) is ramp
    with pytest.raises(ValueError, match="odd"):
        diagnose.moving_average(ramp, 4)


def test_smoothing_changes_only_while_active_and_only_through_the_lstm():
    m, t = model(), trial()
    _, plain = predict(m, t, NORM, "cpu")
    with diagnose.smoothed_lstms(m, 1):
        assert np.array_equal(predict(m, t, NORM, "cpu")[1], plain)
    with diagnose.smoothed_lstms(m, 9):
        smoothed = predict(m, t, NORM, "cpu")[1]
    assert not np.allclose(smoothed, plain)
    assert np.array_equal(predict(m, t, NORM, "cpu")[1], plain)  # hooks removed on exit
    # Without arms there is nothing to smooth.
    v = model("pure_vis")
    _, vis = predict(v, t, None, "cpu")
    with diagnose.smoothed_lstms(v, 9):
        assert np.array_equal(predict(v, t, None, "cpu")[1], vis)


def test_probe_trial_measures_the_branches_it_names():
    m, t = model(), trial()
    p = diagnose.probe_trial(m, t, NORM, windows=(1, 9))
    pred, _ = predict(m, t, NORM, "cpu")
    assert p["segments_true"] == len(segments(t.labels)) and p["segments_pred"] == len(segments(pred))
    assert p["lstm_smoothing"]["1"]["accuracy"] == trial_metrics(pred, t.labels)["accuracy"]
    assert set(p["lstm_smoothing"]) == {"1", "9"}
    # The captured LSTM outputs are the arm LSTMs' own on the normalised inputs.
    left, right = arm_inputs(t, NORM)
    with torch.inference_mode():
        direct = [diagnose.jitter(arm.lstm(torch.from_numpy(x)[None])[0][0]) for arm, x in ((m.left, left), (m.right, right))]
    assert p["jitter"]["arm_lstm"] == pytest.approx(np.mean(direct), rel=1e-5)
    assert set(p["jitter"]) == {"video_tcn", "arm_tcn", "arm_lstm"}
    vis = diagnose.probe_trial(model("pure_vis"), t, None)
    assert set(vis["jitter"]) == {"video_tcn"} and "lstm_smoothing" not in vis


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
    diagnose.png(path, [np.array([0, 0, 1, 1]), np.array([3, 3, 3, 2])], width=40, band=6, gap=2)
    img = read_png(path)
    assert img.shape == (2 * 6 + 3 * 2, 40 + 2 * 2, 3)
    assert tuple(img[2, 2]) == diagnose.PALETTE[0] and tuple(img[2, 41]) == diagnose.PALETTE[1]
    assert tuple(img[10, 2]) == diagnose.PALETTE[3] and tuple(img[10, 41]) == diagnose.PALETTE[2]
    assert tuple(img[0, 0]) == (255, 255, 255)


def test_palette_is_the_engines():
    src = (Path(__file__).resolve().parents[2] / "src/io/ribbon.rs").read_text()
    start = src.index("const PALETTE")
    block = src[src.index("= [", start) : src.index("\n];", start)]
    engine = [tuple(map(int, m)) for m in re.findall(r"\[(\d+), (\d+), (\d+)\]", block)]
    assert engine == diagnose.PALETTE


def test_fold_weights_by_name_and_a_clear_error_without_any(tmp_path):
    for n in ("mrgnet_seed0_split2.safetensors", "pure_kin_seed1_split8.safetensors", "other.safetensors"):
        (tmp_path / n).write_bytes(b"")
    found = diagnose.fold_weights(tmp_path)
    assert found == {"mrgnet": [(0, 2, tmp_path / "mrgnet_seed0_split2.safetensors")], "pure_kin": [(1, 8, tmp_path / "pure_kin_seed1_split8.safetensors")]}
    with pytest.raises(jigsaws.DataError, match="no fold weights"):
        diagnose.diagnose(tmp_path, tmp_path / "empty", tmp_path / "d.json", None)


def test_results_page_renders_the_diagnosis(tmp_path):
    probe = {w: {"accuracy": 80.0, "edit": e, "f1_50": e - 5, "segments": s} for w, e, s in (("1", 55.0, 38.0), ("21", 79.5, 24.6))}
    d = {"commit": "abc123", "windows": [1, 21], "variants": {
        "mrgnet": {"trials": 38, "segments_true": 19.9, "segments_pred": 38.3, "folds": [1, 2], "seeds": [0],
                   "jitter": {"video_tcn": 0.012, "arm_tcn": 0.008, "arm_lstm": 0.135}, "lstm_smoothing": probe},
        "pure_vis": {"trials": 10, "segments_true": 19.8, "segments_pred": 20.8, "folds": [1], "seeds": [0], "jitter": {"video_tcn": 0.022}},
    }}
    (tmp_path / "results").mkdir()
    out = tmp_path / "docs" / "results.md"
    results.write(tmp_path / "results", out)
    assert "Where the spurious segments come from\n" not in out.read_text()
    (tmp_path / "results" / "diagnosis.json").write_text(json.dumps(d))
    results.write(tmp_path / "results", out)
    text = out.read_text()
    assert "(commit abc123)" in text
    assert "| mrgnet | 0 | 1, 2 | 38 | 38.3 / 19.9 | 0.012 | 0.008 | 0.135 |" in text
    assert "| pure_vis | 0 | 1 | 10 | 20.8 / 19.8 | 0.022 | — | — |" in text
    assert "| mrgnet | 21 | 80.0 | 79.5 | 74.5 | 24.6 |" in text
    assert "moves the edit score from 55.0 to 79.5 and F1@50 from 50.0 to 74.5, while accuracy goes from 80.0 to 80.0" in text
    assert diagnose.FIGURE_PNG not in text  # no picture drawn yet


def test_summary_weighs_every_fold_once():
    def row(v):
        return {"segments_true": v, "segments_pred": 2 * v, "jitter": {"arm_lstm": v}}

    s = diagnose.summarise([(1, row(1.0)), (1, row(1.0)), (1, row(1.0)), (2, row(5.0))])
    assert s["trials"] == 4
    assert s["segments_true"] == 3.0 and s["segments_pred"] == 6.0 and s["jitter"] == {"arm_lstm": 3.0}
