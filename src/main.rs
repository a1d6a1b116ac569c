//! The `mrgnet` command line: parsing arguments, calling the library, printing what it returns.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use mrgnet::gpu::context::list_adapters;
use mrgnet::io::jigsaws::{gesture_names, Dataset, OwnFiles, Trial, DEFAULT_TASK};
use mrgnet::io::outputs::OutputDir;
use mrgnet::metrics::TrialMetrics;
use mrgnet::model::{InputMode, Inputs, Session, Video, Weights};
use mrgnet::report::{comparison_png, evaluate, predict, quantile, Compared, Prediction};
use mrgnet::{Context, ContextOptions, Error, Result};

const DEFAULT_WEIGHTS: &str = "weights/mrgnet_suturing_features.safetensors";
/// The zero-delay causal model `stream` runs by default.
const DEFAULT_STREAM_WEIGHTS: &str = "weights/mrgnet_suturing_causal_features.safetensors";
const DEFAULT_DATA: &str = "../shared/jigsaws";
const DEFAULT_TRIAL: &str = "Suturing_B001";

#[derive(Parser)]
#[command(
    name = "mrgnet",
    version,
    about = "MRG-Net surgical gesture recognition (JIGSAWS) on WebGPU compute shaders",
    long_about = "MRG-Net surgical gesture recognition on WebGPU compute shaders.\n\n\
        Start with `mrgnet demo`: it runs the shipped model on a real JIGSAWS Suturing trial and\n\
        writes a gesture ribbon. `mrgnet info` shows the GPU adapters; `predict` runs one trial,\n\
        `eval` many (e.g. a leave-one-user-out fold)."
)]
struct Cli {
    /// Use the adapter whose name contains NAME (case-insensitive); `mrgnet info` lists them.
    #[arg(long, global = true, env = "MRGNET_ADAPTER", value_name = "NAME")]
    adapter: Option<String>,
    /// Restrict to one backend: vulkan, gl, metal or dx12.
    #[arg(long, global = true, env = "MRGNET_BACKEND", value_name = "BACKEND")]
    backend: Option<String>,
    /// Refuse any input file (or decompressed text) larger than this many MiB.
    #[arg(long, global = true, env = mrgnet::io::read::MAX_INPUT_ENV, value_name = "MIB",
          default_value_t = mrgnet::io::read::DEFAULT_MAX_INPUT_MIB,
          value_parser = clap::value_parser!(u64).range(1..))]
    max_input_mib: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Args)]
struct ModelArgs {
    /// Weights file written by the training tool (`python -m tools train --all-trials OUT`, or a
    /// LOUO fold's `runs/<row>_seed<s>_split<k>.safetensors`).
    #[arg(long, default_value = DEFAULT_WEIGHTS)]
    weights: PathBuf,
}

#[derive(Args)]
struct DataArgs {
    /// JIGSAWS root folder (holding Suturing/), in the official release's layout.
    #[arg(long, default_value = DEFAULT_DATA)]
    data: PathBuf,
    /// Task folder under the root.
    #[arg(long, default_value = DEFAULT_TASK)]
    task: String,
}

#[derive(Subcommand)]
enum Command {
    /// List every adapter (backend, type, driver, limits) and say which one mrgnet uses.
    Info,
    /// Run the shipped model on a real trial: prints the segments and metrics, writes the ribbon.
    Demo(DemoArgs),
    /// Recognise the gestures of one trial: CSV, JSON, transcription and ribbon PNG.
    ///
    /// Either a trial of a JIGSAWS folder (--trial, with --data), or your own files
    /// (--kinematics and --features or --frames, optionally --transcription).
    Predict(PredictArgs),
    /// Evaluate many trials: per-trial metrics and mean ± std.
    ///
    /// A trial that cannot be scored (no kinematics, no transcription, a bad file) is skipped
    /// and named with its reason, and the run goes on; --fail-fast stops at the first. The
    /// trials finished are printed (and written with --csv) either way.
    Eval(EvalArgs),
    /// Draw several models' predictions of one trial in one ribbon, under the ground truth.
    ///
    /// Each --model is NAME=WEIGHTS, or WEIGHTS alone (named by its file stem); each model
    /// reads the features it would in `predict`. Prints every model's metrics.
    Compare(CompareArgs),
    /// Recognise gestures online, one sample at a time, with a causal model.
    ///
    /// A zero-delay model (the default) makes each sample's label final as it arrives; one
    /// trained causal without zero delay makes labels final a group of 2^levels at a time (8
    /// with the ED-TCN's 3 levels), each group's at its last sample, and the last group's when
    /// the input ends.
    ///
    /// --trial replays a trial of the data folder at real time (the model's sample rate, 10 Hz
    /// for the shipped models; --speed 4 is four times as fast, --fast as fast as the adapter
    /// goes) and prints each gesture change as it is recognised, with its sample, time and
    /// delay; --out writes the same files as predict. --stdin reads live frames from standard input: one 30 Hz kinematics row per
    /// line (76 numbers, as in the JIGSAWS files), followed for video models by that frame's
    /// feature vector (features-mode models only); every k-th frame is a sample (k = 3 for a 10 Hz
    /// model, 9 for one at 3.3 Hz), and each final
    /// label is written to standard output as one JSON line (sample, frame, time_s, gesture,
    /// label, probs, and delay: how many samples after its own it became final). A malformed line (wrong count of
    /// numbers, NaN or infinity, a value beyond f32, over 1 MiB) STOPS the stream with an error
    /// naming the line (exit code 1); every label recognised before it has already been written.
    /// Blank lines are skipped (a logger's keep-alives), and an input with no frame at all is an
    /// error.
    Stream(StreamArgs),
    /// Benchmarks on the chosen adapter.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Args)]
struct DemoArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    data: DataArgs,
    #[arg(long, default_value = DEFAULT_TRIAL)]
    trial: String,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
}

#[derive(Args)]
struct PredictArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    data: DataArgs,
    /// A trial of the data folder, e.g. Suturing_B001.
    #[arg(long)]
    trial: Option<String>,
    /// Features of which LOUO fold (default: the weights' own, else the fold testing the trial).
    #[arg(long)]
    split: Option<usize>,
    /// A JIGSAWS kinematics file (76 columns, .txt or .txt.gz).
    #[arg(long)]
    kinematics: Option<PathBuf>,
    /// Video features: a split_<k>.safetensors (with --trial), a [T, D] safetensors or .npy.
    /// Frame numbers a file carries (`<trial>.frames`) must step evenly by the model's sample
    /// stride or a divisor of it (the model then takes every k-th row); rows without them are
    /// taken to be at the model's feature rate (10 Hz for the shipped models).
    #[arg(long)]
    features: Option<PathBuf>,
    /// A folder of video frames (png/jpg, one per 30 Hz frame) for a frames-mode model, in the
    /// order of their names with numbers compared as numbers (frame_2 before frame_10).
    #[arg(long)]
    frames: Option<PathBuf>,
    /// Ground truth (`start end G#`), for metrics and the ribbon's top band.
    #[arg(long)]
    transcription: Option<PathBuf>,
    /// 30 Hz frame of the first row when the features carry no frame numbers, or of the first
    /// frame or kinematics row taken without features (default: the transcription's first
    /// frame, else 0). Rows before the transcription's first frame or past its last are dropped;
    /// rows placed by default that run well past its last are refused, as they most likely
    /// start earlier.
    #[arg(long)]
    start_frame: Option<usize>,
    /// Output folder (default out/<trial>).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct CompareArgs {
    #[command(flatten)]
    data: DataArgs,
    /// A trial of the data folder, e.g. Suturing_B001.
    #[arg(long, default_value = DEFAULT_TRIAL)]
    trial: String,
    /// A model to draw, top to bottom in the order given: NAME=WEIGHTS or WEIGHTS.
    #[arg(long = "model", required = true, value_name = "NAME=WEIGHTS")]
    models: Vec<String>,
    /// The picture (PNG).
    #[arg(long, default_value = "out/compare.png")]
    out: PathBuf,
}

#[derive(Args)]
struct EvalArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    data: DataArgs,
    /// The test trials of this LOUO fold, with the features of the fold the weights were
    /// trained with (their `features` entry; fold weights name their own), else this fold's.
    #[arg(long, conflicts_with = "all")]
    split: Option<usize>,
    /// Every trial, each with the features of the fold the weights were trained with, else of
    /// the fold that tests it.
    #[arg(long)]
    all: bool,
    /// Also write the table as CSV (skipped trials included, with their reason).
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Stop at the first trial that cannot be scored (default: skip it and go on).
    #[arg(long)]
    fail_fast: bool,
}

#[derive(Args)]
struct StreamArgs {
    /// Weights of a causal model (`python -m tools train --all-trials OUT --zero-delay`, or
    /// `--causal` for one whose labels come a group at a time).
    #[arg(long, default_value = DEFAULT_STREAM_WEIGHTS)]
    weights: PathBuf,
    #[command(flatten)]
    data: DataArgs,
    /// A trial of the data folder to replay.
    #[arg(long, required_unless_present = "stdin", conflicts_with = "stdin")]
    trial: Option<String>,
    /// Features of which LOUO fold (default: the weights' own, else the fold testing the trial).
    #[arg(long, conflicts_with = "stdin")]
    split: Option<usize>,
    /// Read live frames from standard input instead of replaying a trial.
    #[arg(long)]
    stdin: bool,
    /// Replay this many times faster than real time (live input comes at its own pace).
    #[arg(long, default_value_t = 1.0, conflicts_with_all = ["fast", "stdin"])]
    speed: f64,
    /// Replay as fast as the adapter goes.
    #[arg(long)]
    fast: bool,
    /// Also write predictions.csv, predictions.json, transcription.txt and ribbon.png here.
    #[arg(long, conflicts_with = "stdin")]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct BenchStreamArgs {
    /// Weights of a causal model (for a delayed one, p50 is the pushes that only step the
    /// encoders, p99 and max the pushes that end a group).
    #[arg(long, default_value = DEFAULT_STREAM_WEIGHTS)]
    weights: PathBuf,
    #[command(flatten)]
    data: DataArgs,
    #[arg(long, default_value = DEFAULT_TRIAL)]
    trial: String,
    /// Print the figures as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// GFLOP/s of each kernel family on one MRG-Net-sized shape (median of --runs).
    Kernels {
        #[arg(long, default_value_t = 5)]
        runs: usize,
    },
    /// Time one stage of the model and print JSON (tools/bench.py calls this, alternating the
    /// engine with PyTorch and ONNX Runtime).
    Stage(StageArgs),
    /// Per-sample latency of a stream over a real trial (p50, p99, max) and samples per second.
    Stream(BenchStreamArgs),
}

#[derive(Args)]
struct StageArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// resnet (frames-mode weights), temporal (T samples of random inputs) or trial (a real
    /// trial read from the data folder, end to end).
    #[arg(long)]
    stage: String,
    /// Frames per ResNet-18 batch (1 to 256).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    batch: u64,
    /// Samples for the temporal stage (1 to 100,000: 2.8 hours at 10 Hz).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    t: u64,
    #[command(flatten)]
    data: DataArgs,
    #[arg(long, default_value = DEFAULT_TRIAL)]
    trial: String,
    #[arg(long, default_value_t = 3)]
    runs: usize,
}

fn options(cli: &Cli) -> ContextOptions {
    let clean = |v: &Option<String>| v.clone().filter(|s| !s.trim().is_empty());
    ContextOptions {
        adapter: clean(&cli.adapter),
        backend: clean(&cli.backend),
        max_storage_binding: None,
    }
}

fn mib(v: u64) -> String {
    format!("{:.0} MiB", v as f64 / (1024.0 * 1024.0))
}

fn info(opts: &ContextOptions) -> Result<()> {
    let adapters = list_adapters(opts)?;
    if adapters.is_empty() {
        return Err(Error::NoAdapter {
            backends: opts.backend.clone().unwrap_or_else(|| "all".into()),
        });
    }
    for (i, a) in adapters.iter().enumerate() {
        let l = &a.limits;
        println!("[{i}] {}", a.info.name);
        println!(
            "    backend {:?}, type {:?}, driver {} {}",
            a.info.backend, a.info.device_type, a.info.driver, a.info.driver_info
        );
        println!(
            "    max storage binding {}, max buffer {}",
            mib(l.max_storage_buffer_binding_size),
            mib(l.max_buffer_size)
        );
        println!(
            "    workgroup: size {}x{}x{}, {} invocations, {} KiB shared, {} groups per dimension",
            l.max_compute_workgroup_size_x,
            l.max_compute_workgroup_size_y,
            l.max_compute_workgroup_size_z,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroup_storage_size / 1024,
            l.max_compute_workgroups_per_dimension
        );
        println!(
            "    storage buffers per stage {}",
            l.max_storage_buffers_per_shader_stage
        );
    }
    let ctx = Context::new(opts)?;
    println!("mrgnet would be {}", ctx.describe());
    Ok(())
}

fn bench_kernels(opts: &ContextOptions, runs: usize) -> Result<()> {
    let ctx = Context::new(opts)?;
    eprintln!("{}", ctx.describe());
    let rows = mrgnet::bench::bench_kernels(&ctx, runs, |f| eprintln!("  timing {f} ..."))?;
    println!(
        "adapter: {} ({:?})",
        ctx.adapter.info.name, ctx.adapter.info.backend
    );
    println!(
        "{:<16} {:<36} {:>10} {:>10} {:>18} {:>9}",
        "kernel", "shape", "MFLOP", "median ms", "min..max ms", "GFLOP/s"
    );
    for r in &rows {
        let spread = format!("{:.2}..{:.2}", r.min_ms, r.max_ms);
        println!(
            "{:<16} {:<36} {:>10.1} {:>10.2} {:>18} {:>9.3}",
            r.family,
            r.shape,
            r.flops as f64 / 1e6,
            r.median_ms,
            spread,
            r.gflops()
        );
    }
    Ok(())
}

fn bench_stage(opts: &ContextOptions, a: &StageArgs) -> Result<()> {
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
    let run = match a.stage.as_str() {
        "resnet" => {
            within_cap(batch, 3 * cfg.image_size * cfg.image_size)?;
            let frames = rng.vec(batch * 3 * cfg.image_size * cfg.image_size);
            mrgnet::bench::time_stage(s.ctx(), a.runs, || {
                s.frame_features(&frames, batch).map(|_| ())
            })?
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
            mrgnet::bench::time_stage(s.ctx(), a.runs, || s.run(&x).map(|_| ()))?
        }
        "trial" => {
            let ds = Dataset::open(&a.data.data, &a.data.task)?;
            let k = ds.features_split(&s.meta, trial, None)?;
            mrgnet::bench::time_stage(s.ctx(), a.runs, || {
                predict(&s, &ds.load_trial(trial, k, &s.meta)?).map(|_| ())
            })?
        }
        other => {
            return Err(Error::usage(format!(
                "unknown stage '{other}': resnet, temporal or trial"
            )))
        }
    };
    let c = run.counters;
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
    println!("{v}");
    Ok(())
}

/// A session of `weights`; `flag` is the option that names the file, for the hint when it is
/// missing.
fn session(opts: &ContextOptions, weights: &Path, flag: &str) -> Result<Session> {
    let w = Weights::load(weights).map_err(|e| match e {
        Error::Io {
            path,
            action,
            kind: std::io::ErrorKind::NotFound,
            message,
        } => Error::usage(if weights == Path::new(DEFAULT_STREAM_WEIGHTS) {
            // The usual hint would point to the offline default, which cannot stream.
            format!(
                "{path}: cannot {action}: {message}. Pass {flag} FILE with a causal model \
                 (a zero-delay causal model gives each label at once), or train this one with `python -m tools train --all-trials \
                 {DEFAULT_STREAM_WEIGHTS} --zero-delay`"
            )
        } else {
            format!(
                "{path}: cannot {action}: {message}. Pass {flag} FILE, or train weights with \
                 `python -m tools train --all-trials OUT` (the default model ships in \
                 {DEFAULT_WEIGHTS})"
            )
        }),
        other => other,
    })?;
    let ctx = Context::new(opts)?;
    eprintln!("{}", ctx.describe());
    Session::new(ctx, &w)
}

fn print_prediction(p: &Prediction, gestures_desc: &[(String, String)], rate: f64) {
    let rows = match p.outputs.t == p.samples {
        true => String::new(),
        false => format!(" (predictions at {} feature rows)", p.outputs.t),
    };
    println!(
        "{}: {} samples{rows}, {} segments recognised",
        p.trial,
        p.samples,
        p.segments.len()
    );
    println!("  {:>7} {:>7} {:>8}  gesture", "start", "end", "seconds");
    for s in &p.segments {
        let desc = gestures_desc
            .iter()
            .find(|(c, _)| *c == s.gesture)
            .map(|(_, d)| d.as_str())
            .unwrap_or("");
        println!(
            "  {:>7} {:>7} {:>8.1}  {} {}",
            s.start,
            s.end,
            (s.end + 1 - s.start) as f64 / rate,
            s.gesture,
            desc
        );
    }
    if let Some(m) = &p.metrics {
        println!("  {}", metrics_line(m));
    }
}

/// A trial's metrics as `predict` and `compare` print them.
fn metrics_line(m: &TrialMetrics) -> String {
    format!(
        "accuracy {:.2}%  edit {:.2}  F1@10 {:.2}  F1@25 {:.2}  F1@50 {:.2}",
        m.accuracy, m.edit, m.f1_10, m.f1_25, m.f1_50
    )
}

fn run_and_write(s: &Session, trial: &Trial, root: &Path, out: &OutputDir) -> Result<()> {
    let start = Instant::now();
    let p = predict(s, trial)?;
    let secs = start.elapsed().as_secs_f64();
    let desc = gesture_names(root);
    print_prediction(&p, &desc, s.meta.source_rate_hz);
    let files = p.write(s, out, &desc)?;
    println!("  inference {secs:.2} s on {}", s.ctx().adapter.label());
    for f in files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}

fn demo_cmd(opts: &ContextOptions, a: &DemoArgs) -> Result<()> {
    let out = OutputDir::prepare(&a.out)?;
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
        println!(
            "model: {} ({variant}{members}{speeds}{merged}, trained on {on})",
            s.weights_path
        );
    }
    run_and_write(&s, &t, &a.data.data, &out)
}

fn predict_cmd(opts: &ContextOptions, a: &PredictArgs) -> Result<()> {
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
    let out = OutputDir::prepare(&out)?;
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

fn compare_cmd(opts: &ContextOptions, a: &CompareArgs) -> Result<()> {
    // Checked before any model runs, so a bad path does not waste the inferences.
    let (dir, file) = mrgnet::io::outputs::prepare_file(&a.out)?;
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let desc = gesture_names(&a.data.data);
    let mut models = Vec::new();
    for spec in &a.models {
        let (name, path) = model_spec(spec);
        let s = session(opts, &path, "--model")?;
        let k = ds.features_split(&s.meta, &a.trial, None)?;
        let p = predict(&s, &ds.load_trial(&a.trial, k, &s.meta)?)?;
        match &p.metrics {
            Some(m) => println!("{name}: {} segments, {}", p.segments.len(), metrics_line(m)),
            None => println!("{name}: {} segments", p.segments.len()),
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
    println!("wrote {shown}");
    Ok(())
}

fn progress(done: usize, total: usize, what: &str) {
    let width = 30;
    let filled = done * width / total.max(1);
    eprint!(
        "\r[{}{}] {done}/{total} {what:<20}",
        "#".repeat(filled),
        " ".repeat(width - filled)
    );
    if done == total {
        eprintln!();
    }
    let _ = std::io::stderr().flush();
}

fn eval_cmd(opts: &ContextOptions, a: &EvalArgs) -> Result<()> {
    if let Some(p) = &a.csv {
        // Checked before any trial runs, so a bad path does not waste the evaluation.
        mrgnet::io::outputs::prepare_file(p)?;
    }
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let s = session(opts, &a.model.weights, "--weights")?;
    let jobs = ds.eval_jobs(&s.meta, a.split, a.all)?;
    let start = Instant::now();
    let (table, stopped) = evaluate(&s, &ds, jobs, a.fail_fast, progress);
    print!("{}", table.text());
    println!(
        "{} trials scored, {} skipped, in {:.1} s on {}",
        table.rows.len(),
        table.skipped.len(),
        start.elapsed().as_secs_f64(),
        s.ctx().adapter.label()
    );
    for (name, why) in &table.skipped {
        println!("skipped {name}: {why}");
    }
    if let Some(p) = &a.csv {
        mrgnet::io::outputs::write_file(p, &table.csv())?;
        println!("wrote {}", p.display());
    }
    if let Some(e) = stopped {
        return Err(e);
    }
    if table.rows.is_empty() {
        return Err(Error::usage("no trial could be scored"));
    }
    Ok(())
}

fn stream_cmd(opts: &ContextOptions, a: &StreamArgs) -> Result<()> {
    if !(a.speed.is_finite() && a.speed > 0.0) {
        return Err(Error::usage(format!(
            "--speed must be above 0, got {}",
            a.speed
        )));
    }
    let out = a.out.as_deref().map(OutputDir::prepare).transpose()?;
    let s = session(opts, &a.weights, "--weights")?;
    if a.stdin {
        return stream_stdin(&s);
    }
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
    println!(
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
    println!(
        "  {:>7} {:>8}  {:<36} {:>14}",
        "sample", "time", "gesture recognised", "delay"
    );
    let mut last = None;
    let mut delay = 0;
    let replay = mrgnet::report::replay(&s, &trial, period, |f, d, ms| {
        delay = delay.max(d);
        if last != Some(f.label) {
            last = Some(f.label);
            let g = &s.meta.gestures[f.label];
            let label = format!("{g} {}", name_of(g));
            println!(
                "  {:>7} {:>7.1}s  {label:<36.36} {:>3} + {ms:>5.1} ms",
                f.sample,
                trial.frames[f.sample] as f64 / s.meta.source_rate_hz,
                d
            );
        }
    })?;
    let p = Prediction::from_outputs(&s, &trial, replay.outputs(s.meta.model.num_classes))?;
    let lat = &replay.latency_ms;
    print!(
        "done: {} samples, {} segments",
        p.outputs.t,
        p.segments.len()
    );
    if let Some(m) = &p.metrics {
        print!(
            "; accuracy {:.2}%  edit {:.2}  F1@50 {:.2}",
            m.accuracy, m.edit, m.f1_50
        );
    }
    println!(
        "\n  decision delay {delay} samples; latency per sample p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        quantile(lat, 0.5),
        quantile(lat, 0.99),
        quantile(lat, 1.0)
    );
    if let Some(dir) = &out {
        for f in p.write(&s, dir, &desc)? {
            println!("  wrote {}", f.display());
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

/// Live frames from standard input, one JSON line per final label on standard output.
fn stream_stdin(s: &Session) -> Result<()> {
    let meta = &s.meta;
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
    eprintln!(
        "reading frames from standard input: {} numbers per line, one sample every {stride} lines",
        mrgnet::io::live::columns(meta)
    );
    if st.decision_delay() > 0 {
        eprintln!(
            "a causal model with decision delay up to {} samples: labels come {} at a time, the \
             last group's at the end of input",
            st.decision_delay(),
            st.decision_delay() + 1
        );
    }
    let (mut frame, mut lines) = (0usize, 0usize);
    let (mut input, mut line) = (std::io::stdin().lock(), String::new());
    while mrgnet::io::live::read_line(&mut input, "stdin", lines + 1, &mut line)? {
        lines += 1;
        if line.trim().is_empty() {
            continue;
        }
        let f = mrgnet::io::live::parse_line("stdin", lines, &line, meta)?;
        let this = frame;
        frame += 1;
        if this % stride != 0 {
            continue;
        }
        let sample = mrgnet::model::stream::Sample {
            video: f.features.as_deref(),
            left: f.arms.as_ref().map(|a| &a.0[..]),
            right: f.arms.as_ref().map(|a| &a.1[..]),
        };
        for fin in st.push(s, &sample)? {
            write_final(&mut w, meta, stride, &fin, st.samples() - 1)?;
        }
    }
    // A logger that died before its first frame must not look like a finished stream.
    if frame == 0 {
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
        write_final(&mut w, meta, stride, &fin, last)?;
    }
    eprintln!("end of input: {} frames, {} samples", frame, st.samples());
    Ok(())
}

/// One final label as a JSON line, flushed at once: a live reader sees it as it is made.
/// `newest` is the last sample pushed when it became final; `delay` says how many samples
/// later than its own that was.
fn write_final(
    w: &mut impl Write,
    meta: &mrgnet::config::WeightsMeta,
    stride: usize,
    fin: &mrgnet::model::stream::Final,
    newest: usize,
) -> Result<()> {
    let v = serde_json::json!({
        "sample": fin.sample,
        "delay": newest - fin.sample,
        "frame": fin.sample * stride,
        "time_s": (fin.sample * stride) as f64 / meta.source_rate_hz,
        "gesture": meta.gestures[fin.label],
        "label": fin.label,
        "probs": fin.probs,
    });
    writeln!(w, "{v}")
        .and_then(|_| w.flush())
        .map_err(|e| Error::io("stdout", "write", &e))
}

fn bench_stream(opts: &ContextOptions, a: &BenchStreamArgs) -> Result<()> {
    let s = session(opts, &a.weights, "--weights")?;
    let ds = Dataset::open(&a.data.data, &a.data.task)?;
    let k = ds.features_split(&s.meta, &a.trial, None)?;
    let trial = ds.load_trial(&a.trial, k, &s.meta)?;
    let before = s.ctx().counters.snapshot();
    let start = Instant::now();
    let r = mrgnet::report::replay(&s, &trial, None, |_, _, _| {})?;
    let secs = start.elapsed().as_secs_f64();
    let c = s.ctx().counters.snapshot().since(&before);
    let n = r.latency_ms.len();
    let lat = &r.latency_ms;
    let v = serde_json::json!({
        "trial": a.trial, "samples": n, "adapter": s.ctx().adapter.label(),
        "weights": s.weights_path,
        "latency_ms": {"p50": quantile(lat, 0.5), "p99": quantile(lat, 0.99), "max": quantile(lat, 1.0)},
        "samples_per_s": n as f64 / secs,
        "per_sample": {
            "dispatches": c.dispatches as f64 / n as f64, "submits": c.submits as f64 / n as f64,
            "bytes_read_back": c.bytes_read_back as f64 / n as f64, "flops": c.flops as f64 / n as f64,
        },
    });
    if a.json {
        println!("{v}");
        return Ok(());
    }
    println!(
        "stream over {} ({n} samples) on {}",
        a.trial,
        s.ctx().adapter.label()
    );
    println!(
        "  latency per sample: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        quantile(lat, 0.5),
        quantile(lat, 0.99),
        quantile(lat, 1.0)
    );
    println!(
        "  {:.0} samples/s ({:.1}x the model's rate, what a live trial needs); per sample {:.1} dispatches, {:.0} KFLOP, {} bytes read back",
        n as f64 / secs,
        n as f64 / secs / s.meta.sample_rate_hz,
        c.dispatches as f64 / n as f64,
        c.flops as f64 / n as f64 / 1e3,
        c.bytes_read_back / n as u64
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    mrgnet::io::read::set_max_input_mib(cli.max_input_mib);
    let opts = options(&cli);
    let result = match &cli.command {
        Command::Info => info(&opts),
        Command::Bench {
            what: BenchWhat::Kernels { runs },
        } => bench_kernels(&opts, *runs),
        Command::Bench {
            what: BenchWhat::Stage(a),
        } => bench_stage(&opts, a),
        Command::Bench {
            what: BenchWhat::Stream(a),
        } => bench_stream(&opts, a),
        Command::Stream(a) => stream_cmd(&opts, a),
        Command::Demo(a) => demo_cmd(&opts, a),
        Command::Predict(a) => predict_cmd(&opts, a),
        Command::Eval(a) => eval_cmd(&opts, a),
        Command::Compare(a) => compare_cmd(&opts, a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
