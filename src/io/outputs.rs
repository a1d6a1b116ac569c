//! Per-sample predictions as CSV and JSON, and the recognised transcription.

use std::path::Path;

use serde_json::json;

use crate::error::{Error, Result};
use crate::io::transcription::Segment;
use crate::metrics::TrialMetrics;
use crate::trial::Outputs;

/// Write `text` to `path`, creating folders.
pub fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::io(dir.display(), "create the output folder", &e))?;
    }
    std::fs::write(path, text).map_err(|e| Error::io(path.display(), "write", &e))
}

/// `sample,frame,time_s,gesture[,truth],p_<gesture>...`
pub fn predictions_csv(
    out: &Outputs,
    frames: &[usize],
    gestures: &[String],
    truth: Option<&[usize]>,
    source_rate_hz: f64,
) -> String {
    let mut s = String::from("sample,frame,time_s,gesture");
    if truth.is_some() {
        s.push_str(",truth");
    }
    for g in gestures {
        s.push_str(&format!(",p_{g}"));
    }
    s.push('\n');
    for i in 0..out.t {
        s.push_str(&format!(
            "{i},{},{:.3},{}",
            frames[i],
            frames[i] as f64 / source_rate_hz,
            gestures[out.labels[i]]
        ));
        if let Some(t) = truth {
            s.push_str(&format!(",{}", gestures[t[i]]));
        }
        for p in &out.probs[i * out.classes..(i + 1) * out.classes] {
            s.push_str(&format!(",{p:.6}"));
        }
        s.push('\n');
    }
    s
}

pub fn metrics_json(m: &TrialMetrics) -> serde_json::Value {
    json!({"accuracy": m.accuracy, "edit": m.edit, "f1_10": m.f1_10, "f1_25": m.f1_25, "f1_50": m.f1_50})
}

/// predictions.json as a value: trial, weights, adapter, gestures, per-sample labels,
/// probabilities and logits, segments and metrics.
#[allow(clippy::too_many_arguments)] // a report: each field is its own input
pub fn predictions_value(
    trial: &str,
    weights: &str,
    adapter: &str,
    out: &Outputs,
    frames: &[usize],
    gestures: &[String],
    segments: &[Segment],
    metrics: Option<&TrialMetrics>,
) -> serde_json::Value {
    let samples: Vec<_> = (0..out.t)
        .map(|i| json!({"frame": frames[i], "gesture": gestures[out.labels[i]], "label": out.labels[i], "probs": &out.probs[i * out.classes..(i + 1) * out.classes], "logits": &out.logits[i * out.classes..(i + 1) * out.classes]}))
        .collect();
    let segs: Vec<_> = segments
        .iter()
        .map(|s| json!({"start": s.start, "end": s.end, "gesture": s.gesture}))
        .collect();
    json!({
        "trial": trial,
        "weights": weights,
        "adapter": adapter,
        "gestures": gestures,
        "samples": samples,
        "segments": segs,
        "metrics": metrics.map(metrics_json),
    })
}
