"""docs/results.md generation from per-fold JSON records."""

import json

from tools import results
from tools.metrics import METRICS


def record(variant, seed, split, acc, edit, device="cpu (x86_64, 2 threads)"):
    mean = {k: 50.0 for k in METRICS} | {"accuracy": acc, "edit": edit}
    return {"variant": variant, "causal": False, "split": split, "seed": seed, "epochs": 100, "device": device,
            "train_seconds": 600.0, "seconds_per_epoch": 6.0, "trials": {}, "mean": mean}


def write_records(root, recs):
    for r in recs:
        p = root / r["variant"] / f"seed{r['seed']}" / f"split_{r['split']}.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(r))


def test_table_means_gaps_and_per_fold_rows(tmp_path):
    write_records(tmp_path / "results", [
        record("pure_kin", 0, 1, 80.0, 60.0),
        record("mrgnet", 0, 1, 80.0, 50.0),
        record("mrgnet", 0, 2, 90.0, 70.0, device="NVIDIA H100"),
        record("mrgnet", 1, 1, 85.0, 60.0),
    ])
    (tmp_path / "results" / "bench").mkdir()  # other result kinds are ignored
    out = tmp_path / "docs" / "results.md"
    results.write(tmp_path / "results", out)
    text = out.read_text()
    rows = [line for line in text.splitlines() if line.startswith("| mrgnet") or line.startswith("| pure_kin")]
    # MRG-Net first (the paper's model), then the ablations in their run order.
    assert rows[0].startswith("| mrgnet | 2 | 2 of 8 | 85.0 ± 4.1 | 60.0 ± 8.2 |")
    assert "87.9 / 89.3 | -2.9 / -29.3 | 6.0, 30 min, NVIDIA H100, cpu (x86_64, 2 threads) |" in rows[0]
    assert rows[1].startswith("| pure_kin | 1 | 1 of 8 | 80.0 ± 0.0 |")
    assert "--variant mrgnet --splits 1-8 --seeds 0,1` (100 epochs; folds done: 1, 2)" in text
    assert "| 1 | 1 (B) | 85.0 | 60.0 | 50.0 | 50.0 | 50.0 | 10 min |" in text
    assert "| 0 | 2 (C) | 90.0 | 70.0 |" in text
    assert "img/" not in text  # no figure unless it exists next to the page
