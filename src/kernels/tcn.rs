//! The ED-TCN's small ops on `[B, C, T]` (`shaders/tcn.wgsl`): Lea's channel normalisation,
//! max-pool over time, nearest upsampling over time.

use super::{dim, expect, ELEMENTWISE_WG, TCN};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

const BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (2, Binding::ReadWrite)];

/// The constant Lea's normalisation adds to the per-step maximum.
pub const CHANNEL_NORM_EPS: f32 = 1e-5;

fn spec(entry: &'static str) -> KernelSpec {
    KernelSpec::new(&TCN, entry, BINDINGS).with_u32("WG", ELEMENTWISE_WG)
}

/// `y[b, :, t] = relu(x[b, :, t]) / (max_c relu(x[b, c, t]) + 1e-5)`.
pub fn channel_norm(rec: &mut Recorder, input: &Tensor, out: &Tensor) -> Result<()> {
    let op = "channel_norm";
    let [b, c, t] = input.dims::<3>(op)?;
    expect(op, out, &[b, c, t])?;
    let params = [dim(op, b)?, dim(op, c)?, dim(op, t)?, dim(op, t)?, 1];
    let grid = grid_1d(rec.ctx(), groups(b * t, ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec("channel_norm"),
        &params,
        &[input, out],
        grid,
        3 * input.len() as u64,
    )
}

/// `[B, C, T]` -> `[B, C, T / factor]` (floor), the max of each window.
pub fn max_pool_time(
    rec: &mut Recorder,
    input: &Tensor,
    factor: usize,
    out: &Tensor,
) -> Result<()> {
    let op = "max_pool_time";
    let [b, c, t] = input.dims::<3>(op)?;
    if factor == 0 || t / factor == 0 {
        return Err(Error::shape(
            op,
            format!("cannot pool {t} time steps by {factor}"),
        ));
    }
    expect(op, out, &[b, c, t / factor])?;
    let params = [
        dim(op, b)?,
        dim(op, c)?,
        dim(op, t)?,
        dim(op, t / factor)?,
        dim(op, factor)?,
    ];
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec("max_pool_time"),
        &params,
        &[input, out],
        grid,
        (out.len() * factor) as u64,
    )
}

/// `[B, C, T]` -> `[B, C, T * factor]`, each step repeated.
pub fn upsample_time(
    rec: &mut Recorder,
    input: &Tensor,
    factor: usize,
    out: &Tensor,
) -> Result<()> {
    let op = "upsample_time";
    let [b, c, t] = input.dims::<3>(op)?;
    if factor == 0 {
        return Err(Error::shape(op, "factor must be at least 1"));
    }
    expect(op, out, &[b, c, t * factor])?;
    let params = [
        dim(op, b)?,
        dim(op, c)?,
        dim(op, t)?,
        dim(op, t * factor)?,
        dim(op, factor)?,
    ];
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(&spec("upsample_time"), &params, &[input, out], grid, 0)
}
