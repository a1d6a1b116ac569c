//! Dispatch parameters: each recording's go into one uniform buffer, a slot per dispatch, bound
//! as bind group 1 at a dynamic offset. A recorder leases a block (a buffer and its bind group)
//! from the context from encoding to its submit, so recorders on other threads lease others
//! and no lock is held meanwhile; a bigger block for a longer recording replaces none of the
//! storage bind groups (group 0) the cache holds.

use crate::gpu::context::{Context, Counters};

/// The largest parameter struct a kernel may declare (checked at compile time per kernel).
pub(crate) const MAX_PARAMS_BYTES: usize = 80;

/// Bytes per dispatch in a parameter block: the largest parameter struct, rounded up to the offset
/// alignment dynamic offsets need.
pub(crate) fn slot_size(ctx: &Context) -> u64 {
    (MAX_PARAMS_BYTES as u64)
        .next_multiple_of(ctx.limits.min_uniform_buffer_offset_alignment.max(16) as u64)
}

/// A uniform buffer of parameter slots and its bind group (the context's `params_layout`).
pub(crate) struct ParamBlock {
    pub(crate) buffer: wgpu::Buffer,
    pub(crate) bind_group: wgpu::BindGroup,
}

/// Parameter blocks kept for reuse: as many as recorders ran at once, a few.
const PARAM_BLOCKS_KEPT: usize = 8;

/// Every kernel's parameter layout: one uniform, at a dynamic offset, of up to one slot.
pub(crate) fn new_params_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("params"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                // WGSL rounds a uniform struct up to 16 bytes.
                min_binding_size: wgpu::BufferSize::new(
                    (MAX_PARAMS_BYTES as u64).next_multiple_of(16),
                ),
            },
            count: None,
        }],
    })
}

/// A parameter block holding `params`, written for the next submit:
/// the smallest free one that fits, or a new one. It is the recorder's until its submit,
/// then goes back (`give_back`): a queue write lands before the next submit and
/// after every earlier one, so a later recorder's parameters in the same block never reach
/// this recorder's commands.
pub(crate) fn lease(ctx: &Context, params: &[u8]) -> ParamBlock {
    let need = (params.len() as u64).max(slot_size(ctx));
    let taken = {
        let mut free = ctx.params.lock().unwrap();
        let best = (0..free.len())
            .filter(|&i| free[i].buffer.size() >= need)
            .min_by_key(|&i| free[i].buffer.size());
        best.map(|i| free.swap_remove(i))
    };
    let block = taken.unwrap_or_else(|| {
        let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: need.next_power_of_two().max(16 * slot_size(ctx)),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("params"),
            layout: &ctx.params_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &buffer,
                    offset: 0,
                    size: wgpu::BufferSize::new(slot_size(ctx)),
                }),
            }],
        });
        Counters::add(&ctx.counters.buffers_created, 1);
        Counters::add(&ctx.counters.bind_groups_created, 1);
        ParamBlock { buffer, bind_group }
    });
    if !params.is_empty() {
        ctx.queue.write_buffer(&block.buffer, 0, params);
        Counters::add(&ctx.counters.bytes_uploaded, params.len() as u64);
    }
    block
}

/// `block` free again, once the submit that reads it is queued; the smallest of more than
/// [`PARAM_BLOCKS_KEPT`] is dropped.
pub(crate) fn give_back(ctx: &Context, block: ParamBlock) {
    let mut free = ctx.params.lock().unwrap();
    free.push(block);
    if free.len() > PARAM_BLOCKS_KEPT {
        let smallest = (0..free.len())
            .min_by_key(|&i| free[i].buffer.size())
            .expect("more than kept");
        free.swap_remove(smallest);
    }
}
