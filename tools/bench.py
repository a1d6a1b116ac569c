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
from .inference import predict
from .train import batch_tensors, pick_device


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


def temporal_inputs(t: int, seed: int, device, arm_dim: int = 13, feature_dim: int = 128):
    g = torch.Generator().manual_seed(seed)
    t8 = -(-t // TIME_MULTIPLE) * TIME_MULTIPLE
    x = [torch.randn(1, t8, d, generator=g).to(device) for d in (feature_dim, arm_dim, arm_dim)]
    mask = (torch.arange(t8) < t).float().view(1, 1, t8).to(device)
    for v in x:
        v[:, t:] = 0
    return (*x, mask)


def export_temporal(tg: "TemporalGraph", path: Path) -> None:
    """The temporal + graph part as ONNX with T dynamic. Distinct example tensors (the exporter
    has merged aliased inputs before) of a length that is not the benchmark's."""
    ex = temporal_inputs(104, 1, "cpu", tg.m.cfg.arm_dim, tg.m.cfg.feature_dim)
    torch.onnx.export(tg, ex, str(path), input_names=["video", "left", "right", "mask"], output_names=["logits"],
                      dynamic_axes={"video": {1: "T"}, "left": {1: "T"}, "right": {1: "T"}, "mask": {2: "T"}, "logits": {1: "T"}}, dynamo=False)


def export_onnx(model: MRGNet, frames_model: MRGNet, out: Path, log) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    tpath, rpath = out / "temporal.onnx", out / "resnet18.onnx"
    export_temporal(TemporalGraph(model).eval(), tpath)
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


def check_onnx_member(tg, sess, log) -> dict:
    """One exported temporal graph against PyTorch, at two lengths."""
    out = {}
    with torch.inference_mode():
        for t in (37, 1000):
            x = temporal_inputs(t, 7, "cpu", tg.m.cfg.arm_dim)
            ref = tg(*x).numpy()
            got = sess.run(None, {k: v.numpy() for k, v in zip(["video", "left", "right", "mask"], x)})[0]
            out[f"temporal_T{t}"] = rel_err(got[:, :t], ref[:, :t])
    bad = {k: v for k, v in out.items() if v > 1e-4}
    if bad:
        raise SystemExit(f"ONNX export disagrees with PyTorch: {bad}")
    log("ONNX Runtime vs PyTorch, relative error: " + ", ".join(f"{k} {v:.1e}" for k, v in out.items()))
    return out


def check_onnx(tg, resnet, ort_t, ort_r, log) -> dict:
    """ONNX Runtime must agree with PyTorch before its timings mean anything."""
    out = check_onnx_member(tg, ort_t, log)
    with torch.inference_mode():
        fr = torch.randn(3, 3, 224, 224)
        out["resnet_b3"] = rel_err(ort_r.run(None, {"frames": fr.numpy()})[0], resnet(fr).numpy())
    log(f"ONNX Runtime vs PyTorch, ResNet-18 batch 3: relative error {out['resnet_b3']:.1e}")
    if out["resnet_b3"] > 1e-4:
        raise SystemExit(f"ONNX export disagrees with PyTorch: resnet_b3 {out['resnet_b3']:.1e}")
    return out


def run_engine(engine: Path, args: list[str], family: str | None = None) -> dict:
    """One `mrgnet bench stage` run's JSON; with `family`, that kernel family forced."""
    env = dict(os.environ) | ({"MRGNET_KERNELS": family} if family else {})
    env.setdefault("XDG_RUNTIME_DIR", "/tmp")
    p = subprocess.run([str(engine), "bench", "stage", "--runs", "1", *args], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"engine{f' ({family} kernels)' if family else ''} failed: {p.stderr.strip()}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def one_model(weights: Path, work: Path, log=print) -> tuple[MRGNet, dict, Path]:
    """The model a benchmark runs, its config and the file the engine is to load: the file's
    one model, or an ensemble's member 0 written alone to `work`. One model against one model:
    an ensemble's members are alike and each costs the same (the engine's run of all of them
    costs as many times), as does each run at another speed (`speeds`), which the copy leaves
    out too. It leaves out `min_segment`: its merge runs on the CPU after the read-back,
    negligible beside the inference, and the PyTorch side has no such step."""
    members, cfg = export.load_members(weights)
    if len(members) == 1 and len(export.speeds(cfg)) == 1:
        return members[0].eval(), cfg, weights
    alone = Path(work) / "member0.safetensors"
    provenance = {k: cfg[k] for k in ("trained_on", "features", "seed") if k in cfg}
    export.save(members[0], alone, cfg["gestures"], cfg["normalisation"], provenance, export.sample_stride(cfg), export.upsample(cfg))
    left_out = [f"{len(members)} members" if len(members) > 1 else "", f"speeds {list(export.speeds(cfg))}" if len(export.speeds(cfg)) > 1 else "", f"min_segment {export.min_segment(cfg)}" if export.min_segment(cfg) > 1 else ""]
    log(f"benchmarking one model at its own speed ({alone}), without the file's " + ", ".join(w for w in left_out if w))
    return members[0].eval(), export.read_config(alone), alone


def timed(f) -> float:
    start = time.perf_counter()
    f()
    return (time.perf_counter() - start) * 1e3


def bench(weights: Path, root: Path, engine: Path, out_json: Path, rounds: int, device_name: str, trial: str, log=print) -> dict:
    device = pick_device(device_name)
    torch.set_num_threads(os.cpu_count() or 1)
    work = Path("runs/bench")
    model, cfg, weights = one_model(weights, work, log)
    torch.manual_seed(0)
    arms = {k: cfg["model"][k] for k in ("arm_inputs", "arm_dim") if k in cfg["model"]}
    frames_model = MRGNet(ModelConfig(input_mode="frames", num_classes=cfg["model"]["num_classes"], **arms)).eval()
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
    # Every contestant runs the samples the engine takes: every stride-th feature row.
    stride = export.sample_stride(cfg)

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
        x = [v.to(device) for v in temporal_inputs(t, 3, "cpu", model.cfg.arm_dim)]

        def f():
            with torch.inference_mode():
                tg(*x)
            sync()
        return f

    def ort_temporal(t):
        x = {k: v.numpy() for k, v in zip(["video", "left", "right", "mask"], temporal_inputs(t, 3, "cpu", model.cfg.arm_dim))}
        return lambda: ort_t.run(None, x)

    def torch_trial():
        tr = jigsaws.load_trial(root, trial, jigsaws.load_features(root, split), vocab, arm_inputs=cfg["model"].get("arm_inputs", "euler")).every(stride)
        predict(model, tr, cfg["normalisation"], device)
        sync()

    def ort_trial():
        tr = jigsaws.load_trial(root, trial, jigsaws.load_features(root, split), vocab, arm_inputs=cfg["model"].get("arm_inputs", "euler")).every(stride)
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
        results.append({"stage": name, "counters": counters} | spreads(times))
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
    return write_report(report, out_json, table, log)


def spreads(times: dict[str, list[float]]) -> dict:
    """Each contestant's median, min and max over the rounds, with every run."""
    return {k: {"median_ms": statistics.median(v), "min_ms": min(v), "max_ms": max(v), "runs": v} for k, v in times.items()}


def write_report(report: dict, out_json: Path, table, log) -> dict:
    """`report` as JSON at `out_json`, and its `table` in the log."""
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


class TorchStream:
    """PyTorch stepping a zero-delay causal model one sample at a time, its state carried over:
    the engine's scheme (src/model/stream/), the honest anchor for its per-sample latency.
    Each convolution keeps the last K inputs of its level, each encoder level its previous
    output, each LSTM its (h, c) (one at an ED-TCN's bottleneck steps with its deepest
    pooling); a push runs only the levels due at that sample."""

    def __init__(self, model: MRGNet):
        cfg = model.cfg
        if not (cfg.causal and cfg.zero_delay):
            raise ValueError("TorchStream steps zero-delay causal models only")
        self.m, self.k, self.t = model, cfg.kernel, 0
        self.tcns = ([model.video_tcn] if cfg.uses_video else []) + [a.tcn for a in self.arms()]
        self.state = [self.fresh(tcn) for tcn in self.tcns]
        self.lstm = [None for _ in self.arms()]

    def arms(self):
        if not self.m.cfg.uses_kinematics:
            return []
        return [self.m.kin] if self.m.cfg.variant == "tcn_kv_nosplit" else [self.m.left, self.m.right]

    def fresh(self, tcn):
        return {"enc": [[] for _ in tcn.enc], "prev": [None] * len(tcn.enc), "mid": None, "dec": [[] for _ in tcn.dec], "src": [None] * len(tcn.dec)}

    def conv(self, conv, window: list) -> torch.Tensor:
        """The newest output of a causal conv over its input history `window` ([C] each)."""
        x = torch.stack(window[-self.k:], dim=1)  # [C, <=K]
        x = F.pad(x, (self.k - x.shape[1], 0))
        y = (conv.weight * x[None]).sum(dim=(1, 2)) + conv.bias
        y = F.relu(y)
        return y / (y.max() + 1e-5)

    def step_tcn(self, tcn, st, x: torch.Tensor, t: int) -> torch.Tensor:
        levels = len(tcn.enc)
        for l, conv in enumerate(tcn.enc):
            if t % (1 << l):
                break
            st["enc"][l].append(x)
            del st["enc"][l][: -self.k]
            y = self.conv(conv, st["enc"][l])
            n = t >> l
            if n % 2 == 0:
                pooled = y if n == 0 else torch.maximum(st["prev"][l], y)
                if l + 1 < levels:
                    x = pooled
                elif tcn.mid_lstm is not None:
                    y_mid, st["mid"] = tcn.mid_lstm(pooled[None, None], st["mid"])
                    st["src"][0] = y_mid[0, 0]
                else:
                    st["src"][0] = pooled
            st["prev"][l] = y
            if n % 2:
                break
        for m, conv in enumerate(tcn.dec):
            shift = levels - 1 - m
            if t % (1 << shift):
                continue
            st["dec"][m].append(st["src"][m])  # nearest upsampling: the latest source value
            del st["dec"][m][: -self.k]
            d = self.conv(conv, st["dec"][m])
            if m + 1 < len(tcn.dec):
                st["src"][m + 1] = d
            else:
                out = d
        return out

    @torch.inference_mode()
    def push(self, video, left, right) -> torch.Tensor:
        cfg, t, nodes = self.m.cfg, self.t, []
        i = 0
        if cfg.uses_video:
            nodes.append(self.step_tcn(self.tcns[0], self.state[0], video, t))
            i = 1
        inputs = [torch.cat([left, right])] if cfg.variant == "tcn_kv_nosplit" else [left, right]
        for a, (arm, x) in enumerate(zip(self.arms(), inputs)):
            tcn_out = self.step_tcn(self.tcns[i + a], self.state[i + a], x, t)
            if arm.lstm is None:  # the LSTM sits in the ED-TCN
                nodes.append(tcn_out)
                continue
            y, self.lstm[a] = arm.lstm(x[None, None], self.lstm[a])
            nodes.append((tcn_out + y[0, 0]) / 2)
        if self.m.cfg.relations:
            h = torch.stack(nodes)[None]
            for layer in self.m.gcn:
                h = F.relu(layer(h))
            feat = h.flatten()
        else:
            feat = torch.cat(nodes)
        self.t += 1
        return self.m.fc(feat)


def stream_model(weights: Path | None, gestures: list[str], log, path: Path = Path("runs/bench/stream_random.safetensors")) -> tuple[MRGNet, dict, Path]:
    """The zero-delay causal model to stream: `weights`, or a full-size one with random weights
    (latency does not depend on the values) over the data's `gestures`, written for the engine
    to load too (it checks a trial's transcription against them)."""
    if weights is not None:
        m, cfg = export.load(weights)
        return m, cfg, weights
    torch.manual_seed(0)
    m = MRGNet(ModelConfig(causal=True, zero_delay=True, num_classes=len(gestures))).eval()
    norm = {f"{a}_{s}": [0.0 if s == "mean" else 1.0] * 13 for a in ("left", "right") for s in ("mean", "std")}
    export.save(m, path, gestures, norm, {"trained_on": "random init (benchmark only)"})
    log(f"wrote {path} (full-size zero-delay causal MRG-Net, random weights)")
    m, cfg = export.load(path)
    return m, cfg, path


def round_medians(runs: list[dict]) -> dict:
    """Each latency statistic and the rate as the median over rounds, with every round kept."""
    return {
        "latency_ms": {k: statistics.median(r["latency_ms"][k] for r in runs) for k in ("p50", "p99", "max")},
        "samples_per_s": statistics.median(r["samples_per_s"] for r in runs),
        "runs": runs,
    }


def bench_stream(weights: Path | None, root: Path, engine: Path, out_json: Path, trial: str, rounds: int = 3, log=print) -> dict:
    """Per-sample latency of streaming one real trial: the engine (`mrgnet bench stream`) and
    PyTorch stepping the same model with the same state, alternating round by round so that a
    noisy machine's slow phases hit both; medians over the rounds. PyTorch's stepped logits
    are checked against its own offline run first."""
    torch.set_num_threads(os.cpu_count() or 1)
    model, cfg, path = stream_model(weights, jigsaws.vocabulary(root), log)
    split = jigsaws.features_split_of(cfg) or 1
    tr = jigsaws.load_trial(root, trial, jigsaws.load_features(root, split), cfg["gestures"], arm_inputs=cfg["model"].get("arm_inputs", "euler")).every(export.sample_stride(cfg))
    b = batch_tensors([tr], cfg["normalisation"], "cpu")
    t = len(tr.labels)
    video, left, right = b["video"][0, :t], b["left"][0, :t], b["right"][0, :t]
    with torch.inference_mode():
        offline = model(video[None], left[None], right[None])[0]
    env = dict(os.environ)
    env.setdefault("XDG_RUNTIME_DIR", "/tmp")
    q = lambda v, x: float(np.percentile(v, x, method="inverted_cdf"))
    engine_runs, torch_runs, err = [], [], 0.0
    for r in range(rounds):
        st = TorchStream(model)
        times, stepped = [], []
        for i in range(t):
            start = time.perf_counter()
            stepped.append(st.push(video[i], left[i], right[i]))
            times.append((time.perf_counter() - start) * 1e3)
        err = max(err, rel_err(torch.stack(stepped).numpy(), offline.numpy()))
        if err > 1e-4:
            raise SystemExit(f"the PyTorch stream disagrees with its offline run: {err:.1e}")
        torch_runs.append({"latency_ms": {"p50": q(times, 50), "p99": q(times, 99), "max": max(times)}, "samples_per_s": t / (sum(times) / 1e3)})
        p = subprocess.run([str(engine), "bench", "stream", "--json", "--weights", str(path), "--trial", trial, "--data", str(root)], capture_output=True, text=True, env=env)
        if p.returncode != 0:
            raise SystemExit(f"engine failed: {p.stderr.strip()}")
        engine_runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
        log(f"round {r + 1}/{rounds}: engine p50 {engine_runs[-1]['latency_ms']['p50']:.1f} ms, PyTorch p50 {torch_runs[-1]['latency_ms']['p50']:.1f} ms")
    log(f"PyTorch stepped vs offline logits: relative error {err:.1e}")

    e = engine_runs[-1]
    report = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
        "trial": trial,
        "samples": t,
        "sample_rate_hz": cfg["sample_rate_hz"],
        "weights": str(path),
        "rounds": rounds,
        "engine": {"adapter": e["adapter"], "per_sample": e["per_sample"]} | round_medians(engine_runs),
        "pytorch": {"version": torch.__version__, "threads": torch.get_num_threads()} | round_medians(torch_runs),
        "pytorch_stepped_vs_offline_rel_err": err,
    }
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(report, indent=1) + "\n")
    log(stream_table(report))
    log(f"wrote {out_json}")
    return report


def stream_table(r: dict) -> str:
    e, p = r["engine"], r["pytorch"]
    rows = [("engine", e["adapter"], e["latency_ms"], e["samples_per_s"]), ("PyTorch stepping", f"{p['version']} CPU, {p['threads']} threads", p["latency_ms"], p["samples_per_s"])]
    # Records before the rate was kept are of 10 Hz models.
    rate = r.get("sample_rate_hz", 10)
    lines = [f"{r['trial']}, {r['samples']} samples, streamed one at a time; medians of {r['rounds']} alternating rounds", "", f"| contestant | on | p50 ms | p99 ms | max ms | samples/s | x {rate:g} Hz |", "|---|---|---:|---:|---:|---:|---:|"]
    for name, on, lat, sps in rows:
        lines.append(f"| {name} | {on} | {lat['p50']:.2f} | {lat['p99']:.2f} | {lat['max']:.2f} | {sps:.0f} | {sps / rate:.0f}x |")
    return "\n".join(lines)
