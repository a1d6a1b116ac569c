//! Intermediate buffers kept between runs, by name: a run of the same shape reuses every one
//! (and so every cached bind group); a new shape replaces the buffer of that name.

use std::collections::HashMap;

use crate::error::Result;
use crate::gpu::tensor::DType;
use crate::gpu::{Context, Tensor};

#[derive(Default)]
pub struct BufferPool {
    buffers: HashMap<String, Tensor>,
}

impl BufferPool {
    /// The f32 buffer `name` with `shape`.
    pub fn get(&mut self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.get_typed(ctx, name, shape, DType::F32)
    }

    /// The u32 buffer `name` with `shape`.
    pub fn get_u32(&mut self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.get_typed(ctx, name, shape, DType::U32)
    }

    fn get_typed(
        &mut self,
        ctx: &Context,
        name: &str,
        shape: &[usize],
        dtype: DType,
    ) -> Result<Tensor> {
        if let Some(t) = self.buffers.get(name) {
            if t.shape() == shape && t.dtype() == dtype {
                return Ok(t.clone());
            }
        }
        let t = match dtype {
            DType::F32 => ctx.zeros(name, shape)?,
            DType::U32 => ctx.zeros_u32(name, shape)?,
        };
        self.buffers.insert(name.to_string(), t.clone());
        Ok(t)
    }
}
