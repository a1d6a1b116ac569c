//! The recorder's promises, checked with the counters: everything recorded goes out in one
//! submit and comes back in one read-back; pipelines are compiled once per specialisation; a
//! repeated inference of one shape creates no buffer and no bind group.

mod common;

use common::ctx;
use mrgnet::gpu::context::CounterSnapshot;
use mrgnet::kernels::{conv, head, tcn};
use mrgnet::model::{Inputs, Session, Video, Weights};
use mrgnet::{Context, ContextOptions, Recorder};

#[test]
fn one_submit_and_one_read_back_for_a_chain_of_kernels() {
    let c = ctx();
    let x = c.upload("x", &[1, 13, 50], &vec![0.5; 650]).unwrap();
    let w = c.upload("w", &[10, 13, 5], &vec![0.01; 650]).unwrap();
    let (y, n, logits) = (
        c.zeros("y", &[1, 10, 50]).unwrap(),
        c.zeros("n", &[1, 10, 50]).unwrap(),
        c.zeros("logits", &[50, 10]).unwrap(),
    );
    let (p, l) = (
        c.zeros("p", &[50, 10]).unwrap(),
        c.zeros_u32("l", &[50]).unwrap(),
    );
    // Warm the pipeline cache so the second round shows no new compilations.
    for round in 0..2 {
        let pipelines = c.pipeline_count();
        let before: CounterSnapshot = c.counters.snapshot();
        let mut rec = Recorder::new(c);
        conv::conv1d(
            &mut rec,
            conv::TemporalPadding::Same,
            &x,
            &w,
            None,
            false,
            &y,
        )
        .unwrap();
        tcn::channel_norm(&mut rec, &y, &n).unwrap();
        mrgnet::kernels::layout::transpose(&mut rec, &n.reshaped(&[10, 50]).unwrap(), &logits)
            .unwrap();
        head::softmax_argmax(&mut rec, &logits, &p, &l).unwrap();
        let out = rec.finish_read(&[&p, &l]).unwrap();
        let d = c.counters.snapshot().since(&before);
        assert_eq!(out.len(), 2);
        assert_eq!(d.dispatches, 4);
        assert_eq!(d.submits, 1);
        assert_eq!(d.read_backs, 1);
        assert_eq!(d.bytes_read_back, (500 + 50) * 4);
        if round == 1 {
            assert_eq!(
                c.pipeline_count(),
                pipelines,
                "no recompilation on the second round"
            );
            assert_eq!(d.buffers_created, 0, "the second round reuses every buffer");
            assert_eq!(d.bind_groups_created, 0, "and every bind group");
        }
    }
}

#[test]
fn a_second_inference_of_the_same_shape_creates_nothing() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/features_mrgnet_seed0.weights.safetensors");
    let w = Weights::load(&path).unwrap();
    let s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap();
    let cfg = &s.meta.model;
    let t = 37;
    let inputs = Inputs {
        t,
        video: Some(Video::Features(vec![0.1; t * cfg.feature_dim])),
        left: Some(vec![0.2; t * cfg.arm_dim]),
        right: Some(vec![-0.3; t * cfg.arm_dim]),
        speeds: Vec::new(),
    };
    let c = s.ctx();
    let before = c.counters.snapshot();
    let first = s.run(&inputs).unwrap();
    let one = c.counters.snapshot().since(&before);
    assert!(one.buffers_created > 0 && one.bind_groups_created > 0);
    let before = c.counters.snapshot();
    let second = s.run(&inputs).unwrap();
    let two = c.counters.snapshot().since(&before);
    assert_eq!(first.labels, second.labels);
    assert_eq!((two.buffers_created, two.bind_groups_created), (0, 0));
    assert_eq!((two.submits, two.read_backs), (1, 1));
    assert_eq!(two.dispatches, one.dispatches);
    // A new length makes new buffers; the old ones' bind groups go with them.
    let shorter = Inputs {
        t: 20,
        video: Some(Video::Features(vec![0.1; 20 * cfg.feature_dim])),
        left: Some(vec![0.2; 20 * cfg.arm_dim]),
        right: Some(vec![-0.3; 20 * cfg.arm_dim]),
        speeds: Vec::new(),
    };
    s.run(&shorter).unwrap();
    let before = c.counters.snapshot();
    s.run(&shorter).unwrap();
    let d = c.counters.snapshot().since(&before);
    assert_eq!((d.buffers_created, d.bind_groups_created), (0, 0));
}

#[test]
fn a_recording_that_outgrows_the_parameter_blocks_drops_no_cached_bind_group() {
    // A device of its own, so that no other test's recorders share its parameter blocks.
    let c = Context::new(&ContextOptions::from_env()).unwrap();
    let a = c.upload("a", &[64], &vec![1.0; 64]).unwrap();
    let b = c.upload("b", &[64], &vec![3.0; 64]).unwrap();
    let out = c.zeros("out", &[64]).unwrap();
    let small = |c: &Context| {
        let mut rec = Recorder::new(c);
        mrgnet::kernels::elementwise::average(&mut rec, &a, &b, &out).unwrap();
        rec.finish_read(&[&out]).unwrap()
    };
    small(&c);
    // Far more dispatches than a first block holds: a bigger block is made for them.
    let before = c.counters.snapshot();
    let mut rec = Recorder::new(&c);
    for _ in 0..400 {
        mrgnet::kernels::elementwise::average(&mut rec, &a, &b, &out).unwrap();
    }
    rec.submit().unwrap();
    let grew = c.counters.snapshot().since(&before);
    assert_eq!(grew.buffers_created, 1, "one bigger parameter block");
    // The first recording again: its storage bind group is still cached, and a free block
    // fits its parameters.
    let before = c.counters.snapshot();
    assert_eq!(small(&c)[0].clone().into_f32().unwrap(), vec![2.0; 64]);
    let d = c.counters.snapshot().since(&before);
    assert_eq!((d.bind_groups_created, d.buffers_created), (0, 0));
}
