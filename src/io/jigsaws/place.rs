//! A trial's rows at the model's samples: which feature rows, frames or kinematics rows it
//! takes, where they sit against the transcription, and the inputs assembled from them.

use crate::config::{Upsample, WeightsMeta};
use crate::error::{Error, Result};
use crate::io::features::Features;
use crate::io::kinematics::{model_inputs, Kinematics};
use crate::io::transcription::{labels_at, Segment, MAX_FRAME};
use crate::trial::{Inputs, SpeedRun, Video};

use super::{Rows, Trial};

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
pub(super) fn features_at_samples(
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
pub(super) fn transcribed_span(segs: &[Segment]) -> (usize, usize) {
    (segs[0].start, segs[segs.len() - 1].end)
}

/// Inputs whose rows (`frames`, evenly spaced) start after the transcription's first frame or
/// end before its last by more than a row's step would be scored on part of the trial as if it
/// were the whole: refused, naming the input (`path`). Within a step they are not: the
/// release's own files end up to one 10 Hz step before their transcription's last frame.
pub(super) fn covers_transcription(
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
pub(super) fn feature_rows(
    first: usize,
    end: usize,
    last: Option<usize>,
    meta: &WeightsMeta,
) -> Vec<usize> {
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
pub(super) fn first_in_span(
    first: usize,
    span: Option<(usize, usize)>,
    meta: &WeightsMeta,
) -> usize {
    match span {
        Some((a, _)) if first < a => {
            first + (a - first).div_ceil(meta.feature_stride()) * meta.feature_stride()
        }
        _ => first,
    }
}

/// Sample frames from `first` to `end` (exclusive) at the model's rate, and where that is below
/// its feature rate, the frames of every feature row too (to score at), none past `last`.
pub(super) fn frames_at_samples(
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

/// A frames-mode trial from frames in memory (`[N, height, width, 3]` RGB bytes, one per 30 Hz
/// frame from frame 0) and kinematics when the model takes them, placed as
/// [`super::OwnFiles::load`] places a folder of frames with no transcription.
pub fn trial_from_rgb_frames(
    trial: &str,
    rgb: &[u8],
    shape: (usize, usize, usize),
    kin: Option<&Kinematics>,
    meta: &WeightsMeta,
) -> Result<Trial> {
    let (fr, rows) = frames_at_samples(0, shape.0, None, meta);
    if fr.is_empty() {
        return Err(Error::usage("frames: no frames"));
    }
    let frames = crate::io::frames::rgb_frames(rgb, shape, &fr, meta.model.image_size)?;
    assemble_trial(
        trial.to_string(),
        (fr, rows),
        Some((Video::Frames(frames), None)),
        kin,
        None,
        meta,
    )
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
pub(super) fn kinematics_samples(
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
