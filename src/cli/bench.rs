//! `mrgnet bench`: kernels, one stage of the model (for tools/bench.py), and a stream.

use std::time::Instant;

use mrgnet::bench::StageRun;
use mrgnet::gpu::KernelTime;
use mrgnet::io::jigsaws::Dataset;
use mrgnet::model::{Inputs, Video};
use mrgnet::report::{predict, quantile};
use mrgnet::{Context, ContextOptions, Error, Result};

use crate::args::{BenchStreamArgs, StageArgs};
use crate::common::session;

pub fn bench_kernels(opts: &ContextOptions, runs: usize, json: bool) -> Result<()> {
    // One device per kernel family on the same adapter, unless one is forced.
    let families: Vec<&str> = match &opts.kernels {
        Some(f) => vec![f.as_str()],
        None => vec!["gpu", "cpu"],
    };
    let ctxs = families
        .iter()
        .map(|f| {
            Context::new(&ContextOptions {
                kernels: Some(f.to_string()),
                ..opts.clone()
            })
        })
        .collect::<Result<Vec<_>>>()?;
    note!("{}", ctxs[0].describe());
    let refs: Vec<&Context> = ctxs.iter().collect();
    let rows = mrgnet::bench::bench_kernels(&refs, runs, |f| note!("  timing {f} ..."))?;
    if json {
        for r in &rows {
            let v = serde_json::json!({
                "family": r.family, "kernel": r.kernel, "shape": r.shape,
                "median_ms": r.median_ms, "min_ms": r.min_ms, "max_ms": r.max_ms,
                "mflop": r.flops as f64 / 1e6, "gflops": r.gflops(),
            });
            say!("{v}");
        }
        return Ok(());
    }
    say!(
        "adapter: {} ({:?})",
        ctxs[0].adapter.info.name,
        ctxs[0].adapter.info.backend
    );
    say!(
        "{:<6} {:<16} {:<30} {:>10} {:>10} {:>18} {:>9}",
        "family",
        "kernel",
        "shape",
        "MFLOP",
        "median ms",
        "min..max ms",
        "GFLOP/s"
    );
    for r in &rows {
        let spread = format!("{:.2}..{:.2}", r.min_ms, r.max_ms);
        say!(
            "{:<6} {:<16} {:<30} {:>10.1} {:>10.2} {:>18} {:>9.3}",
            r.family,
            r.kernel,
            r.shape,
            r.flops as f64 / 1e6,
            r.median_ms,
            spread,
            r.gflops()
        );
    }
    Ok(())
}

pub fn bench_stage(opts: &ContextOptions, a: &StageArgs) -> Result<()> {
    let (s, batch, t, trial) = (
        session(opts, &a.model.weights, "--weights")?,
        a.batch as usize,
        a.t as usize,
        &a.trial,
    );
    let cfg = &s.meta.model;
    // The random inputs are made on the host first: held to the input cap, like a file's.
    let within_cap = |samples: usize, floats_each: usize| -> Result<()> {
        let bytes = (samples as u64).saturating_mul(4 * floats_each as u64);
        match mrgnet::io::read::over_cap(&format!("--stage {}'s random inputs", a.stage), bytes) {
            Some(m) => Err(Error::usage(format!(
                "{m}, or take a smaller --batch or --t"
            ))),
            None => Ok(()),
        }
    };
    let mut rng = mrgnet::rng::Rng::new(3);
    let profile = a.profile;
    let timed = |f: &mut dyn FnMut() -> Result<()>| -> Result<(StageRun, Vec<KernelTime>)> {
        let run = mrgnet::bench::time_stage(s.ctx(), a.runs, &mut *f)?;
        if !profile {
            return Ok((run, Vec::new()));
        }
        s.ctx().profiled(f).map(|((), kernels)| (run, kernels))
    };
    let (run, kernels) = match a.stage.as_str() {
        "resnet" => {
            within_cap(batch, 3 * cfg.image_size * cfg.image_size)?;
            let frames = rng.vec(batch * 3 * cfg.image_size * cfg.image_size);
            timed(&mut || s.frame_features(&frames, batch).map(|_| ()))?
        }
        "temporal" => {
            within_cap(t, cfg.feature_dim + 2 * cfg.arm_dim)?;
            let mut random = |t: usize| Inputs {
                t,
                video: Some(Video::Features(rng.vec(t * cfg.feature_dim))),
                left: Some(rng.vec(t * cfg.arm_dim)),
                right: Some(rng.vec(t * cfg.arm_dim)),
                speeds: Vec::new(),
            };
            // A model with speeds runs each at as many samples as a trial of t would give it.
            let runs = s
                .meta
                .other_speeds()
                .into_iter()
                .map(|speed| {
                    let n = ((t as f64 / speed).ceil() as usize).max(1);
                    within_cap(n, cfg.feature_dim + 2 * cfg.arm_dim)?;
                    Ok(mrgnet::model::SpeedRun {
                        speed,
                        nearest: (0..t).map(|i| i * n / t).collect(),
                        inputs: random(n),
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            let x = Inputs {
                speeds: runs,
                ..random(t)
            };
            timed(&mut || s.run(&x).map(|_| ()))?
        }
        "trial" => {
            let ds = Dataset::open(&a.data.data, &a.data.task)?;
            let k = ds.features_split(&s.meta, trial, None)?;
            timed(&mut || predict(&s, &ds.load_trial(trial, k, &s.meta)?).map(|_| ()))?
        }
        other => {
            return Err(Error::usage(format!(
                "unknown stage '{other}': resnet, temporal or trial"
            )))
        }
    };
    let c = run.counters;
    if profile {
        profile_table(&kernels);
    }
    let v = serde_json::json!({
        "stage": a.stage, "batch": batch, "t": t, "trial": trial,
        "adapter": s.ctx().adapter.label(),
        "times_ms": run.times_ms,
        "counters": {
            "dispatches": c.dispatches, "submits": c.submits, "read_backs": c.read_backs,
            "bytes_uploaded": c.bytes_uploaded, "bytes_read_back": c.bytes_read_back,
            "flops_necessary": c.flops, "flops_executed": c.flops_executed, "peak_gpu_bytes": c.peak_bytes,
        },
    });
    let mut v = v;
    if profile {
        v["profile"] = profile_json(&kernels).into();
    }
    say!("{v}");
    Ok(())
}

fn profile_json(kernels: &[KernelTime]) -> Vec<serde_json::Value> {
    kernels
        .iter()
        .map(|k| serde_json::json!({"kernel": k.kernel, "dispatches": k.dispatches, "ms": k.ms, "gflops": k.gflops()}))
        .collect()
}

/// `bench stream --profile`: one more replay at the model's first delay, every dispatch
/// submitted and timed alone; its table goes to stderr.
fn profile_replay(
    s: &mut mrgnet::model::Session,
    trial: &mrgnet::io::jigsaws::Trial,
) -> Result<Vec<KernelTime>> {
    if let Some(first) = s.meta.delays.first().map(|f| f.seconds) {
        s.set_delay(first)?;
    }
    let (_, kernels) = s
        .ctx()
        .profiled(|| mrgnet::report::replay(s, trial, None, |_, _, _| ()))?;
    profile_table(&kernels);
    Ok(kernels)
}

/// The profiled run's kernels, slowest first, with their share of its dispatch time.
fn profile_table(kernels: &[KernelTime]) {
    let total: f64 = kernels.iter().map(|k| k.ms).sum();
    note!("profiled run: {total:.1} ms in dispatches, each submitted alone");
    note!(
        "{:<28} {:>10} {:>10} {:>7} {:>9}",
        "kernel",
        "dispatches",
        "ms",
        "share",
        "GFLOP/s"
    );
    for k in kernels {
        note!(
            "{:<28} {:>10} {:>10.2} {:>6.1}% {:>9.3}",
            k.kernel,
            k.dispatches,
            k.ms,
            100.0 * k.ms / total.max(1e-9),
            k.gflops()
        );
    }
}

pub fn bench_stream(opts: &ContextOptions, a: &BenchStreamArgs) -> Result<()> {
    let mut s = session(opts, &a.weights, "--weights")?;
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let k = ds.features_split(&s.meta, &a.trial, None)?;
    let trial = ds.load_trial(&a.trial, k, &s.meta)?;
    if let Some(list) = &a.streams {
        return bench_many(&s, &trial, a, &crate::bench_streams::parse_counts(list)?);
    }
    // The session's first stream lays out its weights for stepping, once: made here, so that
    // no replay's counters or first push hold that work.
    s.stream()?;
    // One replay per delay filter the model offers (or the one without), in order.
    let delays: Vec<Option<f64>> = match s.meta.delays.is_empty() {
        true => vec![None],
        false => s.meta.delays.iter().map(|f| Some(f.seconds)).collect(),
    };
    let mut rows = Vec::new();
    for d in delays {
        if let Some(d) = d {
            s.set_delay(d)?;
        }
        rows.push(replay_row(&s, &trial)?);
    }
    let kernels = match a.profile {
        true => profile_replay(&mut s, &trial)?,
        false => Vec::new(),
    };
    let first = rows[0].clone();
    if a.json {
        let mut v = first;
        if a.profile {
            v["profile"] = profile_json(&kernels).into();
        }
        v["trial"] = a.trial.clone().into();
        v["adapter"] = s.ctx().adapter.label().into();
        v["lp_num_threads"] = crate::common::software_threads();
        v["weights"] = s.weights_path.clone().into();
        v["by_delay"] = rows.into();
        say!("{v}");
        return Ok(());
    }
    let n = first["samples"].as_u64().unwrap_or(0);
    say!(
        "stream over {} ({n} samples) on {}",
        a.trial,
        s.ctx().adapter.label()
    );
    let ms = |r: &serde_json::Value, k: &str, q: &str| r[k][q].as_f64().unwrap_or(f64::NAN);
    for r in &rows {
        say!(
            "  delay {:.2} s: push p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; label's age at release p99 {:.0} ms",
            r["delay_s"].as_f64().unwrap_or(0.0),
            ms(r, "latency_ms", "p50"),
            ms(r, "latency_ms", "p99"),
            ms(r, "latency_ms", "max"),
            ms(r, "age_ms", "p99"),
        );
    }
    let per = &first["per_sample"];
    say!(
        "  {:.0} samples/s ({:.1}x the model's rate, what a live trial needs); per sample {:.1} dispatches, {:.0} KFLOP, {} bytes read back",
        first["samples_per_s"].as_f64().unwrap_or(0.0),
        first["samples_per_s"].as_f64().unwrap_or(0.0) / s.meta.sample_rate_hz,
        per["dispatches"].as_f64().unwrap_or(0.0),
        per["flops"].as_f64().unwrap_or(0.0) / 1e3,
        per["bytes_read_back"].as_f64().unwrap_or(0.0) as u64
    );
    Ok(())
}

/// `bench stream --streams`: a line (or JSON object) per stream count and way.
fn bench_many(
    s: &mrgnet::model::Session,
    trial: &mrgnet::io::jigsaws::Trial,
    a: &BenchStreamArgs,
    counts: &[usize],
) -> Result<()> {
    note!(
        "{} streams over {} ({} samples each) on {}",
        counts
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        a.trial,
        trial.inputs.t,
        s.ctx().adapter.label()
    );
    let rows = crate::bench_streams::bench(s, trial, counts, a.rounds as usize)?;
    if !a.json {
        say!(
            "{:>7} {:>9} {:>11} {:>9} {:>8} {:>8} {:>10} {:>10}",
            "streams",
            "way",
            "dispatches",
            "submits",
            "p50 ms",
            "p99 ms",
            "samples/s",
            "Hz each"
        );
    }
    for mut r in rows {
        if a.json {
            r["trial"] = a.trial.clone().into();
            r["adapter"] = s.ctx().adapter.label().into();
            r["lp_num_threads"] = crate::common::software_threads();
            r["weights"] = s.weights_path.clone().into();
            r["model_hz"] = s.meta.sample_rate_hz.into();
            say!("{r}");
            continue;
        }
        let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        say!(
            "{:>7} {:>9} {:>11.1} {:>9.1} {:>8.2} {:>8.2} {:>10.0} {:>10.1}",
            r["streams"].as_u64().unwrap_or(0),
            if r["batched"] == true {
                "batched"
            } else {
                "separate"
            },
            f("dispatches_per_tick"),
            f("submits_per_tick"),
            f("p50_ms"),
            f("p99_ms"),
            f("samples_per_s"),
            f("per_stream_hz")
        );
    }
    Ok(())
}

/// One replay of `trial` with the session's delay filter: the push times, each label's age
/// when released (its delay, plus the push that released it) and the work per sample.
fn replay_row(
    s: &mrgnet::model::Session,
    trial: &mrgnet::io::jigsaws::Trial,
) -> Result<serde_json::Value> {
    let before = s.ctx().counters.snapshot();
    let start = Instant::now();
    let rate = s.meta.sample_rate_hz;
    let mut age = Vec::new();
    let r = mrgnet::report::replay(s, trial, None, |_, d, ms| {
        age.push(d as f64 * 1e3 / rate + ms)
    })?;
    let secs = start.elapsed().as_secs_f64();
    let c = s.ctx().counters.snapshot().since(&before);
    let n = r.latency_ms.len();
    let lat = &r.latency_ms;
    Ok(serde_json::json!({
        "samples": n,
        "delay_s": s.delay().map_or(0.0, |f| f.seconds),
        "lookahead": s.delay().map_or(0, |f| f.lookahead),
        "latency_ms": {"p50": quantile(lat, 0.5), "p99": quantile(lat, 0.99), "max": quantile(lat, 1.0)},
        "age_ms": {"p50": quantile(&age, 0.5), "p99": quantile(&age, 0.99), "max": quantile(&age, 1.0)},
        "samples_per_s": n as f64 / secs,
        "per_sample": {
            "dispatches": c.dispatches as f64 / n as f64, "submits": c.submits as f64 / n as f64,
            "bytes_read_back": c.bytes_read_back as f64 / n as f64, "flops": c.flops as f64 / n as f64,
        },
    }))
}
