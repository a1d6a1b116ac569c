//! The command line's arguments (clap): one struct per command.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use mrgnet::io::jigsaws::DEFAULT_TASK;

pub const DEFAULT_WEIGHTS: &str = "weights/mrgnet_suturing_features.safetensors";
/// The zero-delay causal model `stream` runs by default: MRG-Net, kinematics and video features.
pub const DEFAULT_STREAM_WEIGHTS: &str = "weights/mrgnet_suturing_causal_features.safetensors";
/// The live model `stream --stdin` runs for lines of kinematics only.
pub const DEFAULT_KIN_STREAM_WEIGHTS: &str = "weights/pure_kin_suturing_live.safetensors";
pub const DEFAULT_DATA: &str = "../shared/jigsaws";
pub const DEFAULT_TRIAL: &str = "Suturing_B001";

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
pub struct Cli {
    /// Use the adapter whose name contains NAME (case-insensitive); `mrgnet info` lists them.
    #[arg(long, global = true, env = "MRGNET_ADAPTER", value_name = "NAME")]
    pub adapter: Option<String>,
    /// Restrict to one backend: vulkan, gl, metal or dx12.
    #[arg(long, global = true, env = "MRGNET_BACKEND", value_name = "BACKEND")]
    pub backend: Option<String>,
    /// Refuse any input file (or decompressed text) larger than this many MiB.
    #[arg(long, global = true, env = mrgnet::io::read::MAX_INPUT_ENV, value_name = "MIB",
          default_value_t = mrgnet::io::read::DEFAULT_MAX_INPUT_MIB,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub max_input_mib: u64,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Args)]
pub struct ModelArgs {
    /// Weights file written by the training tool (`python -m tools train --all-trials OUT`, or a
    /// LOUO fold's `runs/<row>_seed<s>_split<k>.safetensors`).
    #[arg(long, default_value = DEFAULT_WEIGHTS)]
    pub weights: PathBuf,
}

#[derive(Args)]
pub struct DataArgs {
    /// JIGSAWS root folder (holding Suturing/), in the official release's layout.
    #[arg(long, default_value = DEFAULT_DATA)]
    pub data: PathBuf,
    /// Task folder under the root.
    #[arg(long, default_value = DEFAULT_TASK)]
    pub task: String,
}

#[derive(Subcommand)]
pub enum Command {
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
pub struct DemoArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub data: DataArgs,
    #[arg(long, default_value = DEFAULT_TRIAL)]
    pub trial: String,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct PredictArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub data: DataArgs,
    /// A trial of the data folder, e.g. Suturing_B001.
    #[arg(long)]
    pub trial: Option<String>,
    /// Features of which LOUO fold (default: the weights' own, else the fold testing the trial).
    #[arg(long)]
    pub split: Option<usize>,
    /// A JIGSAWS kinematics file (76 columns, .txt or .txt.gz).
    #[arg(long)]
    pub kinematics: Option<PathBuf>,
    /// Video features: a split_<k>.safetensors (with --trial), a [T, D] safetensors or .npy.
    /// Frame numbers a file carries (`<trial>.frames`) must step evenly by the model's sample
    /// stride or a divisor of it (the model then takes every k-th row); rows without them are
    /// taken to be at the model's feature rate (10 Hz for the shipped models).
    #[arg(long)]
    pub features: Option<PathBuf>,
    /// A folder of video frames (png/jpg, one per 30 Hz frame) for a frames-mode model, in the
    /// order of their names with numbers compared as numbers (frame_2 before frame_10).
    #[arg(long, conflicts_with = "features")]
    pub frames: Option<PathBuf>,
    /// Ground truth (`start end G#`), for metrics and the ribbon's top band.
    #[arg(long)]
    pub transcription: Option<PathBuf>,
    /// 30 Hz frame of the first row when the features carry no frame numbers, or of the first
    /// frame or kinematics row taken without features (default: the transcription's first
    /// frame, else 0). Rows before the transcription's first frame or past its last are dropped;
    /// rows placed by default that run well past its last are refused, as they most likely
    /// start earlier.
    #[arg(long)]
    pub start_frame: Option<usize>,
    /// Output folder (default out/<trial>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Args)]
pub struct CompareArgs {
    #[command(flatten)]
    pub data: DataArgs,
    /// A trial of the data folder, e.g. Suturing_B001.
    #[arg(long, default_value = DEFAULT_TRIAL)]
    pub trial: String,
    /// A model to draw, top to bottom in the order given: NAME=WEIGHTS or WEIGHTS.
    #[arg(long = "model", required = true, value_name = "NAME=WEIGHTS")]
    pub models: Vec<String>,
    /// The picture (PNG).
    #[arg(long, default_value = "out/compare.png")]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub data: DataArgs,
    /// The test trials of this LOUO fold, with the features of the fold the weights were
    /// trained with (their `features` entry; fold weights name their own), else this fold's.
    #[arg(long, conflicts_with = "all")]
    pub split: Option<usize>,
    /// Every trial, each with the features of the fold the weights were trained with, else of
    /// the fold that tests it.
    #[arg(long)]
    pub all: bool,
    /// Also write the table as CSV (skipped trials included, with their reason).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Stop at the first trial that cannot be scored (default: skip it and go on).
    #[arg(long)]
    pub fail_fast: bool,
}

#[derive(Args)]
pub struct StreamArgs {
    /// Weights of a causal model (`python -m tools train --all-trials OUT --zero-delay`, or
    /// `--causal` for one whose labels come a group at a time). Default: with --stdin, the
    /// first line's length picks one of the shipped live models: 76 numbers (a robot's
    /// kinematics) weights/pure_kin_suturing_live.safetensors, 76 + 128 (kinematics, then the
    /// frame's video features) weights/mrgnet_suturing_causal_features.safetensors; with
    /// --trial, the latter.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// The latency budget, in seconds: each label is final at most this long after its
    /// sample, and waits that long to be right (the longest delay filter the model offers
    /// within it; the stream's first note lists those it offers). Default: the model's first
    /// (for the shipped live models, 0: each label as its sample comes).
    #[arg(long, value_name = "SECONDS")]
    pub delay: Option<f64>,
    #[command(flatten)]
    pub data: DataArgs,
    /// A trial of the data folder to replay.
    #[arg(long, required_unless_present_any = ["stdin", "inputs"], conflicts_with_all = ["stdin", "inputs"])]
    pub trial: Option<String>,
    /// Features of which LOUO fold (default: the weights' own, else the fold testing the trial).
    #[arg(long, conflicts_with_all = ["stdin", "inputs"])]
    pub split: Option<usize>,
    /// Read live frames from standard input instead of replaying a trial.
    #[arg(long)]
    pub stdin: bool,
    /// Read live frames from this file or named pipe too (repeatable): each input is a stream
    /// of its own (stdin stream 0, then these in order), all batched over one session; each
    /// JSON line names its `stream`. Several inputs need a zero-delay model.
    #[arg(long = "input", value_name = "PATH")]
    pub inputs: Vec<std::path::PathBuf>,
    /// Replay this many times faster than real time (live input comes at its own pace).
    #[arg(long, default_value_t = 1.0, conflicts_with_all = ["fast", "stdin", "inputs"])]
    pub speed: f64,
    /// Replay as fast as the adapter goes.
    #[arg(long, conflicts_with_all = ["stdin", "inputs"])]
    pub fast: bool,
    /// The rate of the lines live inputs (`--stdin`, `--input`) give, in Hz (a dVRK logs at 100): each model sample takes
    /// the line nearest its time. Default: the model's source rate (30 Hz for JIGSAWS).
    #[arg(long, conflicts_with = "trial", value_name = "HZ")]
    pub input_rate: Option<f64>,
    /// Also write predictions.csv, predictions.json, transcription.txt and ribbon.png here.
    #[arg(long, conflicts_with_all = ["stdin", "inputs"])]
    pub out: Option<PathBuf>,
}

#[derive(Args)]
pub struct BenchStreamArgs {
    /// Weights of a causal model (for a delayed one, p50 is the pushes that only step the
    /// encoders, p99 and max the pushes that end a group). Every delay filter it offers is
    /// measured, one replay each.
    #[arg(long, default_value = DEFAULT_STREAM_WEIGHTS)]
    pub weights: PathBuf,
    #[command(flatten)]
    pub data: DataArgs,
    #[arg(long, default_value = DEFAULT_TRIAL)]
    pub trial: String,
    /// Print the figures as one JSON object (with --streams, one per stream count and way).
    #[arg(long)]
    pub json: bool,
    /// Instead of one stream per delay: this many streams at once over one session, each
    /// replaying the trial, batched (one tick a step's dispatch for all) and as separate streams
    /// pushed one after the other; per-tick p50/p99 and aggregate samples per second of each.
    #[arg(long, value_name = "COUNTS")]
    pub streams: Option<String>,
    /// Rounds of --streams, the two ways alternating which goes first.
    #[arg(long, default_value_t = 3, requires = "streams", value_parser = clap::value_parser!(u64).range(1..=100))]
    pub rounds: u64,
    /// After the timed replays, one more at the first delay with every dispatch submitted and
    /// timed alone: the time per kernel goes into the JSON (`profile`) and a table to stderr.
    #[arg(long, conflicts_with = "streams")]
    pub profile: bool,
}

#[derive(Subcommand)]
pub enum BenchWhat {
    /// GFLOP/s of each kernel family on one MRG-Net-sized shape (median of --runs).
    ///
    /// Each kernel runs with both kernel families (gpu: tiled through workgroup memory; cpu:
    /// register-blocked, for software adapters), alternating run by run, unless
    /// MRGNET_KERNELS names one.
    Kernels {
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// One JSON object per row: family, kernel, shape, median_ms, min_ms, max_ms, mflop,
        /// gflops.
        #[arg(long)]
        json: bool,
    },
    /// Time one stage of the model and print JSON (tools/bench.py calls this, alternating the
    /// engine with PyTorch and ONNX Runtime).
    Stage(StageArgs),
    /// Per-sample latency of a stream over a real trial (p50, p99, max) and samples per second.
    Stream(BenchStreamArgs),
}

#[derive(Args)]
pub struct StageArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// resnet (frames-mode weights), temporal (T samples of random inputs) or trial (a real
    /// trial read from the data folder, end to end).
    #[arg(long)]
    pub stage: String,
    /// Frames per ResNet-18 batch (1 to 256).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub batch: u64,
    /// Samples for the temporal stage (1 to 100,000: 2.8 hours at 10 Hz).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub t: u64,
    #[command(flatten)]
    pub data: DataArgs,
    #[arg(long, default_value = DEFAULT_TRIAL)]
    pub trial: String,
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// After the timed runs, one more with every dispatch submitted and timed alone: the time
    /// per kernel goes into the JSON (`profile`) and a table to stderr. Serialised, so slower.
    #[arg(long)]
    pub profile: bool,
}
