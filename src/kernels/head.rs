//! The classifier's tail (`shaders/head.wgsl`): row softmax and argmax, fused; an ensemble's
//! logits from its members'.

use super::{dim, expect, expect_u32, f32_dims, within_budget, ELEMENTWISE_WG, HEAD};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/head.wgsl`'s parameters.
    pub struct HeadParams { rows, cols, members }
}

const BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::ReadWrite),
    (3, Binding::ReadWrite),
];
const STATS_BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (4, Binding::ReadWrite)];
const ENSEMBLE_BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::ReadWrite),
    (4, Binding::ReadWrite),
];

/// Loop iterations of one `softmax_argmax` invocation (a row of `c` classes: its max, its sum,
/// its outputs), each loop's final test counted.
pub fn softmax_iterations(c: usize) -> usize {
    3 * c + 2
}

/// Loop iterations of one `member_stats` invocation (one member's `c` logits of a row: their
/// max, their sum). `ensemble_logits` then loops over the members only.
pub fn member_stats_iterations(c: usize) -> usize {
    2 * c + 1
}

/// `logits [R, C]` -> `probs [R, C]` (softmax per row) and `labels [R]` (u32 argmax per row,
/// first maximum on ties).
pub fn softmax_argmax(
    rec: &mut Recorder,
    logits: &Tensor,
    probs: &Tensor,
    labels: &Tensor,
) -> Result<()> {
    let op = "softmax_argmax";
    let [r, c] = f32_dims::<2>(op, logits)?;
    expect(op, probs, &[r, c])?;
    expect_u32(op, labels, &[r])?;
    within_budget(op, softmax_iterations(c), &format!("a head of {c} classes"))?;
    let p = HeadParams {
        rows: dim(op, r)?,
        cols: dim(op, c)?,
        members: 1,
    };
    launch(
        rec,
        op,
        BINDINGS,
        &p,
        r,
        &[logits, probs, labels],
        4 * r * c,
    )
}

/// `threads` invocations of `op`, one per row or per output; `bytes` is the work's memory
/// traffic, for the counters.
fn launch(
    rec: &mut Recorder,
    op: &'static str,
    bindings: &'static [(u32, Binding)],
    p: &HeadParams,
    threads: usize,
    tensors: &[&Tensor],
    bytes: usize,
) -> Result<()> {
    let spec = KernelSpec::<HeadParams>::new(&HEAD, op, bindings).with_u32("WG", ELEMENTWISE_WG);
    let grid = grid_1d(rec.ctx(), groups(threads, ELEMENTWISE_WG))?;
    rec.dispatch(&spec, p, tensors, grid, bytes as u64)
}

/// `members [R, K * C]`, each row the K members' logits side by side, -> `out [R, C]`: the log
/// of the members' mean class probabilities (an ensemble's logits: their softmax is that mean).
/// `stats [R, 2K]` is scratch: each member's max and log-sum-exp per row.
pub fn ensemble_logits(
    rec: &mut Recorder,
    members: &Tensor,
    k: usize,
    stats: &Tensor,
    out: &Tensor,
) -> Result<()> {
    let op = "ensemble_logits";
    let [r, width] = f32_dims::<2>(op, members)?;
    let c = out.shape().get(1).copied().unwrap_or(0);
    if k == 0 || c == 0 || width != k * c {
        return Err(Error::shape(
            op,
            format!("{width} member columns for {k} members of {c} classes"),
        ));
    }
    expect(op, out, &[r, c])?;
    expect(op, stats, &[r, 2 * k])?;
    within_budget(
        op,
        member_stats_iterations(c),
        &format!("an ensemble's members of {c} classes"),
    )?;
    let p = HeadParams {
        rows: dim(op, r)?,
        cols: dim(op, c)?,
        members: dim(op, k)?,
    };
    launch(
        rec,
        "member_stats",
        STATS_BINDINGS,
        &p,
        r * k,
        &[members, stats],
        4 * r * width,
    )?;
    launch(
        rec,
        op,
        ENSEMBLE_BINDINGS,
        &p,
        r * c,
        &[members, out, stats],
        4 * r * width,
    )
}
