//! Streaming steps of a causal ED-TCN (`shaders/stream.wgsl`): one new output of a temporal
//! convolution from a ring buffer of its recent inputs (and its channel normalisation), and the
//! pooling of two consecutive outputs. `model::stream` drives them one sample at a time.

use super::{dim, expect, f32_dims, k_ranges, within_budget, ITERATIONS_PER_DISPATCH, STREAM};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelFamily, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/stream.wgsl`'s parameters. conv_step: sizes (`cin_padded` the channels of a ring
    /// row), the input stream's newest index, the upsampling factor, the ring's length and where
    /// the output goes. step_layout: `cin`, `cin_padded`, `cout`, `k`. pool_step: `cout`
    /// channels of the pair at offsets `a` and `b` into `out_offset`; `conv_step` sums the taps
    /// `k_begin..k_end` ([`taps_per_dispatch`]).
    pub struct StreamParams {
        cin, cin_padded, cout, k, newest, up, ring_len, out_offset, a, b, k_begin, k_end,
    }
}

/// Threads of a workgroup: outputs of `conv_step` (a 2-core software adapter ran 64 outputs
/// fastest in 2 to 8 workgroups), a whole step's outputs in `norm_step` (its tree reduction
/// needs a power of two).
pub const WG: u32 = 32;
const _: () = assert!(WG.is_power_of_two());

const CONV_BINDINGS: &[(u32, Binding)] = &[
    (3, Binding::Read),
    (4, Binding::ReadWrite),
    (5, Binding::Read),
    (6, Binding::Read),
];
const LAYOUT_BINDINGS: &[(u32, Binding)] = &[(2, Binding::Read), (4, Binding::ReadWrite)];
const POOL_BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (4, Binding::ReadWrite)];
const NORM_BINDINGS: &[(u32, Binding)] = &[(4, Binding::ReadWrite)];

/// Channels of a ring row and of a step weight's input: `c` padded with zeros to a multiple of
/// 4, so a step reads vec4s.
pub fn padded(c: usize) -> usize {
    c.next_multiple_of(4)
}

/// A convolution's weights as [`conv_step`] reads them: `[Cout, K, padded(Cin)]`.
pub struct StepWeight {
    pub tensor: Tensor,
    /// The real input channels (the rest of a row is padding).
    pub cin: usize,
}

/// A convolution's `weight [Cout, Cin, K]` (PyTorch's layout) in step layout, made on the GPU
/// (done once, when a stream starts).
pub fn step_weight(rec: &mut Recorder, weight: &Tensor, name: &str) -> Result<StepWeight> {
    let op = "step_layout";
    let [cout, cin, k] = f32_dims::<3>(op, weight)?;
    let cin_padded = padded(cin);
    let tensor = rec.ctx().zeros(name, &[cout, k, cin_padded])?;
    let spec =
        KernelSpec::<StreamParams>::new(&STREAM, "step_layout", LAYOUT_BINDINGS).with_u32("WG", WG);
    let params = StreamParams {
        cin: dim(op, cin)?,
        cin_padded: dim(op, cin_padded)?,
        cout: dim(op, cout)?,
        k: dim(op, k)?,
        ..Default::default()
    };
    let grid = grid_1d(rec.ctx(), groups(tensor.len(), WG))?;
    rec.dispatch(&spec, &params, &[weight, &tensor], grid, 0)?;
    Ok(StepWeight { tensor, cin })
}

/// `conv_step` and `pool_step` index by `gid.x` alone, so their workgroups form one row, which
/// `Recorder::dispatch` checks against the adapter's per-dimension limit (rather than folding
/// it into a second dimension the shaders would not read).
fn one_row(workgroups: u64) -> [u32; 3] {
    [u32::try_from(workgroups).unwrap_or(u32::MAX), 1, 1]
}

/// Where a convolution step reads: `ring [ring_len, padded(cin)]` holds the source stream by
/// `index % ring_len`; the convolution's input at `j` is source `j / up`; `newest` is the
/// input index this step ends at.
#[derive(Debug, Clone, Copy)]
pub struct RingWindow {
    pub newest: usize,
    pub up: usize,
}

/// Loop iterations of one `conv_step` tap over `cin` channels: a vec4 of the row at a time,
/// each loop's final test counted.
fn iterations_per_tap(cin: usize) -> usize {
    padded(cin) / 4 + 2
}

/// Loop iterations of one `conv_step` invocation over `taps` taps of `cin` channels (the taps'
/// loop's final test the one more).
pub fn conv_step_iterations(cin: usize, taps: usize) -> usize {
    taps * iterations_per_tap(cin) + 1
}

/// Taps of a `conv_step` per dispatch, so that no invocation runs past
/// [`ITERATIONS_PER_DISPATCH`] (shipped models take all their taps in one); a later dispatch
/// adds to what the one before it left.
pub fn taps_per_dispatch(cin: usize) -> usize {
    ((ITERATIONS_PER_DISPATCH - 1) / iterations_per_tap(cin)).max(1)
}

/// Slots a ring needs for a kernel of `k` taps reading each source value `up` times.
pub fn ring_slots(k: usize, up: usize) -> usize {
    (k - 1).div_ceil(up) + 1
}

/// `out[out_offset..out_offset + Cout] = norm?(conv over the window ending at `newest`)` with
/// `weight` (PyTorch's `[Cout, Cin, K]` in step layout), `bias [Cout]`: PyTorch's causal
/// `Conv1d` at one output step; with `norm`, Lea's channel normalisation of it after.
pub fn conv_step(
    rec: &mut Recorder,
    ring: &Tensor,
    window: RingWindow,
    weight: &StepWeight,
    bias: &Tensor,
    norm: bool,
    out: &Tensor,
    out_offset: usize,
) -> Result<()> {
    let op = "conv_step";
    let [ring_len, row] = f32_dims::<2>(op, ring)?;
    let [cout, k, cin_padded] = f32_dims::<3>(op, &weight.tensor)?;
    let cin = weight.cin;
    expect(op, bias, &[cout])?;
    if row != cin_padded
        || cin_padded != padded(cin)
        || window.up == 0
        || out_offset + cout > out.len()
    {
        return Err(Error::shape(
            op,
            format!(
                "ring '{}' {:?} (rows of {} for {cin} input channels), weight '{}' {:?}, up {}, into '{}' {:?} at {out_offset}",
                ring.name(),
                ring.shape(),
                padded(cin),
                weight.tensor.name(),
                weight.tensor.shape(),
                window.up,
                out.name(),
                out.shape()
            ),
        ));
    }
    // The ring must hold every source value the window reads, the newest just written.
    if ring_slots(k, window.up) > ring_len {
        return Err(Error::shape(
            op,
            format!(
                "ring '{}' of {ring_len} slots is too short for kernel {k} with up {}",
                ring.name(),
                window.up
            ),
        ));
    }
    // Taps split over dispatches cannot split a tap: a row this wide is over the budget alone.
    within_budget(
        op,
        conv_step_iterations(cin, 1),
        &format!("a streaming convolution over {cin} input channels, one tap"),
    )?;
    // The software adapters' family: 4 outputs an invocation, and a norm without barriers.
    let cpu = rec.ctx().kernels == KernelFamily::Cpu;
    let (conv_entry, norm_entry, per_invocation) = match cpu {
        true => ("conv_step_cpu", "norm_step_cpu", 4),
        false => ("conv_step", "norm_step", 1),
    };
    let spec =
        KernelSpec::<StreamParams>::new(&STREAM, conv_entry, CONV_BINDINGS).with_u32("WG", WG);
    let mut params = StreamParams {
        cin: dim(op, cin)?,
        cin_padded: dim(op, cin_padded)?,
        cout: dim(op, cout)?,
        k: dim(op, k)?,
        newest: dim(op, window.newest)?,
        up: dim(op, window.up)?,
        ring_len: dim(op, ring_len)?,
        out_offset: dim(op, out_offset)?,
        ..Default::default()
    };
    let grid = one_row(groups(cout.div_ceil(per_invocation), WG));
    for (begin, end) in k_ranges(k, taps_per_dispatch(cin)) {
        params.k_begin = dim(op, begin)?;
        params.k_end = dim(op, end)?;
        rec.dispatch(
            &spec,
            &params,
            &[bias, out, ring, &weight.tensor],
            grid,
            (2 * cout * cin * (end - begin)) as u64,
        )?;
    }
    if norm {
        let spec =
            KernelSpec::<StreamParams>::new(&STREAM, norm_entry, NORM_BINDINGS).with_u32("WG", WG);
        rec.dispatch(&spec, &params, &[out], [1, 1, 1], 3 * cout as u64)?;
    }
    Ok(())
}

/// `out[out_offset + c] = max(pair[a + c], pair[b + c])` for `c < channels`: the max-pool over
/// two consecutive outputs kept in `pair`.
pub fn pool_step(
    rec: &mut Recorder,
    pair: &Tensor,
    a: usize,
    b: usize,
    channels: usize,
    out: &Tensor,
    out_offset: usize,
) -> Result<()> {
    let op = "pool_step";
    pair.expect_dtype(op, crate::gpu::tensor::DType::F32)?;
    if a.max(b) + channels > pair.len() || out_offset + channels > out.len() {
        return Err(Error::shape(
            op,
            format!(
                "{channels} channels at {a} and {b} of '{}' {:?} into '{}' {:?} at {out_offset}",
                pair.name(),
                pair.shape(),
                out.name(),
                out.shape()
            ),
        ));
    }
    let spec =
        KernelSpec::<StreamParams>::new(&STREAM, "pool_step", POOL_BINDINGS).with_u32("WG", WG);
    let params = StreamParams {
        cout: dim(op, channels)?,
        out_offset: dim(op, out_offset)?,
        a: dim(op, a)?,
        b: dim(op, b)?,
        ..Default::default()
    };
    let grid = one_row(groups(channels, WG));
    rec.dispatch(&spec, &params, &[pair, out], grid, channels as u64)
}
