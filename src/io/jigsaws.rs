//! The JIGSAWS release's layout (the shared data, or a user's own download):
//! `<root>/<Task>/kinematics/AllGestures/<trial>.txt[.gz]`, `transcriptions/<trial>.txt`,
//! `features/split_<k>.safetensors`, `splits/split_<k>/{train,test}.txt`.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::features::{read_features, Features};
use crate::io::kinematics::{model_inputs, read_kinematics, Kinematics};
use crate::io::transcription::{labels_at, read_transcription, Segment};
use crate::model::{Inputs, Video, WeightsMeta};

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
    pub truth: Option<Vec<usize>>,
    pub segments: Option<Vec<Segment>>,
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
        let text = std::fs::read_to_string(&p).map_err(|e| {
            Error::file(
                p.display(),
                format!("cannot read the fold's test list: {e}"),
            )
        })?;
        Ok(text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(String::from)
            .collect())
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
        (1..=64)
            .take_while(|k| self.dir().join(format!("splits/split_{k}")).is_dir())
            .find(|&k| {
                self.test_trials(k)
                    .map(|t| t.iter().any(|n| n == trial))
                    .unwrap_or(false)
            })
            .ok_or_else(|| {
                Error::file(
                    self.dir().join("splits").display(),
                    format!("no fold has '{trial}' as a test trial"),
                )
            })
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
/// for legends; empty when the file is not there.
pub fn gesture_names(root: &Path) -> Vec<(String, String)> {
    let Ok(text) = std::fs::read_to_string(root.join("gestures_definitions.txt")) else {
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

/// A trial from what was read: features (with their frame numbers), kinematics when the model
/// takes them, and optionally the transcription (named for errors). Native and browser share it.
pub fn trial_from_parts(
    trial: &str,
    feats: Features,
    kin: Option<&Kinematics>,
    truth: Option<(String, Vec<Segment>)>,
    meta: &WeightsMeta,
) -> Result<Trial> {
    let frames = feats
        .frames
        .clone()
        .ok_or_else(|| Error::file(&feats.path, format!("'{trial}.frames' is missing")))?;
    feats.expect_dim(meta.model.feature_dim)?;
    let video = Some(Video::Features(feats.data));
    assemble_trial(trial.to_string(), frames, video, kin, truth, meta)
}

/// What every way of reading a trial shares once its sample frames are known: the arms' model
/// inputs and the labels at those frames.
pub fn assemble_trial(
    name: String,
    frames: Vec<usize>,
    video: Option<Video>,
    kin: Option<&Kinematics>,
    truth: Option<(String, Vec<Segment>)>,
    meta: &WeightsMeta,
) -> Result<Trial> {
    let (left, right) = match (meta.model.variant.uses_kinematics(), kin) {
        (true, Some(k)) => {
            let (l, r) = model_inputs(k, &frames, meta)?;
            (Some(l), Some(r))
        }
        (true, None) => {
            return Err(Error::usage(format!(
                "'{name}': this model needs the robot's kinematics"
            )))
        }
        (false, _) => (None, None),
    };
    let (truth, segments) = match truth {
        Some((path, segs)) => (
            Some(labels_at(&path, &segs, &frames, &meta.gestures)?),
            Some(segs),
        ),
        None => (None, None),
    };
    Ok(Trial {
        name,
        inputs: Inputs {
            t: frames.len(),
            video,
            left,
            right,
        },
        frames,
        truth,
        segments,
    })
}
