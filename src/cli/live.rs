//! `mrgnet stream --stdin` and `--input PATH`: live lines from standard input and from files or
//! named pipes, each input a stream of its own, all in one batch over one session. A thread per
//! input reads and parses its lines and resamples them to the model's rate; the main thread
//! pushes the samples that have come (one per stream a tick) and writes each final label as a
//! JSON line tagged with its stream.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read as _, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::Arc;

use mrgnet::config::WeightsMeta;
use mrgnet::io::live::{columns, parse_line, read_line, LiveFrame};
use mrgnet::model::stream::{Final, Sample};
use mrgnet::model::{InputMode, Session, Weights};
use mrgnet::{Error, Result};

use crate::args::{DEFAULT_KIN_STREAM_WEIGHTS, DEFAULT_STREAM_WEIGHTS};
use crate::common::load_weights;

/// The input rates `--input-rate` takes: a logger of a few lines a second to one of 10 kHz.
const MIN_INPUT_RATE_HZ: f64 = 0.1;
const MAX_INPUT_RATE_HZ: f64 = 10_000.0;

/// One live input: its name in messages (`stdin` or the path), its file if it has one, and its
/// lines once open.
pub struct Input {
    name: String,
    path: Option<PathBuf>,
    lines: Option<Box<dyn BufRead + Send>>,
}

impl Input {
    /// Its lines, the file opened on first use (a named pipe's open waits for its writer, so
    /// each input opens in its own reader: one writer feeding several pipes in turn cannot
    /// block the others).
    fn lines(&mut self) -> Result<&mut Box<dyn BufRead + Send>> {
        if self.lines.is_none() {
            let p = self
                .path
                .as_ref()
                .expect("an input without lines has a path");
            let f = std::fs::File::open(p).map_err(|e| Error::io(p.display(), "open", &e))?;
            self.lines = Some(Box::new(BufReader::new(f)));
        }
        Ok(self.lines.as_mut().expect("opened"))
    }
}

/// Standard input (if `stdin`), then each path: stream 0, 1, ...
pub fn open_inputs(stdin: bool, paths: &[PathBuf]) -> Vec<Input> {
    let mut inputs = Vec::new();
    if stdin {
        inputs.push(Input {
            name: "stdin".into(),
            path: None,
            lines: Some(Box::new(BufReader::new(std::io::stdin()))),
        });
    }
    for p in paths {
        inputs.push(Input {
            name: p.display().to_string(),
            path: Some(p.clone()),
            lines: None,
        });
    }
    inputs
}

/// The weights to stream with, loaded: `weights`, or where none were given the shipped live
/// model whose line holds as many numbers as the first input's first line does (the lines
/// read to find it are read again by the stream).
pub fn pick_weights(weights: Option<&Path>, first: &mut Input) -> Result<Weights> {
    if let Some(w) = weights {
        return load_weights(w, "--weights");
    }
    let (mut seen, mut line, mut n) = (String::new(), String::new(), 0);
    let name = first.name.clone();
    let count = loop {
        n += 1;
        if !read_line(first.lines()?, &name, n, &mut line)? {
            break None;
        }
        seen.push_str(&line);
        seen.push('\n');
        if !line.trim().is_empty() {
            break Some(line.split_whitespace().count());
        }
    };
    let rest = first.lines.take().expect("opened above");
    first.lines = Some(Box::new(
        std::io::Cursor::new(seen.into_bytes()).chain(rest),
    ));
    let defaults = [DEFAULT_KIN_STREAM_WEIGHTS, DEFAULT_STREAM_WEIGHTS];
    let Some(count) = count else {
        // No frames: the stream says so, whichever model it is.
        return load_weights(Path::new(DEFAULT_KIN_STREAM_WEIGHTS), "--weights");
    };
    // A shipped file that is missing is passed over: the other may still take the line.
    let mut takes = Vec::new();
    for d in defaults {
        let w = match load_weights(Path::new(d), "--weights") {
            Ok(w) => w,
            Err(e) => {
                takes.push(format!("none from {d} ({e})"));
                continue;
            }
        };
        let want = columns(&w.meta);
        if want == count {
            note!("{count} numbers per line: streaming with {d}");
            return Ok(w);
        }
        takes.push(format!("{want} ({d})"));
    }
    Err(Error::file(
        format!("{}:{n}", first.name),
        format!(
            "{count} numbers; the shipped live models take {}; pass --weights for another model",
            takes.join(" or ")
        ),
    ))
}

/// What a reader thread sends: a model sample of input `i`, or the end of input `i`.
enum Msg {
    Sample(usize, LiveFrame),
    End(usize, Ended),
}

/// How an input ended: the frames and lines it had, and the error that ended it, if any.
struct Ended {
    frames: usize,
    lines: usize,
    failed: Option<Error>,
}

/// Read input `i`'s lines at `rate` Hz and send the model's samples. Line i (of those with
/// numbers) is at i / rate; sample j, at j * stride / source rate, takes the line nearest it,
/// the later of two as near. At the source rate that is every stride-th line. A bad line ends
/// the input.
fn read_input(i: usize, mut input: Input, meta: &WeightsMeta, rate: f64, tx: mpsc::Sender<Msg>) {
    let per_line = rate / meta.source_rate_hz * meta.sample_stride() as f64;
    let nearest_line = |j: usize| (j as f64 * per_line + 0.5).floor() as usize;
    let (mut frames, mut lines, mut next) = (0usize, 0usize, 0usize);
    let mut line = String::new();
    let name = input.name.clone();
    let failed = loop {
        let source = match input.lines() {
            Ok(l) => l,
            Err(e) => break Some(e),
        };
        match read_line(source, &name, lines + 1, &mut line) {
            Ok(true) => lines += 1,
            Ok(false) => break None,
            Err(e) => break Some(e),
        }
        if line.trim().is_empty() {
            continue;
        }
        let f = match parse_line(&name, lines, &line, meta) {
            Ok(f) => f,
            Err(e) => break Some(e),
        };
        let this = frames;
        frames += 1;
        while nearest_line(next) == this {
            next += 1;
            if tx.send(Msg::Sample(i, f.clone())).is_err() {
                return;
            }
        }
    };
    let _ = tx.send(Msg::End(
        i,
        Ended {
            frames,
            lines,
            failed,
        },
    ));
}

/// Live frames from `inputs` (lines at `input_rate` Hz, the model's source rate by default),
/// one JSON line per final label on standard output. An input that ends, or fails at a bad
/// line, ends its stream (its labels still held are given first) while the others go on; the
/// first such error is returned once all have ended.
pub fn stream_live(s: &Session, input_rate: Option<f64>, inputs: Vec<Input>) -> Result<()> {
    let meta = &s.meta;
    let rate = input_rate.unwrap_or(meta.source_rate_hz);
    if !(rate.is_finite() && (MIN_INPUT_RATE_HZ..=MAX_INPUT_RATE_HZ).contains(&rate)) {
        return Err(Error::usage(format!(
            "--input-rate must be a number of Hz from {MIN_INPUT_RATE_HZ} to {MAX_INPUT_RATE_HZ}, got {rate}"
        )));
    }
    if meta.model.variant.uses_video() && meta.model.input_mode == InputMode::Frames {
        return Err(Error::usage(format!(
            "{}: a frames-mode model takes images, and --stdin reads feature vectors; stream it \
             with --trial, or give a features-mode model",
            s.weights_path
        )));
    }
    let n = inputs.len();
    let mut streams = s.streams(n)?;
    let names: Vec<String> = inputs.iter().map(|i| i.name.clone()).collect();
    describe(s, rate, &names);
    let (tx, rx) = mpsc::channel();
    let shared = Arc::new(meta.clone());
    for (i, input) in inputs.into_iter().enumerate() {
        let (tx, meta) = (tx.clone(), Arc::clone(&shared));
        std::thread::spawn(move || read_input(i, input, &meta, rate, tx));
    }
    drop(tx);
    let stdout = std::io::stdout();
    let mut w = stdout.lock();
    let mut queued: Vec<VecDeque<LiveFrame>> = vec![VecDeque::new(); n];
    let mut ended: Vec<Option<Ended>> = (0..n).map(|_| None).collect();
    let (mut done, mut errors) = (vec![false; n], Vec::new());
    // Several inputs: each failure is said as it comes (the run's error is the first).
    let fail = |errors: &mut Vec<Error>, i: usize, e: Error| {
        if n > 1 {
            note!("stream {i} ({}) ended: {e}", names[i]);
        }
        errors.push(e);
    };
    let keep =
        |m: Msg, queued: &mut Vec<VecDeque<LiveFrame>>, ended: &mut Vec<Option<Ended>>| match m {
            Msg::Sample(i, f) => queued[i].push_back(f),
            Msg::End(i, e) => ended[i] = Some(e),
        };
    while done.iter().any(|d| !d) {
        // Wait for something only when nothing is queued; then take all that has come.
        if queued.iter().all(VecDeque::is_empty) {
            match rx.recv() {
                Ok(m) => keep(m, &mut queued, &mut ended),
                // Every reader is gone; one that sent no end stopped part way.
                Err(_) => {
                    let silent: Vec<usize> =
                        (0..n).filter(|&i| !done[i] && ended[i].is_none()).collect();
                    for i in silent {
                        ended[i] = Some(Ended {
                            frames: streams.samples(i)?,
                            lines: 0,
                            failed: Some(Error::file(&names[i], "its reader stopped")),
                        });
                    }
                }
            }
        }
        while let Ok(m) = rx.try_recv() {
            keep(m, &mut queued, &mut ended);
        }
        // One tick: the next sample of each stream that has one (an ended one's are dropped).
        for i in (0..n).filter(|&i| done[i]) {
            queued[i].clear();
        }
        let frames: Vec<(usize, LiveFrame)> = (0..n)
            .filter_map(|i| queued[i].pop_front().map(|f| (i, f)))
            .collect();
        if !frames.is_empty() {
            let pushes: Vec<(usize, Sample)> = (frames.iter())
                .map(|(i, f)| (*i, mrgnet::report::live_sample(f)))
                .collect();
            for (i, finals) in streams.push(s, &pushes)? {
                match finals {
                    Ok(finals) => {
                        let newest = streams.samples(i)? - 1;
                        if !write_finals(&mut w, meta, i, &finals, newest)? {
                            return first(errors);
                        }
                    }
                    // Its outputs were not finite: it ends here, the others go on.
                    Err(e) => {
                        fail(&mut errors, i, e);
                        done[i] = true;
                        queued[i].clear();
                    }
                }
            }
        }
        // A stream whose input has ended and whose samples are all in: its end.
        for i in 0..n {
            if done[i] || !queued[i].is_empty() {
                continue;
            }
            let Some(e) = ended[i].take() else { continue };
            done[i] = true;
            if e.frames == 0 {
                // A logger that died before its first frame must not look like a finished stream.
                let e = e.failed.unwrap_or_else(|| {
                    let read = match e.lines {
                        0 => "no lines".to_string(),
                        n => format!("{n} lines, all blank"),
                    };
                    Error::file(
                        &names[i],
                        format!("no frames before the end of input ({read})"),
                    )
                });
                fail(&mut errors, i, e);
                continue;
            }
            // A delayed model's last, partial group, and what the delay filter holds.
            let last = streams.samples(i)?.saturating_sub(1);
            let finals = streams.finish(s, i)?;
            if !write_finals(&mut w, meta, i, &finals, last)? {
                return first(errors);
            }
            match e.failed {
                Some(err) => fail(&mut errors, i, err),
                None => note!(
                    "end of {}: {} frames, {} samples",
                    names[i],
                    e.frames,
                    streams.samples(i)?
                ),
            }
        }
    }
    first(errors)
}

/// The run's end: the first input's error, if any (each was noted as it came).
fn first(errors: Vec<Error>) -> Result<()> {
    match errors.into_iter().next() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// What the stream says before its first line: how it reads, and the delay it labels with.
fn describe(s: &Session, rate: f64, names: &[String]) {
    let meta = &s.meta;
    let inputs = match names.len() {
        1 => names[0].clone(),
        n => format!("{n} inputs (streams 0 to {}: {})", n - 1, names.join(", ")),
    };
    note!(
        "reading frames from {inputs}: {} numbers per line at {rate} Hz, one sample every \
         {:.3} lines (the model samples at {} Hz)",
        columns(meta),
        rate / meta.sample_rate_hz,
        meta.sample_rate_hz
    );
    if !meta.model.zero_delay {
        let group = 1 << meta.model.encoder.len();
        note!(
            "a causal model with decision delay up to {} samples: labels come {group} at a time, \
             the last group's at the end of input",
            group - 1
        );
    }
    if let Some(f) = s.delay() {
        let offered: Vec<String> = meta
            .delays
            .iter()
            .map(|d| format!("{}", d.seconds))
            .collect();
        note!(
            "the model offers delays of {} s (--delay SECONDS)",
            offered.join(", ")
        );
        let from = match f.window {
            w if w < 0 => format!("{} after", -w),
            w => format!("{w} before"),
        };
        note!(
            "delay {} s: each label final {} samples after its own (mean of {from} to {} after, \
             margin {}), the last ones' at the end of input",
            f.seconds,
            f.lookahead,
            f.lookahead,
            f.margin
        );
    }
}

/// Stream `stream`'s final labels as JSON lines, flushed at once: a live reader sees each as
/// it is made. `newest` is the last sample pushed when they became final; `delay` says how
/// many samples later than its own that was. `false` where the reader has closed standard
/// output.
fn write_finals(
    w: &mut impl Write,
    meta: &WeightsMeta,
    stream: usize,
    finals: &[Final],
    newest: usize,
) -> Result<bool> {
    let stride = meta.sample_stride();
    for fin in finals {
        let v = serde_json::json!({
            "stream": stream,
            "sample": fin.sample,
            "delay": newest - fin.sample,
            "delay_s": ((newest - fin.sample) * stride) as f64 / meta.source_rate_hz,
            "frame": fin.sample * stride,
            "time_s": (fin.sample * stride) as f64 / meta.source_rate_hz,
            "gesture": meta.gestures[fin.label],
            "label": fin.label,
            "probs": fin.probs,
        });
        match writeln!(w, "{v}").and_then(|_| w.flush()) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                note!("standard output closed: the stream ends");
                return Ok(false);
            }
            Err(e) => return Err(Error::io("stdout", "write", &e)),
        }
    }
    Ok(true)
}
