//! The kernel library: one module per WGSL file under `shaders/`. Each module owns its tile
//! constants, passes them to the shader as WGSL constants, computes its dispatch grid from the
//! same constants, checks shapes, and records into a [`crate::gpu::Recorder`]. Outputs are
//! passed in (destination style) so callers can reuse buffers and tests can poison them.

pub mod conv;
pub mod elementwise;
pub mod head;
pub mod layout;
pub mod lstm;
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
}

pub static CONV: Shader = shader!("conv");
pub static ELEMENTWISE: Shader = shader!("elementwise");
pub static HEAD: Shader = shader!("head");
pub static LAYOUT: Shader = shader!("layout");
pub static LSTM: Shader = shader!("lstm");
pub static MATMUL: Shader = shader!("matmul");
pub static POOL: Shader = shader!("pool");
pub static RGCN: Shader = shader!("rgcn");
pub static STREAM: Shader = shader!("stream");
pub static TCN: Shader = shader!("tcn");

/// Threads per workgroup of the one-thread-per-element kernels.
pub const ELEMENTWISE_WG: u32 = 256;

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
    const _: () = assert!(TM % WG_Y == 0 && TN % WG_X == 0);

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
