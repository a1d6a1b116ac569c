"""Where the spurious segments come from: probes of the trained LOUO fold weights.

`python -m tools diagnose` reads the fold weights that training wrote to runs/
(`<variant>_seed<s>_split<k>.safetensors`) and each fold's test trials, and measures per variant:

- segments per trial, predicted against the ground truth (over-segmentation);
- how much each branch's features change from one sample to the next (video ED-TCN, arm
  ED-TCN, arm LSTM), relative to their size;
- a probe without retraining: the arm LSTMs' outputs replaced by their centred moving average
  over a window, the rest of the trained model unchanged. If the edit score rises while the
  accuracy holds, the LSTM's sample-to-sample jitter is what costs the segmentation.

It writes results/diagnosis.json, which `python -m tools results` renders into docs/results.md,
and a picture of one trial (truth, as trained, LSTM smoothed).
"""

from __future__ import annotations

import json
import re
import struct
import zlib
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import export, jigsaws
from .metrics import segments, trial_metrics
from .model import ArmBranch, MRGNet
from .train import predict, tool_commit

# Moving-average windows in samples (10 Hz); 1 is the model as trained.
WINDOWS = (1, 5, 11, 21)
FIGURE_TRIAL = ("mrgnet", 0, 1, "Suturing_B001")  # variant, seed, split, trial
FIGURE_WINDOW = 21
FIGURE_PNG = "img/lstm_smoothing_mrgnet_split1_B001.png"
# The engine's ribbon colours (src/io/ribbon.rs PALETTE; a test keeps them equal), so the
# picture reads with the legend of the engine's own ribbons.
PALETTE = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (174, 199, 232), (255, 187, 120),
    (152, 223, 138), (255, 152, 150), (197, 176, 213), (196, 156, 148),
]
WEIGHTS_NAME = re.compile(r"^(?P<variant>[a-z_]+)_seed(?P<seed>\d+)_split(?P<split>\d+)\.safetensors$")


def jitter(x: torch.Tensor) -> float:
    """Mean absolute change between consecutive steps of x [T, C], over its mean absolute value."""
    return float((x[1:] - x[:-1]).abs().mean() / x.abs().mean().clamp(min=1e-12))


def moving_average(x: torch.Tensor, window: int) -> torch.Tensor:
    """Centred moving average over time of x [B, T, C], ends padded by repeating the end value."""
    if window == 1:
        return x
    if window % 2 == 0:
        raise ValueError(f"window must be odd, got {window}")
    h = F.pad(x.transpose(1, 2), (window // 2, window // 2), mode="replicate")
    return F.avg_pool1d(h, window, stride=1).transpose(1, 2)


def arm_branches(model: MRGNet) -> list[ArmBranch]:
    return [m for m in model.modules() if isinstance(m, ArmBranch)]


@contextmanager
def smoothed_lstms(model: MRGNet, window: int):
    """Within the block, every arm LSTM's output sequence is smoothed (forward hooks, removed on exit)."""
    handles = [b.lstm.register_forward_hook(lambda _m, _i, out: (moving_average(out[0], window), out[1])) for b in arm_branches(model)]
    try:
        yield
    finally:
        for h in handles:
            h.remove()


@contextmanager
def branch_outputs(model: MRGNet, store: dict):
    """Within the block, each forward pass appends each branch's output sequence [B, T8, C] to
    store["video_tcn"], store["arm_tcn"] or store["arm_lstm"] (one entry per arm)."""
    for k in ("video_tcn", "arm_tcn", "arm_lstm"):
        store[k] = []

    def keep(key, pick):
        return lambda _m, _i, out: store[key].append(pick(out))

    def channels_last(out):  # ED-TCNs give [B, C, T]
        return out.transpose(1, 2)

    handles = [model.video_tcn.register_forward_hook(keep("video_tcn", channels_last))] if model.cfg.uses_video else []
    for b in arm_branches(model):
        handles.append(b.tcn.register_forward_hook(keep("arm_tcn", channels_last)))
        handles.append(b.lstm.register_forward_hook(keep("arm_lstm", lambda out: out[0])))
    try:
        yield
    finally:
        for h in handles:
            h.remove()


def probe_trial(model: MRGNet, trial: jigsaws.Trial, norm: dict | None, windows=WINDOWS) -> dict:
    """Segments, branch jitter and the smoothing probe's metrics for one trial."""
    t = len(trial.labels)
    store: dict = {}
    with branch_outputs(model, store):
        pred, _ = predict(model, trial, norm, "cpu")
    out = {
        "segments_true": len(segments(trial.labels)),
        "segments_pred": len(segments(pred)),
        # Both arms' branches average into one figure per kind.
        "jitter": {k: float(np.mean([jitter(x[0, :t]) for x in xs])) for k, xs in store.items() if xs},
    }
    if arm_branches(model):
        out["lstm_smoothing"] = {}
        for w in windows:
            with smoothed_lstms(model, w):
                p, _ = predict(model, trial, norm, "cpu")
            m = trial_metrics(p, trial.labels)
            out["lstm_smoothing"][str(w)] = {"accuracy": m["accuracy"], "edit": m["edit"], "f1_50": m["f1_50"], "segments": len(segments(p))}
    return out


def fold_weights(runs: Path) -> dict[str, list[tuple[int, int, Path]]]:
    """(seed, split, path) of every fold weights file in runs/, per variant."""
    found: dict[str, list] = {}
    for p in sorted(Path(runs).glob("*.safetensors")):
        m = WEIGHTS_NAME.match(p.name)
        if m:
            found.setdefault(m["variant"], []).append((int(m["seed"]), int(m["split"]), p))
    return found


def mean_of(rows: list[tuple[int, dict]], path: tuple[str, ...]) -> float:
    """Mean over folds of the per-fold mean over (split, probe) rows, as the results table
    weighs folds: every fold counts once, however many trials or seeds it has."""
    by_fold: dict[int, list[float]] = {}
    for split, r in rows:
        for key in path:
            r = r[key]
        by_fold.setdefault(split, []).append(r)
    return float(np.mean([np.mean(v) for v in by_fold.values()]))


def summarise(rows: list[tuple[int, dict]]) -> dict:
    """The probes of one variant's (split, trial) rows, summarised as the results table does."""
    first = rows[0][1]
    out = {
        "trials": len(rows),
        "segments_true": mean_of(rows, ("segments_true",)),
        "segments_pred": mean_of(rows, ("segments_pred",)),
        "jitter": {k: mean_of(rows, ("jitter", k)) for k in first["jitter"]},
    }
    if "lstm_smoothing" in first:
        out["lstm_smoothing"] = {w: {k: mean_of(rows, ("lstm_smoothing", w, k)) for k in first["lstm_smoothing"][w]} for w in first["lstm_smoothing"]}
    return out


def png(path: Path, rows: list[np.ndarray], width: int = 1200, band: int = 40, gap: int = 10) -> None:
    """Write rows of per-sample class labels as coloured bands (a ribbon without text)."""
    h = len(rows) * band + (len(rows) + 1) * gap
    img = np.full((h, width + 2 * gap, 3), 255, np.uint8)
    colours = np.array(PALETTE, np.uint8)
    for i, labels in enumerate(rows):
        idx = (np.arange(width) * len(labels)) // width
        y = gap + i * (band + gap)
        img[y : y + band, gap : gap + width] = colours[np.asarray(labels)[idx] % len(PALETTE)][None, :, :]

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    raw = b"".join(b"\x00" + img[y].tobytes() for y in range(img.shape[0]))
    header = struct.pack(">IIBBBBB", img.shape[1], img.shape[0], 8, 2, 0, 0, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def diagnose(root: Path, runs: Path, out_json: Path, figure: Path | None, log=print) -> dict:
    weights = fold_weights(runs)
    if not weights:
        raise jigsaws.DataError(f"{runs}: no fold weights (<variant>_seed<s>_split<k>.safetensors); `python -m tools train` writes them")
    report = {"commit": tool_commit(), "windows": list(WINDOWS), "variants": {}}
    folds_cache: dict[int, tuple] = {}
    for variant, files in weights.items():
        per_trial = []
        for seed, split, path in files:
            model, cfg = export.load(path)
            if split not in folds_cache:
                _, test, _ = jigsaws.load_fold(root, split, cfg["gestures"], features_split=jigsaws.features_split_of(cfg))
                folds_cache[split] = test
            norm = cfg["normalisation"] if model.cfg.uses_kinematics else None
            for t in folds_cache[split]:
                per_trial.append((split, probe_trial(model, t, norm)))
                if figure is not None and (variant, seed, split, t.name) == FIGURE_TRIAL:
                    with smoothed_lstms(model, FIGURE_WINDOW):
                        smooth, _ = predict(model, t, norm, "cpu")
                    png(figure, [t.labels, predict(model, t, norm, "cpu")[0], smooth])
        report["variants"][variant] = summarise(per_trial) | {"folds": sorted({s for _, s, _ in files}), "seeds": sorted({s for s, _, _ in files})}
        v = report["variants"][variant]
        log(f"{variant}: {v['trials']} trials, segments {v['segments_pred']:.1f} predicted vs {v['segments_true']:.1f} true, jitter {v['jitter']}")
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(report, indent=1) + "\n")
    return report
