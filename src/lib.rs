//! mrgnet: MRG-Net surgical gesture recognition on WebGPU compute shaders.
//!
//! Layers, bottom up (see `ARCHITECTURE.md`): [`gpu`] (adapter, device, tensors, pipeline cache,
//! recorder), [`kernels`] (one module per WGSL kernel family), [`reference`] (plain CPU versions
//! of every kernel, the ground truth for tests).

#[cfg(not(target_arch = "wasm32"))]
pub mod bench;
pub mod error;
pub mod gpu;
pub mod io;
pub mod kernels;
pub mod metrics;
pub mod model;
pub mod reference;
pub mod report;
pub mod rng;

pub use error::{Error, Result};
pub use gpu::{Context, ContextOptions, Recorder, Tensor};
