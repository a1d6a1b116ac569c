//! Per-sample predictions as CSV and JSON, and the recognised transcription; writing them so
//! that a folder never mixes the files of two runs.

use std::path::{Path, PathBuf};

use serde_json::json;

use crate::error::{Error, Result};
use crate::io::transcription::Segment;
use crate::metrics::TrialMetrics;
use crate::trial::Outputs;

/// An output folder, created and checked writable before any work is done for it.
#[derive(Debug, Clone)]
pub struct OutputDir {
    pub path: PathBuf,
}

/// `name` beside its final place, hidden, unique to this process.
fn temporary(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

impl OutputDir {
    /// Create `path` if needed and check a file can be written there.
    pub fn prepare(path: &Path) -> Result<OutputDir> {
        std::fs::create_dir_all(path)
            .map_err(|e| Error::io(path.display(), "create the output folder", &e))?;
        let probe = temporary(&path.join("probe"));
        std::fs::write(&probe, b"")
            .map_err(|e| Error::io(path.display(), "write in the output folder", &e))?;
        std::fs::remove_file(&probe).map_err(|e| Error::io(probe.display(), "remove", &e))?;
        Ok(OutputDir {
            path: path.to_path_buf(),
        })
    }

    /// Write every file under a temporary name first, then put them in place: when anything
    /// fails, the temporaries go and the folder keeps the previous run's files untouched. A
    /// name that is a folder is refused before anything is written. The previous files are
    /// moved aside (renamed) before the new ones go in, and moved back if one cannot (a
    /// process killed between the two steps leaves them aside as `.NAME.PID.old`).
    pub fn write_all(&self, files: &[(&str, Vec<u8>)]) -> Result<Vec<PathBuf>> {
        let finals: Vec<PathBuf> = files.iter().map(|(n, _)| self.path.join(n)).collect();
        if let Some(f) = finals.iter().find(|f| f.is_dir()) {
            return Err(Error::usage(format!(
                "{}: is a folder, where this run writes a file",
                f.display()
            )));
        }
        let temps: Vec<PathBuf> = finals.iter().map(|p| temporary(p)).collect();
        let remove = |paths: &[PathBuf]| {
            for p in paths {
                let _ = std::fs::remove_file(p);
            }
        };
        for (i, (_, bytes)) in files.iter().enumerate() {
            if let Err(e) = std::fs::write(&temps[i], bytes) {
                remove(&temps[..=i]);
                return Err(Error::io(finals[i].display(), "write", &e));
            }
        }
        let olds: Vec<PathBuf> = finals
            .iter()
            .map(|p| temporary(p).with_extension("old"))
            .collect();
        // Put back what was moved aside, for the files `0..n`, taking out any new ones.
        let restore = |n: usize| {
            for (f, o) in finals[..n].iter().zip(&olds) {
                if o.exists() {
                    let _ = std::fs::rename(o, f);
                } else {
                    let _ = std::fs::remove_file(f);
                }
            }
        };
        for (i, (f, o)) in finals.iter().zip(&olds).enumerate() {
            if f.exists() {
                if let Err(e) = std::fs::rename(f, o) {
                    restore(i);
                    remove(&temps);
                    return Err(Error::io(f.display(), "replace", &e));
                }
            }
        }
        for (i, (t, f)) in temps.iter().zip(&finals).enumerate() {
            if let Err(e) = std::fs::rename(t, f) {
                restore(finals.len());
                remove(&temps[i..]);
                return Err(Error::io(f.display(), "write", &e));
            }
        }
        remove(&olds);
        Ok(finals)
    }
}

/// The folder `path` will be written in, prepared, and the file's name; the file itself is
/// left as it is. Callers check an output file this way before any work for it.
pub fn prepare_file(path: &Path) -> Result<(OutputDir, String)> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    // `Path` drops a trailing separator ("out/x/" has the file name "x"), but a user who wrote
    // one meant a folder.
    let folder = path.to_string_lossy().ends_with(std::path::is_separator);
    let name = path
        .file_name()
        .filter(|_| !folder && !path.is_dir())
        .ok_or_else(|| Error::usage(format!("{}: not a file name (a folder?)", path.display())))?;
    Ok((
        OutputDir::prepare(dir)?,
        name.to_string_lossy().into_owned(),
    ))
}

/// Write `text` to `path` (a temporary file renamed into place), creating folders.
pub fn write_file(path: &Path, text: &str) -> Result<()> {
    let (dir, name) = prepare_file(path)?;
    dir.write_all(&[(&name, text.as_bytes().to_vec())])?;
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_the_previous_files() {
        let d = std::env::temp_dir().join(format!("mrgnet-out-{}", std::process::id()));
        let out = OutputDir::prepare(&d).unwrap();
        out.write_all(&[("a.txt", b"old a".to_vec()), ("b.txt", b"old b".to_vec())])
            .unwrap();
        // "b.txt/x" cannot be written (b.txt is a file): nothing of the new run may land.
        let e = out
            .write_all(&[("a.txt", b"new a".to_vec()), ("b.txt/x", b"new".to_vec())])
            .unwrap_err()
            .to_string();
        assert!(e.contains("b.txt/x: cannot write"), "{e}");
        assert_eq!(std::fs::read(d.join("a.txt")).unwrap(), b"old a");
        let left: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left.len(), 2, "temporaries removed: {left:?}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_folder_where_a_file_goes_is_refused_before_anything_changes() {
        let d = std::env::temp_dir().join(format!("mrgnet-out-dir-{}", std::process::id()));
        let out = OutputDir::prepare(&d).unwrap();
        out.write_all(&[("a.txt", b"old a".to_vec())]).unwrap();
        std::fs::create_dir(d.join("b.png")).unwrap();
        let e = out
            .write_all(&[("a.txt", b"new a".to_vec()), ("b.png", b"new".to_vec())])
            .unwrap_err()
            .to_string();
        assert!(e.contains("b.png: is a folder"), "{e}");
        assert_eq!(std::fs::read(d.join("a.txt")).unwrap(), b"old a");
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            2,
            "nothing left beside"
        );
        // A run that succeeds replaces the files and leaves nothing beside them.
        std::fs::remove_dir(d.join("b.png")).unwrap();
        out.write_all(&[("a.txt", b"new a".to_vec()), ("b.png", b"new".to_vec())])
            .unwrap();
        assert_eq!(std::fs::read(d.join("a.txt")).unwrap(), b"new a");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_output_file_written_as_a_folder_is_refused() {
        let d = std::env::temp_dir().join(format!("mrgnet-out-slash-{}", std::process::id()));
        let (_, name) = prepare_file(&d.join("x.png")).unwrap();
        assert_eq!(name, "x.png");
        let slash = format!("{}/new/", d.display());
        let Err(e) = prepare_file(Path::new(&slash)) else {
            panic!("refused")
        };
        assert_eq!(
            e.to_string(),
            format!("{slash}: not a file name (a folder?)")
        );
        assert!(!d.join("new").exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
