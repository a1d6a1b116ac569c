"""The engine against PyTorch eager and ONNX Runtime on the same weights and inputs, in one run,
alternating the contestants round by round (docs/performance.md).

Stages: ResNet-18 per frame (batch 1 and 32, 224x224), the temporal + graph part for T = 1000 and
5000 samples, and a whole trial end to end (file reading included). The engine runs as
`mrgnet bench stage` (one process per round: it warms up, then times one run and reports its
counters); PyTorch and ONNX Runtime are warmed up once, then timed once per round.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import export, jigsaws
from .model import TIME_MULTIPLE, ModelConfig, MRGNet
from .train import batch_tensors, pick_device, predict


class TemporalGraph(torch.nn.Module):
    """Features-mode MRG-Net for export: T is a multiple of 8 and the real-step mask is an
    input, so no Python arithmetic on T is traced and T stays dynamic."""

    def __init__(self, model: MRGNet):
        super().__init__()
        self.m = model

    def forward(self, video, left, right, mask):
        m = self.m
        s = m.video_tcn(video.transpose(1, 2), mask).transpose(1, 2)
        kl, kr = m.left(left, mask), m.right(right, mask)
        h = torch.stack([s, kl, kr], dim=2).flatten(0, 1)
        for layer in m.gcn:
            h = F.relu(layer(h))
        return m.fc(h.reshape(video.shape[0], video.shape[1], -1))


def temporal_inputs(t: int, seed: int, device):
    g = torch.Generator().manual_seed(seed)
    t8 = -(-t // TIME_MULTIPLE) * TIME_MULTIPLE
    x = [torch.randn(1, t8, d, generator=g).to(device) for d in (128, 13, 13)]
    mask = (torch.arange(t8) < t).float().view(1, 1, t8).to(device)
    for v in x:
        v[:, t:] = 0
    return (*x, mask)


def export_onnx(model: MRGNet, frames_model: MRGNet, out: Path, log) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    tg = TemporalGraph(model).eval()
    tpath, rpath = out / "temporal.onnx", out / "resnet18.onnx"
    # Distinct example tensors (the exporter has merged aliased inputs before) of a length that
    # is not the benchmark's, with T marked dynamic.
    ex = temporal_inputs(104, 1, "cpu")
    torch.onnx.export(tg, ex, str(tpath), input_names=["video", "left", "right", "mask"], output_names=["logits"],
                      dynamic_axes={"video": {1: "T"}, "left": {1: "T"}, "right": {1: "T"}, "mask": {2: "T"}, "logits": {1: "T"}}, dynamo=False)
    frames = torch.randn(2, 3, 224, 224)
    torch.onnx.export(frames_model.resnet.eval(), (frames,), str(rpath), input_names=["frames"], output_names=["u"],
                      dynamic_axes={"frames": {0: "N"}, "u": {0: "N"}}, dynamo=False)
    log(f"exported {tpath} and {rpath}")
    return tpath, rpath


def ort_session(path: Path):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = os.cpu_count() or 1
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-30))


def check_onnx(tg, resnet, ort_t, ort_r, log) -> dict:
    """ONNX Runtime must agree with PyTorch before its timings mean anything."""
    out = {}
    with torch.inference_mode():
        for t in (37, 1000):
            x = temporal_inputs(t, 7, "cpu")
            ref = tg(*x).numpy()
            got = ort_t.run(None, {k: v.numpy() for k, v in zip(["video", "left", "right", "mask"], x)})[0]
            out[f"temporal_T{t}"] = rel_err(got[:, :t], ref[:, :t])
        fr = torch.randn(3, 3, 224, 224)
        out["resnet_b3"] = rel_err(ort_r.run(None, {"frames": fr.numpy()})[0], resnet(fr).numpy())
    log("ONNX Runtime vs PyTorch, relative error: " + ", ".join(f"{k} {v:.1e}" for k, v in out.items()))
    bad = {k: v for k, v in out.items() if v > 1e-4}
    if bad:
        raise SystemExit(f"ONNX export disagrees with PyTorch: {bad}")
    return out


def run_engine(engine: Path, args: list[str]) -> dict:
    env = dict(os.environ)
    env.setdefault("XDG_RUNTIME_DIR", "/tmp")
    p = subprocess.run([str(engine), "bench", "stage", "--runs", "1", *args], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"engine failed: {p.stderr.strip()}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def timed(f) -> float:
    start = time.perf_counter()
    f()
    return (time.perf_counter() - start) * 1e3


def bench(weights: Path, root: Path, engine: Path, out_json: Path, rounds: int, device_name: str, trial: str, log=print) -> dict:
    device = pick_device(device_name)
    torch.set_num_threads(os.cpu_count() or 1)
    model, cfg = export.load(weights)
    model.eval()
    torch.manual_seed(0)
    frames_model = MRGNet(ModelConfig(input_mode="frames", num_classes=cfg["model"]["num_classes"])).eval()
    work = Path("runs/bench")
    frames_weights = work / "frames_random.safetensors"
    export.save(frames_model, frames_weights, cfg["gestures"], cfg["normalisation"], {"trained_on": "random init (benchmark only)"})
    # The ONNX export and its check against PyTorch run on CPU, before the models move to the
    # benchmark's device.
    tpath, rpath = export_onnx(model, frames_model, work, log)
    ort_t, ort_r = ort_session(tpath), ort_session(rpath)
    onnx_check = check_onnx(TemporalGraph(model).eval(), frames_model.resnet, ort_t, ort_r, log)
    model.to(device)
    frames_model.to(device)
    tg = TemporalGraph(model).eval()

    vocab = cfg["gestures"]
    split = jigsaws.features_split_of(cfg) or 1

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize()

    def torch_resnet(b):
        x = torch.randn(b, 3, 224, 224, device=device)

        def f():
            with torch.inference_mode():
                frames_model.resnet(x)
            sync()
        return f

    def ort_resnet(b):
        x = np.random.default_rng(0).standard_normal((b, 3, 224, 224), dtype=np.float32)
        return lambda: ort_r.run(None, {"frames": x})

    def torch_temporal(t):
        x = [v.to(device) for v in temporal_inputs(t, 3, "cpu")]

        def f():
            with torch.inference_mode():
                tg(*x)
            sync()
        return f

    def ort_temporal(t):
        x = {k: v.numpy() for k, v in zip(["video", "left", "right", "mask"], temporal_inputs(t, 3, "cpu"))}
        return lambda: ort_t.run(None, x)

    def torch_trial():
        tr = jigsaws.load_trial(root, trial, jigsaws.load_features(root, split), vocab)
        predict(model, tr, cfg["normalisation"], device)
        sync()

    def ort_trial():
        tr = jigsaws.load_trial(root, trial, jigsaws.load_features(root, split), vocab)
        b = batch_tensors([tr], cfg["normalisation"], "cpu")
        t = len(tr.labels)
        mask = (torch.arange(b["video"].shape[1]) < t).float().view(1, 1, -1)
        ort_t.run(None, {"video": b["video"].numpy(), "left": b["left"].numpy(), "right": b["right"].numpy(), "mask": mask.numpy()})

    fw = str(frames_weights)
    stages = [
        ("resnet18 batch 1 (224x224)", torch_resnet(1), ort_resnet(1), ["--weights", fw, "--stage", "resnet", "--batch", "1"]),
        ("resnet18 batch 32 (224x224)", torch_resnet(32), ort_resnet(32), ["--weights", fw, "--stage", "resnet", "--batch", "32"]),
        ("temporal+graph T=1000", torch_temporal(1000), ort_temporal(1000), ["--weights", str(weights), "--stage", "temporal", "--t", "1000"]),
        ("temporal+graph T=5000", torch_temporal(5000), ort_temporal(5000), ["--weights", str(weights), "--stage", "temporal", "--t", "5000"]),
        (f"whole trial {trial}", torch_trial, ort_trial, ["--weights", str(weights), "--stage", "trial", "--trial", trial, "--data", str(root)]),
    ]
    results = []
    for name, tf, of, eargs in stages:
        log(f"{name}: warm-up")
        tf()
        of()
        times = {"engine": [], "pytorch": [], "onnxruntime": []}
        counters = None
        for r in range(rounds):
            e = run_engine(engine, eargs)
            times["engine"].append(e["times_ms"][0])
            counters = e["counters"]
            adapter = e["adapter"]
            times["pytorch"].append(timed(tf))
            times["onnxruntime"].append(timed(of))
            log(f"  round {r + 1}/{rounds}: " + ", ".join(f"{k} {v[-1]:.0f} ms" for k, v in times.items()))
        row = {"stage": name, "counters": counters}
        for k, v in times.items():
            row[k] = {"median_ms": statistics.median(v), "min_ms": min(v), "max_ms": max(v), "runs": v}
        results.append(row)
    report = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
        "engine_adapter": adapter,
        "pytorch": f"{torch.__version__} on {device}" + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else f", {torch.get_num_threads()} threads"),
        "onnxruntime": __import__("onnxruntime").__version__,
        "rounds": rounds,
        "onnx_vs_pytorch_rel_err": onnx_check,
        "stages": results,
    }
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(report, indent=1) + "\n")
    log("")
    log(table(report))
    log(f"wrote {out_json}")
    return report


def table(report: dict) -> str:
    lines = [f"engine: {report['engine_adapter']} | PyTorch {report['pytorch']} | ONNX Runtime {report['onnxruntime']} CPU | median of {report['rounds']} alternating rounds", "",
             "| stage | engine ms | PyTorch ms | ORT ms | engine / PyTorch | engine / ORT |", "|---|---:|---:|---:|---:|---:|"]
    for s in report["stages"]:
        e, p, o = (s[k]["median_ms"] for k in ("engine", "pytorch", "onnxruntime"))
        lines.append(f"| {s['stage']} | {e:.1f} | {p:.1f} | {o:.1f} | {e / p:.1f}x | {e / o:.1f}x |")
    lines += ["", "| stage | dispatches | submits | read-backs | MB up | MB down | GFLOP necessary | executed / necessary | peak GPU MB |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in report["stages"]:
        c = s["counters"]
        lines.append(f"| {s['stage']} | {c['dispatches']} | {c['submits']} | {c['read_backs']} | {c['bytes_uploaded'] / 1e6:.2f} | {c['bytes_read_back'] / 1e6:.2f} | "
                     f"{c['flops_necessary'] / 1e9:.2f} | {c['flops_executed'] / max(c['flops_necessary'], 1):.2f} | {c['peak_gpu_bytes'] / 1e6:.1f} |")
    return "\n".join(lines)
