//! Records the dispatches of one piece of work, then encodes them into one command encoder
//! and one compute pass (split only around buffer copies), submits once and reads every
//! requested output back through one staging buffer and one map.
//!
//! Parameters of all dispatches go into one uniform buffer, one slot each, bound at a dynamic
//! offset in bind group 1: a parameter block the recorder leases from the context from encoding
//! to its submit, so recorders on other threads lease others and no lock is held meanwhile.
//! The storage buffers are bind group 0, cached by (kernel, buffers), so a repeated inference
//! over pooled buffers creates no GPU objects at all, and a block that grows (a bigger one
//! replacing it) drops none of them.

use std::collections::HashMap;
use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard, Weak};
use std::task::{Poll, Waker};

use crate::error::{Error, Result};
use crate::gpu::context::{Context, Counters};
use crate::gpu::params::{self, slot_size, ParamBlock, MAX_PARAMS_BYTES};
use crate::gpu::pipeline::{Kernel, KernelParams, KernelSpec};
use crate::gpu::tensor::{Allocation, DType, Tensor};
/// One tensor read back, in its element type ([`Tensor::dtype`]): labels come back as the u32
/// they are, not as bits inside f32s.
#[derive(Debug, Clone, PartialEq)]
pub enum HostData {
    F32(Vec<f32>),
    U32(Vec<u32>),
}

impl HostData {
    /// The values of an f32 tensor; an error for a u32 one.
    pub fn into_f32(self) -> Result<Vec<f32>> {
        match self {
            HostData::F32(v) => Ok(v),
            HostData::U32(_) => Err(Error::shape("read-back", "a u32 tensor read as f32")),
        }
    }

    /// The values of a u32 tensor; an error for an f32 one.
    pub fn into_u32(self) -> Result<Vec<u32>> {
        match self {
            HostData::U32(v) => Ok(v),
            HostData::F32(_) => Err(Error::shape("read-back", "an f32 tensor read as u32")),
        }
    }
}

/// FLOPs of one dispatch: what the operation needs, and what the kernel executes (more where
/// tiles run past the edge of a matrix).
#[derive(Debug, Clone, Copy)]
pub struct Work {
    pub necessary: u64,
    pub executed: u64,
}

impl From<u64> for Work {
    fn from(n: u64) -> Work {
        Work {
            necessary: n,
            executed: n,
        }
    }
}

/// Bind groups by (kernel, buffer ids), each with the liveness of its buffers:
/// an entry whose tensor was dropped everywhere is evicted at the next encode, so the cache
/// never keeps a freed tensor's memory alive for long.
#[derive(Default)]
pub(crate) struct BindGroupCache {
    entries: HashMap<Vec<u64>, (wgpu::BindGroup, Vec<Weak<Allocation>>)>,
}

enum Op {
    Dispatch {
        kernel: Arc<Kernel>,
        buffers: Vec<(u32, Tensor)>,
        slot: u32,
        grid: [u32; 3],
        /// Necessary FLOPs, for profiles (native only).
        #[cfg_attr(target_arch = "wasm32", allow(dead_code))]
        flops: u64,
    },
    Copy {
        src: Tensor,
        dst: Tensor,
        dst_offset: u64,
    },
}

pub struct Recorder<'a> {
    ctx: &'a Context,
    ops: Vec<Op>,
    /// One slot of `slot_size` bytes per dispatch, in order.
    params: Vec<u8>,
}

/// A 1-D count of workgroups folded into a 2-D grid when it exceeds the per-dimension limit.
/// Shaders recover the linear workgroup index as `wid.x + wid.y * nwg.x` and skip the tail.
pub fn grid_1d(ctx: &Context, workgroups: u64) -> Result<[u32; 3]> {
    let max = ctx.limits.max_compute_workgroups_per_dimension as u64;
    if workgroups <= max {
        return Ok([workgroups.max(1) as u32, 1, 1]);
    }
    let y = workgroups.div_ceil(max);
    if y > max {
        return Err(Error::TooLarge {
            what: format!("a dispatch of {workgroups} workgroups"),
            size: workgroups,
            limit: max * max,
            limit_name: "max_compute_workgroups_per_dimension squared",
        });
    }
    Ok([max as u32, y as u32, 1])
}

/// Ceiling division for workgroup counts.
pub fn groups(n: usize, per_group: u32) -> u64 {
    (n as u64).div_ceil(per_group as u64)
}

impl<'a> Recorder<'a> {
    pub fn new(ctx: &'a Context) -> Self {
        Recorder {
            ctx,
            ops: Vec::new(),
            params: Vec::new(),
        }
    }

    pub fn ctx(&self) -> &'a Context {
        self.ctx
    }

    /// Record one dispatch. `params` become the uniform at binding 0; `buffers` are bound at the
    /// binding numbers of `spec.bindings`, in order. `work` is the useful work, for the counters.
    pub fn dispatch<P: KernelParams>(
        &mut self,
        spec: &KernelSpec<P>,
        params: &P,
        buffers: &[&Tensor],
        grid: [u32; 3],
        work: impl Into<Work>,
    ) -> Result<()> {
        const { assert!(std::mem::size_of::<P>() <= MAX_PARAMS_BYTES) };
        let work = work.into();
        assert_eq!(
            buffers.len(),
            spec.bindings.len(),
            "{}::{}: binding count",
            spec.shader.name,
            spec.entry
        );
        let max = self.ctx.limits.max_compute_workgroups_per_dimension;
        if let Some(&g) = grid.iter().find(|&&g| g > max) {
            return Err(Error::TooLarge {
                what: format!(
                    "kernel {}::{} dispatch grid {grid:?}",
                    spec.shader.name, spec.entry
                ),
                size: g as u64,
                limit: max as u64,
                limit_name: "max_compute_workgroups_per_dimension",
            });
        }
        let kernel = self.ctx.pipeline(spec)?;
        let slot_bytes = slot_size(self.ctx) as usize;
        let slot = (self.params.len() / slot_bytes) as u32;
        self.params.extend_from_slice(bytemuck::bytes_of(params));
        self.params.resize((slot as usize + 1) * slot_bytes, 0);
        let buffers = buffers
            .iter()
            .zip(spec.bindings)
            .map(|(t, &(binding, _))| (binding, t.unleased()))
            .collect();
        self.ops.push(Op::Dispatch {
            kernel,
            buffers,
            slot,
            grid,
            flops: work.necessary,
        });
        let c = &self.ctx.counters;
        Counters::add(&c.dispatches, 1);
        Counters::add(&c.flops, work.necessary);
        Counters::add(&c.flops_executed, work.executed);
        Ok(())
    }

    /// Record a copy of all of `src` into `dst` starting at element `offset`.
    pub fn copy_into(&mut self, src: &Tensor, dst: &Tensor, offset: usize) -> Result<()> {
        if offset + src.len() > dst.len() {
            return Err(Error::shape(
                "copy",
                format!(
                    "'{}' ({} values) does not fit '{}' at {offset}",
                    src.name(),
                    src.len(),
                    dst.name()
                ),
            ));
        }
        self.ops.push(Op::Copy {
            src: src.unleased(),
            dst: dst.unleased(),
            dst_offset: offset as u64 * 4,
        });
        Ok(())
    }

    /// A parameter block holding this recorder's parameters (`params::lease`), the recorder's
    /// until its submit.
    fn write_params(&self) -> ParamBlock {
        params::lease(self.ctx, &self.params)
    }

    /// The cached storage bind group of one dispatch, created on first use.
    fn bind_group(
        &self,
        cache: &mut BindGroupCache,
        kernel: &Kernel,
        buffers: &[(u32, Tensor)],
    ) -> wgpu::BindGroup {
        let mut key = vec![kernel.id];
        key.extend(buffers.iter().map(|(_, t)| t.buffer_id()));
        if let Some((bg, _)) = cache.entries.get(&key) {
            return bg.clone();
        }
        let ctx = self.ctx;
        let mut entries = Vec::with_capacity(buffers.len());
        for (binding, t) in buffers {
            entries.push(wgpu::BindGroupEntry {
                binding: *binding,
                resource: t.buffer.as_entire_binding(),
            });
        }
        let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &kernel.layout,
            entries: &entries,
        });
        Counters::add(&ctx.counters.bind_groups_created, 1);
        let alive = buffers.iter().map(|(_, t)| t.liveness()).collect();
        cache.entries.insert(key, (bg.clone(), alive));
        bg
    }

    /// The parameters written into a leased block, and the bind group cache purged of dead
    /// entries: what encoding needs. The cache's lock is held while encoding only.
    fn prepare(&self) -> (ParamBlock, MutexGuard<'a, BindGroupCache>) {
        let block = self.write_params();
        let mut cache = self.ctx.bind_groups.lock().unwrap();
        cache
            .entries
            .retain(|_, (_, alive)| alive.iter().all(|w| w.strong_count() > 0));
        (block, cache)
    }

    /// Everything recorded, in one encoder: one compute pass per run of dispatches between
    /// copies. Returns the parameter block, to give back after the submit.
    fn encode(&self, encoder: &mut wgpu::CommandEncoder) -> ParamBlock {
        let (block, mut cache) = self.prepare();
        self.encode_ops(encoder, &self.ops, &block, &mut cache);
        block
    }

    /// While the context profiles: every op in its own submit, each dispatch timed to the end
    /// of its work. Returns the parameter block, for the submit of what follows (the read-back).
    #[cfg(not(target_arch = "wasm32"))]
    fn run_profiled(&self) -> Result<ParamBlock> {
        let (block, mut cache) = self.prepare();
        for op in &self.ops {
            let mut encoder = self.new_encoder();
            self.encode_ops(&mut encoder, std::slice::from_ref(op), &block, &mut cache);
            let start = std::time::Instant::now();
            submit_then(self.ctx, encoder, || ())?;
            if let Op::Dispatch { kernel, flops, .. } = op {
                let ms = start.elapsed().as_secs_f64() * 1e3;
                self.ctx.profile.add(&kernel.name, ms, *flops);
            }
        }
        Ok(block)
    }

    /// `ops` into `encoder`: one compute pass per run of dispatches between copies.
    fn encode_ops(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        ops: &[Op],
        block: &ParamBlock,
        cache: &mut BindGroupCache,
    ) {
        let slot_bytes = slot_size(self.ctx);
        let mut pass: Option<wgpu::ComputePass<'_>> = None;
        for op in ops {
            match op {
                Op::Dispatch {
                    kernel,
                    buffers,
                    slot,
                    grid,
                    ..
                } => {
                    let bg = self.bind_group(cache, kernel, buffers);
                    let p = pass.get_or_insert_with(|| {
                        encoder
                            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                                label: Some("mrgnet"),
                                timestamp_writes: None,
                            })
                            .forget_lifetime()
                    });
                    p.set_pipeline(&kernel.pipeline);
                    p.set_bind_group(0, &bg, &[]);
                    p.set_bind_group(1, &block.bind_group, &[(*slot as u64 * slot_bytes) as u32]);
                    p.dispatch_workgroups(grid[0], grid[1], grid[2]);
                }
                Op::Copy {
                    src,
                    dst,
                    dst_offset,
                } => {
                    drop(pass.take());
                    encoder.copy_buffer_to_buffer(
                        &src.buffer,
                        0,
                        &dst.buffer,
                        *dst_offset,
                        src.bytes(),
                    );
                }
            }
        }
        drop(pass);
    }

    fn new_encoder(&self) -> wgpu::CommandEncoder {
        self.ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("mrgnet"),
            })
    }

    /// Submit without reading anything back.
    pub fn submit(self) -> Result<()> {
        let mut encoder = self.new_encoder();
        let block = self.encode_or_profile(&mut encoder)?;
        submit_encoder(self.ctx, encoder, block).map(|_| ())
    }

    /// Everything recorded into `encoder`, or, while the context profiles, run op by op
    /// before it (the encoder is then left for what follows).
    fn encode_or_profile(&self, encoder: &mut wgpu::CommandEncoder) -> Result<ParamBlock> {
        #[cfg(not(target_arch = "wasm32"))]
        if self.ctx.profile.on() {
            return self.run_profiled();
        }
        Ok(self.encode(encoder))
    }

    /// Submit and read `outputs` back, each in its element type.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn finish_read(self, outputs: &[&Tensor]) -> Result<Vec<HostData>> {
        pollster::block_on(self.finish_read_async(outputs))
    }

    /// [`Recorder::finish_read`] as a future: the only way in a browser, where mapping a buffer
    /// completes on the event loop.
    pub async fn finish_read_async(self, outputs: &[&Tensor]) -> Result<Vec<HostData>> {
        let ctx = self.ctx;
        let total: u64 = outputs.iter().map(|t| t.bytes()).sum();
        if total > ctx.limits.max_buffer_size {
            return Err(Error::TooLarge {
                what: "the read-back of all outputs".into(),
                size: total,
                limit: ctx.limits.max_buffer_size,
                limit_name: "max_buffer_size",
            });
        }
        let staging = take_staging(ctx, total.max(4));
        let mut encoder = self.new_encoder();
        let block = self.encode_or_profile(&mut encoder)?;
        let mut offset = 0;
        for t in outputs {
            encoder.copy_buffer_to_buffer(&t.buffer, 0, &staging, offset, t.bytes());
            offset += t.bytes();
        }
        // A browser reports errors after the submit returns: a scope around it, awaited once
        // the read-back is mapped, so that work the device refused (a shader it could not
        // compile) is an error rather than a read-back of buffers nothing wrote.
        #[cfg(target_arch = "wasm32")]
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let index = submit_encoder(ctx, encoder, block)?;
        drop(self);
        let (send, mapped) = oneshot();
        staging.map_async(wgpu::MapMode::Read, ..total.max(4), send);
        // Our submission is done (native): this poll runs the mapping's callback.
        #[cfg(not(target_arch = "wasm32"))]
        wait_for(ctx, &index)?;
        #[cfg(target_arch = "wasm32")]
        let _ = index;
        mapped
            .await
            .map_err(|e| Error::Gpu(format!("mapping the read-back buffer: {e}")))?;
        #[cfg(target_arch = "wasm32")]
        {
            let refused = scope.pop().await;
            // The first cause (a compile error, reported when the pipeline was made) if it came.
            ctx.take_uncaptured()?;
            if let Some(err) = refused {
                return Err(Error::Gpu(err.to_string()));
            }
        }
        let view = staging
            .get_mapped_range(..total.max(4))
            .map_err(|e| Error::Gpu(e.to_string()))?;
        let all: &[u32] = bytemuck::cast_slice(&view);
        let mut out = Vec::with_capacity(outputs.len());
        let mut at = 0;
        for t in outputs {
            let words = &all[at..at + t.len()];
            out.push(match t.dtype() {
                DType::F32 => HostData::F32(bytemuck::cast_slice(words).to_vec()),
                DType::U32 => HostData::U32(words.to_vec()),
            });
            at += t.len();
        }
        drop(view);
        staging.unmap();
        give_back_staging(ctx, staging);
        Counters::add(&ctx.counters.read_backs, 1);
        Counters::add(&ctx.counters.bytes_read_back, total);
        Ok(out)
    }
}

/// Submit `encoder`, giving its parameter block back once the submit is queued (a later
/// recorder's writes to it land after this submission), then wait for this submission
/// (native).
fn submit_encoder(
    ctx: &Context,
    encoder: wgpu::CommandEncoder,
    block: ParamBlock,
) -> Result<wgpu::SubmissionIndex> {
    submit_then(ctx, encoder, || params::give_back(ctx, block))
}

/// Submit `encoder`, run `queued` once it is queued, then wait for this submission alone
/// (native): another thread's later work on the same device is not waited for.
fn submit_then(
    ctx: &Context,
    encoder: wgpu::CommandEncoder,
    queued: impl FnOnce(),
) -> Result<wgpu::SubmissionIndex> {
    #[cfg(not(target_arch = "wasm32"))]
    let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
    let index = ctx.queue.submit([encoder.finish()]);
    queued();
    Counters::add(&ctx.counters.submits, 1);
    #[cfg(not(target_arch = "wasm32"))]
    {
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(err.to_string()));
        }
        wait_for(ctx, &index)?;
    }
    ctx.take_uncaptured()?;
    Ok(index)
}

/// Block until submission `index` has run (and run the callbacks it completes).
#[cfg(not(target_arch = "wasm32"))]
fn wait_for(ctx: &Context, index: &wgpu::SubmissionIndex) -> Result<()> {
    ctx.device
        .poll(wgpu::PollType::Wait {
            submission_index: Some(index.clone()),
            timeout: None,
        })
        .map(|_| ())
        .map_err(|e| Error::Gpu(e.to_string()))
}

/// Read-back buffers kept for reuse: a few, the largest.
const STAGING_KEPT: usize = 4;

/// A free staging buffer of at least `bytes` (the smallest that fits), or a new one.
fn take_staging(ctx: &Context, bytes: u64) -> wgpu::Buffer {
    let mut free = ctx.staging.lock().unwrap();
    let best = (0..free.len())
        .filter(|&i| free[i].size() >= bytes)
        .min_by_key(|&i| free[i].size());
    if let Some(i) = best {
        return free.swap_remove(i);
    }
    Counters::add(&ctx.counters.buffers_created, 1);
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read-back"),
        size: bytes.next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

fn give_back_staging(ctx: &Context, buffer: wgpu::Buffer) {
    let mut free = ctx.staging.lock().unwrap();
    free.push(buffer);
    if free.len() > STAGING_KEPT {
        let smallest = (0..free.len()).min_by_key(|&i| free[i].size()).unwrap();
        free.swap_remove(smallest);
    }
}

/// A one-value channel whose receiving end is a future: what `map_async`'s callback sends.
fn oneshot<T: Send + 'static>() -> (impl FnOnce(T) + Send + 'static, OneShot<T>) {
    let shared = Arc::new(Mutex::new((None, None::<Waker>)));
    let tx = shared.clone();
    let send = move |v: T| {
        let mut s = tx.lock().unwrap();
        s.0 = Some(v);
        if let Some(w) = s.1.take() {
            w.wake();
        }
    };
    (send, OneShot(shared))
}

type Slot<T> = Arc<Mutex<(Option<T>, Option<Waker>)>>;

struct OneShot<T>(Slot<T>);

impl<T> Future for OneShot<T> {
    type Output = T;
    fn poll(self: Pin<&mut Self>, cx: &mut std::task::Context<'_>) -> Poll<T> {
        let mut s = self.0.lock().unwrap();
        match s.0.take() {
            Some(v) => Poll::Ready(v),
            None => {
                s.1 = Some(cx.waker().clone());
                Poll::Pending
            }
        }
    }
}
