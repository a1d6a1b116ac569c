"""docs/results.md, its appendix and results/summary.json from the per-fold JSON files under results/:
the summary table, the figures, the protocol and the README's block here; the appendix's studies
in results_studies.py, its recipe searches in results_search.py and live_results.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import rows
from .rows import ABLATIONS, ORDER, PAPER, TEST_USER, base_variant, by_seed, compare, fmt, fold_means, folds_ahead, order_key, seed_means
from .metrics import METRICS, METRICS_VERSION
from .live_results import live_rows, live_search, shipped, shipped_members
from .results_search import LOUO_PROMPTED, tuning, validation_test_folds
from .results_studies import confusion, delay_cost, diagnosis, paired, per_seed, recipes, recognition_lag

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


def load(results: Path) -> dict[str, list[dict]]:
    """Fold records per row directory (e.g. `mrgnet`, `mrgnet_causal`, `mrgnet@smooth_cosine`),
    by seed and split; `tuning/` and `tuning-unseen/` hold validation runs, not rows."""
    out = {}
    root = Path(results)
    from .fold_runs import TUNING_DIRS

    for vdir in sorted(p for p in root.iterdir() if p.is_dir() and p.name not in TUNING_DIRS) if root.is_dir() else []:
        recs = [json.loads(f.read_text()) for f in sorted(vdir.glob("seed*/split_*.json"))]
        if recs:
            out[vdir.name] = sorted(recs, key=lambda r: (r["seed"], r["split"]))
    return out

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
    from .recipe import TUNE_FOLDS, validation_user
    from .search_offline import STAGES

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
                "predictions: they cannot be scored again by the standard rule until they are renewed or, where the code that trained "
                "them no longer reproduces them, trained again in their place (`--renew`, `--replace`; docs/results.md)."]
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
`python -m tools train ... --renew` makes them again where their weights reproduce them. Some
were trained by code whose numerics have changed since (the paper recipe's rows of 2026-12-13
and 14: trained again, folds 1 and 2 of seeds 0 and 1 gave other scores); `--renew --replace`
trains those again and writes the new record in place of the old, whose scores it keeps under
`replaced`, and the *records* column counts them. Training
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
    extra = ["# Appendix to the LOUO results", "", f"The search, the studies and the per-fold tables behind [the results page]({out.name}),",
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
