//! The JIGSAWS release's layout (the shared data, or a user's own download):
//! `<root>/<Task>/kinematics/AllGestures/<trial>.txt[.gz]`, `transcriptions/<trial>.txt`,
//! `features/split_<k>.safetensors`, `splits/split_<k>/{train,test}.txt`.
//!
//! Split by concern: this file is the layout (`Dataset`) and a trial ready to run (`Trial`);
//! `own` reads a user's own files (`OwnFiles`); `place` puts a trial's rows at the model's
//! samples and assembles its inputs, for both.

use std::path::{Path, PathBuf};

use crate::config::WeightsMeta;
use crate::error::{shown, Error, Result};
use crate::io::features::read_features;
use crate::io::kinematics::read_kinematics;
use crate::io::transcription::{read_transcription, Segment};
use crate::metrics::TrialMetrics;
use crate::trial::Inputs;

mod own;
mod place;
#[cfg(test)]
mod tests;

pub use own::{trial_named_after, OwnFiles};
pub use place::{
    assemble_trial, holding_samples, nearest_samples, row_step, trial_from_kinematics,
    trial_from_parts, trial_from_rgb_frames,
};

pub const DEFAULT_TASK: &str = "Suturing";

/// Where a JIGSAWS task lives on disk.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub root: PathBuf,
    pub task: String,
}

/// One trial ready to run, with its ground truth when the data has a transcription.
#[derive(Debug, Clone)]
pub struct Trial {
    pub name: String,
    pub frames: Vec<usize>,
    pub inputs: Inputs,
    /// The ground truth at each sample.
    pub truth: Option<Vec<usize>>,
    pub segments: Option<Vec<Segment>>,
    /// Every row of the features, where the model takes only some.
    pub rows: Option<Rows>,
}

/// A model that takes every k-th row of its features is scored at every row, each with the
/// label of the last sample at or before it (or of the nearest sample, `upsample: nearest`,
/// whose predictions are then given at every row), as the training tool scores it: so rows of
/// the results page at any rate are scored on the same samples.
#[derive(Debug, Clone)]
pub struct Rows {
    /// The 30 Hz frame of each row of the features.
    pub frames: Vec<usize>,
    /// For each row, the sample whose label it takes.
    pub sample_of_row: Vec<usize>,
    /// The ground truth at each row, when the trial has one.
    pub truth: Option<Vec<usize>>,
}

impl Trial {
    /// The metrics of a prediction (a label per sample) against the ground truth, if the trial
    /// has one: at the samples, or at every row of the features where the model took only some.
    pub fn score(&self, labels: &[usize]) -> Result<Option<TrialMetrics>> {
        if labels.len() != self.frames.len() {
            return Err(Error::usage(format!(
                "'{}': {} labels for {} samples",
                self.name,
                labels.len(),
                self.frames.len()
            )));
        }
        match (&self.rows, &self.truth) {
            (Some(r), _) => match &r.truth {
                Some(t) => {
                    let held: Vec<usize> = r.sample_of_row.iter().map(|&i| labels[i]).collect();
                    TrialMetrics::compute(&held, t).map(Some)
                }
                None => Ok(None),
            },
            (None, Some(t)) => TrialMetrics::compute(labels, t).map(Some),
            (None, None) => Ok(None),
        }
    }
}

impl Dataset {
    /// Check the folder looks like JIGSAWS; the error says where the data comes from.
    pub fn open(root: &Path, task: &str) -> Result<Dataset> {
        let dir = root.join(task);
        if !dir.join("transcriptions").is_dir() {
            return Err(Error::file(
                dir.display(),
                format!(
                    "no JIGSAWS {task} data here. JIGSAWS (JHU-ISI Gesture and Skill Assessment Working Set) is \
                     distributed by Johns Hopkins University for academic use; point --data at a folder with the \
                     official layout: {task}/kinematics/AllGestures/{task}_B001.txt(.gz), {task}/transcriptions/, \
                     {task}/features/split_<k>.safetensors (128-d features at 10 Hz), {task}/splits/split_<k>/test.txt"
                ),
            ));
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            task: task.to_string(),
        })
    }

    fn dir(&self) -> PathBuf {
        self.root.join(&self.task)
    }

    pub fn kinematics_path(&self, trial: &str) -> Option<PathBuf> {
        let base = self
            .dir()
            .join("kinematics/AllGestures")
            .join(format!("{trial}.txt"));
        [base.clone(), base.with_extension("txt.gz")]
            .into_iter()
            .find(|p| p.exists())
    }

    pub fn transcription_path(&self, trial: &str) -> PathBuf {
        self.dir()
            .join("transcriptions")
            .join(format!("{trial}.txt"))
    }

    pub fn features_path(&self, split: usize) -> PathBuf {
        self.dir()
            .join("features")
            .join(format!("split_{split}.safetensors"))
    }

    /// The test trials of LOUO fold `split`.
    pub fn test_trials(&self, split: usize) -> Result<Vec<String>> {
        let p = self.dir().join(format!("splits/split_{split}/test.txt"));
        let text = crate::io::read::read_text(&p)?;
        let mut out: Vec<String> = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let name = line.trim();
            if name.is_empty() {
                continue;
            }
            // Listed twice, a trial would count twice in the fold's mean.
            if out.iter().any(|t| t == name) {
                return Err(Error::file(
                    format!("{}:{}", p.display(), n + 1),
                    format!("trial '{}' is listed twice", shown(name)),
                ));
            }
            out.push(name.to_string());
        }
        Ok(out)
    }

    /// Every trial with a transcription, sorted.
    pub fn all_trials(&self) -> Result<Vec<String>> {
        let d = self.dir().join("transcriptions");
        let mut out: Vec<String> = std::fs::read_dir(&d)
            .map_err(|e| Error::file(d.display(), e.to_string()))?
            .filter_map(|e| {
                e.ok()?
                    .file_name()
                    .to_str()?
                    .strip_suffix(".txt")
                    .map(String::from)
            })
            .collect();
        out.sort();
        Ok(out)
    }

    /// The fold whose test set holds `trial`.
    pub fn split_of(&self, trial: &str) -> Result<usize> {
        let folds = (1..=64).take_while(|k| self.dir().join(format!("splits/split_{k}")).is_dir());
        // A fold's list that cannot be read (or lists a trial twice) is its error, not a sign
        // that another fold tests the trial.
        for k in folds {
            if self.test_trials(k)?.iter().any(|n| n == trial) {
                return Ok(k);
            }
        }
        Err(Error::file(
            self.dir().join("splits").display(),
            format!("no fold has '{trial}' as a test trial"),
        ))
    }

    /// The fold whose features `trial` runs with: `split` if given, else the one the weights
    /// were trained with, if recorded, else the fold that tests the trial.
    pub fn features_split(
        &self,
        meta: &WeightsMeta,
        trial: &str,
        split: Option<usize>,
    ) -> Result<usize> {
        match split.or(meta.features_split) {
            Some(k) => Ok(k),
            None => self.split_of(trial),
        }
    }

    /// The trials `mrgnet eval` runs, each with its features' fold (or why it has none): the
    /// test trials of fold `split`, or with `all` every transcribed trial.
    pub fn eval_jobs(
        &self,
        meta: &WeightsMeta,
        split: Option<usize>,
        all: bool,
    ) -> Result<Vec<(String, Result<usize>)>> {
        match (split, all) {
            (Some(k), _) => Ok(self
                .test_trials(k)?
                .into_iter()
                .map(|t| (t, Ok(meta.features_split.unwrap_or(k))))
                .collect()),
            (None, true) => Ok(self
                .all_trials()?
                .into_iter()
                .map(|t| {
                    let k = self.features_split(meta, &t, None);
                    (t, k)
                })
                .collect()),
            (None, false) => Err(Error::usage("choose --split K (a LOUO fold) or --all")),
        }
    }

    /// Load `trial` for a features-mode model, using the features of fold `split`.
    pub fn load_trial(&self, trial: &str, split: usize, meta: &WeightsMeta) -> Result<Trial> {
        let feats = read_features(&self.features_path(split), Some(trial))?;
        let kin = if meta.model.variant.uses_kinematics() {
            let kp = self.kinematics_path(trial).ok_or_else(|| {
                Error::file(
                    self.dir().join("kinematics/AllGestures").display(),
                    format!("no kinematics for '{trial}' (.txt or .txt.gz); this model needs them"),
                )
            })?;
            Some(read_kinematics(&kp, meta.kin_columns)?)
        } else {
            None
        };
        let tp = self.transcription_path(trial);
        let truth = if tp.exists() {
            Some((tp.display().to_string(), read_transcription(&tp)?))
        } else {
            None
        };
        trial_from_parts(trial, feats, kin.as_ref(), truth, meta)
    }
}

/// Gesture descriptions from the release's `gestures_definitions.txt` (`"name" : "G1"` lines),
/// for legends; empty when the file is not there or cannot be read (past the input size cap,
/// not UTF-8): they are labels, and a run goes on without them.
pub fn gesture_names(root: &Path) -> Vec<(String, String)> {
    let Ok(text) = crate::io::read::read_text(&root.join("gestures_definitions.txt")) else {
        return Vec::new();
    };
    text.lines()
        .filter_map(|l| {
            let mut q = l.split('"').skip(1).step_by(2);
            let (name, code) = (q.next()?, q.next()?);
            Some((code.to_string(), name.to_string()))
        })
        .collect()
}
