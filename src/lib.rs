//! mrgnet: MRG-Net surgical gesture recognition on WebGPU compute shaders.
//!
//! # The API
//! - A device: [`Context`] (`Context::new(&ContextOptions::from_env())`), a cheap, cloned handle
//!   that many models share.
//! - A model: [`model::Weights::load`] a weights file, [`model::Session::new`] over a context;
//!   [`model::Session::run`] a trial's [`model::Inputs`] to [`model::Outputs`], or
//!   [`report::predict`] a [`io::jigsaws::Trial`] (read by [`io::jigsaws::Dataset`]) to a
//!   [`report::Prediction`] with segments and [`metrics`].
//! - Live: [`model::Session::stream`] (one stream) and [`model::Session::streams`] (a batch),
//!   pushed a [`model::stream::Sample`] at a time, returning [`model::stream::Final`] labels; a
//!   latency budget with [`model::Session::set_delay`] or `stream_with_delay`.
//! - Errors: the one [`Error`] type, naming the file, tensor or row.
//!
//! The layers under it are public for the tests, benchmarks and the other crates of the
//! repository (`web/engine`, `python/`), and may change: [`gpu`] (adapter and device, tensors,
//! the pipeline cache, the buffer pool, the recorder), `kernels` (one module per WGSL kernel
//! family), `reference` (the same operations as plain CPU loops, the tests' ground truth),
//! [`config`] (the weights' metadata), [`trial`], [`io`] (file formats), `bench` and `rng`. See
//! `ARCHITECTURE.md`.

#[cfg(not(target_arch = "wasm32"))]
#[doc(hidden)]
pub mod bench;
pub mod config;
pub mod error;
pub mod gpu;
pub mod io;
#[doc(hidden)]
pub mod kernels;
pub mod metrics;
pub mod model;
#[doc(hidden)]
pub mod reference;
pub mod report;
#[doc(hidden)]
pub mod rng;
pub mod trial;

pub use error::{Error, Result};
pub use gpu::{Context, ContextOptions, Recorder, Tensor};
