//! `mrgnet compare`: several models' ribbons of one trial in one picture.

use std::path::{Path, PathBuf};

use mrgnet::io::jigsaws::{gesture_names, Dataset};
use mrgnet::io::outputs::{check_outputs, prepare_file, Read};
use mrgnet::model::Session;
use mrgnet::report::{comparison_png, predict, Compared};
use mrgnet::{Context, ContextOptions, Result};

use crate::args::CompareArgs;
use crate::common::{load_weights, metrics_line};

/// `NAME=WEIGHTS`, or `WEIGHTS` named by its file stem: an existing file's path is never
/// split, nor one whose part before the first `=` looks like a folder.
fn model_spec(spec: &str) -> (String, PathBuf) {
    match spec.split_once('=') {
        Some((name, path))
            if !name.is_empty()
                && !path.is_empty()
                && !name.contains(std::path::is_separator)
                && !Path::new(spec).is_file() =>
        {
            (name.to_string(), PathBuf::from(path))
        }
        _ => {
            let path = PathBuf::from(spec);
            let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
            (stem.unwrap_or_else(|| spec.to_string()), path)
        }
    }
}

pub fn compare_cmd(opts: &ContextOptions, a: &CompareArgs) -> Result<()> {
    let specs: Vec<(String, PathBuf)> = a.models.iter().map(|m| model_spec(m)).collect();
    // Checked before any model runs, so a bad path does not waste the inferences: the picture
    // must not replace a model or a data file, and every model must load and have the trial's
    // features.
    let mut reads: Vec<Read> = specs.iter().map(|(_, p)| Read::File(p)).collect();
    reads.push(Read::Folder(&a.data.data));
    check_outputs(std::slice::from_ref(&a.out), &reads)?;
    let (dir, file) = prepare_file(&a.out)?;
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let desc = gesture_names(&a.data.data);
    let mut loaded = Vec::new();
    for (name, path) in specs {
        let w = load_weights(&path, "--model")?;
        let k = ds.features_split(&w.meta, &a.trial, None)?;
        loaded.push((name, w, k));
    }
    // One device for every model: each session holds its weights and buffers over a clone.
    let ctx = Context::new(opts)?;
    note!("{}", ctx.describe());
    let mut models = Vec::new();
    for (name, w, k) in loaded {
        let s = Session::new(ctx.clone(), &w)?;
        let p = predict(&s, &ds.load_trial(&a.trial, k, &s.meta)?)?;
        match &p.metrics {
            Some(m) => say!("{name}: {} segments, {}", p.segments.len(), metrics_line(m)),
            None => say!("{name}: {} segments", p.segments.len()),
        }
        models.push(Compared {
            name,
            gestures: s.meta.gestures.clone(),
            prediction: p,
        });
    }
    let shown = a.out.display().to_string();
    let png = comparison_png(&models, &desc, &shown)?;
    dir.write_all(&[(&file, png)])?;
    say!("wrote {shown}");
    note!(
        "{} models on {} device(s)",
        a.models.len(),
        mrgnet::gpu::context::devices_created()
    );
    Ok(())
}
