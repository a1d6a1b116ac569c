//! mrgnet: MRG-Net surgical gesture recognition on WebGPU compute shaders.
//!
//! Layers, bottom up (see `ARCHITECTURE.md`):
//! - [`gpu`]: adapter and device, tensors, the pipeline cache, the buffer pool, the recorder;
//! - [`kernels`]: one module per WGSL kernel family; [`reference`](mod@reference): the same operations as plain
//!   CPU loops, the tests' ground truth;
//! - [`config`] (the weights' metadata) and [`trial`] (a trial's inputs and outputs): leaves
//!   shared by the layers above;
//! - [`io`]: input and output file formats; [`model`]: the model graph on the GPU;
//! - [`metrics`] and [`report`]: scoring a trial and its outputs; [`bench`](mod@bench): micro-benchmarks;
//! - [`error`]: the one error type; [`rng`]: the tests' and benchmarks' random numbers.

#[cfg(not(target_arch = "wasm32"))]
pub mod bench;
pub mod config;
pub mod error;
pub mod gpu;
pub mod io;
pub mod kernels;
pub mod metrics;
pub mod model;
pub mod reference;
pub mod report;
pub mod rng;
pub mod trial;

pub use error::{Error, Result};
pub use gpu::{Context, ContextOptions, Recorder, Tensor};
