//! 2-D max-pool and global average pool (`shaders/pool.wgsl`), NCHW.

use super::{dim, expect, ELEMENTWISE_WG, POOL};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

const BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (2, Binding::ReadWrite)];

/// Output size of a max-pool (PyTorch's floor mode).
pub fn max_pool_out(n: usize, k: usize, s: usize, pad: usize) -> Option<usize> {
    if s == 0 || pad * 2 > k {
        return None;
    }
    (n + 2 * pad).checked_sub(k).map(|v| v / s + 1)
}

/// `[B, C, H, W]` -> `[B, C, OH, OW]`, window k, stride s, padding `pad` (ResNet: 3, 2, 1).
pub fn max_pool2d(
    rec: &mut Recorder,
    input: &Tensor,
    k: usize,
    s: usize,
    pad: usize,
    out: &Tensor,
) -> Result<()> {
    let op = "max_pool2d";
    let [b, c, h, w] = input.dims::<4>(op)?;
    let (Some(oh), Some(ow)) = (max_pool_out(h, k, s, pad), max_pool_out(w, k, s, pad)) else {
        return Err(Error::shape(
            op,
            format!("window {k}, stride {s}, padding {pad} does not fit input {h}x{w}"),
        ));
    };
    expect(op, out, &[b, c, oh, ow])?;
    let spec = KernelSpec::new(&POOL, "max_pool", BINDINGS).with_u32("WG", ELEMENTWISE_WG);
    let params = [b * c, h, w, oh, ow, k, s, pad].map(|v| dim(op, v));
    let params: Vec<u32> = params.into_iter().collect::<Result<_>>()?;
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &params,
        &[input, out],
        grid,
        (out.len() * k * k) as u64,
    )
}

/// `[B, C, H, W]` -> `[B, C]`, the mean over each plane.
pub fn global_avg_pool(rec: &mut Recorder, input: &Tensor, out: &Tensor) -> Result<()> {
    let op = "global_avg_pool";
    let [b, c, h, w] = input.dims::<4>(op)?;
    expect(op, out, &[b, c])?;
    let spec = KernelSpec::new(&POOL, "global_avg_pool", BINDINGS).with_u32("WG", ELEMENTWISE_WG);
    let params = [dim(op, b * c)?, dim(op, h)?, dim(op, w)?, 0, 0, 0, 0, 0];
    let grid = grid_1d(rec.ctx(), groups(b * c, ELEMENTWISE_WG))?;
    rec.dispatch(&spec, &params, &[input, out], grid, input.len() as u64)
}
