//! The engine in a web page: load weights, then run trials, all through the `mrgnet` library
//! (same model code, same WGSL kernels) on the browser's WebGPU adapter. Results cross to
//! JavaScript as plain objects.

use std::cell::RefCell;
use std::rc::Rc;

use mrgnet::io::features::features_from_bytes;
use mrgnet::io::jigsaws::trial_from_parts;
use mrgnet::io::kinematics::{decode_text, parse_kinematics};
use mrgnet::io::outputs::predictions_value;
use mrgnet::io::transcription::parse_transcription;
use mrgnet::model::{Session, Weights};
use mrgnet::report::predict_async;
use mrgnet::{Context, ContextOptions};
use wasm_bindgen::prelude::*;

thread_local! {
    static SESSION: RefCell<Option<(Rc<Session>, String)>> = const { RefCell::new(None) };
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

/// Create the device and upload `weights` (a training-tool safetensors file). Returns an
/// object: adapter, gestures, variant, the features split the weights were trained with.
#[wasm_bindgen]
pub async fn load_weights(name: String, weights: Vec<u8>) -> Result<JsValue, JsError> {
    let w = Weights::from_bytes(&name, &weights).map_err(js)?;
    let ctx = Context::new_async(&ContextOptions::default())
        .await
        .map_err(js)?;
    let session = Session::new(ctx, &w).map_err(js)?;
    let info = serde_json::json!({
        "adapter": session.ctx().adapter.label(),
        "selection": session.ctx().selection,
        "gestures": session.meta.gestures,
        "variant": session.meta.model.variant.name(),
        "features_split": session.meta.features_split,
        "trained_on": session.meta.trained_on,
    });
    SESSION.with(|s| *s.borrow_mut() = Some((Rc::new(session), name)));
    to_js(&info)
}

/// Run one trial: a JIGSAWS kinematics file (text or gzip), a features file (split layout or
/// one `[T, D]` tensor) and optionally the transcription text. Returns what `mrgnet predict`
/// writes to predictions.json (with `metrics` when a transcription is given), plus `truth`.
/// Runs that overlap take turns.
#[wasm_bindgen]
pub async fn run_trial(
    trial: String,
    kinematics_name: String,
    kinematics: Vec<u8>,
    features_name: String,
    features: Vec<u8>,
    transcription: Option<String>,
) -> Result<JsValue, JsError> {
    let (session, weights_name) = SESSION
        .with(|s| s.borrow().clone())
        .ok_or_else(|| JsError::new("load weights first"))?;
    let meta = &session.meta;
    let feats = features_from_bytes(&features_name, &features, Some(&trial)).map_err(js)?;
    let kin = if meta.model.variant.uses_kinematics() {
        let text = decode_text(&kinematics_name, kinematics).map_err(js)?;
        Some(parse_kinematics(&kinematics_name, &text, meta.kin_columns).map_err(js)?)
    } else {
        None
    };
    let truth = match transcription {
        Some(text) => {
            let name = format!("{trial}.txt");
            let segs = parse_transcription(&name, &text).map_err(js)?;
            Some((name, segs))
        }
        None => None,
    };
    let t = trial_from_parts(&trial, feats, kin.as_ref(), truth, meta).map_err(js)?;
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
    // The page draws the ground truth above the prediction: send the per-sample labels too.
    v["truth"] = serde_json::json!(p.truth);
    to_js(&v)
}
