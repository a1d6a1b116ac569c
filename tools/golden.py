"""Golden test vectors for the engine: small models with random weights, their inputs, every
intermediate and the logits, so the engine's tests check parity with PyTorch without it.

For each case NAME, tests/fixtures holds NAME.weights.safetensors (exactly what `export.save`
writes) and NAME.golden.safetensors: `input.video` ([T, feature_dim] features, or
[T, 3, H, W] frames already normalised), `input.left`, `input.right` ([T, arm_dim], already
z-scored), and `out.u`, `out.s`, `out.k_left`, `out.k_right` (or `out.k`), `out.gcn<i>`
([T, 3, hidden]), `out.logits` ([T, classes]), `out.labels` (argmax, as float32). T is not a
multiple of 8, so the model's padding is exercised. An ensemble's case (`ENSEMBLES`) has each
member's intermediates and logits as `out.member<i>.<name>`, and as `out.logits` the log of the
members' mean class probabilities.

`merge_short.golden.safetensors` holds no model: random labels in runs of 1 to 12 samples, mostly short,
(`input.labels`, float32) with random class scores in quarters (`input.probs`, [T, classes],
so that sums tie), and
what the tool's `inference.merge_short` makes of them for each `min_segment` in MERGES
(`out.min<n>`), so that the engine's own rule (`model::segments::merge_short`) is held to the
tool's on many merges, not only on the hand cases both test.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
import numpy as np
from safetensors.torch import save_file

from . import export
from .metrics import trial_metrics
from .inference import merge_short
from .model import VARIANTS, ModelConfig, MRGNet

SMALL = dict(hidden=16, kernel=9, encoder=[8, 12, 16], decoder=[12, 16, 16], num_classes=10)
GESTURES = ["G1", "G2", "G3", "G4", "G5", "G6", "G8", "G9", "G10", "G11"]


def cases():
    yield "features_mrgnet_seed0", ModelConfig(**SMALL), 0, 21
    yield "features_mrgnet_seed1", ModelConfig(**SMALL), 1, 45
    yield "features_mrgnet_causal", ModelConfig(causal=True, **SMALL), 2, 21
    for v in VARIANTS[1:]:
        yield f"features_{v}", ModelConfig(variant=v, **SMALL), 3, 19
    yield "frames_mrgnet", ModelConfig(input_mode="frames", resnet_width=8, image_size=64, **SMALL), 4, 5
    # Zero-delay causal models, the ones the engine streams: every variant, T not a multiple of 8.
    for v in VARIANTS:
        yield f"features_{v}_zero_delay", ModelConfig(variant=v, causal=True, zero_delay=True, **SMALL), 5, 45 if v == "mrgnet" else 21
    yield "frames_mrgnet_zero_delay", ModelConfig(input_mode="frames", resnet_width=8, image_size=64, causal=True, zero_delay=True, **SMALL), 6, 11
    # The arm LSTM at the ED-TCN's bottleneck (format 3): offline, and streamed, with the arms
    # apart and together. Its width is the encoder's last, here unlike hidden, so that neither
    # can stand in for the other.
    mid = dict(SMALL, encoder=[8, 12, 20], arm_lstm="bottleneck")
    yield "features_mrgnet_bottleneck", ModelConfig(**mid), 7, 45
    yield "features_mrgnet_bottleneck_zero_delay", ModelConfig(causal=True, zero_delay=True, **mid), 8, 45
    yield "features_mrgnet_bottleneck_causal", ModelConfig(causal=True, **mid), 10, 21
    yield "features_tcn_kv_nosplit_bottleneck_zero_delay", ModelConfig(variant="tcn_kv_nosplit", causal=True, zero_delay=True, **mid), 9, 21
    # Two levels, as Lea et al.'s ED-TCN (time_multiple 4), offline and streamed.
    two = dict(mid, encoder=[8, 20], decoder=[12, 16])
    yield "features_mrgnet_bottleneck_2levels", ModelConfig(**two), 11, 23
    yield "features_mrgnet_bottleneck_2levels_zero_delay", ModelConfig(causal=True, zero_delay=True, **two), 12, 23
    # Arms that take their 19 recorded variables, or 7 without rotation (format 4).
    yield "features_mrgnet_bottleneck_matrix", ModelConfig(arm_inputs="matrix", arm_dim=19, **mid), 13, 45
    yield "features_tcn_kv_no_rotation", ModelConfig(variant="tcn_kv", arm_inputs="no_rotation", arm_dim=7, **SMALL), 14, 21
    # An ensemble of the shipped model's kind (format 5).
    yield "features_mrgnet_bottleneck_matrix_ensemble", ModelConfig(arm_inputs="matrix", arm_dim=19, **mid), 15, 45
    # And of stage 15's choice, the LSTMs beside their ED-TCNs.
    yield "features_mrgnet_matrix_ensemble", ModelConfig(arm_inputs="matrix", arm_dim=19, **SMALL), 18, 45


# Cases whose file is an ensemble (format 5), and how many members; member i is seeded seed + i.
ENSEMBLES = {"features_mrgnet_bottleneck_matrix_ensemble": 3, "features_mrgnet_matrix_ensemble": 3}


def randomise_batchnorm(model: MRGNet, g: torch.Generator) -> None:
    """Fresh BatchNorms are the identity; random statistics make the engine's folding count."""
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.bias.data.copy_(torch.randn(m.num_features, generator=g) * 0.1)


def random_model(cfg: ModelConfig, seed: int, g: torch.Generator) -> MRGNet:
    torch.manual_seed(seed)
    model = MRGNet(cfg)
    # Biases start at zero; random ones test that the engine adds them.
    with torch.no_grad():
        for pname, p in model.named_parameters():
            if pname.endswith("bias"):
                p.copy_(torch.randn(p.shape, generator=g) * 0.1)
        randomise_batchnorm(model, g)
    return model.eval()


def write_case(out: Path, name: str, cfg: ModelConfig, seed: int, t: int) -> None:
    g = torch.Generator().manual_seed(seed)
    models = [random_model(cfg, seed + i, g) for i in range(ENSEMBLES.get(name, 1))]
    if cfg.input_mode == "frames":
        video = torch.randn(t, 3, cfg.image_size, cfg.image_size, generator=g)
    else:
        video = torch.randn(t, cfg.feature_dim, generator=g)
    left, right = torch.randn(t, cfg.arm_dim, generator=g), torch.randn(t, cfg.arm_dim, generator=g)
    tensors = {"input.video": video, "input.left": left, "input.right": right}
    every = []
    for i, model in enumerate(models):
        with torch.inference_mode():
            logits, inter = model(video[None], left[None], right[None], intermediates=True)
        prefix = f"member{i}." if len(models) > 1 else ""
        for k, v in inter.items():
            tensors[f"out.{prefix}{k}"] = v[0]
        every.append(logits[0])
    if len(models) > 1:
        for i, lg in enumerate(every):
            tensors[f"out.member{i}.logits"] = lg
        # The members' mean probabilities, as a logit (the engine's ensemble output).
        logits = torch.stack([torch.softmax(lg.double(), dim=1) for lg in every]).mean(dim=0).log()
    else:
        logits = every[0]
    tensors["out.logits"] = logits
    tensors["out.labels"] = logits.argmax(dim=1).to(torch.float32)
    norm = {f"{a}_{s}": [0.0 if s == "mean" else 1.0] * cfg.arm_dim for a in ("left", "right") for s in ("mean", "std")}
    export.save(models, out / f"{name}.weights.safetensors", GESTURES, norm, {"golden_seed": seed})
    save_file({k: v.float().contiguous().clone() for k, v in tensors.items()}, str(out / f"{name}.golden.safetensors"), metadata={"case": name, "T": str(t)})


MERGE_CASE = "merge_short"
MERGES = (2, 3, 5, 8)


def write_merge_case(out: Path, t: int = 600, classes: int = 10, seed: int = 19) -> None:
    rng = np.random.default_rng(seed)
    runs = np.minimum(rng.geometric(0.3, size=t), 12)
    labels = np.repeat(rng.integers(0, classes, size=t), runs)[:t]
    # Quarters, so that two neighbours' sums tie exactly in either language and the left one of
    # equals is exercised; float32 as the engine holds them, summed in float64 by both.
    probs = (rng.integers(0, 5, size=(t, classes)) / 4).astype(np.float32)
    tensors = {"input.labels": labels.astype(np.float32), "input.probs": probs}
    for n in MERGES:
        merged = merge_short(labels, probs.astype(np.float64), n)
        if (merged == labels).all():
            raise ValueError(f"{MERGE_CASE}: min_segment {n} merges nothing")
        tensors[f"out.min{n}"] = merged.astype(np.float32)
    save_file({k: torch.from_numpy(v) for k, v in tensors.items()}, str(out / f"{MERGE_CASE}.golden.safetensors"), metadata={"case": MERGE_CASE, "T": str(t)})


METRICS_CASE = "metrics_cases"
# Hand-made cases, as letters, one per position. The first is the audit's: the old rule (match
# among unused true segments only) gives F1@10 57.1 where the standard rule gives 28.6.
METRIC_HAND_CASES = [
    ("AAAAAAAAAABBAA", "AAAAAABAAAAAAC"),
    ("AAAAAAAAAABBBBBBBBBB", "AAAAAAAAAAAAAABBBBBB"),
    ("AAAAAAAAAA", "AAAAABAAAA"),
    ("AAAABBBBAAAA", "AAAAAAAAAAAA"),
    ("AAAABBBBAAAA", "BBBBAAAABBBB"),
    ("AABBCCAABBCC", "AABBCCAABBCC"),
    ("AAAAAAAABBBBAAAAAAAA", "AAAABAAAAAAAAAAAAAAA"),
    ("A", "B"),
    ("A", "A"),
]


def f1_reference(pred, true, overlap: float) -> float:
    """The standard segmental F1, written as the published evaluation code computes it, apart
    from tools/metrics.py: a row of IoUs against every true segment, zero where the labels
    differ, its argmax (the first on a tie); a hit when it reaches `overlap` and that true
    segment has no hit yet."""
    def runs(seq):
        seq = np.asarray(list(seq))
        edges = np.flatnonzero(seq[1:] != seq[:-1]) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [len(seq)]])
        return seq[starts], starts, ends

    pl, ps, pe = runs(pred)
    tl, ts, te = runs(true)
    hits = np.zeros(len(tl), bool)
    tp = fp = 0
    for j in range(len(pl)):
        inter = np.minimum(pe[j], te) - np.maximum(ps[j], ts)
        union = np.maximum(pe[j], te) - np.minimum(ps[j], ts)
        iou = inter / union * (tl == pl[j])
        idx = int(np.argmax(iou))
        if iou[idx] >= overlap and not hits[idx]:
            tp += 1
            hits[idx] = True
        else:
            fp += 1
    fn = len(tl) - hits.sum()
    precision = tp / (tp + fp)
    recall = tp / (tp + fn)
    return float(2 * precision * recall / (precision + recall) * 100) if tp else 0.0


def write_metrics_cases(out: Path, n: int = 3000, seed: int = 41) -> None:
    """tests/fixtures/metrics_cases.json: each case's truth and prediction (a letter per
    position) and every metric `trial_metrics` gives, with F1 from `f1_reference`; both
    languages' tests check their metrics against it. Random cases are short, over few labels,
    with many short runs, so that segments overlap several others of their label."""
    rng = np.random.default_rng(seed)
    pairs = list(METRIC_HAND_CASES)
    for _ in range(n):
        t = int(rng.integers(1, 40))
        k = int(rng.integers(1, 5))
        pairs.append(tuple("".join("ABCD"[int(x)] for x in np.repeat(rng.integers(0, k, size=t), np.minimum(rng.geometric(0.35, size=t), 8))[:t]) for _ in range(2)))
    cases = []
    for true, pred in pairs:
        m = trial_metrics(list(pred), list(true))
        m |= {f"f1_{int(o * 100)}": f1_reference(pred, true, o) for o in (0.10, 0.25, 0.50)}
        cases.append({"truth": true, "pred": pred} | m)
    doc = {"about": "Metric cases for tools/metrics.py and src/metrics.rs: F1 from a plain reference of the standard rule (tools/golden.py f1_reference); python -m tools golden --only metrics_cases writes it.", "hand_made": len(METRIC_HAND_CASES), "cases": cases}
    (out / f"{METRICS_CASE}.json").write_text(json.dumps(doc, separators=(",", ":")) + "\n")


def write_all(out: Path, only: list[str] | None = None) -> None:
    """Every case, or those named in `only` (the other files stay as they are: cases written
    by an older format version keep testing that the engine still reads it)."""
    out.mkdir(parents=True, exist_ok=True)
    for name, cfg, seed, t in cases():
        if only and name not in only:
            continue
        write_case(out, name, cfg, seed, t)
        print(f"wrote {name} (T={t})")
    if not only or MERGE_CASE in only:
        write_merge_case(out)
        print(f"wrote {MERGE_CASE}")
    if not only or METRICS_CASE in only:
        write_metrics_cases(out)
        print(f"wrote {METRICS_CASE}")
    total = sum(p.stat().st_size for p in out.glob("*.safetensors"))
    print(f"{total / 1e6:.2f} MB in {out}")
