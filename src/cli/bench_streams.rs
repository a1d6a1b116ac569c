//! `mrgnet bench stream --streams 1,4,16`: many live streams over one session, batched (one
//! tick a step's dispatch for all) against separate (each stream its own push), in
//! alternating rounds on the same trial.

use std::time::Instant;

use mrgnet::io::jigsaws::Trial;
use mrgnet::model::stream::Sample;
use mrgnet::model::Session;
use mrgnet::report::quantile;
use mrgnet::{Error, Result};

/// One replay of the trial by `n` streams that join together: each tick's time, and the
/// counters over all of it.
struct Run {
    tick_ms: Vec<f64>,
    secs: f64,
    dispatches: u64,
    submits: u64,
}

/// The most streams a run may ask for: each holds a copy of the model's state.
pub const MAX_STREAMS: usize = 256;

/// `--streams`: counts from 1 to [`MAX_STREAMS`].
pub fn parse_counts(list: &str) -> Result<Vec<usize>> {
    let counts: Vec<usize> = list
        .split(',')
        .map(|c| c.trim().parse().ok().filter(|n| (1..=MAX_STREAMS).contains(n)))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            Error::usage(format!(
                "--streams takes counts from 1 to {MAX_STREAMS}, comma-separated (1,4,16), got '{list}'"
            ))
        })?;
    Ok(counts)
}

/// Every stream replays `trial` from its start, at once; `batched` in one [`Session::streams`]
/// batch, else each in a [`Session::stream`] of its own, pushed one after the other.
fn replay(s: &Session, trial: &Trial, n: usize, batched: bool) -> Result<Run> {
    let x = &trial.inputs;
    let (mut batch, mut alone) = match batched {
        true => (Some(s.streams(n)?), Vec::new()),
        false => (
            None,
            (0..n).map(|_| s.stream()).collect::<Result<Vec<_>>>()?,
        ),
    };
    let before = s.ctx().counters.snapshot();
    let start = Instant::now();
    let mut tick_ms = Vec::with_capacity(x.t);
    for t in 0..x.t {
        let sample = Sample::of(x, t);
        let tick = Instant::now();
        match &mut batch {
            Some(b) => {
                let all: Vec<(usize, Sample)> = (0..n).map(|i| (i, sample)).collect();
                for (_, finals) in b.push(s, &all)? {
                    finals?;
                }
            }
            None => {
                for st in &mut alone {
                    st.push(s, &sample)?;
                }
            }
        }
        tick_ms.push(tick.elapsed().as_secs_f64() * 1e3);
    }
    let secs = start.elapsed().as_secs_f64();
    let c = s.ctx().counters.snapshot().since(&before);
    Ok(Run {
        tick_ms,
        secs,
        dispatches: c.dispatches,
        submits: c.submits,
    })
}

/// One JSON object per stream count and way (batched, separate): `rounds` rounds, the two
/// ways alternating which goes first, every count in each; quantiles over every tick of every
/// round, samples per second the median round's.
pub fn bench(
    s: &Session,
    trial: &Trial,
    counts: &[usize],
    rounds: usize,
) -> Result<Vec<serde_json::Value>> {
    let mut runs: Vec<Vec<Run>> = (0..2 * counts.len()).map(|_| Vec::new()).collect();
    for round in 0..rounds {
        for (i, &n) in counts.iter().enumerate() {
            let order = match round % 2 {
                0 => [true, false],
                _ => [false, true],
            };
            for batched in order {
                note!(
                    "  round {}/{rounds}: {n} {} streams",
                    round + 1,
                    if batched { "batched" } else { "separate" }
                );
                runs[2 * i + usize::from(!batched)].push(replay(s, trial, n, batched)?);
            }
        }
    }
    let ticks = trial.inputs.t;
    let mut rows = Vec::new();
    for (i, &n) in counts.iter().enumerate() {
        for batched in [true, false] {
            let rs = &runs[2 * i + usize::from(!batched)];
            let all: Vec<f64> = rs.iter().flat_map(|r| r.tick_ms.clone()).collect();
            let rates: Vec<f64> = rs.iter().map(|r| (n * ticks) as f64 / r.secs).collect();
            let per_tick = |f: fn(&Run) -> u64| {
                rs.iter().map(f).sum::<u64>() as f64 / (rs.len() * ticks) as f64
            };
            let samples_per_s = quantile(&rates, 0.5);
            rows.push(serde_json::json!({
                "streams": n,
                "batched": batched,
                "ticks": ticks,
                "rounds": rs.len(),
                "dispatches_per_tick": per_tick(|r| r.dispatches),
                "submits_per_tick": per_tick(|r| r.submits),
                "p50_ms": quantile(&all, 0.5),
                "p99_ms": quantile(&all, 0.99),
                "max_ms": quantile(&all, 1.0),
                "samples_per_s": samples_per_s,
                "per_stream_hz": samples_per_s / n as f64,
            }));
        }
    }
    Ok(rows)
}
