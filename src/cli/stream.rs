//! `mrgnet stream`: a causal model one sample at a time, over a replayed trial or live lines.

use mrgnet::io::jigsaws::{gesture_names, Dataset};
use mrgnet::io::outputs::Read;
use mrgnet::model::Session;
use mrgnet::report::{quantile, Prediction};
use mrgnet::{ContextOptions, Error, Result};

use crate::args::{StreamArgs, DEFAULT_STREAM_WEIGHTS};
use crate::common::{prediction_dir, session, session_of};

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
    if a.stdin || !a.inputs.is_empty() {
        let mut inputs = crate::live::open_inputs(a.stdin, &a.inputs);
        let weights = crate::live::pick_weights(a.weights.as_deref(), &mut inputs[0])?;
        let mut s = session_of(opts, &weights)?;
        budget(&mut s, a.delay)?;
        return crate::live::stream_live(&s, a.input_rate, inputs);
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
