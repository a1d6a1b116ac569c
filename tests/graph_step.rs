//! The stream's tail kernel (`kernels::graph_step`): each row's graph layers and head with its
//! member's weights, against the plain references of the layers and the head, on random data,
//! outputs poisoned with NaN.

mod common;

use common::{assert_close, families, TOL};
use mrgnet::kernels::graph_step::{self, MemberTail};
use mrgnet::kernels::rgcn::{Edge, RelGraph};
use mrgnet::reference;
use mrgnet::rng::Rng;
use mrgnet::Recorder;

/// One member's random weights: per layer `w_all [H, R * H]` and bias `[H]`, then the head.
struct Weights {
    layers: Vec<(Vec<f32>, Vec<f32>)>,
    fc_w: Vec<f32>,
    fc_b: Vec<f32>,
}

/// The reference: each layer `rgcn_layer` with ReLU, then `x fc_w^T + fc_b`.
fn want(
    graph: Option<&RelGraph>,
    w: &Weights,
    x: &[f32],
    n: usize,
    h: usize,
    c: usize,
) -> Vec<f32> {
    let mut cur = x.to_vec();
    for (w_all, bias) in &w.layers {
        cur = reference::rgcn_layer(
            graph.expect("layers need a graph"),
            &cur,
            1,
            h,
            w_all,
            h,
            Some(bias),
            true,
        );
    }
    reference::matmul(&cur, 1, n * h, &w.fc_w, c, true, Some(&w.fc_b), false)
}

#[test]
fn graph_head_step_matches_the_layers_and_head_of_each_rows_member() {
    let mut rng = Rng::new(21);
    let e = |src, dst, rel| Edge { src, dst, rel };
    // 4 nodes, 2 relations, node 3 without in-edges, node 2 with three.
    let other = RelGraph::new(
        4,
        2,
        vec![e(0, 1, 0), e(1, 2, 0), e(3, 2, 0), e(2, 0, 1), e(0, 2, 1)],
    )
    .unwrap();
    // (graph, nodes, hidden, classes, layers, members, rows per member): MRG-Net's graph at the
    // shipped size for an ensemble of 3 with 2 rows each; a hidden size past one workgroup's
    // threads; a graph-less head (Pure-Kin's 2 arm nodes); more classes than threads.
    let cases = [
        (Some(RelGraph::mrg_net()), 3, 64, 10, 2, 3, 2),
        (Some(other), 4, 70, 5, 1, 2, 3),
        (None, 2, 64, 10, 0, 3, 1),
        (None, 1, 9, 70, 0, 1, 4),
    ];
    for (graph, n, h, c, layers, members, per) in cases {
        let rels = graph.as_ref().map_or(0, |g| g.relations());
        let ws: Vec<Weights> = (0..members)
            .map(|_| Weights {
                layers: (0..layers)
                    .map(|_| (rng.vec_scaled(h * rels * h, 0.2), rng.vec(h)))
                    .collect(),
                fc_w: rng.vec_scaled(c * n * h, 0.2),
                fc_b: rng.vec(c),
            })
            .collect();
        let feat = rng.vec(members * per * n * h);
        for ctx in families() {
            let what = format!(
                "{}: {n} nodes of {h}, {layers} layers, {members} members",
                ctx.kernels.name()
            );
            let up = |name: &str, shape: &[usize], v: &[f32]| ctx.upload(name, shape, v).unwrap();
            let tensors: Vec<_> = (ws.iter())
                .map(|w| {
                    let layers: Vec<_> = (w.layers.iter())
                        .map(|(a, b)| (up("w_all", &[h, rels * h], a), up("bias", &[h], b)))
                        .collect();
                    (
                        layers,
                        up("fc_w", &[c, n * h], &w.fc_w),
                        up("fc_b", &[c], &w.fc_b),
                    )
                })
                .collect();
            let tails: Vec<MemberTail> = (tensors.iter())
                .map(|(layers, fc_w, fc_b)| MemberTail {
                    layers: layers.iter().map(|(a, b)| (a, b)).collect(),
                    fc_w,
                    fc_b,
                })
                .collect();
            let buffers = graph.as_ref().map(|g| g.upload(ctx).unwrap());
            let mut rec = Recorder::new(ctx);
            let tail =
                graph_step::step_tail(&mut rec, buffers.as_ref(), n, &tails, "tail").unwrap();
            let out = ctx.filled("out", &[per, members * c], f32::NAN).unwrap();
            let x = up("feat", &[members * per, n * h], &feat);
            graph_step::graph_head_step(&mut rec, &tail, &x, &out).unwrap();
            let got = rec
                .finish_read(&[&out])
                .unwrap()
                .remove(0)
                .into_f32()
                .unwrap();
            for (m, w) in ws.iter().enumerate() {
                for t in 0..per {
                    let row = m * per + t;
                    let x = &feat[row * n * h..(row + 1) * n * h];
                    let at = (t * members + m) * c;
                    assert_close(
                        &format!("{what}: member {m}, row {t}"),
                        &got[at..at + c],
                        &want(graph.as_ref(), w, x, n, h, c),
                        TOL,
                    );
                }
            }
        }
    }
}

#[test]
fn a_tail_that_does_not_fit_its_rows_is_refused() {
    let ctx = common::ctx();
    let up = |name: &str, shape: &[usize]| ctx.zeros(name, shape).unwrap();
    let (fc_w, fc_b) = (up("fc_w", &[10, 128]), up("fc_b", &[10]));
    let tails = [MemberTail {
        layers: Vec::new(),
        fc_w: &fc_w,
        fc_b: &fc_b,
    }; 1];
    let mut rec = Recorder::new(ctx);
    let e = graph_step::step_tail(&mut rec, None, 3, &tails, "tail")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("'tail': a head over 128 values does not fit 3 nodes"),
        "{e}"
    );
    let tail = graph_step::step_tail(&mut rec, None, 2, &tails, "tail").unwrap();
    let e = graph_step::graph_head_step(
        &mut rec,
        &tail,
        &up("feat", &[4, 100]),
        &up("out", &[4, 10]),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("'feat' [4, 100] is not 1 members' rows of 128 values"),
        "{e}"
    );
}
