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
use mrgnet::model::stream::{Final, Sample, Stream};
use mrgnet::model::{Outputs, Session, Weights};
use mrgnet::report::{predict_async, Prediction};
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

/// A session over `weights` (a training-tool safetensors file) on the page's device. A model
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
    Session::new(device().await?, &w).map_err(js)
}

thread_local! {
    /// The page's one device, shared by the offline and the live model.
    static DEVICE: RefCell<Option<Context>> = const { RefCell::new(None) };
}

/// The page's device, created by the first model that loads.
async fn device() -> Result<Context, JsError> {
    if let Some(ctx) = DEVICE.with(|d| d.borrow().clone()) {
        return Ok(ctx);
    }
    let ctx = Context::new_async(&ContextOptions::default())
        .await
        .map_err(js)?;
    // Another load may have made one meanwhile: keep the first, so there is only ever one.
    Ok(DEVICE.with(|d| d.borrow_mut().get_or_insert(ctx).clone()))
}

/// A trial from the page's files (each a name and its bytes), as `meta`'s model takes it, and
/// its name. As in `mrgnet predict`: `trial`, where given, is the name and the tensor to take
/// from a split features file; without it a features file of one tensor is taken whole, and
/// the trial is named after the kinematics file (else the features file). Each model needs only
/// its own inputs: the kinematics are read only for a model that uses them, and a model without
/// video runs on kinematics alone, placed as `mrgnet predict --kinematics` places them; features
/// given to it place the samples, as a data folder's trial. Each file is refused past the input
/// cap, and the transcription is read as the CLI reads it (gzip or text, UTF-8), errors naming
/// its file. `model` says which model a missing input is missing for ("this", "the live").
fn trial_of(
    trial: Option<&str>,
    kinematics: Option<(&str, Vec<u8>)>,
    features: Option<(&str, &[u8])>,
    transcription: Option<(String, Vec<u8>)>,
    meta: &WeightsMeta,
    model: &str,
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
                "'{name}': {model} {} model needs the robot's kinematics: choose a kinematics file",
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
                "'{name}': {model} {} model needs video features: choose a features file",
                variant.name()
            )))
        }
    };
    Ok((name, t.map_err(js)?))
}

/// What the page is told of a loaded model, offline or live: its variant, which inputs it
/// takes (`uses_video`, `uses_kinematics`), its gestures, sample rate and the features split
/// the weights were trained with, and the source (30 Hz) rate.
fn model_info(meta: &WeightsMeta) -> serde_json::Value {
    serde_json::json!({
        "variant": meta.model.variant.name(),
        "uses_video": meta.model.variant.uses_video(),
        "uses_kinematics": meta.model.variant.uses_kinematics(),
        "gestures": meta.gestures,
        "sample_rate_hz": meta.sample_rate_hz,
        "source_rate_hz": meta.source_rate_hz,
        "features_split": meta.features_split,
        "delays": meta.delays.iter().map(|f| serde_json::json!({
            "seconds": f.seconds, "lookahead": f.lookahead, "window": f.window, "margin": f.margin,
        })).collect::<Vec<_>>(),
    })
}

/// Create the device and upload `weights`, in place of the model loaded before (which stays
/// where this fails). Returns `model_info`'s object and the adapter, how many models it holds
/// (an ensemble's members), the shortest segment it keeps (`min_segment`, 0 for none), the
/// speeds each runs at (`speeds`) and what it was trained on.
#[wasm_bindgen]
pub async fn load_weights(name: String, weights: Vec<u8>) -> Result<JsValue, JsError> {
    let session = new_session(&name, &weights).await?;
    let mut info = model_info(&session.meta);
    info["adapter"] = session.ctx().adapter.label().into();
    info["selection"] = session.ctx().selection.clone().into();
    info["members"] = session.meta.members.into();
    info["min_segment"] = session.meta.min_segment.into();
    info["speeds"] = serde_json::json!(session.meta.speeds);
    info["trained_on"] = serde_json::json!(session.meta.trained_on);
    info["devices"] = mrgnet::gpu::context::devices_created().into();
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
        "this",
    )?;
    let p = predict_async(&session, &t).await.map_err(js)?;
    prediction_js(&session, &trial, &weights_name, &p)
}

/// What `mrgnet predict` writes to predictions.json, as the page takes it. The page draws the
/// ground truth above the prediction: the per-row labels go too, and the rows' rate (every
/// feature row for `upsample: nearest`, else the model's samples).
fn prediction_js(
    session: &Session,
    trial: &str,
    weights_name: &str,
    p: &Prediction,
) -> Result<JsValue, JsError> {
    let mut v = predictions_value(
        trial,
        weights_name,
        &session.ctx().adapter.label(),
        &p.outputs,
        &p.frames,
        &session.meta.gestures,
        &p.segments,
        p.metrics.as_ref(),
    );
    v["truth"] = serde_json::json!(p.truth);
    v["rate_hz"] = serde_json::json!(p.rate_hz);
    v["source_rate_hz"] = serde_json::json!(session.meta.source_rate_hz);
    to_js(&v)
}

/// A live replay: the session of a causal model (and its file's name), its stream, the trial,
/// how many of its samples are pushed, and the labels final so far.
struct Live {
    /// Which replay this is: a step that ends after a new replay started gives its stream back
    /// only to its own.
    id: u32,
    session: Rc<Session>,
    weights_name: String,
    stream: Option<Stream>,
    trial: Trial,
    samples: usize,
    finals: Vec<Final>,
}

thread_local! {
    static LIVE_SESSION: RefCell<Option<(Rc<Session>, String)>> = const { RefCell::new(None) };
    static LIVE: RefCell<Option<Live>> = const { RefCell::new(None) };
}

/// Load the weights of a causal model for live mode (its own device), in place of the live
/// model before (which stays where this fails). Returns `model_info`'s object and the
/// `decision_delay`: how many samples after its own a label waits for (0 at zero delay).
#[wasm_bindgen]
pub async fn load_live_weights(name: String, weights: Vec<u8>) -> Result<JsValue, JsError> {
    let session = new_session(&name, &weights).await?;
    // Refused here, not at the first sample, if the model cannot stream.
    let stream = session.stream().map_err(js)?;
    let mut info = model_info(&session.meta);
    info["decision_delay"] = stream.decision_delay().into();
    info["devices"] = mrgnet::gpu::context::devices_created().into();
    LIVE_SESSION.with(|s| *s.borrow_mut() = Some((Rc::new(session), name)));
    // A replay of the model before would hold its device until the next start.
    LIVE.with(|l| *l.borrow_mut() = None);
    to_js(&info)
}

/// Prepare a live replay of one trial (the same files as `run_trial`), samples 0 to `limit`
/// (all without one), with a latency budget of `delay` seconds (the model's first filter
/// without one). Returns the trial's name, the sample count, the ground truth, the gestures,
/// and the delay taken (`delay_s`, `lookahead` in samples: how long a label waits).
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
    delay: Option<f64>,
) -> Result<JsValue, JsError> {
    let (session, weights_name) = LIVE_SESSION
        .with(|s| s.borrow().clone())
        .ok_or_else(|| JsError::new("load live weights first"))?;
    let meta = &session.meta;
    let (trial, t) = trial_of(
        trial.as_deref(),
        kinematics_name.as_deref().zip(kinematics),
        features_name.as_deref().zip(features.as_deref()),
        transcription_name.zip(transcription),
        meta,
        "the live",
    )?;
    let samples = limit.unwrap_or(t.inputs.t).min(t.inputs.t);
    let stream = match delay {
        Some(d) => session.stream_with_delay(d),
        None => session.stream(),
    }
    .map_err(js)?;
    let filter = stream.delay_filter().copied();
    let info = serde_json::json!({
        "trial": trial,
        "samples": samples,
        "truth": t.truth.as_ref().map(|v| &v[..samples]),
        "gestures": meta.gestures,
        "delay_s": filter.map_or(0.0, |f| f.seconds),
        "lookahead": filter.map_or(0, |f| f.lookahead),
    });
    LIVE.with(|l| {
        let mut l = l.borrow_mut();
        let id = l.as_ref().map_or(0, |old| old.id.wrapping_add(1));
        *l = Some(Live {
            id,
            session,
            weights_name,
            stream: Some(stream),
            trial: t,
            samples,
            finals: Vec::new(),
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
        // Owned, so that no borrow of LIVE is held across the push's await.
        let sample = (t < live.samples).then(|| {
            let x = Sample::of(&live.trial.inputs, t);
            let own = |v: Option<&[f32]>| v.map(<[f32]>::to_vec);
            (own(x.video), own(x.left), own(x.right))
        });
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
    let (result, finals) = match finals {
        None => (Ok(JsValue::NULL), Vec::new()),
        Some(Ok(finals)) => {
            let v: Vec<_> = finals
                .iter()
                .map(
                    |f| serde_json::json!({"sample": f.sample, "label": f.label, "probs": f.probs}),
                )
                .collect();
            (to_js(&serde_json::json!(v)), finals)
        }
        Some(Err(e)) => (Err(js(e)), Vec::new()),
    };
    LIVE.with(|l| match l.borrow_mut().as_mut() {
        Some(live) if live.id == id => {
            live.stream = Some(stream);
            live.finals.extend(finals);
        }
        _ => {}
    });
    result
}

/// The live replay's result once its stream has ended (`live_step` gave null): what
/// `run_trial` returns, from the stream's final labels (as `mrgnet stream --out` writes them),
/// with the segments and, given a transcription, the metrics. Null for a replay stopped before
/// the trial's end (`limit`): its segments and metrics would be of part of a trial.
#[wasm_bindgen]
pub fn live_result() -> Result<JsValue, JsError> {
    LIVE.with(|l| {
        let l = l.borrow();
        let live = l
            .as_ref()
            .ok_or_else(|| JsError::new("start a live replay first"))?;
        if !live.stream.as_ref().is_some_and(Stream::is_finished) {
            return Err(JsError::new("the live replay has not ended yet"));
        }
        if live.samples < live.trial.inputs.t {
            return Ok(JsValue::NULL);
        }
        let classes = live.session.meta.model.num_classes;
        let outputs = Outputs::from_finals(&live.finals, classes);
        let p = Prediction::from_outputs(&live.session, &live.trial, outputs).map_err(js)?;
        prediction_js(&live.session, &live.trial.name, &live.weights_name, &p)
    })
}
