"""Which gestures a LOUO row confuses: frames of each true gesture by the gesture predicted.

    python -m tools.experiments.confusion [--runs runs] [--data ../shared/jigsaws] [ROW ...]

reads each row's LOUO fold weights in runs/ (default: the search's choice), labels every test
trial of every fold as the row's record was scored (the file's sample rate, upsampling, ensemble
and `min_segment`), and adds up a confusion matrix over all of them: rows the true gesture, columns
the predicted one, in frames at 10 Hz. It writes `results/confusion.json` (`--json`; rows run
before are kept), which `python -m tools results` draws into docs/results.md with each gesture's
recall and precision.

Each trial's accuracy is checked against the row's record of that fold and seed: the counts are
those of the predictions the table scored, and a trial that differs is named in the record.
A few seconds per fold and member on one CPU thread.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

from .. import export
from ..diagnose import fold_weights
from ..jigsaws import DataError
from ..metrics import accuracy
from ..search_offline import WINNER_20
from ..fold_runs import record_path, tool_commit, weights_norm, weights_test_trials
from ..inference import predict_rows
from . import write_record

ROWS = (f"mrgnet@{WINNER_20.name}",)
DEFINITIONS = "gestures_definitions.txt"


def gesture_names(root: Path) -> dict[str, str]:
    """The dataset's names of its gestures ('G1': 'Reaching for needle with right hand'), from
    its definitions file beside the task folders; none where the copy has no such file."""
    path = Path(root) / DEFINITIONS
    if not path.is_file():
        return {}
    return {g: name.strip() for name, g in re.findall(r'"([^"]+)"\s*:\s*"(G\d+)"', path.read_text())}


def recorded_accuracy(results: Path, row: str, seed: int, split: int) -> dict[str, float]:
    path = record_path(results, row, seed, split)
    if not path.is_file():
        raise DataError(f"{path}: no record for these fold weights; score the fold first (python -m tools train)")
    return {name: m["accuracy"] for name, m in json.loads(path.read_text())["trials"].items()}


def row_confusion(files: list[tuple[int, int, Path]], root: Path, results: Path, row: str, log=print) -> dict:
    gestures, counts, trials, mismatched = None, None, 0, []
    for seed, split, path in sorted(files):
        members, cfg = export.load_members(path)
        if gestures is None:
            gestures = list(cfg["gestures"])
            counts = np.zeros((len(gestures), len(gestures)), dtype=np.int64)
        elif list(cfg["gestures"]) != gestures:
            raise DataError(f"{path}: gestures {cfg['gestures']} differ from the row's other folds ({gestures})")
        recorded = recorded_accuracy(results, row, seed, split)
        for trial in weights_test_trials(root, split, cfg)[0]:
            pred = predict_rows(members, trial, weights_norm(members[0], cfg), "cpu", export.sample_stride(cfg), export.upsample(cfg), export.min_segment(cfg), export.speeds(cfg))
            true = np.asarray(trial.labels)
            np.add.at(counts, (true, pred), 1)
            trials += 1
            if trial.name not in recorded or abs(accuracy(pred, true) - recorded[trial.name]) > 1e-9:
                mismatched.append(f"seed {seed} split {split} {trial.name}")
        log(f"  {row} seed {seed} split {split}: {trials} trials so far")
    return {
        "runs": [[s, k] for s, k, _ in sorted(files)],
        "trials": trials,
        "gestures": gestures,
        "counts": counts.tolist(),
        "mismatched_trials": mismatched,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.experiments.confusion", description=__doc__.split("\n\n")[0])
    ap.add_argument("rows", nargs="*", default=list(ROWS), help="rows of the results page (default: the search's choice)")
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--data", type=Path, default=Path("../shared/jigsaws"))
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--json", type=Path, default=Path("results/confusion.json"))
    a = ap.parse_args(argv)
    weights = fold_weights(a.runs)
    record = json.loads(a.json.read_text()) if a.json.is_file() else {"rows": {}}
    record["names"] = gesture_names(a.data) or record.get("names", {})
    for row in a.rows:
        if row not in weights:
            print(f"{row}: no fold weights in {a.runs}", file=sys.stderr)
            continue
        r = row_confusion(weights[row], a.data, a.results, row, log=lambda m: print(m, file=sys.stderr))
        record["rows"][row] = r | {"commit": tool_commit()}
        c = np.asarray(r["counts"])
        print(f"{row}: {r['trials']} trials, {c.sum()} frames, accuracy over frames {100 * np.trace(c) / c.sum():.1f}%"
              + (f"; {len(r['mismatched_trials'])} trials differ from the records" if r["mismatched_trials"] else ""))
    write_record(a.json, record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
