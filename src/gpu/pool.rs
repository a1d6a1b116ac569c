//! Intermediate buffers kept between runs, by name: a run of the same shape reuses every one
//! (and so every cached bind group). A pool keeps up to `shapes` buffers per name, of different
//! shapes (a model run at several speeds has a trial length per speed), the least recently used
//! giving way to a new shape; the default keeps one, so a new trial length replaces it.

use std::collections::HashMap;

use crate::error::Result;
use crate::gpu::tensor::DType;
use crate::gpu::{Context, Tensor};

pub struct BufferPool {
    /// Each name's buffers, the most recently used last.
    buffers: HashMap<String, Vec<Tensor>>,
    shapes: usize,
}

impl Default for BufferPool {
    fn default() -> Self {
        BufferPool::with_shapes(1)
    }
}

impl BufferPool {
    /// A pool keeping up to `shapes` buffers of each name (at least one).
    pub fn with_shapes(shapes: usize) -> Self {
        BufferPool {
            buffers: HashMap::new(),
            shapes: shapes.max(1),
        }
    }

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
        let kept = self.buffers.entry(name.to_string()).or_default();
        if let Some(i) = kept
            .iter()
            .position(|t| t.shape() == shape && t.dtype() == dtype)
        {
            let t = kept.remove(i);
            kept.push(t.clone());
            return Ok(t);
        }
        let t = match dtype {
            DType::F32 => ctx.zeros(name, shape)?,
            DType::U32 => ctx.zeros_u32(name, shape)?,
        };
        if kept.len() == self.shapes {
            kept.remove(0);
        }
        kept.push(t.clone());
        Ok(t)
    }
}
