//! Live samples from a robot's logger (`mrgnet stream --stdin`): one line per 30 Hz frame, the
//! frame's kinematics row as in the JIGSAWS files (76 numbers), then for video models that
//! frame's feature vector. Every malformed line is an error naming its number.

use std::io::BufRead;

use crate::config::WeightsMeta;
use crate::error::{Error, Result};
use crate::io::kinematics::{parse_value, row_inputs, NO_POSE, Z_OVERFLOW};

/// One frame of a live stream: both arms' z-scored model inputs (for models that take
/// kinematics) and the video features (for models that take video).
#[derive(Debug, Clone, PartialEq)]
pub struct LiveFrame {
    pub arms: Option<(Vec<f32>, Vec<f32>)>,
    pub features: Option<Vec<f32>>,
}

/// The numbers a line must hold for this model.
pub fn columns(meta: &WeightsMeta) -> usize {
    let video = meta.model.variant.uses_video();
    meta.kin_columns + if video { meta.model.feature_dim } else { 0 }
}

/// Parse line `n` (1-based) of `source`.
pub fn parse_line(source: &str, n: usize, line: &str, meta: &WeightsMeta) -> Result<LiveFrame> {
    let at = || format!("{source}:{n}");
    let mut vals = Vec::with_capacity(columns(meta));
    for tok in line.split_whitespace() {
        vals.push(parse_value(tok, at)?);
    }
    frame_of(&vals, at, meta)
}

/// One frame from its numbers, as a line holds them: the kinematics row, then for a video
/// model its features. `at` names the frame in errors.
pub fn frame_of(vals: &[f64], at: impl Fn() -> String, meta: &WeightsMeta) -> Result<LiveFrame> {
    let want = columns(meta);
    if vals.len() != want {
        let video = if meta.model.variant.uses_video() {
            format!(" and {} video features", meta.model.feature_dim)
        } else {
            String::new()
        };
        return Err(Error::file(
            at(),
            format!(
                "{} numbers, expected {want}: {} kinematic columns{video}",
                vals.len(),
                meta.kin_columns
            ),
        ));
    }
    let (row, feats) = vals.split_at(meta.kin_columns);
    let arms = match (&meta.normalisation, meta.model.variant.uses_kinematics()) {
        // A live model is causal, and no causal model centres on the trial's pose (refused at
        // load), so nothing is subtracted.
        (Some(norm), true) => Some(
            row_inputs(row, meta, norm, &NO_POSE).ok_or_else(|| Error::file(at(), Z_OVERFLOW))?,
        ),
        _ => None,
    };
    let features = meta
        .model
        .variant
        .uses_video()
        .then(|| feats.iter().map(|&v| v as f32).collect());
    Ok(LiveFrame { arms, features })
}

/// The longest line a live stream takes. A line holds one frame, a few kilobytes of numbers; a
/// cap keeps input without newlines from growing memory without bound.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// Read line `n` (1-based) of `source` into `buf`, without its line ending (and line 1 without
/// a UTF-8 byte order mark). `Ok(false)` at the end of input; an error for a line longer than
/// [`MAX_LINE_BYTES`], not UTF-8, or cut off by the end of input (no newline after it).
pub fn read_line(r: &mut impl BufRead, source: &str, n: usize, buf: &mut String) -> Result<bool> {
    let at = format!("{source}:{n}");
    let mut bytes = Vec::new();
    let cap = MAX_LINE_BYTES as u64 + 1;
    let got = std::io::Read::take(&mut *r, cap)
        .read_until(b'\n', &mut bytes)
        .map_err(|e| Error::io(&at, "read", &e))?;
    if got == 0 {
        return Ok(false);
    }
    if bytes.last() == Some(&b'\n') {
        bytes.pop();
        if bytes.last() == Some(&b'\r') {
            bytes.pop();
        }
    } else if got as u64 == cap {
        return Err(Error::file(
            at,
            format!("line longer than {} MiB", MAX_LINE_BYTES >> 20),
        ));
    } else if !bytes.iter().all(u8::is_ascii_whitespace) {
        // The input ended inside a line: a producer killed mid-write leaves its last number
        // cut, which would read as another value.
        return Err(Error::file(
            at,
            "the input ends inside this line (no newline after it): a frame cut off, not taken",
        ));
    }
    // A UTF-8 byte order mark, as some editors write, before the first line (the file
    // readers strip it too).
    if n == 1 && bytes.starts_with(b"\xEF\xBB\xBF") {
        bytes.drain(..3);
    }
    *buf = String::from_utf8(bytes).map_err(|_| Error::file(at, "not UTF-8 text"))?;
    Ok(true)
}
