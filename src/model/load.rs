//! Taking the weights' tensors as the model graph needs them, in the style of candle's
//! `VarBuilder`: each `take` names a tensor and the shape the config implies, checks it and
//! marks it used; `finish` refuses a file with tensors nothing took. The loaders of each part
//! (`temporal`, `resnet`, `graph`) are thus the only description of what a config needs.

use std::cell::RefCell;
use std::collections::BTreeSet;

use crate::config::ArmLstm;
use crate::error::{Error, Result};
use crate::gpu::{Context, Tensor};
use crate::io::tensors::HostTensor;
use crate::model::Weights;

pub(crate) struct TensorLoader<'a> {
    pub ctx: &'a Context,
    weights: &'a Weights,
    used: RefCell<BTreeSet<String>>,
    /// Put before every name taken: `member{i}.` while an ensemble's member i loads.
    prefix: RefCell<String>,
}

impl<'a> TensorLoader<'a> {
    pub fn new(ctx: &'a Context, weights: &'a Weights) -> Self {
        TensorLoader {
            ctx,
            weights,
            used: RefCell::new(BTreeSet::new()),
            prefix: RefCell::new(String::new()),
        }
    }

    /// Take the tensors of member `i` of the file's ensemble from here on (nothing to do for
    /// a single model, whose names have no prefix).
    pub fn member(&self, i: usize) {
        if self.weights.meta.members > 1 {
            *self.prefix.borrow_mut() = format!("member{i}.");
        }
    }

    pub(crate) fn err(&self, m: String) -> Error {
        Error::file(&self.weights.path, m)
    }

    /// The config that decides which tensors a file needs: the variant, and where the arm
    /// LSTMs sit when that is not the paper's place.
    fn model_desc(&self) -> String {
        let meta = &self.weights.meta;
        let m = &meta.model;
        let desc = match m.arm_lstm {
            ArmLstm::Parallel => format!("variant {}", m.variant.name()),
            ArmLstm::Bottleneck => format!("variant {}, arm_lstm bottleneck", m.variant.name()),
        };
        match meta.members {
            1 => desc,
            k => format!("{desc}, {k} members"),
        }
    }

    /// Tensor `name` (of the member loading), which must be float32 with `shape` and finite,
    /// read to the host.
    pub fn take(&self, name: &str, shape: &[usize]) -> Result<HostTensor> {
        let name = &self.named(name);
        let file = &self.weights.file;
        match file.shape(name) {
            None => {
                return Err(self.err(format!(
                    "tensor '{name}' is missing ({}, shape {shape:?} expected)",
                    self.model_desc()
                )))
            }
            Some(s) if s != shape => {
                return Err(self.err(format!(
                    "tensor '{name}' has shape {s:?}, the config implies {shape:?}"
                )))
            }
            Some(_) if !file.is_f32(name) => {
                return Err(self.err(format!("tensor '{name}' must be float32")))
            }
            Some(_) => {}
        }
        self.used.borrow_mut().insert(name.to_string());
        file.f32(name)
    }

    /// [`TensorLoader::take`], uploaded as it is.
    pub fn upload(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let t = self.take(name, shape)?;
        self.ctx.upload(&self.named(name), &t.shape, &t.data)
    }

    /// `name` as the file names it for the member loading.
    fn named(&self, name: &str) -> String {
        format!("{}{name}", self.prefix.borrow())
    }

    /// Fail on any tensor of the file that no part took.
    pub fn finish(self) -> Result<()> {
        let desc = self.model_desc();
        let used = self.used.into_inner();
        let unexpected: Vec<&str> = self
            .weights
            .file
            .names()
            .filter(|n| !used.contains(*n))
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect();
        if unexpected.is_empty() {
            return Ok(());
        }
        Err(Error::file(
            &self.weights.path,
            format!("unexpected tensors for {desc}: {}", unexpected.join(", ")),
        ))
    }
}
