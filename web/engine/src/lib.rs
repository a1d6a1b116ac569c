//! The engine in a web page: load weights, then run trials, all through the `mrgnet` library
//! (same model code, same WGSL kernels) on the browser's WebGPU adapter. Results cross to
//! JavaScript as plain objects.

use std::cell::RefCell;
use std::rc::Rc;

use mrgnet::config::{InputMode, WeightsMeta};
use mrgnet::io::features::features_from_bytes;
use mrgnet::io::jigsaws::{trial_from_kinematics, trial_from_parts, trial_named_after, Trial};
use mrgnet::io::kinematics::{decode_text, parse_kinematics};
use mrgnet::io::outputs::predictions_value;
use mrgnet::io::read::{check_len, max_input_bytes};
use mrgnet::io::transcription::parse_transcription;
use mrgnet::model::stream::{Sample, Stream};
use mrgnet::model::{Session, Weights};
use mrgnet::report::predict_async;
use mrgnet::{Context, ContextOptions};
use wasm_bindgen::prelude::*;

thread_local! {
    static SESSION: RefCell<Option<(Rc<Session>, String)>> = const { RefCell::new(None) };
}

/// A panic (a bug: bad input is an error, not a panic) stops the module for good; the hook puts
/// its message in the console, where a report can quote it, and the page says to reload.
#[wasm_bindgen(start)]
fn start() {
    console_error_panic_hook::set_once();
}

fn js(e: mrgnet::Error) -> JsError {
    JsError::new(&e.to_string())
}

/// A JSON value as a JavaScript object (maps become objects, not `Map`s).
fn to_js(v: &serde_json::Value) -> Result<JsValue, JsError> {
    use serde::Serialize;
    v.serialize(&serde_wasm_bindgen::Serializer::json_compatible())
        .map_err(|e| JsError::new(&e.to_string()))
}

/// The most MiB of one input file the page takes (the engine's input cap), for the page to
/// check a file's size before reading it.
#[wasm_bindgen]
pub fn max_input_mib() -> f64 {
    (max_input_bytes() >> 20) as f64
}

/// A session over `weights` (a training-tool safetensors file) on a device of its own. A model
/// that reads video frames is refused here, not at its first trial: the page gives features.
async fn new_session(name: &str, weights: &[u8]) -> Result<Session, JsError> {
    check_len(name, weights.len()).map_err(js)?;
    let w = Weights::from_bytes(name, weights).map_err(js)?;
    let m = &w.meta.model;
    if m.input_mode == InputMode::Frames && m.variant.uses_video() {
        return Err(JsError::new(&format!(
            "{name}: a frames-mode model (it runs ResNet-18 on video frames); the page gives \
             models video features. Run it with `mrgnet predict --frames DIR`"
        )));
    }
    let ctx = Context::new_async(&ContextOptions::default())
        .await
        .map_err(js)?;
    Session::new(ctx, &w).map_err(js)
}

/// A trial from the page's files (each a name and its bytes), as `meta`'s model takes it, and
/// its name. As in `mrgnet predict`: `trial`, where given, is the name and the tensor to take
/// from a split features file; without it a features file of one tensor is taken whole, and
/// the trial is named after the kinematics file (else the features file). Each model needs only
/// its own inputs: the kinematics are read only for a model that uses them, and a model without
/// video runs on kinematics alone, placed as `mrgnet predict --kinematics` places them; features
/// given to it place the samples, as a data folder's trial. Each file is refused past the input
/// cap, and the transcription is read as the CLI reads it (gzip or text, UTF-8), errors naming
/// its file.
fn trial_of(
    trial: Option<&str>,
    kinematics: Option<(&str, Vec<u8>)>,
    features: Option<(&str, &[u8])>,
    transcription: Option<(String, Vec<u8>)>,
    meta: &WeightsMeta,
) -> Result<(String, Trial), JsError> {
    let variant = meta.model.variant;
    let file = kinematics.as_ref().map(|k| k.0).or(features.map(|f| f.0));
    let name = match (trial, file) {
        (Some(t), _) => t.to_string(),
        (None, Some(f)) => trial_named_after(f),
        (None, None) => return Err(JsError::new("choose the trial's input files")),
    };
    let kin = match kinematics {
        Some((file, bytes)) if variant.uses_kinematics() => {
            check_len(file, bytes.len()).map_err(js)?;
            let text = decode_text(file, bytes).map_err(js)?;
            Some(parse_kinematics(file, &text, meta.kin_columns).map_err(js)?)
        }
        None if variant.uses_kinematics() => {
            return Err(JsError::new(&format!(
                "'{name}': this {} model needs the robot's kinematics: choose a kinematics file",
                variant.name()
            )))
        }
        _ => None,
    };
    let truth = match transcription {
        Some((file, bytes)) => {
            check_len(&file, bytes.len()).map_err(js)?;
            let text = decode_text(&file, bytes).map_err(js)?;
            let segs = parse_transcription(&file, &text).map_err(js)?;
            Some((file, segs))
        }
        None => None,
    };
    let t = match (features, &kin) {
        (Some((file, bytes)), _) => {
            check_len(file, bytes.len()).map_err(js)?;
            let feats = features_from_bytes(file, bytes, trial).map_err(js)?;
            trial_from_parts(&name, feats, kin.as_ref(), truth, meta)
        }
        (None, Some(k)) if !variant.uses_video() => trial_from_kinematics(&name, k, truth, meta),
        (None, _) => {
            return Err(JsError::new(&format!(
                "'{name}': this {} model needs video features: choose a features file",
                variant.name()
            )))
        }
    };
    Ok((name, t.map_err(js)?))
}

/// Create the device and upload `weights`, in place of the model loaded before (which stays
/// where this fails). Returns an object: adapter, gestures, variant, which inputs it takes
/// (`uses_video`, `uses_kinematics`), how many models it holds (an ensemble's members), the
/// shortest segment it keeps (`min_segment`, 0 for none), the speeds each runs at (`speeds`),
/// the features split the weights were trained with, the sample and source rates.
#[wasm_bindgen]
pub async fn load_weights(name: String, weights: Vec<u8>) -> Result<JsValue, JsError> {
    let session = new_session(&name, &weights).await?;
    let info = serde_json::json!({
        "adapter": session.ctx().adapter.label(),
        "selection": session.ctx().selection,
        "gestures": session.meta.gestures,
        "variant": session.meta.model.variant.name(),
        "uses_video": session.meta.model.variant.uses_video(),
        "uses_kinematics": session.meta.model.variant.uses_kinematics(),
        "members": session.meta.members,
        "min_segment": session.meta.min_segment,
        "speeds": session.meta.speeds,
        "features_split": session.meta.features_split,
        "trained_on": session.meta.trained_on,
        "sample_rate_hz": session.meta.sample_rate_hz,
        "source_rate_hz": session.meta.source_rate_hz,
    });
    SESSION.with(|s| *s.borrow_mut() = Some((Rc::new(session), name)));
    to_js(&info)
}

/// Run one trial: a JIGSAWS kinematics file (text or gzip), a features file (split layout,
/// with `trial` naming its tensor, or one `[T, D]` tensor), each where the model takes it, and
/// optionally the transcription file. Returns what `mrgnet predict` writes to predictions.json
/// (with `metrics` when a transcription is given), plus `truth`. Runs that overlap take turns.
#[wasm_bindgen]
pub async fn run_trial(
    trial: Option<String>,
    kinematics_name: Option<String>,
    kinematics: Option<Vec<u8>>,
    features_name: Option<String>,
    features: Option<Vec<u8>>,
    transcription_name: Option<String>,
    transcription: Option<Vec<u8>>,
) -> Result<JsValue, JsError> {
    let (session, weights_name) = SESSION
        .with(|s| s.borrow().clone())
        .ok_or_else(|| JsError::new("load weights first"))?;
    let meta = &session.meta;
    let (trial, t) = trial_of(
        trial.as_deref(),
        kinematics_name.as_deref().zip(kinematics),
        features_name.as_deref().zip(features.as_deref()),
        transcription_name.zip(transcription),
        meta,
    )?;
    let p = predict_async(&session, &t).await.map_err(js)?;
    let adapter = session.ctx().adapter.label();
    let mut v = predictions_value(
        &trial,
        &weights_name,
        &adapter,
        &p.outputs,
        &p.frames,
        &meta.gestures,
        &p.segments,
        p.metrics.as_ref(),
    );
    // The page draws the ground truth above the prediction: send the per-row labels too, and
    // the rows' rate (every feature row for `upsample: nearest`, else the model's samples).
    v["truth"] = serde_json::json!(p.truth);
    v["rate_hz"] = serde_json::json!(p.rate_hz);
    to_js(&v)
}

/// A live replay: the session of a causal model, its stream, the trial's inputs.
struct Live {
    /// Which replay this is: a step that ends after a new replay started gives its stream back
    /// only to its own.
    id: u32,
    session: Rc<Session>,
    stream: Option<Stream>,
    inputs: mrgnet::trial::Inputs,
}

thread_local! {
    static LIVE_SESSION: RefCell<Option<Rc<Session>>> = const { RefCell::new(None) };
    static LIVE: RefCell<Option<Live>> = const { RefCell::new(None) };
}

/// Load the weights of a causal model for live mode (its own device). Returns its variant, the
/// inputs it takes, its gestures, sample rate and features split.
#[wasm_bindgen]
pub async fn load_live_weights(name: String, weights: Vec<u8>) -> Result<JsValue, JsError> {
    let session = new_session(&name, &weights).await?;
    // Refused here, not at the first sample, if the model cannot stream.
    session.stream().map_err(js)?;
    let info = serde_json::json!({
        "variant": session.meta.model.variant.name(),
        "uses_video": session.meta.model.variant.uses_video(),
        "uses_kinematics": session.meta.model.variant.uses_kinematics(),
        "gestures": session.meta.gestures,
        "sample_rate_hz": session.meta.sample_rate_hz,
        "features_split": session.meta.features_split,
    });
    LIVE_SESSION.with(|s| *s.borrow_mut() = Some(Rc::new(session)));
    to_js(&info)
}

/// Prepare a live replay of one trial (the same files as `run_trial`), samples 0 to `limit`
/// (all without one). Returns the trial's name, the sample count, the ground truth and the
/// gestures.
#[wasm_bindgen]
#[allow(clippy::too_many_arguments)] // the page's files, each a name and its bytes
pub fn live_start(
    trial: Option<String>,
    kinematics_name: Option<String>,
    kinematics: Option<Vec<u8>>,
    features_name: Option<String>,
    features: Option<Vec<u8>>,
    transcription_name: Option<String>,
    transcription: Option<Vec<u8>>,
    limit: Option<usize>,
) -> Result<JsValue, JsError> {
    let session = LIVE_SESSION
        .with(|s| s.borrow().clone())
        .ok_or_else(|| JsError::new("load live weights first"))?;
    let meta = &session.meta;
    let (trial, t) = trial_of(
        trial.as_deref(),
        kinematics_name.as_deref().zip(kinematics),
        features_name.as_deref().zip(features.as_deref()),
        transcription_name.zip(transcription),
        meta,
    )?;
    let samples = limit.unwrap_or(t.inputs.t).min(t.inputs.t);
    let info = serde_json::json!({
        "trial": trial,
        "samples": samples,
        "frames": &t.frames[..samples],
        "truth": t.truth.as_ref().map(|v| &v[..samples]),
        "gestures": meta.gestures,
    });
    let mut inputs = t.inputs;
    inputs.t = samples;
    let stream = session.stream().map_err(js)?;
    LIVE.with(|l| {
        let mut l = l.borrow_mut();
        let id = l.as_ref().map_or(0, |old| old.id.wrapping_add(1));
        *l = Some(Live {
            id,
            session,
            stream: Some(stream),
            inputs,
        })
    });
    to_js(&info)
}

/// Push the next sample of the live replay. Returns `{sample, label, probs}` for each label
/// that became final (one per sample at zero delay; a delayed model's group at its last
/// sample, else none), then once every sample has been pushed the labels still owed (none at
/// zero delay), then null. A second call while one is running is an error, not a deadlock.
#[wasm_bindgen]
pub async fn live_step() -> Result<JsValue, JsError> {
    let (id, session, mut stream, sample) = LIVE.with(|l| {
        let mut l = l.borrow_mut();
        let live = l
            .as_mut()
            .ok_or_else(|| JsError::new("start a live replay first"))?;
        let stream = live
            .stream
            .take()
            .ok_or_else(|| JsError::new("a live step is already running"))?;
        let t = stream.samples();
        let x = &live.inputs;
        let cfg = &live.session.meta.model;
        let (a, d) = (cfg.arm_dim, cfg.feature_dim);
        let part =
            |v: &Option<Vec<f32>>, n: usize| v.as_ref().map(|v| v[t * n..(t + 1) * n].to_vec());
        let video = match &x.video {
            Some(mrgnet::trial::Video::Features(f)) if t < x.t => {
                Some(f[t * d..(t + 1) * d].to_vec())
            }
            _ => None,
        };
        let sample = (t < x.t).then(|| (video, part(&x.left, a), part(&x.right, a)));
        Ok::<_, JsError>((live.id, live.session.clone(), stream, sample))
    })?;
    let finals = match &sample {
        // Every sample pushed: a delayed model's last, partial group, once.
        None if stream.is_finished() => None,
        None => Some(stream.finish_async(&session).await),
        Some((v, l, r)) => {
            let x = Sample {
                video: v.as_deref(),
                left: l.as_deref(),
                right: r.as_deref(),
            };
            Some(stream.push_async(&session, &x).await)
        }
    };
    let result = match finals {
        None => Ok(JsValue::NULL),
        Some(Ok(finals)) => {
            let v: Vec<_> = finals
                .iter()
                .map(
                    |f| serde_json::json!({"sample": f.sample, "label": f.label, "probs": f.probs}),
                )
                .collect();
            to_js(&serde_json::json!(v))
        }
        Some(Err(e)) => Err(js(e)),
    };
    LIVE.with(|l| match l.borrow_mut().as_mut() {
        Some(live) if live.id == id => live.stream = Some(stream),
        _ => {}
    });
    result
}
