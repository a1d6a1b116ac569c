//! Batched streams (`Session::streams`): streams that join, pause and leave while others run,
//! each giving exactly what it gives alone, for a tick's dispatches and submits about one
//! stream's push (frames mode too); and the refusals of what a batch cannot take.

mod common;

use common::{golden, session, ZERO_DELAY};
use mrgnet::model::stream::{Final, Sample};
use mrgnet::model::{Inputs, Video};

/// `x` in reverse time order: another trial of the same shape.
fn reversed(x: &Inputs) -> Inputs {
    let rev = |v: &[f32]| -> Vec<f32> {
        let n = v.len() / x.t;
        v.chunks(n).rev().flatten().copied().collect()
    };
    Inputs {
        t: x.t,
        video: x.video.as_ref().map(|v| match v {
            Video::Features(f) => Video::Features(rev(f)),
            Video::Frames(f) => Video::Frames(rev(f)),
        }),
        left: x.left.as_deref().map(rev),
        right: x.right.as_deref().map(rev),
        speeds: Vec::new(),
    }
}

/// A stream's finals alone, over `x`'s first `n` samples.
fn alone(s: &mrgnet::model::Session, x: &Inputs, n: usize) -> Vec<Final> {
    let mut st = s.stream().unwrap();
    let mut out = Vec::new();
    for t in 0..n {
        out.extend(st.push(s, &Sample::of(x, t)).unwrap());
    }
    out
}

#[test]
fn a_stream_in_a_batch_gives_exactly_what_it_gives_alone() {
    for case in ZERO_DELAY {
        let s = session(case);
        let (a, _, _) = golden(case);
        let b = reversed(&a);
        let mut streams = s.streams(4).unwrap();
        // Stream 0 runs throughout; 1 joins at tick 5; 2 is pushed at every third tick only;
        // 3 leaves after 9 samples of `b`, then joins again with `a`.
        let mut got: Vec<Vec<Final>> = vec![Vec::new(); 5];
        let (mut n2, mut n3) = (0, 0);
        let mut rejoined = false;
        for tick in 0..a.t + 5 {
            let mut pushes = Vec::new();
            if tick < a.t {
                pushes.push((0, Sample::of(&a, tick)));
            }
            if (5..a.t + 5).contains(&tick) {
                pushes.push((1, Sample::of(&b, tick - 5)));
            }
            if tick % 3 == 0 && n2 < a.t {
                pushes.push((2, Sample::of(&a, n2)));
                n2 += 1;
            }
            match (rejoined, n3) {
                (false, 9) => {
                    assert!(
                        streams.finish(&s, 3).unwrap().is_empty(),
                        "{case}: no filter"
                    );
                    assert!(streams.is_finished(3).unwrap());
                    streams.reset(3).unwrap();
                    (rejoined, n3) = (true, 0);
                }
                (false, _) => {
                    pushes.push((3, Sample::of(&b, n3)));
                    n3 += 1;
                }
                (true, n) if n < a.t => {
                    pushes.push((3, Sample::of(&a, n)));
                    n3 += 1;
                }
                _ => {}
            }
            let ticked = streams.push(&s, &pushes).unwrap();
            let ticked: Vec<(usize, Vec<Final>)> =
                ticked.into_iter().map(|(b, f)| (b, f.unwrap())).collect();
            let order: Vec<usize> = ticked.iter().map(|(b, _)| *b).collect();
            let pushed: Vec<usize> = pushes.iter().map(|(b, _)| *b).collect();
            assert_eq!(
                order, pushed,
                "{case}: a result per stream pushed, in order"
            );
            for (b, finals) in ticked {
                // At zero delay each push makes its own sample final.
                assert_eq!(finals.len(), 1, "{case}: stream {b} at tick {tick}");
                let slot = if b == 3 && rejoined { 4 } else { b };
                got[slot].extend(finals);
            }
        }
        let want = [
            alone(&s, &a, a.t),
            alone(&s, &b, a.t),
            alone(&s, &a, n2),
            alone(&s, &b, 9),
            alone(&s, &a, n3),
        ];
        for (i, (got, want)) in got.iter().zip(&want).enumerate() {
            assert_eq!(got.len(), want.len(), "{case}: stream run {i}");
            for (g, w) in got.iter().zip(want) {
                // The same arithmetic on each stream's rows: the same bits.
                assert_eq!(g, w, "{case}: stream run {i}, sample {}", w.sample);
            }
        }
    }
}

#[test]
fn frames_mode_streams_in_a_batch_each_give_what_they_give_alone() {
    // Each frame goes through ResNet-18 on its own; two streams' frames in one tick must not
    // share its output.
    let case = "frames_mrgnet_zero_delay";
    let s = session(case);
    let (a, _, _) = golden(case);
    let b = reversed(&a);
    let mut streams = s.streams(2).unwrap();
    let mut got = [Vec::new(), Vec::new()];
    for t in 0..a.t {
        let ticked = streams
            .push(&s, &[(0, Sample::of(&a, t)), (1, Sample::of(&b, t))])
            .unwrap();
        for (i, f) in ticked {
            got[i].extend(f.unwrap());
        }
    }
    assert_eq!(got[0], alone(&s, &a, a.t));
    assert_eq!(got[1], alone(&s, &b, a.t));
}

#[test]
fn a_tick_of_16_streams_costs_one_streams_dispatches_and_submits() {
    for case in [
        "features_mrgnet_zero_delay",
        "features_mrgnet_bottleneck_zero_delay",
    ] {
        let s = session(case);
        let (a, _, _) = golden(case);
        let ctx = s.ctx();
        let (mut one, mut many) = (s.stream().unwrap(), s.streams(16).unwrap());
        // 16 ticks: every phase of the 3 levels, twice.
        let (mut single, mut batched) = ((0, 0), (0, 0));
        for t in 0..16 {
            let x = Sample::of(&a, t);
            let before = ctx.counters.snapshot();
            one.push(&s, &x).unwrap();
            let d = ctx.counters.snapshot().since(&before);
            single = (single.0 + d.dispatches, single.1 + d.submits);
            let all: Vec<(usize, Sample)> = (0..16).map(|b| (b, x)).collect();
            let before = ctx.counters.snapshot();
            many.push(&s, &all).unwrap();
            let d = ctx.counters.snapshot().since(&before);
            assert_eq!((d.submits, d.read_backs), (1, 1), "{case}: tick {t}");
            assert_eq!(
                (d.buffers_created, d.bind_groups_created),
                (0, 0),
                "{case}: after the warm-up a tick creates nothing (tick {t})"
            );
            batched = (batched.0 + d.dispatches, batched.1 + d.submits);
        }
        assert!(
            batched.0 * 10 <= single.0 * 12 && batched.1 * 10 <= single.1 * 12,
            "{case}: 16 streams took {batched:?} (dispatches, submits) over 16 ticks, one {single:?}"
        );
    }
}

#[test]
fn a_bad_sample_advances_no_stream_and_names_its_stream() {
    let case = "features_pure_kin_zero_delay";
    let s = session(case);
    let (a, _, _) = golden(case);
    let mut streams = s.streams(2).unwrap();
    let short = [0.0; 3];
    let bad = Sample {
        left: Some(&short),
        ..Sample::of(&a, 0)
    };
    let e = (streams.push(&s, &[(0, Sample::of(&a, 0)), (1, bad)]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("stream 1, sample 0: left-arm kinematics has 3 values, expected 13"),
        "{e}"
    );
    assert_eq!(
        streams.samples(0).unwrap(),
        0,
        "the good stream did not advance"
    );
    let x = Sample::of(&a, 0);
    let e = streams.push(&s, &[(0, x), (0, x)]).unwrap_err().to_string();
    assert!(e.contains("stream 0 is pushed twice in one tick"), "{e}");
    let e = streams.push(&s, &[(2, x)]).unwrap_err().to_string();
    assert!(e.contains("stream 2: the batch has 2 streams"), "{e}");
    streams.finish(&s, 1).unwrap();
    let e = streams.push(&s, &[(1, x)]).unwrap_err().to_string();
    assert!(
        e.contains("stream 1, sample 0: the stream has finished"),
        "{e}"
    );
    // The others go on, and a good tick after all that is a stream's first sample.
    let got = streams.push(&s, &[(0, x)]).unwrap();
    assert_eq!(*got[0].1.as_ref().unwrap(), alone(&s, &a, 1));
}

#[test]
fn a_stream_whose_outputs_overflow_ends_alone_and_the_others_get_their_labels() {
    // The arm LSTMs' input weights scaled by 1e30: ordinary inputs saturate their gates (the
    // outputs stay finite), inputs of 1e10 overflow float32 in them.
    let case = "features_pure_kin_zero_delay";
    let bytes = common::edited_case(case, |entries, _| {
        for e in entries
            .iter_mut()
            .filter(|e| e.0.ends_with("lstm.weight_ih_l0"))
        {
            for c in e.3.chunks_mut(4) {
                let v = f32::from_le_bytes(c.try_into().unwrap()) * 1e30;
                c.copy_from_slice(&v.to_le_bytes());
            }
        }
    });
    let w = mrgnet::model::Weights::from_bytes("big.safetensors", &bytes).unwrap();
    let ctx = mrgnet::Context::new(&mrgnet::ContextOptions::from_env()).unwrap();
    let s = mrgnet::model::Session::new(ctx, &w).unwrap();
    let (a, _, _) = golden(case);
    let mut streams = s.streams(2).unwrap();
    let huge = [1e10f32; 13];
    let wild = Sample {
        left: Some(&huge),
        right: Some(&huge),
        ..Sample::of(&a, 0)
    };
    let got = streams
        .push(&s, &[(0, Sample::of(&a, 0)), (1, wild)])
        .unwrap();
    assert_eq!(*got[0].1.as_ref().unwrap(), alone(&s, &a, 1));
    let e = got[1].1.as_ref().unwrap_err().to_string();
    assert!(
        e.contains("stream 1: the model's outputs at sample 0 are not finite"),
        "{e}"
    );
    // It is finished until a reset; the other goes on.
    assert!(streams.is_finished(1).unwrap());
    let again = streams.push(&s, &[(1, Sample::of(&a, 1))]).unwrap_err();
    assert!(again
        .to_string()
        .contains("stream 1, sample 1: the stream has finished"));
    streams.reset(1).unwrap();
    let got = streams
        .push(&s, &[(0, Sample::of(&a, 1)), (1, Sample::of(&a, 0))])
        .unwrap();
    assert_eq!(*got[0].1.as_ref().unwrap(), alone(&s, &a, 2)[1..]);
    assert_eq!(*got[1].1.as_ref().unwrap(), alone(&s, &a, 1));
}

#[test]
fn a_batch_needs_a_zero_delay_model_and_a_stream() {
    let e = session("features_mrgnet_causal")
        .streams(2)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("batched streams need a zero-delay model; this causal model makes labels final in groups of 8"),
        "{e}"
    );
    let e = session("features_pure_kin_zero_delay")
        .streams(0)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("a batch of streams needs at least one stream"),
        "{e}"
    );
    // A delayed model streams alone, as a batch of one.
    assert!(session("features_mrgnet_causal").streams(1).is_ok());
}
