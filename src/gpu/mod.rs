//! The GPU layer: adapter selection and device ([`context`]), tensors in storage buffers
//! ([`tensor`]), the pipeline cache and typed kernel parameters ([`pipeline`]), reusable
//! intermediate buffers ([`pool`]), time per kernel ([`profile`]) and the command recorder that batches every dispatch of a
//! piece of work into one encoder with a single read-back ([`recorder`]).

pub mod context;
mod params;
pub mod pipeline;
pub mod pool;
pub mod profile;
pub mod recorder;
pub mod tensor;

pub use context::{AdapterSummary, Context, ContextOptions, Counters, KernelFamily};
pub use pipeline::{Binding, KernelParams, KernelSpec, Shader};
pub use pool::BufferPool;
pub use profile::KernelTime;
pub use recorder::{HostData, Recorder};
pub use tensor::Tensor;
