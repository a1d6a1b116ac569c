//! `mrgnet demo` and `mrgnet predict`: one trial, its predictions written.

use std::path::PathBuf;

use mrgnet::io::jigsaws::{Dataset, OwnFiles};
use mrgnet::io::outputs::Read;
use mrgnet::{ContextOptions, Error, Result};

use crate::args::{DemoArgs, PredictArgs};
use crate::common::{prediction_dir, run_and_write, session};

pub fn demo_cmd(opts: &ContextOptions, a: &DemoArgs) -> Result<()> {
    let reads = [Read::File(&a.model.weights), Read::Folder(&a.data.data)];
    let out = prediction_dir(&a.out, &reads)?;
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let s = session(opts, &a.model.weights, "--weights")?;
    let k = ds.features_split(&s.meta, &a.trial, None)?;
    let t = ds.load_trial(&a.trial, k, &s.meta)?;
    if let Some(on) = &s.meta.trained_on {
        let variant = s.meta.model.variant.name();
        let members = match s.meta.members {
            1 => String::new(),
            k => format!(", an ensemble of {k}"),
        };
        let speeds = match &s.meta.speeds[..] {
            [_] => String::new(),
            all => format!(", run at speeds {all:?}"),
        };
        let merged = match s.meta.min_segment {
            0 | 1 => String::new(),
            k => format!(", segments under {k} samples merged"),
        };
        say!(
            "model: {} ({variant}{members}{speeds}{merged}, trained on {on})",
            s.weights_path
        );
    }
    run_and_write(&s, &t, &a.data.data, &out)
}

pub fn predict_cmd(opts: &ContextOptions, a: &PredictArgs) -> Result<()> {
    let files = OwnFiles {
        trial: a.trial.clone(),
        kinematics: a.kinematics.clone(),
        features: a.features.clone(),
        frames_dir: a.frames.clone(),
        transcription: a.transcription.clone(),
        start_frame: a.start_frame,
    };
    if files.is_empty() && a.trial.is_none() {
        return Err(Error::usage(
            "name a --trial of the data folder, or give --kinematics with --features or --frames",
        ));
    }
    // The data folder has its own transcription and frame numbers: ignoring the user's would
    // score against a truth other than the one asked for.
    let own_only = [
        (a.transcription.is_some(), "--transcription"),
        (a.start_frame.is_some(), "--start-frame"),
    ];
    if let Some((_, flag)) = own_only
        .iter()
        .find(|(given, _)| *given && files.is_empty())
    {
        return Err(Error::usage(format!(
            "{flag} goes with your own files (--kinematics with --features or --frames); a \
             --trial of the data folder is read with the folder's transcription and frame numbers"
        )));
    }
    if a.split.is_some() && !files.is_empty() {
        return Err(Error::usage(
            "--split picks the data folder's features for a --trial; with your own files, give \
             the features file itself (--features split_<k>.safetensors --trial NAME)",
        ));
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(files.trial_name()));
    let mut reads = vec![Read::File(&a.model.weights), Read::Folder(&a.data.data)];
    reads.extend(
        [&a.kinematics, &a.features, &a.transcription]
            .into_iter()
            .flatten()
            .map(|p| Read::File(p)),
    );
    reads.extend(a.frames.iter().map(|p| Read::Folder(p)));
    let out = prediction_dir(&out, &reads)?;
    let s = session(opts, &a.model.weights, "--weights")?;
    let t = if files.is_empty() {
        let name = files.trial_name();
        let name = name.as_str();
        let ds = Dataset::open(&a.data.data, &a.data.task)?;
        let k = ds.features_split(&s.meta, name, a.split)?;
        ds.load_trial(name, k, &s.meta)?
    } else {
        files.load(&s.meta)?
    };
    run_and_write(&s, &t, &a.data.data, &out)
}
