"""The live models' push latency against the issue's 10 ms p99 budget: `mrgnet bench stream
--json` on each weights file, with the software adapter's compute on the submitting thread
(`LP_NUM_THREADS=0`, what the stream commands choose) and on the driver's pool of one worker a
core (its default), in alternating rounds; medians over the rounds. A hardware driver ignores
the variable, so there the two settings measure the same thing twice. With `before` (another
build of the engine), the rounds alternate the two builds instead, both inline."""

import json
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

from .bench import write_report

DEFAULTS = (Path("weights/mrgnet_suturing_causal_features.safetensors"), Path("weights/pure_kin_suturing_live.safetensors"))
BUDGET_MS = 10.0


def settings() -> dict[str, str]:
    return {"inline": "0", "pool": str(os.cpu_count() or 1)}


def ways(engine: Path, before: Path | None) -> dict[str, tuple[Path, str]]:
    """What the rounds alternate, each an engine and its LP_NUM_THREADS: lavapipe's compute
    inline and on its pool, or with `before` this build and that one, both inline."""
    if before is None:
        return {name: (engine, threads) for name, threads in settings().items()}
    return {"now": (engine, "0"), "before": (before, "0")}


def run_stream(engine: Path, weights: Path, root: Path, trial: str, threads: str) -> dict:
    env = dict(os.environ, LP_NUM_THREADS=threads)
    env.setdefault("XDG_RUNTIME_DIR", "/tmp")
    p = subprocess.run([str(engine), "bench", "stream", "--json", "--weights", str(weights), "--trial", trial, "--data", str(root)], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        raise SystemExit(f"{engine} bench stream --weights {weights}: {p.stderr.strip()}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def bench_live(weights: list[Path], root: Path, engine: Path, out_json: Path, rounds: int, trial: str, log=print, before: Path | None = None) -> dict:
    way = ways(engine, before)
    runs = {(str(w), s): [] for w in weights for s in way}
    adapter = None
    for r in range(rounds):
        # Which way goes first alternates, so a slow phase of the machine hits both.
        order = list(way.items())[:: 1 if r % 2 == 0 else -1]
        for name, (build, threads) in order:
            for w in weights:
                v = run_stream(build, w, root, trial, threads)
                adapter = v["adapter"]
                runs[(str(w), name)].append(v)
                p99 = " / ".join(f"{d['latency_ms']['p99']:.1f}" for d in v["by_delay"])
                log(f"round {r + 1}/{rounds} {name:6s} {w.name}: p99 {p99} ms")
    rows = []
    for (w, name), vs in runs.items():
        delays = [d["delay_s"] for d in vs[0]["by_delay"]]
        med = lambda key, q, i: statistics.median(v["by_delay"][i][key][q] for v in vs)
        rows.append({
            "weights": w, "setting": name, "engine": str(way[name][0]), "lp_num_threads": way[name][1],
            "dispatches_per_push": vs[0]["per_sample"]["dispatches"],
            "by_delay": [{"delay_s": d, "p50_ms": med("latency_ms", "p50", i), "p99_ms": med("latency_ms", "p99", i), "age_p99_ms": med("age_ms", "p99", i)} for i, d in enumerate(delays)],
            "runs": vs,
        })
    report = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cores",
        "adapter": adapter, "trial": trial, "rounds": rounds, "budget_p99_ms": BUDGET_MS, "rows": rows,
    }
    return write_report(report, out_json, live_table, log)


def live_table(report: dict) -> str:
    lines = [f"{report['adapter']}, {report['trial']}; medians of {report['rounds']} alternating rounds", "",
             "| weights | engine, lavapipe's compute | dispatches per push | push p50 ms | push p99 ms, each delay | within the 10 ms p99 |", "|---|---|---:|---:|---|---|"]
    for r in report["rows"]:
        d = r["by_delay"]
        p50 = f"{min(x['p50_ms'] for x in d):.2f}-{max(x['p50_ms'] for x in d):.2f}"
        p99 = " / ".join(f"{x['p99_ms']:.1f}" for x in d)
        ok = "yes" if all(x["p99_ms"] <= report["budget_p99_ms"] for x in d) else "no"
        how = {"inline": "inline (`LP_NUM_THREADS=0`)", "now": "this build, inline", "before": f"`{r.get('engine')}`, inline"}.get(
            r["setting"], f"pool of {r['lp_num_threads']} (the driver's default)")
        lines.append(f"| `{Path(r['weights']).name}` | {how} | {r['dispatches_per_push']:.1f} | {p50} | {p99} | {ok} |")
    return "\n".join(lines)
