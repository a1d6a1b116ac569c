"""Where the spurious segments come from: probes of the trained LOUO fold weights.

`python -m tools diagnose` reads the fold weights that training wrote to runs/ and each fold's
test trials, and measures per variant:

- segments per trial, predicted against the ground truth (over-segmentation);
- per branch (video ED-TCN, arm ED-TCN, arm LSTM), how much its output changes from one sample
  to the next ("change") and how much it varies over the trial at all ("spread"), both relative
  to its mean absolute value: a smooth branch has a small change and a large spread, a
  collapsed one a small spread;
- probes without retraining: one part's output replaced by its centred moving average over the
  trial, the rest of the trained model unchanged. The arm LSTMs over several windows; as
  controls, the arm ED-TCNs, the video ED-TCN and the logits themselves. If smoothing only the
  LSTMs does what smoothing the logits does, the label flips enter through the LSTMs.

It writes results/diagnosis.json, which `python -m tools results` renders into docs/results-appendix.md,
and a picture of one trial (truth, as trained, LSTMs smoothed).
"""

from __future__ import annotations

import json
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
from .fold_runs import FOLD_WEIGHTS, tool_commit, weights_norm, weights_test_trials
from .inference import predict

# Moving-average windows in samples (10 Hz) for the LSTM probe; the controls and the picture use
# WINDOW.
LSTM_WINDOWS = (5, 11, 21)
WINDOW = 21
CONTROLS = ("arm_tcn", "video_tcn", "logits")
BRANCHES = ("video_tcn", "arm_tcn", "arm_lstm")
FIGURE_TRIAL = {"variant": "mrgnet", "seed": 0, "split": 1, "trial": "Suturing_B001"}
FIGURE_PNG = "img/lstm_smoothing_mrgnet_split1_B001.png"
# The engine's ribbon colours (src/io/ribbon.rs PALETTE; a test keeps them equal), so the
# picture reads with the legend of the engine's own ribbons.
PALETTE = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (174, 199, 232), (255, 187, 120),
    (152, 223, 138), (255, 152, 150), (197, 176, 213), (196, 156, 148),
]


def change(x: torch.Tensor) -> float:
    """Mean absolute change between consecutive steps of x [T, C] (T >= 2), over its mean absolute value."""
    return float((x[1:] - x[:-1]).abs().mean() / x.abs().mean().clamp(min=1e-12))


def spread(x: torch.Tensor) -> float:
    """Mean over channels of x [T, C]'s standard deviation over time, over its mean absolute value."""
    return float(x.std(dim=0, unbiased=False).mean() / x.abs().mean().clamp(min=1e-12))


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


def parts(model: MRGNet, part: str) -> list[torch.nn.Module]:
    """The modules whose output is the named part (one per arm for the arm parts)."""
    if part == "video_tcn":
        return [model.video_tcn] if model.cfg.uses_video else []
    if part == "arm_tcn":
        return [b.tcn for b in arm_branches(model)]
    if part == "arm_lstm":
        return [b.lstm for b in arm_branches(model)]
    if part == "logits":
        return [model.fc]
    raise ValueError(f"unknown part {part!r}")


# The parts' outputs over the padded length T8: ED-TCNs [B, C, T8], the LSTM (out [B, T8, H],
# state), the head [B, T8, classes]. These two turn them into [B, T8, C] and back.
def sequence(part: str, out):
    if part == "arm_lstm":
        return out[0]
    return out.transpose(1, 2) if part.endswith("_tcn") else out


def with_sequence(part: str, out, seq):
    if part == "arm_lstm":
        return (seq, out[1])
    return seq.transpose(1, 2) if part.endswith("_tcn") else seq


@contextmanager
def hooks(modules_and_fns):
    handles = [m.register_forward_hook(fn) for m, fn in modules_and_fns]
    try:
        yield
    finally:
        for h in handles:
            h.remove()


def smoothed(model: MRGNet, part: str, window: int, t: int):
    """Within the block, the part's output is smoothed over a trial's first t (real) steps; the
    padded steps after them are left out of the average and kept as they are."""

    def fn(_m, _i, out):
        seq = sequence(part, out)
        seq = torch.cat([moving_average(seq[:, :t], window), seq[:, t:]], dim=1)
        return with_sequence(part, out, seq)

    return hooks([(m, fn) for m in parts(model, part)])


def captured(model: MRGNet, store: dict):
    """Within the block, each forward pass appends each branch's output [B, T8, C] to
    store[branch] (one entry per arm for the arm branches)."""
    pairs = []
    for part in BRANCHES:
        store[part] = []
        for m in parts(model, part):
            pairs.append((m, lambda _m, _i, out, part=part: store[part].append(sequence(part, out))))
    return hooks(pairs)


def scores(pred: np.ndarray, labels: np.ndarray) -> dict:
    m = trial_metrics(pred, labels)
    return {"accuracy": m["accuracy"], "edit": m["edit"], "f1_50": m["f1_50"], "segments": len(segments(pred))}


def probe_trial(model: MRGNet, trial: jigsaws.Trial, norm: dict | None, device="cpu", lstm_windows=LSTM_WINDOWS, window=WINDOW) -> tuple[dict, dict]:
    """(the probe's numbers, the predictions as trained and smoothed) for one trial."""
    t = len(trial.labels)
    store: dict = {}
    with captured(model, store):
        pred, _ = predict(model, trial, norm, device)
    out = {
        "segments_true": len(segments(trial.labels)),
        # The arms' branches average into one figure per kind.
        "branches": {
            k: {"change": float(np.mean([change(x[0, :t]) for x in xs])), "spread": float(np.mean([spread(x[0, :t]) for x in xs]))}
            for k, xs in store.items()
            if xs
        },
        "as_trained": scores(pred, trial.labels),
        "smoothed": {},
    }
    preds = {"as_trained": pred}
    plan = ([("arm_lstm", w) for w in lstm_windows] if arm_branches(model) else []) + [(p, window) for p in CONTROLS if parts(model, p)]
    for part, w in plan:
        with smoothed(model, part, w, t):
            p, _ = predict(model, trial, norm, device)
        out["smoothed"].setdefault(part, {})[str(w)] = scores(p, trial.labels)
        preds[f"{part}_{w}"] = p
    return out, preds


def summarise(rows: list[tuple[int, str, dict]]) -> dict:
    """One variant's (split, trial, probe) rows: every number as [mean, std] over folds of its
    per-fold mean, the results table's weighting (a fold counts once, whatever its trials or
    seeds)."""

    def walk(path, sample):
        if isinstance(sample, dict):
            return {k: walk(path + (k,), v) for k, v in sample.items()}
        by_fold: dict[int, list[float]] = {}
        for split, _, r in rows:
            for key in path:
                r = r[key]
            by_fold.setdefault(split, []).append(r)
        means = [np.mean(v) for v in by_fold.values()]
        return [float(np.mean(means)), float(np.std(means))]

    return walk((), rows[0][2]) | {"trials": len({(s, n) for s, n, _ in rows})}


def png(path: Path, rows: list[np.ndarray], min_width: int = 1200, band: int = 40, gap: int = 10) -> None:
    """Write rows of per-sample class labels as coloured bands (a ribbon without text), at least
    one pixel per sample so no one-sample segment drops out of the picture."""
    width = max(min_width, max(len(r) for r in rows))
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


def fold_weights(runs: Path) -> dict[str, list[tuple[int, int, Path]]]:
    """(seed, split, path) of every fold weights file in runs/, per variant."""
    if not Path(runs).is_dir():
        raise jigsaws.DataError(f"{runs}: no such folder (`python -m tools train` writes fold weights there)")
    found: dict[str, list] = {}
    for p in sorted(Path(runs).glob("*.safetensors")):
        m = FOLD_WEIGHTS.match(p.name)
        if m:
            found.setdefault(m["variant"], []).append((int(m["seed"]), int(m["split"]), p))
    if not found:
        raise jigsaws.DataError(f"{runs}: no fold weights (<variant>_seed<s>_split<k>.safetensors); `python -m tools train` writes them")
    return found


def diagnose(root: Path, runs: Path, out_json: Path, docs: Path | None, device="cpu", log=print) -> dict:
    """Probe every fold weights file in runs/; write out_json and (if docs is given) the picture
    under docs/."""
    weights = fold_weights(runs)
    report = {"commit": tool_commit(), "lstm_windows": list(LSTM_WINDOWS), "window": WINDOW, "variants": {}}
    tests: dict[tuple, list] = {}  # test trials per (split, features, gestures)
    for variant, files in weights.items():
        # The probes take apart the paper's arm branch (an ED-TCN beside an LSTM) at 10 Hz; a
        # model with the LSTM inside its ED-TCN has no such parts.
        # A file that merges short segments (min_segment) would be probed without its merge.
        files = [f for f in files if (c := export.read_config(f[2]))["model"].get("arm_lstm", "parallel") == "parallel" and export.sample_stride(c) == 1 and export.min_segment(c) <= 1]
        if not files:
            log(f"{variant}: skipped (its arm LSTM sits in the ED-TCN, it runs below 10 Hz, or it merges short segments; the probes are of the paper's arm branch at 10 Hz as trained)")
            continue
        rows = []
        for seed, split, path in files:
            model, cfg = export.load(path)
            model.to(device)
            key = (split, jigsaws.features_split_of(cfg), tuple(cfg["gestures"]))
            if key not in tests:
                tests[key] = weights_test_trials(root, split, cfg)[0]
            for t in tests[key]:
                probe, preds = probe_trial(model, t, weights_norm(model, cfg), device)
                rows.append((split, t.name, probe))
                here = {"variant": variant, "seed": seed, "split": split, "trial": t.name}
                if docs is not None and here == FIGURE_TRIAL:
                    png(Path(docs) / FIGURE_PNG, [t.labels, preds["as_trained"], preds[f"arm_lstm_{WINDOW}"]])
                    report["figure"] = here | {"window": WINDOW, "png": FIGURE_PNG}
        v = report["variants"][variant] = summarise(rows) | {"folds": sorted({s for _, s, _ in files}), "seeds": sorted({s for s, _, _ in files})}
        log(f"{variant}: {v['trials']} trials, segments {v['as_trained']['segments'][0]:.1f} predicted vs {v['segments_true'][0]:.1f} true")
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(report, indent=1) + "\n")
    return report
