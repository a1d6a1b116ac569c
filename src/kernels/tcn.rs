//! The ED-TCN's small ops on `[B, C, T]` (`shaders/tcn.wgsl`): Lea's channel normalisation,
//! max-pool over time (ceil mode), nearest upsampling over time to an explicit length.

use super::{dim, expect, ELEMENTWISE_WG, TCN};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

const BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (2, Binding::ReadWrite)];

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

/// `[B, C, T]` -> `[B, C, ceil(T / factor)]`, the max of each window (the last may be partial).
pub fn max_pool_time(
    rec: &mut Recorder,
    input: &Tensor,
    factor: usize,
    out: &Tensor,
) -> Result<()> {
    let op = "max_pool_time";
    let [b, c, t] = input.dims::<3>(op)?;
    if factor == 0 {
        return Err(Error::shape(op, "factor must be at least 1"));
    }
    let t_out = t.div_ceil(factor);
    expect(op, out, &[b, c, t_out])?;
    let params = [
        dim(op, b)?,
        dim(op, c)?,
        dim(op, t)?,
        dim(op, t_out)?,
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

/// `[B, C, T]` -> `[B, C, T_out]`: output step `t` is input step `t / factor`. `T_out` is the
/// output's length, any with `ceil(T_out / factor) == T` (at most `T * factor`): the decoder
/// upsamples to the next level's real length.
pub fn upsample_time(
    rec: &mut Recorder,
    input: &Tensor,
    factor: usize,
    out: &Tensor,
) -> Result<()> {
    let op = "upsample_time";
    let [b, c, t] = input.dims::<3>(op)?;
    let [ob, oc, t_out] = out.dims::<3>(op)?;
    if factor == 0 || ob != b || oc != c || t_out.div_ceil(factor) != t {
        return Err(Error::shape(
            op,
            format!(
                "cannot upsample '{}' {:?} by {factor} into '{}' {:?}",
                input.name(),
                input.shape(),
                out.name(),
                out.shape()
            ),
        ));
    }
    let params = [
        dim(op, b)?,
        dim(op, c)?,
        dim(op, t)?,
        dim(op, t_out)?,
        dim(op, factor)?,
    ];
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(&spec("upsample_time"), &params, &[input, out], grid, 0)
}
