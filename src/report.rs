//! One trial through a session to everything a user looks at: labels, segments, metrics
//! against the ground truth, and the output files.

use std::path::PathBuf;

use crate::config::Upsample;
use crate::error::Result;
#[cfg(not(target_arch = "wasm32"))]
use crate::io::jigsaws::Dataset;
use crate::io::jigsaws::{holding_samples, Trial};
use crate::io::outputs::{predictions_csv, predictions_value, OutputDir};
use crate::io::ribbon::Ribbon;
use crate::io::transcription::{format_transcription, segments_from_labels, Segment};
use crate::metrics::{mean_std, TrialMetrics, METRIC_NAMES};
#[cfg(not(target_arch = "wasm32"))]
use crate::model::stream::{Final, Sample};
use crate::model::{Outputs, Session};

/// The files [`Prediction::write`] writes in its folder.
pub const PREDICTION_FILES: [&str; 4] = [
    "predictions.csv",
    "predictions.json",
    "transcription.txt",
    "ribbon.png",
];

pub struct Prediction {
    pub trial: String,
    /// The 30 Hz frame of each row: the model's samples, or every feature row for a model that
    /// gives the rows it skips the nearest sample's outputs (`upsample: nearest`).
    pub frames: Vec<usize>,
    /// Source frames per row, and rows per second.
    pub stride: usize,
    pub rate_hz: f64,
    /// How many samples the model took (fewer than the rows where it gives the nearest's).
    pub samples: usize,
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
    Prediction::from_outputs(session, trial, outputs)
}

impl Prediction {
    /// What a user looks at, from a trial's outputs (an offline run's or a stream's). A model
    /// that gives the nearest sample's outputs to the feature rows it skips
    /// (`upsample: nearest`) is given at every feature row.
    pub fn from_outputs(session: &Session, trial: &Trial, outputs: Outputs) -> Result<Prediction> {
        let meta = &session.meta;
        let metrics = trial.score(&outputs.labels)?;
        let (frames, outputs, truth, stride, rate_hz) = match (&trial.rows, meta.upsample) {
            (Some(r), Upsample::Nearest) => {
                // The rows' own step: one row per 30 Hz frame, say.
                let step = crate::io::jigsaws::row_step(&r.frames, meta);
                (
                    r.frames.clone(),
                    at_rows(outputs, &r.sample_of_row),
                    r.truth.clone(),
                    step,
                    meta.source_rate_hz / step as f64,
                )
            }
            _ => (
                trial.frames.clone(),
                outputs,
                trial.truth.clone(),
                meta.sample_stride(),
                meta.sample_rate_hz,
            ),
        };
        let segments = segments_from_labels(&outputs.labels, &frames, &meta.gestures, stride)?;
        Ok(Prediction {
            trial: trial.name.clone(),
            frames,
            stride,
            rate_hz,
            samples: trial.frames.len(),
            outputs,
            segments,
            truth,
            metrics,
        })
    }

    /// [`PREDICTION_FILES`] in `dir` (prepared before the inference), all four or none.
    pub fn write(
        &self,
        session: &Session,
        dir: &OutputDir,
        descriptions: &[(String, String)],
    ) -> Result<Vec<PathBuf>> {
        let meta = &session.meta;
        let g = &meta.gestures;
        let adapter = session.ctx().adapter.label();
        let csv = predictions_csv(
            &self.outputs,
            &self.frames,
            g,
            self.truth.as_deref(),
            meta.source_rate_hz,
        );
        let json = predictions_value(
            &self.trial,
            &session.weights_path,
            &adapter,
            &self.outputs,
            &self.frames,
            g,
            &self.segments,
            self.metrics.as_ref(),
        );
        let json = serde_json::to_string_pretty(&json).expect("JSON of plain values");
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
        let ribbon = Ribbon {
            title,
            rows,
            classes: g,
            descriptions,
            sample_rate_hz: self.rate_hz,
        };
        let png = ribbon.png(&dir.path.join(PREDICTION_FILES[3]).display().to_string())?;
        let [csv_name, json_name, transcription_name, ribbon_name] = PREDICTION_FILES;
        dir.write_all(&[
            (csv_name, csv.into_bytes()),
            (json_name, json.into_bytes()),
            (
                transcription_name,
                format_transcription(&self.segments).into_bytes(),
            ),
            (ribbon_name, png),
        ])
    }
}

/// Outputs at the model's samples as outputs at rows, row i taking sample `sample_of_row[i]`'s
/// logits, probabilities and label (intermediates stay at the samples).
fn at_rows(o: Outputs, sample_of_row: &[usize]) -> Outputs {
    let c = o.classes;
    let pick = |v: &[f32]| -> Vec<f32> {
        (sample_of_row.iter())
            .flat_map(|&i| v[i * c..(i + 1) * c].iter().copied())
            .collect()
    };
    Outputs {
        t: sample_of_row.len(),
        classes: c,
        logits: pick(&o.logits),
        probs: pick(&o.probs),
        labels: sample_of_row.iter().map(|&i| o.labels[i]).collect(),
        intermediates: o.intermediates,
    }
}

/// One model's prediction of a trial, for [`comparison_png`]: its name in the picture and the
/// gesture names its class indices stand for.
pub struct Compared {
    pub name: String,
    pub gestures: Vec<String>,
    pub prediction: Prediction,
}

/// Each of `grid`'s frames with the label of the last sample at or before it (samples at
/// `frames`, starting no later than the grid).
fn held_on(grid: &[usize], frames: &[usize], labels: &[usize]) -> Vec<usize> {
    holding_samples(frames, grid)
        .into_iter()
        .map(|i| labels[i])
        .collect()
}

/// Several models' predictions of one trial as one ribbon, under the ground truth (what
/// `mrgnet compare` draws). Models at different rates are drawn at the samples of the one with
/// the most, each band holding a label until its model's next sample. Labels are drawn by
/// gesture name, so models whose gesture lists are ordered differently share one legend; each
/// row's name carries its accuracy and edit score. `png_name` names the picture in errors.
pub fn comparison_png(
    models: &[Compared],
    descriptions: &[(String, String)],
    png_name: &str,
) -> Result<Vec<u8>> {
    let first = models
        .first()
        .ok_or_else(|| crate::Error::usage("a comparison needs at least one model"))?;
    let trial = &first.prediction.trial;
    // The first model's legend, then any gesture only a later model knows.
    let mut classes = first.gestures.clone();
    let mut by_name = |g: &String| match classes.iter().position(|c| c == g) {
        Some(i) => i,
        None => {
            classes.push(g.clone());
            classes.len() - 1
        }
    };
    // The finest model's samples (30 Hz frames; the first such model's if several have as
    // many) are every band's, so the bands line up.
    let fine = models
        .iter()
        .rev()
        .max_by_key(|m| m.prediction.frames.len())
        .expect("at least one model");
    let grid = &fine.prediction.frames;
    let mut rows: Vec<(String, Vec<usize>)> = Vec::new();
    if let Some(truth) = &fine.prediction.truth {
        let labels = truth.iter().map(|&c| by_name(&fine.gestures[c])).collect();
        rows.push(("Ground truth".into(), labels));
    }
    for m in models {
        let p = &m.prediction;
        let (start, fine_start) = (p.frames.first(), grid.first());
        let ends_within = p.frames.last() <= grid.last();
        if start != fine_start
            || !ends_within
            || !p.frames.iter().all(|f| grid.binary_search(f).is_ok())
        {
            return Err(crate::Error::usage(format!(
                "{}: {} samples of {trial} from frame {}, but {} has {} from frame {}: models \
                 compared must take their samples from the same frames",
                m.name,
                p.frames.len(),
                start.map_or(0, |f| *f),
                fine.name,
                grid.len(),
                fine_start.map_or(0, |f| *f),
            )));
        }
        let name = match &p.metrics {
            Some(x) => format!("{}  {:.1}% / {:.1}", m.name, x.accuracy, x.edit),
            None => m.name.clone(),
        };
        let labels = held_on(grid, &p.frames, &p.outputs.labels)
            .iter()
            .map(|&c| by_name(&m.gestures[c]))
            .collect();
        rows.push((name, labels));
    }
    let title = match first.prediction.metrics {
        Some(_) => format!("{trial}   (after each name: accuracy % / edit)"),
        None => trial.clone(),
    };
    Ribbon {
        title,
        rows: rows
            .iter()
            .map(|(n, l)| (n.as_str(), l.as_slice()))
            .collect(),
        classes: &classes,
        descriptions,
        // Every band is drawn at the finest model's samples.
        sample_rate_hz: fine.prediction.rate_hz,
    }
    .png(png_name)
}

/// What `mrgnet eval` gathers: each scored trial's metrics, and each trial left out with why.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvalTable {
    pub rows: Vec<(String, TrialMetrics)>,
    pub skipped: Vec<(String, String)>,
}

impl EvalTable {
    /// The per-trial table, then mean ± std over the scored trials.
    pub fn text(&self) -> String {
        let n = METRIC_NAMES;
        let mut out = format!(
            "{:<16} {:>9} {:>7} {:>7} {:>7} {:>7}\n",
            "trial", n[0], n[1], n[2], n[3], n[4]
        );
        for (name, m) in &self.rows {
            let v = m.as_array();
            out.push_str(&format!(
                "{name:<16} {:>9.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2}\n",
                v[0], v[1], v[2], v[3], v[4]
            ));
        }
        if !self.rows.is_empty() {
            out.push_str(&format!("{:<16}", "mean ± std"));
            for (m, sd) in mean_std(&self.rows.iter().map(|r| r.1).collect::<Vec<_>>()) {
                out.push_str(&format!(" {m:.2}±{sd:.2}"));
            }
            out.push('\n');
        }
        out
    }

    /// One row per scored trial, then one per skipped trial with its reason.
    pub fn csv(&self) -> String {
        // A field with a separator, a quote or a line break is quoted (RFC 4180).
        let field = |s: &str| match s.contains([',', '"', '\n', '\r']) {
            true => format!("\"{}\"", s.replace('"', "\"\"")),
            false => s.to_string(),
        };
        let mut out = String::from("trial,accuracy,edit,f1_10,f1_25,f1_50,skipped\n");
        for (name, m) in &self.rows {
            let v = m.as_array();
            out.push_str(&format!(
                "{},{:.4},{:.4},{:.4},{:.4},{:.4},\n",
                field(name),
                v[0],
                v[1],
                v[2],
                v[3],
                v[4]
            ));
        }
        for (name, why) in &self.skipped {
            out.push_str(&format!("{},,,,,,{}\n", field(name), field(why)));
        }
        out
    }
}

/// Run `jobs` (trial, its features' fold or why there is none), `progress(done, total, name)`
/// before each. A trial that cannot be scored is skipped with its reason, or with `fail_fast`
/// ends the run; either way the table holds every trial finished before, and the error (if
/// any) comes beside it.
#[cfg(not(target_arch = "wasm32"))]
pub fn evaluate(
    session: &Session,
    ds: &Dataset,
    jobs: Vec<(String, Result<usize>)>,
    fail_fast: bool,
    mut progress: impl FnMut(usize, usize, &str),
) -> (EvalTable, Option<crate::Error>) {
    let mut table = EvalTable::default();
    let total = jobs.len();
    for (i, (name, split)) in jobs.into_iter().enumerate() {
        progress(i, total, &name);
        let scored = split
            .and_then(|k| ds.load_trial(&name, k, &session.meta))
            .and_then(|t| predict(session, &t));
        match scored {
            Ok(p) => match p.metrics {
                Some(m) => table.rows.push((name, m)),
                None => table.skipped.push((name, "no transcription".into())),
            },
            Err(e) if fail_fast => {
                progress(total, total, "stopped");
                return (table, Some(e));
            }
            Err(e) => table.skipped.push((name, e.to_string())),
        }
    }
    progress(total, total, "done");
    (table, None)
}

/// A trial replayed through a stream: every final label, and how long each push took.
#[cfg(not(target_arch = "wasm32"))]
pub struct Replay {
    pub finals: Vec<Final>,
    /// Wall time of each push, milliseconds (GPU work and read-back included).
    pub latency_ms: Vec<f64>,
}

#[cfg(not(target_arch = "wasm32"))]
impl Replay {
    /// The finals as one trial's outputs, for [`Prediction::from_outputs`].
    pub fn outputs(&self, classes: usize) -> Outputs {
        Outputs::from_finals(&self.finals, classes)
    }
}

/// The `q`-quantile (0..=1) of `v` by the nearest rank, e.g. 0.99 for p99.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1]
}

/// A live line's frame (`io::live`) as the sample a stream takes.
pub fn live_sample(f: &crate::io::live::LiveFrame) -> crate::model::stream::Sample<'_> {
    crate::model::stream::Sample {
        video: f.features.as_deref(),
        left: f.arms.as_ref().map(|a| &a.0[..]),
        right: f.arms.as_ref().map(|a| &a.1[..]),
    }
}

/// Replay `trial` through a fresh stream, one sample each `period` (real time divided by the
/// speed; `None`: as fast as the adapter goes). `each(final, delay, latency_ms)` sees every
/// label as it becomes final, `delay` samples after its own.
#[cfg(not(target_arch = "wasm32"))]
pub fn replay(
    session: &Session,
    trial: &Trial,
    period: Option<std::time::Duration>,
    mut each: impl FnMut(&Final, usize, f64),
) -> Result<Replay> {
    let mut st = session.stream()?;
    let x = &trial.inputs;
    let start = std::time::Instant::now();
    let mut out = Replay {
        finals: Vec::with_capacity(x.t),
        latency_ms: Vec::with_capacity(x.t),
    };
    for t in 0..x.t {
        if let Some(p) = period {
            // Sample t arrives at t * period after the start.
            if let Some(wait) = (p * t as u32).checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        let sample = Sample::of(x, t);
        let pushed = std::time::Instant::now();
        let finals = st.push(session, &sample)?;
        let ms = pushed.elapsed().as_secs_f64() * 1e3;
        for f in &finals {
            each(f, t - f.sample, ms);
        }
        out.finals.extend(finals);
        out.latency_ms.push(ms);
    }
    // The input's end: a delayed model's last, partial group (not a sample's push, so not in
    // the latencies).
    let ended = std::time::Instant::now();
    let finals = st.finish(session)?;
    let ms = ended.elapsed().as_secs_f64() * 1e3;
    for f in &finals {
        each(f, x.t - 1 - f.sample, ms);
    }
    out.finals.extend(finals);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(a: f64) -> TrialMetrics {
        TrialMetrics {
            accuracy: a,
            edit: 50.0,
            f1_10: 1.0,
            f1_25: 2.0,
            f1_50: 3.0,
        }
    }

    #[test]
    fn a_slower_models_labels_are_held_on_the_finer_samples() {
        // Samples every 9 frames held on samples every 3 from the same first frame.
        let grid: Vec<usize> = (0..8).map(|i| 4 + 3 * i).collect();
        assert_eq!(
            held_on(&grid, &[4, 13, 22], &[5, 6, 7]),
            [5, 5, 5, 6, 6, 6, 7, 7]
        );
        assert_eq!(
            held_on(&grid, &grid, &[0, 1, 2, 3, 4, 5, 6, 7]),
            [0, 1, 2, 3, 4, 5, 6, 7]
        );
    }

    #[test]
    fn outputs_at_rows_take_their_samples_values() {
        let o = Outputs {
            t: 2,
            classes: 2,
            logits: vec![1.0, 2.0, 3.0, 4.0],
            probs: vec![0.1, 0.9, 0.8, 0.2],
            labels: vec![1, 0],
            intermediates: Default::default(),
        };
        let r = at_rows(o, &[0, 1, 1]);
        assert_eq!((r.t, r.classes), (3, 2));
        assert_eq!(r.logits, [1.0, 2.0, 3.0, 4.0, 3.0, 4.0]);
        assert_eq!(r.probs, [0.1, 0.9, 0.8, 0.2, 0.8, 0.2]);
        assert_eq!(r.labels, [1, 0, 0]);
    }

    #[test]
    fn quantiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(
            (quantile(&v, 0.5), quantile(&v, 0.99), quantile(&v, 1.0)),
            (50.0, 99.0, 100.0)
        );
        assert_eq!(quantile(&[3.0], 0.99), 3.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn eval_table_lists_rows_mean_and_skipped() {
        let t = EvalTable {
            rows: vec![("A".into(), m(80.0)), ("B,\"2\"".into(), m(90.0))],
            skipped: vec![("C".into(), "no \"kinematics\"".into())],
        };
        let text = t.text();
        assert!(text.lines().nth(1).unwrap().starts_with("A "), "{text}");
        assert!(
            text.contains("mean ± std       85.00±5.00 50.00±0.00"),
            "{text}"
        );
        let csv = t.csv();
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(
            csv.contains("A,80.0000,50.0000,1.0000,2.0000,3.0000,\n"),
            "{csv}"
        );
        assert!(csv.contains("\n\"B,\"\"2\"\"\",90.0000,"), "{csv}");
        assert!(csv.ends_with("C,,,,,,\"no \"\"kinematics\"\"\"\n"), "{csv}");
        assert!(!EvalTable::default().text().contains("mean"));
    }
}
