"""docs/results.md, its appendix and results/summary.json from the per-fold JSON files under results/."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import rows
from .rows import TEST_USER, base_variant, fold_means
from .metrics import METRICS, METRICS_VERSION
from .live_results import live_rows, live_search, shipped, shipped_members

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

FIGURE_PNG = "img/louo_mrgnet_split1_B001.png"
FIGURE = """![Suturing_B001: ground truth above, MRG-Net's LOUO prediction below]({png})

Suturing_B001, a test trial of split 1, recognised by the engine with that fold's MRG-Net
weights (seed 0): the short spurious segments are what costs the edit score. The training tool
scores this trial {acc:.1f}% accuracy and edit {edit:.1f} (the fold's mean edit: {fold_edit:.1f}),
and the engine's metrics for it were the same to the digits printed when the picture was drawn.
To redraw: `mrgnet predict --weights runs/mrgnet_seed0_split1.safetensors --trial Suturing_B001
--out out/` (the fold weights are written by the training run, not committed).
"""

# The two search winners' fold-1 models on the same trial as FIGURE (drawn by the engine).
RECIPE_FIGURE_PNG = "img/recipes_split1_B001.png"
RECIPE_FIGURE_ROWS = (("stage 1 winner", "mrgnet@smooth_cosine_lstmdrop"), ("stage 2 winner", "mrgnet@smooth_cosine_lstmdrop_mid"))
RECIPE_FIGURE = """![Suturing_B001: ground truth, then the LOUO predictions of the two search winners]({png})

The same trial, test trial of split 1 (user B, seen by no choice of stages 1 and 2), recognised by
the engine with fold 1's seed-0 weights of each winner of the validation search; top to bottom:
ground truth, {rows}. The training tool scores B001 {scores} (the paper's recipe, picture
above: {paper}); the engine's figures beside each name were the same to the digits printed
when the picture was drawn.
To redraw: `mrgnet compare --trial Suturing_B001 {models} --out docs/{png}`
"""

DISCUSSION = """## What explains the gap

- **With the paper's recipe, edit score is the clear gap, more than accuracy.** Its predictions are over-segmented: short
  spurious segments inside long gestures. A few wrong frames cost little accuracy, but each
  spurious segment costs edit and F1.
  {cause}
{in_use}- **Folds differ a lot.** Users differ in skill and style; every published LOUO table has a
  spread of several points between folds, and a mean over fewer than 8 folds is not the mean of
  8. Seeds differ much less than folds ("Each seed on its own", above): the gap to the paper is
  not the luck of one initialisation.
- **Tuning is on validation users only** ("Choosing a recipe on validation users", above): the
  paper-as-written rows stay as they are, as the honest baseline; a tuned recipe gets its own rows.
- **Compute.** On the 2-core CPU machine an MRG-Net fold took 17-53 minutes with the stock
  convolution backward, depending on what else ran, and about 15 with the faster one
  (docs/model.md; each fold's time is in "Per fold", below), so the paper-recipe rows alone (6 variants x 8 folds, 3 seeds
  for MRG-Net) are more than a day of CPU. Later folds ran as two training processes of one thread each (the records say
  "1 threads"): about 20 minutes a fold each, against 14-15 for one process of two threads, so
  more folds an hour.{tuned_minutes} On a GPU it is minutes: the same commands with `--device cuda` fill it, and a run
  skips the folds already in `results/`.
- **Reproducibility.** The same code, seed, thread count and torch version give the same
  numbers: a row scored from fold weights that were trained again (where `runs/` was lost)
  checks that they reproduce their record (`weights_of.reproduces_record` in it). Other code or
  another torch does not: float sums in another order (e.g. folds trained before and after the
  faster convolution backward) start training on a different path, and under torch 2.16.0
  Pure-Kin's seed-0 folds 1-7 trained again did not reproduce their 2.15.0 records, so
  `tools/requirements.txt` pins torch 2.15.0. Records carry the tool's git commit and torch
  version.
"""
CAUSE_UNPROBED = """`python -m tools diagnose` probes the fold weights for where the spurious segments enter; it
  has not been run on these results."""
# Written from the probes as of the diagnosis committed with this page; rendered only with it.
CAUSE_PROBED = """The probes ("Where the spurious segments come from", above) show where they enter: through the
  arm LSTMs. Smoothing their outputs alone does about what smoothing the final logits does,
  smoothing the ED-TCNs' outputs does next to nothing, and the only variant without
  kinematics, hence without an LSTM (Pure-Vis), predicts about as many segments as the truth
  has. In MRG-Net the arm ED-TCNs are also much less active than in Pure-Kin, so the arm
  features lean on the LSTMs more, which fits MRG-Net segmenting worse than Pure-Kin.
  Smoothing recovers only part of the gap to the paper's edit score, so it is not the whole
  story. What damps the jitter in the paper's recipe is not in the paper. The recipe search
  ("Choosing a recipe on validation users", above) tried a smoothing loss, a decaying rate with
  clipping (Adam at 5e-3 for 100 epochs without a schedule is high for full-trial batches),
  dropout on the LSTM and half the epochs, on validation users only; its winner gets its own
  rows, and the paper-as-written rows stay as the baseline; what each later stage tried is in "The
  stages at a glance", above. Not tried: a bidirectional LSTM (it would make the model offline only)."""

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


def pm(v, digits: int = 1) -> str:
    return f"{v[0]:.{digits}f} ± {v[1]:.{digits}f}"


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


def fmt(vals) -> str:
    return f"{np.mean(vals):.1f} ± {np.std(vals):.1f}"


def load(results: Path) -> dict[str, list[dict]]:
    """Fold records per row directory (e.g. `mrgnet`, `mrgnet_causal`, `mrgnet@smooth_cosine`),
    by seed and split; `tuning/` and `tuning-unseen/` hold validation runs, not rows."""
    out = {}
    root = Path(results)
    from .train import TUNING_DIRS

    for vdir in sorted(p for p in root.iterdir() if p.is_dir() and p.name not in TUNING_DIRS) if root.is_dir() else []:
        recs = [json.loads(f.read_text()) for f in sorted(vdir.glob("seed*/split_*.json"))]
        if recs:
            out[vdir.name] = sorted(recs, key=lambda r: (r["seed"], r["split"]))
    return out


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


def seed_means(seeds: dict[int, list[dict]]) -> dict[int, dict[str, float]]:
    """Each seed's mean accuracy and edit, rounded as printed (so a stated spread is the
    difference of printed means); empty unless every seed has the same folds, since a seed still
    running has fewer and seeds compare only over the same folds."""
    if len({tuple(r["split"] for r in v) for v in seeds.values()}) != 1:
        return {}
    return {s: {k: round(float(np.mean([r["mean"][k] for r in v])), 1) for k in ("accuracy", "edit")} for s, v in seeds.items()}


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


TUNING_HEAD = """## Choosing a recipe on validation users

The recipe as the paper states it over-segments (the rows above). Candidate recipes, declared in
`tools/recipe.py` before any was run, are compared on **validation users only**: in outer folds
{folds} (test users {tests}), the user after the test user ({vals}) is held out and scored, the
other six train; the test user's trials are neither trained on nor scored. The criterion, fixed in
advance: the mean of validation accuracy and edit over the folds; ties go to the cheaper recipe.
Runs took about 90 minutes each on the 2-core machine, so the search uses successive halving,
declared after the first fold of two candidates and before any other result: after a fold, a
candidate whose criterion trails the best by more than {margin:.0f} points over the same folds is
dropped, and the paper's recipe runs on the first fold only, as the reference. A later stage is
declared, like the first, before any of its runs. In stages 1 and 2 the features of fold k come
from a CNN trained without fold k's test user but with its validation user, so validation
scores of video models are optimistic; stage 3 takes features no CNN saw the validation user in.
This is the cheaper design, and it has a cost: the validation users {vals} are also the test
users of LOUO folds {val_folds}, so the choice of recipe saw them, and a tuned row's scores on
those folds are not of users unseen by every choice. The test users of folds {clean_folds}
({clean}) were seen by no choice of stages 1 and 2. Stage 3's features come from CNNs trained
with the outer folds' test users ({tests}: never trained on or scored by a validation run, but
their videos and labels shaped the features the runs were scored on), and it was declared
after the stage-2 winner's LOUO folds {prompted} had been seen, so no fold is clean for stage
3's choice.
Reproduce: `python -m tools tune --stage N --recipes NAME` (without them: the last stage's
entrants; a run skips folds already in `results/tuning/`, or `results/tuning-unseen/` from
stage 3 on, and candidates the halving has dropped, and a fold cut off goes on from its last checkpoint in `runs/checkpoints/`, saved every 5 epochs)."""


# Stages 16 and 17 quoted users' mean trial lengths over every transcribed trial.
SPEED_ERRATUM = """ (Erratum, written after both stages were declared: those means counted
Suturing_G001, which has no kinematics and is in no run; over the trials the models use, G's mean
is 113 s and the users span 76 s, D, to 135 s, I, a ratio of 1.8.)"""
STAGE_TEXT = {
    1: "Each candidate adds one idea to an earlier one (`tools/recipe.py`).",
    2: """Declared after stage 1 named its winner and before any stage-2 run, because that winner still
over-segments on validation users (mean edit {edit:.1f} against the goal's 85; {low_edit:.1f} on user {low_user}). Each
candidate changes one thing of stage 1's winner, the incumbent, whose stage-1 runs are reused
(same folds, seed and criterion): a stronger smoothing term, or each arm's LSTM moved from
beside its ED-TCN at the full rate to the ED-TCN's 1/8-rate bottleneck (an inference-graph
change, which the engine runs offline and streamed: weights format 3). The moved LSTM keeps
the winner's output dropout of 0.5, which there acts on the arm's only path into its decoder
rather than on one half of an average: a stronger regulariser, so that candidate tests the
place and this dropout together.""",
    3: """Declared after stage 2 named its winner and after that winner's first LOUO folds had been
seen (folds {prompted}), before any stage-3 run.{gaps} Validation runs of stages 1 and 2 take fold k's features,
from a CNN that saw the validation user, so they may reward leaning on video; stage 2's winner
has its arm dropout of 0.5 on the arms' only path, which we suspect pushes it that way. Stage 3 changes the
protocol, not the criterion: each validation run takes the features of the split whose test
user is its validation user, from a CNN that never saw them (`results/tuning-unseen/`). No
earlier run is reused, so the incumbent and stage 1's winner run again, and the candidates
lower the incumbent's arm dropout to 0.2 and to none. The choice is still made on validation
users only, but the change of protocol and which candidates to declare were both prompted by
those test users' scores.""",
    4: """Declared after stage 3 named its winner and before any stage-4 run, when none of that
winner's LOUO folds had finished (stage 1's and stage 2's winners' LOUO rows had been seen).
Lea et al.'s ED-TCN, whose committed predictions for these folds reach 81-83% accuracy and edit
84-85 from either modality alone, runs at 2 to 3 Hz with a kernel of 5 to 10 s; ours runs at
10 Hz (`docs/model.md`, "How Lea's own ED-TCN differs"). Each candidate changes one thing of
the incumbent, the sample rate, and keeps the kernel's span in seconds (51 samples at 10 Hz,
5.1 s): every 3rd 10 Hz sample (3.3 Hz) with kernel 17, and every 5th (2 Hz, Lea's video rate)
with kernel 11. A 10 Hz sample the model skips is scored with the label of the last sample it
took, so every stage scores the same samples. Stage 3's protocol; the incumbent's stage-3 runs
are reused.""",
    5: """Declared after stage 4 named its winner and before any stage-5 run, when no 3.3 Hz model
had been tested on a LOUO fold (stage 3's winner's LOUO fold 1 had finished). Each candidate changes
one thing of that winner: a random sample phase (each epoch takes every 3rd sample of a trial
from an offset drawn in 0 to 2, so that a run trains on every sample rather than on a third of
them; inference still starts at the first), and two of Lea et al.'s choices it does not make:
spatial dropout of 0.3 after each ED-TCN convolution (whole channels, in place of single values
at 0.2) and unweighted cross entropy. Stage 3's protocol; the incumbent's stage-4 runs are
reused.""",
    6: """Declared after stage 5 named its winner and after that winner's LOUO rows (3 seeds x 8 folds,
accuracy short of the goal's 84), GCN-KV's and TCN-KV's first folds with it had been seen,
before any stage-6 run. Each candidate changes one thing of that winner, taking three more of
Lea et al.'s choices it does not make: two levels (encoder 64, 96; decoder 96, 64, so the
arms' LSTMs run at 1/4 of the sample rate rather than 1/8), 200 epochs, and their optimiser's
rate of 1e-3 (still Adam, cosine schedule). Stage 3's protocol; the incumbent's stage-5 runs are
reused.""",
    7: """Declared after stage 6 kept its incumbent (its runner-up, the rate of 1e-3, close behind)
and before any stage-7 run; the LOUO rows seen were stage 6's and TCN-KV's folds 4 and 5 with the
incumbent. Each candidate changes one thing of the incumbent. Two are Lea et al.'s: no
smoothing term (chosen in stage 1 at 10 Hz against over-segmentation; at 3.3 Hz the incumbent
already predicts about as many segments as there are, and the term's pull at boundaries may
cost accuracy), and their video kernel's span of 10 s (kernel 33 at 3.3 Hz). The third is a
rate halfway to stage 6's runner-up, 2.5e-3. Stage 3's protocol; the incumbent's stage-5 runs are
reused.""",
    8: """Declared after stage 7 named its winner and after that winner's LOUO rows (3 seeds x 8
folds, accuracy 76.8 against the goal's 84) and GCN-KV's folds 1-5 with it had been seen, before
any stage-8 run; the stage was prompted by that accuracy. A 3.3 Hz model labels each 10 Hz sample
it skips with the last label it took, so a gesture change reaches the 10 Hz samples up to 2
samples late (1 on average); about 19 changes in 1,100 samples make that worth up to 1.7 points
of accuracy. Each candidate changes only how the skipped samples are labelled, so it is scored
from the incumbent's weights (trained again with the same seed where they had not been kept;
each record says whether they reproduce the incumbent's record): with the label of the nearest
sample taken, or with the model run from each of the 3 phases and each sample's probabilities
the mean of the 3 nearest samples' (3 times the work). Stage 3's protocol; the incumbent's
stage-7 runs are reused.""",
    9: """Declared after stage 8 named its winner and before any stage-9 run and any LOUO fold of that
winner; the LOUO rows seen were those seen at stage 8 (and GCN-KV's fold 8 with stage 7's winner,
glimpsed in a lane's log). Each arm's 13
inputs (the paper's) hold 3 Euler angles from its rotation matrix, and in fold 1's training
trials the yaw wraps, jumping by 2 pi between two samples, 588 times in 35 of the 66 arm trials:
a jump of several standard deviations in a z-scored input where the arm barely turns. Each
candidate changes only what the arms take of their 19 recorded variables (a change of the
engine's input path, weights format 4): all 19 as recorded (the rotation matrix, which does not
wrap, in place of the angles), or no rotation at all (position, linear velocity and gripper
angle, 7). Stage 3's protocol; the incumbent's stage-8 runs are reused.""",
    10: """Declared after stage 9 named its winner and before any stage-10 run and any LOUO fold of that
winner (the LOUO rows seen were those seen at stage 9, and stage 8's winner's). Two choices of the
paper's recipe that no stage had varied, each changed alone: one trial per batch (8 times the
optimiser steps of batches of 8, from as many gradient evaluations), and no weight decay (the
paper's 5e-4 is an L2 term, which Adam scales per parameter). Stage 3's protocol, but each
entrant runs seeds 0, 1 and 2 on every fold and the criterion is their mean (the incumbent's
seed-0 runs are reused, its seeds 1 and 2 run). That change was made before any stage-10 run
and after stage 9's winner's first LOUO seed (8 folds) came out 2.0 points below stage 8's in
accuracy (75.2 against 77.2) and 2.5 in edit, where the validation users had put it 0.6 ahead:
stages 5 to 9 were decided by 0.1 to 0.8 points, less than a seed moves a fold ("Each seed on
its own", below), and two of their winners (7 and 9) lost on the LOUO test users what they had
gained on the validation users. So it was prompted by test users' scores, as stage 3's was.""",
    11: """Declared after stage 10 kept its incumbent and before any stage-11 run; the LOUO rows seen
were those seen at stage 10, and one fold of the candidate's, run as a check of the engine's
ensemble path before the stage was declared: LOUO fold 1 (test user B), the incumbent's three
fold models (seeds 0 to 2) averaged, 83.6% / edit 87.7 over B's 5 trials. Stage 10 measured
what a seed moves a validation fold: the incumbent's accuracy on C spans 68.6 to 81.3 over seeds
0 to 2. The one candidate changes only inference: the incumbent as an ensemble of 3 (`members`,
weights format 5), each sample's class probabilities the mean of 3 models trained alike from
seeds 0, 1 and 2, 3 times the work at inference. It is scored from the incumbent's own stage-10
runs, with no training, so both are judged on the same 9 trained models: the ensemble's
criterion over one ensemble per fold, the incumbent's over the mean of its 3 single runs (the
incumbent's training time is the sum of its 3 seeds' runs, the ensemble's that of its
members). Stage 3's protocol otherwise; ties go to the incumbent, the cheaper.""",
    12: """Declared after stage 11 chose the ensemble and after its LOUO row (one ensemble per fold:
79.0% / edit 87.4 / F1@50 78.1, accuracy 5.0 short of the goal's 84), before any stage-12 run.
Lea et al.'s optimiser, RMSprop at Keras' defaults (rate 1e-3, rho 0.9), is the one choice of
their ED-TCN's training that no stage had tried (stage 6 tried their rate with Adam, their 200
epochs and their two levels). The candidates change only the optimiser, with its rate (the
cosine schedule, clipping and weight decay stay): the ensemble of 3 so trained, and one such
model, which the ensemble is scored from and which is an entrant too. Seeds 0 to 2 per fold, as
in stages 10 and 11; the incumbent's stage-11 runs are reused.""",
    13: """Declared after stage 12 kept its incumbent (criterion 85.9; the ensemble trained with RMSprop
85.0) and before any stage-13 run; the LOUO rows seen were those seen at stage 12. Two changes
of the incumbent, each alone, each as one model and as the ensemble of 3 scored from its runs
(as in stage 12). The arms' LSTMs back beside their ED-TCNs at the model's rate (`arm_lstm`
parallel, the paper's place): stage 2 moved them to the bottleneck at 10 Hz, where beside they
jittered, and every choice since has them there; at 3.3 Hz, with the smoothing term and kernel
33, that may no longer hold, and the LOUO rows with them beside had the higher accuracy (81.4
against 76.1 at 10 Hz, stage 1's and stage 2's winners). And each arm's pose centred on its
trial's mean (`arm_inputs` matrix_centred, weights format 6): over fold 1's training trials the
std over users of a user's mean rotation element is 1.1 to 1.2 times the std within a user
(`python -m tools pose-offsets`), so a new user's grip shifts the inputs about as much as the
motion does. Seeds 0 to 2 per fold, as in stages 10 to 12; the incumbent's stage-11 runs are
reused.""",
    14: """Declared after stage 13 kept its incumbent (criterion 85.9; the centred ensemble 84.1, the
ensemble with the LSTMs beside 82.1) and before any stage-14 run; the LOUO rows seen were those
seen at stage 12 (GCN-KV's folds 3 to 6 with stage 9's recipe ran meanwhile, unread). With the
LSTMs beside, the ensemble had the best validation accuracy of the stage (82.5 against the
incumbent's 80.6, the mean over C, F, I) but lost in edit, most on I (70.4 against 86.1), as the
LSTMs beside lost edit on I at 10 Hz in stage 1 until stage 1's dropout of 0.5 on their output
(edit on I 58.0 to 69.9). The one candidate is stage 13's with that dropout, as one model and as
the ensemble of 3 scored from its runs: two changes of the incumbent (the LSTMs' place and their
dropout), one of stage 13's candidate. Seeds 0 to 2 per fold; the incumbent's stage-11 runs are
reused.""",
    15: """Declared after stage 14 kept its incumbent (criterion 85.9; the candidate's ensemble 84.0)
and before any stage-15 run; the LOUO rows seen were those seen at stage 14 and GCN-KV's folds 1
to 4 with stage 9's recipe. With stage 1's dropout the ensemble with the LSTMs beside kept the
accuracy (83.1 against the incumbent's 80.6, the mean over C, F, I) and gained edit on I (75.3
against 70.4 without it), still short of the incumbent's (86.1). Stage 2 raised the smoothing
weight from 0.15 to 0.5 with the LSTMs beside at 10 Hz and gained edit on I (69.9 to 76.4). The
one candidate is stage 14's with that weight, as one model and as the ensemble of 3 scored from
its runs. Seeds 0 to 2 per fold; the incumbent's stage-11 runs are reused.""",
    16: """Declared after stage 15 named its winner (criterion 87.0 against 85.9) and after that
winner's first LOUO folds (fold 1: the ensemble 82.2% / edit 83.5; fold 2's single models), before
any stage-16 run. The winner's validation accuracy is 84.0 (C, F, I), and the former choice lost 2.1
points of accuracy from validation to LOUO; the LOUO goal is 84. Users differ in speed (mean trial
length 76 s for D, 151 s for G: `python -m tools.experiments.user_speed`), so the one candidate
trains each trial, each epoch, as if performed at another speed (`time_stretch` 0.25: its samples
2.25 to 3.75 rows apart in place of 3), as one model and as the ensemble of 3 scored from its runs.
Training only: the inference graph is the winner's. Seeds 0 to 2 per fold; the incumbent's stage-15
runs are reused.""" + SPEED_ERRATUM,
    17: """Declared after stage 16 named its winner (criterion 88.9 against 87.0) and before any
stage-17 run or LOUO fold of that winner; the LOUO rows seen were those seen at stage 16 and the
stage-15 winner's folds 2 and 3. The stretch of 0.25 spans speeds 0.75 to 1.25 (a ratio of 1.7),
less than the users' mean trial lengths do (76 to 151 s, a ratio of 2.0). The one candidate
stretches by 0.4 (speeds 0.6 to 1.4; its samples 1.8 to 4.2 rows apart), as one model and as the
ensemble of 3 scored from its runs. Seeds 0 to 2 per fold; the incumbent's stage-16 runs are
reused.""" + SPEED_ERRATUM,
    18: """Declared while stage 17 ran (before its decision and before any stage-18 run); the LOUO rows
seen were those seen at stage 17, the stage-16 winner's fold 1 (its ensemble 82.9% / edit 76.5,
25.2 segments per trial against 20.4 true) and its fold 2's single models. Both candidates change
only inference, so they need no training: stage 17's winner with `min_segment` 3 and 5 (each
segment of its labels shorter than 0.9 s or 1.5 s at 3.3 Hz merged into the neighbour with more
probability over it, after the ensemble's mean and before the upsampling), scored from its
members' runs. Of the 793 gestures transcribed in the Suturing trials, 9 last under 1 s and 29
under 1.5 s (`python -m tools.experiments.user_speed`), so the merge can lose few true segments.
Seeds 0 to 2 per fold; the incumbent's runs are reused. When it was declared the weights format
had no field for `min_segment`; format 7 and the engine's merge came after, before any stage-18
run. Seen after the declaration and before any stage-18 run: the engine's parity check of the
merge, on the stage-16 winner's fold-1 ensemble with `min_segment` 5, printed test user B's
scores with it.""",
    19: """Declared after stage 18 named its winner (criterion 89.4) and before any stage-19 scoring;
the LOUO rows seen were those seen at stage 18, that winner's folds 1 to 3, the stage-16 single
model's folds 1 to 4 with and without the merge, and the confusion of that winner's folds 1 to 3
("Which gestures are confused", below, as drawn at commit edbba2c; it has since taken in more
folds): G9, 4.2% of their frames, is never predicted, and the gestures recalled least (G9, G8,
G2) are among the rarer ones. That prompt came from test users,
as stage 18's did; the choice is made on C, F and I alone. The cross entropy has been unweighted
since stage 5. Both candidates change only inference, so they need no training: stage 18's winner
with each member's logits less tau times the log of its training frames' class shares (add-one
smoothed; logit adjustment, Menon et al., ICLR 2021), tau 0.5 and 1, scored from its members'
runs; the shift is folded into each member's output bias, so the engine runs such a file as any
other. Seeds 0 to 2 per fold; the incumbent's runs are reused.""",
    20: """Declared after stage 19 kept its incumbent and before any stage-20 scoring; the LOUO rows
seen were that incumbent's over all 8 folds (83.3% / edit 89.0 / F1@50 84.8: accuracy 0.7 short
of the goal's 84, test user D, the fastest, at 67.6), its members' with and without the merge,
the confusion over its 8 folds, and GCN-KV's folds 1 to 3 with the stage-16 single model's
recipe. That prompt came from test users, as stages 18's and 19's did; the choice is made on C, F
and I alone. The members are trained on each trial at speeds 0.75 to 1.25 (`time_stretch`) and
run at 1 alone. The one candidate changes only inference, so it needs no training: stage 19's
winner with each member also run at speeds 0.75 and 1.25 (its samples 2.25 and 3.75 rows apart;
test-time augmentation by the training's own stretch), each of its samples taking the mean
probabilities of the 9 runs, each run's from its sample nearest in time, before the merge
(`speeds`; 3 times the work at inference). When the stage was declared the engine did not run
it: should it win, it would ship once the engine did. Seeds 0 to 2 per fold; the incumbent's runs are reused, and ties go
to it, the cheaper. Written after the decision: weights format 8 and the engine's runs at other
speeds came after it and after the tool's LOUO scores of its winner; on validation user C the
engine's labels and probabilities equal the tool's (4815 of 4815 rows, largest probability
difference 8.4e-7).""",
}


def validation_against_test(recs: dict[str, list[dict]], louo: dict[str, list[dict]], recipes) -> str:
    """Each recipe's accuracy on a validation user (seed 0, outer-fold features) beside its LOUO
    accuracy on the same user as a test user (seed 0), on the LOUO folds seen when stage 3 was
    declared, where both records exist."""
    from .recipe import STAGE_3_PROMPTED_BY, TUNE_FOLDS, USERS, validation_user

    parts = []
    for r in recipes:
        row = louo.get(f"mrgnet@{r.name}", [])
        for k in TUNE_FOLDS:
            user = validation_user(k)
            val = [x for x in recs.get(r.name, []) if x["split"] == k and x["seed"] == 0 and x["variant"] == "mrgnet"]
            test = [x for x in row if x["split"] == USERS.index(user) + 1 and x["split"] in STAGE_3_PROMPTED_BY and x["seed"] == 0]
            if val and test:
                parts.append(f"`{r.name}` on user {user}, {val[0]['mean']['accuracy']:.1f}% as a validation user and {test[0]['mean']['accuracy']:.1f}% as a test user")
    if not parts:
        return ""
    return " Each earlier winner's accuracy on a user it was validated on (stage 1 and 2 runs) and on the same user as a LOUO test user: " + "; ".join(parts) + "."


def tuning_records(results: Path, features: str = "outer", zero_delay: bool = False) -> dict[str, list[dict]]:
    """The validation runs of one kind (results/tuning, tuning-unseen, tuning-unseen-zero-delay),
    by recipe name."""
    from .train import tuning_dir

    root = Path(results) / tuning_dir(features, zero_delay)
    recs = {}
    for f in sorted(root.glob("*/seed*/split_*.json")) if root.is_dir() else []:
        r = json.loads(f.read_text())
        recs.setdefault(r["recipe"]["name"], []).append(r)
    return recs


def protocol_runs(recs: dict[str, list[dict]], entrants, stage=None) -> dict[str, list[dict]]:
    """Each entrant's runs that the protocol counts: the stage's variant (MRG-Net), one per fold, in the protocol's
    order of folds. A stage with several seeds (`Stage.seeds_of`; none: seed 0) counts a fold
    once each of them has run, as one run whose scores are their means (training time: their sum)."""
    from .recipe import TUNE_FOLDS

    def fold(rs: list[dict]) -> dict:
        if len(rs) == 1:
            return rs[0]
        return rs[0] | {"seeds": len(rs), "train_seconds": sum(r["train_seconds"] for r in rs),
                        "seconds_per_epoch": float(np.median([r["seconds_per_epoch"] for r in rs])),
                        "mean": {k: float(np.mean([r["mean"][k] for r in rs])) for k in rs[0]["mean"]}}

    out = {}
    for c in entrants:
        seeds = stage.seeds_of(c) if stage else (0,)
        by_fold = {}
        for r in recs.get(c.name, []):
            if r["variant"] == (stage.variant if stage else "mrgnet") and r["seed"] in seeds and r["split"] in TUNE_FOLDS:
                by_fold.setdefault(r["split"], {})[r["seed"]] = r
        out[c.name] = [fold([by_fold[k][s] for s in seeds]) for k in TUNE_FOLDS if len(by_fold.get(k, {})) == len(seeds)]
    return out


def criterion(rs: list[dict]) -> float:
    """The declared criterion: the mean of validation accuracy and edit over the runs."""
    return float(np.mean([(r["mean"]["accuracy"] + r["mean"]["edit"]) / 2 for r in rs]))


def halving(runs: dict[str, list[dict]]) -> set[str]:
    """The entrants successive halving has dropped, fold by fold in the protocol's order: after
    the first j folds, among the entrants that have run all of them, those whose criterion over
    exactly those folds trails the best by more than the margin (never the paper's recipe, the
    reference). Once dropped, an entrant stays so."""
    from .recipe import HALVING_MARGIN, PAPER, TUNE_FOLDS

    dropped = set()
    for j in range(1, len(TUNE_FOLDS) + 1):
        folds = set(TUNE_FOLDS[:j])
        so_far = {n: criterion([r for r in rs if r["split"] in folds]) for n, rs in runs.items() if n not in dropped and folds <= {r["split"] for r in rs}}
        if so_far:
            top = max(so_far.values())
            dropped |= {n for n, v in so_far.items() if top - v > HALVING_MARGIN and n != PAPER.name}
    return dropped


def changes(recipe, base) -> str:
    """What `recipe` sets otherwise than `base`, as "field value" pairs."""
    was = base.to_dict()
    return ", ".join(f"{k} {getattr(recipe, k)}" for k, v in recipe.to_dict().items() if k != "name" and v != was.get(k, getattr(base, k)))


def stage_table(title: str, stage, runs: dict[str, list[dict]], text: str, labels: dict[str, str]) -> tuple[list[str], str | None]:
    """One stage: its text, each entrant's scores per fold, criterion, state and training time
    (what it changes from the incumbent, or the paper's recipe, unless `labels` names it), and
    its winner once every entrant still racing has run all folds (None before, or if none is
    left)."""
    from .recipe import PAPER, TUNE_FOLDS, entrants

    incumbent, competing = stage.incumbent, entrants(stage)
    base = incumbent or PAPER
    lines = ["", f"### {title}", "", text, "",
             f"| recipe | what it changes from `{base.name}` | fold (validation user): accuracy / edit / F1@50 | criterion | training, s/epoch |",
             "|---|---|---|---:|---|"]
    crit = {n: criterion(rs) for n, rs in runs.items() if rs}
    dropped = halving(runs)
    # The folds every entrant other than the incumbent that has run shares, for a like-for-like
    # look at the incumbent while they catch up.
    ran = [{r["split"] for r in runs[c.name]} for c in competing if runs[c.name] and c is not PAPER and c is not incumbent]
    common = sorted(set.intersection(*ran), key=TUNE_FOLDS.index) if ran else []
    for c in competing:
        rs = runs[c.name]
        what = labels.get(c.name) or changes(c, base) or "the paper's recipe"
        seeds = f", mean of {rs[0]['seeds']} seeds" if rs and rs[0].get("seeds", 1) > 1 else ""
        folds = "; ".join(f"{r['split']} ({r['validation_user']}): {r['mean']['accuracy']:.1f} / {r['mean']['edit']:.1f} / {r['mean']['f1_50']:.1f}" for r in rs) + seeds or "not run yet"
        if rs:
            cell = f"{crit[c.name]:.1f} over {len(rs)} fold{'s' if len(rs) > 1 else ''}{' (dropped)' if c.name in dropped else ''}"
            if c is incumbent and common and len(common) < len(rs):
                same = criterion([r for r in rs if r["split"] in common])
                cell += f"; {same:.1f} over fold{'s' if len(common) > 1 else ''} {', '.join(map(str, common))}"
            time_s = f"{sum(r['train_seconds'] for r in rs) / 60:.0f} min, {np.median([r['seconds_per_epoch'] for r in rs]):.1f}"
        else:
            cell, time_s = "—", "—"
        lines.append(f"| `{c.name}` | {what} | {folds} | {cell} | {time_s} |")
    # The paper's recipe is the reference, run on the first fold only.
    racing = [c.name for c in competing if c.name not in dropped and c.name != PAPER.name]
    if not racing:
        return lines + ["", f"{title}: every candidate was dropped; no winner."], None
    if not all(len(runs[n]) == len(TUNE_FOLDS) for n in racing):
        return lines + ["", f"{title} has not finished: no winner yet."], None
    # Ties go to the cheaper recipe (fewer epochs).
    epochs = {c.name: c.epochs for c in competing}
    winner = max(racing, key=lambda n: (crit[n], -epochs[n]))
    verdict = f"**{title} winner: `{winner}`** (criterion {crit[winner]:.1f})."
    others = sorted((n for n in racing if n != winner), key=lambda n: -crit[n])
    if others:
        # How close the choice was, in the units seeds move a fold by ("Each seed on its own").
        verdict += (f" The runner-up, `{others[0]}`, is {crit[winner] - crit[others[0]]:.2f} points behind over "
                    "the same folds.")
    return lines + ["", verdict], winner


# The stages declared after, and in answer to, LOUO (test-user) scores, with what prompted each, as
# its text says; within each the choice is still made on the validation users alone.
LOUO_PROMPTED = {
    3: "the stage-2 winner's first LOUO folds",
    6: "the stage-5 winner's LOUO accuracy, short of the goal's 84",
    8: "the stage-7 winner's LOUO accuracy, 76.8",
    10: "the stage-7 and stage-9 winners losing on the LOUO test users what they had gained on the validation users",
    11: "one LOUO fold of its candidate, run as a check of the engine's ensemble path",
    12: "the stage-11 ensemble's LOUO accuracy, 5.0 short of the goal's 84",
    13: "the higher LOUO accuracy of the LSTMs beside their ED-TCNs at 10 Hz",
    16: "the former choice losing 2.1 points of accuracy from validation to LOUO",
    18: "the stage-16 winner's over-segmentation on LOUO fold 1",
    19: "the gestures the incumbent confused over its LOUO folds",
    20: "the incumbent's LOUO accuracy, 0.7 short of the goal's 84",
}
PROMPTED_LABEL = "*Prompted by test users' scores: {what}. The choice among its entrants is made on the validation users alone.*"


def validation_test_folds() -> list[int]:
    """The outer folds whose test user was a validation user of the search."""
    from .recipe import TUNE_FOLDS, validation_user

    return sorted(k for k, u in TEST_USER.items() if u in {validation_user(j) for j in TUNE_FOLDS})


def tuning(results: Path, louo: dict[str, list[dict]]) -> tuple[list[str], str | None, str | None]:
    """The validation search, stage by stage: each entrant's scores per fold, its criterion, its
    state, and the stage's winner once every entrant has run all folds or been dropped. Also
    returns the search's current choice, the last decided stage's winner, and the zero-delay
    search's (None before one)."""
    from .recipe import HALVING_MARGIN, SEARCHES, STAGE_3_PROMPTED_BY, STAGES, TUNE_FOLDS, entrants, validation_user
    from .recipe import PAPER as PAPER_RECIPE

    recs = {features: tuning_records(results, features) for features in {st.features for st in STAGES}}
    (zd_stage,) = SEARCHES["zero-delay"]
    zd_recs = tuning_records(results, zd_stage.features, zero_delay=True)
    if not any(recs.values()) and not zd_recs:
        return [], None, None
    seen = validation_test_folds()
    clean = sorted(k for k in TEST_USER if k not in seen)
    prompted = f"{STAGE_3_PROMPTED_BY[0]}-{STAGE_3_PROMPTED_BY[-1]}"
    lines = ["", TUNING_HEAD.format(folds=", ".join(map(str, TUNE_FOLDS)), tests=", ".join(TEST_USER[k] for k in TUNE_FOLDS),
                                    vals=", ".join(validation_user(k) for k in TUNE_FOLDS), margin=HALVING_MARGIN,
                                    val_folds=", ".join(map(str, seen)), clean_folds=", ".join(map(str, clean)),
                                    clean=", ".join(TEST_USER[k] for k in clean),
                                    prompted=prompted)]
    standing = None  # the winner of the last stage decided
    glance = []  # one row per stage judged, for the overview above the stages
    for number, stage in enumerate(STAGES, 1):
        incumbent = stage.incumbent
        if incumbent and incumbent.name != standing:
            # A stage was declared against the winner the last one had then.
            lines += ["", f"Stage {number} is declared against `{incumbent.name}`, which is not stage {number - 1}'s winner on these records: it is not judged."]
            break
        runs = protocol_runs(recs[stage.features], entrants(stage), stage)
        text = STAGE_TEXT[number]
        if number == 2:
            low = min(runs[incumbent.name], key=lambda r: r["mean"]["edit"])
            text = text.format(edit=np.mean([r["mean"]["edit"] for r in runs[incumbent.name]]), low_edit=low["mean"]["edit"], low_user=low["validation_user"])
        if number == 3:
            text = text.format(gaps=validation_against_test(recs["outer"], louo, (stage.reentered[0], incumbent)),
                               prompted=prompted)
        if number in LOUO_PROMPTED:
            text = PROMPTED_LABEL.format(what=LOUO_PROMPTED[number]) + "\n\n" + text
        labels = {}
        if incumbent:
            labels[incumbent.name] = f"the incumbent, stage {number - 1}'s winner" + (", run again" if stage.features != STAGES[number - 2].features else "")
        for c in stage.reentered:
            labels[c.name] = f"{changes(c, incumbent)}: stage {next(i for i, st in enumerate(STAGES, 1) if c in st.candidates)}'s winner, run again"
        table, winner = stage_table(f"Stage {number}", stage, runs, text, labels)
        lines += table
        tried = "; ".join(changes(c, incumbent or PAPER_RECIPE) or "the paper's recipe" for c in stage.candidates)
        if winner is None:
            decision = "not decided yet"
        elif incumbent and winner == incumbent.name:
            decision = f"kept the incumbent ({criterion(runs[winner]):.1f})"
        else:
            won = next(c for c in entrants(stage) if c.name == winner)
            decision = f"{changes(won, incumbent or PAPER_RECIPE) or 'the paper recipe'} ({criterion(runs[winner]):.1f})"
        glance.append(f"| {number} | {tried} | {decision} | {LOUO_PROMPTED.get(number, 'no')} |")
        if winner is None:
            break
        standing = winner
    lines[2:2] = ["", GLANCE_HEAD, "", "| stage | candidates (each one's change from the incumbent) | decision (criterion) | prompted by test users' scores |",
                  "|---:|---|---|---|"] + glance
    if standing:
        once = "" if f"mrgnet@{standing}" in louo else " (once run)"
        lines += ["", f"The search's current choice is `{standing}`: its LOUO rows are the `@{standing}` rows of the table above{once}."]
    else:
        lines += ["", "No LOUO row uses a tuned recipe yet."]
    table, zd_winner = stage_table("Zero-delay search, stage 1", zd_stage, protocol_runs(zd_recs, entrants(zd_stage)), ZERO_DELAY_TEXT,
                                   {zd_stage.incumbent.name: "the incumbent, the zero-delay default's recipe when the search was declared"})
    lines += ["", ZERO_DELAY_HEAD.format(folds=", ".join(map(str, TUNE_FOLDS)), vals=", ".join(validation_user(k) for k in TUNE_FOLDS))] + table
    if zd_winner:
        once = "" if f"mrgnet_zero_delay@{zd_winner}" in louo else " (once run)"
        lines += ["", f"The zero-delay search's current choice is `{zd_winner}`: its LOUO rows are `mrgnet_zero_delay@{zd_winner}` and `mrgnet_causal@{zd_winner}` in the table above{once}."]
    return lines, standing, zd_winner


GLANCE_HEAD = """### The stages at a glance

Each stage's candidates, as their change from the incumbent, and its decision with the winner's
criterion; the stages below give each entrant's scores, and why each stage was declared."""

ZERO_DELAY_HEAD = """## Choosing a zero-delay recipe on validation users

The model `mrgnet stream` runs is causal with zero decision delay, and a recipe chosen for the
offline model need not suit it (`weights/README.md`: the offline winner's graph did not fit its
training trials zero-delay). So it has a search of its own, with stage 3's protocol: outer folds
{folds}, validation users {vals}, features from the split that tests the validation user, the
same criterion and halving; records in `results/tuning-unseen-zero-delay/`. As there, the
feature CNNs were trained with the outer folds' test users, and no fold is clean: no
zero-delay MRG-Net had been tested on any LOUO fold when the search was declared, but the
incumbent's offline LOUO folds 1-5 had been seen. Reproduce:
`python -m tools tune --search zero-delay --recipes NAME`."""

ZERO_DELAY_TEXT = """Declared after the offline search's stage 3 and before any of its own runs. The incumbent is
the recipe of the zero-delay default shipped then (stage 1's winner, the arm LSTMs beside the
ED-TCNs at the full rate, kernel 51). On a small training set the video ED-TCN alone fitted zero-delay as
it does offline with kernel 9, and not with 51 (`python -m tools.experiments.causal_fit`; no
kernel-9 MRG-Net was tried), so both
candidates take kernel 9: with the arm LSTMs at the bottleneck (the offline winner's graph),
and beside, as the incumbent."""


IN_USE = """- **With the search's current choice, the gap is accuracy.** `{row}` ({folds} of 8 folds, {seeds}):
  edit {edit:.1f} against the paper's {paper_edit} ({gap_edit:+.1f}) and {segments} segments per
  trial (predicted / true), but accuracy {acc:.1f} against {paper_acc} ({gap_acc:+.1f}).{confused}
"""
CONFUSED = """ Which
  gestures it is lost on: "Which gestures are confused", above."""


def in_use(runs: dict[str, list[dict]], recipe: str | None, confused: set[str] = frozenset()) -> str:
    """The discussion's line on the tuned recipe's own row, once it has one (pointing at its
    confusion matrix where `confused`, the rows that have one, holds it)."""
    row = f"mrgnet@{recipe}"
    if recipe is None or row not in runs:
        return ""
    recs = runs[row]
    acc, edit = (float(np.mean(list(fold_means(recs, k).values()))) for k in ("accuracy", "edit"))
    paper_acc, paper_edit = PAPER["mrgnet"]
    seeds = len(by_seed(recs))
    members = recs[0].get("recipe", {}).get("members", 1)
    seeds_s = f"{seeds} seed{'s' if seeds > 1 else ''}" + (f" of an ensemble of {members}" if members > 1 else "")
    return IN_USE.format(row=row, folds=len({r["split"] for r in recs}), seeds=seeds_s, edit=edit,
                         paper_edit=paper_edit, gap_edit=round(edit, 1) - paper_edit, segments=segment_counts(recs), acc=acc,
                         paper_acc=paper_acc, gap_acc=round(acc, 1) - paper_acc, confused=CONFUSED if row in confused else "")


def tuned_minutes(runs: dict[str, list[dict]]) -> str:
    """The range of fold training times of the tuned MRG-Net rows, by sample rate where they
    differ (a lower rate is several times cheaper)."""
    recs = [r for name, rs in runs.items() if name.startswith("mrgnet@") for r in rs]
    if not recs:
        return ""
    by_stride: dict[int, list[dict]] = {}
    for r in recs:
        by_stride.setdefault(r.get("recipe", {}).get("sample_stride", 1), []).append(r)

    def span(rs):
        lo, hi = (f"{f(r['train_seconds'] for r in rs) / 60:.0f}" for f in (min, max))
        return lo if lo == hi else f"{lo}-{hi}"

    devices = ", ".join(sorted({r["device"] for r in recs}))
    if len(by_stride) == 1:
        return f" Folds of the tuned MRG-Net rows took {span(recs)} minutes each ({devices}; an ensemble's fold adds its members' training)."
    (k0, rs0), *rest = sorted(by_stride.items())
    parts = f"{span(rs0)} minutes each at {10 / k0:.3g} Hz" + "".join(f" and {span(rs)} at {10 / k:.3g} Hz" for k, rs in rest)
    return f" Folds of the tuned MRG-Net rows took {parts} ({devices}; an ensemble's fold adds its members' training)."


def segment_means(recs: list[dict]) -> tuple[float, float, int, int] | None:
    """Predicted and true segments per trial over the runs whose records count them, with how
    many runs do and how many were scored (records written before the counts were have none:
    `python -m tools count-segments` adds them from the fold weights, where those still exist)."""
    scored = [r for r in recs if r["trials"]]
    counted = [r for r in scored if all("segments" in m for m in r["trials"].values())]
    if not counted:
        return None
    trials = [m for r in counted for m in r["trials"].values()]
    return float(np.mean([m["segments"] for m in trials])), float(np.mean([m["true_segments"] for m in trials])), len(counted), len(scored)


def segment_counts(recs: list[dict]) -> str:
    """`segment_means` as a table cell."""
    means = segment_means(recs)
    if means is None:
        return "—"
    pred, true, counted, scored = means
    cell = f"{pred:.1f} / {true:.1f}"
    return cell if counted == scored else f"{cell} ({counted} of {scored} runs)"


def recipe_figure(runs: dict[str, list[dict]], docs: Path, paper_run: dict | None) -> list[str]:
    """The picture of the search winners on Suturing_B001, when it and every record it cites exist."""
    recs = [next((r for r in runs.get(row, []) if r["seed"] == 0 and r["split"] == 1), None) for _, row in RECIPE_FIGURE_ROWS]
    pictures = (docs / RECIPE_FIGURE_PNG).exists() and (docs / FIGURE_PNG).exists()  # it points to the first
    if not pictures or not all(r and "Suturing_B001" in r["trials"] for r in recs + [paper_run]):
        return []

    def score(r: dict) -> str:
        m = r["trials"]["Suturing_B001"]
        return f"{m['accuracy']:.1f}% / edit {m['edit']:.1f}"

    names = [f"{label} (`{row.split('@')[1]}`)" for label, row in RECIPE_FIGURE_ROWS]
    models = " ".join(f'--model "{label}=runs/{row}_seed0_split1.safetensors"' for label, row in RECIPE_FIGURE_ROWS)
    return ["", RECIPE_FIGURE.format(png=RECIPE_FIGURE_PNG, rows=", then ".join(names), scores=" and ".join(score(r) for r in recs), paper=score(paper_run), models=models)]


ROWS_SVG = "img/louo_rows.svg"
# The goal issue #14 sets for MRG-Net's LOUO accuracy and edit score.
GOAL = (84.0, 85.0)
# The rest of issue #14's goal: F1@50 and the predicted segments' distance from the truth, over
# at least this many folds and seeds.
GOAL_F1, GOAL_SEGMENTS, GOAL_FOLDS, GOAL_SEEDS = 75.0, 0.25, 8, 3
NAMES = {"mrgnet": "MRG-Net", "pure_kin": "Pure-Kin", "pure_vis": "Pure-Vis", "tcn_kv": "TCN-KV", "tcn_kv_nosplit": "TCN-KV-nosplit", "gcn_kv": "GCN-KV"}


def summary(runs: dict[str, list[dict]], recipe: str | None, where: str = "below") -> list[str]:
    """The page's answer in three paragraphs: the search's current choice against the goal
    (with what a seed alone moves it), how it was chosen, and Table III with it. `where` says
    where the page's sections are from the text's place ("below", or the page's path)."""
    from .recipe import STAGES, TUNE_FOLDS, validation_user

    row = f"mrgnet@{recipe}"
    if recipe is None or row not in runs:
        return []
    recs = runs[row]
    # Unrounded: a mean of 83.95 misses a goal of 84, though it prints as 84.0.
    means = {k: float(np.mean(list(fold_means(recs, k).values()))) for k in ("accuracy", "edit", "f1_50")}
    folds, seeds = len({r["split"] for r in recs}), by_seed(recs)
    checks, met = [], []
    # F1 of records written before the standard rule is the old rule's: said where it counts.
    old = sum(r.get("metrics") != METRICS_VERSION for r in recs)
    old_rule = f"; by the old F1 rule in {old} of its {len(recs)} records" if old else ""
    for key, goal, label in (("accuracy", GOAL[0], "accuracy"), ("edit", GOAL[1], "edit"), ("f1_50", GOAL_F1, "F1@50")):
        margin = means[key] - goal
        met.append(margin >= 0)
        checks.append(f"{label} {means[key]:.2f} ({'meets' if margin >= 0 else 'misses'} ≥ {goal:.0f} by {abs(margin):.2f}{old_rule if key == 'f1_50' else ''})")
    seg = segment_means(recs)
    # A row whose records do not count segments cannot be said to meet that part.
    met.append(seg is not None and abs(seg[0] / seg[1] - 1) <= GOAL_SEGMENTS)
    if seg:
        checks.append(f"{seg[0]:.1f} segments per trial against {seg[1]:.1f} true ({seg[0] / seg[1] - 1:+.0%}; the goal: within ±{GOAL_SEGMENTS:.0%})")
    enough = folds >= GOAL_FOLDS and len(seeds) >= GOAL_SEEDS
    verdict = ("It meets every part of the goal." if enough and all(met) else
               "The goal is not met." if enough else
               f"Not judged yet: the goal asks for {GOAL_FOLDS} folds and {GOAL_SEEDS} seeds.")
    caveat, spread = "", ""
    per = seed_means(seeds)
    if len(per) > 1:
        below = [f"seed {s} alone reaches {m[k]:.1f} {k}" for s, m in per.items() for k, goal in zip(("accuracy", "edit"), GOAL) if m[k] < goal]
        caveat = (f" Its {len(seeds)} seeds' means span accuracy {min(m['accuracy'] for m in per.values()):.1f} to "
                  f"{max(m['accuracy'] for m in per.values()):.1f} and edit {min(m['edit'] for m in per.values()):.1f} to "
                  f"{max(m['edit'] for m in per.values()):.1f}" + (f", and {', '.join(below)}, below the goal: a margin that small is within what a seed moves the row." if below else "."))
        spread = " MRG-Net's own seeds span " + " and ".join(
            f"{max(m[k] for m in per.values()) - min(m[k] for m in per.values()):.1f} points in {k}" for k in ("accuracy", "edit")) + \
            ": a gap smaller than that may be the seed's alone."
    choice = (f"**The chosen recipe**, `{recipe}` (the validation search's current choice): MRG-Net over {folds} of 8 folds "
              f"and {len(seeds)} seed{'s' * (len(seeds) != 1)} reaches " + ", ".join(checks) + f". {verdict}{caveat}")
    prompted = sorted(LOUO_PROMPTED)
    seen = validation_test_folds()
    how = (f"**How it was chosen.** On validation users only ({', '.join(validation_user(k) for k in TUNE_FOLDS)}, in outer folds "
           f"{', '.join(map(str, TUNE_FOLDS))}), in {len(STAGES)} stages, each declared before its runs "
           f"(\"Choosing a recipe on validation users\", {where}). This is the cheaper design, and it did not keep the test users "
           "out of sight: LOUO rows were run between stages, and stages "
           f"{', '.join(map(str, prompted[:-1]))} and {prompted[-1]} were declared in answer to test users' scores (each says what "
           f"prompted it); the validation users are also the test users of LOUO folds {', '.join(map(str, seen))}. Each stage's choice was made on the "
           "validation users alone, but the LOUO figures of the chosen recipe are not those of users unseen by every choice: "
           "read them as optimistic.")
    against, missing, beaten = [], [], False
    for abl in ABLATIONS:
        name = f"{abl}@{recipe}"
        if name not in runs:
            missing.append(NAMES[abl])
            continue
        common, _, diff = compare(runs, name, row, same_seeds=True)
        if not common:
            missing.append(NAMES[abl])
            continue
        used = sorted({r["seed"] for r in runs[name]} & set(seeds))
        parts = [f"{'ahead by' if diff[k] > 0 else 'behind by' if diff[k] < 0 else 'level'}{f' {abs(diff[k]):.1f}' if diff[k] else ''} in {k}" for k in ("accuracy", "edit")]
        acc_ahead, edit_ahead, n = folds_ahead(runs, name, row)
        beaten |= diff["accuracy"] >= 0 or diff["edit"] >= 0
        against.append(f"{NAMES[abl]} is {' and '.join(parts)} (seed{'s' * (len(used) != 1)} {', '.join(map(str, used))}, "
                       f"{len(common)} of 8 folds; above MRG-Net on {acc_ahead} of {n} folds in accuracy and {edit_ahead} in edit)")
    if against:
        table3 = (f"**Table III with this recipe** (each ablation against MRG-Net on the same seeds and folds, \"Each variant "
                  f"against MRG-Net\", {where}): " + "; ".join(against) + ". "
                  + ("So the paper's ordering, MRG-Net above every ablation, does not hold here." if beaten else
                     "MRG-Net is above each of them, as in the paper.")
                  + spread + (f" Not run with this recipe yet: {', '.join(missing)}." if missing else ""))
    else:
        table3 = f"**Table III with this recipe**: no ablation has run with it yet ({', '.join(missing)})."
    return ["", "## Summary", "", choice, "", how, "", table3]


PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def rows_svg(runs: dict[str, list[dict]]) -> str:
    """Every LOUO row's mean accuracy against its mean edit (with ± one std over folds), beside
    the paper's figures and the goal of issue #14, as a standalone SVG."""
    points = []
    for name in sorted(runs, key=order_key):
        means = {k: list(fold_means(runs[name], k).values()) for k in ("accuracy", "edit")}
        points.append((name, float(np.mean(means["edit"])), float(np.mean(means["accuracy"])),
                       float(np.std(means["edit"])), float(np.std(means["accuracy"]))))
    paper = [(v, e, a) for v, (a, e) in PAPER.items() if a is not None]
    xs = [p[1] for p in points] + [e for _, e, _ in paper] + [GOAL[1]]
    ys = [p[2] for p in points] + [a for _, _, a in paper] + [GOAL[0]]
    x0, x1 = 5 * np.floor(min(xs) / 5 - 1), min(100.0, 5 * np.ceil(max(xs) / 5 + 1))
    y0, y1 = 5 * np.floor(min(ys) / 5 - 1), min(100.0, 5 * np.ceil(max(ys) / 5 + 1))
    w, h, left, top, pw, ph = 980, 520, 60, 20, 520, 440  # the plot area: left, top, pw x ph
    X = lambda v: left + (v - x0) / (x1 - x0) * pw  # noqa: E731
    Y = lambda v: top + ph - (v - y0) / (y1 - y0) * ph  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<rect x="{X(GOAL[1]):.1f}" y="{Y(y1):.1f}" width="{X(x1) - X(GOAL[1]):.1f}" height="{Y(GOAL[0]) - Y(y1):.1f}" fill="#e5f5e0"/>',
           f'<text x="{X(GOAL[1]) + 4:.1f}" y="{Y(y1) + 14:.1f}" fill="#31a354">goal</text>']
    for v in np.arange(x0, x1 + 0.1, 5):
        out.append(f'<line x1="{X(v):.1f}" y1="{top}" x2="{X(v):.1f}" y2="{top + ph}" stroke="#ddd"/>')
        out.append(f'<text x="{X(v):.1f}" y="{top + ph + 16}" text-anchor="middle">{v:.0f}</text>')
    for v in np.arange(y0, y1 + 0.1, 5):
        out.append(f'<line x1="{left}" y1="{Y(v):.1f}" x2="{left + pw}" y2="{Y(v):.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{left - 6}" y="{Y(v) + 4:.1f}" text-anchor="end">{v:.0f}</text>')
    out.append(f'<text x="{left + pw / 2}" y="{top + ph + 36}" text-anchor="middle">edit score (mean over folds)</text>')
    out.append(f'<text transform="translate(16 {top + ph / 2}) rotate(-90)" text-anchor="middle">accuracy, % (mean over folds)</text>')
    color = {v: PALETTE[i % len(PALETTE)] for i, v in enumerate(ORDER)}
    for v, e, a in paper:
        c = color.get(v, "#444")
        out.append(f'<rect x="{X(e) - 5:.1f}" y="{Y(a) - 5:.1f}" width="10" height="10" fill="none" stroke="{c}" stroke-width="2"/>')
    legend_x, ly = left + pw + 30, top + 10
    out.append(f'<text x="{legend_x}" y="{ly}" font-weight="bold">LOUO rows (&#177; one std over folds)</text>')
    for i, (name, e, a, se, sa) in enumerate(points, 1):
        c = color.get(base_variant(name), "#444")
        online = "_causal" in name or "_zero_delay" in name
        out.append(f'<line x1="{X(e - se):.1f}" y1="{Y(a):.1f}" x2="{X(e + se):.1f}" y2="{Y(a):.1f}" stroke="{c}" stroke-opacity="0.35"/>')
        out.append(f'<line x1="{X(e):.1f}" y1="{Y(a - sa):.1f}" x2="{X(e):.1f}" y2="{Y(a + sa):.1f}" stroke="{c}" stroke-opacity="0.35"/>')
        marker = (f'<polygon points="{X(e):.1f},{Y(a) - 6:.1f} {X(e) - 6:.1f},{Y(a) + 5:.1f} {X(e) + 6:.1f},{Y(a) + 5:.1f}" fill="{c}"/>'
                  if online else f'<circle cx="{X(e):.1f}" cy="{Y(a):.1f}" r="5" fill="{c}"/>')
        out.append(marker)
        out.append(f'<text x="{X(e) + 7:.1f}" y="{Y(a) - 6:.1f}" font-size="10">{i}</text>')
        out.append(f'<text x="{legend_x}" y="{ly + 18 * i}"><tspan fill="{c}">{i}</tspan> {name}: {a:.1f} / {e:.1f}</text>')
    ly += 18 * (len(points) + 2)
    out.append(f'<text x="{legend_x}" y="{ly}">&#9679; offline   &#9650; online (causal, zero delay)</text>')
    out.append(f'<text x="{legend_x}" y="{ly + 18}">&#9633; the paper\'s figure for the variant of that colour</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def experiment_record(results: Path, name: str) -> dict | None:
    """A record a probe or experiment wrote into results/ (None until it has run)."""
    path = Path(results) / name
    return json.loads(path.read_text()) if path.is_file() else None


README_BEGIN = "<!-- generated by `python -m tools results` from results/: edit tools/results.py, not this block -->"
README_END = "<!-- end of the generated block -->"


def headline(runs: dict[str, list[dict]], recipe: str | None, zd_recipe: str | None, live: dict[str, dict[float, str]] | None = None) -> list[str]:
    """The README's table of the rows a visitor asks about first, each beside the paper's figures
    for its variant: the paper's recipe as written, the chosen recipe (and its seed 0, which the
    ablations run), the ablations with it, the shipped live models at each latency budget
    (`live`: the live search's filter per budget), and the former streaming models."""
    wanted = [("MRG-Net, the paper's recipe as written", "mrgnet", None)]
    if recipe:
        wanted.append(("**MRG-Net, the chosen recipe** (the offline default's recipe)", f"mrgnet@{recipe}", None))
        if len(by_seed(runs.get(f"mrgnet@{recipe}", []))) > 1:
            wanted.append(("MRG-Net, the chosen recipe, ensemble seed 0", f"mrgnet@{recipe}", 0))
        wanted += [(f"{NAMES[a]}, the chosen recipe", f"{a}@{recipe}", None) for a in ABLATIONS]
    for variant, label in (("pure_kin", "Pure-Kin live (kinematics only)"), ("mrgnet", "MRG-Net live")):
        for budget, name in sorted((live or {}).get(variant, {}).items()):
            wanted.append((f"{label}, labels final within {budget:g} s", f"{variant}_zero_delay@{name}", None))
    if zd_recipe:
        wanted += [("MRG-Net, zero delay (the former streaming default's recipe)", f"mrgnet_zero_delay@{zd_recipe}", None),
                 ("MRG-Net, causal (decision delay up to 7 samples)", f"mrgnet_causal@{zd_recipe}", None)]
    out = ["| leave-one-user-out, Suturing | seeds x folds | accuracy | edit | F1@50 | segments per trial (true) | the paper: accuracy / edit |",
           "|---|---|---:|---:|---:|---|---|"]
    marked = False
    for label, name, seed in wanted:
        paper = PAPER.get(base_variant(name), (None, None))
        paper_s = f"{paper[0]} / {paper[1]}" if paper[0] is not None else "—"
        recs = [r for r in runs.get(name, []) if seed is None or r["seed"] == seed]
        if not recs:
            out.append(f"| {label} | not run yet | | | | | {paper_s} |")
            continue
        seeds = by_seed(recs)
        folds = sorted({r["split"] for r in recs})
        same = len({tuple(r["split"] for r in v) for v in seeds.values()}) == 1
        size = f"{len(seeds)} x {len(folds)}" if same else f"{len(seeds)} seeds, {len(folds)} folds"
        old_f1 = rows.provenance(recs)["f1_rule"] != "standard"
        marked |= old_f1
        cells = " | ".join(f"{np.mean(list(fold_means(recs, k).values())):.1f}" + ("†" if k == "f1_50" and old_f1 else "") for k in ("accuracy", "edit", "f1_50"))
        seg = segment_means(recs)
        out.append(f"| {label} | {size} | {cells} | {f'{seg[0]:.1f} ({seg[1]:.1f})' if seg else '—'} | {paper_s} |")
    if marked:
        out += ["", "† F1 by the project's old rule in some or all of the row's records, written before records kept their "
                "predictions: they cannot be scored again by the standard rule until they are renewed (`--renew`, docs/results.md)."]
    return out


def update_readme(readme: Path, block: list[str]) -> None:
    """Put `block` between the README's markers; a README without them is an error, so that the
    block is never appended somewhere nobody reads it."""
    text = readme.read_text()
    if text.count(README_BEGIN) != 1 or text.count(README_END) != 1 or text.index(README_BEGIN) > text.index(README_END):
        raise ValueError(f"{readme}: needs one line `{README_BEGIN}` and, after it, one `{README_END}`")
    head, rest = text.split(README_BEGIN)
    tail = rest.split(README_END)[1]
    readme.write_text(head + README_BEGIN + "\n" + "\n".join(block) + "\n" + README_END + tail)


def appendix_path(out: Path) -> Path:
    """Where the page's appendix goes: beside it, `results-appendix.md` for `results.md`."""
    return Path(out).with_name(Path(out).stem + "-appendix.md")


PROTOCOL = """## The protocol

Leave-one-user-out on JIGSAWS Suturing, as the paper: 8 folds, each testing one user (B to I) and
training on the other seven (`../shared/jigsaws/Suturing/splits`), with Lea's 128-d video features
of that fold (a CNN trained without its test user). 38 trials: `Suturing_G001` has no kinematics
in this copy and is left out of every row. Metrics are per trial at every 10 Hz feature row,
averaged over a fold's test trials and over the seeds run on that fold, then mean ± std over folds
(population std): frame accuracy, the segmental edit score, and segmental F1 at IoU 0.10, 0.25 and
0.50 by the rule of Lea et al. and MS-TCN (each predicted segment takes the true segment of its
label with the highest IoU; a hit if that reaches the threshold and is not matched yet). An
ensemble seed is one ensemble of 3 models per fold: ensemble seeds 0, 1 and 2 are member seeds 0-2,
3-5 and 6-8.

**Its known optimism.** The recipes were chosen on validation users C, F and I (in outer folds 1,
4 and 7), who are also the test users of folds 2, 5 and 8, and several stages of the offline search
were declared after test users' scores were seen (the appendix says which). So the all-fold
figures of searched recipes are optimistic. The clean columns average only folds {clean}, whose
test users no choice ever saw.

**What can be checked.** A record made by the current tool keeps each test trial's predicted
labels (`predictions`: segments with their 30 Hz frames), and `python -m tools rescore RECORD`
computes every metric again from them and the data's transcriptions alone. Records written before
that keep no predictions and score F1 by an older rule (a predicted segment matched among the
unused true segments only, which inflates F1@10 and F1@25); the *records* column says so, and
`python -m tools train ... --renew` makes them again where their weights reproduce them. Training
is pinned to PyTorch's AVX2 kernels and one thread (`tools/pin.py`): a record trained again gives
the same scores on any x86-64 CPU with AVX2, under the same torch (2.15.0, `tools/requirements.txt`).
A record written from a tree with uncommitted changes to its code says so, and so does its row;
a record renewed with its runs trained again counts as committed code's, which reproduced it."""


def live_ceiling(recipe: str | None) -> dict[str, str]:
    """The offline row each live model's figure draws as its ceiling: the search's choice, and
    Pure-Kin's row with it."""
    return {} if recipe is None else {"mrgnet": f"mrgnet@{recipe}", "pure_kin": f"pure_kin@{recipe}"}


def write(results: Path, out: Path, readme: Path | None = None) -> None:
    """docs/results.md (the table, the figure, the protocol, how to reproduce each row), its
    appendix (the search, the studies, per-fold tables), results/summary.json, and the README's
    generated block where `readme` is given."""
    out = Path(out)
    appendix = appendix_path(out)
    runs = load(results)
    untranscribed = ", ".join(f"`{name}`" for name, (acc, _) in PAPER.items() if acc is None)
    lines = [
        "## Every row in detail",
        "",
        "The gap is ours minus the paper's, in points; it compares means over different fold sets",
        f"while a row has fewer than 8 folds. The {untranscribed} row shows no paper figures: they were",
        "not transcribed from the paper when this tool was written, and none is guessed. `_causal` and",
        "`_zero_delay` rows are set against the same paper figures: the paper calls MRG-Net online but",
        "reports one figure per variant, from ED-TCNs that, as it describes them, see ahead.",
        "Segments per trial are the mean over every test trial of the runs whose records count them",
        "(\"k of n runs\" where some do not); a row none of whose records do shows —, and for those the",
        "diagnosis below counts them from the fold weights of that time (as mean ± std over folds).",
        "An ensemble row's training wall time is its members' (rows scored from the same members share",
        "it); inference, and so running each member at several speeds, is not counted.",
        "",
        "| variant | seeds | folds | accuracy | edit | F1@10 | F1@25 | F1@50 | segments per trial, predicted / true | paper acc / edit | gap acc / edit | s/epoch, training wall time, device |",
        "|---|---:|---:|---|---|---|---|---|---|---|---|---|",
    ]
    tuning_lines, recipe, zd_recipe = tuning(results, runs)
    live_lines, live_chosen, live_trained, live_ahead, live_earlier, live_picks = live_search(results)
    members = shipped_members(Path(results).parent / "weights")
    if readme is not None:
        # The summary's paragraphs without its heading; the live rows the shipped files have.
        update_readme(Path(readme), headline(runs, recipe, zd_recipe, shipped(runs, live_chosen, live_earlier, members)) + summary(runs, recipe, "in [the appendix](docs/results-appendix.md)")[2:])
    commands, per_fold = [], []
    order = sorted(runs, key=order_key)
    for name in order:
        recs = runs[name]
        seed_recs = by_seed(recs)
        seeds = list(seed_recs)
        folds = sorted({r["split"] for r in recs})
        # Seeds are averaged within a fold first, so a fold run with more seeds weighs no more.
        means = {k: list(fold_means(recs, k).values()) for k in METRICS}
        paper = PAPER.get(base_variant(name), (None, None))
        if paper[0] is None:
            paper_s = gap_s = "—"
        else:
            paper_s = f"{paper[0]} / {paper[1]}"
            gap_s = f"{np.mean(means['accuracy']) - paper[0]:+.1f} / {np.mean(means['edit']) - paper[1]:+.1f}"
        spe = np.median([r["seconds_per_epoch"] for r in recs])
        wall = sum(r["train_seconds"] for r in recs) / 60
        devices = ", ".join(sorted({r["device"] for r in recs}))
        cells = " | ".join(fmt(means[k]) for k in METRICS)
        folds_per_seed = [len(v) for v in seed_recs.values()]  # one record per seed and split
        # A seed still running covers fewer folds; say so rather than count it as a full seed.
        seeds_s = str(len(seeds)) if len(set(folds_per_seed)) == 1 else f"{len(seeds)} (folds per seed: {', '.join(map(str, folds_per_seed))})"
        mark = " **(chosen)**" if recipe and name == f"mrgnet@{recipe}" else ""
        lines.append(f"| {name}{mark} | {seeds_s} | {len(folds)} of 8 | {cells} | {segment_counts(recs)} | {paper_s} | {gap_s} | {spe:.1f}, {wall:.0f} min, {devices} |")
        flags = " --causal" if "_causal" in name else " --zero-delay" if "_zero_delay" in name else ""
        flags += f" --recipe {name.split('@')[1]}" if "@" in name else ""
        commands.append(
            f"- `{name}`: `python -m tools train --variant {base_variant(name)}{flags} --splits 1-8 "
            f"--seeds {','.join(map(str, seeds))}` ({recs[0]['epochs']} epochs; folds done: {', '.join(map(str, folds))})"
        )
        per_fold += ["", f"### {name}", "", "| seed | split (test user) | accuracy | edit | F1@10 | F1@25 | F1@50 | training |", "|---:|---|---:|---:|---:|---:|---:|---:|"]
        for r in recs:
            vals = " | ".join(f"{r['mean'][k]:.1f}" for k in METRICS)
            per_fold.append(f"| {r['seed']} | {r['split']} ({TEST_USER.get(r['split'], '?')}) | {vals} | {r['train_seconds'] / 60:.0f} min |")
    facts = [rows.row(name, runs[name]) for name in order]
    Path(results).mkdir(parents=True, exist_ok=True)
    (Path(results) / "summary.json").write_text(json.dumps({"about": "One object per LOUO row of docs/results.md, written by python -m tools results; clean: the folds whose test users were never validation users.", "clean_folds": rows.clean_folds(), "rows": facts}, indent=1) + "\n")
    page = ["# LOUO results on JIGSAWS Suturing", "",
            "Generated by `python -m tools results` from the fold records in `results/<row>/seed<s>/split_<k>.json`, as",
            "`results/summary.json` (one object per row) is. The search that chose the recipes, the studies and",
            f"the per-fold tables are in [the appendix]({appendix.name})."]
    page += summary(runs, recipe, f"in [the appendix]({appendix.name})")
    page += ["", "## Every row", "",
             f"Mean ± std over the folds a row has run, and the same means over its clean folds ({', '.join(map(str, rows.clean_folds()))}: test users",
             "never seen by a search; see the protocol). *records* says what of the row cannot be checked from its records.", ""]
    page += rows.table(facts, recipe)
    if runs:
        svg = out.parent / ROWS_SVG
        svg.parent.mkdir(parents=True, exist_ok=True)
        svg.write_text(rows_svg(runs))
        page += ["", f"![Mean accuracy against mean edit score of every row above, the paper's figures and the goal]({ROWS_SVG})",
                 "", "Every row above as a point (mean accuracy against mean edit over the folds it has run, the "
                 "lines ± one std over folds), squares for the paper's figures, and the goal of issue #14 "
                 f"(accuracy ≥ {GOAL[0]:.0f}, edit ≥ {GOAL[1]:.0f}) shaded; drawn by "
                 f"`python -m tools results` into `docs/{ROWS_SVG}`."]
    page += live_rows(runs, live_chosen, live_trained, live_ceiling(recipe), out.parent, live_ahead, live_earlier, live_picks, members)
    page += ["", PROTOCOL.format(clean=", ".join(map(str, rows.clean_folds())))]
    page += ["", "## How to reproduce each row", "",
             "`python -m tools recipe show NAME` prints a recipe's settings. A run skips folds already done; a fold cut",
             "off goes on from its checkpoint, saved every 5 epochs in `runs/checkpoints/`. Each record names its",
             "commit; `python -m tools rescore results/<row>/seed<s>/split_<k>.json` scores it again.", ""] + commands
    extra = [f"# Appendix to the LOUO results", "", f"The search, the studies and the per-fold tables behind [the results page]({out.name}),",
             "generated with it by `python -m tools results`.", ""] + lines
    fig_run = next((r for r in runs.get("mrgnet", []) if r["seed"] == 0 and r["split"] == 1), None)
    if (out.parent / FIGURE_PNG).exists() and fig_run and "Suturing_B001" in fig_run["trials"]:
        b001 = fig_run["trials"]["Suturing_B001"]
        extra += ["", FIGURE.format(png=FIGURE_PNG, acc=b001["accuracy"], edit=b001["edit"], fold_edit=fig_run["mean"]["edit"])]
    extra += recipe_figure(runs, out.parent, fig_run)
    extra += tuning_lines
    extra += live_lines
    extra += per_seed(runs)
    extra += paired(runs)
    extra += recipes(runs)
    extra += delay_cost(runs)
    extra += recognition_lag(experiment_record(results, "recognition_lag.json"))
    diag = experiment_record(results, "diagnosis.json")
    extra += diagnosis(diag, out.parent)
    conf = experiment_record(results, "confusion.json")
    extra += confusion(conf, out.parent)
    discussion = DISCUSSION.format(cause=CAUSE_PROBED if diag else CAUSE_UNPROBED, in_use=in_use(runs, recipe, set((conf or {}).get("rows", {}))), tuned_minutes=tuned_minutes(runs))
    extra += ["", discussion, "## Per fold"] + per_fold
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(page) + "\n")
    appendix.write_text("\n".join(extra) + "\n")
