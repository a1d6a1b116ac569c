"""The appendix's studies of docs/results.md: where the spurious segments come from, each
variant and recipe against MRG-Net on the same folds, what zero delay costs, how late the online
models recognise a change, which gestures are confused, and how far seeds spread."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .rows import ABLATIONS, PAPER, base_variant, by_seed, compare, fmt, folds_ahead, matched, order_key, pm, reference_row, seed_means


DIAGNOSIS_HEAD = """## Where the spurious segments come from

Generated from `results/diagnosis.json`, which `python -m tools diagnose` writes by probing the
fold weights that training leaves in `runs/` (tool commit {commit}); means over folds, as above.
Per branch, "change" is the mean absolute change of its output from one 10 Hz sample to the
next and "spread" its standard deviation over the trial, both over its mean absolute value: a
smooth, working branch has a small change and a large spread, a collapsed one a small spread.

| variant | seeds | folds | trials | segments per trial, predicted / true | video ED-TCN change / spread | arm ED-TCN change / spread | arm LSTM change / spread |
|---|---|---|---:|---|---|---|---|"""

PROBE_HEAD = """
**Probes without retraining**: one part's output is replaced by its centred moving average over
a window of samples, the trained weights unchanged: the arm LSTMs over several windows, and as
controls the arm ED-TCNs, the video ED-TCN and the logits over {window} samples. Mean ± std over
folds.

| variant | smoothed | window (samples) | accuracy | edit | F1@50 | segments per trial |
|---|---|---:|---|---|---|---:|"""

PROBE_FIGURE = """
![{trial}: ground truth, {variant} as trained, {variant} with its LSTM outputs smoothed]({png})

{trial} (split {split} test trial, {variant} seed {seed}), top to bottom: ground truth, the
prediction as trained, and the same weights with the arm LSTMs' outputs smoothed over {window}
samples ({seconds:.1f} s); one pixel column per sample at least. Colours as in the picture
above."""

PART_NAMES = {"arm_lstm": "arm LSTMs", "arm_tcn": "arm ED-TCNs", "video_tcn": "video ED-TCN", "logits": "logits"}


def diagnosis(d: dict | None, docs: Path) -> list[str]:
    """The diagnosis section from `python -m tools diagnose`'s record (nothing without one)."""
    if d is None:
        return []
    lines = ["", DIAGNOSIS_HEAD.format(commit=d["commit"])]
    probes = []
    for name in sorted(d["variants"], key=order_key):
        v = d["variants"][name]
        br = v["branches"]
        cells = " | ".join(f"{br[k]['change'][0]:.3f} / {br[k]['spread'][0]:.3f}" if k in br else "—" for k in ("video_tcn", "arm_tcn", "arm_lstm"))
        lines.append(
            f"| {name} | {', '.join(map(str, v['seeds']))} | {', '.join(map(str, v['folds']))} | {v['trials']} | "
            f"{pm(v['as_trained']['segments'])} / {v['segments_true'][0]:.1f} | {cells} |"
        )
        probe_rows = [("as trained", "—", v["as_trained"])]
        probe_rows += [(PART_NAMES[part], w, m) for part, by_w in v["smoothed"].items() for w, m in by_w.items()]
        for what, w, m in probe_rows:
            probes.append(f"| {name} | {what} | {w} | {pm(m['accuracy'])} | {pm(m['edit'])} | {pm(m['f1_50'])} | {m['segments'][0]:.1f} |")
    if probes:
        lines += [PROBE_HEAD.format(window=d["window"])] + probes
    mrg = d["variants"].get("mrgnet")
    w = str(d["window"])
    if mrg and all(w in mrg["smoothed"].get(p, {}) for p in PART_NAMES):
        a, sm = mrg["as_trained"], {p: mrg["smoothed"][p][w] for p in PART_NAMES}
        vis = d["variants"].get("pure_vis")
        lines += [
            "",
            f"MRG-Net predicts {a['segments'][0]:.1f} segments per trial where the truth has {mrg['segments_true'][0]:.1f}"
            + (f"; Pure-Vis, the only variant without kinematics and so without an LSTM, predicts {vis['as_trained']['segments'][0]:.1f}" if vis else "")
            + f". Smoothing only the arm LSTMs' outputs over {w} samples moves MRG-Net's edit score from {a['edit'][0]:.1f} to "
            f"{sm['arm_lstm']['edit'][0]:.1f} (the paper: {PAPER['mrgnet'][1]}), F1@50 from {a['f1_50'][0]:.1f} to {sm['arm_lstm']['f1_50'][0]:.1f} "
            f"and accuracy from {a['accuracy'][0]:.1f} to {sm['arm_lstm']['accuracy'][0]:.1f}. Smoothing the logits themselves gives edit "
            f"{sm['logits']['edit'][0]:.1f}; the arm ED-TCNs, {sm['arm_tcn']['edit'][0]:.1f}; the video ED-TCN, {sm['video_tcn']['edit'][0]:.1f}."
            + (
                f" The arm ED-TCNs' spread is {mrg['branches']['arm_tcn']['spread'][0]:.2f} in MRG-Net against "
                f"{kin['branches']['arm_tcn']['spread'][0]:.2f} in Pure-Kin: with video beside them they vary far less over a trial, "
                "so more of each arm's features comes from its LSTM."
                if (kin := d["variants"].get("pure_kin"))
                else ""
            ),
        ]
    fig = d.get("figure")
    if fig and (docs / fig["png"]).exists():
        lines.append(PROBE_FIGURE.format(**fig, seconds=fig["window"] / 10))
    return lines

PAIRED_HEAD = """## Each variant against MRG-Net on the same folds

Each row against the MRG-Net row of the same recipe and delay setting, on the runs both have:
the same seeds on the same folds, so an ablation run with one seed meets MRG-Net's run with that
seed rather than the mean of its three (seed spread alone moves a row by a point or two; see
above); the last column counts the folds on which the row scores above MRG-Net, since a mean
over 8 folds can turn on one. The paper's Table III has MRG-Net above every ablation in accuracy and in edit; the lines under
the table say whether that holds here, and by how much it fails where it does not (a tie in the
printed figures counts as not above)."""


def paired(runs: dict[str, list[dict]]) -> list[str]:
    """Each other row against its MRG-Net row on the seeds and folds both have, so unfinished rows
    compare."""
    groups: dict[str, list] = {}
    for name in sorted(runs, key=order_key):
        ref = reference_row(name)
        if base_variant(name) not in ABLATIONS or ref not in runs:
            continue
        common, cells, diff = compare(runs, name, ref, same_seeds=True)
        if not common:
            continue
        both = {(r["seed"], r["split"]) for r in matched(runs, name, ref)[0]}
        # A seed that has run fewer of the folds says which.
        seeds = []
        for seed in sorted({sd for sd, _ in both}):
            its = sorted(k for sd, k in both if sd == seed)
            seeds.append(str(seed) if its == common else f"{seed} (fold{'s' * (len(its) != 1)} {', '.join(map(str, its))})")
        acc_ahead, edit_ahead, n = folds_ahead(runs, name, ref)
        groups.setdefault(ref, []).append((name, common, cells + [f"{acc_ahead} of {n} / {edit_ahead} of {n}"], diff, seeds))
    if not groups:
        return []
    out = ["", PAIRED_HEAD, "", "| variant | against | seeds | folds | accuracy | edit | F1@50 | folds ahead: accuracy / edit |",
           "|---|---|---|---|---|---|---|---|"]
    for ref, rows in groups.items():
        out += [
            f"| {name} | {ref} | {', '.join(seeds)} | {', '.join(map(str, common))} | " + " | ".join(cells) + " |"
            for name, common, cells, _, seeds in rows
        ]
    out.append("")
    for ref, rows in groups.items():
        ahead = []
        for name, common, _, diff, _ in rows:
            parts = [f"ahead by {diff[key]:.1f} in {key}" if diff[key] > 0 else f"level in {key}" for key in ("accuracy", "edit") if diff[key] >= 0]
            if parts:
                ahead.append(f"{name} is {' and '.join(parts)}" + (f" ({len(common)} of 8 folds)" if len(common) < 8 else ""))
        if ahead:
            out.append(f"- `{ref}`: Table III's ordering does not hold. " + "; ".join(ahead) + ".")
        else:
            folds = min(len(c) for _, c, _, _, _ in rows)
            which = "every ablation" if len(rows) == len(ABLATIONS) else f"the {len(rows)} of {len(ABLATIONS)} ablations run"
            out.append(f"- `{ref}`: above {which} here in accuracy and edit, as in Table III" + (f" (so far: at least {folds} of 8 folds)." if folds < 8 else "."))
    return out

RECIPES_HEAD = """## Recipes against each other on the same folds

Each row trained with a recipe against every other row of the same variant and delay setting
(the paper's recipe is the row without `@`), on the folds both have, so rows still running
compare on equal terms. Each side averages its own seeds within a fold first, as the table
above does, so a one-seed row may meet a three-seed one."""


def recipes(runs: dict[str, list[dict]]) -> list[str]:
    """Each `variant@recipe` row against the rows of the same variant before it in the table."""
    names = sorted(runs, key=order_key)
    out = []
    for i, name in enumerate(names):
        if "@" not in name:
            continue
        stem = name.split("@")[0]
        for other in names[:i]:
            if other.split("@")[0] != stem:
                continue
            common, cells, _ = compare(runs, name, other)
            if common:
                out.append(f"| {name} | {other} | {', '.join(map(str, common))} | " + " | ".join(cells) + " |")
    if not out:
        return []
    return ["", RECIPES_HEAD, "", "| row | against | folds | accuracy | edit | F1@50 |", "|---|---|---|---|---|---|"] + out

DELAY_HEAD = """## What zero decision delay costs

A causal ED-TCN pools windows (2i, 2i + 1), so its labels wait for the rest of each group of 8
samples (a decision delay of up to 7 samples, 0.7 s at 10 Hz); zero-delay pooling, windows
(2i - 1, 2i), makes every label final when its sample arrives (docs/model.md). Each zero-delay
row against the causal row of the same variant and recipe, on the folds both have. The budget,
set before the runs: zero delay may cost at most 1 point of accuracy."""


def delay_cost(runs: dict[str, list[dict]]) -> list[str]:
    """Each `*_zero_delay*` row against its `*_causal*` twin on their common folds."""
    out = []
    for name in sorted(runs, key=order_key):
        twin = name.replace("_zero_delay", "_causal")
        if "_zero_delay" not in name or twin not in runs:
            continue
        common, cells, diff = compare(runs, name, twin)
        if not common:
            continue
        verdict = "within the budget" if diff["accuracy"] >= -1.0 else f"over the budget by {-diff['accuracy'] - 1.0:.1f}"
        if len(common) < 8:
            verdict += f" so far ({len(common)} of 8 folds)"
        out.append(f"| {name} vs {twin} | {', '.join(map(str, common))} | " + " | ".join(cells) + f" | {verdict} |")
    if not out:
        return []
    return ["", DELAY_HEAD, "", "| rows | folds | accuracy | edit | F1@50 | zero delay's accuracy cost |", "|---|---|---|---|---|---|"] + out

LAG_HEAD = """## How late the online models recognise a gesture change

Decision delay (above) is how long a label waits before it is final. Recognition lag is how many
samples (at 10 Hz) after a true gesture change the prediction first names the new gesture: a model
that sees nothing ahead must see some of a gesture before it can name it. Per row, over the
gesture changes of every test trial of the folds listed (the fold weights in runs/ when the record
was written; commit {commit}): the lag's median and mean, the share of changes missed (the new
gesture predicted nowhere in its true segment), the accuracy (a mean over trials, so it can differ
from the table's mean over folds in the last digit), and the accuracy with every label moved k
samples earlier, for the k in 0..{max_shift} that scores best. If moving the labels earlier gains little,
the online models' accuracy is lost to wrong labels, not to late ones. Regenerate with `python -m
tools.experiments.recognition_lag`, which writes `results/recognition_lag.json`."""


def recognition_lag(rec: dict | None) -> list[str]:
    """The recognition-lag section from `tools.experiments.recognition_lag`'s record."""
    if not rec or not rec.get("rows"):
        return []
    out = ["", LAG_HEAD.format(commit=rec["commit"], max_shift=rec["max_shift"]), "",
           "| row | folds | trials | gesture changes | lag median / mean | missed | accuracy | best k | accuracy moved k earlier |",
           "|---|---|---:|---:|---|---:|---:|---:|---:|"]
    for name in sorted(rec["rows"], key=order_key):
        r = rec["rows"][name]
        out.append(f"| {name} | {', '.join(map(str, r['folds']))} | {r['trials']} | {r['changes']} | "
                   f"{r['lag_median']:.0f} / {r['lag_mean']:.1f} | {100 * r['missed']:.0f}% | {r['accuracy']:.1f} | "
                   f"{r['best_shift']} | {r['accuracy_at_best_shift']:.1f} (+{r['accuracy_at_best_shift'] - r['accuracy']:.1f}) |")
    return out

CONFUSION_HEAD = """## Which gestures are confused

Per row, frames (at 10 Hz) of each true gesture by the gesture predicted, over every test trial
of the folds listed, labelled from the fold weights in runs/ as the row's records were scored
(every trial's accuracy was checked against its record; commit {commit}). Recall is the share of
a gesture's frames labelled as it, precision the share of the frames labelled as it that are it.
Regenerate with `python -m tools.experiments.confusion`, which writes `results/confusion.json`."""


def confusion_svg(r: dict) -> str:
    """A row's confusion matrix as a standalone SVG: each cell the share of the true gesture's
    frames (its row) given the predicted label (its column), darker for more."""
    counts = np.asarray(r["counts"], dtype=float)
    shares = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
    g, cell, left, top = r["gestures"], 44, 70, 60
    w, h = left + cell * len(g) + 20, top + cell * len(g) + 50
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<text x="{left + cell * len(g) / 2}" y="16" text-anchor="middle" font-size="12">predicted</text>',
           f'<text transform="translate(16 {top + cell * len(g) / 2}) rotate(-90)" text-anchor="middle" font-size="12">true gesture</text>']
    for j, name in enumerate(g):
        out.append(f'<text x="{left + cell * j + cell / 2}" y="{top - 8}" text-anchor="middle">{name}</text>')
        out.append(f'<text x="{left - 8}" y="{top + cell * j + cell / 2 + 4}" text-anchor="end">{name}</text>')
    for i in range(len(g)):
        for j in range(len(g)):
            v = shares[i, j]
            # White to dark blue; text turns white on the dark cells.
            c = tuple(int(255 - v * (255 - d)) for d in (8, 48, 107))
            x, y = left + cell * j, top + cell * i
            out.append(f'<rect x="{x}" y="{y}" width="{cell}" height="{cell}" fill="rgb{c}" stroke="#ccc"/>')
            if counts[i].sum() and v >= 0.005:
                out.append(f'<text x="{x + cell / 2}" y="{y + cell / 2 + 4}" text-anchor="middle" fill="{"white" if v > 0.5 else "black"}">{100 * v:.0f}</text>')
    out.append(f'<text x="{left}" y="{h - 14}">% of the true gesture\'s frames; a row without frames is blank</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def confusion(rec: dict | None, docs: Path) -> list[str]:
    """The confusion section from `tools.experiments.confusion`'s record, and its pictures."""
    if not rec or not rec.get("rows"):
        return []
    commits = sorted({r["commit"] for r in rec["rows"].values()})
    out = ["", CONFUSION_HEAD.format(commit=", ".join(commits))]
    names = rec.get("names", {})
    for row in sorted(rec["rows"], key=order_key):
        r = rec["rows"][row]
        counts = np.asarray(r["counts"], dtype=float)
        folds = sorted({k for _, k in r["runs"]})
        svg = f"img/confusion_{row.replace('@', '_')}.svg"
        (docs / svg).parent.mkdir(parents=True, exist_ok=True)
        (docs / svg).write_text(confusion_svg(r))
        true_n, pred_n = counts.sum(axis=1), counts.sum(axis=0)
        out += ["", f"### {row}", "",
                f"Folds {', '.join(map(str, folds))}, {r['trials']} trials, {int(counts.sum())} frames; accuracy over the frames "
                f"pooled {100 * np.trace(counts) / counts.sum():.1f}% (the table's is a mean over trials, then folds)."
                + (f" **{len(r['mismatched_trials'])} trials differ from their records**: {', '.join(r['mismatched_trials'])}." if r["mismatched_trials"] else ""),
                "", f"![Confusion matrix of {row}]({svg})", "",
                "| gesture | | frames | recall | precision | most often taken for |", "|---|---|---:|---:|---:|---|"]
        for i, gname in enumerate(r["gestures"]):
            if not true_n[i] and not pred_n[i]:
                out.append(f"| {gname} | {names.get(gname, '')} | 0 | — | — | — |")
                continue
            off = counts[i].copy()
            off[i] = 0
            j = int(np.argmax(off))
            taken = f"{r['gestures'][j]} ({100 * off[j] / true_n[i]:.0f}%)" if off[j] else "—"
            recall = f"{100 * counts[i, i] / true_n[i]:.0f}%" if true_n[i] else "—"
            precision = f"{100 * counts[i, i] / pred_n[i]:.0f}%" if pred_n[i] else "never predicted"
            out.append(f"| {gname} | {names.get(gname, '')} | {int(true_n[i])} ({100 * true_n[i] / counts.sum():.1f}%) | {recall} | {precision} | {taken} |")
    return out


def fold_spread(recs: list[dict]) -> list[str]:
    """How far seeds of one fold spread: for accuracy and edit, the median and largest range over
    the folds that have at least two seeds; empty when no fold has two."""
    folds: dict[int, list[dict]] = {}
    for r in recs:
        folds.setdefault(r["split"], []).append(r)
    folds = {k: v for k, v in folds.items() if len(v) >= 2}
    if not folds:
        return []
    cells = []
    for k in ("accuracy", "edit"):
        spread = {f: max(r["mean"][k] for r in v) - min(r["mean"][k] for r in v) for f, v in folds.items()}
        worst = max(spread, key=spread.get)
        cells.append(f"{np.median(list(spread.values())):.1f} over {len(spread)} fold{'s' * (len(spread) != 1)} "
                     f"(largest {spread[worst]:.1f}, fold {worst})")
    return cells

SPREAD_HEAD = """### How far seeds spread

Per row with two seeds or more: the range of its seeds' means (only once every seed has the same
folds, since a seed still running has fewer), and within one fold the range of the seeds' scores,
its median over the folds with two seeds or more and the largest. A validation run is one seed on
one fold, so a difference between recipes within a row's within-fold ranges may be the seed's
alone."""


def per_seed(runs: dict[str, list[dict]]) -> list[str]:
    """Each seed of a multi-seed row on its own, so the spread between seeds shows."""
    out, spreads = [], []
    for name in sorted(runs, key=order_key):
        seed_recs = by_seed(runs[name])
        if len(seed_recs) < 2:
            continue
        for s, recs in seed_recs.items():
            vals = {k: [r["mean"][k] for r in recs] for k in ("accuracy", "edit", "f1_50")}
            cells = " | ".join(fmt(v) for v in vals.values())
            out.append(f"| {name} | {s} | {', '.join(str(r['split']) for r in recs)} | {cells} |")
        means = seed_means(seed_recs)
        if means:
            spans = [[m[k] for m in means.values()] for k in ("accuracy", "edit")]
            across = [f"{min(v):.1f} to {max(v):.1f} ({max(v) - min(v):.1f})" for v in spans]
        else:
            across = ["—", "—"]
        within = fold_spread(runs[name]) or ["—", "—"]
        spreads.append(f"| {name} | {len(seed_recs)} | " + " | ".join(across + within) + " |")
    if not out:
        return []
    return [
        "",
        "## Each seed on its own",
        "",
        "Mean ± std over the folds that seed has run; the row above averages seeds within a fold first.",
        "",
        "| variant | seed | folds | accuracy | edit | F1@50 |",
        "|---|---:|---|---|---|---|",
    ] + out + [
        "",
        SPREAD_HEAD,
        "",
        "| variant | seeds | seed means: accuracy | seed means: edit | within a fold: accuracy | within a fold: edit |",
        "|---|---:|---|---|---|---|",
    ] + spreads
