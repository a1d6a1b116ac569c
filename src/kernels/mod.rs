//! The kernel library: one module per WGSL file under `shaders/`. Each module owns its tile
//! constants, passes them to the shader as WGSL constants, computes its dispatch grid from the
//! same constants, checks shapes, and records into a [`crate::gpu::Recorder`]. Outputs are
//! passed in (destination style) so callers can reuse buffers and tests can poison them.

pub mod conv;
pub mod elementwise;
pub mod graph_step;
pub mod head;
pub mod layout;
pub mod lstm;
pub mod lstm_step;
pub mod matmul;
pub mod pool;
pub mod rgcn;
pub mod stream;
pub mod tcn;

use crate::gpu::tensor::DType;
use crate::gpu::Shader;

macro_rules! shader {
    ($name:literal) => {
        Shader {
            name: $name,
            source: include_str!(concat!("../../shaders/", $name, ".wgsl")),
        }
    };
    // A kernel whose functions another file shares: that file comes first.
    ($name:literal after $shared:literal) => {
        Shader {
            name: $name,
            source: concat!(
                include_str!(concat!("../../shaders/", $shared, ".wgsl")),
                include_str!(concat!("../../shaders/", $name, ".wgsl"))
            ),
        }
    };
}

pub static CONV: Shader = shader!("conv");
pub static ELEMENTWISE: Shader = shader!("elementwise");
pub static GRAPH_STEP: Shader = shader!("graph_step");
pub static HEAD: Shader = shader!("head");
pub static LAYOUT: Shader = shader!("layout");
pub static LSTM: Shader = shader!("lstm" after "gates");
pub static LSTM_STEP: Shader = shader!("lstm_step" after "gates");
pub static MATMUL: Shader = shader!("matmul");
pub static POOL: Shader = shader!("pool");
pub static RGCN: Shader = shader!("rgcn");
pub static STREAM: Shader = shader!("stream");
pub static TCN: Shader = shader!("tcn");

/// Threads per workgroup of the one-thread-per-element kernels.
pub const ELEMENTWISE_WG: u32 = 256;

/// Loop iterations one invocation may run per dispatch. Drivers bound how long a single
/// invocation runs: lavapipe silently ends an invocation after 65,535 loop iterations, all its
/// loops together, each loop's final test counted (a 1 x K x 1 product was right at K = 65,000
/// and wrong at 65,600; the tiled one, 28 iterations per step of TK along K, right at K =
/// 36,000 and wrong at 40,000), and Windows resets a GPU whose dispatch takes over ~2 s. A
/// quarter of what lavapipe allows leaves a margin. Kernels whose loops grow with the input
/// split their work into dispatches under it (the LSTM's steps, the GEMMs' K).
pub const ITERATIONS_PER_DISPATCH: usize = 16_384;

/// Refuse a kernel whose workgroup arrays, `bytes` of them, are over the device's workgroup
/// memory; `what` names the size that makes them.
pub(crate) fn within_workgroup_memory(
    ctx: &crate::gpu::Context,
    bytes: u64,
    what: &str,
) -> crate::Result<()> {
    let limit = ctx.limits.max_compute_workgroup_storage_size as u64;
    match bytes > limit {
        true => Err(crate::Error::TooLarge {
            what: what.to_string(),
            size: bytes,
            limit,
            limit_name: "max_compute_workgroup_storage_size",
        }),
        false => Ok(()),
    }
}

/// Refuse work whose invocations would each run `iterations` loop iterations, past what a
/// dispatch may (a driver would end them part way, leaving wrong outputs); `what` names its
/// size. For the kernels whose loops grow with a size no shipped model comes near.
pub(crate) fn within_budget(op: &'static str, iterations: usize, what: &str) -> crate::Result<()> {
    if iterations > ITERATIONS_PER_DISPATCH {
        return Err(crate::Error::shape(
            op,
            format!(
                "{what}: one invocation would run {iterations} loop iterations, over the \
                 {ITERATIONS_PER_DISPATCH} a dispatch may run"
            ),
        ));
    }
    Ok(())
}

/// The `(begin, end)` ranges that split `k` into pieces of at most `per`; one empty range
/// where `k` is 0, so that the output is still written.
pub(crate) fn k_ranges(k: usize, per: usize) -> impl Iterator<Item = (usize, usize)> {
    (0..k.max(1))
        .step_by(per)
        .map(move |begin| (begin, (begin + per).min(k)))
}

/// The register-blocked GEMM tiling shared by matmul and conv: a TM x TN output tile per
/// workgroup of WG_X x WG_Y threads, each thread computing RM x RN outputs, stepping TK along K.
pub(crate) mod gemm_tile {
    pub const TM: u32 = 64;
    pub const TN: u32 = 64;
    pub const TK: u32 = 16;
    pub const WG_X: u32 = 16;
    pub const WG_Y: u32 = 16;
    pub const RM: u32 = TM / WG_Y;
    pub const RN: u32 = TN / WG_X;
    const _: () = assert!(TM.is_multiple_of(WG_Y) && TN.is_multiple_of(WG_X));

    /// Loop iterations of one invocation per step of TK along K, each loop's final test
    /// counted: the step, its loads of the TM x TK and TN x TK tiles over the workgroup's
    /// threads, and its TK rows of multiply-adds (the RM x RN loops inside have constant
    /// bounds and are unrolled). 28 with these tiles, which fits lavapipe's cut (somewhere
    /// between 26 and 29 per step: right at K = 36,000, wrong at 40,000).
    pub const ITERATIONS_PER_K_STEP: usize = (1
        + ((TM * TK).div_ceil(WG_X * WG_Y) + 1)
        + ((TN * TK).div_ceil(WG_X * WG_Y) + 1)
        + (TK + 1)) as usize;

    /// K per dispatch of the tiled kernels (a multiple of TK, so that no tile spans two):
    /// a longer K is summed over several dispatches, each adding to what the last left.
    pub const K_PER_DISPATCH: usize =
        super::ITERATIONS_PER_DISPATCH / ITERATIONS_PER_K_STEP * TK as usize;
    // The shipped models' longest K, ResNet-18's 512 x 3 x 3, takes one dispatch.
    const _: () = assert!(K_PER_DISPATCH >= 512 * 3 * 3);

    /// FLOPs of an M x N x K GEMM: necessary, and executed over whole tiles.
    pub fn work(m: usize, n: usize, k: usize) -> crate::gpu::recorder::Work {
        let up = |v: usize, t: u32| (v as u64).div_ceil(t as u64) * t as u64;
        crate::gpu::recorder::Work {
            necessary: 2 * (m * n * k) as u64,
            executed: 2 * up(m, TM) * up(n, TN) * up(k, TK),
        }
    }

    pub fn apply<P: crate::gpu::KernelParams>(
        spec: crate::gpu::KernelSpec<P>,
    ) -> crate::gpu::KernelSpec<P> {
        spec.with_u32("TM", TM)
            .with_u32("TN", TN)
            .with_u32("TK", TK)
            .with_u32("WG_X", WG_X)
            .with_u32("WG_Y", WG_Y)
            .with_u32("RM", RM)
            .with_u32("RN", RN)
    }
}

/// The register-blocked family for software adapters (`KernelFamily::Cpu`): `main_cpu` in
/// matmul.wgsl and `conv_cpu` in conv.wgsl compute a 16 x 16 block of outputs per invocation in
/// 16 named 4 x 4 blocks, with one loop iteration per k.
pub(crate) mod cpu_block {
    /// Outputs per invocation along each side.
    pub const B: usize = 16;

    /// K per dispatch: one loop iteration per k, less a margin for the 16 stores of 4 x 4.
    pub const K_PER_DISPATCH: usize = super::ITERATIONS_PER_DISPATCH - 512;

    /// FLOPs of `rows` independent M x N x K GEMMs: necessary, and executed over whole blocks.
    pub fn work(rows: usize, m: usize, n: usize, k: usize) -> crate::gpu::recorder::Work {
        let up = |v: usize| (v as u64).div_ceil(B as u64) * B as u64;
        crate::gpu::recorder::Work {
            necessary: 2 * (rows * m * n * k) as u64,
            executed: 2 * rows as u64 * up(m) * up(n) * k as u64,
        }
    }
}

/// Check a tensor is f32 with exactly `shape`.
pub(crate) fn expect(op: &'static str, t: &crate::Tensor, shape: &[usize]) -> crate::Result<()> {
    t.expect_dtype(op, DType::F32)?;
    t.expect_shape(op, shape)
}

/// An f32 tensor's dimensions, refusing another rank or element type.
pub(crate) fn f32_dims<const R: usize>(
    op: &'static str,
    t: &crate::Tensor,
) -> crate::Result<[usize; R]> {
    t.expect_dtype(op, DType::F32)?;
    t.dims::<R>(op)
}

/// Check a tensor is u32 (indices) with exactly `shape`.
pub(crate) fn expect_u32(
    op: &'static str,
    t: &crate::Tensor,
    shape: &[usize],
) -> crate::Result<()> {
    t.expect_dtype(op, DType::U32)?;
    t.expect_shape(op, shape)
}

/// Convert a dimension to the u32 the shaders take, refusing what does not fit.
pub(crate) fn dim(op: &'static str, v: usize) -> crate::Result<u32> {
    u32::try_from(v).map_err(|_| crate::Error::shape(op, format!("dimension {v} exceeds u32")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn k_splits_into_ranges_under_the_budget_and_an_empty_k_into_one() {
        let ranges = |k, per| k_ranges(k, per).collect::<Vec<_>>();
        assert_eq!(ranges(10, 4), [(0, 4), (4, 8), (8, 10)]);
        assert_eq!(ranges(8, 4), [(0, 4), (4, 8)]);
        assert_eq!(ranges(3, 4), [(0, 3)]);
        assert_eq!(ranges(0, 4), [(0, 0)]);
        assert_eq!(gemm_tile::K_PER_DISPATCH, 9360);
    }
}
