//! The classifier's tail (`shaders/head.wgsl`): row softmax and argmax, fused.

use super::{dim, expect, expect_u32, f32_dims, ELEMENTWISE_WG, HEAD};
use crate::error::Result;
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/head.wgsl`'s parameters.
    pub struct HeadParams { rows, cols }
}

const BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::ReadWrite),
    (3, Binding::ReadWrite),
];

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
    let spec = KernelSpec::<HeadParams>::new(&HEAD, "softmax_argmax", BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG);
    let grid = grid_1d(rec.ctx(), groups(r, ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &HeadParams {
            rows: dim(op, r)?,
            cols: dim(op, c)?,
        },
        &[logits, probs, labels],
        grid,
        (4 * r * c) as u64,
    )
}
