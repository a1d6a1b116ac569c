//! The weights' metadata (docs/weights.md): model config, gesture names, kinematic columns and
//! normalisation. A leaf: the model and the readers of input files both depend on it. The
//! types and their rules are here; `parse` reads and checks them from a file's JSON.

use crate::error::brief;

pub const FORMAT: &str = "mrgnet-weights";
/// The newest version this engine reads; version 2 added `model.zero_delay` (version 1 files
/// are read as `zero_delay: false`), version 3 `model.arm_lstm: bottleneck` (files without the
/// field: `parallel`), version 4 `model.arm_inputs` other than `euler` and `upsample` other
/// than `hold` (files without them: those), version 5 `members` (files without it: one model),
/// version 6 `model.arm_inputs: matrix_centred`, version 7 `min_segment` (files without it: 0),
/// version 8 `speeds` (files without it: `[1]`), version 9 `delays` (files without it: none),
/// version 10 `model.future` (files without it: 0), version 11 a delay filter's negative
/// `window` (a mean that starts after the sample).
pub const FORMAT_VERSION: u64 = 11;

/// The largest `mrgnet` metadata entry read, in bytes: a model's is a few kilobytes, and a
/// list of a million numbers or names (up to 12 MB) is still read, to be refused by name.
pub const MAX_METADATA_BYTES: usize = 16 << 20;

/// The longest look-ahead and window a delay filter may have, in the model's samples (18 s at
/// 3.3 Hz).
pub const MAX_FILTER_SAMPLES: usize = 60;
/// The most delay filters a file may offer.
pub const MAX_DELAYS: usize = 8;
/// The largest margin of a delay filter (a difference of probabilities).
pub const MAX_MARGIN: f64 = 1.0;

/// What is wrong with a latency budget of `seconds` whatever the model, if anything.
pub fn budget_problem(seconds: f64) -> Option<String> {
    (!(seconds.is_finite() && seconds >= 0.0))
        .then(|| format!("a delay must be a number of seconds, 0 or more; got {seconds}"))
}

/// One delay filter a live model offers (`model::delay`): its labels are final `lookahead`
/// samples late, `seconds` at the model's rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayFilter {
    pub seconds: f64,
    pub lookahead: usize,
    /// Samples before the sample that its mean starts at; negative (format 11, at least minus
    /// the look-ahead): that many after it.
    pub window: isize,
    pub margin: f64,
}

/// At most this many speeds (`speeds`): each is a whole run of every member.
pub const MAX_SPEEDS: usize = 5;
/// The speeds a file may name: those its models can have been trained on (the training tool's
/// `time_stretch` is below 1).
pub const SPEED_RANGE: (f64, f64) = (0.5, 1.5);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    MrgNet,
    GcnKv,
    TcnKv,
    TcnKvNoSplit,
    PureKin,
    PureVis,
}

impl Variant {
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "mrgnet" => Variant::MrgNet,
            "gcn_kv" => Variant::GcnKv,
            "tcn_kv" => Variant::TcnKv,
            "tcn_kv_nosplit" => Variant::TcnKvNoSplit,
            "pure_kin" => Variant::PureKin,
            "pure_vis" => Variant::PureVis,
            _ => return None,
        })
    }
    pub fn name(self) -> &'static str {
        match self {
            Variant::MrgNet => "mrgnet",
            Variant::GcnKv => "gcn_kv",
            Variant::TcnKv => "tcn_kv",
            Variant::TcnKvNoSplit => "tcn_kv_nosplit",
            Variant::PureKin => "pure_kin",
            Variant::PureVis => "pure_vis",
        }
    }
    pub fn uses_video(self) -> bool {
        self != Variant::PureKin
    }
    pub fn uses_kinematics(self) -> bool {
        self != Variant::PureVis
    }
    /// Relations of the graph network (0: no graph).
    pub fn relations(self) -> usize {
        match self {
            Variant::MrgNet => 3,
            Variant::GcnKv => 1,
            _ => 0,
        }
    }
    /// Node vectors concatenated before the linear head.
    pub fn head_nodes(self) -> usize {
        match self {
            Variant::PureVis => 1,
            Variant::PureKin | Variant::TcnKvNoSplit => 2,
            _ => 3,
        }
    }
}

/// Where each arm's LSTM sits (docs/model.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmLstm {
    /// The paper's: beside the arm's ED-TCN at the full rate, the two outputs averaged.
    Parallel,
    /// Inside the arm's ED-TCN, between encoder and decoder, at the bottleneck's rate.
    Bottleneck,
}

/// What each arm's branch takes of the arm's 19 recorded variables (position 3, rotation
/// matrix 9, linear velocity 3, rotational velocity 3, gripper angle 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmInputs {
    /// The paper's 13: the matrix replaced by ZYX Euler angles.
    Euler,
    /// All 19 as recorded.
    Matrix,
    /// Position, linear velocity and gripper angle (7).
    NoRotation,
    /// All 19, with the trial's mean pose (position and rotation matrix, over the rows the
    /// trial's features give) subtracted: users hold the instruments differently. It needs the
    /// whole trial, so offline models only.
    MatrixCentred,
}

impl ArmInputs {
    pub fn name(self) -> &'static str {
        match self {
            ArmInputs::Euler => "euler",
            ArmInputs::Matrix => "matrix",
            ArmInputs::NoRotation => "no_rotation",
            ArmInputs::MatrixCentred => "matrix_centred",
        }
    }
    /// How many inputs per arm.
    pub fn width(self) -> usize {
        match self {
            ArmInputs::Euler => 13,
            ArmInputs::Matrix | ArmInputs::MatrixCentred => 19,
            ArmInputs::NoRotation => 7,
        }
    }
}

/// How a model below its features' rate labels the feature rows it skips (docs/weights.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Upsample {
    /// Each row takes the label of the last sample at or before it.
    Hold,
    /// Each row takes the nearest sample's outputs (the later of two as near), and predictions
    /// are given at every row.
    Nearest,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputMode {
    Features,
    Frames,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ModelConfig {
    pub variant: Variant,
    pub num_classes: usize,
    pub causal: bool,
    /// Causal only: each pooling window ends at its own step, so no output waits for a later
    /// input (docs/model.md).
    pub zero_delay: bool,
    pub arm_lstm: ArmLstm,
    pub arm_inputs: ArmInputs,
    pub input_mode: InputMode,
    pub feature_dim: usize,
    pub arm_dim: usize,
    pub hidden: usize,
    pub kernel: usize,
    pub encoder: Vec<usize>,
    pub decoder: Vec<usize>,
    pub gcn_layers: usize,
    pub num_bases: usize,
    pub resnet_width: usize,
    pub image_size: usize,
    /// A zero-delay model's look-ahead (version 10; 0 without it): its output at sample t is
    /// the label of sample t - future, so sample j takes output j + future (the last `future`
    /// samples of a trial the last output), and its labels are final that many samples late.
    pub future: usize,
}

/// Per-arm z-scoring of the kinematic inputs (`arm_dim` of each), from the training data.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalisation {
    pub left_mean: Vec<f32>,
    pub left_std: Vec<f32>,
    pub right_mean: Vec<f32>,
    pub right_std: Vec<f32>,
}

/// Everything in the `mrgnet` metadata entry.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightsMeta {
    pub model: ModelConfig,
    pub gestures: Vec<String>,
    pub normalisation: Option<Normalisation>,
    /// One sample every `source_rate / sample_rate` rows (3 for 30 Hz -> 10 Hz).
    pub sample_rate_hz: f64,
    pub source_rate_hz: f64,
    /// The rate of the feature rows the model was trained from (10 Hz in JIGSAWS), a whole
    /// multiple of `sample_rate_hz`: the model takes every (feature / sample rate)-th row.
    /// Rows without frame numbers are read at this rate, and metrics are taken at it. Files
    /// without it are read as features at the sample rate.
    pub feature_rate_hz: f64,
    pub upsample: Upsample,
    /// How many models of this config, trained alike, the file holds (an ensemble; 1 for a
    /// single model): the prediction is the mean of their class probabilities.
    pub members: usize,
    /// Segments of the labels shorter than this many samples are merged into the likelier
    /// neighbour after the inference (`model::segments`; 0 or 1: none). Offline models only.
    pub min_segment: usize,
    /// The speeds each member runs at (`[1]`: its own samples only): at speed f its samples are
    /// `f` times as far apart, and each of its own samples takes the mean probabilities of every
    /// member's run at every speed, each run's from its sample nearest in time (`Trial`'s
    /// speed runs). Offline models taking every k-th row (k > 1) of their inputs only.
    pub speeds: Vec<f64>,
    /// A live model's delay filters, by increasing look-ahead (empty: labels as the model gives
    /// them). A session takes the first unless told another ([`WeightsMeta::delay_within`]).
    pub delays: Vec<DelayFilter>,
    pub kin_columns: usize,
    pub left_first_column: usize,
    pub right_first_column: usize,
    pub time_multiple: usize,
    pub trained_on: Option<String>,
    /// The LOUO fold whose features the model was trained with (`"features": "split_1"`).
    pub features_split: Option<usize>,
}

/// The range each integer of the metadata must lie in (docs/weights.md lists the same): wide
/// enough for any sensible model, narrow enough that no size arithmetic can overflow and no
/// run can be asked to do absurd work.
pub const RANGES: &[(&str, u64, u64)] = &[
    ("version", 1, FORMAT_VERSION),
    ("num_classes", 1, 1000),
    ("feature_dim", 1, 65_536),
    ("arm_dim", 7, 19),
    ("hidden", 1, 4096),
    ("kernel", 1, 1025),
    ("encoder", 1, 4096),
    ("decoder", 1, 4096),
    ("gcn_layers", 0, 16),
    ("num_bases", 1, 64),
    ("resnet_width", 1, 512),
    ("image_size", 16, 1024),
    ("columns_total", 19, 10_000),
    ("left_first_column", 0, 10_000),
    ("right_first_column", 0, 10_000),
    ("time_multiple", 2, 256),
    ("members", 1, 8),
    ("min_segment", 0, 100),
    ("future", 0, MAX_FILTER_SAMPLES as u64),
];
/// Encoder (and decoder) levels.
pub const MAX_LEVELS: usize = 8;
/// The smallest and largest sample rates (below the smallest, times and tick marks run past
/// what any recording needs), and the largest ratio of source rate to sample rate.
pub const MIN_SAMPLE_RATE_HZ: f64 = 0.01;
pub const MAX_SAMPLE_RATE_HZ: f64 = 1000.0;
pub const MAX_SAMPLE_STRIDE: f64 = 1000.0;
/// The smallest normalisation std: the training tool writes 1 in place of any at or below 1e-8
/// (a variable that hardly moves), and this leaves room for that limit's rounding to f32.
pub const MIN_STD: f32 = 1e-9;
/// The largest |mean| / std of a normalised variable. Trained weights have single figures (the
/// shipped files: at most 5.7); a mean a million stds from 0 is a broken file.
pub const MAX_MEAN_IN_STDS: f32 = 1e6;
/// Gesture names: at most this many characters, each a letter, a digit or ASCII punctuation
/// other than `,` and `"` (a name is a CSV column, a transcription field and a legend entry:
/// no spaces, no separators, nothing invisible).
pub const MAX_GESTURE_NAME: usize = 32;

mod parse;

impl WeightsMeta {
    /// What is wrong with `members` for this model, if anything: files hold one model or an
    /// ensemble of features-mode models, offline or causal with zero delay (checked at parse,
    /// and again by a session for metadata built by hand).
    pub fn members_problem(&self) -> Option<String> {
        let m = &self.model;
        match self.members {
            0 => Some("0 members: a file holds one model, or an ensemble of models taking features".into()),
            1 => None,
            // A live ensemble streams its members side by side; a delayed causal one would
            // make its groups final together, which no stream of one needs.
            k if (m.causal && !m.zero_delay) || m.input_mode == InputMode::Frames => Some(format!(
                "an ensemble ({k} members) must be an offline or zero-delay model taking features; this one is {}",
                if m.input_mode == InputMode::Frames { "in frames mode" } else { "causal with a decision delay" }
            )),
            _ => None,
        }
    }

    /// What is wrong with `speeds` for this model, if anything (checked at parse, and again by
    /// a session): 1 to [`MAX_SPEEDS`] increasing speeds in [`SPEED_RANGE`], one of them 1;
    /// others only for an offline model taking features or kinematics at every k-th row, k > 1
    /// (the rates are checked before this is asked).
    pub fn speeds_problem(&self) -> Option<String> {
        let s = &self.speeds;
        let (lo, hi) = SPEED_RANGE;
        let listed = brief(s);
        if s.is_empty()
            || s.len() > MAX_SPEEDS
            || !s.contains(&1.0)
            || s.windows(2).any(|w| w[1] <= w[0])
            || s.iter().any(|f| !(lo..=hi).contains(f))
        {
            return Some(format!(
                "'speeds' {listed}: 1 to {MAX_SPEEDS} increasing speeds from {lo} to {hi}, one of them 1"
            ));
        }
        let m = &self.model;
        if s.len() > 1 && (m.causal || m.input_mode == InputMode::Frames) {
            return Some(format!(
                "'speeds' {listed}: runs at other speeds need the whole trial's features, so an offline model taking features; this one is {}",
                if m.causal { "causal" } else { "in frames mode" }
            ));
        }
        if s.len() > 1 && self.sample_stride() == self.feature_stride() {
            return Some(format!(
                "'speeds' {listed}: this model takes every row of its inputs, so there are no rows between its samples to run at another speed from"
            ));
        }
        None
    }

    /// What is wrong with `delays` for this model, if anything (checked at parse, and again by
    /// a session): at most [`MAX_DELAYS`] filters of a zero-delay causal model (or ensemble)
    /// whose labels are held, look-aheads increasing, each look-ahead and window at most
    /// [`MAX_FILTER_SAMPLES`], each margin in [0, [`MAX_MARGIN`]], each `seconds` its look-ahead
    /// at the model's rate.
    pub fn delays_problem(&self) -> Option<String> {
        let d = &self.delays;
        if d.is_empty() {
            return None;
        }
        if !(self.model.causal && self.model.zero_delay) || self.upsample != Upsample::Hold {
            return Some(
                "'delays': a delay filter is for a live model (causal with zero delay, upsample \
                 hold)"
                    .into(),
            );
        }
        if d.len() > MAX_DELAYS {
            return Some(format!(
                "'delays': {} filters, at most {MAX_DELAYS}",
                d.len()
            ));
        }
        for (i, f) in d.iter().enumerate() {
            if f.lookahead > MAX_FILTER_SAMPLES || f.window > MAX_FILTER_SAMPLES as isize {
                return Some(format!(
                    "'delays' {i}: lookahead and window at most {MAX_FILTER_SAMPLES} samples"
                ));
            }
            if f.window < -(f.lookahead as isize) {
                return Some(format!(
                    "'delays' {i}: window {} starts the mean after the look-ahead of {} samples",
                    f.window, f.lookahead
                ));
            }
            if !(0.0..=MAX_MARGIN).contains(&f.margin) {
                return Some(format!(
                    "'delays' {i}: margin {} is not from 0 to {MAX_MARGIN}",
                    f.margin
                ));
            }
            // The model's own look-ahead comes before the filter's.
            let ahead = f.lookahead + self.model.future;
            let at_rate = ahead as f64 / self.sample_rate_hz;
            if (f.seconds - at_rate).abs() > 1e-6 * at_rate.max(1.0) {
                return Some(format!(
                    "'delays' {i}: {} s, but a look-ahead of {ahead} samples at {} Hz is \
                     {at_rate} s (the filter's {} after the model's future {})",
                    f.seconds, self.sample_rate_hz, f.lookahead, self.model.future
                ));
            }
        }
        if d.windows(2).any(|w| w[1].lookahead <= w[0].lookahead) {
            return Some("'delays': look-aheads must increase, each once".into());
        }
        None
    }

    /// The delay filter for a latency budget of `seconds`: the longest the model offers whose
    /// delay is within it; with no budget, the first. `None` for a model without filters asked
    /// for no budget, or for a budget its labels meet as they come (any at zero delay; a causal
    /// model that labels a group of 2^levels samples at a time waits up to 2^levels - 1).
    pub fn delay_within(&self, seconds: Option<f64>) -> Result<Option<DelayFilter>, String> {
        let m = &self.model;
        let own = match (m.causal, m.zero_delay) {
            (true, false) => ((1usize << m.encoder.len()) - 1) as f64 / self.sample_rate_hz,
            _ => m.future as f64 / self.sample_rate_hz,
        };
        let Some(s) = seconds else {
            return Ok(self.delays.first().copied());
        };
        if let Some(m) = budget_problem(s) {
            return Err(m);
        }
        if !m.causal {
            return Err(
                "a latency budget is for a live model; this is an offline model, whose \
                        labels wait for the whole trial"
                    .into(),
            );
        }
        if self.delays.is_empty() {
            return match s + 1e-9 >= own {
                true => Ok(None),
                false => Err(format!(
                    "a delay of {s} s: this model offers no delay filter (its weights have no \
                     'delays'), and its labels come up to {own} s after their samples"
                )),
            };
        }
        match self.delays.iter().rev().find(|f| f.seconds <= s + 1e-9) {
            Some(f) => Ok(Some(*f)),
            None => {
                let offered: Vec<String> = self
                    .delays
                    .iter()
                    .map(|f| format!("{}", f.seconds))
                    .collect();
                Err(format!(
                    "a delay of {s} s is shorter than any this model offers ({} s)",
                    offered.join(", ")
                ))
            }
        }
    }

    /// The speeds other than 1, in order: those a trial is also run at.
    pub fn other_speeds(&self) -> Vec<f64> {
        self.speeds.iter().copied().filter(|&f| f != 1.0).collect()
    }

    /// The rows a run at `speed` takes of a trial's rows at `frames` (evenly spaced, as
    /// `Features::at_stride` checks): from row 0, one every `speed` times the rows between the
    /// model's samples, rounded down (the training tool's `speed_rows`, whose rows are at the
    /// feature rate).
    pub fn speed_rows(&self, frames: &[usize], speed: f64) -> Vec<usize> {
        let apart = match frames {
            [a, b, ..] if b > a => b - a,
            _ => self.feature_stride(),
        };
        let step = (self.sample_stride() as f64 / apart as f64) * speed;
        // Metadata built by hand may skip `speeds_problem`: no endless run for a speed of 0.
        if !(step.is_finite() && step > 0.0) {
            return Vec::new();
        }
        (0..)
            .map(|j| (j as f64 * step).floor() as usize)
            .take_while(|&r| r < frames.len())
            .collect()
    }

    /// Rows of the 30 Hz source per sample (9 for the shipped offline model, 3 for the causal
    /// one); a whole number from 1 to [`MAX_SAMPLE_STRIDE`], checked at load.
    pub fn sample_stride(&self) -> usize {
        (self.source_rate_hz / self.sample_rate_hz).round() as usize
    }

    /// Rows of the source per feature row (3 for 10 Hz features of 30 Hz video); it divides
    /// [`WeightsMeta::sample_stride`], checked at load.
    pub fn feature_stride(&self) -> usize {
        (self.source_rate_hz / self.feature_rate_hz).round() as usize
    }
}
