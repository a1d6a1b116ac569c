//! Every kernel family against its CPU reference on seeded random inputs, over several shapes
//! including awkward ones (not multiples of the tile, T = 1, C = 13, batch 3, stride 2 on odd
//! sizes). Outputs are poisoned with NaN before each dispatch.

#[path = "../common/mod.rs"]
mod common;

use common::{assert_close, ctx, families, poisoned, poisoned_u32, TOL};
use mrgnet::kernels::conv::{self, ConvGeometry, TemporalPadding};
use mrgnet::kernels::lstm::{self, LstmWeights};
use mrgnet::kernels::rgcn::{self, Edge, RelGraph};
use mrgnet::kernels::{elementwise, head, layout, lstm_step, matmul, pool, stream, tcn};
use mrgnet::reference;
use mrgnet::rng::Rng;
use mrgnet::{Recorder, Tensor};

fn upload(name: &str, shape: &[usize], data: &[f32]) -> Tensor {
    ctx().upload(name, shape, data).unwrap()
}

/// The f32 outputs read back (u32 ones: `read_u32`).
fn read_all(rec: Recorder, outs: &[&Tensor]) -> Vec<Vec<f32>> {
    let back = rec.finish_read(outs).unwrap();
    back.into_iter().map(|d| d.into_f32().unwrap()).collect()
}

#[allow(clippy::type_complexity)]
fn run_lstm(
    c: &'static mrgnet::Context,
    t: usize,
    b: usize,
    i: usize,
    h: usize,
    x: &[f32],
    w: (&[f32], &[f32], &[f32], &[f32]),
) -> Vec<Vec<f32>> {
    let lw = LstmWeights::upload(c, "lstm", i, h, w.0, w.1, w.2, w.3).unwrap();
    let (gates, y, hn, cn) = (
        c.filled("gates", &[t, b, 4 * h], f32::NAN).unwrap(),
        c.filled("y", &[t, b, h], f32::NAN).unwrap(),
        c.filled("hn", &[b, h], f32::NAN).unwrap(),
        c.filled("cn", &[b, h], f32::NAN).unwrap(),
    );
    let mut rec = Recorder::new(c);
    lstm::lstm(
        &mut rec,
        &lw,
        &c.upload("x", &[t, b, i], x).unwrap(),
        &gates,
        &y,
        &hn,
        &cn,
    )
    .unwrap();
    read_all(rec, &[&y, &hn, &cn])
}

fn run_rgcn(
    graph: &RelGraph,
    x: &[f32],
    g: usize,
    fin: usize,
    w_all: &[f32],
    fout: usize,
    bias: Option<&[f32]>,
    relu: bool,
) -> Vec<f32> {
    let n = graph.nodes();
    let gb = graph.upload(ctx()).unwrap();
    let tb = bias.map(|b| upload("bias", &[fout], b));
    let msgs = poisoned("msgs", &[g * n, graph.relations() * fout]);
    let out = poisoned("y", &[g, n, fout]);
    let mut rec = Recorder::new(ctx());
    let tw = upload("w_all", &[fin, graph.relations() * fout], w_all);
    rgcn::rgcn_layer(
        &mut rec,
        &gb,
        &upload("x", &[g, n, fin], x),
        &tw,
        tb.as_ref(),
        relu,
        &msgs,
        &out,
    )
    .unwrap();
    read_all(rec, &[&out]).remove(0)
}

mod dense;
mod layouts;
mod recurrent_graph;
mod stream_steps;
