//! A live ensemble (a zero-delay model's `members` above 1): its whole-trial run is the mean of
//! its members' probabilities, and its stream, alone or batched, with or without a delay
//! filter, gives the run's labels, one submit per push, its members stepping together.

mod common;

use common::{assert_close, edited_case, golden, parts, serialize, Entry};
use mrgnet::model::stream::{stream_trial, Sample};
use mrgnet::model::{DelayFilter, Session, Weights};
use mrgnet::{Context, ContextOptions};
use std::collections::HashMap;

const CASE: &str = "features_pure_kin_zero_delay";

/// The case's tensors, each float scaled by `k`: another model of the same config.
fn scaled(entries: &[Entry], k: f32) -> Vec<Entry> {
    entries
        .iter()
        .map(|(n, d, s, b)| {
            let b = match d {
                safetensors::Dtype::F32 => b
                    .chunks_exact(4)
                    .flat_map(|c| (f32::from_le_bytes(c.try_into().unwrap()) * k).to_le_bytes())
                    .collect(),
                _ => b.clone(),
            };
            (n.clone(), *d, s.clone(), b)
        })
        .collect()
}

/// `meta` with `key` set to `value` (JSON), at a version that holds it.
fn with(meta: &mut HashMap<String, String>, key: &str, value: serde_json::Value) {
    let mut m: serde_json::Value = serde_json::from_str(&meta["mrgnet"]).unwrap();
    m[key] = value;
    let v = m["version"].as_u64().unwrap().max(11);
    m["version"] = v.into();
    meta.insert("mrgnet".into(), m.to_string());
}

fn load(bytes: &[u8]) -> Session {
    with_delays(bytes, Vec::new())
}

fn with_delays(bytes: &[u8], delays: Vec<DelayFilter>) -> Session {
    let mut w = Weights::from_bytes("w.safetensors", bytes).unwrap();
    w.meta.delays = delays;
    Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap()
}

/// The case's model scaled by each of `ks`: one file per member, and the ensemble of them.
fn files(case: &str, ks: &[f32]) -> (Vec<Vec<u8>>, Vec<u8>) {
    let bytes = std::fs::read(common::fixture(&format!("{case}.weights.safetensors"))).unwrap();
    let (entries, mut meta) = parts(&bytes);
    let singles = ks
        .iter()
        .map(|&k| serialize(&scaled(&entries, k), &meta))
        .collect();
    let mut all = Vec::new();
    for (i, &k) in ks.iter().enumerate() {
        all.extend(
            scaled(&entries, k)
                .into_iter()
                .map(|(n, d, s, b)| (format!("member{i}.{n}"), d, s, b)),
        );
    }
    with(&mut meta, "members", ks.len().into());
    (singles, serialize(&all, &meta))
}

#[test]
fn a_live_ensembles_run_is_its_members_mean_and_its_stream_the_run() {
    // Kinematics only, and MRG-Net with video and the arms' LSTMs at the bottleneck.
    for case in [CASE, "features_mrgnet_bottleneck_zero_delay"] {
        ensemble_streams(case);
    }
}

fn ensemble_streams(case: &str) {
    let (singles, ensemble) = files(case, &[1.0, 0.8, 1.15]);
    let (x, _, _) = golden(case);
    let s = load(&ensemble);
    let out = s.run(&x).unwrap();
    let c = out.classes;
    // The mean of the members' probabilities, sample by sample.
    let each: Vec<Vec<f32>> = singles
        .iter()
        .map(|b| load(b).run(&x).unwrap().probs)
        .collect();
    let mean: Vec<f32> = (0..x.t * c)
        .map(|i| each.iter().map(|p| p[i]).sum::<f32>() / each.len() as f32)
        .collect();
    assert_close("ensemble vs members' mean", &out.probs, &mean, 1e-5);
    assert!(
        each.iter().any(|p| p != &each[0]),
        "the members differ: the test shows something"
    );
    // Streamed alone, the run's labels and probabilities, one submit and read-back a push.
    let mut st = s.stream().unwrap();
    let mut finals = Vec::new();
    let mut dispatches = 0;
    for t in 0..x.t {
        let before = s.ctx().counters.snapshot();
        finals.extend(st.push(&s, &Sample::of(&x, t)).unwrap());
        let d = s.ctx().counters.snapshot().since(&before);
        assert_eq!((d.submits, d.read_backs), (1, 1), "sample {t}");
        dispatches += d.dispatches;
    }
    // The members step together, one dispatch per step for all, their graphs and heads too:
    // only the ensemble's head (its two dispatches a push) is its own.
    let one = load(&singles[0]);
    let mut alone = one.stream().unwrap();
    let before = one.ctx().counters.snapshot();
    for t in 0..x.t {
        alone.push(&one, &Sample::of(&x, t)).unwrap();
    }
    let single = one.ctx().counters.snapshot().since(&before).dispatches;
    // 3 members one after another took over 3 times one model's dispatches; stepping together
    // with a graph and head each, 1.6 (kinematics only) and 1.8 times.
    assert!(
        dispatches <= single + 2 * x.t as u64,
        "{case}: {dispatches} dispatches, one member's {single}, {} pushes",
        x.t
    );
    assert_eq!(finals.len(), x.t);
    let labels: Vec<usize> = finals.iter().map(|f| f.label).collect();
    assert_eq!(labels, out.labels, "{case}");
    let probs: Vec<f32> = finals.iter().flat_map(|f| f.probs.clone()).collect();
    assert_close("ensemble stream vs run", &probs, &out.probs, 1e-5);
    // With a delay filter whose mean starts after the sample: the run's filtered labels.
    let filter = DelayFilter {
        seconds: 2.0 / s.meta.sample_rate_hz,
        lookahead: 2,
        window: -1,
        margin: 0.01,
    };
    let s = with_delays(&ensemble, vec![filter]);
    let want = filter.labels(&out.probs, c);
    assert_ne!(
        want, out.labels,
        "the filter changes labels: the test shows something"
    );
    assert_eq!(s.run(&x).unwrap().labels, want);
    let labels: Vec<usize> = stream_trial(&s, &x)
        .unwrap()
        .iter()
        .map(|f| f.label)
        .collect();
    assert_eq!(labels, want, "{case}");
    // Two streams batched over it: each gives what it gives alone.
    let mut two = s.streams(2).unwrap();
    let mut got = [Vec::new(), Vec::new()];
    for t in 0..x.t {
        let pushes: Vec<(usize, Sample)> = (0..2).map(|b| (b, Sample::of(&x, t))).collect();
        for (b, r) in two.push(&s, &pushes).unwrap() {
            got[b].extend(r.unwrap().into_iter().map(|f| f.label));
        }
    }
    for (b, g) in got.iter_mut().enumerate() {
        g.extend(two.finish(&s, b).unwrap().into_iter().map(|f| f.label));
        assert_eq!(g, &want, "{case}: stream {b} of 2");
    }
}

/// The error of reading `case`'s model as an ensemble of two copies, at `version`.
fn ensemble_err(case: &str, version: u64) -> String {
    let bytes = edited_case(case, |e, m| {
        let mut all: Vec<Entry> = Vec::new();
        for i in 0..2 {
            all.extend(
                e.iter()
                    .map(|(n, d, s, b)| (format!("member{i}.{n}"), *d, s.clone(), b.clone())),
            );
        }
        *e = all;
        with(m, "members", 2.into());
        let mut v: serde_json::Value = serde_json::from_str(&m["mrgnet"]).unwrap();
        // A file of version 2 on says whether it has zero delay.
        if v["model"].get("zero_delay").is_none() {
            v["model"]["zero_delay"] = false.into();
        }
        v["version"] = version.into();
        m.insert("mrgnet".into(), v.to_string());
    });
    Weights::from_bytes("w.safetensors", &bytes)
        .err()
        .expect("refused")
        .to_string()
}

#[test]
fn ensembles_of_delayed_or_frames_mode_models_and_older_live_ensembles_are_refused() {
    let e = ensemble_err("features_mrgnet_causal", 11);
    assert!(
        e.contains("must be an offline or zero-delay model taking features; this one is causal with a decision delay"),
        "{e}"
    );
    let e = ensemble_err("frames_mrgnet_zero_delay", 11);
    assert!(
        e.contains("zero-delay model taking features; this one is in frames mode"),
        "{e}"
    );
    let e = ensemble_err(CASE, 10);
    assert!(
        e.contains(
            "'members' 2 of a zero-delay model needs format version 11; this file is version 10"
        ),
        "{e}"
    );
}
