//! Streaming steps of a causal ED-TCN for a batch of streams (`shaders/stream.wgsl`): one new
//! output of a temporal convolution from a ring buffer of its recent inputs (and its channel
//! normalisation), the pooling of two consecutive outputs, and the rows a batched step leaves.
//! Each dispatch serves every stream of the batch; a [`StepTable`] says, per stream, whether it
//! takes the step at this tick and where it reads and writes, so streams at different phases
//! share dispatches. `model::stream` drives them one tick at a time.

use super::{dim, expect, f32_dims, k_ranges, within_budget, ITERATIONS_PER_DISPATCH, STREAM};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelFamily, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/stream.wgsl`'s parameters. conv_step: sizes (`cin_padded` the channels of a ring
    /// row), the upsampling factor and the ring's length (per stream); it sums the taps
    /// `k_begin..k_end` ([`taps_per_dispatch`]). step_layout: `cin`, `cin_padded`, `cout`, `k`.
    /// pool_step and keep_rows: `cout` channels. All but step_layout: the step's first entry in
    /// the table (`site`), and the values per stream of its output (`out_batch`) and of the
    /// pair it pools (`pair_batch`).
    pub struct StreamParams {
        cin, cin_padded, cout, k, up, ring_len, k_begin, k_end, site, out_batch, pair_batch,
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
/// where in the stream's block of the output it writes (`out`); for a pooling the pair's two
/// offsets (`a` in `newest`'s place, and `b`) and `out`. A stream that does not take the step
/// has none.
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

/// The places of one tick's steps, one entry per step and stream: built on the host while the
/// tick is recorded, uploaded once before its submit ([`StepTable::upload`]), read by every
/// step's dispatch at the step's own entries. Its capacity is fixed when it is made, since the
/// dispatches recorded bind its buffer.
pub struct StepTable {
    tensor: Tensor,
    streams: usize,
    entries: Vec<u32>,
}

impl StepTable {
    /// A table for `streams` streams and up to `steps` steps a tick.
    pub fn new(
        ctx: &crate::gpu::Context,
        name: &str,
        streams: usize,
        steps: usize,
    ) -> Result<Self> {
        Ok(StepTable {
            tensor: ctx.zeros_u32(name, &[steps.max(1) * streams.max(1), 4])?,
            streams: streams.max(1),
            entries: Vec::new(),
        })
    }

    /// Streams of the batch.
    pub fn streams(&self) -> usize {
        self.streams
    }

    /// Forget the last tick's steps.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Add a step with a place per stream (none for a stream that does not take it); returns
    /// its first entry.
    pub fn step(&mut self, op: &'static str, places: &[Option<Place>]) -> Result<u32> {
        if places.len() != self.streams
            || self.entries.len() / 4 + self.streams > self.tensor.len() / 4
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
        for place in places {
            let e = match place {
                Some(p) => [1, dim(op, p.newest)?, dim(op, p.out)?, dim(op, p.b)?],
                None => [0; 4],
            };
            self.entries.extend_from_slice(&e);
        }
        Ok(first)
    }

    /// The first entry of the step added last (0 before any).
    pub fn last_step(&self) -> u32 {
        ((self.entries.len() / 4).saturating_sub(self.streams)) as u32
    }

    /// Whether every stream takes the step whose first entry is `site`.
    fn all_taken(&self, site: u32) -> bool {
        let at = site as usize * 4;
        (self.entries.get(at..at + 4 * self.streams))
            .is_some_and(|e| e.chunks(4).all(|e| e[0] == 1))
    }

    /// Queue this tick's entries for the device (before the tick's submit).
    pub fn upload(&self, ctx: &crate::gpu::Context) -> Result<()> {
        match self.entries.is_empty() {
            true => Ok(()),
            false => ctx.write_u32_at(&self.tensor, 0, &self.entries),
        }
    }
}

/// The values per stream of a batched tensor whose first dimension is the batch.
fn per_stream(op: &'static str, t: &Tensor, streams: usize) -> Result<usize> {
    match t.shape().first() {
        Some(&b) if b == streams => Ok(t.len() / streams),
        _ => Err(Error::shape(
            op,
            format!(
                "'{}' {:?} is not a batch of {streams} streams",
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

/// `conv_step` and `pool_step` index outputs by `gid.x` and streams by `gid.y`, so their
/// workgroups form one row per stream, which `Recorder::dispatch` checks against the adapter's
/// per-dimension limit (rather than folding it into a dimension the shaders would not read).
fn one_row(workgroups: u64, streams: usize) -> [u32; 3] {
    let fit = |n: u64| u32::try_from(n).unwrap_or(u32::MAX);
    [fit(workgroups), fit(streams as u64), 1]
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

/// For each stream that takes the step, `out[out..out + Cout] = norm?(conv over the window
/// ending at newest)` in its block of `out`, reading its block of `ring [streams, ring_len,
/// padded(cin)]` (the source stream by `index % ring_len`; the convolution's input at `j` is
/// source `j / up`), with `weight` (PyTorch's `[Cout, Cin, K]` in step layout), `bias [Cout]`:
/// PyTorch's causal `Conv1d` at one output step; with `norm`, Lea's channel normalisation of it
/// after.
#[allow(clippy::too_many_arguments)]
pub fn conv_step(
    rec: &mut Recorder,
    table: &mut StepTable,
    ring: &Tensor,
    up: usize,
    weight: &StepWeight,
    bias: &Tensor,
    norm: bool,
    out: &Tensor,
    places: &[Option<Place>],
) -> Result<()> {
    let op = "conv_step";
    let [streams, ring_len, row] = f32_dims::<3>(op, ring)?;
    let [cout, k, cin_padded] = f32_dims::<3>(op, &weight.tensor)?;
    let cin = weight.cin;
    expect(op, bias, &[cout])?;
    let out_batch = per_stream(op, out, streams)?;
    if streams != table.streams()
        || row != cin_padded
        || cin_padded != padded(cin)
        || up == 0
        || overflow(places, |p| p.out + cout, out_batch).is_some()
    {
        return Err(Error::shape(
            op,
            format!(
                "ring '{}' {:?} (rows of {} for {cin} input channels), weight '{}' {:?}, up {up}, into '{}' {:?} at {:?}, {} streams in the table",
                ring.name(),
                ring.shape(),
                padded(cin),
                weight.tensor.name(),
                weight.tensor.shape(),
                out.name(),
                out.shape(),
                places.iter().flatten().map(|p| p.out).collect::<Vec<_>>(),
                table.streams()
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
    // Taps split over dispatches cannot split a tap: a row this wide is over the budget alone.
    within_budget(
        op,
        conv_step_iterations(cin, 1),
        &format!("a streaming convolution over {cin} input channels, one tap"),
    )?;
    let site = table.step(op, places)?;
    let taken = places.iter().flatten().count() as u64;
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
    let grid = one_row(groups(cout.div_ceil(per_invocation), WG), streams);
    for (begin, end) in k_ranges(k, taps_per_dispatch(cin)) {
        params.k_begin = dim(op, begin)?;
        params.k_end = dim(op, end)?;
        rec.dispatch(
            &spec,
            &params,
            &[bias, out, ring, &weight.tensor, &table.tensor],
            grid,
            taken * (2 * cout * cin * (end - begin)) as u64,
        )?;
    }
    if norm {
        let spec =
            KernelSpec::<StreamParams>::new(&STREAM, norm_entry, NORM_BINDINGS).with_u32("WG", WG);
        let grid = [1, one_row(1, streams)[1], 1];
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

/// For each stream that takes the step, `out[out + c] = max(pair[a + c], pair[b + c])` for
/// `c < channels` in its blocks of `pair` and `out` (both `[streams, ...]`): the max-pool over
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
    let streams = table.streams();
    let (pair_batch, out_batch) = (
        per_stream(op, pair, streams)?,
        per_stream(op, out, streams)?,
    );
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
    let grid = one_row(groups(channels, WG), streams);
    let taken = places.iter().flatten().count() as u64;
    rec.dispatch(
        &spec,
        &params,
        &[pair, out, &table.tensor],
        grid,
        taken * channels as u64,
    )
}

/// `dst = src` in the blocks of the streams that do not take step `site` (an entry
/// [`StepTable::step`] returned): after a batched LSTM step, which writes every stream's new
/// state, the old state of those it should not have stepped. Nothing where every stream took it.
pub fn keep_rows(
    rec: &mut Recorder,
    table: &StepTable,
    site: u32,
    src: &Tensor,
    dst: &Tensor,
) -> Result<()> {
    let op = "keep_rows";
    let streams = table.streams();
    let n = per_stream(op, dst, streams)?;
    if src.shape() != dst.shape() || src.dtype() != dst.dtype() {
        return Err(Error::shape(
            op,
            format!(
                "'{}' {:?} into '{}' {:?}",
                src.name(),
                src.shape(),
                dst.name(),
                dst.shape()
            ),
        ));
    }
    if table.all_taken(site) {
        return Ok(());
    }
    let spec =
        KernelSpec::<StreamParams>::new(&STREAM, "keep_rows", POOL_BINDINGS).with_u32("WG", WG);
    let params = StreamParams {
        cout: dim(op, n)?,
        site,
        out_batch: dim(op, n)?,
        ..Default::default()
    };
    rec.dispatch(
        &spec,
        &params,
        &[src, dst, &table.tensor],
        one_row(groups(n, WG), streams),
        0,
    )
}
