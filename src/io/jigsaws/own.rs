//! A user's own input files for `predict` (and the browser's), read and placed as a data
//! folder's trial is.

use std::path::{Path, PathBuf};

use crate::config::{InputMode, WeightsMeta};
use crate::error::{Error, Result};
use crate::io::features::read_features;
use crate::io::frames::{list_frames, load_frames};
use crate::io::kinematics::read_kinematics;
use crate::io::transcription::{read_transcription, MAX_FRAME};
use crate::trial::Video;

use super::place::{
    assemble_trial, covers_transcription, features_at_samples, first_in_span, frames_at_samples,
    kinematics_samples, transcribed_span,
};
use super::Trial;

/// A user's own input files for `predict`: kinematics and features (or frames), optionally the
/// ground truth.
#[derive(Debug, Clone, Default)]
pub struct OwnFiles {
    /// The trial's name (also the tensor to take from a split features file).
    pub trial: Option<String>,
    /// A JIGSAWS kinematics file (76 columns, .txt or .txt.gz).
    pub kinematics: Option<PathBuf>,
    /// A split features file (with `trial`), a `[T, D]` safetensors or .npy.
    pub features: Option<PathBuf>,
    /// A folder of frames (png/jpg, one per 30 Hz frame) for a frames-mode model.
    pub frames_dir: Option<PathBuf>,
    /// `start end G#` lines.
    pub transcription: Option<PathBuf>,
    /// The 30 Hz frame of the first row when the features carry no frame numbers (and of the
    /// first frame or kinematics row taken without features).
    pub start_frame: Option<usize>,
}

/// The trial a file is named after: its name without the folder, the last extension, and a
/// `.txt` before it (`Suturing_B001.txt.gz` and `Suturing_B001.txt` are `Suturing_B001`).
pub fn trial_named_after(file: &str) -> String {
    let name = file.rsplit(['/', '\\']).next().unwrap_or(file);
    let stem = Path::new(name)
        .file_stem()
        .map_or(name.into(), |s| s.to_string_lossy());
    stem.strip_suffix(".txt").unwrap_or(&stem).to_string()
}

impl OwnFiles {
    /// True when no input file is given (the trial then comes from a data folder).
    pub fn is_empty(&self) -> bool {
        self.kinematics.is_none() && self.features.is_none() && self.frames_dir.is_none()
    }

    /// The trial's name: as given, else the first input file's name without `.txt`/`.gz`.
    pub fn trial_name(&self) -> String {
        if let Some(t) = &self.trial {
            return t.clone();
        }
        [&self.kinematics, &self.features, &self.frames_dir]
            .into_iter()
            .flatten()
            .next()
            .and_then(|p| p.file_name())
            .map(|s| trial_named_after(&s.to_string_lossy()))
            .unwrap_or_else(|| "trial".into())
    }

    /// Align the files at the model's sample rate. Without frame numbers in the features, rows
    /// are placed from `start_frame` (default: the transcription's first frame, else 0); rows
    /// before the transcription's first frame or past its last are dropped, as JIGSAWS
    /// annotates only part of each recording.
    pub fn load(&self, meta: &WeightsMeta) -> Result<Trial> {
        let segs = self
            .transcription
            .as_deref()
            .map(read_transcription)
            .transpose()?;
        let first = self
            .start_frame
            .or_else(|| segs.as_ref().map(|s| s[0].start))
            .unwrap_or(0);
        if first > MAX_FRAME {
            return Err(Error::usage(format!(
                "--start-frame {first} is past the largest frame number, {MAX_FRAME}"
            )));
        }
        let span = segs.as_deref().map(transcribed_span);
        let last = span.map(|(_, e)| e);
        let mode = meta.model.input_mode;
        let uses_video = meta.model.variant.uses_video();
        let (video, sample_frames) = match (mode, &self.features, &self.frames_dir) {
            // Features given place the samples of a model without video too, as a data
            // folder's trial's do (`trial_from_parts`): the same files, the same samples.
            (InputMode::Features, Some(p), _) => {
                let feats = read_features(p, self.trial.as_deref())?;
                let placed = self.start_frame.is_some();
                let (video, fr, rows, every_row) =
                    features_at_samples(feats, first, placed, span, meta)?;
                (uses_video.then_some(video), Some((fr, rows, every_row)))
            }
            _ if !uses_video => (None, None),
            (InputMode::Frames, _, Some(dir)) => {
                let n = list_frames(dir)?.len();
                let (fr, rows) = frames_at_samples(first_in_span(first, span, meta), n, last, meta);
                let all = rows.as_deref().unwrap_or(&fr);
                covers_transcription(&dir.display().to_string(), "its frames", all, span, meta)?;
                let frames = load_frames(dir, &fr, meta.model.image_size)?;
                (Some(Video::Frames(frames)), Some((fr, rows, None)))
            }
            (InputMode::Features, None, _) => {
                return Err(Error::usage("this model needs video features: --features"))
            }
            (InputMode::Frames, _, None) => {
                return Err(Error::usage("this frames-mode model needs --frames DIR"))
            }
        };
        let kin = if meta.model.variant.uses_kinematics() {
            let kp = self.kinematics.as_deref().ok_or_else(|| {
                Error::usage("this model needs the robot's kinematics: --kinematics FILE")
            })?;
            Some(read_kinematics(kp, meta.kin_columns)?)
        } else {
            None
        };
        // Without video, the kinematics set the sample frames.
        let (frames, rows, every_row) = match (sample_frames, &kin) {
            (Some(fr), _) => fr,
            (None, Some(k)) => {
                let (fr, rows) = kinematics_samples(k, first, span, meta)?;
                (fr, rows, None)
            }
            (None, None) => (Vec::new(), None, None),
        };
        if frames.is_empty() {
            return Err(Error::usage(format!(
                "no samples: nothing between frame {first} and the end of the inputs"
            )));
        }
        let truth = segs
            .zip(self.transcription.as_ref())
            .map(|(segs, tp)| (tp.display().to_string(), segs));
        assemble_trial(
            self.trial_name(),
            (frames, rows),
            video.map(|v| (v, every_row)),
            kin.as_ref(),
            truth,
            meta,
        )
    }
}
