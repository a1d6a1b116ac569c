//! The training tool's weights file: the safetensors tensors and the `mrgnet` metadata, parsed
//! and checked. Which tensors a config needs is said once, by the model as it loads them
//! (`TensorLoader`, in `model/load.rs`).

use std::path::Path;

use crate::config::WeightsMeta;
use crate::error::{Error, Result};
use crate::io::tensors::TensorFile;

pub struct Weights {
    pub path: String,
    pub meta: WeightsMeta,
    pub(crate) file: TensorFile,
}

impl Weights {
    pub fn load(path: &Path) -> Result<Weights> {
        Self::parse(TensorFile::open(path)?)
    }

    /// The same from bytes already in memory (the browser build has no file system).
    pub fn from_bytes(name: &str, bytes: &[u8]) -> Result<Weights> {
        Self::parse(TensorFile::from_bytes(name, bytes)?)
    }

    fn parse(file: TensorFile) -> Result<Weights> {
        let path = file.path.clone();
        let json = file.metadata.get("mrgnet").ok_or_else(|| {
            Error::file(&path, "no 'mrgnet' entry in the safetensors metadata: not a weights file written by `python -m tools` (docs/weights.md)")
        })?;
        let meta = WeightsMeta::parse(&path, json)?;
        Ok(Weights { path, meta, file })
    }
}
