//! 2-D max-pool and global average pool (`shaders/pool.wgsl`), NCHW.

use super::{dim, expect, f32_dims, within_budget, ELEMENTWISE_WG, POOL};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/pool.wgsl`'s parameters: `planes = batch * channels` of `h x w`; the max-pool
    /// also reads its output size, window `k`, stride `s` and padding.
    pub struct PoolParams { planes, h, w, oh, ow, k, s, pad }
}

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
    let [b, c, h, w] = f32_dims::<4>(op, input)?;
    let (Some(oh), Some(ow)) = (max_pool_out(h, k, s, pad), max_pool_out(w, k, s, pad)) else {
        return Err(Error::shape(
            op,
            format!("window {k}, stride {s}, padding {pad} does not fit input {h}x{w}"),
        ));
    };
    expect(op, out, &[b, c, oh, ow])?;
    within_budget(
        op,
        (k + 1) * (k + 1),
        &format!("a max-pool window of {k}x{k}"),
    )?;
    let spec =
        KernelSpec::<PoolParams>::new(&POOL, "max_pool", BINDINGS).with_u32("WG", ELEMENTWISE_WG);
    let params = PoolParams {
        planes: dim(op, b * c)?,
        h: dim(op, h)?,
        w: dim(op, w)?,
        oh: dim(op, oh)?,
        ow: dim(op, ow)?,
        k: dim(op, k)?,
        s: dim(op, s)?,
        pad: dim(op, pad)?,
    };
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
    let [b, c, h, w] = f32_dims::<4>(op, input)?;
    expect(op, out, &[b, c])?;
    within_budget(op, h * w + 1, &format!("an average over a {h}x{w} plane"))?;
    let spec = KernelSpec::<PoolParams>::new(&POOL, "global_avg_pool", BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG);
    let params = PoolParams {
        planes: dim(op, b * c)?,
        h: dim(op, h)?,
        w: dim(op, w)?,
        ..Default::default()
    };
    let grid = grid_1d(rec.ctx(), groups(b * c, ELEMENTWISE_WG))?;
    rec.dispatch(&spec, &params, &[input, out], grid, input.len() as u64)
}
