//! Element-wise arithmetic (`shaders/elementwise.wgsl`).

use super::{dim, ELEMENTWISE, ELEMENTWISE_WG};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::tensor::DType;
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/elementwise.wgsl`'s parameters: the element count.
    pub struct ElementwiseParams { n }
}

const BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::Read),
    (3, Binding::ReadWrite),
];

/// `out = (a + b) / 2`; the three must have the same number of elements.
pub fn average(rec: &mut Recorder, a: &Tensor, b: &Tensor, out: &Tensor) -> Result<()> {
    let op = "average";
    for t in [a, b, out] {
        t.expect_dtype(op, DType::F32)?;
    }
    if a.len() != b.len() || a.len() != out.len() {
        return Err(Error::shape(
            op,
            format!(
                "'{}' {:?}, '{}' {:?} and '{}' {:?} differ in size",
                a.name(),
                a.shape(),
                b.name(),
                b.shape(),
                out.name(),
                out.shape()
            ),
        ));
    }
    let spec = KernelSpec::<ElementwiseParams>::new(&ELEMENTWISE, "average", BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG);
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &ElementwiseParams {
            n: dim(op, out.len())?,
        },
        &[a, b, out],
        grid,
        out.len() as u64,
    )
}
