//! One trial through a session to everything a user looks at: labels, segments, metrics
//! against the ground truth, and the output files.

use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::io::jigsaws::Trial;
use crate::io::outputs::{predictions_csv, predictions_json, write_file};
use crate::io::ribbon::Ribbon;
use crate::io::transcription::{format_transcription, segments_from_labels, Segment};
use crate::metrics::TrialMetrics;
use crate::model::{Outputs, Session};

pub struct Prediction {
    pub trial: String,
    pub frames: Vec<usize>,
    pub outputs: Outputs,
    /// The recognised transcription, 30 Hz frame numbers.
    pub segments: Vec<Segment>,
    pub truth: Option<Vec<usize>>,
    pub metrics: Option<TrialMetrics>,
}

#[cfg(not(target_arch = "wasm32"))]
pub fn predict(session: &Session, trial: &Trial) -> Result<Prediction> {
    pollster::block_on(predict_async(session, trial))
}

/// [`predict`] as a future (browsers).
pub async fn predict_async(session: &Session, trial: &Trial) -> Result<Prediction> {
    let outputs = session.run_async(&trial.inputs).await?;
    let meta = &session.meta;
    let segments = segments_from_labels(
        &outputs.labels,
        &trial.frames,
        &meta.gestures,
        meta.sample_stride(),
    )?;
    let metrics = trial
        .truth
        .as_ref()
        .map(|t| TrialMetrics::compute(&outputs.labels, t))
        .transpose()?;
    Ok(Prediction {
        trial: trial.name.clone(),
        frames: trial.frames.clone(),
        outputs,
        segments,
        truth: trial.truth.clone(),
        metrics,
    })
}

impl Prediction {
    /// predictions.csv, predictions.json, transcription.txt and ribbon.png under `dir`.
    pub fn write(
        &self,
        session: &Session,
        weights_name: &str,
        dir: &Path,
        descriptions: &[(String, String)],
    ) -> Result<Vec<PathBuf>> {
        let meta = &session.meta;
        let g = &meta.gestures;
        let adapter = session.ctx().adapter.label();
        let paths: Vec<PathBuf> = [
            "predictions.csv",
            "predictions.json",
            "transcription.txt",
            "ribbon.png",
        ]
        .iter()
        .map(|f| dir.join(f))
        .collect();
        write_file(
            &paths[0],
            &predictions_csv(
                &self.outputs,
                &self.frames,
                g,
                self.truth.as_deref(),
                meta.source_rate_hz,
            ),
        )?;
        write_file(
            &paths[1],
            &predictions_json(
                &self.trial,
                weights_name,
                &adapter,
                &self.outputs,
                &self.frames,
                g,
                &self.segments,
                self.metrics.as_ref(),
            ),
        )?;
        write_file(&paths[2], &format_transcription(&self.segments))?;
        let mut rows: Vec<(&str, &[usize])> = Vec::new();
        if let Some(t) = &self.truth {
            rows.push(("Ground truth", t));
        }
        rows.push(("Prediction", &self.outputs.labels));
        let title = match &self.metrics {
            Some(m) => format!(
                "{}   accuracy {:.1}%   edit {:.1}",
                self.trial, m.accuracy, m.edit
            ),
            None => self.trial.clone(),
        };
        Ribbon {
            title,
            rows,
            classes: g,
            descriptions,
            sample_rate_hz: meta.sample_rate_hz,
        }
        .save(&paths[3])?;
        Ok(paths)
    }
}
