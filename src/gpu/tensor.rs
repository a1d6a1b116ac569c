//! A tensor is a storage buffer plus its shape and a name used in error messages. Row-major,
//! f32 unless it holds indices (u32: argmax results, graph edges).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Weak};

use wgpu::util::DeviceExt;

use crate::error::{Error, Result};
use crate::gpu::context::{Context, Counters};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    F32,
    U32,
}

/// A process-wide unique id (buffers, kernels): never reused, so a cache keyed by ids cannot
/// mistake a new buffer for a freed one.
pub(crate) fn next_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// Counts a buffer's bytes as alive until its last view is dropped.
#[derive(Debug)]
pub(crate) struct Allocation {
    id: u64,
    bytes: u64,
    live: Arc<AtomicU64>,
}

impl Drop for Allocation {
    fn drop(&mut self) {
        self.live.fetch_sub(self.bytes, Ordering::Relaxed);
    }
}

#[derive(Debug, Clone)]
pub struct Tensor {
    _alloc: Arc<Allocation>,
    pub(crate) buffer: wgpu::Buffer,
    shape: Vec<usize>,
    dtype: DType,
    name: Arc<str>,
    /// A buffer leased from a pool ([`crate::gpu::BufferPool::lease`]) goes back to it when
    /// the lease's last handle is dropped.
    lease: Option<Arc<crate::gpu::pool::Lease>>,
}

impl Tensor {
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    pub fn dtype(&self) -> DType {
        self.dtype
    }
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn bytes(&self) -> u64 {
        self.len() as u64 * 4
    }
    /// The buffer's id, shared by every view of it.
    pub(crate) fn buffer_id(&self) -> u64 {
        self._alloc.id
    }
    /// Dead once every view of the buffer is dropped (the bind group cache evicts on it).
    pub(crate) fn liveness(&self) -> Weak<Allocation> {
        Arc::downgrade(&self._alloc)
    }
    /// Elements the buffer holds (a view may use fewer).
    pub(crate) fn capacity(&self) -> usize {
        (self._alloc.bytes / 4) as usize
    }

    /// The buffer's first elements viewed with `shape`, which must fit it: a pooled buffer
    /// reused by a shorter run. Kernels read only what their parameters say (none reads an
    /// array's length), so the rest of the buffer is never touched.
    pub(crate) fn view(&self, shape: &[usize]) -> Option<Tensor> {
        (shape.iter().product::<usize>() <= self.capacity()).then(|| Tensor {
            shape: shape.to_vec(),
            ..self.clone()
        })
    }

    /// The buffer `name`d and viewed with `shape` under `lease`, which it keeps (every clone
    /// and view of it does).
    pub(crate) fn leased(
        &self,
        name: &str,
        shape: &[usize],
        lease: Arc<crate::gpu::pool::Lease>,
    ) -> Option<Tensor> {
        let mut t = self.view(shape)?;
        t.name = name.into();
        t.lease = Some(lease);
        Some(t)
    }

    /// The same buffer without its lease: what a recorded op holds, so that a buffer goes back
    /// to its pool once the code that encodes drops its last handle, and a later op of the
    /// same recording may take it (ops run in the order they were recorded).
    pub(crate) fn unleased(&self) -> Tensor {
        Tensor {
            lease: None,
            ..self.clone()
        }
    }

    /// The same buffer viewed with another shape of the same size.
    pub fn reshaped(&self, shape: &[usize]) -> Result<Tensor> {
        if shape.iter().product::<usize>() != self.len() {
            return Err(Error::shape(
                "reshape",
                format!(
                    "tensor '{}' {:?} cannot be viewed as {:?}",
                    self.name, self.shape, shape
                ),
            ));
        }
        Ok(Tensor {
            shape: shape.to_vec(),
            ..self.clone()
        })
    }

    /// Error unless the shape is exactly `want`.
    pub fn expect_shape(&self, op: &'static str, want: &[usize]) -> Result<()> {
        if self.shape != want {
            return Err(Error::shape(
                op,
                format!(
                    "tensor '{}' has shape {:?}, expected {:?}",
                    self.name, self.shape, want
                ),
            ));
        }
        Ok(())
    }
    /// Error unless the element type is `want`.
    pub fn expect_dtype(&self, op: &'static str, want: DType) -> Result<()> {
        if self.dtype != want {
            return Err(Error::shape(
                op,
                format!(
                    "tensor '{}' holds {:?}, expected {want:?}",
                    self.name, self.dtype
                ),
            ));
        }
        Ok(())
    }
    /// Error unless the tensor has `rank` dimensions; returns them.
    pub fn dims<const R: usize>(&self, op: &'static str) -> Result<[usize; R]> {
        self.shape.as_slice().try_into().map_err(|_| {
            Error::shape(
                op,
                format!(
                    "tensor '{}' has shape {:?}, expected {} dimensions",
                    self.name, self.shape, R
                ),
            )
        })
    }
}

impl Context {
    fn check_size(&self, name: &str, shape: &[usize]) -> Result<u64> {
        let len: usize = shape.iter().product();
        if len == 0 {
            return Err(Error::shape(
                "tensor",
                format!("tensor '{name}' with shape {shape:?} is empty"),
            ));
        }
        let bytes = len as u64 * 4;
        let what = format!("tensor '{name}' {shape:?}");
        if bytes > self.limits.max_buffer_size {
            return Err(Error::TooLarge {
                what,
                size: bytes,
                limit: self.limits.max_buffer_size,
                limit_name: "max_buffer_size",
            });
        }
        // Every tensor is bound whole to a shader, so it must fit one storage binding.
        if bytes > self.limits.max_storage_buffer_binding_size {
            return Err(Error::TooLarge {
                what,
                size: bytes,
                limit: self.limits.max_storage_buffer_binding_size,
                limit_name: "max_storage_buffer_binding_size",
            });
        }
        Ok(bytes)
    }

    fn make(
        &self,
        name: &str,
        shape: &[usize],
        dtype: DType,
        contents: Option<&[u8]>,
    ) -> Result<Tensor> {
        let bytes = self.check_size(name, shape)?;
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let buffer = match contents {
            Some(data) => {
                debug_assert_eq!(data.len() as u64, bytes);
                Counters::add(&self.counters.bytes_uploaded, bytes);
                self.device
                    .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                        label: Some(name),
                        contents: data,
                        usage,
                    })
            }
            None => self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(name),
                size: bytes,
                usage,
                mapped_at_creation: false,
            }),
        };
        let c = &self.counters;
        Counters::add(&c.buffers_created, 1);
        let live = c.live_bytes.fetch_add(bytes, Ordering::Relaxed) + bytes;
        c.peak_bytes.fetch_max(live, Ordering::Relaxed);
        Ok(Tensor {
            _alloc: Arc::new(Allocation {
                id: next_id(),
                bytes,
                live: c.live_bytes.clone(),
            }),
            buffer,
            shape: shape.to_vec(),
            dtype,
            name: name.into(),
            lease: None,
        })
    }

    fn check_len(name: &str, shape: &[usize], got: usize) -> Result<()> {
        let want: usize = shape.iter().product();
        if got != want {
            return Err(Error::shape(
                "tensor",
                format!("tensor '{name}' of shape {shape:?} needs {want} values, got {got}"),
            ));
        }
        Ok(())
    }

    /// A zero-filled f32 tensor (wgpu zero-initialises new buffers).
    pub fn zeros(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.make(name, shape, DType::F32, None)
    }

    /// An f32 tensor holding `data`.
    pub fn upload(&self, name: &str, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        Self::check_len(name, shape, data.len())?;
        self.make(name, shape, DType::F32, Some(bytemuck::cast_slice(data)))
    }

    /// A u32 tensor holding `data`.
    pub fn upload_u32(&self, name: &str, shape: &[usize], data: &[u32]) -> Result<Tensor> {
        Self::check_len(name, shape, data.len())?;
        self.make(name, shape, DType::U32, Some(bytemuck::cast_slice(data)))
    }

    /// A u32 tensor of zeros, for kernels that write indices.
    pub fn zeros_u32(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.make(name, shape, DType::U32, None)
    }

    /// An f32 tensor with every element `value`; tests poison outputs with NaN this way so an
    /// element a kernel forgets to write shows up.
    pub fn filled(&self, name: &str, shape: &[usize], value: f32) -> Result<Tensor> {
        let len = shape.iter().product();
        self.upload(name, shape, &vec![value; len])
    }

    /// A u32 tensor with every element `value`.
    pub fn filled_u32(&self, name: &str, shape: &[usize], value: u32) -> Result<Tensor> {
        let len = shape.iter().product();
        self.upload_u32(name, shape, &vec![value; len])
    }

    /// Overwrite all of `t` with `data` (queued before the next submit; no new buffer).
    pub fn write(&self, t: &Tensor, data: &[f32]) -> Result<()> {
        self.write_all(t, DType::F32, data)
    }

    /// [`Context::write`] for a u32 tensor.
    pub fn write_u32(&self, t: &Tensor, data: &[u32]) -> Result<()> {
        self.write_all(t, DType::U32, data)
    }

    fn write_all<T: bytemuck::Pod>(&self, t: &Tensor, dtype: DType, data: &[T]) -> Result<()> {
        Self::check_len(t.name(), t.shape(), data.len())?;
        t.expect_dtype("write", dtype)?;
        self.queue
            .write_buffer(&t.buffer, 0, bytemuck::cast_slice(data));
        Counters::add(&self.counters.bytes_uploaded, t.bytes());
        Ok(())
    }

    /// Overwrite `data.len()` elements of `t` from element `offset` (a ring buffer's slot).
    pub fn write_at(&self, t: &Tensor, offset: usize, data: &[f32]) -> Result<()> {
        self.write_part(t, DType::F32, offset, data)
    }

    /// [`Context::write_at`] for a u32 tensor.
    pub fn write_u32_at(&self, t: &Tensor, offset: usize, data: &[u32]) -> Result<()> {
        self.write_part(t, DType::U32, offset, data)
    }

    fn write_part<T: bytemuck::Pod>(
        &self,
        t: &Tensor,
        dtype: DType,
        offset: usize,
        data: &[T],
    ) -> Result<()> {
        t.expect_dtype("write", dtype)?;
        if offset + data.len() > t.len() {
            return Err(Error::shape(
                "write",
                format!(
                    "{} values at {offset} do not fit tensor '{}' {:?}",
                    data.len(),
                    t.name,
                    t.shape
                ),
            ));
        }
        self.queue
            .write_buffer(&t.buffer, offset as u64 * 4, bytemuck::cast_slice(data));
        Counters::add(&self.counters.bytes_uploaded, data.len() as u64 * 4);
        Ok(())
    }

    /// Read one f32 tensor back (one submit, one map). For many outputs use
    /// [`crate::gpu::Recorder::finish_read`], which reads them all at once.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn read(&self, t: &Tensor) -> Result<Vec<f32>> {
        pollster::block_on(self.read_async(t))
    }

    /// [`Context::read`] as a future (browsers).
    pub async fn read_async(&self, t: &Tensor) -> Result<Vec<f32>> {
        let rec = crate::gpu::Recorder::new(self);
        rec.finish_read_async(&[t]).await?.remove(0).into_f32()
    }
}
