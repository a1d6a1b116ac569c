//! The recorder's promises, checked with the counters: everything recorded goes out in one
//! submit and comes back in one read-back; pipelines are compiled once per specialisation.

mod common;

use common::ctx;
use mrgnet::gpu::context::CounterSnapshot;
use mrgnet::kernels::{conv, head, tcn};
use mrgnet::Recorder;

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
        }
    }
}
