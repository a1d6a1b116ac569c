"""The live models' part of docs/results.md and its appendix (issue #42): the live searches stage
by stage (validation users), and the LOUO rows of each live model at each latency budget, as a
table and a figure of accuracy and edit against delay with the offline rows as the ceiling."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .results_search import protocol_runs, stage_table, tuning_records
from .rows import clean_folds, fold_means, segment_means

LIVE_SVG = "img/live_delay.svg"
NAMES = {"pure_kin": "Pure-Kin (kinematics only)", "mrgnet": "MRG-Net (kinematics and video features)"}
SEARCH_OF = {"pure_kin": "live-kin", "mrgnet": "live-mrgnet"}

SEARCH_HEAD = """## Choosing the live models on validation users

The live models (issue #42) are causal with zero delay, and a latency budget is spent by the
delay filter on their probabilities (`tools/delay.py`, docs/weights.md `delays`): the label of a
sample is decided from the mean probabilities of a window before it to a look-ahead after it, and
changes only where the new class beats the kept one by a margin. Two searches, one per live model
(`live-kin`: Pure-Kin, what a robot's logger has; `live-mrgnet`: MRG-Net with video features),
were declared whole in `tools/search_live.py` before any of their runs, after the offline search and
without a look at any LOUO score of a live recipe: stage 1 trains, stages 2 to 5 choose a filter
for each budget ({budgets} s) from stage 1's winner's validation weights, with no training. Protocol of
the zero-delay search (outer folds {folds}, validation users {vals}, unseen features, the mean of
validation accuracy and edit, successive halving by {margin:g} points), seed 0. The LOUO rows run
only after every stage is decided. Reproduce: `python -m tools tune --search live-kin --stage N
--variant pure_kin` (and `live-mrgnet`, `--variant mrgnet`)."""

STAGE_1_TEXT = """Training: the offline recipe's components made causal (3.3 Hz sampling, the stretch
augmentation, rotation-matrix inputs, the unweighted loss and smoothing weight 0.5; labels held,
not nearest, which waits for the next sample) with the zero-delay search's kernel of 9 and with
17. Ensembles are not tried: the stream runs one model, and three would triple a push against
the 10 ms p99 budget. {incumbent}"""

FILTER_TEXT = """A budget of {budget:g} s: look-ahead {ahead} samples ({delay:g} s at {rate:.2f} Hz), every window in
{windows} s before the sample and every margin in {margins}; no training. Ties go to the earlier entrant."""


AHEAD_TEXT = """Declared after the first live search's LOUO rows had been seen (they missed issue #42's
goals at 1 s), which prompted it: its decisions are still made on validation users only, but it
came after test scores were seen. The first search spent the budget outside the model, on the
probabilities of a model that had seen nothing after the sample; this one tries a look-ahead
inside it (recipe field `future`, weights format 10 `model.future`; Bounded-Future MS-TCN++,
Goldbraikh et al. 2022): the model is trained to give at sample t the label of sample t - {future},
so it has seen {delay:g} s after each sample it labels. The goals' budget only, 1 s. The
incumbent is the first search's choice at 1 s; the candidates are the look-ahead model with its
own labels and with the first search's margins (no further look-ahead or window), those scored
from its weights. The first search's protocol; ties go to the incumbent. LOUO rows run only for
a winning candidate. Reproduce: `python -m tools tune --search {search} --variant {variant}`."""


THIRD_TEXT = """Declared after both earlier searches' results and the first one's LOUO rows had been
seen; prompted by a look at the first search's validation weights read at later outputs (the
zero-delay model's labels are most accurate 1 to 2 samples after their own, as a causal model
lags its input), so it came after test scores were seen. Stages 1 to 3, one per budget with a
look-ahead, start the filter's mean after the sample (a negative window, weights format 11): the
mean of samples j + a to j + look-ahead, a = {starts}, with every margin in {margins}; the
incumbent is the first search's choice at that budget; no training. Stages 4 to 7, Pure-Kin
only, set each budget's choice against the same filter on an ensemble of 3 (members of seeds 0,
1, 2, trained as the first search's stage-1 winner; the incumbent's criterion the mean of those
seeds). MRG-Net's ensemble is not tried: 3 of its members would push past the 10 ms p99 budget.
The first search's protocol; ties go to the incumbent. A budget's LOUO row runs where its
choice changed, after every stage is decided. Reproduce: `python -m tools tune --search
live-3-kin --stage N --variant pure_kin` (stages 4 to 7 with `--seeds 0,1,2`), and `live-3-mrgnet`
with `--variant mrgnet`."""


def third_search(recs: list[dict]) -> tuple[list[str], dict[str, dict[float, str]]]:
    """The appendix's section on the third live search (`live-3-*`, tools/search_live.py), and each
    live model's choice per budget there, where decided (an ensemble stage's over its filter
    stage's)."""
    from .recipe import entrants
    from .search_live import LIVE_3_STARTS, LIVE_BUDGETS, LIVE_MARGINS, SEARCHES
    lines = ["", "## A third live search: a mean that starts after the sample, and ensembles",
             "", THIRD_TEXT.format(starts=", ".join(map(str, LIVE_3_STARTS)), margins=", ".join(f"{m:g}" for m in LIVE_MARGINS))]
    chosen: dict[str, dict[float, str]] = {}
    for variant, search in (("pure_kin", "live-3-kin"), ("mrgnet", "live-3-mrgnet")):
        stages = SEARCHES[search]
        filters = [b for b in LIVE_BUDGETS if b > 0]
        for i, stage in enumerate(stages):
            ensemble = i >= len(filters)
            budget = LIVE_BUDGETS[i - len(filters)] if ensemble else filters[i]
            title = f"{NAMES[variant]}: budget {budget:g} s, " + ("an ensemble of 3" if ensemble else "a mean from after the sample")
            label = "the budget's choice so far" + (", seeds 0 to 2" if ensemble else ", the first search's")
            text = ("The same filter on the mean class probabilities of 3 members, against the mean of the single models' criteria over the members' seeds."
                    if ensemble else f"Look-ahead {stage.incumbent.lookahead} sample{'s' if stage.incumbent.lookahead > 1 else ''}; the candidates' names give the budget (`d`), the start after the sample (`a`) and the margin (`m`).")
            table, winner = stage_table(title, stage, protocol_runs(recs, entrants(stage), stage), text, {stage.incumbent.name: label})
            lines += table
            if winner is not None:
                chosen.setdefault(variant, {})[budget] = winner
    return lines, chosen


FOURTH_TEXT = """Declared after the third search's LOUO rows had been seen (Pure-Kin's ensemble of 3
missed 80 accuracy at 1 s by 0.72; MRG-Net missed 82 / 82), so it came after test scores were
seen. It was prompted by the engine's change that steps an ensemble's members together, one
dispatch per step for all: the third search left MRG-Net's ensemble out only for its push's
p99. `live-4-mrgnet`, one stage per budget: the budget's choice against the same filter on an
ensemble of 3 (members of seeds 0, 1, 2; the incumbent's criterion the mean of those seeds).
`live-4-kin`, one stage per budget: the third search's ensemble of 3 against the same filter on
an ensemble of 5 (members of seeds 0 to 4). The first search's protocol; one candidate a stage,
which wins only with a higher criterion. One file holds one ensemble, so a model's member count
is the one that wins more of its four budgets (a tie keeps the incumbent's), each budget with its filter;
a count is shipped only if its push meets the 10 ms p99 budget. LOUO rows run for a model whose
count changed, after every stage is decided. Reproduce: `python -m tools tune --search
live-4-mrgnet --stage N --variant mrgnet --seeds 0,1,2`, `python -m tools tune --search live-4-kin
--stage N --variant pure_kin --seeds 0,1,2,3,4`."""


def fourth_search(recs: list[dict]) -> tuple[list[str], dict[str, dict[float, str]]]:
    """The appendix's section on the fourth live search (`live-4-*`, tools/search_live.py), and each
    live model's choice per budget once all four of its stages are decided: the member count
    that won more budgets (a tie keeps the incumbent's), each budget with its own filter."""
    from .recipe import entrants
    from .search_live import LIVE_BUDGETS, SEARCHES
    lines = ["", "## A fourth live search: ensembles once members step together", "", FOURTH_TEXT]
    chosen: dict[str, dict[float, str]] = {}
    for variant, search in (("mrgnet", "live-4-mrgnet"), ("pure_kin", "live-4-kin")):
        stages, wins = SEARCHES[search], []
        for stage, budget in zip(stages, LIVE_BUDGETS):
            cand = stage.candidates[0]
            title = f"{NAMES[variant]}: budget {budget:g} s, an ensemble of {cand.members}"
            text = (f"The same filter on the mean class probabilities of {cand.members} members, against the budget's choice"
                    + (" (the mean of its criteria over the members' seeds)." if stage.incumbent.members == 1 else f" ({stage.incumbent.members} members, seeds 0 to {stage.incumbent.members - 1})."))
            table, winner = stage_table(title, stage, protocol_runs(recs, entrants(stage), stage), text, {stage.incumbent.name: "the budget's choice so far"})
            lines += table
            if winner is not None:
                wins.append((budget, stage, winner == cand.name))
        if len(wins) == len(stages):
            won = sum(w for _, _, w in wins)
            more = 2 * won > len(wins)
            count = stages[0].candidates[0].members if more else stages[0].incumbent.members
            chosen[variant] = {b: (st.candidates[0] if more else st.incumbent).name for b, st, _ in wins}
            lines += ["", f"{NAMES[variant]}: the ensemble won {won} of {len(wins)} budgets, so the choice at every budget has {count} member{'s' if count > 1 else ''}."]
    return lines, chosen


FIFTH_TEXT = """Declared after the fourth search's LOUO rows had been seen (Pure-Kin's ensemble of 3 misses
80 accuracy at 1 s by 0.72), so it came after test scores were seen. The idea: distillation from
an offline teacher, which sees the samples after each one that the causal student cannot
(recipe field `distill_weight`, `tools/distill.py`: the loss is half the labels' cross entropy
and half T^2 times the KL divergence from the teacher's probabilities at T = 2, at every
training sample). The teacher is the offline search's single model (`{teacher}`), seed 0,
trained on the student's own training trials: Pure-Kin's own (`kd_kin`) or MRG-Net's
(`kd_mrgnet`, kinematics and video features; the student never sees video). `live-5-kin`, one
stage per budget: the fourth search's choice against the same filter on an ensemble of 3
distilled members (seeds 0 to 2), one per teacher. The first search's protocol; a candidate wins
only with a higher criterion. One file holds one ensemble, so the shipped training is the one
whose entrants win more of the four budgets (ties to the incumbent's, then the earlier
teacher's). MRG-Net's live model is not tried: it is 5.2 points short at 1 s, more than
distillation is expected to give. LOUO rows run for a changed training after every stage is
decided. Reproduce: `python -m tools tune --search live-5-kin --stage N --variant pure_kin
--seeds 0`."""


def fifth_search(recs: list[dict]) -> tuple[list[str], dict[str, dict[float, str]], bool]:
    """The appendix's section on the fifth live search (`live-5-kin`, tools/search_live.py),
    Pure-Kin's choice per budget where it changed, once all four of its stages are decided (the
    training whose entrants won more budgets, ties to the incumbent's, then the earlier
    teacher's, each budget with its own filter), and whether they are."""
    from .recipe import entrants
    from .search_live import LIVE_5_TEACHER, LIVE_5_TRAIN, LIVE_BUDGETS, SEARCHES
    lines = ["", "## A fifth live search: a causal student of an offline teacher", "", FIFTH_TEXT.format(teacher=LIVE_5_TEACHER.name)]
    stages, winners = SEARCHES["live-5-kin"], []
    for stage, budget in zip(stages, LIVE_BUDGETS):
        text = f"The budget's filter on an ensemble of {stage.candidates[0].members} distilled members, one candidate per teacher."
        table, winner = stage_table(f"{NAMES['pure_kin']}: budget {budget:g} s, distilled", stage, protocol_runs(recs, entrants(stage), stage), text,
                                    {stage.incumbent.name: "the budget's choice so far"})
        lines += table
        if winner is not None:
            winners.append((budget, stage, winner))
    if len(winners) < len(stages):
        return lines, {}, False
    # Entrant i of every stage trains as training i: the incumbent's, then each teacher's.
    wins = [sum(w == entrants(st)[i].name for _, st, w in winners) for i in range(len(LIVE_5_TRAIN) + 1)]
    best = max(range(len(wins)), key=lambda i: (wins[i], -i))
    pick = {b: entrants(st)[best].name for b, st, _ in winners}
    said = "the incumbent's training stays" if best == 0 else f"the training of `{LIVE_5_TRAIN[best - 1].name}` is chosen"
    lines += ["", f"{NAMES['pure_kin']}: the entrants won {', '.join(f'{n} of {len(winners)}' for n in wins)} budgets (the incumbent's training, then each teacher's), so {said}."]
    return lines, ({"pure_kin": pick} if best else {}), True


def ahead_search(recs: list[dict]) -> tuple[list[str], dict[str, str]]:
    """The appendix's section on the second live search (`live-ahead-*`, tools/search_live.py), and
    each live model's winner there, once decided."""
    from .delay import delay_seconds
    from .recipe import entrants
    from .search_live import AHEAD_TRAIN, SEARCHES
    lines, winners = ["", "## A second live search: a look-ahead inside the model"], {}
    for variant, search in (("pure_kin", "live-ahead-kin"), ("mrgnet", "live-ahead-mrgnet")):
        (stage,) = SEARCHES[search]
        text = AHEAD_TEXT.format(future=AHEAD_TRAIN.future, delay=delay_seconds(AHEAD_TRAIN.future, AHEAD_TRAIN.sample_stride), search=search, variant=variant)
        table, winner = stage_table(f"{NAMES[variant]}: the look-ahead at 1 s", stage, protocol_runs(recs, entrants(stage), stage), text,
                                    {stage.incumbent.name: "the incumbent, the first live search's choice at 1 s"})
        lines += table
        if winner is not None:
            winners[variant] = winner
        if winner == stage.incumbent.name:
            lines += ["", f"The incumbent stays: no LOUO row of a look-ahead model for {NAMES[variant]}."]
    return lines, winners


Earlier = dict[str, dict[float, list[tuple[str, str]]]]


def live_search(results: Path) -> tuple[list[str], dict[str, dict[float, str]], dict[str, str], dict[str, str], Earlier, dict[str, dict[str, dict[float, str]]]]:
    """The appendix's section, each live model's chosen filter recipe per budget (where
    decided: the latest search's choice), each one's stage-1 winner, each one's winner of the
    second search, the earlier choices that a later search replaced at each budget (newest
    first, each with the search that made it), and the third, fourth and fifth searches' picks."""
    from .recipe import HALVING_MARGIN, TUNE_FOLDS, entrants, validation_user
    from .recipe_index import trained_as
    from .search_live import LIVE_BUDGETS, LIVE_MARGINS, LIVE_WINDOWS_S, SEARCHES
    from .delay import delay_seconds, lookahead_within
    recs = tuning_records(results, "unseen", zero_delay=True)
    lines = ["", SEARCH_HEAD.format(budgets=", ".join(f"{b:g}" for b in LIVE_BUDGETS), folds=", ".join(map(str, TUNE_FOLDS)),
                                    vals=", ".join(validation_user(k) for k in TUNE_FOLDS), margin=HALVING_MARGIN)]
    chosen, trained = {}, {}
    for variant, search in SEARCH_OF.items():
        stages = SEARCHES[search]
        first = stages[0]
        incumbent = (f"The incumbent is the zero-delay default's recipe, `{first.incumbent.name}` (10 Hz, kernel 9), whose validation runs exist."
                     if first.incumbent else "No incumbent: Pure-Kin has no zero-delay validation runs, and at 10 Hz they cost 3 times a candidate's.")
        labels = {first.incumbent.name: "the incumbent, the zero-delay default's recipe"} if first.incumbent else {}
        table, winner = stage_table(f"{NAMES[variant]}: stage 1", first, protocol_runs(recs, entrants(first), first), STAGE_1_TEXT.format(incumbent=incumbent), labels)
        lines += table
        if winner is None:
            continue
        trained[variant] = winner
        chosen[variant] = {}
        for stage, budget in zip(stages[1:], LIVE_BUDGETS):
            model = trained_as(stage.incumbent)
            ahead = lookahead_within(budget, model.sample_stride)
            text = FILTER_TEXT.format(budget=budget, ahead=ahead, delay=delay_seconds(ahead, model.sample_stride), rate=10 / model.sample_stride,
                                      windows=", ".join(f"{w:g}" for w in LIVE_WINDOWS_S), margins=", ".join(f"{m:g}" for m in LIVE_MARGINS))
            table, best = stage_table(f"{NAMES[variant]}: budget {budget:g} s", stage, protocol_runs(recs, entrants(stage), stage), text,
                                      {stage.incumbent.name: "no window, no margin: the look-ahead's mean alone" if ahead else "the model's own labels"})
            lines += table
            if best is not None:
                chosen[variant][budget] = best
        if len(stages) == 1:
            lines += ["", f"{NAMES[variant]}'s filter stages are declared once stage 1 has its winner (tools/search_live.py, `live_filter_stage`)."]
    ahead_lines, ahead = ahead_search(recs)
    third_lines, third = third_search(recs)
    fourth_lines, fourth = fourth_search(recs)
    fifth_lines, fifth, fifth_decided = fifth_search(recs)
    # The latest decision at each budget stands (the second search changed none); `earlier`
    # keeps the choices a later search replaced, newest first.
    earlier: Earlier = {}
    made_by = {v: {b: "first search" for b in picks} for v, picks in chosen.items()}
    for search, picks_of in (("third search", third), ("fourth search", fourth), ("fifth search", fifth)):
        for variant, picks in picks_of.items():
            mine, by = chosen.setdefault(variant, {}), made_by.setdefault(variant, {})
            for b, n in picks.items():
                if b in mine and mine[b] != n:
                    earlier.setdefault(variant, {}).setdefault(b, []).insert(0, (by[b], mine[b]))
                mine[b], by[b] = n, search
    return lines + ahead_lines + third_lines + fourth_lines + fifth_lines, chosen, trained, ahead, earlier, {"third": third, "fourth": fourth, "fifth": fifth} | ({"fifth_stayed": {"pure_kin": {}}} if fifth_decided and not fifth else {})


def complete(recs: list[dict]) -> bool:
    """Whether a live row has run as declared: 3 seeds, each on all 8 folds."""
    seeds: dict[int, set[int]] = {}
    for r in recs:
        seeds.setdefault(r["seed"], set()).add(r["split"])
    return len(seeds) >= 3 and all(len(f) == 8 for f in seeds.values())


# The shipped live files: the rows quoted for a model are those of its file's member count.
LIVE_FILES = {"pure_kin": "pure_kin_suturing_live.safetensors", "mrgnet": "mrgnet_suturing_causal_features.safetensors"}


def shipped_members(weights: Path) -> dict[str, int]:
    """The members of each shipped live file in `weights` (those present)."""
    from . import export

    return {v: int(export.read_config(weights / f).get("members", 1)) for v, f in LIVE_FILES.items() if (weights / f).exists()}


def shipped(runs: dict[str, list[dict]], chosen: dict[str, dict[float, str]], earlier: Earlier, members: dict[str, int] | None = None) -> dict[str, dict[float, str]]:
    """Each live model's row per budget that the README and the goal quote: the latest choice
    once its LOUO row is complete, until then the newest earlier choice whose row is (the
    shipped file changes only once its row exists); with `members`, the shipped files' member
    counts, only choices of the model's count (a choice its file did not take, for its push's
    time, is not what it ships), or every choice where none has that count."""
    from .recipe_index import get

    out: dict[str, dict[float, str]] = {}
    for variant, budgets in chosen.items():
        count = (members or {}).get(variant)
        for b, n in budgets.items():
            names = [n] + [e for _, e in earlier.get(variant, {}).get(b, [])]
            names = [m for m in names if count is None or get(m).members == count] or names
            done = [m for m in names if complete(runs.get(f"{variant}_zero_delay@{m}", []))]
            out.setdefault(variant, {})[b] = done[0] if done else names[0]
    return out


def chosen_delays(results: Path, variant: str, recipe) -> tuple[tuple[tuple[int, int, float], ...], int]:
    """The delay filters the live searches chose for `variant`, one per budget, for a shipped
    file, and how many members the choices average (one file holds one ensemble, so every
    budget's choice must have the same): `recipe` must be the training every budget's choice
    trains as (the first search's stage-1 winner, or a later search's, such as a distilled
    one), and every budget decided."""
    from .recipe_index import get, trained_as
    from .search_live import LIVE_BUDGETS

    _, chosen, trained, _, _, _ = live_search(results)
    if variant not in trained:
        raise ValueError(f"recipe {recipe.name}: the live search's stage 1 chose nothing yet for {variant}")
    picks = chosen.get(variant, {})
    if set(picks) != set(LIVE_BUDGETS):
        raise ValueError(f"the live search has decided the filters of budgets {sorted(picks)} of {list(LIVE_BUDGETS)} for {variant}")
    trainings = sorted({trained_as(get(picks[b])).name for b in LIVE_BUDGETS})
    if trainings != [recipe.name]:
        raise ValueError(f"recipe {recipe.name}: the live searches' choices for {variant} train as {', '.join(trainings)}")
    members = {get(picks[b]).members for b in LIVE_BUDGETS}
    if len(members) > 1:
        raise ValueError(f"the budgets' choices for {variant} average different numbers of members ({sorted(members)}): one file holds one ensemble")
    return tuple(get(picks[b]).delay for b in LIVE_BUDGETS), members.pop()


ROWS_HEAD = """## Live recognition: what a latency budget buys

Each live model streams (`mrgnet stream`) with a latency budget (`--delay SECONDS`): a label is
final at most that long after its sample. Rows: the LOUO runs of the live search's choice (stage
1's winner, seeds 0 to 2 on every fold; "no filter": its own labels), each budget's latest
chosen delay filter scored from the same weights (no training; an ensemble's row, 3 ensemble
seeds of its own members; the earlier choices that a later search replaced follow, marked with
the search that made them), over all 8 folds and over the clean folds
({clean}) side by side. Segments per trial are predicted / true. The offline rows are the ceiling:
what the whole trial gives."""


def live_rows(runs: dict[str, list[dict]], chosen: dict[str, dict[float, str]], trained: dict[str, str], ceiling: dict[str, str], docs: Path, ahead: dict[str, str] | None = None,
              earlier: Earlier | None = None, picks: dict[str, dict[str, dict[float, str]]] | None = None, members: dict[str, int] | None = None) -> list[str]:
    """The page's section: the table and the figure (written into `docs`), once any row has run;
    `ahead`, each live model's winner of the second search, `earlier`, the choices later searches
    replaced (`live_search`): their rows follow the choice that replaced them, marked with the
    search that made them; `picks`, the third to fifth searches' choices. The figure and the
    goal take each budget's `shipped` row (`members`: the shipped files' member counts)."""
    from .delay import delay_seconds
    from .recipe_index import get

    clean = clean_folds()
    table, points = [], {}
    quoted = shipped(runs, chosen, earlier or {}, members)
    for variant, budgets in chosen.items():
        # The model's own labels first: what the filters are measured against.
        own = [(None, trained[variant], "")] if variant in trained else []
        before = (earlier or {}).get(variant, {})
        listed = [x for b, n in sorted(budgets.items()) for x in [(b, n, "")] + [(b, e, by) for by, e in before.get(b, [])]]
        for budget, name, by in own + listed:
            row = f"{variant}_zero_delay@{name}"
            recs = runs.get(row)
            shown = "no filter" if budget is None else f"{budget:g} s" + (f" ({by})" if by else "")
            if not recs:
                table.append(f"| {NAMES[variant]} | {shown} | `{name}` | not run yet | | | |")
                continue
            r = get(name)
            delay = delay_seconds(r.lookahead, r.sample_stride)
            folds = sorted({x["split"] for x in recs})
            means = {k: fold_means(recs, k) for k in ("accuracy", "edit", "f1_50")}
            every = {k: float(np.mean(list(v.values()))) for k, v in means.items()}
            on_clean = {k: float(np.mean([v[f] for f in clean if f in v])) if any(f in v for f in clean) else float("nan") for k, v in means.items()}
            seg = segment_means(recs)
            seeds = len({x["seed"] for x in recs})
            table.append(f"| {NAMES[variant]} | {shown} | `{name}` ({delay:g} s) | {len(folds)} of 8, {seeds} seed{'s' if seeds > 1 else ''} | "
                         f"{every['accuracy']:.1f} / {every['edit']:.1f} / {every['f1_50']:.1f} | {on_clean['accuracy']:.1f} / {on_clean['edit']:.1f} / {on_clean['f1_50']:.1f} | "
                         + (f"{seg[0]:.1f} / {seg[1]:.1f}" if seg else "—") + " |")
            if budget is not None and quoted[variant][budget] == name:
                points.setdefault(variant, []).append((delay, every["accuracy"], every["edit"], len(folds)))
    if not table:
        return []
    lines = ["", ROWS_HEAD.format(clean=", ".join(map(str, clean))), "",
             "| live model | budget | filter chosen (its delay) | folds, seeds | all 8 folds: accuracy / edit / F1@50 | clean folds: accuracy / edit / F1@50 | segments per trial |",
             "|---|---:|---|---|---|---|---|"] + table
    lines += against_goal(runs, quoted, ahead or {}, picks or {}, chosen)
    if points:
        roof = {v: (float(np.mean(list(fold_means(runs[c], "accuracy").values()))), float(np.mean(list(fold_means(runs[c], "edit").values()))), c)
                for v, c in ceiling.items() if c in runs}
        svg = docs / LIVE_SVG
        svg.parent.mkdir(parents=True, exist_ok=True)
        svg.write_text(delay_svg(points, roof))
        lines += ["", f"![Accuracy and edit score against the delay of each live model, the offline rows as the ceiling]({LIVE_SVG})", "",
                  "Accuracy (solid) and edit (dashed) over all 8 folds against the delay each budget's filter has, "
                  "for each live model, with its offline row as a dotted ceiling; drawn by `python -m tools results` "
                  f"into `docs/{LIVE_SVG}`."]
    return lines


COLOURS = {"pure_kin": "#d62728", "mrgnet": "#1f77b4"}
# Issue #42's goal at a delay of at most 1 s (accuracy, edit), and at 0 s the most segments per
# trial.
GOALS = {"pure_kin": (80.0, 80.0), "mrgnet": (82.0, 82.0)}
GOAL_DELAY_S, GOAL_SEGMENTS = 1.0, 25.0


def against_goal(runs: dict[str, list[dict]], chosen: dict[str, dict[float, str]], ahead: dict[str, str], picks: dict[str, dict[str, dict[float, str]]] | None = None,
                 latest: dict[str, dict[float, str]] | None = None) -> list[str]:
    """One sentence per live model: its best row within the goal's delay against the goal,
    unrounded, and its segments per trial at 0 s (`chosen`: the rows quoted, `shipped`), and
    where a budget's latest choice (`latest`) has a complete row its shipped file does not take,
    that row; then what the second to fifth searches chose."""
    out = []
    for variant, budgets in chosen.items():
        within = [(b, n) for b, n in budgets.items() if b <= GOAL_DELAY_S and f"{variant}_zero_delay@{n}" in runs]
        if not within:
            continue
        def means(n):
            recs = runs[f"{variant}_zero_delay@{n}"]
            return tuple(float(np.mean(list(fold_means(recs, k).values()))) for k in ("accuracy", "edit"))
        b, n = max(within, key=lambda x: sum(means(x[1])))
        acc, edit = means(n)
        ga, ge = GOALS[variant]
        verdict = "meets it" if acc >= ga and edit >= ge else f"misses it by {max(0.0, ga - acc):.2f} / {max(0.0, ge - edit):.2f}"
        line = f"- {NAMES[variant]}: within {GOAL_DELAY_S:g} s the best row ({b:g} s) reaches {acc:.2f} / {edit:.2f} against the goal of {ga:g} / {ge:g}: it {verdict}."
        zero = budgets.get(0.0)
        seg = segment_means(runs.get(f"{variant}_zero_delay@{zero}", [])) if zero else None
        if seg:
            line += f" At 0 s it gives {seg[0]:.1f} segments per trial (true {seg[1]:.1f}; the goal: at most {GOAL_SEGMENTS:g}): {'met' if seg[0] <= GOAL_SEGMENTS else 'missed'}."
        held = [(b, m) for b, m in (latest or {}).get(variant, {}).items() if b <= GOAL_DELAY_S and m != budgets.get(b) and complete(runs.get(f"{variant}_zero_delay@{m}", []))]
        if held:
            b, m = max(held, key=lambda x: sum(means(x[1])))
            from .recipe_index import get

            shipped_as = get(budgets[b]).members
            line += (f" The latest choice within {GOAL_DELAY_S:g} s, `{m}` ({b:g} s), reaches {means(m)[0]:.2f} / {means(m)[1]:.2f} over its complete row, "
                     f"but the shipped file is not that model ({shipped_as} member{'s' if shipped_as > 1 else ''} against its {get(m).members}; weights/README.md says why): "
                     "the figures above are the shipped file's.")
        out.append(line)
    if out and ahead:
        from .search_live import AHEAD_CANDIDATES

        looked = {r.name for r in AHEAD_CANDIDATES}
        said = "; ".join(f"for {NAMES[v]}, " + (f"its `{w}` won" if w in looked else "the first search's filter stayed") for v, w in ahead.items())
        out.append("- A second search, declared after these rows were seen, tried a look-ahead inside the model at 1 s "
                   f"(\"A second live search\", in [the appendix](results-appendix.md)). On validation users: {said}.")
    said = lambda found: "; ".join(f"for {NAMES[v]}, " + ", ".join(f"`{n}` at {b:g} s" for b, n in sorted(r.items())) for v, r in found.items())  # noqa: E731
    if out and (picks or {}).get("third"):
        out.append("- A third search, declared after the first search's rows were seen, started the filter's mean after the sample and tried an ensemble "
                   f"(\"A third live search\", in [the appendix](results-appendix.md)). On validation users it chose {said(picks['third'])}.")
    if out and (picks or {}).get("fourth"):
        out.append("- A fourth search, declared after the third search's rows were seen, tried ensembles once an ensemble's members step together "
                   f"(\"A fourth live search\", in [the appendix](results-appendix.md)). On validation users it chose {said(picks['fourth'])}; "
                   "a row marked with a search is the choice a later one replaced, and the sentences above quote each budget's newest row that has run all 8 folds with 3 seeds "
                   "and has the shipped file's members.")
    if out and (picks or {}).get("fifth"):
        out.append("- A fifth search, declared after the fourth search's rows were seen, distilled an offline teacher into the causal Pure-Kin "
                   f"(\"A fifth live search\", in [the appendix](results-appendix.md)). On validation users it chose {said(picks['fifth'])}.")
    elif out and "fifth_stayed" in (picks or {}):
        out.append("- A fifth search, declared after the fourth search's rows were seen, distilled an offline teacher into the causal Pure-Kin "
                   "(\"A fifth live search\", in [the appendix](results-appendix.md)). On validation users the incumbent's training stayed at every budget.")
    return (["", "Against issue #42's goal (all 8 folds, accuracy / edit):", ""] + out) if out else []


def delay_svg(points: dict[str, list[tuple[float, float, float, int]]], roof: dict[str, tuple[float, float, str]]) -> str:
    """Accuracy and edit against delay, one colour per live model, its offline row dotted."""
    ys = [y for ps in points.values() for p in ps for y in p[1:3]] + [y for r in roof.values() for y in r[:2]]
    x1 = max(2.0, max(p[0] for ps in points.values() for p in ps))
    y0, y1 = 5 * np.floor(min(ys) / 5 - 0.5), min(100.0, 5 * np.ceil(max(ys) / 5 + 0.5))
    w, h, left, top, pw, ph = 1180, 420, 60, 20, 520, 340
    X = lambda v: left + v / x1 * pw  # noqa: E731
    Y = lambda v: top + ph - (v - y0) / (y1 - y0) * ph  # noqa: E731
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>']
    for v in np.arange(0, x1 + 1e-9, 0.5):
        out.append(f'<line x1="{X(v):.1f}" y1="{top}" x2="{X(v):.1f}" y2="{top + ph}" stroke="#ddd"/>')
        out.append(f'<text x="{X(v):.1f}" y="{top + ph + 16}" text-anchor="middle">{v:g}</text>')
    for v in np.arange(y0, y1 + 0.1, 5):
        out.append(f'<line x1="{left}" y1="{Y(v):.1f}" x2="{left + pw}" y2="{Y(v):.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{left - 6}" y="{Y(v) + 4:.1f}" text-anchor="end">{v:.0f}</text>')
    out.append(f'<text x="{left + pw / 2}" y="{top + ph + 36}" text-anchor="middle">delay: how long after its sample a label is final (s)</text>')
    out.append(f'<text transform="translate(16 {top + ph / 2}) rotate(-90)" text-anchor="middle">mean over the 8 folds</text>')
    lx, ly = left + pw + 24, top + 10
    for variant, ps in points.items():
        c = COLOURS.get(variant, "#444")
        ps = sorted(ps)
        for k, dash in ((1, ""), (2, ' stroke-dasharray="6 4"')):
            path = " ".join(f"{X(p[0]):.1f},{Y(p[k]):.1f}" for p in ps)
            out.append(f'<polyline points="{path}" fill="none" stroke="{c}" stroke-width="2"{dash}/>')
            out += [f'<circle cx="{X(p[0]):.1f}" cy="{Y(p[k]):.1f}" r="3.5" fill="{c}"/>' for p in ps]
        if variant in roof:
            acc, edit, _ = roof[variant]
            for v in (acc, edit):
                out.append(f'<line x1="{left}" y1="{Y(v):.1f}" x2="{left + pw}" y2="{Y(v):.1f}" stroke="{c}" stroke-dasharray="1 3" stroke-width="2"/>')
        out.append(f'<text x="{lx}" y="{ly}" fill="{c}" font-weight="bold">{NAMES[variant]}</text>')
        out.append(f'<text x="{lx}" y="{ly + 16}">accuracy — edit - - (folds: {", ".join(str(p[3]) for p in ps)})</text>')
        if variant in roof:
            out.append(f'<text x="{lx}" y="{ly + 32}">offline ceiling ···: {roof[variant][0]:.1f} / {roof[variant][1]:.1f}</text>')
            out.append(f'<text x="{lx}" y="{ly + 48}" font-size="10">{roof[variant][2]}</text>')
        ly += 80
    out.append("</svg>")
    return "\n".join(out) + "\n"
