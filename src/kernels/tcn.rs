//! The ED-TCN's small ops on `[B, C, T]` (`shaders/tcn.wgsl`): Lea's channel normalisation,
//! max-pool over time (ceil mode), nearest upsampling over time to an explicit length.

use super::{dim, expect, f32_dims, within_budget, ELEMENTWISE_WG, TCN};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/tcn.wgsl`'s parameters on `[batch, c, t]` tensors: input and output lengths and
    /// the pooling or upsampling factor.
    pub struct TcnParams { batch, c, t_in, t_out, factor, shift }
}

const BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (2, Binding::ReadWrite)];

fn spec(entry: &'static str) -> KernelSpec<TcnParams> {
    KernelSpec::<TcnParams>::new(&TCN, entry, BINDINGS).with_u32("WG", ELEMENTWISE_WG)
}

/// `y[b, :, t] = relu(x[b, :, t]) / (max_c relu(x[b, c, t]) + 1e-5)`.
pub fn channel_norm(rec: &mut Recorder, input: &Tensor, out: &Tensor) -> Result<()> {
    let op = "channel_norm";
    let [b, c, t] = f32_dims::<3>(op, input)?;
    expect(op, out, &[b, c, t])?;
    // Its two loops over the channels.
    within_budget(
        op,
        2 * c + 2,
        &format!("a channel normalisation over {c} channels"),
    )?;
    let params = TcnParams {
        batch: dim(op, b)?,
        c: dim(op, c)?,
        t_in: dim(op, t)?,
        t_out: dim(op, t)?,
        ..Default::default()
    };
    let grid = grid_1d(rec.ctx(), groups(b * t, ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec("channel_norm"),
        &params,
        &[input, out],
        grid,
        3 * input.len() as u64,
    )
}

/// `[B, C, T]` -> `[B, C, ceil(T / factor)]`, the max of each window. Window i starts at
/// `i * factor - shift`, clipped to the input (the first or last may be partial): shift 0
/// pools steps (2i, 2i + 1), shift 1 pools (2i - 1, 2i), which a zero-delay causal model needs.
pub fn max_pool_time(
    rec: &mut Recorder,
    input: &Tensor,
    factor: usize,
    shift: usize,
    out: &Tensor,
) -> Result<()> {
    let op = "max_pool_time";
    let [b, c, t] = f32_dims::<3>(op, input)?;
    if factor == 0 || shift >= factor {
        return Err(Error::shape(
            op,
            format!("factor {factor} must be at least 1 and more than the shift {shift}"),
        ));
    }
    let t_out = t.div_ceil(factor);
    expect(op, out, &[b, c, t_out])?;
    within_budget(op, factor + 1, &format!("a max-pool over time by {factor}"))?;
    let params = TcnParams {
        batch: dim(op, b)?,
        c: dim(op, c)?,
        t_in: dim(op, t)?,
        t_out: dim(op, t_out)?,
        factor: dim(op, factor)?,
        shift: dim(op, shift)?,
    };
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
    let [b, c, t] = f32_dims::<3>(op, input)?;
    let [ob, oc, t_out] = f32_dims::<3>(op, out)?;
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
    let params = TcnParams {
        batch: dim(op, b)?,
        c: dim(op, c)?,
        t_in: dim(op, t)?,
        t_out: dim(op, t_out)?,
        factor: dim(op, factor)?,
        shift: 0,
    };
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(&spec("upsample_time"), &params, &[input, out], grid, 0)
}
