//! Records the dispatches of one piece of work into a single command encoder, then submits once
//! and reads every requested output back through one staging buffer and one map.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Poll, Waker};

use wgpu::util::DeviceExt;

use crate::error::{Error, Result};
use crate::gpu::context::{Context, Counters};
use crate::gpu::pipeline::KernelSpec;
use crate::gpu::tensor::Tensor;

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

pub struct Recorder<'a> {
    ctx: &'a Context,
    encoder: wgpu::CommandEncoder,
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
        let encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("mrgnet"),
            });
        Recorder { ctx, encoder }
    }

    pub fn ctx(&self) -> &'a Context {
        self.ctx
    }

    /// Record one dispatch. `params` become the uniform at binding 0; `buffers` are bound at the
    /// binding numbers of `spec.bindings`, in order. `flops` is the useful work, for the counters.
    pub fn dispatch(
        &mut self,
        spec: &KernelSpec,
        params: &[u32],
        buffers: &[&Tensor],
        grid: [u32; 3],
        work: impl Into<Work>,
    ) -> Result<()> {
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
        let pipeline = self.ctx.pipeline(spec)?;
        // Uniform buffers are sized in 16-byte steps.
        let mut words = params.to_vec();
        words.resize(params.len().div_ceil(4).max(1) * 4, 0);
        let uniform = self
            .ctx
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("params"),
                contents: bytemuck::cast_slice(&words),
                usage: wgpu::BufferUsages::UNIFORM,
            });
        Counters::add(&self.ctx.counters.bytes_uploaded, words.len() as u64 * 4);
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: uniform.as_entire_binding(),
        }];
        for (t, &(binding, _)) in buffers.iter().zip(spec.bindings) {
            entries.push(wgpu::BindGroupEntry {
                binding,
                resource: t.buffer.as_entire_binding(),
            });
        }
        let bind_group = self
            .ctx
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(spec.entry),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &entries,
            });
        let mut pass = self
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(spec.entry),
                timestamp_writes: None,
            });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(grid[0], grid[1], grid[2]);
        drop(pass);
        Counters::add(&self.ctx.counters.dispatches, 1);
        Counters::add(&self.ctx.counters.flops, work.necessary);
        Counters::add(&self.ctx.counters.flops_executed, work.executed);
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
        self.encoder.copy_buffer_to_buffer(
            &src.buffer,
            0,
            &dst.buffer,
            offset as u64 * 4,
            src.bytes(),
        );
        Ok(())
    }

    /// Submit without reading anything back.
    pub fn submit(self) -> Result<()> {
        let ctx = self.ctx;
        #[cfg(not(target_arch = "wasm32"))]
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
        ctx.queue.submit([self.encoder.finish()]);
        Counters::add(&ctx.counters.submits, 1);
        #[cfg(not(target_arch = "wasm32"))]
        {
            if let Some(err) = pollster::block_on(scope.pop()) {
                return Err(Error::Gpu(err.to_string()));
            }
            ctx.device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| Error::Gpu(e.to_string()))?;
        }
        ctx.take_uncaptured()
    }

    /// Submit and read `outputs` back as raw 32-bit words in f32 (u32 tensors: use `to_bits`).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn finish_read(self, outputs: &[&Tensor]) -> Result<Vec<Vec<f32>>> {
        pollster::block_on(self.finish_read_async(outputs))
    }

    /// [`Recorder::finish_read`] as a future: the only way in a browser, where mapping a buffer
    /// completes on the event loop.
    pub async fn finish_read_async(mut self, outputs: &[&Tensor]) -> Result<Vec<Vec<f32>>> {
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
        let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read-back"),
            size: total.max(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut offset = 0;
        for t in outputs {
            self.encoder
                .copy_buffer_to_buffer(&t.buffer, 0, &staging, offset, t.bytes());
            offset += t.bytes();
        }
        self.submit()?;
        let (send, mapped) = oneshot();
        staging.map_async(wgpu::MapMode::Read, .., send);
        #[cfg(not(target_arch = "wasm32"))]
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(e.to_string()))?;
        mapped
            .await
            .map_err(|e| Error::Gpu(format!("mapping the read-back buffer: {e}")))?;
        let view = staging
            .get_mapped_range(..)
            .map_err(|e| Error::Gpu(e.to_string()))?;
        let all: &[f32] = bytemuck::cast_slice(&view);
        let mut out = Vec::with_capacity(outputs.len());
        let mut at = 0;
        for t in outputs {
            out.push(all[at..at + t.len()].to_vec());
            at += t.len();
        }
        drop(view);
        staging.unmap();
        Counters::add(&ctx.counters.read_backs, 1);
        Counters::add(&ctx.counters.bytes_read_back, total);
        Ok(out)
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
