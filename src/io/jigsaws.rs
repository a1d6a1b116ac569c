//! The JIGSAWS release's layout (the shared data, or a user's own download):
//! `<root>/<Task>/kinematics/AllGestures/<trial>.txt[.gz]`, `transcriptions/<trial>.txt`,
//! `features/split_<k>.safetensors`, `splits/split_<k>/{train,test}.txt`.

use std::path::{Path, PathBuf};

use crate::config::{InputMode, Upsample, WeightsMeta};
use crate::error::{shown, Error, Result};
use crate::io::features::{read_features, Features};
use crate::io::frames::{list_frames, load_frames};
use crate::io::kinematics::{model_inputs, read_kinematics, Kinematics};
use crate::io::transcription::{labels_at, read_transcription, Segment, MAX_FRAME};
use crate::metrics::TrialMetrics;
use crate::trial::{Inputs, SpeedRun, Video};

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

/// The video at the model's samples, their frames, the frames of every row where it takes only
/// some, and for a model with speeds (`WeightsMeta::other_speeds`), every row's features.
type SampledFeatures = (Video, Vec<usize>, Option<Vec<usize>>, Option<Vec<f32>>);

/// Features checked against the model (their size, and their frame numbers' step), the rows it
/// takes, and the frames of their samples. Rows have their own frame numbers, or without them
/// one every feature stride from `first` (the model's feature rate; `first_given`: the user's
/// --start-frame), none outside the transcription (`span`, its first and last frames; rows
/// outside it are dropped, whether numbered or placed) nor past `MAX_FRAME`, so the frame
/// arithmetic cannot overflow. Where the model takes only some rows, also the frames of all of
/// them, to score at. Rows placed at the transcription's first frame by default that run on
/// well past its last are refused: they most likely start before it, and would be read against
/// the wrong kinematics and labels; so are rows that leave part of the transcription uncovered
/// (`covers_transcription`). With speeds other than 1, every row's features too, for the runs
/// at those speeds (`assemble_trial`).
fn features_at_samples(
    mut feats: Features,
    first: usize,
    first_given: bool,
    span: Option<(usize, usize)>,
    meta: &WeightsMeta,
) -> Result<SampledFeatures> {
    feats.expect_dim(meta.model.feature_dim)?;
    if first_given && feats.frames.is_some() {
        return Err(Error::usage(format!(
            "--start-frame places rows without frame numbers; {} carries its own (`.frames`)",
            feats.path
        )));
    }
    let last = span.map(|(_, e)| e);
    let in_file = feats.t;
    if feats.frames.is_none() {
        let step = meta.feature_stride();
        // In u64: in a 32-bit usize the product itself could overflow.
        let end = first as u64 + (feats.t as u64 - 1) * step as u64;
        if last.is_none() && end > MAX_FRAME as u64 {
            return Err(Error::file(
                &feats.path,
                format!(
                    "{} rows from frame {first}, one every {step} frames, run past the largest \
                     frame number, {MAX_FRAME}",
                    feats.t
                ),
            ));
        }
        if let Some(e) = last.filter(|&e| !first_given && end > e as u64 + step as u64) {
            return Err(Error::file(
                &feats.path,
                format!(
                    "{} rows without frame numbers, placed from the transcription's first frame \
                     {first} one every {step} frames, run {} rows past its last frame {e}: they \
                     seem to start earlier (at the video's first frame?). Give their frame \
                     numbers (a safetensors file with a '<trial>.frames' tensor beside them), or on the \
                     command line the frame of the first row (--start-frame)",
                    feats.t,
                    (end - e as u64).div_ceil(step as u64)
                ),
            ));
        }
        // To the last row's frame, or the transcription's end if that comes first: both fit a
        // usize, being at most MAX_FRAME.
        let stop = last.map_or(end, |e| end.min(e as u64)) as usize;
        let fr = feature_rows(first, stop + 1, last, meta);
        feats.data.truncate(fr.len() * feats.dim);
        feats.t = fr.len();
        feats.frames = Some(fr);
    }
    // Rows may come from a whole video of which only part is transcribed (with frame numbers,
    // or placed by --start-frame): the rows outside it are dropped.
    if let (Some((a, e)), Some(fr)) = (span, &mut feats.frames) {
        let (lo, hi) = (
            fr.partition_point(|&f| f < a),
            fr.partition_point(|&f| f <= e),
        );
        if lo == hi {
            let rows = match (fr.first(), fr.last()) {
                (Some(s), Some(l)) => format!("frames {s} to {l}"),
                _ => format!("from frame {first}"),
            };
            return Err(Error::file(
                &feats.path,
                format!(
                    "none of its {in_file} rows ({rows}) lies within the transcription's \
                     frames {a} to {e}"
                ),
            ));
        }
        fr.truncate(hi);
        fr.drain(..lo);
        feats.data.truncate(hi * feats.dim);
        feats.data.drain(..lo * feats.dim);
        feats.t = hi - lo;
    }
    let all = feats
        .frames
        .clone()
        .expect("frame numbers, given or placed");
    covers_transcription(&feats.path, "its rows", &all, span, meta)?;
    // Every row's features, for the runs at other speeds.
    let path = feats.path.clone();
    let every_row = (meta.speeds.len() > 1).then(|| feats.data.clone());
    let mut feats = feats.at_stride(meta.sample_stride())?;
    let fr = feats.frames.take().expect("at_stride keeps frame numbers");
    // One row per sample (a trial of one row has nothing else to take).
    let per_sample = all.len() > 1 && all.len() == fr.len();
    let rows = (all.len() != fr.len()).then_some(all);
    if per_sample && meta.speeds.len() > 1 {
        return Err(Error::file(
            &path,
            format!(
                "the model also runs at speeds {:?}, from the rows between its samples, and these \
                 features hold only a row per sample (one every {} frames; it takes features at \
                 {} Hz)",
                meta.speeds,
                meta.sample_stride(),
                meta.feature_rate_hz
            ),
        ));
    }
    Ok((Video::Features(feats.data), fr, rows, every_row))
}

/// The step between evenly spaced rows at `frames`, or for a single row the model's feature
/// stride. Rows may come finer than the model's feature rate (any divisor of its sample stride).
pub fn row_step(frames: &[usize], meta: &WeightsMeta) -> usize {
    match frames {
        [a, b, ..] => b - a,
        _ => meta.feature_stride(),
    }
}

/// The first and last transcribed frames of `segs` (parsed, so never empty).
fn transcribed_span(segs: &[Segment]) -> (usize, usize) {
    (segs[0].start, segs[segs.len() - 1].end)
}

/// Inputs whose rows (`frames`, evenly spaced) start after the transcription's first frame or
/// end before its last by more than a row's step would be scored on part of the trial as if it
/// were the whole: refused, naming the input (`path`). Within a step they are not: the
/// release's own files end up to one 10 Hz step before their transcription's last frame.
fn covers_transcription(
    path: &str,
    what: &str,
    frames: &[usize],
    span: Option<(usize, usize)>,
    meta: &WeightsMeta,
) -> Result<()> {
    let (Some(&start), Some(&end), Some((first, last))) = (frames.first(), frames.last(), span)
    else {
        return Ok(());
    };
    let step = row_step(frames, meta);
    let uncovered = if start.saturating_sub(first) > step {
        Some(format!(
            "start at frame {start}, {} frames after the transcription's first frame ({first})",
            start - first
        ))
    } else if last.saturating_sub(end) > step {
        Some(format!(
            "end at frame {end}, {} frames before the transcription's last frame ({last})",
            last - end
        ))
    } else {
        None
    };
    match uncovered {
        Some(where_) => Err(Error::file(
            path,
            format!(
                "{what} {where_}: scores would cover only part of the trial. Give inputs that \
                 span the transcription, or a transcription cut to the frames they cover"
            ),
        )),
        None => Ok(()),
    }
}

/// The frames of feature rows from `first` to `end` (exclusive), one every feature stride (the
/// model's feature rate), none past `last`.
fn feature_rows(first: usize, end: usize, last: Option<usize>, meta: &WeightsMeta) -> Vec<usize> {
    (first..end)
        .step_by(meta.feature_stride())
        .take_while(|f| last.is_none_or(|e| *f <= e))
        .collect()
}

/// For each of `rows` (frames, none before `samples[0]`), the index of the last of `samples`
/// (frames, increasing) at or before it: the sample whose label it holds.
pub fn holding_samples(samples: &[usize], rows: &[usize]) -> Vec<usize> {
    rows.iter()
        .map(|r| samples.partition_point(|f| f <= r).max(1) - 1)
        .collect()
}

/// For each of `rows` (frames, none before `samples[0]`), the index of the nearest of `samples`
/// (frames, increasing), the later of two as near, as the training tool's `nearest`.
pub fn nearest_samples(samples: &[usize], rows: &[usize]) -> Vec<usize> {
    rows.iter()
        .map(|&r| {
            let after = samples.partition_point(|&f| f <= r);
            match (after.checked_sub(1), samples.get(after)) {
                (Some(b), Some(&next)) if next - r > r - samples[b] => b,
                (Some(b), None) => b,
                _ => after,
            }
        })
        .collect()
}

/// The first of the frames `first`, `first + step`, ... (the model's feature stride) that is not
/// before the transcription's first frame: frames and kinematics rows placed before it are
/// dropped, as features' rows are (`features_at_samples`).
fn first_in_span(first: usize, span: Option<(usize, usize)>, meta: &WeightsMeta) -> usize {
    match span {
        Some((a, _)) if first < a => {
            first + (a - first).div_ceil(meta.feature_stride()) * meta.feature_stride()
        }
        _ => first,
    }
}

/// Sample frames from `first` to `end` (exclusive) at the model's rate, and where that is below
/// its feature rate, the frames of every feature row too (to score at), none past `last`.
fn frames_at_samples(
    first: usize,
    end: usize,
    last: Option<usize>,
    meta: &WeightsMeta,
) -> (Vec<usize>, Option<Vec<usize>>) {
    let rows = feature_rows(first, end, last, meta);
    let every = meta.sample_stride() / meta.feature_stride();
    let samples: Vec<usize> = rows.iter().copied().step_by(every).collect();
    (samples, (every > 1).then_some(rows))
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
    // Without frame numbers (a plain [T, D] tensor or .npy), as `OwnFiles::load` places them.
    let segs = truth.as_ref().map(|(_, s)| s);
    let span = segs.map(|s| transcribed_span(s));
    let first = span.map_or(0, |(f, _)| f);
    let (video, frames, rows, every_row) = features_at_samples(feats, first, false, span, meta)?;
    assemble_trial(
        trial.to_string(),
        (frames, rows),
        Some((video, every_row)),
        kin,
        truth,
        meta,
    )
}

/// A trial of a model without video from its kinematics alone (and optionally the
/// transcription, named for errors), placed as `OwnFiles::load` places kinematics given without
/// features: the first row at the transcription's first frame, else at frame 0. The browser's
/// own files use it; a data folder's trial is placed by its features (`trial_from_parts`).
pub fn trial_from_kinematics(
    trial: &str,
    kin: &Kinematics,
    truth: Option<(String, Vec<Segment>)>,
    meta: &WeightsMeta,
) -> Result<Trial> {
    if meta.model.variant.uses_video() {
        return Err(Error::usage(format!(
            "'{trial}': this model needs video features"
        )));
    }
    let span = truth.as_ref().map(|(_, s)| transcribed_span(s));
    let first = span.map_or(0, |(f, _)| f);
    let samples = kinematics_samples(kin, first, span, meta)?;
    if samples.0.is_empty() {
        return Err(Error::file(
            &kin.path,
            format!("no samples: no rows from frame {first} on"),
        ));
    }
    assemble_trial(trial.to_string(), samples, None, Some(kin), truth, meta)
}

/// The sample frames of kinematics rows placed one per 30 Hz frame from `first` (moved into the
/// transcription's span), and the frames of every feature-rate row where the model takes fewer;
/// rows that leave part of the transcription uncovered are refused, naming the file.
fn kinematics_samples(
    kin: &Kinematics,
    first: usize,
    span: Option<(usize, usize)>,
    meta: &WeightsMeta,
) -> Result<(Vec<usize>, Option<Vec<usize>>)> {
    let last = span.map(|(_, e)| e);
    let (fr, rows) = frames_at_samples(first_in_span(first, span, meta), kin.len(), last, meta);
    covers_transcription(
        &kin.path,
        "its rows",
        rows.as_deref().unwrap_or(&fr),
        span,
        meta,
    )?;
    Ok((fr, rows))
}

/// What every way of reading a trial shares once its sample frames (and, for a model that takes
/// only some rows of its features, the frames of all rows) are known: the arms' model inputs
/// and the labels at those frames; with speeds other than 1, the trial at each (its video from
/// every row's features beside the video, `features_at_samples`'s).
pub fn assemble_trial(
    name: String,
    (frames, rows): (Vec<usize>, Option<Vec<usize>>),
    video: Option<(Video, Option<Vec<f32>>)>,
    kin: Option<&Kinematics>,
    truth: Option<(String, Vec<Segment>)>,
    meta: &WeightsMeta,
) -> Result<Trial> {
    let all = rows.as_deref().unwrap_or(&frames);
    let arms = |at: &[usize]| match (meta.model.variant.uses_kinematics(), kin) {
        (true, Some(k)) => {
            let (l, r) = model_inputs(k, at, all, meta)?;
            Ok((Some(l), Some(r)))
        }
        (true, None) => Err(Error::usage(format!(
            "'{name}': this model needs the robot's kinematics"
        ))),
        (false, _) => Ok((None, None)),
    };
    let (left, right) = arms(&frames)?;
    let (video, every_row) = match video {
        Some((v, every_row)) => (Some(v), every_row),
        None => (None, None),
    };
    let dim = meta.model.feature_dim;
    // Rows between the samples, or a trial of one row: a model at its feature rate has no other
    // speeds, and features with a row per sample are refused (`features_at_samples`).
    let speeds = meta
        .other_speeds()
        .into_iter()
        .map(|speed| {
            let taken = meta.speed_rows(all, speed);
            let at: Vec<usize> = taken.iter().map(|&i| all[i]).collect();
            let (left, right) = arms(&at)?;
            let video = every_row.as_ref().map(|data| {
                let rows = taken.iter().flat_map(|&i| &data[i * dim..(i + 1) * dim]);
                Video::Features(rows.copied().collect())
            });
            Ok(SpeedRun {
                speed,
                nearest: nearest_samples(&at, &frames),
                inputs: Inputs {
                    t: at.len(),
                    video,
                    left,
                    right,
                    speeds: Vec::new(),
                },
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let rows = match rows {
        Some(rows) => Some(Rows {
            // Rows come from the first sample on, so each has one at or before it.
            sample_of_row: match meta.upsample {
                Upsample::Hold => holding_samples(&frames, &rows),
                Upsample::Nearest => nearest_samples(&frames, &rows),
            },
            truth: match &truth {
                Some((path, segs)) => Some(labels_at(path, segs, &rows, &meta.gestures)?),
                None => None,
            },
            frames: rows,
        }),
        None => None,
    };
    let (truth, segments) = match truth {
        Some((path, segs)) => {
            let truth = labels_at(&path, &segs, &frames, &meta.gestures)?;
            (Some(truth), Some(segs))
        }
        None => (None, None),
    };
    Ok(Trial {
        name,
        inputs: Inputs {
            t: frames.len(),
            video,
            left,
            right,
            speeds,
        },
        frames,
        truth,
        segments,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Weights;

    fn pure_kin_meta() -> WeightsMeta {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/features_pure_kin.weights.safetensors");
        Weights::load(&p).unwrap().meta
    }

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mrgnet-own-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_trial_listed_twice_in_a_fold_is_refused() {
        let d = scratch("split-twice");
        let split = d.join("Suturing/splits/split_1");
        std::fs::create_dir_all(d.join("Suturing/transcriptions")).unwrap();
        std::fs::create_dir_all(&split).unwrap();
        std::fs::write(split.join("test.txt"), "Suturing_B001\nSuturing_B002\n\n").unwrap();
        let ds = Dataset::open(&d, "Suturing").unwrap();
        assert_eq!(
            ds.test_trials(1).unwrap(),
            ["Suturing_B001", "Suturing_B002"]
        );
        std::fs::write(
            split.join("test.txt"),
            "Suturing_B001\nSuturing_B002\nSuturing_B001\n",
        )
        .unwrap();
        let want = format!(
            "{}:3: trial 'Suturing_B001' is listed twice",
            split.join("test.txt").display()
        );
        assert_eq!(ds.test_trials(1).unwrap_err().to_string(), want);
        // Looking for the fold that tests a trial reports it too, rather than "no fold".
        assert_eq!(ds.split_of("Suturing_C001").unwrap_err().to_string(), want);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn rows_with_frame_numbers_outside_the_transcription_are_dropped() {
        // A whole video's rows (frames 1, 4, ..., 58) of which frames 4 to 30 are transcribed.
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/features_mrgnet_seed0.weights.safetensors");
        let meta = Weights::load(&p).unwrap().meta;
        let dim = meta.model.feature_dim;
        let feats = |frames: Vec<usize>| Features {
            path: "f.safetensors".into(),
            t: frames.len(),
            dim,
            data: (0..frames.len() * dim).map(|i| (i / dim) as f32).collect(),
            frames: Some(frames),
        };
        let row = vec!["0.5"; 76].join(" ");
        let kin = crate::io::kinematics::parse_kinematics("k.txt", &vec![row; 70].join("\n"), 76)
            .unwrap();
        let segs =
            crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 30 G2\n").unwrap();
        let truth = || Some(("t.txt".into(), segs.clone()));
        let whole: Vec<usize> = (0..20).map(|i| 1 + 3 * i).collect();
        let t = trial_from_parts("T", feats(whole), Some(&kin), truth(), &meta).unwrap();
        assert_eq!(t.frames, vec![4, 7, 10, 13, 16, 19, 22, 25, 28]);
        // The first row kept is the video's second (frame 4), the last its ninth.
        let Some(Video::Features(v)) = &t.inputs.video else {
            panic!("features")
        };
        assert_eq!((v[0], v[v.len() - 1]), (1.0, 9.0));
        // Rows placed by --start-frame before the transcription lose the same rows.
        let mut placed = feats(vec![0; 20]);
        placed.frames = None;
        let span = Some(transcribed_span(&segs));
        let (video, fr, _, _) = features_at_samples(placed.clone(), 1, true, span, &meta).unwrap();
        assert_eq!(fr, t.frames);
        let Video::Features(v) = video else {
            panic!("features")
        };
        assert_eq!((v[0], v[v.len() - 1]), (1.0, 9.0));
        // Rows that miss the transcription altogether are refused, naming the file.
        let late: Vec<usize> = (40..50).collect();
        let e = trial_from_parts("T", feats(late), Some(&kin), truth(), &meta).unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.safetensors: none of its 10 rows (frames 40 to 49) lies within the \
             transcription's frames 4 to 30"
        );
        let e = features_at_samples(placed, 40, true, span, &meta).unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.safetensors: none of its 20 rows (from frame 40) lies within the \
             transcription's frames 4 to 30"
        );
    }

    #[test]
    fn features_without_frame_numbers_are_placed_as_for_own_files() {
        // What a browser gives: a plain [T, D] tensor, the kinematics text and a transcription.
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/features_mrgnet_seed0.weights.safetensors");
        let meta = Weights::load(&p).unwrap().meta;
        let dim = meta.model.feature_dim;
        // Ten rows: one more than the transcription spans (frame 31), as rounding can leave.
        let feats = Features {
            path: "f.npy".into(),
            t: 10,
            dim,
            data: vec![0.5; 10 * dim],
            frames: None,
        };
        let row = vec!["0.5"; 76].join(" ");
        let kin = crate::io::kinematics::parse_kinematics("k.txt", &vec![row; 40].join("\n"), 76)
            .unwrap();
        let segs =
            crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 30 G2\n").unwrap();
        let t =
            trial_from_parts("T", feats, Some(&kin), Some(("t.txt".into(), segs)), &meta).unwrap();
        // From the first transcribed frame, every third, the row past frame 30 dropped.
        assert_eq!(t.frames, vec![4, 7, 10, 13, 16, 19, 22, 25, 28]);
        assert_eq!(t.inputs.t, 9);
        // A model at a third of the feature rate reads the same rows at 10 Hz and takes every
        // third, rather than taking them as rows at its own rate.
        let mut slow = meta.clone();
        slow.sample_rate_hz = slow.source_rate_hz / 9.0;
        let feats = Features {
            path: "f.npy".into(),
            t: 10,
            dim,
            data: (0..10 * dim).map(|x| x as f32).collect(),
            frames: None,
        };
        let segs =
            crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 30 G2\n").unwrap();
        let t =
            trial_from_parts("T", feats, Some(&kin), Some(("t.txt".into(), segs)), &slow).unwrap();
        assert_eq!(t.frames, vec![4, 13, 22]);
        let Some(Video::Features(v)) = &t.inputs.video else {
            panic!("features expected")
        };
        assert_eq!(v[dim], 3.0 * dim as f32);
        assert_eq!(t.rows.unwrap().sample_of_row.len(), 9);
    }

    #[test]
    fn a_model_with_speeds_gets_the_trial_at_each_from_the_rows_between_its_samples() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/features_mrgnet_seed0.weights.safetensors");
        let mut meta = Weights::load(&p).unwrap().meta;
        meta.sample_rate_hz = meta.source_rate_hz / 9.0;
        meta.speeds = vec![0.75, 1.0, 1.25];
        let dim = meta.model.feature_dim;
        // Ten rows at 10 Hz from frame 4; each row's features hold its row number.
        let feats = Features {
            path: "f.npy".into(),
            t: 10,
            dim,
            data: (0..10 * dim).map(|x| (x / dim) as f32).collect(),
            frames: None,
        };
        let rows: Vec<String> = (0..40)
            .map(|f| vec![format!("{f}"); 76].join(" "))
            .collect();
        let kin = crate::io::kinematics::parse_kinematics("k.txt", &rows.join("\n"), 76).unwrap();
        let segs =
            crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 31 G2\n").unwrap();
        let t =
            trial_from_parts("T", feats, Some(&kin), Some(("t.txt".into(), segs)), &meta).unwrap();
        assert_eq!(t.frames, vec![4, 13, 22, 31]);
        let speeds = &t.inputs.speeds;
        assert_eq!(
            speeds.iter().map(|r| r.speed).collect::<Vec<_>>(),
            [0.75, 1.25]
        );
        // As the training tool's speed_rows: rows 0, 2, 4, 6, 9 (2.25 apart) and 0, 3, 7 (3.75).
        let first = |r: &SpeedRun| match &r.inputs.video {
            Some(Video::Features(v)) => {
                v.chunks(dim).map(|row| row[0] as usize).collect::<Vec<_>>()
            }
            _ => panic!("features expected"),
        };
        assert_eq!(first(&speeds[0]), [0, 2, 4, 6, 9]);
        // Rows read at their own rate: at 30 Hz, 6.75 rows apart (the same times, finer).
        let at_30hz: Vec<usize> = (0..30).collect();
        assert_eq!(meta.speed_rows(&at_30hz, 0.75), [0, 6, 13, 20, 27]);
        assert_eq!(first(&speeds[1]), [0, 3, 7]);
        // Own samples at rows 0, 3, 6, 9: row 3 is as near rows 2 and 4 (the later); 6 is row 6.
        assert_eq!(speeds[0].nearest, [0, 2, 3, 4]);
        assert_eq!(speeds[1].nearest, [0, 1, 2, 2]);
        // The arms at each run's own frames (the kinematics' row is its frame number).
        assert_eq!(speeds[1].inputs.t, 3);
        assert_eq!(
            speeds[1].inputs.left.as_ref().unwrap().len(),
            3 * meta.model.arm_dim
        );
        // Features with a row per sample only leave nothing to run at another speed from.
        let sparse = Features {
            path: "s.safetensors".into(),
            t: 4,
            dim,
            data: vec![0.5; 4 * dim],
            frames: Some(vec![4, 13, 22, 31]),
        };
        let segs = crate::io::transcription::parse_transcription("t.txt", "4 31 G1\n").unwrap();
        let err = trial_from_parts("T", sparse, Some(&kin), Some(("t.txt".into(), segs)), &meta)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("s.safetensors") && err.contains("only a row per sample"),
            "{err}"
        );
    }

    #[test]
    fn nearest_samples_take_the_later_of_two_as_near() {
        // As the training tool's `nearest`: strides 3 and 2, and rows past the last sample.
        let rows: Vec<usize> = (0..8).collect();
        assert_eq!(nearest_samples(&[0, 3, 6], &rows), [0, 0, 1, 1, 1, 2, 2, 2]);
        assert_eq!(nearest_samples(&[0, 2, 4], &rows[..6]), [0, 1, 1, 2, 2, 2]);
        assert_eq!(holding_samples(&[0, 3, 6], &rows), [0, 0, 0, 1, 1, 1, 2, 2]);
    }

    #[test]
    fn a_model_that_takes_every_third_row_is_scored_at_every_row() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/features_pure_vis.weights.safetensors");
        let mut meta = Weights::load(&p).unwrap().meta;
        // One sample every 9 frames (3.3 Hz) from features every 3 (10 Hz).
        meta.sample_rate_hz = meta.source_rate_hz / 9.0;
        let dim = meta.model.feature_dim;
        let frames: Vec<usize> = (0..8).map(|i| 4 + 3 * i).collect();
        let feats = Features {
            path: "split.safetensors".into(),
            t: 8,
            dim,
            data: (0..8 * dim).map(|x| x as f32).collect(),
            frames: Some(frames),
        };
        let segs =
            crate::io::transcription::parse_transcription("t.txt", "4 12 G1\n13 27 G2\n").unwrap();
        let t = trial_from_parts("T", feats, None, Some(("t.txt".into(), segs)), &meta).unwrap();
        assert_eq!(t.frames, vec![4, 13, 22]);
        let Some(Video::Features(v)) = &t.inputs.video else {
            panic!("features expected")
        };
        assert_eq!(
            (v[0], v[dim], v[2 * dim]),
            (0.0, 3.0 * dim as f32, 6.0 * dim as f32)
        );
        let s = t.rows.as_ref().unwrap();
        assert_eq!(s.sample_of_row, [0, 0, 0, 1, 1, 1, 2, 2]);
        assert_eq!(s.truth.as_deref(), Some(&[0, 0, 0, 1, 1, 1, 1, 1][..]));
        // Sample 0 says G2 (1): the rows it holds are wrong, the others right.
        let m = t.score(&[1, 1, 1]).unwrap().unwrap();
        assert_eq!(m.accuracy, 5.0 / 8.0 * 100.0);
        let e = t.score(&[1, 1]).unwrap_err().to_string();
        assert!(e.contains("'T': 2 labels for 3 samples"), "{e}");
        assert_eq!(s.frames, (0..8).map(|i| 4 + 3 * i).collect::<Vec<_>>());
        // The same 8 rows and transcription, for another model.
        let again = |meta: &WeightsMeta| {
            let feats = Features {
                path: "split.safetensors".into(),
                t: 8,
                dim,
                data: vec![0.0; 8 * dim],
                frames: Some((0..8).map(|i| 4 + 3 * i).collect()),
            };
            let segs =
                crate::io::transcription::parse_transcription("t.txt", "4 12 G1\n13 27 G2\n")
                    .unwrap();
            trial_from_parts("T", feats, None, Some(("t.txt".into(), segs)), meta).unwrap()
        };
        // With `upsample: nearest`, rows 1 and 2 after a sample are nearer it and the next.
        meta.upsample = Upsample::Nearest;
        let n = again(&meta);
        assert_eq!(
            n.rows.as_ref().unwrap().sample_of_row,
            [0, 0, 1, 1, 1, 2, 2, 2]
        );
        // Row 2 (frame 10, G1) takes sample 1's G2: 7 of 8 right.
        assert_eq!(
            n.score(&[0, 1, 1]).unwrap().unwrap().accuracy,
            7.0 / 8.0 * 100.0
        );
        meta.upsample = Upsample::Hold;
        // A model at the features' rate is scored at its samples.
        meta.sample_rate_hz = meta.source_rate_hz / 3.0;
        let t = again(&meta);
        assert!(t.rows.is_none() && t.truth.as_deref() == Some(&[0, 0, 0, 1, 1, 1, 1, 1][..]));
    }

    #[test]
    fn own_files_name_the_trial_after_the_first_input() {
        let f = OwnFiles {
            kinematics: Some("x/Suturing_B001.txt.gz".into()),
            features: Some("y/feats.npy".into()),
            ..Default::default()
        };
        assert!(!f.is_empty());
        assert_eq!(f.trial_name(), "Suturing_B001");
        // As a browser names them: no folder, or one of another system's.
        assert_eq!(trial_named_after("Suturing_B001.txt"), "Suturing_B001");
        assert_eq!(trial_named_after("C:\\data\\k.txt.gz"), "k");
        assert_eq!(trial_named_after("feats.npy"), "feats");
        let named = OwnFiles {
            trial: Some("mine".into()),
            ..f
        };
        assert_eq!(named.trial_name(), "mine");
        assert!(OwnFiles::default().is_empty());
        assert_eq!(OwnFiles::default().trial_name(), "trial");
    }

    #[test]
    fn own_files_sample_the_transcribed_span_at_the_model_rate() {
        let d = scratch("span");
        let row = vec!["0.5"; 76].join(" ");
        let kin = d.join("k.txt");
        std::fs::write(&kin, vec![row; 40].join("\n")).unwrap();
        let tr = d.join("t.txt");
        std::fs::write(&tr, "4 20 G1\n21 30 G2\n").unwrap();
        let meta = pure_kin_meta();
        let files = OwnFiles {
            kinematics: Some(kin.clone()),
            transcription: Some(tr),
            ..Default::default()
        };
        let t = files.load(&meta).unwrap();
        // Every third row from the first transcribed frame to the last.
        assert_eq!(t.frames, vec![4, 7, 10, 13, 16, 19, 22, 25, 28]);
        assert_eq!(t.inputs.t, 9);
        let g1 = meta.gestures.iter().position(|g| g == "G1").unwrap();
        assert_eq!(t.truth.as_ref().unwrap()[..6], [g1; 6]);
        assert!(t.rows.is_none());
        // A model below its 10 Hz feature rate takes every third of those rows and is scored at
        // all of them, as when it reads features.
        let mut slow = meta.clone();
        slow.sample_rate_hz = slow.source_rate_hz / 9.0;
        let t = files.load(&slow).unwrap();
        assert_eq!(t.frames, vec![4, 13, 22]);
        let s = t.rows.as_ref().unwrap();
        assert_eq!(s.sample_of_row, [0, 0, 0, 1, 1, 1, 2, 2, 2]);
        assert_eq!(s.truth.as_ref().map(Vec::len), Some(9));
        // Rows placed by --start-frame before the transcription are dropped, on the grid it set.
        let early = OwnFiles {
            start_frame: Some(2),
            ..files.clone()
        };
        assert_eq!(
            early.load(&meta).unwrap().frames,
            vec![5, 8, 11, 14, 17, 20, 23, 26, 29]
        );
        // --start-frame moves the first sample; without a transcription the rows set the end.
        let later = OwnFiles {
            kinematics: Some(kin),
            start_frame: Some(30),
            ..Default::default()
        };
        assert_eq!(later.load(&meta).unwrap().frames, vec![30, 33, 36, 39]);
        let past = OwnFiles {
            start_frame: Some(usize::MAX),
            ..later.clone()
        };
        let e = past.load(&meta).unwrap_err().to_string();
        assert!(
            e.contains("--start-frame 18446744073709551615 is past the largest frame number"),
            "{e}"
        );
        let none = OwnFiles {
            transcription: files.transcription.clone(),
            ..Default::default()
        };
        let e = none.load(&meta).unwrap_err().to_string();
        assert!(
            e.contains("needs the robot's kinematics: --kinematics"),
            "{e}"
        );
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn features_place_a_kinematics_only_models_own_files_as_its_data_folder_trial() {
        use safetensors::tensor::{Dtype, TensorView};
        let d = scratch("kin-feats");
        let meta = pure_kin_meta();
        let dim = meta.model.feature_dim;
        let text: String = (0..60)
            .map(|i| vec![format!("{}", i as f64 / 100.0); 76].join(" ") + "\n")
            .collect();
        std::fs::write(d.join("k.txt"), &text).unwrap();
        std::fs::write(d.join("t.txt"), "4 30 G1\n31 40 G2\n").unwrap();
        // Rows from frame 2, every third: the first within the transcription is frame 5, one
        // after its first frame (4), where the kinematics alone would start.
        let data: Vec<u8> = vec![0.5f32; 16 * dim]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let frames: Vec<u8> = (0..16i32).flat_map(|i| (2 + 3 * i).to_le_bytes()).collect();
        let bytes = safetensors::serialize(
            vec![
                (
                    "T",
                    TensorView::new(Dtype::F32, vec![16, dim], &data).unwrap(),
                ),
                (
                    "T.frames",
                    TensorView::new(Dtype::I32, vec![16], &frames).unwrap(),
                ),
            ],
            None,
        )
        .unwrap();
        std::fs::write(d.join("f.safetensors"), bytes).unwrap();
        let files = OwnFiles {
            trial: Some("T".into()),
            kinematics: Some(d.join("k.txt")),
            features: Some(d.join("f.safetensors")),
            transcription: Some(d.join("t.txt")),
            ..Default::default()
        };
        let got = files.load(&meta).unwrap();
        let kin = read_kinematics(&d.join("k.txt"), meta.kin_columns).unwrap();
        let truth = Some((
            "t.txt".to_string(),
            read_transcription(&d.join("t.txt")).unwrap(),
        ));
        let feats = read_features(&d.join("f.safetensors"), Some("T")).unwrap();
        let want = trial_from_parts("T", feats, Some(&kin), truth, &meta).unwrap();
        assert_eq!(got.frames, want.frames);
        assert_eq!(got.frames[0], 5);
        assert_eq!(got.inputs.left, want.inputs.left);
        assert_eq!(got.truth, want.truth);
        // The features are not the model's input: it takes no video.
        assert!(got.inputs.video.is_none());
        let alone = OwnFiles {
            features: None,
            ..files
        };
        assert_eq!(alone.load(&meta).unwrap().frames[0], 4);
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn kinematics_alone_are_placed_as_own_files_without_features() {
        let d = scratch("kin-alone");
        // Rows that differ, so that a sample taken from the wrong row shows.
        let text: String = (0..40)
            .map(|i| vec![format!("{}", i as f64 / 100.0); 76].join(" ") + "\n")
            .collect();
        std::fs::write(d.join("k.txt"), &text).unwrap();
        std::fs::write(d.join("t.txt"), "4 20 G1\n21 30 G2\n").unwrap();
        let kin = crate::io::kinematics::parse_kinematics("k.txt", &text, 76).unwrap();
        let segs = read_transcription(&d.join("t.txt")).unwrap();
        let mut slow = pure_kin_meta();
        slow.sample_rate_hz = slow.source_rate_hz / 9.0;
        for meta in [pure_kin_meta(), slow] {
            let files = OwnFiles {
                kinematics: Some(d.join("k.txt")),
                transcription: Some(d.join("t.txt")),
                ..Default::default()
            };
            let want = files.load(&meta).unwrap();
            let truth = Some(("t.txt".to_string(), segs.clone()));
            let got = trial_from_kinematics("k", &kin, truth, &meta).unwrap();
            assert_eq!(got.frames, want.frames);
            assert_eq!(got.inputs.left, want.inputs.left);
            assert_eq!(got.inputs.right, want.inputs.right);
            assert_eq!(got.truth, want.truth);
            let rows = |t: &Trial| t.rows.as_ref().map(|r| r.sample_of_row.clone());
            assert_eq!(rows(&got), rows(&want));
            // Without a transcription the first row is frame 0.
            assert_eq!(
                trial_from_kinematics("k", &kin, None, &meta)
                    .unwrap()
                    .frames[0],
                0
            );
        }
        // Kinematics that end before the transcription does are named.
        let half: String = text.lines().take(20).map(|l| format!("{l}\n")).collect();
        let short = crate::io::kinematics::parse_kinematics("short.txt", &half, 76).unwrap();
        let truth = Some(("t.txt".to_string(), segs.clone()));
        let e = trial_from_kinematics("k", &short, truth, &pure_kin_meta()).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("short.txt: its rows end at frame"),
            "{e}"
        );
        // A model that takes video is refused without features.
        let mut vis = pure_kin_meta();
        vis.model.variant = crate::config::Variant::PureVis;
        let e = trial_from_kinematics("k", &kin, None, &vis)
            .unwrap_err()
            .to_string();
        assert!(e.contains("'k': this model needs video features"), "{e}");
        std::fs::remove_dir_all(d).ok();
    }
}
