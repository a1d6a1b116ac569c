"""python -m tools {train, tune, evaluate, rescore, recipe, parity, bench, golden, results, diagnose, count-segments, pose-offsets}."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import jigsaws
from .recipe import TUNE_FOLDS
from .recipe_index import RECIPES
from .search_live import SEARCHES


def parse_splits(s: str) -> list[int]:
    out = []
    for part in s.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += range(int(a), int(b) + 1)
        else:
            out.append(int(part))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools", description="MRG-Net training tool (PyTorch reference for the mrgnet engine)")
    p.add_argument("--data", type=Path, default=jigsaws.DEFAULT_ROOT, help="JIGSAWS root (default: ../shared/jigsaws)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    sub = p.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="LOUO training; one results JSON per finished fold")
    t.add_argument("--variant", default="mrgnet")
    t.add_argument("--splits", default="1-8", help="e.g. 1-8 or 1,3")
    t.add_argument("--seeds", default="0", help="e.g. 0-2")
    t.add_argument("--recipe", default="paper", choices=list(RECIPES), help="training recipe (tools/recipe.py; default: the paper's)")
    t.add_argument("--causal", action="store_true")
    t.add_argument("--zero-delay", action="store_true", help="causal with zero decision delay (implies --causal; what `mrgnet stream` runs)")
    t.add_argument("--results", type=Path, default=Path("results"))
    t.add_argument("--runs", type=Path, default=Path("runs"), help="where fold weights go (not committed)")
    t.add_argument("--all-trials", type=Path, metavar="OUT", help="instead of LOUO: train on every trial and write the default weights to OUT")
    t.add_argument("--live-delays", action="store_true", help="with --all-trials and --zero-delay: write the delay filters the live searches chose for the variant, one per latency budget, into an ensemble where the choices average one (docs/results-appendix.md)")
    t.add_argument("--threads", type=int, default=1, help="torch's thread count (default 1: every record so far; another count gives other numbers)")
    t.add_argument("--allow-dirty", action="store_true", help="write records from a tree whose tracked code has uncommitted changes (the page marks their rows)")
    t.add_argument("--renew", action="store_true", help="make records that keep no predictions again: score the fold's weights (trained again where runs/ lost them) and replace the record if they reproduce its accuracy, edit and segment counts")
    t.add_argument("--replace", action="store_true", help="with --renew: where the fold, trained again, does not reproduce the record (written by code whose numerics have changed since), write the new record in its place, the old one's provenance and scores kept under `replaced`")

    u = sub.add_parser("tune", help="compare recipes on validation users (never the test user); one JSON per run")
    u.add_argument("--variant", default="mrgnet")
    u.add_argument("--search", default="offline", choices=list(SEARCHES), help="the offline model's search, the zero-delay model's, or a live model's (live-kin, live-mrgnet: docs/results-appendix.md)")
    u.add_argument("--stage", type=int, help="the stage of the search whose protocol and entrants to run (default: its last)")
    u.add_argument("--recipes", default="all", help="comma-separated names, or all (the stage's entrants)")
    u.add_argument("--splits", default=",".join(map(str, TUNE_FOLDS)), help="outer folds (default: the protocol's)")
    u.add_argument("--seeds", default="0")
    u.add_argument("--results", type=Path, default=Path("results"))
    u.add_argument("--runs", type=Path, default=Path("runs"), help="where checkpoints go (not committed)")
    u.add_argument("--threads", type=int, default=1, help="torch's thread count (default 1)")
    u.add_argument("--allow-dirty", action="store_true", help="write records from a tree whose tracked code has uncommitted changes (the page marks them)")

    s = sub.add_parser("rescore", help="score records again from the predictions they keep and the data's transcriptions")
    s.add_argument("records", type=Path, nargs="+", help="record files (results/<row>/seed<s>/split_<k>.json)")

    rc = sub.add_parser("recipe", help="a recipe's settings")
    rc_sub = rc.add_subparsers(dest="recipe_cmd", required=True)
    rs = rc_sub.add_parser("show", help="print a recipe's resolved settings, and the recipe its weights train as")
    rs.add_argument("name", choices=list(RECIPES), metavar="NAME")

    e = sub.add_parser("evaluate", help="metrics of a weights file on a fold's test trials")
    e.add_argument("weights", type=Path)
    e.add_argument("--split", type=int, required=True)

    q = sub.add_parser("parity", help="compare the engine's predictions with PyTorch's on real trials")
    q.add_argument("weights", type=Path)
    q.add_argument("--split", type=int, required=True)
    q.add_argument("--engine", type=Path, default=Path("target/release/mrgnet"))

    b = sub.add_parser("bench", help="engine vs PyTorch vs ONNX Runtime, alternating, one run")
    b.add_argument("--weights", type=Path, default=Path("weights/mrgnet_suturing_features.safetensors"))
    b.add_argument("--engine", type=Path, default=Path("target/release/mrgnet"))
    b.add_argument("--rounds", type=int, default=5)
    b.add_argument("--trial", default="Suturing_B001")
    b.add_argument("--json", type=Path, default=Path("results/bench/latest.json"))
    b.add_argument("--stream", action="store_true", help="instead: per-sample latency of streaming the trial (engine and PyTorch stepping)")
    b.add_argument("--stream-weights", type=Path, help="a zero-delay causal model (default: a full-size one with random weights)")
    b.add_argument("--shipped", nargs="*", type=Path, metavar="WEIGHTS", help="instead: the whole-trial table of shipped weights files as a user runs them (default: the offline and the live default), the engine with each kernel family")
    b.add_argument("--live", nargs="*", type=Path, metavar="WEIGHTS", help="instead: each live model's push latency at every delay it offers (mrgnet bench stream), lavapipe's compute inline and on its worker pool, alternating (default: the two shipped live models)")
    b.add_argument("--before", type=Path, metavar="ENGINE", help="with --live: alternate this build of the engine (another commit's) with --engine, both inline, in place of the two settings")

    g = sub.add_parser("golden", help="write golden test vectors for the engine under tests/fixtures")
    g.add_argument("--out", type=Path, default=Path("tests/fixtures"))
    g.add_argument("--only", help="comma-separated case names (default: all)")

    r = sub.add_parser("results", help="rebuild docs/results.md, docs/results-appendix.md and results/summary.json from results/")
    r.add_argument("--results", type=Path, default=Path("results"))
    r.add_argument("--out", type=Path, default=Path("docs/results.md"))
    r.add_argument("--readme", type=Path, default=Path("README.md"), help="whose generated block gets the headline rows and the summary")

    d = sub.add_parser("diagnose", help="probe the LOUO fold weights in runs/ for what causes spurious segments")
    d.add_argument("--runs", type=Path, default=Path("runs"))
    d.add_argument("--json", type=Path, default=Path("results/diagnosis.json"))
    d.add_argument("--docs", type=Path, default=Path("docs"), help="where the picture goes (under img/)")

    c = sub.add_parser("count-segments", help="add segment counts to LOUO records written before they were recorded (scores the fold weights in runs/ again)")
    c.add_argument("--results", type=Path, default=Path("results"))
    c.add_argument("--runs", type=Path, default=Path("runs"))

    o = sub.add_parser("pose-offsets", help="how far users' mean arm poses differ, against the spread within a user (a fold's training trials)")
    o.add_argument("--split", type=int, default=1)

    a = p.parse_args(argv)
    try:
        return run(a)
    except ValueError as err:  # the tool's own refusals (bad data, a dirty tree, a bad option)
        print(f"error: {err}", file=sys.stderr)
        return 2


def run(a) -> int:
    if a.cmd == "rescore":
        from . import predictions

        return predictions.main(a.records, a.data)
    if a.cmd == "recipe":
        from .recipe_index import show

        print(show(a.name))
        return 0
    from . import fold_runs as fr
    from . import inference as inf
    from . import train as tr

    if a.cmd in ("train", "tune"):
        tr.set_threads(a.threads)
        fr.ALLOW_DIRTY = fr.ALLOW_DIRTY or a.allow_dirty
    if a.cmd == "train":
        if a.replace and not a.renew:
            print("error: --replace replaces records that --renew makes again: give both", file=sys.stderr)
            return 2
        fr.RENEW, fr.REPLACE = a.renew, a.replace

    if a.cmd == "train":
        from .recipe_index import get

        device = tr.pick_device(a.device)
        recipe = get(a.recipe)
        causal = a.causal or a.zero_delay
        if a.live_delays and not (a.all_trials and a.zero_delay):
            print("error: --live-delays writes a shipped live model: give it with --all-trials OUT and --zero-delay", file=sys.stderr)
            return 2
        if a.all_trials:
            delays = ()
            if a.live_delays:
                from .live_results import chosen_delays

                from .search_live import live_ensemble

                try:
                    delays, members = chosen_delays(a.results, a.variant, recipe)
                except ValueError as err:
                    print(f"error: {err}", file=sys.stderr)
                    return 2
                # Choices that average an ensemble's members ship that ensemble (seed s: its members' seeds).
                if members > 1:
                    recipe = live_ensemble(recipe, members)
            fr.train_all_trials(a.data, a.all_trials, parse_splits(a.seeds)[0], device, recipe, a.variant, causal, a.zero_delay, runs=a.runs, log=tr.log_stderr, delays=delays)
            return 0
        for seed in parse_splits(a.seeds):
            for k in parse_splits(a.splits):
                tr.log_stderr(f"{fr.row_name(a.variant, causal, recipe, a.zero_delay)} seed {seed} split {k} on {device}")
                fr.run_fold(a.data, k, a.variant, seed, device, a.results, a.runs, causal, recipe, a.zero_delay, log=tr.log_stderr)
        return 0
    if a.cmd == "tune":
        from .recipe import PAPER, entrants
        from .recipe_index import get, stage_named
        from .results_search import halving, protocol_runs, tuning_records

        device = tr.pick_device(a.device)
        try:
            number = len(SEARCHES[a.search]) if a.stage is None else a.stage
            stage = stage_named(number, a.search)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        competing = entrants(stage)
        names = [r.name for r in competing] if a.recipes == "all" else a.recipes.split(",")
        foreign = [n for n in names if n not in {r.name for r in competing}]
        if foreign:
            print(f"error: not an entrant of the {a.search} search's stage {number}: {', '.join(foreign)}; its entrants: {', '.join(r.name for r in competing)}", file=sys.stderr)
            return 2
        recipes = [get(n) for n in names]
        for seed in parse_splits(a.seeds):
            for k in parse_splits(a.splits):
                for r in recipes:
                    # An ensemble runs at its ensemble seeds only (`Stage.seeds_of`): at another
                    # of the stage's seeds (those of its members) it would train members no
                    # criterion counts.
                    if a.variant == stage.variant and r.members > 1 and seed in stage.seeds and seed not in stage.seeds_of(r):
                        tr.log_stderr(f"  {r.name} split {k}: seed {seed} is not one the stage counts for it ({', '.join(map(str, stage.seeds_of(r)))}), skipped")
                        continue
                    # The declared protocol (the stage's variant and seeds), applied before each run rather
                    # than by hand: the paper's recipe on the first fold only, no fold for a
                    # candidate the halving has dropped. A fold done already says so itself.
                    if a.variant == stage.variant and seed in stage.seeds_of(r) and not fr.tune_path(a.results, a.variant, r, k, seed, stage.features, stage.zero_delay).exists():
                        if r is PAPER and k != TUNE_FOLDS[0]:
                            tr.log_stderr(f"  {r.name} split {k}: the paper's recipe is the reference on fold {TUNE_FOLDS[0]} only, skipped")
                            continue
                        if r.name in halving(protocol_runs(tuning_records(a.results, stage.features, stage.zero_delay), competing, stage)):
                            tr.log_stderr(f"  {r.name} split {k}: dropped by successive halving (docs/results-appendix.md), skipped")
                            continue
                    fr.tune_fold(a.data, k, a.variant, r, seed, device, a.results, a.runs, log=tr.log_stderr, features=stage.features, zero_delay=stage.zero_delay)
        return 0
    if a.cmd == "evaluate":
        from . import export
        from .metrics import mean_std, trial_metrics

        device = tr.pick_device(a.device)
        members, cfg = export.load_members(a.weights)
        for m in members:
            m.to(device)
        test, skipped = fr.weights_test_trials(a.data, a.split, cfg)
        rows = []
        print(f"{'trial':<16} {'accuracy':>8} {'edit':>6} {'F1@10':>6} {'F1@25':>6} {'F1@50':>6}")
        for t in test:
            pred = inf.predict_rows(members, t, fr.weights_norm(members[0], cfg), device, export.sample_stride(cfg), export.upsample(cfg), export.min_segment(cfg), export.speeds(cfg))
            m = trial_metrics(pred, t.labels)
            rows.append(m)
            print(f"{t.name:<16} {m['accuracy']:8.2f} {m['edit']:6.2f} {m['f1_10']:6.2f} {m['f1_25']:6.2f} {m['f1_50']:6.2f}")
        ms = mean_std(rows)
        print("mean ± std       " + " ".join(f"{ms[k][0]:.2f}±{ms[k][1]:.2f}" for k in ms))
        if skipped:
            print(f"(no kinematics, skipped: {', '.join(skipped)})")
        return 0
    if a.cmd == "parity":
        from . import parity

        res = parity.compare(a.weights, a.data, a.split, a.engine, a.device)
        return 0 if res["same"] >= 0.999 * res["total"] else 1
    if a.cmd == "bench":
        from . import bench

        if a.shipped is not None:
            from . import bench_trial

            out = a.json if a.json != Path("results/bench/latest.json") else Path("results/bench/trial-latest.json")
            bench_trial.bench_trial(a.shipped or list(bench_trial.DEFAULTS), a.data, a.engine, out, a.rounds, a.trial)
            return 0
        if a.live is not None:
            from . import bench_live

            out = a.json if a.json != Path("results/bench/latest.json") else Path("results/bench/live-latest.json")
            bench_live.bench_live(a.live or list(bench_live.DEFAULTS), a.data, a.engine, out, a.rounds, a.trial, before=a.before)
            return 0
        if a.stream:
            out = a.json if a.json != Path("results/bench/latest.json") else Path("results/bench/stream-latest.json")
            bench.bench_stream(a.stream_weights, a.data, a.engine, out, a.trial, a.rounds)
            return 0
        bench.bench(a.weights, a.data, a.engine, a.json, a.rounds, a.device, a.trial)
        return 0
    if a.cmd == "golden":
        from . import golden

        golden.write_all(a.out, a.only.split(",") if a.only else None)
        return 0
    if a.cmd == "diagnose":
        from . import diagnose

        diagnose.diagnose(a.data, a.runs, a.json, a.docs, tr.pick_device(a.device), log=tr.log_stderr)
        return 0
    if a.cmd == "count-segments":
        n = fr.add_segment_counts(a.results, a.runs, a.data, tr.pick_device(a.device), log=tr.log_stderr)
        tr.log_stderr(f"{n} records completed")
        return 0
    if a.cmd == "pose-offsets":
        train, _, _ = jigsaws.load_fold(a.data, a.split, jigsaws.vocabulary(a.data), arm_inputs="matrix")
        names = ["px", "py", "pz"] + [f"R{i}{j}" for i in range(1, 4) for j in range(1, 4)] + ["vx", "vy", "vz", "wx", "wy", "wz", "grip"]
        print(f"split {a.split}'s training trials: std over users of the user means / mean std within a user")
        for arm, ratio in jigsaws.pose_spread(train).items():
            print(f"{arm:5s} " + " ".join(f"{n}={r:.2f}" for n, r in zip(names, ratio)))
            print(f"      position {ratio[:3].mean():.2f}, rotation {ratio[3:12].mean():.2f}, velocities {ratio[12:18].mean():.3f}, gripper {ratio[18]:.2f} (means)")
        return 0
    if a.cmd == "results":
        from . import results

        try:
            results.write(a.results, a.out, a.readme)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(main())
