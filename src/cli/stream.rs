//! `mrgnet stream`: a causal model one sample at a time, over a replayed trial or live lines.

use std::io::{BufRead, Read as _, Write};
use std::path::Path;

use mrgnet::io::jigsaws::{gesture_names, Dataset};
use mrgnet::io::outputs::Read;
use mrgnet::model::{InputMode, Session, Weights};
use mrgnet::report::{quantile, Prediction};
use mrgnet::{ContextOptions, Error, Result};

use crate::args::{StreamArgs, DEFAULT_KIN_STREAM_WEIGHTS, DEFAULT_STREAM_WEIGHTS};
use crate::common::{load_weights, prediction_dir, session, session_of};

pub fn stream_cmd(opts: &ContextOptions, a: &StreamArgs) -> Result<()> {
    if !(a.speed.is_finite() && a.speed > 0.0) {
        return Err(Error::usage(format!(
            "--speed must be a finite number above 0, got {}",
            a.speed
        )));
    }
    // A budget no model takes is refused before a line is read (one the model does not offer,
    // once it is loaded).
    if let Some(m) = a.delay.and_then(mrgnet::config::budget_problem) {
        return Err(Error::usage(format!("--delay: {m}")));
    }
    if a.stdin {
        let (weights, input) = live_input(a.weights.as_deref())?;
        let mut s = session_of(opts, &weights)?;
        budget(&mut s, a.delay)?;
        return stream_stdin(&s, a.input_rate, input);
    }
    let weights = a
        .weights
        .clone()
        .unwrap_or_else(|| DEFAULT_STREAM_WEIGHTS.into());
    let reads = [Read::File(&weights), Read::Folder(&a.data.data)];
    let out = a
        .out
        .as_deref()
        .map(|o| prediction_dir(o, &reads))
        .transpose()?;
    let mut s = session(opts, &weights, "--weights")?;
    budget(&mut s, a.delay)?;
    let name = a
        .trial
        .as_deref()
        .expect("clap requires --trial without --stdin");
    let rate = s.meta.sample_rate_hz;
    let period = match a.fast {
        true => None,
        false => Some(sample_period(rate, a.speed)?),
    };
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let k = ds.features_split(&s.meta, name, a.split)?;
    let trial = ds.load_trial(name, k, &s.meta)?;
    let pace = if a.fast {
        "as fast as possible".to_string()
    } else {
        format!("{}x real time", a.speed)
    };
    say!(
        "streaming {name}: {} samples at {rate} Hz, {pace}, on {}",
        trial.inputs.t,
        s.ctx().adapter.label()
    );
    let desc = gesture_names(&a.data.data);
    let name_of = |g: &str| {
        desc.iter()
            .find(|(c, _)| c == g)
            .map(|(_, d)| d.clone())
            .unwrap_or_default()
    };
    say!(
        "  {:>7} {:>8}  {:<36} {:>14}",
        "sample",
        "time",
        "gesture recognised",
        "delay"
    );
    let mut last = None;
    let mut delay = 0;
    let replay = mrgnet::report::replay(&s, &trial, period, |f, d, ms| {
        delay = delay.max(d);
        if last != Some(f.label) {
            last = Some(f.label);
            let g = &s.meta.gestures[f.label];
            let label = format!("{g} {}", name_of(g));
            say!(
                "  {:>7} {:>7.1}s  {label:<36.36} {:>3} + {ms:>5.1} ms",
                f.sample,
                trial.frames[f.sample] as f64 / s.meta.source_rate_hz,
                d
            );
        }
    })?;
    let p = Prediction::from_outputs(&s, &trial, replay.outputs(s.meta.model.num_classes))?;
    let lat = &replay.latency_ms;
    say_part!(
        "done: {} samples, {} segments",
        p.outputs.t,
        p.segments.len()
    );
    if let Some(m) = &p.metrics {
        say_part!(
            "; accuracy {:.2}%  edit {:.2}  F1@50 {:.2}",
            m.accuracy,
            m.edit,
            m.f1_50
        );
    }
    say!(
        "\n  decision delay {delay} samples; latency per sample p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        quantile(lat, 0.5),
        quantile(lat, 0.99),
        quantile(lat, 1.0)
    );
    if let Some(dir) = &out {
        for f in p.write(&s, dir, &desc)? {
            say!("  wrote {}", f.display());
        }
    }
    Ok(())
}

/// The wait between samples replayed at `speed` times real time, at most an hour.
fn sample_period(rate_hz: f64, speed: f64) -> Result<std::time::Duration> {
    let secs = 1.0 / (rate_hz * speed);
    match std::time::Duration::try_from_secs_f64(secs) {
        Ok(p) if secs <= 3600.0 => Ok(p),
        _ => Err(Error::usage(format!(
            "--speed {speed:.3e} replays a sample every {secs:.3e} s ({rate_hz} Hz samples); give \
             a speed of at least {:.3e}, or --fast",
            1.0 / (3600.0 * rate_hz)
        ))),
    }
}

/// The input rates `--input-rate` takes: a logger of a few lines a second to one of 10 kHz.
const MIN_INPUT_RATE_HZ: f64 = 0.1;
const MAX_INPUT_RATE_HZ: f64 = 10_000.0;

/// Take the delay filter for `--delay`, saying so where the model has none to spend it on.
fn budget(s: &mut Session, delay: Option<f64>) -> Result<()> {
    if let Some(d) = delay {
        s.set_delay(d)?;
        if s.delay().is_none() {
            note!(
                "{}: no delay filter to spend --delay {d} on: its labels come as the model gives them, within the budget",
                s.weights_path
            );
        }
    }
    Ok(())
}

/// Standard input, and the weights to stream it with, loaded: `weights`, or where none were
/// given the shipped live model whose line holds as many numbers as the first line does (the
/// lines read to find it are read again by the stream).
fn live_input(weights: Option<&Path>) -> Result<(Weights, Box<dyn BufRead>)> {
    let mut stdin = std::io::stdin().lock();
    if let Some(w) = weights {
        return Ok((load_weights(w, "--weights")?, Box::new(stdin)));
    }
    let (mut seen, mut line, mut n) = (String::new(), String::new(), 0);
    let count = loop {
        n += 1;
        if !mrgnet::io::live::read_line(&mut stdin, "stdin", n, &mut line)? {
            break None;
        }
        seen.push_str(&line);
        seen.push('\n');
        if !line.trim().is_empty() {
            break Some(line.split_whitespace().count());
        }
    };
    let replayed = Box::new(std::io::Cursor::new(seen.into_bytes()).chain(stdin));
    let defaults = [DEFAULT_KIN_STREAM_WEIGHTS, DEFAULT_STREAM_WEIGHTS];
    let Some(count) = count else {
        // No frames: the stream says so, whichever model it is.
        return Ok((
            load_weights(Path::new(DEFAULT_KIN_STREAM_WEIGHTS), "--weights")?,
            replayed,
        ));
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
        let want = mrgnet::io::live::columns(&w.meta);
        if want == count {
            note!("{count} numbers per line: streaming with {d}");
            return Ok((w, replayed));
        }
        takes.push(format!("{want} ({d})"));
    }
    Err(Error::file(
        format!("stdin:{n}"),
        format!(
            "{count} numbers; the shipped live models take {}; pass --weights for another model",
            takes.join(" or ")
        ),
    ))
}

/// Live frames from `input` (lines at `input_rate` Hz, the model's source rate by default),
/// one JSON line per final label on standard output.
fn stream_stdin(s: &Session, input_rate: Option<f64>, mut input: impl BufRead) -> Result<()> {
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
    let mut st = s.stream()?;
    let stride = meta.sample_stride();
    let stdout = std::io::stdout();
    let mut w = stdout.lock();
    note!(
        "reading frames from standard input: {} numbers per line at {rate} Hz, one sample every \
         {:.3} lines (the model samples at {} Hz)",
        mrgnet::io::live::columns(meta),
        rate / meta.sample_rate_hz,
        meta.sample_rate_hz
    );
    let filter = s.delay().map_or(0, |f| f.lookahead);
    if st.decision_delay() > filter {
        let group = st.decision_delay() - filter + 1;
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
        note!(
            "delay {} s: each label final {} samples after its own (mean of {} before to {} after, \
             margin {}), the last ones' at the end of input",
            f.seconds,
            f.lookahead,
            f.window,
            f.lookahead,
            f.margin
        );
    }
    // Line i (of those with numbers) is at i / rate; sample j, at j * stride / source rate,
    // takes the line nearest it, the later of two as near. At the source rate that is every
    // stride-th line.
    let per_line = rate / meta.source_rate_hz * stride as f64;
    let nearest_line = |j: usize| (j as f64 * per_line + 0.5).floor() as usize;
    let (mut frame, mut lines, mut next) = (0usize, 0usize, 0usize);
    let mut line = String::new();
    // A bad line ends the input: the labels a delayed model still holds are given as at the
    // end of input, then the error. A reader that closed standard output ends the stream.
    let mut failed = None;
    loop {
        match mrgnet::io::live::read_line(&mut input, "stdin", lines + 1, &mut line) {
            Ok(true) => lines += 1,
            Ok(false) => break,
            Err(e) => {
                failed = Some(e);
                break;
            }
        }
        if line.trim().is_empty() {
            continue;
        }
        let f = match mrgnet::io::live::parse_line("stdin", lines, &line, meta) {
            Ok(f) => f,
            Err(e) => {
                failed = Some(e);
                break;
            }
        };
        let this = frame;
        frame += 1;
        while nearest_line(next) == this {
            next += 1;
            let sample = mrgnet::model::stream::Sample {
                video: f.features.as_deref(),
                left: f.arms.as_ref().map(|a| &a.0[..]),
                right: f.arms.as_ref().map(|a| &a.1[..]),
            };
            for fin in st.push(s, &sample)? {
                if !write_final(&mut w, meta, stride, &fin, st.samples() - 1)? {
                    note!("standard output closed: the stream ends after {frame} frames");
                    return Ok(());
                }
            }
        }
    }
    // A logger that died before its first frame must not look like a finished stream.
    if frame == 0 {
        if let Some(e) = failed {
            return Err(e);
        }
        let read = match lines {
            0 => "no lines".to_string(),
            n => format!("{n} lines, all blank"),
        };
        return Err(Error::file(
            "stdin",
            format!("no frames before the end of input ({read})"),
        ));
    }
    // A delayed model's last, partial group.
    let last = st.samples().saturating_sub(1);
    for fin in st.finish(s)? {
        if !write_final(&mut w, meta, stride, &fin, last)? {
            return Ok(());
        }
    }
    if let Some(e) = failed {
        return Err(e);
    }
    note!("end of input: {} frames, {} samples", frame, st.samples());
    Ok(())
}

/// One final label as a JSON line, flushed at once: a live reader sees it as it is made.
/// `newest` is the last sample pushed when it became final; `delay` says how many samples
/// later than its own that was. `false` where the reader has closed standard output.
fn write_final(
    w: &mut impl Write,
    meta: &mrgnet::config::WeightsMeta,
    stride: usize,
    fin: &mrgnet::model::stream::Final,
    newest: usize,
) -> Result<bool> {
    let v = serde_json::json!({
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
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(false),
        Err(e) => Err(Error::io("stdout", "write", &e)),
    }
}
