//! The GPU layer: adapter selection and device ([`context`]), tensors in storage buffers
//! ([`tensor`]), the pipeline cache ([`pipeline`]) and the command recorder that batches every
//! dispatch of a piece of work into one encoder with a single read-back ([`recorder`]).

pub mod context;
pub mod pipeline;
pub mod recorder;
pub mod tensor;

pub use context::{AdapterSummary, Context, ContextOptions, Counters};
pub use pipeline::{Binding, KernelSpec, Shader};
pub use recorder::Recorder;
pub use tensor::Tensor;
