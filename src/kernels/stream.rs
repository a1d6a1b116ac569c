//! Streaming steps of a causal ED-TCN for a batch of streams (`shaders/stream.wgsl`): one new
//! output of a temporal convolution from a ring buffer of its recent inputs (and its channel
//! normalisation) and the pooling of two consecutive outputs (an LSTM's step is
//! `kernels/lstm_step.rs`'s). Each dispatch serves every row of the batch, a row being one
//! stream of one ensemble member (member-major: row = member * streams + stream), each member's
//! weights a block of one stacked buffer; a [`StepTable`] says, per row, whether it takes the
//! step at this tick and where it reads and writes, so streams at different phases, and all the
//! members, share dispatches. `model::stream` drives them one tick at a time.

use super::{dim, expect, f32_dims, k_ranges, within_budget, ITERATIONS_PER_DISPATCH, STREAM};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelFamily, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/stream.wgsl`'s parameters. conv_step: sizes (`cin_padded` the channels of a ring
    /// row), the upsampling factor and the ring's length (per row); it sums the taps
    /// `k_begin..k_end` ([`taps_per_dispatch`]). step_layout: `cin`, `cin_padded`, `cout`, `k`,
    /// and `base`, where the member's block starts. pool_step: `cout` channels. All but the
    /// layout: the step's first entry in the table (`site`), and the
    /// values per row of its output (`out_batch`) and of the pair it pools (`pair_batch`).
    pub struct StreamParams {
        cin, cin_padded, cout, k, up, ring_len, k_begin, k_end, site, out_batch, pair_batch, base,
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
    (7, Binding::Read),
];
const LAYOUT_BINDINGS: &[(u32, Binding)] = &[(2, Binding::Read), (4, Binding::ReadWrite)];
const POOL_BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (4, Binding::ReadWrite),
    (7, Binding::Read),
];
const NORM_BINDINGS: &[(u32, Binding)] = &[(4, Binding::ReadWrite), (7, Binding::Read)];
/// One stream's place in one step: for a convolution the input index it ends at (`newest`) and
/// where in the row's block of the output it writes (`out`); for a pooling the pair's two
/// offsets (`a` in `newest`'s place, and `b`) and `out`. A stream that does not take the step
/// has none. Every member's row of the stream takes the same place.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Place {
    pub newest: usize,
    pub out: usize,
    pub b: usize,
}

impl Place {
    /// A convolution step ending at input `newest`, into `out`.
    pub fn conv(newest: usize, out: usize) -> Place {
        Place { newest, out, b: 0 }
    }

    /// `max(pair[a..], pair[b..])` into `out`.
    pub fn pool(a: usize, b: usize, out: usize) -> Place {
        Place { newest: a, out, b }
    }
}

/// The places of one tick's steps, one entry per step and row: built on the host while the
/// tick is recorded, uploaded once before its submit ([`StepTable::upload`]), read by every
/// step's dispatch at the step's own entries. Its capacity is fixed when it is made, since the
/// dispatches recorded bind its buffer.
pub struct StepTable {
    tensor: Tensor,
    streams: usize,
    members: usize,
    entries: Vec<u32>,
}

impl StepTable {
    /// A table for `streams` streams of `members` members each and up to `steps` steps a tick.
    pub fn new(
        ctx: &crate::gpu::Context,
        name: &str,
        (streams, members): (usize, usize),
        steps: usize,
    ) -> Result<Self> {
        let rows = streams.max(1) * members.max(1);
        Ok(StepTable {
            tensor: ctx.zeros_u32(name, &[steps.max(1) * rows, 4])?,
            streams: streams.max(1),
            members: members.max(1),
            entries: Vec::new(),
        })
    }

    /// Members, whose weights the steps read stacked.
    pub fn members(&self) -> usize {
        self.members
    }

    /// Rows of the batch: every member's row of every stream.
    pub fn rows(&self) -> usize {
        self.streams * self.members
    }

    /// Forget the last tick's steps.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Add a step with a place per stream (none for a stream that does not take it), which
    /// each member's row of the stream takes; returns its first entry.
    pub fn step(&mut self, op: &'static str, places: &[Option<Place>]) -> Result<u32> {
        if places.len() != self.streams
            || self.entries.len() / 4 + self.rows() > self.tensor.len() / 4
        {
            return Err(Error::shape(
                op,
                format!(
                    "{} places for a table '{}' of {} streams, {} of {} entries used",
                    places.len(),
                    self.tensor.name(),
                    self.streams,
                    self.entries.len() / 4,
                    self.tensor.len() / 4
                ),
            ));
        }
        let first = dim(op, self.entries.len() / 4)?;
        for m in 0..self.members {
            for place in places {
                // A taken entry names the row's member + 1 (0 is not taken).
                let e = match place {
                    Some(p) => [
                        dim(op, m + 1)?,
                        dim(op, p.newest)?,
                        dim(op, p.out)?,
                        dim(op, p.b)?,
                    ],
                    None => [0; 4],
                };
                self.entries.extend_from_slice(&e);
            }
        }
        Ok(first)
    }

    /// The first entry of the step added last (0 before any).
    pub fn last_step(&self) -> u32 {
        ((self.entries.len() / 4).saturating_sub(self.rows())) as u32
    }

    /// Rows that take the step whose first entry is `site`.
    pub(crate) fn taken(&self, site: u32) -> usize {
        let at = site as usize * 4;
        (self.entries.get(at..at + 4 * self.rows()))
            .map_or(0, |e| e.chunks(4).filter(|e| e[0] != 0).count())
    }

    /// The table on the device, which every step's dispatch binds.
    pub(crate) fn tensor(&self) -> &Tensor {
        &self.tensor
    }

    /// Queue this tick's entries for the device (before the tick's submit).
    pub fn upload(&self, ctx: &crate::gpu::Context) -> Result<()> {
        match self.entries.is_empty() {
            true => Ok(()),
            false => ctx.write_u32_at(&self.tensor, 0, &self.entries),
        }
    }
}

/// The values per row of a batched tensor whose first dimension is the batch's rows.
fn per_row(op: &'static str, t: &Tensor, rows: usize) -> Result<usize> {
    match t.shape().first() {
        Some(&b) if b == rows => Ok(t.len() / rows),
        _ => Err(Error::shape(
            op,
            format!(
                "'{}' {:?} is not a batch of {rows} rows",
                t.name(),
                t.shape()
            ),
        )),
    }
}

/// The stream that a place's block would overflow, if any.
fn overflow(
    places: &[Option<Place>],
    reach: impl Fn(&Place) -> usize,
    block: usize,
) -> Option<usize> {
    places
        .iter()
        .position(|p| p.as_ref().is_some_and(|p| reach(p) > block))
}

/// Channels of a ring row and of a step weight's input: `c` padded with zeros to a multiple of
/// 4, so a step reads vec4s.
pub fn padded(c: usize) -> usize {
    c.next_multiple_of(4)
}

/// A convolution's weights as [`conv_step`] reads them, every member's stacked:
/// `[members, Cout, K, padded(Cin)]`, and its biases `[members, Cout]`.
pub struct StepWeight {
    pub tensor: Tensor,
    pub bias: Tensor,
    /// The real input channels (the rest of a row is padding).
    pub cin: usize,
}

impl StepWeight {
    /// The kernel's taps.
    pub fn taps(&self) -> usize {
        self.tensor.shape().get(2).copied().unwrap_or(0)
    }
}

/// The same convolution of each member, `(weight [Cout, Cin, K]` in PyTorch's layout`, bias
/// [Cout])`, in step layout, made on the GPU (done once, when a session's first stream
/// starts).
pub fn step_weight(
    rec: &mut Recorder,
    convs: &[(&Tensor, &Tensor)],
    name: &str,
) -> Result<StepWeight> {
    let op = "step_layout";
    let Some(&(first, _)) = convs.first() else {
        return Err(Error::shape(
            op,
            format!("'{name}' stacks no member's weights"),
        ));
    };
    let [cout, cin, k] = f32_dims::<3>(op, first)?;
    let cin_padded = padded(cin);
    let members = convs.len();
    let tensor = rec.ctx().zeros(name, &[members, cout, k, cin_padded])?;
    let bias = rec.ctx().zeros(&format!("{name}.bias"), &[members, cout])?;
    let spec =
        KernelSpec::<StreamParams>::new(&STREAM, "step_layout", LAYOUT_BINDINGS).with_u32("WG", WG);
    let block = cout * k * cin_padded;
    let grid = grid_1d(rec.ctx(), groups(block, WG))?;
    for (m, (weight, b)) in convs.iter().enumerate() {
        expect(op, weight, &[cout, cin, k])?;
        expect(op, b, &[cout])?;
        let params = StreamParams {
            cin: dim(op, cin)?,
            cin_padded: dim(op, cin_padded)?,
            cout: dim(op, cout)?,
            k: dim(op, k)?,
            base: dim(op, m * block)?,
            ..Default::default()
        };
        rec.dispatch(&spec, &params, &[weight, &tensor], grid, 0)?;
        rec.copy_into(b, &bias, m * cout)?;
    }
    Ok(StepWeight { tensor, bias, cin })
}

/// `conv_step` and `pool_step` index outputs by `gid.x` and rows by `gid.y`, so their
/// workgroups form one row of the grid per batch row, which `Recorder::dispatch` checks against the adapter's
/// per-dimension limit (rather than folding it into a dimension the shaders would not read).
pub(crate) fn one_row(workgroups: u64, streams: usize) -> [u32; 3] {
    let fit = |n: u64| u32::try_from(n).unwrap_or(u32::MAX);
    [fit(workgroups), fit(streams as u64), 1]
}

/// Loop iterations of one `conv_step` tap over `cin` channels: a vec4 of the row at a time,
/// each loop's final test counted.
fn iterations_per_tap(cin: usize) -> usize {
    padded(cin) / 4 + 2
}

/// Loop iterations of a `conv_step_cpu` invocation's write of its 4 outputs, the final test
/// counted.
const WRITE_ITERATIONS: usize = 5;

/// Loop iterations of one `conv_step` invocation over `taps` taps of `cin` channels: the taps'
/// loop (its final test the one more) and the write of its outputs.
pub fn conv_step_iterations(cin: usize, taps: usize) -> usize {
    taps * iterations_per_tap(cin) + 1 + WRITE_ITERATIONS
}

/// Taps of a `conv_step` per dispatch, so that no invocation runs past
/// [`ITERATIONS_PER_DISPATCH`] (shipped models take all their taps in one); a later dispatch
/// adds to what the one before it left.
pub fn taps_per_dispatch(cin: usize) -> usize {
    ((ITERATIONS_PER_DISPATCH - 1 - WRITE_ITERATIONS) / iterations_per_tap(cin)).max(1)
}

/// Whether a software adapter's convolution step over `cin` channels, `k` taps and `cout`
/// outputs takes its channel norm in the same dispatch (`conv_norm_step_cpu`): its outputs fit
/// one workgroup, and its taps and the max over its outputs (a loop over `cout / 4` vec4s) fit
/// one invocation's budget.
pub fn conv_norm_fuses(cin: usize, cout: usize, k: usize) -> bool {
    // The max's loop, its final test counted.
    let max_loop = cout.div_ceil(4) + 1;
    cout <= 4 * WG as usize && conv_step_iterations(cin, k) + max_loop <= ITERATIONS_PER_DISPATCH
}

/// Slots a ring needs for a kernel of `k` taps reading each source value `up` times.
pub fn ring_slots(k: usize, up: usize) -> usize {
    (k - 1).div_ceil(up) + 1
}

/// For each row that takes the step, `out[out..out + Cout] = norm?(conv over the window
/// ending at newest)` in its block of `out`, reading its block of `ring [rows, ring_len,
/// padded(cin)]` (the source stream by `index % ring_len`; the convolution's input at `j` is
/// source `j / up`), with its member's `weight` and bias ([`step_weight`]): PyTorch's causal
/// `Conv1d` at one output step; with `norm`, Lea's channel normalisation of it after.
#[allow(clippy::too_many_arguments)]
pub fn conv_step(
    rec: &mut Recorder,
    table: &mut StepTable,
    ring: &Tensor,
    up: usize,
    weight: &StepWeight,
    norm: bool,
    out: &Tensor,
    places: &[Option<Place>],
) -> Result<()> {
    conv_step_taps(
        rec,
        table,
        ring,
        up,
        weight,
        (0..weight.taps(), norm),
        out,
        places,
    )
}

/// [`conv_step`] over the taps `taps` only (tap k of the window ending at `newest` reads input
/// `newest - (K - 1) + k`): from tap 0 the sum starts at the bias, from a later one it adds to
/// what `out` holds, as an earlier call over the taps before left it, in the same order, so a
/// step split over calls is the whole step's sum to the bit. `norm` applies Lea's channel
/// normalisation after, and needs the range to end at the last tap.
#[allow(clippy::too_many_arguments)]
pub fn conv_step_taps(
    rec: &mut Recorder,
    table: &mut StepTable,
    ring: &Tensor,
    up: usize,
    weight: &StepWeight,
    (taps, norm): (std::ops::Range<usize>, bool),
    out: &Tensor,
    places: &[Option<Place>],
) -> Result<()> {
    let op = "conv_step";
    let [rows, ring_len, row] = f32_dims::<3>(op, ring)?;
    let [members, cout, k, cin_padded] = f32_dims::<4>(op, &weight.tensor)?;
    let cin = weight.cin;
    expect(op, &weight.bias, &[members, cout])?;
    let out_batch = per_row(op, out, rows)?;
    if rows != table.rows()
        || members != table.members()
        || row != cin_padded
        || cin_padded != padded(cin)
        || up == 0
        || overflow(places, |p| p.out + cout, out_batch).is_some()
    {
        return Err(Error::shape(
            op,
            format!(
                "ring '{}' {:?} (rows of {} for {cin} input channels), weight '{}' {:?}, up {up}, into '{}' {:?} at {:?}, {} rows of {} members in the table",
                ring.name(),
                ring.shape(),
                padded(cin),
                weight.tensor.name(),
                weight.tensor.shape(),
                out.name(),
                out.shape(),
                places.iter().flatten().map(|p| p.out).collect::<Vec<_>>(),
                table.rows(),
                table.members()
            ),
        ));
    }
    // The ring must hold every source value the window reads, the newest just written.
    if ring_slots(k, up) > ring_len {
        return Err(Error::shape(
            op,
            format!(
                "ring '{}' of {ring_len} slots is too short for kernel {k} with up {up}",
                ring.name()
            ),
        ));
    }
    if taps.start >= taps.end || taps.end > k || (norm && taps.end != k) {
        return Err(Error::shape(
            op,
            format!(
                "taps {taps:?} of a kernel of {k}{}",
                if norm { ", normalised after" } else { "" }
            ),
        ));
    }
    // Taps split over dispatches cannot split a tap: a row this wide is over the budget alone.
    within_budget(
        op,
        conv_step_iterations(cin, 1),
        &format!("a streaming convolution over {cin} input channels, one tap"),
    )?;
    let site = table.step(op, places)?;
    let taken = table.taken(site) as u64;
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
        up: dim(op, up)?,
        ring_len: dim(op, ring_len)?,
        site,
        out_batch: dim(op, out_batch)?,
        ..Default::default()
    };
    let grid = one_row(groups(cout.div_ceil(per_invocation), WG), rows);
    // On a software adapter, a norm over outputs that one workgroup computes, with every tap in
    // one dispatch, is fused into the convolution: a dispatch costs it more than a barrier.
    let n = taps.len();
    if cpu && norm && conv_norm_fuses(cin, cout, n) {
        let spec = KernelSpec::<StreamParams>::new(&STREAM, "conv_norm_step_cpu", CONV_BINDINGS)
            .with_u32("WG", WG);
        params.k_begin = dim(op, taps.start)?;
        params.k_end = params.k;
        return rec.dispatch(
            &spec,
            &params,
            &[&weight.bias, out, ring, &weight.tensor, &table.tensor],
            grid,
            taken * (2 * cout * cin * n + 3 * cout) as u64,
        );
    }
    for (begin, end) in k_ranges(n, taps_per_dispatch(cin)) {
        let (begin, end) = (taps.start + begin, taps.start + end);
        params.k_begin = dim(op, begin)?;
        params.k_end = dim(op, end)?;
        rec.dispatch(
            &spec,
            &params,
            &[&weight.bias, out, ring, &weight.tensor, &table.tensor],
            grid,
            taken * (2 * cout * cin * (end - begin)) as u64,
        )?;
    }
    if norm {
        let spec =
            KernelSpec::<StreamParams>::new(&STREAM, norm_entry, NORM_BINDINGS).with_u32("WG", WG);
        let grid = [1, one_row(1, rows)[1], 1];
        rec.dispatch(
            &spec,
            &params,
            &[out, &table.tensor],
            grid,
            taken * 3 * cout as u64,
        )?;
    }
    Ok(())
}

/// For each row that takes the step, `out[out + c] = max(pair[a + c], pair[b + c])` for
/// `c < channels` in its blocks of `pair` and `out` (both `[rows, ...]`): the max-pool over
/// two consecutive outputs kept in `pair` (or, with `a = b`, a row copied into place).
pub fn pool_step(
    rec: &mut Recorder,
    table: &mut StepTable,
    pair: &Tensor,
    channels: usize,
    out: &Tensor,
    places: &[Option<Place>],
) -> Result<()> {
    let op = "pool_step";
    pair.expect_dtype(op, crate::gpu::tensor::DType::F32)?;
    out.expect_dtype(op, crate::gpu::tensor::DType::F32)?;
    let rows = table.rows();
    let (pair_batch, out_batch) = (per_row(op, pair, rows)?, per_row(op, out, rows)?);
    if let Some(i) = overflow(places, |p| p.newest.max(p.b) + channels, pair_batch).or(overflow(
        places,
        |p| p.out + channels,
        out_batch,
    )) {
        let p = places[i].expect("overflowed");
        return Err(Error::shape(
            op,
            format!(
                "stream {i}: {channels} channels at {} and {} of '{}' {:?} into '{}' {:?} at {}",
                p.newest,
                p.b,
                pair.name(),
                pair.shape(),
                out.name(),
                out.shape(),
                p.out
            ),
        ));
    }
    let site = table.step(op, places)?;
    let spec =
        KernelSpec::<StreamParams>::new(&STREAM, "pool_step", POOL_BINDINGS).with_u32("WG", WG);
    let params = StreamParams {
        cout: dim(op, channels)?,
        site,
        out_batch: dim(op, out_batch)?,
        pair_batch: dim(op, pair_batch)?,
        ..Default::default()
    };
    let grid = one_row(groups(channels, WG), rows);
    let taken = table.taken(site) as u64;
    rec.dispatch(
        &spec,
        &params,
        &[pair, out, &table.tensor],
        grid,
        taken * channels as u64,
    )
}
