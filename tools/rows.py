"""The facts of each LOUO row, as `results/summary.json` gives them and `docs/results.md`'s table
shows them: means over all 8 folds and over the clean folds (those whose test users were never
validation users of a search), what the row takes as input, whether it is online, and whether its
records can be checked (predictions kept, F1 by the standard rule, committed code)."""

from __future__ import annotations

import numpy as np

from .metrics import METRICS, METRICS_VERSION

TEST_USER = dict(enumerate("BCDEFGHI", 1))
INPUTS = {"pure_kin": "kinematics", "pure_vis": "features"}
# A causal row's decision delay, in samples at most: the ED-TCN's time multiple less one (the
# engine's 8-sample blocks).
CAUSAL_DELAY_SAMPLES = 7
FEATURE_RATE_HZ = 10.0


def base_variant(name: str) -> str:
    """`mrgnet_causal@smooth_cosine` -> `mrgnet`."""
    return name.split("@")[0].replace("_causal", "").replace("_zero_delay", "")


def clean_folds() -> list[int]:
    """The outer folds whose test user was never a validation user of a search."""
    from .recipe import TUNE_FOLDS, validation_user

    seen = {validation_user(j) for j in TUNE_FOLDS}
    return sorted(k for k, u in TEST_USER.items() if u not in seen)


def fold_means(recs: list[dict], key: str) -> dict[int, float]:
    """A metric per fold, averaged over the seeds run on it."""
    folds = sorted({r["split"] for r in recs})
    return {f: float(np.mean([r["mean"][key] for r in recs if r["split"] == f])) for f in folds}


def segment_means(recs: list[dict]) -> tuple[float, float] | None:
    """Predicted and true segments per trial over every scored trial, if every record counts them."""
    trials = [m for r in recs for m in r["trials"].values()]
    if not trials or any("segments" not in m for m in trials):
        return None
    return float(np.mean([m["segments"] for m in trials])), float(np.mean([m["true_segments"] for m in trials]))


def dirty(rec: dict) -> bool:
    """Whether a record was written by code with uncommitted changes (training or scoring), or
    names no commit. A record renewed (`train --renew`) with its runs trained again is judged by
    its renewal alone: committed code trained it again and reproduced its scores. Renewals that
    predate the `retrained` field (2026-12-24) all trained again (runs/ held no weights)."""
    named = lambda c: str(c or "")  # noqa: E731
    own = any(named(rec.get(k)).endswith("-dirty") or named(rec.get(k)) == "unknown" for k in ("commit", "scoring_commit"))
    renewed = rec.get("renewed")
    if renewed:
        again = named(renewed.get("commit")).endswith("-dirty")
        return again if renewed.get("retrained", True) else (again or own)
    return own


def provenance(recs: list[dict]) -> dict:
    n = len(recs)
    standard = sum(r.get("metrics") == METRICS_VERSION for r in recs)
    return {
        "records": n,
        "with_predictions": sum("predictions" in r for r in recs),
        "f1_rule": "standard" if standard == n else "old" if standard == 0 else "mixed",
        "from_uncommitted_code": sum(dirty(r) for r in recs),
        "replaced": sum("replaced" in r for r in recs),
    }


def stats(recs: list[dict]) -> dict:
    """Means (and std over folds) of every metric, and segment counts, over `recs`' folds."""
    per_fold = {k: list(fold_means(recs, k).values()) for k in METRICS}
    seg = segment_means(recs)
    return {"folds": sorted({r["split"] for r in recs})} | {k: float(np.mean(v)) for k, v in per_fold.items()} | \
        {f"{k}_std": float(np.std(v)) for k, v in per_fold.items()} | \
        {"segments_per_trial": seg[0] if seg else None, "true_segments_per_trial": seg[1] if seg else None}


def delay_s(name: str, recs: list[dict]) -> float | None:
    """How long after a sample its label is final: for zero-delay rows their delay filter's
    look-ahead (0 without one), at most the causal delay for causal ones, None offline."""
    if "_zero_delay" in name:
        r = recs[0].get("recipe", {})
        return (r.get("lookahead", 0) or 0) * (r.get("sample_stride", 1) or 1) / FEATURE_RATE_HZ
    if "_causal" in name:
        stride = recs[0].get("recipe", {}).get("sample_stride", 1) or 1
        return CAUSAL_DELAY_SAMPLES * stride / FEATURE_RATE_HZ
    return None


def row(name: str, recs: list[dict]) -> dict:
    """One object of `results/summary.json`."""
    clean = [r for r in recs if r["split"] in clean_folds()]
    online = "_causal" in name or "_zero_delay" in name
    seeds = sorted({r["seed"] for r in recs})
    out = {"row": name, "variant": base_variant(name), "recipe": name.split("@")[1] if "@" in name else "paper",
           "inputs": INPUTS.get(base_variant(name), "features+kinematics"), "online": online, "delay_s": delay_s(name, recs),
           "seeds": seeds} | stats(recs)
    out["clean"] = ({"count": len({r["split"] for r in clean})} | stats(clean)) if clean else {"count": 0, "folds": []}
    return out | provenance(recs)


def summary(runs: dict[str, list[dict]]) -> list[dict]:
    return [row(name, recs) for name, recs in runs.items()]


def marks(p: dict) -> str:
    """A row's note on what can be checked of it, empty when everything can."""
    notes = []
    if p["with_predictions"] < p["records"]:
        notes.append("no predictions kept" if not p["with_predictions"] else f"predictions in {p['with_predictions']} of {p['records']} records")
    if p["f1_rule"] != "standard":
        notes.append("F1 by the old rule" if p["f1_rule"] == "old" else "F1 by the old rule in some records")
    if p["from_uncommitted_code"]:
        notes.append(f"{p['from_uncommitted_code']} of {p['records']} records from uncommitted code")
    if p["replaced"]:
        notes.append(f"{p['replaced']} of {p['records']} records trained again in place of ones that did not reproduce (`replaced`)")
    return "; ".join(notes)


def cell(s: dict, key: str) -> str:
    return f"{s[key]:.1f} ± {s[key + '_std']:.1f}"


def table(rows: list[dict], chosen: str | None) -> list[str]:
    """The page's table: every row over all its folds and over its clean folds, side by side."""
    out = ["| row | seeds x folds | accuracy | edit | F1@10 | F1@25 | F1@50 | segments per trial (true) | clean folds | clean: accuracy / edit / F1@50 | records |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = f"`{r['row']}`" + (" **(chosen)**" if chosen and r["row"] == f"mrgnet@{chosen}" else "")
        seg = f"{r['segments_per_trial']:.1f} ({r['true_segments_per_trial']:.1f})" if r["segments_per_trial"] is not None else "—"
        c = r["clean"]
        clean = f"{c['accuracy']:.1f} / {c['edit']:.1f} / {c['f1_50']:.1f}" if c["count"] else "—"
        out.append(f"| {name} | {len(r['seeds'])} x {len(r['folds'])} | " + " | ".join(cell(r, k) for k in METRICS) +
                   f" | {seg} | {c['count']} of {len(clean_folds())} | {clean} | {marks(r) or 'checkable'} |")
    return out


PAPER = {  # JIGSAWS Suturing LOUO, accuracy / edit (Long et al. 2021, Tables I and III)
    "mrgnet": (87.9, 89.3),
    "gcn_kv": (86.8, 87.4),
    "tcn_kv": (86.2, 86.1),
    "pure_kin": (82.6, 86.6),
    "pure_vis": (81.7, 86.5),
    "tcn_kv_nosplit": (None, None),
}

# LOUO split k leaves out the k-th user.
# Table order: the paper's model first, then the ablations in the order they are run.
ORDER = ("mrgnet", "pure_kin", "pure_vis", "tcn_kv", "tcn_kv_nosplit", "gcn_kv")

ABLATIONS = ORDER[1:]


def pm(v, digits: int = 1) -> str:
    return f"{v[0]:.{digits}f} ± {v[1]:.{digits}f}"


def fmt(vals) -> str:
    return f"{np.mean(vals):.1f} ± {np.std(vals):.1f}"


def order_key(name: str):
    base = base_variant(name)
    return (ORDER.index(base) if base in ORDER else len(ORDER), name)


def by_seed(recs: list[dict]) -> dict[int, list[dict]]:
    """A row's records per seed, seeds in order (records come sorted by seed, then split)."""
    out = {}
    for r in recs:
        out.setdefault(r["seed"], []).append(r)
    return out


def matched(runs: dict[str, list[dict]], name: str, other: str) -> tuple[list[dict], list[dict]]:
    """The records of rows `name` and `other` whose (seed, fold) both have."""
    both = {(r["seed"], r["split"]) for r in runs[name]} & {(r["seed"], r["split"]) for r in runs[other]}
    return [r for r in runs[name] if (r["seed"], r["split"]) in both], [r for r in runs[other] if (r["seed"], r["split"]) in both]


def folds_ahead(runs: dict[str, list[dict]], name: str, other: str) -> tuple[int, int, int]:
    """On how many of the matched folds row `name` scores above `other` in accuracy and in edit,
    and of how many (a mean over folds can hide one fold that decides it)."""
    a_recs, b_recs = matched(runs, name, other)
    counts = []
    for key in ("accuracy", "edit"):
        mine, theirs = fold_means(a_recs, key), fold_means(b_recs, key)
        counts.append(sum(mine[f] > theirs[f] for f in mine))
    return counts[0], counts[1], len({r["split"] for r in a_recs})


def compare(runs: dict[str, list[dict]], name: str, other: str, same_seeds: bool = False):
    """Row `name` against row `other` on the folds both have: those folds, the table cells
    ("a vs b (diff)") for accuracy, edit and F1@50, and the differences of the printed figures.
    With `same_seeds`, each side keeps only the runs whose (seed, fold) the other has too."""
    a_recs, b_recs = matched(runs, name, other) if same_seeds else (runs[name], runs[other])
    common = sorted({r["split"] for r in a_recs} & {r["split"] for r in b_recs})
    cells, diff = [], {}
    if not common:
        return common, cells, diff
    for key in ("accuracy", "edit", "f1_50"):
        mine, theirs = fold_means(a_recs, key), fold_means(b_recs, key)
        a, b = np.mean([mine[f] for f in common]), np.mean([theirs[f] for f in common])
        diff[key] = round(round(a, 1) - round(b, 1), 1)
        cells.append(f"{a:.1f} vs {b:.1f} ({diff[key]:+.1f})")
    return common, cells, diff


def reference_row(name: str) -> str:
    """The MRG-Net row another row is compared with: the same delay setting and recipe
    (`pure_kin_causal@smooth_cosine` -> `mrgnet_causal@smooth_cosine`)."""
    return "mrgnet" + name[len(base_variant(name)):]


def seed_means(seeds: dict[int, list[dict]]) -> dict[int, dict[str, float]]:
    """Each seed's mean accuracy and edit, rounded as printed (so a stated spread is the
    difference of printed means); empty unless every seed has the same folds, since a seed still
    running has fewer and seeds compare only over the same folds."""
    if len({tuple(r["split"] for r in v) for v in seeds.values()}) != 1:
        return {}
    return {s: {k: round(float(np.mean([r["mean"][k] for r in v])), 1) for k in ("accuracy", "edit")} for s, v in seeds.items()}
