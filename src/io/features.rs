//! Precomputed per-sample video features: the shared data's `split_k.safetensors` (one
//! `[T, 128]` float16 tensor per trial plus its `.frames`), a plain safetensors file with one
//! `[T, D]` tensor, or a `.npy` array.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::tensors::{npy_from_bytes, TensorFile, NPY_MAGIC};
use crate::io::transcription::MAX_FRAME;

/// Features of one trial and, where the file says, the 30 Hz frame number of each sample.
#[derive(Debug, Clone)]
pub struct Features {
    pub path: String,
    pub t: usize,
    pub dim: usize,
    pub data: Vec<f32>,
    pub frames: Option<Vec<usize>>,
}

impl Features {
    /// Error unless each sample has `dim` values (the model's feature size).
    pub fn expect_dim(&self, dim: usize) -> Result<()> {
        if self.dim != dim {
            return Err(Error::file(
                &self.path,
                format!("features are {}-d, the model takes {dim}", self.dim),
            ));
        }
        Ok(())
    }

    /// The rows the model takes: every row where the frame numbers step by the model's `stride`
    /// (or the file has none), every (stride / step)-th from the first where they step by a
    /// divisor of it (10 Hz features for a 3.3 Hz model). Error where the step varies or does
    /// not divide the stride: features at another rate would be read against the kinematics and
    /// labels at the wrong times.
    pub fn at_stride(mut self, stride: usize) -> Result<Features> {
        let Some(f) = &self.frames else {
            return Ok(self);
        };
        // Files' frame numbers increase (checked when read); checked here too, for callers
        // that build features themselves.
        let step = if f.len() > 1 {
            f[1].saturating_sub(f[0])
        } else {
            stride
        };
        let uneven = f
            .windows(2)
            .position(|w| w[1].checked_sub(w[0]) != Some(step));
        if let Some(i) = uneven.or((step == 0 || !stride.is_multiple_of(step)).then_some(0)) {
            return Err(Error::file(
                &self.path,
                format!(
                    "its frame numbers (`.frames`) {} and {} of rows {i} and {} are {} apart; \
                     the model takes a sample every {stride} frames, so the rows must be \
                     evenly spaced by {stride} or a divisor of it",
                    f[i],
                    f[i + 1],
                    i + 1,
                    f[i + 1] as i64 - f[i] as i64
                ),
            ));
        }
        let every = stride / step;
        if every > 1 {
            let rows: Vec<usize> = (0..self.t).step_by(every).collect();
            let dim = self.dim;
            self.frames = Some(rows.iter().map(|&r| f[r]).collect());
            self.data = rows
                .iter()
                .flat_map(|&r| self.data[r * dim..(r + 1) * dim].iter().copied())
                .collect();
            self.t = rows.len();
        }
        Ok(self)
    }
}

/// Read `trial`'s features from a split file, or the only tensor of a plain file.
pub fn read_features(path: &Path, trial: Option<&str>) -> Result<Features> {
    let shown = path.display().to_string();
    features_from_bytes(&shown, &crate::io::read::read_file(path)?, trial)
}

/// Features from a file's bytes (what a browser has): a `.npy` array, told by its magic
/// whatever the file's name, else a safetensors file; `shown` names it.
pub fn features_from_bytes(shown: &str, bytes: &[u8], trial: Option<&str>) -> Result<Features> {
    if bytes.starts_with(NPY_MAGIC) {
        let t = npy_from_bytes(shown, bytes)?;
        return from_host(shown, t.shape, t.data, None);
    }
    from_tensor_file(&TensorFile::from_bytes(shown, bytes)?, trial)
}

fn from_tensor_file(file: &TensorFile, trial: Option<&str>) -> Result<Features> {
    let shown = file.path.clone();
    let mut names: Vec<&str> = file.names().filter(|n| !n.ends_with(".frames")).collect();
    names.sort();
    let name = match trial {
        Some(tr) if file.contains(tr) => tr.to_string(),
        Some(tr) => {
            return Err(Error::file(
                &shown,
                format!(
                    "no features for trial '{tr}' (it has {} trials, e.g. {})",
                    names.len(),
                    names.first().unwrap_or(&"none")
                ),
            ))
        }
        None if names.len() == 1 => names[0].to_string(),
        None => {
            return Err(Error::file(
                &shown,
                format!(
                    "holds {} tensors; name the trial to take (--trial, or the page's \
                     Trial name)",
                    names.len()
                ),
            ))
        }
    };
    let t = file.f32(&name)?;
    let frames = if file.contains(&format!("{name}.frames")) {
        let (shape, f) = file.i64(&format!("{name}.frames"))?;
        let [_] = shape[..] else {
            return Err(Error::file(
                &shown,
                format!("'{name}.frames' must be one frame number per row, got shape {shape:?}"),
            ));
        };
        let past = |&v: &i64| v < 0 || v > MAX_FRAME as i64;
        if f.iter().any(past) || f.windows(2).any(|w| w[1] <= w[0]) {
            return Err(Error::file(
                &shown,
                format!("'{name}.frames' must be increasing frame numbers from 0 to {MAX_FRAME}"),
            ));
        }
        Some(f.into_iter().map(|v| v as usize).collect())
    } else {
        None
    };
    from_host(&shown, t.shape, t.data, frames)
}

fn from_host(
    path: &str,
    shape: Vec<usize>,
    data: Vec<f32>,
    frames: Option<Vec<usize>>,
) -> Result<Features> {
    let [t, dim] = shape[..] else {
        return Err(Error::file(
            path,
            format!("features must be [T, D], got shape {shape:?}"),
        ));
    };
    if t == 0 {
        return Err(Error::file(path, "features have no samples"));
    }
    if let Some(f) = &frames {
        if f.len() != t {
            return Err(Error::file(
                path,
                format!("{} frame numbers for {t} feature rows", f.len()),
            ));
        }
    }
    Ok(Features {
        path: path.to_string(),
        t,
        dim,
        data,
        frames,
    })
}
