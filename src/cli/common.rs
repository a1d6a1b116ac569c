//! What several commands share: the session of a weights file, printing a prediction, the
//! files a prediction writes and what they must not overwrite.

use std::path::{Path, PathBuf};
use std::time::Instant;

use mrgnet::io::jigsaws::{gesture_names, Trial};
use mrgnet::io::outputs::{check_outputs, OutputDir, Read};
use mrgnet::metrics::TrialMetrics;
use mrgnet::model::{Session, Weights};
use mrgnet::report::{predict, Prediction, PREDICTION_FILES};
use mrgnet::{Context, ContextOptions, Error, Result};

use crate::args::{Cli, DEFAULT_KIN_STREAM_WEIGHTS, DEFAULT_STREAM_WEIGHTS, DEFAULT_WEIGHTS};

pub fn options(cli: &Cli) -> ContextOptions {
    let clean = |v: &Option<String>| v.clone().filter(|s| !s.trim().is_empty());
    ContextOptions {
        adapter: clean(&cli.adapter),
        backend: clean(&cli.backend),
        max_storage_binding: None,
        kernels: std::env::var(mrgnet::gpu::context::KERNELS_ENV)
            .ok()
            .filter(|v| !v.trim().is_empty()),
    }
}

/// Mesa's software Vulkan (lavapipe) hands each dispatch to a pool of worker threads and waits
/// for them; a stream's tick is about 20 small dispatches, so those wake-ups are most of its
/// time. Run on the submitting thread (`LP_NUM_THREADS=0`), a push took half as long at p50
/// and p99 (docs/performance.md), while a whole trial's large dispatches gain a little from the
/// pool. So the stream commands ask for it, unless the user set the variable. Hardware drivers
/// do not read it. It must be set before the driver loads, while the process has one thread.
pub fn inline_software_compute() {
    if std::env::var_os(SOFTWARE_THREADS_ENV).is_none() {
        std::env::set_var(SOFTWARE_THREADS_ENV, "0");
    }
}

/// The variable that sets lavapipe's (and llvmpipe's) worker threads.
pub const SOFTWARE_THREADS_ENV: &str = "LP_NUM_THREADS";

/// Its value as a stream benchmark ran (null when unset), for the JSON, so that figures say
/// how the software adapter ran.
pub fn software_threads() -> serde_json::Value {
    match std::env::var(SOFTWARE_THREADS_ENV) {
        Ok(v) => v.into(),
        Err(_) => serde_json::Value::Null,
    }
}

/// The weights file `weights`, loaded and checked; `flag` is the option that names it, for the
/// hint when it is missing.
pub fn load_weights(weights: &Path, flag: &str) -> Result<Weights> {
    Weights::load(weights).map_err(|e| match e {
        Error::Io {
            path,
            action,
            kind: std::io::ErrorKind::NotFound,
            message,
        } => Error::usage(if [DEFAULT_STREAM_WEIGHTS, DEFAULT_KIN_STREAM_WEIGHTS]
            .iter()
            .any(|d| weights == Path::new(d))
        {
            // The usual hint would point to the offline default, which cannot stream.
            format!(
                "{path}: cannot {action}: {message}. Pass {flag} FILE with a causal model \
                 (a zero-delay causal model gives each label at once), or train this one with `python -m tools train --all-trials \
                 {} --zero-delay` (weights/README.md gives each shipped model's command)",
                weights.display()
            )
        } else {
            format!(
                "{path}: cannot {action}: {message}. Pass {flag} FILE, or train weights with \
                 `python -m tools train --all-trials OUT` (the default model ships in \
                 {DEFAULT_WEIGHTS})"
            )
        }),
        other => other,
    })
}

/// A session of `weights`; `flag` is the option that names the file, for the hint when it is
/// missing.
pub fn session(opts: &ContextOptions, weights: &Path, flag: &str) -> Result<Session> {
    session_of(opts, &load_weights(weights, flag)?)
}

/// A session of weights already loaded, on a new device.
pub fn session_of(opts: &ContextOptions, w: &Weights) -> Result<Session> {
    let ctx = Context::new(opts)?;
    note!("{}", ctx.describe());
    Session::new(ctx, w)
}

pub fn print_prediction(p: &Prediction, gestures_desc: &[(String, String)], rate: f64) {
    let rows = match p.outputs.t == p.samples {
        true => String::new(),
        false => format!(" (predictions at {} feature rows)", p.outputs.t),
    };
    say!(
        "{}: {} samples{rows}, {} segments recognised",
        p.trial,
        p.samples,
        p.segments.len()
    );
    say!("  {:>7} {:>7} {:>8}  gesture", "start", "end", "seconds");
    for s in &p.segments {
        let desc = gestures_desc
            .iter()
            .find(|(c, _)| *c == s.gesture)
            .map(|(_, d)| d.as_str())
            .unwrap_or("");
        say!(
            "  {:>7} {:>7} {:>8.1}  {} {}",
            s.start,
            s.end,
            (s.end + 1 - s.start) as f64 / rate,
            s.gesture,
            desc
        );
    }
    if let Some(m) = &p.metrics {
        say!("  {}", metrics_line(m));
    }
}

/// A trial's metrics as `predict` and `compare` print them.
pub fn metrics_line(m: &TrialMetrics) -> String {
    format!(
        "accuracy {:.2}%  edit {:.2}  F1@10 {:.2}  F1@25 {:.2}  F1@50 {:.2}",
        m.accuracy, m.edit, m.f1_10, m.f1_25, m.f1_50
    )
}

pub fn run_and_write(s: &Session, trial: &Trial, root: &Path, out: &OutputDir) -> Result<()> {
    let start = Instant::now();
    let p = predict(s, trial)?;
    let secs = start.elapsed().as_secs_f64();
    let desc = gesture_names(root);
    print_prediction(&p, &desc, s.meta.source_rate_hz);
    let files = p.write(s, out, &desc)?;
    say!("  inference {secs:.2} s on {}", s.ctx().adapter.label());
    for f in files {
        say!("  wrote {}", f.display());
    }
    Ok(())
}

pub fn progress(done: usize, total: usize, what: &str) {
    let width = 30;
    let filled = done * width / total.max(1);
    note_part!(
        "\r[{}{}] {done}/{total} {what:<20}",
        "#".repeat(filled),
        " ".repeat(width - filled)
    );
    if done == total {
        note!("");
    }
}

/// The output folder of a prediction, refused before any work if one of its files would be
/// written over something the run reads, then prepared and locked.
pub fn prediction_dir(out: &Path, reads: &[Read]) -> Result<OutputDir> {
    let files: Vec<PathBuf> = PREDICTION_FILES.iter().map(|f| out.join(f)).collect();
    check_outputs(&files, reads)?;
    OutputDir::prepare(out)
}
