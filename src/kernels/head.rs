//! The classifier's tail (`shaders/head.wgsl`): row softmax and argmax, fused.

use super::{dim, expect, ELEMENTWISE_WG, HEAD};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::tensor::DType;
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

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
    let [r, c] = logits.dims::<2>(op)?;
    expect(op, probs, &[r, c])?;
    expect(op, labels, &[r])?;
    if labels.dtype() != DType::U32 {
        return Err(Error::shape(
            op,
            format!("labels '{}' must be a u32 tensor", labels.name()),
        ));
    }
    let spec = KernelSpec::new(&HEAD, "softmax_argmax", BINDINGS).with_u32("WG", ELEMENTWISE_WG);
    let grid = grid_1d(rec.ctx(), groups(r, ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &[dim(op, r)?, dim(op, c)?],
        &[logits, probs, labels],
        grid,
        (4 * r * c) as u64,
    )
}
