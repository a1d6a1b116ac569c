//! The weights' metadata (docs/weights.md): model config, gesture names, kinematic columns and
//! normalisation. A leaf: the model and the readers of input files both depend on it.

use serde_json::Value;

use crate::error::{brief, shown, Error, Result};

pub const FORMAT: &str = "mrgnet-weights";
/// The newest version this engine reads; version 2 added `model.zero_delay` (version 1 files
/// are read as `zero_delay: false`), version 3 `model.arm_lstm: bottleneck` (files without the
/// field: `parallel`), version 4 `model.arm_inputs` other than `euler` and `upsample` other
/// than `hold` (files without them: those), version 5 `members` (files without it: one model),
/// version 6 `model.arm_inputs: matrix_centred`, version 7 `min_segment` (files without it: 0),
/// version 8 `speeds` (files without it: `[1]`).
pub const FORMAT_VERSION: u64 = 8;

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

fn gesture_char(c: char) -> bool {
    c.is_alphanumeric() || (c.is_ascii_punctuation() && c != ',' && c != '"')
}

struct Reader<'a> {
    file: &'a str,
}

impl Reader<'_> {
    fn err(&self, m: String) -> Error {
        Error::file(self.file, format!("metadata: {m}"))
    }
    fn get<'v>(&self, v: &'v Value, key: &str) -> Result<&'v Value> {
        v.get(key)
            .ok_or_else(|| self.err(format!("missing '{key}'")))
    }
    /// An integer within its range from [`RANGES`].
    fn usize(&self, v: &Value, key: &str) -> Result<usize> {
        self.int(self.get(v, key)?, key)
    }
    /// An optional integer that format version `since` added: `absent` where the file lacks
    /// it, refused in a file of an older version.
    fn usize_since(
        &self,
        v: &Value,
        key: &str,
        version: u64,
        since: u64,
        absent: usize,
    ) -> Result<usize> {
        match v.get(key) {
            None => Ok(absent),
            Some(_) if version < since => Err(self.err(format!(
                "'{key}' needs format version {since}; this file is version {version}"
            ))),
            Some(x) => self.int(x, key),
        }
    }
    fn int(&self, x: &Value, key: &str) -> Result<usize> {
        let &(_, lo, hi) = RANGES
            .iter()
            .find(|(k, _, _)| *k == key)
            .expect("every integer key has a range");
        match x.as_u64() {
            Some(n) if (lo..=hi).contains(&n) => Ok(n as usize),
            _ => Err(self.err(format!(
                "'{key}' must be an integer from {lo} to {hi}, got {}",
                shown(&x.to_string())
            ))),
        }
    }
    fn f64(&self, v: &Value, key: &str) -> Result<f64> {
        self.get(v, key)?
            .as_f64()
            .ok_or_else(|| self.err(format!("'{key}' must be a number")))
    }
    fn bool(&self, v: &Value, key: &str) -> Result<bool> {
        self.get(v, key)?
            .as_bool()
            .ok_or_else(|| self.err(format!("'{key}' must be true or false")))
    }
    fn str<'v>(&self, v: &'v Value, key: &str) -> Result<&'v str> {
        self.get(v, key)?
            .as_str()
            .ok_or_else(|| self.err(format!("'{key}' must be a string")))
    }
    /// An optional string naming one of `choices` (name, value, the format version that added
    /// it); absent, the first. `expected` lists the names for the error.
    fn choice<T: Copy>(
        &self,
        v: &Value,
        key: &str,
        version: u64,
        choices: &[(&str, T, u64)],
        expected: &str,
    ) -> Result<T> {
        if v.get(key).is_none() {
            return Ok(choices[0].1);
        }
        let name = self.str(v, key)?;
        match choices.iter().find(|c| c.0 == name) {
            Some(&(_, value, since)) if version >= since => Ok(value),
            Some(&(_, _, since)) => Err(self.err(format!(
                "{key} '{name}' needs format version {since}; this file is version {version}"
            ))),
            None => Err(self.err(format!("unknown {key} '{}' ({expected})", shown(name)))),
        }
    }
    /// A list of 1 to [`MAX_LEVELS`] integers, each within the range of `key`.
    fn usizes(&self, v: &Value, key: &str) -> Result<Vec<usize>> {
        let arr = self
            .get(v, key)?
            .as_array()
            .ok_or_else(|| self.err(format!("'{key}' must be a list")))?;
        if arr.is_empty() || arr.len() > MAX_LEVELS {
            return Err(self.err(format!(
                "'{key}' must list 1 to {MAX_LEVELS} widths, has {}",
                arr.len()
            )));
        }
        arr.iter().map(|x| self.int(x, key)).collect()
    }
    fn floats(&self, v: &Value, key: &str, n: usize) -> Result<Vec<f32>> {
        let arr = self
            .get(v, key)?
            .as_array()
            .ok_or_else(|| self.err(format!("'{key}' must be a list")))?;
        let out: Vec<f32> = arr
            .iter()
            .map(|x| {
                x.as_f64()
                    .map(|x| x as f32)
                    .ok_or_else(|| self.err(format!("'{key}' must hold numbers")))
            })
            .collect::<Result<_>>()?;
        if out.len() != n {
            return Err(self.err(format!("'{key}' must hold {n} numbers, has {}", out.len())));
        }
        if let Some(i) = out.iter().position(|x| !x.is_finite()) {
            return Err(self.err(format!(
                "'{key}'[{i}] is {}: beyond the range of f32",
                shown(&arr[i].to_string())
            )));
        }
        Ok(out)
    }
}

impl WeightsMeta {
    /// Parse and check the JSON of the `mrgnet` metadata entry of `file`.
    pub fn parse(file: &str, json: &str) -> Result<WeightsMeta> {
        let r = Reader { file };
        let v: Value =
            serde_json::from_str(json).map_err(|e| r.err(format!("not valid JSON: {e}")))?;
        // serde_json keeps the last of a key given twice: which one the writer meant is unknown.
        if let Some(twice) = crate::io::json::duplicate_key(json) {
            return Err(r.err(twice));
        }
        let format = r.str(&v, "format")?;
        let version = r.get(&v, "version")?.as_u64();
        let version = match version {
            Some(n) if format == FORMAT && (1..=FORMAT_VERSION).contains(&n) => n,
            Some(n) if format == FORMAT && n > FORMAT_VERSION => {
                return Err(r.err(format!("format '{FORMAT}' version {n}, newer than this engine reads (versions 1 to {FORMAT_VERSION}): update mrgnet")));
            }
            _ => {
                let got = shown(&r.get(&v, "version")?.to_string());
                return Err(r.err(format!("format '{}' version {got}; this engine reads '{FORMAT}' versions 1 to {FORMAT_VERSION}", shown(format))));
            }
        };
        let m = r.get(&v, "model")?;
        let variant_name = r.str(m, "variant")?;
        let variant = Variant::parse(variant_name)
            .ok_or_else(|| r.err(format!("unknown variant '{}'", shown(variant_name))))?;
        let input_mode = match r.str(m, "input_mode")? {
            "features" => InputMode::Features,
            "frames" => InputMode::Frames,
            other => {
                return Err(r.err(format!("unknown input_mode '{}'", shown(other))));
            }
        };
        // Version 3 made `bottleneck` possible, version 4 the other arm inputs and `nearest`, 6
        // `matrix_centred`; files written before an option existed lack it and read as its
        // first value.
        let arm_lstm = r.choice(
            m,
            "arm_lstm",
            version,
            &[
                ("parallel", ArmLstm::Parallel, 1),
                ("bottleneck", ArmLstm::Bottleneck, 3),
            ],
            "expected 'parallel' or, from version 3, 'bottleneck'",
        )?;
        let arm_inputs = r.choice(
            m,
            "arm_inputs",
            version,
            &[
                ("euler", ArmInputs::Euler, 1),
                ("matrix", ArmInputs::Matrix, 4),
                ("no_rotation", ArmInputs::NoRotation, 4),
                ("matrix_centred", ArmInputs::MatrixCentred, 6),
            ],
            "expected 'euler', 'matrix', 'no_rotation' or 'matrix_centred'",
        )?;
        let upsample = r.choice(
            &v,
            "upsample",
            version,
            &[
                ("hold", Upsample::Hold, 1),
                ("nearest", Upsample::Nearest, 4),
            ],
            "expected 'hold' or 'nearest'",
        )?;
        let model = ModelConfig {
            variant,
            num_classes: r.usize(m, "num_classes")?,
            causal: r.bool(m, "causal")?,
            // Format 2 added it: an older file that holds it was not written by a tool that knew it.
            zero_delay: match (version, m.get("zero_delay")) {
                (2.., _) => r.bool(m, "zero_delay")?,
                (_, None) => false,
                (_, Some(_)) => {
                    return Err(r.err(format!(
                        "'zero_delay' needs format version 2; this file is version {version}"
                    )))
                }
            },
            arm_lstm,
            arm_inputs,
            input_mode,
            feature_dim: r.usize(m, "feature_dim")?,
            arm_dim: r.usize(m, "arm_dim")?,
            hidden: r.usize(m, "hidden")?,
            kernel: r.usize(m, "kernel")?,
            encoder: r.usizes(m, "encoder")?,
            decoder: r.usizes(m, "decoder")?,
            gcn_layers: r.usize(m, "gcn_layers")?,
            num_bases: r.usize(m, "num_bases")?,
            resnet_width: r.usize(m, "resnet_width")?,
            image_size: r.usize(m, "image_size")?,
        };
        // Version 5 added ensembles: offline features-mode models only, whose members' runs
        // are recorded one after another into one inference.
        let members = r.usize_since(&v, "members", version, 5, 1)?;
        // Version 7 added the merge of short segments: it needs the whole trial's labels, so
        // offline models only.
        let min_segment = r.usize_since(&v, "min_segment", version, 7, 0)?;
        // Version 8 added test-time speeds.
        let speeds = match v.get("speeds") {
            None => vec![1.0],
            Some(_) if version < 8 => {
                return Err(r.err(format!(
                    "'speeds' needs format version 8; this file is version {version}"
                )))
            }
            Some(x) => x
                .as_array()
                .and_then(|a| a.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
                .ok_or_else(|| r.err("'speeds' must be a list of numbers".into()))?,
        };
        if min_segment > 1 && model.causal {
            return Err(r.err(
                "min_segment relabels a segment after later samples have come, so it applies to offline models only; this one is causal"
                    .into(),
            ));
        }
        if upsample == Upsample::Nearest && model.causal {
            return Err(r.err(
                "upsample 'nearest' waits for the next sample, so it applies to offline models only; this one is causal"
                    .into(),
            ));
        }
        if model.zero_delay && !model.causal {
            return Err(r.err("zero_delay applies to causal models only".into()));
        }
        if model.arm_inputs == ArmInputs::MatrixCentred && model.causal {
            return Err(r.err(
                "arm_inputs 'matrix_centred' subtracts the trial's mean pose, so it applies to offline models only; this one is causal"
                    .into(),
            ));
        }
        if model.encoder.len() != model.decoder.len() {
            return Err(r.err("encoder and decoder need the same number of levels".into()));
        }
        if model.decoder.last() != Some(&model.hidden) {
            return Err(r.err(format!(
                "inconsistent dims: decoder {:?} must end in hidden {}",
                model.decoder, model.hidden
            )));
        }
        if variant.relations() > 0 && model.gcn_layers == 0 {
            return Err(r.err(format!(
                "variant {} needs at least one graph layer (gcn_layers)",
                variant.name()
            )));
        }
        if model.arm_dim != arm_inputs.width() {
            return Err(r.err(format!(
                "arm_dim {} does not match arm_inputs '{}', which has {} per arm",
                model.arm_dim,
                arm_inputs.name(),
                arm_inputs.width()
            )));
        }
        let gestures: Vec<String> = r
            .get(&v, "gestures")?
            .as_array()
            .ok_or_else(|| r.err("'gestures' must be a list".into()))?
            .iter()
            .map(|g| {
                g.as_str()
                    .map(String::from)
                    .ok_or_else(|| r.err("'gestures' must hold strings".into()))
            })
            .collect::<Result<_>>()?;
        // The count first: the checks below walk every name, and a header may list millions.
        if gestures.len() != model.num_classes {
            return Err(r.err(format!(
                "{} gesture names for {} classes",
                gestures.len(),
                model.num_classes
            )));
        }
        let mut seen = std::collections::HashSet::new();
        for (i, g) in gestures.iter().enumerate() {
            if g.is_empty() || g.chars().count() > MAX_GESTURE_NAME || !g.chars().all(gesture_char)
            {
                return Err(r.err(format!(
                    "gesture name {} '{}' must be 1 to {MAX_GESTURE_NAME} letters, digits or \
                     punctuation (no spaces, commas or double quotes)",
                    i + 1,
                    shown(g)
                )));
            }
            if !seen.insert(g) {
                return Err(r.err(format!("gesture '{g}' is listed twice")));
            }
        }
        let normalisation = match v.get("normalisation") {
            None | Some(Value::Null) => None,
            Some(n) => Some(Normalisation {
                left_mean: r.floats(n, "left_mean", model.arm_dim)?,
                left_std: r.floats(n, "left_std", model.arm_dim)?,
                right_mean: r.floats(n, "right_mean", model.arm_dim)?,
                right_std: r.floats(n, "right_std", model.arm_dim)?,
            }),
        };
        if variant.uses_kinematics() && normalisation.is_none() {
            return Err(r.err("a kinematic model needs 'normalisation'".into()));
        }
        if let Some(n) = &normalisation {
            // The training tool writes 1 for a variable of smaller spread; a smaller std would
            // blow ordinary kinematic values up past f32, an error that would blame the
            // kinematics file rather than these weights.
            if n.left_std.iter().chain(&n.right_std).any(|s| *s < MIN_STD) {
                return Err(r.err(format!("normalisation std must be at least {MIN_STD:e}")));
            }
            // A mean far more stds from 0 than any variable's z-scores every ordinary value, 0
            // among them, past what a model was trained on (or past f32): the error would blame
            // every input rather than these weights.
            for (side, mean, std) in [
                ("left", &n.left_mean, &n.left_std),
                ("right", &n.right_mean, &n.right_std),
            ] {
                if let Some(i) =
                    (0..mean.len()).find(|&i| (mean[i] / std[i]).abs() > MAX_MEAN_IN_STDS)
                {
                    return Err(r.err(format!(
                        "normalisation {side}_mean[{i}] {:e} is {:e} of its std {:e} from 0: at most {MAX_MEAN_IN_STDS:e} \
                         (these weights would z-score every kinematic value past any the model was trained on)",
                        mean[i],
                        (mean[i] / std[i]).abs(),
                        std[i]
                    )));
                }
            }
        }
        let kin = r.get(&v, "kinematics")?;
        let meta = WeightsMeta {
            model,
            gestures,
            normalisation,
            sample_rate_hz: r.f64(&v, "sample_rate_hz")?,
            source_rate_hz: r.f64(&v, "source_rate_hz")?,
            feature_rate_hz: match v.get("feature_rate_hz") {
                Some(_) => r.f64(&v, "feature_rate_hz")?,
                None => r.f64(&v, "sample_rate_hz")?,
            },
            upsample,
            members,
            min_segment,
            speeds,
            kin_columns: r.usize(kin, "columns_total")?,
            left_first_column: r.usize(kin, "left_first_column")?,
            right_first_column: r.usize(kin, "right_first_column")?,
            time_multiple: r.usize(&v, "time_multiple")?,
            trained_on: v
                .get("trained_on")
                .and_then(|t| t.as_str())
                .map(String::from),
            features_split: v
                .get("features")
                .and_then(|t| t.as_str())
                .and_then(|s| s.strip_prefix("split_"))
                .and_then(|k| k.parse().ok()),
        };
        if let Some(m) = meta.members_problem() {
            return Err(r.err(m));
        }
        // Ranges bound both terms, so these sums cannot overflow.
        if meta.left_first_column + 19 > meta.kin_columns
            || meta.right_first_column + 19 > meta.kin_columns
        {
            return Err(r.err(format!(
                "kinematic columns outside the row: each arm's 19 columns from {} and {} in a row of {}",
                meta.left_first_column, meta.right_first_column, meta.kin_columns
            )));
        }
        let (sample, source) = (meta.sample_rate_hz, meta.source_rate_hz);
        let stride = source / sample;
        // A ratio of rates that is a whole number, to rounding.
        let whole = |x: f64| (x - x.round()).abs() <= 1e-6 * x;
        let rates_ok = sample.is_finite()
            && (MIN_SAMPLE_RATE_HZ..=MAX_SAMPLE_RATE_HZ).contains(&sample)
            && source.is_finite()
            && (1.0..=MAX_SAMPLE_STRIDE).contains(&stride)
            && whole(stride);
        if !rates_ok {
            return Err(r.err(format!(
                "sample_rate_hz {sample:?} and source_rate_hz {source:?}: the sample rate must be \
                 {MIN_SAMPLE_RATE_HZ} to {MAX_SAMPLE_RATE_HZ} Hz and the source rate a whole \
                 multiple of it, at most {MAX_SAMPLE_STRIDE} times"
            )));
        }
        let feature = meta.feature_rate_hz;
        let (per_row, rows) = (source / feature, feature / sample);
        if !(feature.is_finite() && per_row >= 1.0 && rows >= 1.0 && whole(per_row) && whole(rows))
        {
            return Err(r.err(format!(
                "feature_rate_hz {feature:?}: it must lie from the sample rate ({sample} Hz) to the \
                 source rate ({source} Hz), a whole multiple of the one and a whole divisor of \
                 the other"
            )));
        }
        // After the rates: whether a speed can run depends on the rows between samples.
        if let Some(m) = meta.speeds_problem() {
            return Err(r.err(m));
        }
        let levels = meta.model.encoder.len();
        if meta.time_multiple != 1 << levels {
            return Err(r.err(format!(
                "time_multiple {} does not match {levels} pooling levels",
                meta.time_multiple
            )));
        }
        Ok(meta)
    }

    /// What is wrong with `members` for this model, if anything: files hold one model or an
    /// ensemble of offline features-mode models (checked at parse, and again by a session for
    /// metadata built by hand).
    pub fn members_problem(&self) -> Option<String> {
        let m = &self.model;
        match self.members {
            0 => Some("0 members: a file holds one model, or an ensemble of offline models taking features".into()),
            1 => None,
            k if m.causal || m.input_mode == InputMode::Frames => Some(format!(
                "an ensemble ({k} members) must be an offline model taking features; this one is {}",
                if m.causal { "causal" } else { "in frames mode" }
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
