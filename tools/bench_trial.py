"""The whole-trial table of shipped weights files: the engine with each kernel family
(`MRGNET_KERNELS=gpu|cpu`) against PyTorch and ONNX Runtime on the same CPU, in alternating
rounds. Each contestant runs the file as a user gets it: every member, every speed, the
short-segment merge and the upsampling to every row, reading the trial from the data folder
(PyTorch and ONNX Runtime through the training tool's `predict_rows`, ONNX Runtime running
each member's ONNX export in place of PyTorch's forward)."""

import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from . import export, jigsaws
from .bench import TemporalGraph, check_onnx_member, export_temporal, ort_session, run_engine, spreads, timed, write_report
from .inference import predict_rows
from .train import batch_tensors

FAMILIES = ("gpu", "cpu")
DEFAULTS = (Path("weights/mrgnet_suturing_features.safetensors"), Path("weights/mrgnet_suturing_causal_features.safetensors"))


def ort_runner(members: list, work: Path, log):
    """`predict`'s signature over ONNX Runtime: each member exported once, and checked against
    PyTorch before its timings mean anything."""
    sessions = {}
    for i, m in enumerate(members):
        path = work / f"member{i}.onnx"
        tg = TemporalGraph(m.eval()).eval()
        export_temporal(tg, path)
        sessions[id(m)] = ort_session(path)
        check_onnx_member(tg, sessions[id(m)], log)

    def run(model, trial, norm, device):
        b = batch_tensors([trial], norm, "cpu")
        t = len(trial.labels)
        mask = (torch.arange(b["video"].shape[1]) < t).float().view(1, 1, -1)
        logits = sessions[id(model)].run(None, {"video": b["video"].numpy(), "left": b["left"].numpy(), "right": b["right"].numpy(), "mask": mask.numpy()})[0][0, :t]
        return logits.argmax(axis=1), logits
    return run


def bench_trial(weights: list[Path], root: Path, engine: Path, out_json: Path, rounds: int, trial: str, log=print) -> dict:
    torch.set_num_threads(os.cpu_count() or 1)
    work = Path("runs/bench")
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for w in weights:
        members, cfg = export.load_members(w)
        for m in members:
            m.eval()
        norm = cfg["normalisation"]
        stride, up, merge, speeds = export.sample_stride(cfg), export.upsample(cfg), export.min_segment(cfg), export.speeds(cfg)
        split = jigsaws.features_split_of(cfg) or 1
        arms = cfg["model"].get("arm_inputs", "euler")
        ort_run = ort_runner(members, work, log)

        def contestant(run):
            def f():
                tr = jigsaws.load_trial(root, trial, jigsaws.load_features(root, split), cfg["gestures"], arm_inputs=arms)
                return predict_rows(members, tr, norm, "cpu", stride, up, merge, speeds, **({} if run is None else {"run": run}))
            return f
        torch_f, ort_f = contestant(None), contestant(ort_run)
        log(f"{w}: {len(members)} member(s), speeds {list(speeds)}; warm-up")
        same = float(np.mean(torch_f() == ort_f()))
        times = {f"engine_{k}": [] for k in FAMILIES} | {"pytorch": [], "onnxruntime": []}
        counters = {}
        for r in range(rounds):
            for fam in FAMILIES:
                e = run_engine(engine, ["--stage", "trial", "--weights", str(w), "--trial", trial, "--data", str(root)], fam)
                times[f"engine_{fam}"].append(e["times_ms"][0])
                counters[fam] = e["counters"]
                adapter = e["adapter"]
            times["pytorch"].append(timed(torch_f))
            times["onnxruntime"].append(timed(ort_f))
            log(f"  round {r + 1}/{rounds}: " + ", ".join(f"{k} {v[-1]:.0f} ms" for k, v in times.items()))
        rows.append({"weights": str(w), "members": len(members), "speeds": list(speeds), "min_segment": merge, "trial": trial,
                     "pytorch_vs_onnxruntime_labels_same": same, "counters": counters} | spreads(times))
    report = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
        "engine_adapter": adapter,
        "pytorch": f"{torch.__version__} on cpu, {torch.get_num_threads()} threads",
        "onnxruntime": __import__("onnxruntime").__version__,
        "rounds": rounds,
        "rows": rows,
    }
    return write_report(report, out_json, trial_table, log)


def trial_table(report: dict) -> str:
    lines = [f"engine: {report['engine_adapter']} | PyTorch {report['pytorch']} | ONNX Runtime {report['onnxruntime']} CPU | median of {report['rounds']} alternating rounds", "",
             "| weights (whole trial) | engine, gpu kernels ms | engine, cpu kernels ms | PyTorch ms | ORT ms | gpu / cpu kernels | cpu kernels / PyTorch | cpu kernels / ORT |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in report["rows"]:
        g, c, p, o = (r[k]["median_ms"] for k in ("engine_gpu", "engine_cpu", "pytorch", "onnxruntime"))
        what = f"`{Path(r['weights']).name}` ({r['members']} x {len(r['speeds'])} runs), {r['trial']}"
        lines.append(f"| {what} | {g:.1f} | {c:.1f} | {p:.1f} | {o:.1f} | {g / c:.1f}x | {c / p:.2f}x | {c / o:.2f}x |")
    lines += ["", "| weights | kernels | dispatches | submits | read-backs | GFLOP necessary | executed / necessary | peak GPU MB |", "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in report["rows"]:
        for fam, c in r["counters"].items():
            lines.append(f"| `{Path(r['weights']).name}` | {fam} | {c['dispatches']} | {c['submits']} | {c['read_backs']} | {c['flops_necessary'] / 1e9:.2f} | "
                         f"{c['flops_executed'] / max(c['flops_necessary'], 1):.2f} | {c['peak_gpu_bytes'] / 1e6:.1f} |")
    return "\n".join(lines)
