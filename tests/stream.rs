//! Online recognition: a stream fed one sample at a time gives exactly the offline result
//! (`Session::run`, and PyTorch's golden vectors) on zero-delay causal models of every variant,
//! with O(1) work, a bounded number of dispatches and a read-back of only the new sample; and
//! on causal models with decision delay up to 7, a group of 8 labels at a time.

mod common;

use common::{assert_close, golden, session, ZERO_DELAY};
use mrgnet::model::stream::{stream_trial, Sample};
use mrgnet::model::{Inputs, Video};

fn prefix(x: &Inputs, n: usize) -> Inputs {
    let cut = |v: &Option<Vec<f32>>, per: usize| v.as_ref().map(|v| v[..n * per].to_vec());
    let Some(Video::Features(f)) = &x.video else {
        panic!("features")
    };
    Inputs {
        t: n,
        video: Some(Video::Features(f[..n * (f.len() / x.t)].to_vec())),
        left: cut(&x.left, 13),
        right: cut(&x.right, 13),
        speeds: Vec::new(),
    }
}

fn logits_of(finals: &[mrgnet::model::stream::Final]) -> Vec<f32> {
    finals.iter().flat_map(|f| f.logits.clone()).collect()
}

#[test]
fn streaming_a_trial_is_the_offline_result_for_every_variant() {
    for case in ZERO_DELAY {
        let s = session(case);
        let (inputs, want_logits, want_labels) = golden(case);
        let finals = stream_trial(&s, &inputs).unwrap();
        assert_eq!(finals.len(), inputs.t, "{case}: one final label per sample");
        assert!(finals.iter().enumerate().all(|(i, f)| f.sample == i));
        let labels: Vec<usize> = finals.iter().map(|f| f.label).collect();
        assert_eq!(labels, want_labels, "{case}: labels against PyTorch");
        assert_close(
            &format!("{case}: logits vs PyTorch"),
            &logits_of(&finals),
            &want_logits,
            1e-4,
        );
        let offline = s.run(&inputs).unwrap();
        assert_eq!(
            labels, offline.labels,
            "{case}: labels against Session::run"
        );
        assert_close(
            &format!("{case}: logits vs run"),
            &logits_of(&finals),
            &offline.logits,
            1e-4,
        );
    }
}

#[test]
fn frames_mode_streams_resnet18_one_frame_at_a_time() {
    let case = "frames_mrgnet_zero_delay";
    let s = session(case);
    let (inputs, want, _) = golden(case);
    let finals = stream_trial(&s, &inputs).unwrap();
    assert_close("frames stream vs PyTorch", &logits_of(&finals), &want, 1e-4);
    let offline = s.run(&inputs).unwrap();
    let labels: Vec<usize> = finals.iter().map(|f| f.label).collect();
    assert_eq!(labels, offline.labels);
}

/// The paper's graph, and the arm LSTM at the bottleneck, whose state steps every 8 samples.
const STATEFUL: &[&str] = &[
    "features_mrgnet_zero_delay",
    "features_mrgnet_bottleneck_zero_delay",
];

#[test]
fn a_stream_of_one_sample_and_a_reset_mid_trial() {
    for case in STATEFUL {
        one_sample_and_a_reset(case);
    }
}

fn one_sample_and_a_reset(case: &str) {
    let s = session(case);
    let (inputs, _, _) = golden(case);
    // T = 1: the first sample alone, as the offline run of that one sample.
    let one = stream_trial(&s, &prefix(&inputs, 1)).unwrap();
    let offline = s.run(&prefix(&inputs, 1)).unwrap();
    assert_eq!(one[0].label, offline.labels[0]);
    assert_close("T = 1", &one[0].logits, &offline.logits, 1e-4);
    // 13 samples (past the bottleneck LSTM's second step), a reset, then the whole trial: as
    // a fresh stream.
    let fresh = stream_trial(&s, &inputs).unwrap();
    let mut st = s.stream().unwrap();
    let sample = |t: usize| Sample::of(&inputs, t);
    for t in 0..13 {
        st.push(&s, &sample(t)).unwrap();
    }
    st.reset();
    assert_eq!(st.samples(), 0);
    let mut again = Vec::new();
    for t in 0..inputs.t {
        again.extend(st.push(&s, &sample(t)).unwrap());
    }
    assert_eq!(again.len(), fresh.len());
    for (a, f) in again.iter().zip(&fresh) {
        assert_eq!((a.sample, a.label), (f.sample, f.label));
        assert_close(
            &format!("{case}: after a reset"),
            &a.logits,
            &f.logits,
            1e-6,
        );
    }
}

#[test]
fn each_push_is_bounded_work_one_submit_and_the_new_labels_only() {
    for case in STATEFUL {
        bounded_work(case);
    }
}

fn bounded_work(case: &str) {
    let s = session(case);
    let (inputs, _, _) = golden(case);
    let ctx = s.ctx();
    let before = ctx.counters.snapshot();
    s.run(&inputs).unwrap();
    let offline = ctx.counters.snapshot().since(&before);
    let mut st = s.stream().unwrap();
    let classes = s.meta.model.num_classes as u64;
    let (mut most_dispatches, mut per_push) = (0, Vec::new());
    for t in 0..inputs.t {
        let x = Sample::of(&inputs, t);
        let before = ctx.counters.snapshot();
        st.push(&s, &x).unwrap();
        let d = ctx.counters.snapshot().since(&before);
        assert_eq!((d.submits, d.read_backs), (1, 1), "sample {t}");
        assert_eq!(
            d.bytes_read_back,
            (2 * classes + 1) * 4,
            "{case} sample {t}: the new label only"
        );
        // After the warm-up, a push creates nothing.
        assert_eq!(
            (d.buffers_created, d.bind_groups_created),
            (0, 0),
            "{case} sample {t}"
        );
        per_push.push(d.flops);
        most_dispatches = most_dispatches.max(d.dispatches);
    }
    // The first push takes every level's step whole (no push came before to sum its older
    // taps; a step's FLOPs count every tap). Later, a step due every 4th push or less often
    // leaves its due push the newest tap only: a push where every level is due does less than
    // the first, and no push, with the shares it sums for the next steps, does more.
    for (t, &f) in per_push.iter().enumerate().skip(1) {
        assert!(
            f <= per_push[0],
            "{case}: push {t} took {f} FLOPs, the first {}",
            per_push[0]
        );
        if t % 4 == 0 {
            assert!(
                f < per_push[0],
                "{case}: push {t}, every level due, took {f} FLOPs, the first {}",
                per_push[0]
            );
        }
    }
    // The model's per-sample cost, not a recomputed window (a little under the run's: the
    // stream's tail computes the graph's messages along its edges only, the run every node's
    // under every relation).
    let flops: u64 = per_push.iter().sum();
    let ratio = flops as f64 / offline.flops as f64;
    assert!(
        (0.90..1.10).contains(&ratio),
        "{case}: streamed / offline FLOPs = {ratio:.3}"
    );
    // Where every level is due (t a multiple of 8): per ED-TCN branch 6 convolution steps,
    // each with its normalisation, and 3 pools; 7 for the rest (2 LSTM steps and 2 averages,
    // the concatenation, the graph and head in one, the softmax).
    let bound = 3 * (6 * 2 + 3) + 7;
    assert!(
        most_dispatches <= bound,
        "{case}: {most_dispatches} dispatches in one push, expected at most {bound}"
    );
}

#[test]
fn offline_models_are_refused() {
    let e = session("features_mrgnet_seed0")
        .stream()
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("streaming needs a causal model, this is an offline model"),
        "{e}"
    );
}

/// Causal models without zero delay, the arm LSTMs beside the ED-TCNs and at the bottleneck
/// (which steps once a group).
const DELAYED: &[&str] = &[
    "features_mrgnet_causal",
    "features_mrgnet_bottleneck_causal",
];

#[test]
fn a_delayed_model_streams_the_offline_result_a_group_of_8_at_a_time() {
    for case in DELAYED {
        delayed(case);
    }
}

/// `x` `k` times over, one after the other.
fn tile(x: &Inputs, k: usize) -> Inputs {
    let rep = |v: &Option<Vec<f32>>| v.as_ref().map(|v| v.repeat(k));
    let Some(Video::Features(f)) = &x.video else {
        panic!("features")
    };
    Inputs {
        t: x.t * k,
        video: Some(Video::Features(f.repeat(k))),
        left: rep(&x.left),
        right: rep(&x.right),
        speeds: Vec::new(),
    }
}

#[test]
fn a_long_delayed_stream_wraps_every_ring_and_makes_nothing_after_warm_up() {
    for case in DELAYED {
        let s = session(case);
        let (x, _, _) = golden(case);
        // 105 samples: every ring wraps, the decoder's first (at the bottleneck's rate) too,
        // and a bottleneck LSTM steps 13 times.
        let long = tile(&x, 5);
        let offline = s.run(&long).unwrap();
        let (ctx, mut st) = (s.ctx(), s.stream().unwrap());
        let mut got = Vec::new();
        for t in 0..long.t {
            let before = ctx.counters.snapshot();
            got.extend(st.push(&s, &Sample::of(&long, t)).unwrap());
            let d = ctx.counters.snapshot().since(&before);
            let made = (d.buffers_created, d.bind_groups_created);
            assert_eq!(made, (0, 0), "{case}: push {t}");
        }
        let before = ctx.counters.snapshot();
        got.extend(st.finish(&s).unwrap());
        let d = ctx.counters.snapshot().since(&before);
        let made = (d.buffers_created, d.bind_groups_created);
        assert_eq!(made, (0, 0), "{case}: finish");
        let labels: Vec<usize> = got.iter().map(|f| f.label).collect();
        assert_eq!(labels, offline.labels, "{case}");
        assert_close(case, &logits_of(&got), &offline.logits, 1e-4);
    }
}

fn delayed(case: &str) {
    let s = session(case);
    let (inputs, want_logits, want_labels) = golden(case);
    let finals = stream_trial(&s, &inputs).unwrap();
    let labels: Vec<usize> = finals.iter().map(|f| f.label).collect();
    assert_eq!(labels, want_labels, "{case}: labels against PyTorch");
    let what = format!("{case}: logits vs PyTorch");
    assert_close(&what, &logits_of(&finals), &want_logits, 1e-4);
    let mut st = s.stream().unwrap();
    assert_eq!(st.decision_delay(), 7);
    let (ctx, classes) = (s.ctx(), s.meta.model.num_classes as u64);
    // Inputs that end at every place in a group (at its end too) and before the first ends.
    for n in [1, 3, 4, 6, 7, 8, 13, 18, 21] {
        st.reset();
        let mut got = Vec::new();
        for t in 0..n {
            let before = ctx.counters.snapshot();
            let f = st.push(&s, &Sample::of(&inputs, t)).unwrap();
            let d = ctx.counters.snapshot().since(&before);
            // A group's labels come at its last sample, read back then and only then.
            let end = (t + 1) % 8 == 0;
            let want: Vec<usize> = if end { (t - 7..=t).collect() } else { vec![] };
            let samples: Vec<usize> = f.iter().map(|f| f.sample).collect();
            assert_eq!(samples, want, "{case}: push {t} of {n}");
            assert_eq!(d.submits, 1, "{case}: push {t}");
            let bytes = if end { 8 * (2 * classes + 1) * 4 } else { 0 };
            assert_eq!(d.bytes_read_back, bytes, "{case}: push {t}");
            got.extend(f);
        }
        // The end of the input: the rest of the last group, once.
        let rest = st.finish(&s).unwrap();
        let samples: Vec<usize> = rest.iter().map(|f| f.sample).collect();
        assert_eq!(
            samples,
            (n - n % 8..n).collect::<Vec<_>>(),
            "{case}: n = {n}"
        );
        got.extend(rest);
        let offline = s.run(&prefix(&inputs, n)).unwrap();
        let labels: Vec<usize> = got.iter().map(|f| f.label).collect();
        assert_eq!(labels, offline.labels, "{case}: n = {n}, labels vs run");
        let what = format!("{case}: n = {n}, logits vs run");
        assert_close(&what, &logits_of(&got), &offline.logits, 1e-4);
        assert!(st.is_finished() && st.finish(&s).unwrap().is_empty());
        let e = st
            .push(&s, &Sample::of(&inputs, 0))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("sample {n}: the stream has finished")),
            "{e}"
        );
    }
}

#[test]
fn streams_of_one_session_share_its_step_layout_weights() {
    let case = "features_mrgnet_zero_delay";
    let s = session(case);
    let (inputs, _, _) = golden(case);
    let live = || {
        s.ctx()
            .counters
            .live_bytes
            .load(std::sync::atomic::Ordering::Relaxed)
    };
    let at_start = live();
    let mut first = s.stream().unwrap();
    let first_bytes = live() - at_start;
    let mut second = s.stream().unwrap();
    let second_bytes = live() - at_start - first_bytes;
    // The first stream made the session's step-layout weights; the second, only its state
    // (an eleventh of the first's here; a stream copying the weights again took as much).
    assert!(
        4 * second_bytes < first_bytes,
        "a second stream took {second_bytes} bytes, the first {first_bytes}"
    );
    // Each keeps its own state: the second runs 3 samples behind the first (so their ring slots
    // and LSTM halves differ at each push), and both give what a stream alone gives.
    let alone = stream_trial(&s, &inputs).unwrap();
    let lag = 3;
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for t in 0..inputs.t + lag {
        if t < inputs.t {
            a.extend(first.push(&s, &Sample::of(&inputs, t)).unwrap());
        }
        if t >= lag {
            b.extend(second.push(&s, &Sample::of(&inputs, t - lag)).unwrap());
        }
    }
    for (name, got) in [("first", &a), ("second", &b)] {
        assert_eq!(got.len(), alone.len(), "{name}");
        for (g, w) in got.iter().zip(&alone) {
            assert_eq!((g.sample, g.label), (w.sample, w.label), "{name}");
            assert_close(name, &g.logits, &w.logits, 1e-6);
        }
    }
}

#[test]
fn a_sample_that_does_not_fit_is_refused_and_the_stream_goes_on() {
    let case = "features_mrgnet_zero_delay";
    let s = session(case);
    let (inputs, want_logits, _) = golden(case);
    let mut st = s.stream().unwrap();
    let mut got = Vec::new();
    for t in 0..10 {
        got.extend(st.push(&s, &Sample::of(&inputs, t)).unwrap());
    }
    let ok = Sample::of(&inputs, 10);
    let (short, nan) = (vec![0.5; 12], vec![f32::NAN; 13]);
    let other = session(case);
    let refused =
        |st: &mut mrgnet::model::stream::Stream, x: &Sample, s: &mrgnet::model::Session| {
            st.push(s, x).unwrap_err().to_string()
        };
    for (x, want) in [
        (
            Sample {
                left: Some(&short),
                ..ok
            },
            "sample 10: left-arm kinematics has 12 values, expected 13",
        ),
        (
            Sample {
                right: Some(&nan),
                ..ok
            },
            "sample 10: right-arm kinematics contains NaN or infinity",
        ),
        (
            Sample { video: None, ..ok },
            "sample 10: variant mrgnet needs video",
        ),
    ] {
        let e = refused(&mut st, &x, &s);
        assert!(e.contains(want), "{e}");
    }
    let e = refused(&mut st, &ok, &other);
    assert!(e.contains("this stream belongs to another session"), "{e}");
    // Nothing of a refused sample reached the state: the rest streams as if they never came.
    assert_eq!(st.samples(), 10);
    for t in 10..inputs.t {
        got.extend(st.push(&s, &Sample::of(&inputs, t)).unwrap());
    }
    assert_close(
        "after refused samples",
        &logits_of(&got),
        &want_logits,
        1e-4,
    );
}
