//! A latency budget (`Session::set_delay`, weights format 9 `delays`): the stream with a delay
//! filter gives the whole-trial run's labels with that filter, each released its look-ahead
//! late, and no label moves when input after its delay changes.

mod common;

use common::{fixture, session};
use mrgnet::io::tensors::TensorFile;
use mrgnet::model::delay::look_ahead;
use mrgnet::model::stream::{stream_trial, Sample};
use mrgnet::model::{DelayFilter, Inputs, Session, Video, Weights};
use mrgnet::{Context, ContextOptions};

/// The golden inputs of `case`.
fn inputs(case: &str) -> Inputs {
    let g = TensorFile::open(&fixture(&format!("{case}.golden.safetensors"))).unwrap();
    Inputs {
        t: g.f32("input.video").unwrap().shape[0],
        video: Some(Video::Features(g.f32("input.video").unwrap().data)),
        left: Some(g.f32("input.left").unwrap().data),
        right: Some(g.f32("input.right").unwrap().data),
        speeds: Vec::new(),
    }
}

/// Filters as (look-ahead, window, margin) at the fixture's rate, after a model's look-ahead
/// of `future` samples.
fn filters(rate: f64, future: usize, fs: &[(usize, isize, f64)]) -> Vec<DelayFilter> {
    fs.iter()
        .map(|&(lookahead, window, margin)| DelayFilter {
            seconds: (future + lookahead) as f64 / rate,
            lookahead,
            window,
            margin,
        })
        .collect()
}

/// A session over `case`'s weights offering `fs`, read as a model with a look-ahead of
/// `future` samples (`model.future`: the network is the same, its outputs label earlier
/// samples).
fn with_delays(case: &str, future: usize, fs: &[(usize, isize, f64)]) -> Session {
    let mut w = Weights::load(&fixture(&format!("{case}.weights.safetensors"))).unwrap();
    w.meta.model.future = future;
    w.meta.delays = filters(w.meta.sample_rate_hz, future, fs);
    Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap()
}

// The model's own look-ahead: none, and 2 samples (before each filter's).
const FUTURES: &[usize] = &[0, 2];

// Fixtures whose random weights' labels change often (13, 15 and 5 segments), so that a filter
// has labels to change.
const CASES: &[&str] = &[
    "features_pure_kin_zero_delay",
    "features_tcn_kv_zero_delay",
    "features_mrgnet_bottleneck_zero_delay",
];
// Margins small enough for random weights' flickering labels to be changed by them; the
// second reads output j + 2 alone (a window of -2: the mean starts after the sample).
const FILTERS: &[(usize, isize, f64)] = &[(0, 3, 0.01), (2, -2, 0.0), (5, 4, 0.02)];

#[test]
fn a_delayed_stream_is_the_whole_trial_run_with_that_delay_each_label_its_lookahead_late() {
    for case in CASES {
        for &future in FUTURES {
            let mut s = with_delays(case, future, FILTERS);
            let x = inputs(case);
            let raw = session(case).run(&x).unwrap();
            // The look-ahead alone: sample j takes output j + future, the last the last.
            let mut ahead = with_delays(case, future, &[]);
            ahead
                .set_delay(future as f64 / s.meta.sample_rate_hz)
                .unwrap();
            let own = ahead.run(&x).unwrap();
            assert_eq!(own.probs, look_ahead(&raw.probs, raw.classes, future));
            assert_eq!(own.logits, look_ahead(&raw.logits, raw.classes, future));
            assert_eq!(own.labels, look_ahead(&raw.labels, 1, future));
            let mut changed = 0;
            for f in filters(s.meta.sample_rate_hz, future, FILTERS) {
                s.set_delay(f.seconds).unwrap();
                assert_eq!(s.delay(), Some(&f));
                let offline = s.run(&x).unwrap();
                assert_eq!(offline.probs, own.probs);
                assert_eq!(offline.labels, f.labels(&offline.probs, offline.classes));
                changed += usize::from(offline.labels != own.labels);
                let mut st = s.stream().unwrap();
                let delay = future + f.lookahead;
                assert_eq!(st.decision_delay(), delay);
                let mut labels = Vec::new();
                for t in 0..x.t {
                    let out = st.push(&s, &Sample::of(&x, t)).unwrap();
                    match t.checked_sub(delay) {
                        Some(j) => {
                            assert_eq!(out.iter().map(|o| o.sample).collect::<Vec<_>>(), [j])
                        }
                        None => assert!(out.is_empty(), "{case} {f:?}: sample {t} released early"),
                    }
                    labels.extend(out.iter().map(|o| o.label));
                }
                let rest = st.finish(&s).unwrap();
                assert_eq!(rest.len(), delay.min(x.t));
                labels.extend(rest.iter().map(|o| o.label));
                assert_eq!(
                    labels, offline.labels,
                    "{case} {future} {f:?}: stream against run"
                );
                let whole: Vec<usize> = stream_trial(&s, &x)
                    .unwrap()
                    .iter()
                    .map(|o| o.label)
                    .collect();
                assert_eq!(whole, offline.labels);
            }
            assert!(
                changed > 0,
                "{case}: no filter changed a label; the test shows nothing"
            );
        }
    }
}

#[test]
fn no_label_moves_when_input_after_its_delay_changes() {
    let mut later_moved = [0usize; 2];
    for case in CASES {
        for &future in FUTURES {
            let mut s = with_delays(case, future, FILTERS);
            let x = inputs(case);
            for f in filters(s.meta.sample_rate_hz, future, FILTERS) {
                s.set_delay(f.seconds).unwrap();
                let base = s.run(&x).unwrap().labels;
                for t in [0, x.t / 3, x.t / 2] {
                    let cut = t + future + f.lookahead + 1;
                    if cut >= x.t {
                        continue;
                    }
                    let mut y = x.clone();
                    let flip = |v: &mut Vec<f32>| {
                        let n = v.len() / x.t;
                        v[cut * n..].iter_mut().for_each(|e| *e = -*e * 3.0 + 1.0)
                    };
                    if let Some(Video::Features(v)) = &mut y.video {
                        flip(v);
                    }
                    flip(y.left.as_mut().unwrap());
                    flip(y.right.as_mut().unwrap());
                    let moved = s.run(&y).unwrap().labels;
                    assert_eq!(
                        moved[..=t],
                        base[..=t],
                        "{case} {future} {f:?}: a label up to {t} moved"
                    );
                    later_moved[future.min(1)] += usize::from(moved[t + 1..] != base[t + 1..]);
                }
            }
        }
    }
    // The changed input does move labels after t, with and without a look-ahead: the test
    // can fail.
    assert!(later_moved.iter().all(|&n| n > 0), "{later_moved:?}");
}

#[test]
fn a_budget_takes_the_longest_filter_within_it_and_bad_budgets_are_refused() {
    let mut s = with_delays("features_pure_kin_zero_delay", 0, FILTERS);
    let rate = s.meta.sample_rate_hz;
    assert_eq!(s.delay().unwrap().lookahead, 0, "the first by default");
    s.set_delay(4.0 / rate).unwrap();
    assert_eq!(s.delay().unwrap().lookahead, 2);
    s.set_delay(100.0).unwrap();
    assert_eq!(s.delay().unwrap().lookahead, 5);
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let e = s.set_delay(bad).unwrap_err().to_string();
        assert!(e.contains("a delay must be a number of seconds"), "{e}");
    }
    let mut late = with_delays("features_pure_kin_zero_delay", 0, &[(2, 0, 0.0)]);
    let e = late.set_delay(0.0).unwrap_err().to_string();
    assert!(e.contains("shorter than any this model offers"), "{e}");
    // A zero-delay model without filters meets any budget with its own labels.
    let mut plain = session("features_pure_kin_zero_delay");
    plain.set_delay(1.0).unwrap();
    assert!(plain.delay().is_none());
    // One that labels 8 at a time waits up to 7 samples (0.7 s at 10 Hz) on its own.
    let mut grouped = session("features_mrgnet_causal");
    grouped.set_delay(0.7).unwrap();
    let e = grouped.set_delay(0.5).unwrap_err().to_string();
    assert!(
        e.contains("its labels come up to 0.7 s after their samples"),
        "{e}"
    );
    // A model with a look-ahead of 2 samples waits that long on its own, with or without
    // filters, whose delays count it.
    let mut ahead = with_delays("features_pure_kin_zero_delay", 2, &[]);
    ahead.set_delay(2.0 / rate).unwrap();
    let e = ahead.set_delay(1.0 / rate).unwrap_err().to_string();
    assert!(e.contains("its labels come up to"), "{e}");
    let mut both = with_delays("features_pure_kin_zero_delay", 2, FILTERS);
    assert_eq!(both.delay().unwrap().seconds, 2.0 / rate);
    both.set_delay(4.0 / rate).unwrap();
    assert_eq!(both.delay().unwrap().lookahead, 2);
    let e = both.set_delay(1.0 / rate).unwrap_err().to_string();
    assert!(e.contains("shorter than any this model offers"), "{e}");
    let e = session("features_mrgnet_seed0")
        .set_delay(0.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("a latency budget is for a live model"), "{e}");
}

#[test]
fn a_stream_takes_its_own_budget_whatever_the_sessions() {
    let case = "features_tcn_kv_zero_delay";
    let x = inputs(case);
    let mut s = with_delays(case, 0, FILTERS);
    let rate = s.meta.sample_rate_hz;
    let mut st = s.stream_with_delay(5.0 / rate).unwrap();
    assert_eq!(st.decision_delay(), 5);
    assert_eq!(
        s.delay().unwrap().lookahead,
        0,
        "the session's own is unchanged"
    );
    let mut labels = Vec::new();
    for t in 0..x.t {
        labels.extend(
            st.push(&s, &Sample::of(&x, t))
                .unwrap()
                .iter()
                .map(|o| o.label),
        );
    }
    labels.extend(st.finish(&s).unwrap().iter().map(|o| o.label));
    s.set_delay(5.0 / rate).unwrap();
    assert_eq!(labels, s.run(&x).unwrap().labels);
    let e = s.stream_with_delay(-0.5).err().unwrap().to_string();
    assert!(e.contains("a delay must be a number of seconds"), "{e}");
}

/// Whether the JIGSAWS data is beside the checkout (with CI set, it must be).
fn has_data() -> Option<std::path::PathBuf> {
    let data = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/jigsaws");
    let ok = data.join("Suturing/transcriptions").is_dir();
    let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false");
    assert!(
        ok || !ci,
        "CI is set but there is no JIGSAWS data at {}",
        data.display()
    );
    ok.then_some(data)
}

#[test]
fn the_shipped_live_models_stream_a_real_trial_as_their_whole_trial_run_at_every_delay() {
    let Some(data) = has_data() else { return };
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let ds = mrgnet::io::jigsaws::Dataset::open(&data, "Suturing").unwrap();
    for file in [
        "weights/pure_kin_suturing_live.safetensors",
        "weights/mrgnet_suturing_causal_features.safetensors",
    ] {
        let w = Weights::load(&root.join(file)).unwrap();
        let mut s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap();
        assert_eq!(s.meta.delays.len(), 4, "{file}: its four budgets");
        let k = ds.features_split(&s.meta, "Suturing_C001", None).unwrap();
        let trial = ds.load_trial("Suturing_C001", k, &s.meta).unwrap();
        let mut before: Option<Vec<usize>> = None;
        for f in s.meta.delays.clone() {
            s.set_delay(f.seconds).unwrap();
            let offline = s.run(&trial.inputs).unwrap().labels;
            let streamed: Vec<usize> = stream_trial(&s, &trial.inputs)
                .unwrap()
                .iter()
                .map(|o| o.label)
                .collect();
            assert_eq!(streamed, offline, "{file} at {} s", f.seconds);
            assert_ne!(
                before.as_ref(),
                Some(&offline),
                "{file}: a budget that changes nothing"
            );
            before = Some(offline);
        }
    }
}
