//! `WeightsMeta::parse`: the metadata's JSON read and checked field by field, each error
//! naming the file and field.

use serde_json::Value;

use super::*;
use crate::error::{shown, Error, Result};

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
        // Parsing builds the whole document: a list of a million objects would take gigabytes
        // before any of its checks could refuse it.
        if json.len() > MAX_METADATA_BYTES {
            return Err(r.err(format!(
                "{} MiB of JSON, more than any model's needs (at most {} MiB)",
                json.len() >> 20,
                MAX_METADATA_BYTES >> 20
            )));
        }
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
            future: r.usize_since(m, "future", version, 10, 0)?,
        };
        // Version 5 added ensembles of offline features-mode models, whose members' runs are
        // recorded one after another into one inference; version 11 those of zero-delay ones,
        // whose members also stream side by side.
        let members = r.usize_since(&v, "members", version, 5, 1)?;
        if members > 1 && model.causal && model.zero_delay && version < 11 {
            return Err(r.err(format!(
                "'members' {members} of a zero-delay model needs format version 11; this file is version {version}"
            )));
        }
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
        // Version 9 added a live model's delay filters.
        let delays = match v.get("delays") {
            None => Vec::new(),
            Some(_) if version < 9 => {
                return Err(r.err(format!(
                    "'delays' needs format version 9; this file is version {version}"
                )))
            }
            Some(x) => x
                .as_array()
                .ok_or_else(|| r.err("'delays' must be a list of filters".into()))?
                .iter()
                .enumerate()
                .map(|(i, f)| {
                    let bad = || r.err(format!("'delays' {i}: expected {{\"seconds\", \"lookahead\", \"window\", \"margin\"}}, numbers, lookahead and window whole"));
                    let num = |k: &str| f.get(k).and_then(Value::as_f64).ok_or_else(bad);
                    let whole = |k: &str| f.get(k).and_then(Value::as_u64).map(|n| n as usize).ok_or_else(bad);
                    // Version 11 added a window that starts after the sample (negative).
                    let window = match f.get("window").and_then(Value::as_i64) {
                        Some(w) if w < 0 && version < 11 => {
                            return Err(r.err(format!("'delays' {i}: a negative window needs format version 11; this file is version {version}")))
                        }
                        Some(w) if w.unsigned_abs() <= 1 << 20 => w as isize,
                        _ => return Err(bad()),
                    };
                    Ok(crate::config::DelayFilter {
                        seconds: num("seconds")?,
                        lookahead: whole("lookahead")?,
                        window,
                        margin: num("margin")?,
                    })
                })
                .collect::<crate::error::Result<Vec<_>>>()?,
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
        if model.future > 0 && !model.zero_delay {
            return Err(r.err(format!(
                "future {} is a zero-delay model's look-ahead; this model is {}",
                model.future,
                if model.causal {
                    "causal with a delay of its own"
                } else {
                    "offline"
                }
            )));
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
            delays,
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
        if let Some(m) = meta.delays_problem() {
            return Err(r.err(m));
        }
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
}
