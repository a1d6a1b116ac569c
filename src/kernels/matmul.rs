//! Matrix multiply with fused bias and ReLU (`shaders/matmul.wgsl`): PyTorch `Linear`
//! (`y = x W^T + b`, W as `[out, in]`) and the plain `[K, N]` form.

use super::{
    cpu_block, dim, expect, f32_dims, gemm_tile, k_ranges, ITERATIONS_PER_DISPATCH, MATMUL,
};
use crate::error::{Error, Result};
use crate::gpu::context::KernelFamily;
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

/// Products of at most this many rows take `gemv` (an invocation per output), the rest the
/// tiled kernel: a zero-delay stream's head, LSTM input and graph messages have 1 to 3 rows (a
/// delayed stream's group of 8 takes the tiled kernel), and a 1 x 192 x 10 head ran 4.8 ms
/// tiled on a software adapter.
pub const GEMV_MAX_ROWS: usize = 4;
const GEMV_WG: u32 = 64;
/// K per dispatch of `gemv`, whose loop runs once per k and once more to end.
const GEMV_K_PER_DISPATCH: usize = ITERATIONS_PER_DISPATCH - 1;

crate::kernel_params! {
    /// `shaders/matmul.wgsl`'s parameters: `Y[m, n] = X[m, k] B`, over the part
    /// `k_begin..k_end` of K that this dispatch sums.
    pub struct MatmulParams { m, n, k, k_begin, k_end }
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
    let gemv = m <= GEMV_MAX_ROWS;
    let cpu = !gemv && rec.ctx().kernels == KernelFamily::Cpu;
    let entry = match (gemv, cpu) {
        (true, _) => "gemv",
        (false, true) => "main_cpu",
        (false, false) => "main",
    };
    let spec = KernelSpec::<MatmulParams>::new(&MATMUL, entry, BINDINGS);
    let spec = gemm_tile::apply(spec)
        .with_u32("GEMV_WG", GEMV_WG)
        .with_bool("TRANS_B", trans_b)
        .with_bool("HAS_BIAS", bias.is_some())
        .with_bool("RELU", relu);
    let unused = rec.ctx().unused().clone();
    let buffers = [x, w, bias.unwrap_or(&unused), out];
    let (grid, per) = if gemv {
        (
            grid_1d(rec.ctx(), groups(m * n, GEMV_WG))?,
            GEMV_K_PER_DISPATCH,
        )
    } else {
        // main_cpu: a workgroup of 8 x 1 blocks covers 128 columns x 16 rows.
        let (cols, rows) = match cpu {
            true => (8 * cpu_block::B, cpu_block::B),
            false => (gemm_tile::TN as usize, gemm_tile::TM as usize),
        };
        let grid = [dim(op, n.div_ceil(cols))?, dim(op, m.div_ceil(rows))?, 1];
        let per = if cpu {
            cpu_block::K_PER_DISPATCH
        } else {
            gemm_tile::K_PER_DISPATCH
        };
        (grid, per)
    };
    let mut params = MatmulParams {
        m: dim(op, m)?,
        n: dim(op, n)?,
        k: dim(op, k)?,
        ..Default::default()
    };
    for (begin, end) in k_ranges(k, per) {
        params.k_begin = dim(op, begin)?;
        params.k_end = dim(op, end)?;
        let work = if gemv {
            (2 * (m * n * (end - begin)) as u64).into()
        } else if cpu {
            cpu_block::work(1, m, n, end - begin)
        } else {
            gemm_tile::work(m, n, end - begin)
        };
        rec.dispatch(&spec, &params, &buffers, grid, work)?;
    }
    Ok(())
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
