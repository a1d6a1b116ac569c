//! The `mrgnet` command line. Argument parsing and printing only; the work is in the library.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use mrgnet::gpu::context::list_adapters;
use mrgnet::io::features::read_features;
use mrgnet::io::frames::{list_frames, load_frames};
use mrgnet::io::jigsaws::{assemble_trial, gesture_names, Dataset, Trial, DEFAULT_TASK};
use mrgnet::io::kinematics::read_kinematics;
use mrgnet::io::transcription::read_transcription;
use mrgnet::metrics::{mean_std, TrialMetrics, METRIC_NAMES};
use mrgnet::model::{InputMode, Inputs, Session, Video, Weights};
use mrgnet::report::{predict, Prediction};
use mrgnet::{Context, ContextOptions, Error, Result};

const DEFAULT_WEIGHTS: &str = "weights/mrgnet_suturing_features.safetensors";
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
    #[command(subcommand)]
    command: Command,
}

#[derive(Args)]
struct ModelArgs {
    /// Weights file written by the training tool (`python -m tools train`).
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
    Demo {
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        data: DataArgs,
        #[arg(long, default_value = DEFAULT_TRIAL)]
        trial: String,
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
    },
    /// Recognise the gestures of one trial: CSV, JSON, transcription and ribbon PNG.
    ///
    /// Either a trial of a JIGSAWS folder (--trial, with --data), or your own files
    /// (--kinematics and --features or --frames, optionally --transcription).
    Predict {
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
        #[arg(long)]
        features: Option<PathBuf>,
        /// A folder of video frames (png/jpg, one per 30 Hz frame) for a frames-mode model.
        #[arg(long)]
        frames: Option<PathBuf>,
        /// Ground truth (`start end G#`), for metrics and the ribbon's top band.
        #[arg(long)]
        transcription: Option<PathBuf>,
        /// 30 Hz frame of the first sample when the features carry no frame numbers (default: the
        /// transcription's first frame, else 0).
        #[arg(long)]
        start_frame: Option<usize>,
        /// Output folder (default out/<trial>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Evaluate many trials: per-trial metrics and mean ± std.
    Eval {
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        data: DataArgs,
        /// The test trials of this LOUO fold, with the fold's features.
        #[arg(long, conflicts_with = "all")]
        split: Option<usize>,
        /// Every trial, each with the features of the fold that tests it.
        #[arg(long)]
        all: bool,
        /// Also write the table as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// Benchmarks on the chosen adapter.
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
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
    Stage {
        #[command(flatten)]
        model: ModelArgs,
        /// resnet (frames-mode weights), temporal (T samples of random inputs) or trial (a real
        /// trial read from the data folder, end to end).
        #[arg(long)]
        stage: String,
        /// Frames per ResNet-18 batch.
        #[arg(long, default_value_t = 1)]
        batch: usize,
        /// Samples for the temporal stage.
        #[arg(long, default_value_t = 1000)]
        t: usize,
        #[command(flatten)]
        data: DataArgs,
        #[arg(long, default_value = DEFAULT_TRIAL)]
        trial: String,
        #[arg(long, default_value_t = 3)]
        runs: usize,
    },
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

#[allow(clippy::too_many_arguments)]
fn bench_stage(
    opts: &ContextOptions,
    weights: &Path,
    stage: &str,
    batch: usize,
    t: usize,
    data: &DataArgs,
    trial: &str,
    runs: usize,
) -> Result<()> {
    let (s, w) = session(opts, weights)?;
    let cfg = &s.meta.model;
    let mut rng = mrgnet::rng::Rng::new(3);
    let run = match stage {
        "resnet" => {
            let frames = rng.vec(batch * 3 * cfg.image_size * cfg.image_size);
            mrgnet::bench::time_stage(s.ctx(), runs, || {
                s.frame_features(&frames, batch).map(|_| ())
            })?
        }
        "temporal" => {
            let x = Inputs {
                t,
                video: Some(Video::Features(rng.vec(t * cfg.feature_dim))),
                left: Some(rng.vec(t * 13)),
                right: Some(rng.vec(t * 13)),
            };
            mrgnet::bench::time_stage(s.ctx(), runs, || s.run(&x).map(|_| ()))?
        }
        "trial" => {
            let ds = Dataset::open(&data.data, &data.task)?;
            let k = features_split(&ds, &w, trial, None)?;
            mrgnet::bench::time_stage(s.ctx(), runs, || {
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
        "stage": stage, "batch": batch, "t": t, "trial": trial,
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

fn session(opts: &ContextOptions, weights: &Path) -> Result<(Session, Weights)> {
    let w = Weights::load(weights).map_err(|e| match e {
        Error::File { path, message } if message.starts_with("cannot read") => Error::file(
            path,
            format!("{message}. Train weights with `python -m tools train` or pass --weights (the default model ships in {DEFAULT_WEIGHTS})"),
        ),
        other => other,
    })?;
    let ctx = Context::new(opts)?;
    eprintln!("{}", ctx.describe());
    Ok((Session::new(ctx, &w)?, w))
}

/// The fold whose features a trial is run with: the one the weights were trained with, if
/// recorded, else the fold that tests the trial.
fn features_split(ds: &Dataset, w: &Weights, trial: &str, split: Option<usize>) -> Result<usize> {
    if let Some(k) = split {
        return Ok(k);
    }
    match w.meta.features_split {
        Some(k) => Ok(k),
        None => ds.split_of(trial),
    }
}

fn print_prediction(p: &Prediction, gestures_desc: &[(String, String)], rate: f64) {
    println!(
        "{}: {} samples, {} segments recognised",
        p.trial,
        p.outputs.t,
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
        println!(
            "  accuracy {:.2}%  edit {:.2}  F1@10 {:.2}  F1@25 {:.2}  F1@50 {:.2}",
            m.accuracy, m.edit, m.f1_10, m.f1_25, m.f1_50
        );
    }
}

fn run_and_write(s: &Session, w: &Weights, trial: &Trial, root: &Path, out: &Path) -> Result<()> {
    let start = Instant::now();
    let p = predict(s, trial)?;
    let secs = start.elapsed().as_secs_f64();
    let desc = gesture_names(root);
    print_prediction(&p, &desc, s.meta.source_rate_hz);
    let files = p.write(s, &w.path, out, &desc)?;
    println!("  inference {secs:.2} s on {}", s.ctx().adapter.label());
    for f in files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn predict_cmd(
    opts: &ContextOptions,
    weights: &Path,
    data: &DataArgs,
    trial: Option<&str>,
    split: Option<usize>,
    kinematics: Option<&Path>,
    features: Option<&Path>,
    frames_dir: Option<&Path>,
    transcription: Option<&Path>,
    start_frame: Option<usize>,
    out: Option<&Path>,
) -> Result<()> {
    let (s, w) = session(opts, weights)?;
    let meta = &s.meta;
    let own_files = kinematics.is_some() || features.is_some() || frames_dir.is_some();
    let t = if !own_files {
        let name = trial.ok_or_else(|| Error::usage("name a --trial of the data folder, or give --kinematics with --features or --frames"))?;
        let ds = Dataset::open(&data.data, &data.task)?;
        let k = features_split(&ds, &w, name, split)?;
        ds.load_trial(name, k, meta)?
    } else {
        let name = trial.map(String::from).unwrap_or_else(|| {
            kinematics
                .or(features)
                .or(frames_dir)
                .and_then(|p| p.file_stem())
                .map(|s| s.to_string_lossy().trim_end_matches(".txt").to_string())
                .unwrap_or_else(|| "trial".into())
        });
        let files = OwnFiles {
            trial,
            kinematics,
            features,
            frames_dir,
            transcription,
            start_frame,
        };
        trial_from_files(meta, name, &files)?
    };
    let out = out
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("out").join(&t.name));
    run_and_write(&s, &w, &t, &data.data, &out)
}

/// A user's own input files for `predict`.
struct OwnFiles<'a> {
    trial: Option<&'a str>,
    kinematics: Option<&'a Path>,
    features: Option<&'a Path>,
    frames_dir: Option<&'a Path>,
    transcription: Option<&'a Path>,
    start_frame: Option<usize>,
}

/// Align a user's files at the model's sample rate. Without frame numbers in the features,
/// samples start at --start-frame (default: the transcription's first frame, else 0) and stop at
/// the transcription's last frame, as JIGSAWS annotates only part of each recording.
fn trial_from_files(
    meta: &mrgnet::model::WeightsMeta,
    name: String,
    f: &OwnFiles,
) -> Result<Trial> {
    let segs = f.transcription.map(read_transcription).transpose()?;
    let first = f
        .start_frame
        .or_else(|| segs.as_ref().map(|s| s[0].start))
        .unwrap_or(0);
    let last = segs.as_ref().map(|s| s[s.len() - 1].end);
    let within = |fr: &usize| last.is_none_or(|e| *fr <= e);
    let stride = meta.sample_stride();
    let (video, sample_frames) = match (meta.model.input_mode, f.features, f.frames_dir) {
        _ if !meta.model.variant.uses_video() => (None, None),
        (InputMode::Features, Some(p), _) => {
            let mut feats = read_features(p, f.trial)?;
            feats.expect_dim(meta.model.feature_dim)?;
            let fr = match feats.frames.take() {
                Some(fr) => fr,
                None => {
                    let fr: Vec<usize> = (0..feats.t)
                        .map(|i| first + i * stride)
                        .take_while(within)
                        .collect();
                    feats.data.truncate(fr.len() * feats.dim);
                    fr
                }
            };
            (Some(Video::Features(feats.data)), Some(fr))
        }
        (InputMode::Frames, _, Some(dir)) => {
            let n = list_frames(dir)?.len();
            let fr: Vec<usize> = (first..n).step_by(stride).take_while(within).collect();
            (
                Some(Video::Frames(load_frames(dir, &fr, meta.model.image_size)?)),
                Some(fr),
            )
        }
        (InputMode::Features, None, _) => {
            return Err(Error::usage("this model needs video features: --features"))
        }
        (InputMode::Frames, _, None) => {
            return Err(Error::usage("this frames-mode model needs --frames DIR"))
        }
    };
    let kin = if meta.model.variant.uses_kinematics() {
        let kp = f.kinematics.ok_or_else(|| {
            Error::usage("this model needs the robot's kinematics: --kinematics FILE")
        })?;
        Some(read_kinematics(kp, meta.kin_columns)?)
    } else {
        None
    };
    // Without video, the kinematics set the sample frames.
    let frames = match (sample_frames, &kin) {
        (Some(fr), _) => fr,
        (None, Some(k)) => (first..k.len())
            .step_by(stride)
            .take_while(within)
            .collect(),
        (None, None) => Vec::new(),
    };
    if frames.is_empty() {
        return Err(Error::usage(format!(
            "no samples: nothing between frame {first} and the end of the inputs"
        )));
    }
    let truth = segs
        .zip(f.transcription)
        .map(|(segs, tp)| (tp.display().to_string(), segs));
    assemble_trial(name, frames, video, kin.as_ref(), truth, meta)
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

fn eval_cmd(
    opts: &ContextOptions,
    weights: &Path,
    data: &DataArgs,
    split: Option<usize>,
    all: bool,
    csv: Option<&Path>,
) -> Result<()> {
    let ds = Dataset::open(&data.data, &data.task)?;
    let (s, w) = session(opts, weights)?;
    // The same rule as predict: the features the weights were trained with, else the fold's.
    let jobs: Vec<(String, usize)> = match (split, all) {
        (Some(k), _) => ds
            .test_trials(k)?
            .into_iter()
            .map(|t| (t, w.meta.features_split.unwrap_or(k)))
            .collect(),
        (None, true) => ds
            .all_trials()?
            .into_iter()
            .filter_map(|t| features_split(&ds, &w, &t, None).ok().map(|k| (t, k)))
            .collect(),
        (None, false) => return Err(Error::usage("choose --split K (a LOUO fold) or --all")),
    };
    let mut rows: Vec<(String, TrialMetrics)> = Vec::new();
    let mut skipped = Vec::new();
    let start = Instant::now();
    for (i, (name, k)) in jobs.iter().enumerate() {
        progress(i, jobs.len(), name);
        let trial = match ds.load_trial(name, *k, &s.meta) {
            Ok(t) => t,
            Err(e)
                if s.meta.model.variant.uses_kinematics() && ds.kinematics_path(name).is_none() =>
            {
                skipped.push(format!("{name} ({e})"));
                continue;
            }
            Err(e) => return Err(e),
        };
        let p = predict(&s, &trial)?;
        if let Some(m) = p.metrics {
            rows.push((name.clone(), m));
        }
    }
    progress(jobs.len(), jobs.len(), "done");
    if rows.is_empty() {
        return Err(Error::usage("no trial could be evaluated"));
    }
    let mut table = format!(
        "{:<16} {:>9} {:>7} {:>7} {:>7} {:>7}\n",
        "trial",
        METRIC_NAMES[0],
        METRIC_NAMES[1],
        METRIC_NAMES[2],
        METRIC_NAMES[3],
        METRIC_NAMES[4]
    );
    let mut csv_text = String::from("trial,accuracy,edit,f1_10,f1_25,f1_50\n");
    for (name, m) in &rows {
        let v = m.as_array();
        table.push_str(&format!(
            "{name:<16} {:>9.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2}\n",
            v[0], v[1], v[2], v[3], v[4]
        ));
        csv_text.push_str(&format!(
            "{name},{:.4},{:.4},{:.4},{:.4},{:.4}\n",
            v[0], v[1], v[2], v[3], v[4]
        ));
    }
    let ms = mean_std(&rows.iter().map(|r| r.1).collect::<Vec<_>>());
    table.push_str(&format!("{:<16}", "mean ± std"));
    for (m, sd) in ms {
        table.push_str(&format!(" {m:.2}±{sd:.2}"));
    }
    print!(
        "{table}\n{} trials in {:.1} s on {}\n",
        rows.len(),
        start.elapsed().as_secs_f64(),
        s.ctx().adapter.label()
    );
    for sk in &skipped {
        println!("skipped: {sk}");
    }
    if let Some(p) = csv {
        mrgnet::io::outputs::write_file(p, &csv_text)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let opts = options(&cli);
    let result = match &cli.command {
        Command::Info => info(&opts),
        Command::Bench {
            what: BenchWhat::Kernels { runs },
        } => bench_kernels(&opts, *runs),
        Command::Bench {
            what:
                BenchWhat::Stage {
                    model,
                    stage,
                    batch,
                    t,
                    data,
                    trial,
                    runs,
                },
        } => bench_stage(&opts, &model.weights, stage, *batch, *t, data, trial, *runs),
        Command::Demo {
            model,
            data,
            trial,
            out,
        } => (|| {
            let ds = Dataset::open(&data.data, &data.task)?;
            let (s, w) = session(&opts, &model.weights)?;
            let k = features_split(&ds, &w, trial, None)?;
            let t = ds.load_trial(trial, k, &s.meta)?;
            if let Some(on) = &s.meta.trained_on {
                println!(
                    "model: {} ({}, trained on {on})",
                    w.path,
                    s.meta.model.variant.name()
                );
            }
            run_and_write(&s, &w, &t, &data.data, out)
        })(),
        Command::Predict {
            model,
            data,
            trial,
            split,
            kinematics,
            features,
            frames,
            transcription,
            start_frame,
            out,
        } => predict_cmd(
            &opts,
            &model.weights,
            data,
            trial.as_deref(),
            *split,
            kinematics.as_deref(),
            features.as_deref(),
            frames.as_deref(),
            transcription.as_deref(),
            *start_frame,
            out.as_deref(),
        ),
        Command::Eval {
            model,
            data,
            split,
            all,
            csv,
        } => eval_cmd(&opts, &model.weights, data, *split, *all, csv.as_deref()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
