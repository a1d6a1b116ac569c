//! Loading the training tool's weights file: metadata parsed and checked, every expected tensor
//! present with its shape and dtype, nothing unexpected.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::tensors::{HostTensor, TensorFile};
use crate::model::config::{expected_tensors, WeightsMeta};

pub struct Weights {
    pub path: String,
    pub meta: WeightsMeta,
    file: TensorFile,
}

impl Weights {
    pub fn load(path: &Path) -> Result<Weights> {
        Self::check(TensorFile::open(path)?)
    }

    /// The same from bytes already in memory (the browser build has no file system).
    pub fn from_bytes(name: &str, bytes: &[u8]) -> Result<Weights> {
        Self::check(TensorFile::from_bytes(name, bytes)?)
    }

    fn check(file: TensorFile) -> Result<Weights> {
        let path = file.path.clone();
        let json = file.metadata.get("mrgnet").ok_or_else(|| {
            Error::file(&path, "no 'mrgnet' entry in the safetensors metadata: not a weights file written by `python -m tools` (docs/weights.md)")
        })?;
        let meta = WeightsMeta::parse(&path, json)?;
        let expected = expected_tensors(&meta.model);
        for (name, shape) in &expected {
            match file.shape(name) {
                None => {
                    return Err(Error::file(
                        &path,
                        format!(
                            "tensor '{name}' is missing (variant {}, shape {shape:?} expected)",
                            meta.model.variant.name()
                        ),
                    ))
                }
                Some(s) if s != shape.as_slice() => {
                    return Err(Error::file(
                        &path,
                        format!("tensor '{name}' has shape {s:?}, the config implies {shape:?}"),
                    ));
                }
                Some(_) if !file.is_f32(name) => {
                    return Err(Error::file(
                        &path,
                        format!("tensor '{name}' must be float32"),
                    ))
                }
                Some(_) => {}
            }
        }
        let mut unexpected: Vec<&str> = file
            .names()
            .filter(|n| !expected.iter().any(|(e, _)| e == n))
            .collect();
        if !unexpected.is_empty() {
            unexpected.sort();
            return Err(Error::file(
                &path,
                format!(
                    "unexpected tensors for variant {}: {}",
                    meta.model.variant.name(),
                    unexpected.join(", ")
                ),
            ));
        }
        Ok(Weights { path, meta, file })
    }

    /// One tensor as f32 (checked present at load; non-finite values are an error here).
    pub fn tensor(&self, name: &str) -> Result<HostTensor> {
        self.file.f32(name)
    }
}
