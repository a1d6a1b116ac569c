//! Per-sample predictions as CSV and JSON, and the recognised transcription; writing them so
//! that a folder never mixes the files of two runs.

use std::path::{Path, PathBuf};

use serde_json::json;

use crate::error::{Error, Result};
use crate::io::transcription::Segment;
use crate::metrics::TrialMetrics;
use crate::trial::Outputs;

/// An output folder, created and checked writable before any work is done for it, and held
/// by this run alone ([`OutputDir::prepare`]) until it is dropped.
#[derive(Debug)]
pub struct OutputDir {
    pub path: PathBuf,
    /// The lock that keeps a second run out (none for a single file's folder).
    lock: Option<std::fs::File>,
    /// Whether this run created the folder: one it created and wrote nothing in goes again.
    created: bool,
    written: std::cell::Cell<bool>,
}

/// The lock file in an output folder: held (an OS file lock) while a run writes there.
pub const LOCK_FILE: &str = ".mrgnet.lock";

/// `name` beside its final place, hidden, unique to this process.
fn temporary(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

impl OutputDir {
    /// Create `path` if needed, check a file can be written there, and lock it: a second run
    /// into the same folder is refused while this one holds it, so that the folder never holds
    /// one run's files beside another's. The folder, where this run created it (not the
    /// parents it needed), is removed again if it is dropped before anything was written (a run
    /// that failed leaves no empty output folder).
    pub fn prepare(path: &Path) -> Result<OutputDir> {
        let mut dir = Self::unlocked(path)?;
        let lock_path = path.join(LOCK_FILE);
        // A run that gave the folder up unlinks its lock file: a lock taken on that file after
        // it went is no lock, so take the one at the path until they are the same file.
        for _ in 0..8 {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&lock_path)
                .map_err(|e| Error::io(lock_path.display(), "create the lock file", &e))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => {
                    return Err(Error::usage(format!(
                        "{}: another mrgnet run is writing its files in this folder; wait for \
                         it to end, or give another output folder",
                        path.display()
                    )))
                }
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(Error::io(lock_path.display(), "lock", &e))
                }
            }
            if still_at(&file, &lock_path) {
                dir.lock = Some(file);
                return Ok(dir);
            }
        }
        Err(Error::usage(format!(
            "{}: its lock file keeps being replaced; another mrgnet run is taking this folder",
            path.display()
        )))
    }

    /// Created and checked writable, not locked: the folder of a single file, which
    /// [`OutputDir::write_all`] replaces whole.
    fn unlocked(path: &Path) -> Result<OutputDir> {
        let created = !path.exists();
        std::fs::create_dir_all(path)
            .map_err(|e| Error::io(path.display(), "create the output folder", &e))?;
        let dir = OutputDir {
            path: path.to_path_buf(),
            lock: None,
            created,
            written: std::cell::Cell::new(false),
        };
        let probe = temporary(&path.join("probe"));
        std::fs::write(&probe, b"")
            .map_err(|e| Error::io(path.display(), "write in the output folder", &e))?;
        std::fs::remove_file(&probe).map_err(|e| Error::io(probe.display(), "remove", &e))?;
        Ok(dir)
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
        self.written.set(true);
        Ok(finals)
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if self.created && !self.written.get() {
            // Unlinked while still held, so that no other run locks it in between; one that
            // opened it before finds it gone (`still_at`) and takes a new one.
            if self.lock.is_some() {
                let _ = std::fs::remove_file(self.path.join(LOCK_FILE));
            }
            self.lock = None;
            // Only an empty folder goes: remove_dir refuses any other.
            let _ = std::fs::remove_dir(&self.path);
        }
    }
}

/// Whether the open `file` is still the file at `path` (not unlinked, not replaced).
#[cfg(unix)]
fn still_at(file: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Elsewhere a file that is open cannot be unlinked, so it is still there.
#[cfg(not(unix))]
fn still_at(_: &std::fs::File, path: &Path) -> bool {
    path.exists()
}

/// What a run reads, for [`check_outputs`]: a file, or a folder all of whose files are inputs.
pub enum Read<'a> {
    File(&'a Path),
    Folder(&'a Path),
}

/// `path` as it will be when written: the longest part that exists resolved (symlinks, `..`),
/// the rest appended with its own `.` and `..` applied.
pub fn resolved(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().unwrap_or_default().join(path)
    };
    let mut existing = abs.clone();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (existing.file_name(), existing.parent()) {
            (Some(name), Some(parent)) => {
                rest.push(name.to_os_string());
                existing = parent.to_path_buf();
            }
            // `..` at the end of a path that does not exist: resolve its parent, then step up.
            (None, Some(parent)) => {
                rest.push("..".into());
                existing = parent.to_path_buf();
            }
            _ => break,
        }
    }
    let mut out = std::fs::canonicalize(&existing).unwrap_or(existing);
    for part in rest.iter().rev() {
        match part.to_str() {
            Some("..") => {
                out.pop();
            }
            Some(".") => {}
            _ => out.push(part),
        }
    }
    out
}

/// Refuse, before any work, an output file that is, or lies inside a folder that is, something
/// the run reads: with symlinks and `..` resolved, a prediction must never replace its own
/// ground truth or its weights.
pub fn check_outputs(outputs: &[PathBuf], reads: &[Read]) -> Result<()> {
    for out in outputs {
        let o = resolved(out);
        for r in reads {
            let (input, inside) = match r {
                Read::File(p) => (resolved(p), false),
                Read::Folder(p) => (resolved(p), true),
            };
            if o == input || (inside && o.starts_with(&input)) {
                let what = match r {
                    Read::File(p) => format!("{}, an input of this run", p.display()),
                    Read::Folder(p) => format!("inside {}, which this run reads", p.display()),
                };
                return Err(Error::usage(format!(
                    "{}: an output would be written over {what}; give another output path",
                    out.display()
                )));
            }
        }
    }
    Ok(())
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
        OutputDir::unlocked(dir)?,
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
        let left = listed(&d);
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
        assert_eq!(listed(&d).len(), 2, "nothing left beside");
        // A run that succeeds replaces the files and leaves nothing beside them.
        std::fs::remove_dir(d.join("b.png")).unwrap();
        out.write_all(&[("a.txt", b"new a".to_vec()), ("b.png", b"new".to_vec())])
            .unwrap();
        assert_eq!(std::fs::read(d.join("a.txt")).unwrap(), b"new a");
        assert_eq!(listed(&d).len(), 2);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_output_file_written_as_a_folder_is_refused() {
        let d = std::env::temp_dir().join(format!("mrgnet-out-slash-{}", std::process::id()));
        let (dir, name) = prepare_file(&d.join("x.png")).unwrap();
        assert_eq!(name, "x.png");
        assert!(d.is_dir());
        // Dropped with nothing written, the folder it created goes again.
        drop(dir);
        assert!(!d.exists());
        let slash = format!("{}/new/", d.display());
        let Err(e) = prepare_file(Path::new(&slash)) else {
            panic!("refused")
        };
        assert_eq!(
            e.to_string(),
            format!("{slash}: not a file name (a folder?)")
        );
        assert!(!d.join("new").exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    /// The files of a folder but its lock.
    fn listed(d: &Path) -> Vec<std::ffi::OsString> {
        std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .filter(|n| n != LOCK_FILE)
            .collect()
    }

    #[test]
    fn a_second_run_into_a_held_folder_is_refused() {
        let d = std::env::temp_dir().join(format!("mrgnet-out-lock-{}", std::process::id()));
        let first = OutputDir::prepare(&d).unwrap();
        let e = OutputDir::prepare(&d).unwrap_err().to_string();
        assert!(e.contains("another mrgnet run is writing"), "{e}");
        first.write_all(&[("a.txt", b"a".to_vec())]).unwrap();
        drop(first);
        // Written in, the folder stays; free again, it can be taken.
        let again = OutputDir::prepare(&d).unwrap();
        drop(again);
        assert_eq!(listed(&d).len(), 1);
        std::fs::remove_dir_all(&d).unwrap();
        // A folder the run created and wrote nothing in goes when the run fails.
        drop(OutputDir::prepare(&d).unwrap());
        assert!(!d.exists());
    }

    #[test]
    fn outputs_over_inputs_are_refused_through_links_and_dots() {
        let d = std::env::temp_dir().join(format!("mrgnet-out-guard-{}", std::process::id()));
        std::fs::create_dir_all(d.join("data/sub")).unwrap();
        let truth = d.join("data/sub/transcription.txt");
        std::fs::write(&truth, "0 9 G1\n").unwrap();
        let weights = d.join("w.safetensors");
        std::fs::write(&weights, "x").unwrap();
        let reads = [Read::File(&truth), Read::File(&weights)];
        let refused = |out: PathBuf| check_outputs(&[out], &reads).is_err();
        assert!(refused(truth.clone()));
        assert!(refused(d.join("data/sub/../sub/./transcription.txt")));
        assert!(refused(d.join("new/../w.safetensors")));
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(d.join("data"), d.join("link")).unwrap();
            assert!(refused(d.join("link/sub/transcription.txt")));
            std::os::unix::fs::symlink(&weights, d.join("w2")).unwrap();
            assert!(refused(d.join("w2")));
        }
        assert!(!refused(d.join("data/sub/predictions.csv")));
        assert!(!refused(d.join("new/transcription.txt")));
        // Anything inside a folder that is read is refused.
        let folder = [Read::Folder(&d.join("data"))];
        let e = check_outputs(&[d.join("data/new/x.png")], &folder)
            .unwrap_err()
            .to_string();
        assert!(e.contains("which this run reads"), "{e}");
        assert!(check_outputs(&[d.join("x.png")], &folder).is_ok());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
