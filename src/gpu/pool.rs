//! Intermediate buffers kept between runs, by name: a run reuses the buffer of each name it
//! asks for, viewed with the shape it asks for, where that fits (a shorter trial, a run at
//! another speed, another member of an ensemble: so every cached bind group too); a larger one
//! replaces it. Kernels read only what their parameters say, so a view's spare tail is never
//! touched.

use std::collections::HashMap;

use crate::error::Result;
use crate::gpu::tensor::DType;
use crate::gpu::{Context, Tensor};

#[derive(Default)]
pub struct BufferPool {
    buffers: HashMap<String, Tensor>,
}

impl BufferPool {
    /// The f32 buffer `name` viewed with `shape`.
    pub fn get(&mut self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.get_typed(ctx, name, shape, DType::F32)
    }

    /// The u32 buffer `name` viewed with `shape`.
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
        if let Some(t) = self.buffers.get(name).filter(|t| t.dtype() == dtype) {
            if let Some(v) = t.view(shape) {
                return Ok(v);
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
