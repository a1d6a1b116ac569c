"""What the Python wrapper adds to an inference: `model.predict(trial)` on a whole trial against
the CLI's own timing of the same work (`mrgnet bench stage --stage trial`: reading the trial,
the inference, the read-back), alternating round by round on one machine; medians.

    python python/examples/overhead.py [--weights W] [--trial T] [--rounds 7] [--data DIR]
"""

import argparse
import json
import os
import statistics
import subprocess
import time
from pathlib import Path

import mrgnet

root = Path(__file__).resolve().parents[2]
ap = argparse.ArgumentParser()
ap.add_argument("--weights", type=Path, default=root / "weights" / "mrgnet_suturing_features.safetensors")
ap.add_argument("--trial", default="Suturing_B001")
ap.add_argument("--rounds", type=int, default=7)
ap.add_argument("--data", type=Path, default=Path(os.environ.get("MRGNET_DATA", root.parent / "shared" / "jigsaws")))
ap.add_argument("--cli", type=Path, default=root / "target" / "release" / "mrgnet")
a = ap.parse_args()

engine = mrgnet.Engine()
model = engine.load(a.weights)
trial = mrgnet.jigsaws.load_trial(a.data, a.trial)
model.predict(trial)  # the warm-up, as the CLI's bench stage makes one
py_ms, cli_ms = [], []
for r in range(a.rounds):
    out = subprocess.run([str(a.cli), "bench", "stage", "--stage", "trial", "--runs", "1", "--weights", str(a.weights), "--trial", a.trial, "--data", str(a.data)],
                         capture_output=True, text=True, check=True)
    cli_ms.append(json.loads(out.stdout.strip().splitlines()[-1])["times_ms"][0])
    start = time.perf_counter()
    p = model.predict(trial)
    p.labels, p.probabilities, p.segments  # what a caller reads, converted
    py_ms.append((time.perf_counter() - start) * 1e3)
    print(f"round {r + 1}/{a.rounds}: CLI {cli_ms[-1]:.1f} ms, Python {py_ms[-1]:.1f} ms")
c, p = statistics.median(cli_ms), statistics.median(py_ms)
print(f"{engine.adapter}\n{a.weights.name} on {a.trial}: CLI {c:.1f} ms, Python {p:.1f} ms (medians of {a.rounds}): "
      f"the wrapper adds {100 * (p - c) / c:+.1f}%")
