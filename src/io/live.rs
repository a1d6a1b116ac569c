//! Live samples from a robot's logger (`mrgnet stream --stdin`): one line per 30 Hz frame, the
//! frame's kinematics row as in the JIGSAWS files (76 numbers), then for video models that
//! frame's feature vector. Every malformed line is an error naming its number.

use crate::config::WeightsMeta;
use crate::error::{shown, Error, Result};
use crate::io::kinematics::row_inputs;

/// One frame of a live stream: both arms' z-scored model inputs (for models that take
/// kinematics) and the video features (for models that take video).
#[derive(Debug, Clone, PartialEq)]
pub struct LiveFrame {
    pub arms: Option<([f32; 13], [f32; 13])>,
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
    let want = columns(meta);
    let mut vals = Vec::with_capacity(want);
    for tok in line.split_whitespace() {
        let v: f64 = tok
            .parse()
            .map_err(|_| Error::file(at(), format!("'{}' is not a number", shown(tok))))?;
        if !v.is_finite() {
            return Err(Error::file(
                at(),
                format!("NaN or infinite value '{}'", shown(tok)),
            ));
        }
        vals.push(v);
    }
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
        (Some(norm), true) => Some(row_inputs(row, meta, norm)),
        _ => None,
    };
    let features = meta
        .model
        .variant
        .uses_video()
        .then(|| feats.iter().map(|&v| v as f32).collect());
    Ok(LiveFrame { arms, features })
}
