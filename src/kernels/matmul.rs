//! Matrix multiply with fused bias and ReLU (`shaders/matmul.wgsl`): PyTorch `Linear`
//! (`y = x W^T + b`, W as `[out, in]`) and the plain `[K, N]` form.

use super::{dim, expect, f32_dims, gemm_tile, MATMUL};
use crate::error::{Error, Result};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/matmul.wgsl`'s parameters: `Y[m, n] = X[m, k] B`.
    pub struct MatmulParams { m, n, k }
}

const BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::Read),
    (3, Binding::Read),
    (4, Binding::ReadWrite),
];

fn run(
    rec: &mut Recorder,
    x: &Tensor,
    w: &Tensor,
    trans_b: bool,
    bias: Option<&Tensor>,
    relu: bool,
    out: &Tensor,
    op: &'static str,
) -> Result<()> {
    let [m, k] = f32_dims::<2>(op, x)?;
    let [w0, w1] = f32_dims::<2>(op, w)?;
    let (wk, n) = if trans_b { (w1, w0) } else { (w0, w1) };
    if wk != k {
        return Err(Error::shape(
            op,
            format!(
                "'{}' {:?} and '{}' {:?} disagree on the inner size",
                x.name(),
                x.shape(),
                w.name(),
                w.shape()
            ),
        ));
    }
    if let Some(b) = bias {
        expect(op, b, &[n])?;
    }
    expect(op, out, &[m, n])?;
    let spec = gemm_tile::apply(KernelSpec::<MatmulParams>::new(&MATMUL, "main", BINDINGS))
        .with_bool("TRANS_B", trans_b)
        .with_bool("HAS_BIAS", bias.is_some())
        .with_bool("RELU", relu);
    let unused = rec.ctx().unused().clone();
    let grid = [
        dim(op, (n as u64).div_ceil(gemm_tile::TN as u64) as usize)?,
        dim(op, (m as u64).div_ceil(gemm_tile::TM as u64) as usize)?,
        1,
    ];
    let params = MatmulParams {
        m: dim(op, m)?,
        n: dim(op, n)?,
        k: dim(op, k)?,
    };
    rec.dispatch(
        &spec,
        &params,
        &[x, w, bias.unwrap_or(&unused), out],
        grid,
        gemm_tile::work(m, n, k),
    )
}

/// `out[M, N] = x[M, K] W^T (+ bias) (ReLU)`, with `W` a `[N, K]` Linear weight.
pub fn linear(
    rec: &mut Recorder,
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    relu: bool,
    out: &Tensor,
) -> Result<()> {
    run(rec, x, w, true, bias, relu, out, "linear")
}

/// `out[M, N] = a[M, K] b[K, N] (+ bias) (ReLU)`.
pub fn matmul(
    rec: &mut Recorder,
    a: &Tensor,
    b: &Tensor,
    bias: Option<&Tensor>,
    relu: bool,
    out: &Tensor,
) -> Result<()> {
    run(rec, a, b, false, bias, relu, out, "matmul")
}
