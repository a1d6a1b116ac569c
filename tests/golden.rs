//! Parity with PyTorch: the training tool's golden vectors (tests/fixtures, written by
//! `python -m tools golden`) run through the engine; every intermediate and the logits within
//! relative error 1e-4, the same argmax on every sample.

mod common;

use common::{assert_close, fixture};
use mrgnet::io::tensors::TensorFile;
use mrgnet::model::{Inputs, Session, Video, Weights};
use mrgnet::{Context, ContextOptions};

const CASES: &[&str] = &[
    "features_mrgnet_seed0",
    "features_mrgnet_seed1",
    "features_mrgnet_causal",
    "features_gcn_kv",
    "features_tcn_kv",
    "features_tcn_kv_nosplit",
    "features_pure_kin",
    "features_pure_vis",
    "frames_mrgnet",
];

/// Zero-delay causal models (weights format 2), the ones `Stream` runs.
pub const ZERO_DELAY: &[&str] = &[
    "features_mrgnet_zero_delay",
    "features_gcn_kv_zero_delay",
    "features_tcn_kv_zero_delay",
    "features_tcn_kv_nosplit_zero_delay",
    "features_pure_kin_zero_delay",
    "features_pure_vis_zero_delay",
];

/// The arm LSTM at the ED-TCN's bottleneck (weights format 3): offline, causal with its delay
/// of up to 7 samples, and zero-delay models with the arms apart and together; and with two
/// ED-TCN levels, offline and zero-delay.
pub const BOTTLENECK: &[&str] = &[
    "features_mrgnet_bottleneck",
    "features_mrgnet_bottleneck_zero_delay",
    "features_mrgnet_bottleneck_causal",
    "features_tcn_kv_nosplit_bottleneck_zero_delay",
    "features_mrgnet_bottleneck_2levels",
    "features_mrgnet_bottleneck_2levels_zero_delay",
];

/// Arms that take their 19 recorded variables (with the LSTM at the bottleneck), or 7 without
/// rotation (weights format 4).
pub const ARM_INPUTS: &[&str] = &[
    "features_mrgnet_bottleneck_matrix",
    "features_tcn_kv_no_rotation",
];

/// Ensembles of three (weights format 5), with the LSTMs at the bottleneck and beside: each
/// member's intermediates and logits, and the ensemble's logits, the log of the members' mean
/// probabilities.
const ENSEMBLES: &[&str] = &[
    "features_mrgnet_bottleneck_matrix_ensemble",
    "features_mrgnet_matrix_ensemble",
];

/// A golden case's weights and inputs (frames or features, as the case has them).
fn golden_case(case: &str) -> (Weights, TensorFile, Inputs) {
    let weights = Weights::load(&fixture(&format!("{case}.weights.safetensors"))).unwrap();
    let golden = TensorFile::open(&fixture(&format!("{case}.golden.safetensors"))).unwrap();
    let video = golden.f32("input.video").unwrap();
    let t = video.shape[0];
    let video = if video.shape.len() == 4 {
        Video::Frames(video.data)
    } else {
        Video::Features(video.data)
    };
    let inputs = Inputs {
        t,
        video: Some(video),
        left: Some(golden.f32("input.left").unwrap().data),
        right: Some(golden.f32("input.right").unwrap().data),
        speeds: Vec::new(),
    };
    (weights, golden, inputs)
}

fn check(case: &str) {
    let (weights, golden, inputs) = golden_case(case);
    let session =
        Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &weights).unwrap();
    let out = session.run_with_intermediates(&inputs).unwrap();
    let mut compared = 0;
    for name in golden
        .names()
        .filter_map(|n| n.strip_prefix("out."))
        .collect::<Vec<_>>()
    {
        let want = golden.f32(&format!("out.{name}")).unwrap().data;
        match name {
            "labels" => {
                let want: Vec<usize> = want.iter().map(|v| *v as usize).collect();
                assert_eq!(out.labels, want, "{case}: argmax");
            }
            "logits" => assert_close(&format!("{case}: logits"), &out.logits, &want, 1e-4),
            other => {
                let got = out
                    .intermediates
                    .get(other)
                    .unwrap_or_else(|| panic!("{case}: engine has no intermediate '{other}'"));
                assert_close(&format!("{case}: {other}"), got, &want, 1e-4);
            }
        }
        compared += 1;
    }
    assert!(compared >= 3, "{case}: only {compared} outputs compared");
}

#[test]
fn golden_features_mrgnet() {
    for case in &CASES[..3] {
        check(case);
    }
}

#[test]
fn golden_ablations() {
    for case in &CASES[3..8] {
        check(case);
    }
}

#[test]
fn golden_zero_delay_causal() {
    for case in ZERO_DELAY {
        check(case);
    }
}

#[test]
fn golden_bottleneck_arm_lstm() {
    for case in BOTTLENECK {
        check(case);
    }
}

#[test]
fn golden_arm_inputs() {
    for case in ARM_INPUTS {
        check(case);
    }
}

#[test]
fn golden_ensemble() {
    for case in ENSEMBLES {
        check(case);
    }
}

#[test]
fn golden_frames_mode_resnet18() {
    check(CASES[8]);
}

#[test]
fn one_inference_is_one_submit_and_one_read_back() {
    let weights = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    let session =
        Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &weights).unwrap();
    let t = 50;
    let inputs = Inputs {
        t,
        video: Some(Video::Features(vec![0.5; t * 128])),
        left: Some(vec![0.1; t * 13]),
        right: Some(vec![-0.1; t * 13]),
        speeds: Vec::new(),
    };
    session.run(&inputs).unwrap();
    let pipelines = session.ctx().pipeline_count();
    let before = session.ctx().counters.snapshot();
    let out = session.run(&inputs).unwrap();
    let d = session.ctx().counters.snapshot().since(&before);
    assert_eq!((d.submits, d.read_backs), (1, 1));
    // Logits, probabilities and labels come back, nothing else.
    assert_eq!(d.bytes_read_back, (2 * t * 10 + t) as u64 * 4);
    // Only the inputs go up on a second run, and one parameter slot (at most 256 bytes) per
    // dispatch: weights stay on the GPU, buffers are reused.
    let params = d.dispatches * 256;
    assert!(
        d.bytes_uploaded <= ((128 + 26) * t * 4) as u64 + params,
        "uploaded {} bytes",
        d.bytes_uploaded
    );
    assert_eq!(session.ctx().pipeline_count(), pipelines);
    assert_eq!(out.labels.len(), t);
}

#[test]
fn an_ensemble_is_one_submit_and_one_read_back_too() {
    let weights =
        Weights::load(&fixture(&format!("{}.weights.safetensors", ENSEMBLES[0]))).unwrap();
    assert_eq!(weights.meta.members, 3);
    let session =
        Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &weights).unwrap();
    let t = 50;
    let inputs = Inputs {
        t,
        video: Some(Video::Features(vec![0.5; t * 128])),
        left: Some(vec![0.1; t * 19]),
        right: Some(vec![-0.1; t * 19]),
        speeds: Vec::new(),
    };
    session.run(&inputs).unwrap();
    let before = session.ctx().counters.snapshot();
    let out = session.run(&inputs).unwrap();
    let d = session.ctx().counters.snapshot().since(&before);
    assert_eq!((d.submits, d.read_backs), (1, 1));
    // The ensemble's logits, probabilities and labels, not its members'.
    assert_eq!(d.bytes_read_back, (2 * t * 10 + t) as u64 * 4);
    let sum: f32 = out.probs[..10].iter().sum();
    assert!((sum - 1.0).abs() < 1e-5, "probabilities sum to {sum}");
}

/// An ensemble's members lease the same intermediates, one after another in the one submit:
/// its run holds about one member's, where reading every member's intermediates back keeps
/// each of the three alive to the end.
#[test]
fn an_ensembles_members_share_their_intermediates() {
    let weights =
        Weights::load(&fixture(&format!("{}.weights.safetensors", ENSEMBLES[0]))).unwrap();
    let t = 200;
    let inputs = Inputs {
        t,
        video: Some(Video::Features(vec![0.5; t * 128])),
        left: Some(vec![0.1; t * 19]),
        right: Some(vec![-0.1; t * 19]),
        speeds: Vec::new(),
    };
    let grown = |keep_all: bool| {
        let ctx = Context::new(&ContextOptions::from_env()).unwrap();
        let session = Session::new(ctx.clone(), &weights).unwrap();
        let live = || {
            ctx.counters
                .live_bytes
                .load(std::sync::atomic::Ordering::Relaxed)
        };
        let before = live();
        let out = match keep_all {
            false => session.run(&inputs),
            true => session.run_with_intermediates(&inputs),
        };
        (live() - before, out.unwrap())
    };
    let ((shared, a), (apart, b)) = (grown(false), grown(true));
    assert_eq!(a.labels, b.labels);
    assert_eq!(a.probs, b.probs, "the same arithmetic either way");
    assert!(
        shared * 2 < apart,
        "a run keeps {shared} bytes of intermediates, one that reads each member's back {apart}"
    );
}

/// The engine's merge of short segments gives the training tool's labels (`train.merge_short`)
/// on random labels and probabilities, for every `min_segment` the fixture holds: hundreds of
/// merges, their order and their ties to the left included.
#[test]
fn merge_short_matches_the_training_tool() {
    let golden = TensorFile::open(&fixture("merge_short.golden.safetensors")).unwrap();
    let as_labels = |v: &[f32]| v.iter().map(|&l| l as usize).collect::<Vec<_>>();
    let labels = as_labels(&golden.f32("input.labels").unwrap().data);
    let probs = golden.f32("input.probs").unwrap();
    let classes = probs.shape[1];
    let mut compared = 0;
    for name in golden.names().filter_map(|n| n.strip_prefix("out.min")) {
        let n: usize = name.parse().unwrap();
        let want = as_labels(&golden.f32(&format!("out.min{n}")).unwrap().data);
        assert_ne!(want, labels, "min_segment {n}: the fixture merges nothing");
        let got = mrgnet::model::segments::merge_short(&labels, &probs.data, classes, n);
        assert_eq!(got, want, "min_segment {n}");
        compared += 1;
    }
    assert!(compared >= 3, "only {compared} min_segment values compared");
}

/// A model with `min_segment` (weights format 7) merges its labels' short segments after the
/// inference; its probabilities stay the model's. On a golden case whose labels change often.
#[test]
fn min_segment_merges_the_short_segments_of_the_labels() {
    let case = "features_tcn_kv_nosplit";
    let (mut weights, _, inputs) = golden_case(case);
    let run = |w: &Weights| {
        let ctx = Context::new(&ContextOptions::from_env()).unwrap();
        Session::new(ctx, w).unwrap().run(&inputs).unwrap()
    };
    let raw = run(&weights);
    let want = mrgnet::model::segments::merge_short(&raw.labels, &raw.probs, raw.classes, 4);
    assert_ne!(want, raw.labels, "{case}: no segment to merge");
    weights.meta.min_segment = 4;
    let merged = run(&weights);
    assert_eq!(merged.labels, want);
    assert_eq!(merged.probs, raw.probs);
}

/// A model with `speeds` (weights format 8) runs every member on the trial and on each run at
/// another speed, and each sample takes the mean probabilities of every run, a run at another
/// speed's from the sample `nearest` names: as the same model run on each alone, the rows
/// gathered and the probabilities averaged (to float rounding).
#[test]
fn speeds_average_the_runs_at_each_speed_at_the_nearest_samples() {
    use mrgnet::model::SpeedRun;
    let case = "features_mrgnet_seed0";
    let (weights, _, inputs) = golden_case(case);
    let ctx = || Context::new(&ContextOptions::from_env()).unwrap();
    let plain = Session::new(ctx(), &weights).unwrap();
    // A run at another speed: some rows of the trial, repeated or skipped, as a stretch takes.
    let rows = |pick: &dyn Fn(usize) -> usize, t: usize| -> Inputs {
        let take = |d: &Option<Vec<f32>>, per: usize| {
            d.as_ref().map(|d| {
                (0..t)
                    .flat_map(|j| &d[pick(j) * per..(pick(j) + 1) * per])
                    .copied()
                    .collect()
            })
        };
        let Some(Video::Features(f)) = &inputs.video else {
            panic!("{case}: features")
        };
        let dim = f.len() / inputs.t;
        Inputs {
            t,
            video: take(&Some(f.clone()), dim).map(Video::Features),
            left: take(&inputs.left, 13),
            right: take(&inputs.right, 13),
            speeds: Vec::new(),
        }
    };
    let n = inputs.t;
    let slow = rows(&|j| j * 3 / 4, n * 4 / 3);
    let fast = rows(&|j| (j * 5 / 4).min(n - 1), n * 4 / 5);
    let nearest = |m: usize| (0..n).map(|i| (i * m / n).min(m - 1)).collect::<Vec<_>>();
    let runs = [(0.75, slow), (1.25, fast)].map(|(speed, x)| SpeedRun {
        speed,
        nearest: nearest(x.t),
        inputs: x,
    });
    let mut want = plain.run(&inputs).unwrap().probs;
    let c = want.len() / n;
    for r in &runs {
        let p = plain.run(&r.inputs).unwrap().probs;
        for (i, &j) in r.nearest.iter().enumerate() {
            for k in 0..c {
                want[i * c + k] += p[j * c + k];
            }
        }
    }
    want.iter_mut().for_each(|v| *v /= 3.0);
    let (mut w, _, _) = golden_case(case);
    w.meta.speeds = vec![0.75, 1.0, 1.25];
    // Rows between the samples to run at other speeds from.
    w.meta.sample_rate_hz = w.meta.feature_rate_hz / 3.0;
    w.meta.source_rate_hz =
        w.meta.feature_rate_hz * (w.meta.source_rate_hz / w.meta.feature_rate_hz).round();
    let s = Session::new(ctx(), &w).unwrap();
    let x = Inputs {
        speeds: runs.to_vec(),
        ..inputs.clone()
    };
    let got = s.run(&x).unwrap();
    assert_close(&format!("{case} at 3 speeds"), &got.probs, &want, 1e-5);
    let argmax = |p: &[f32]| {
        p.chunks(c)
            .map(|r| (0..c).fold(0, |b, k| if r[k] > r[b] { k } else { b }))
            .collect::<Vec<_>>()
    };
    assert_eq!(got.labels, argmax(&got.probs));
    assert!(
        got.probs != plain.run(&inputs).unwrap().probs,
        "{case}: the other speeds changed nothing"
    );
    // Runs missing, of other speeds, or pointing past their samples: clear errors.
    let err = |x: &Inputs| s.run(x).unwrap_err().to_string();
    assert!(
        err(&inputs).contains("need runs at [0.75, 1.25], and have []"),
        "{}",
        err(&inputs)
    );
    let mut bad = x.clone();
    bad.speeds[1].speed = 1.5;
    assert!(err(&bad).contains("and have [0.75, 1.5]"), "{}", err(&bad));
    let mut bad = x.clone();
    bad.speeds[0].nearest[0] = bad.speeds[0].inputs.t;
    assert!(
        err(&bad).contains("the run at speed 0.75: it needs, for each of the trial's"),
        "{}",
        err(&bad)
    );
    assert!(plain
        .run(&x)
        .unwrap_err()
        .to_string()
        .contains("the model runs at speeds [1.0]"));
}
