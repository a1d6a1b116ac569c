//! Bad inputs get clear errors naming the file, tensor or line: truncated, corrupt or
//! mismatched weights; wrong kinematics; NaN; mismatched lengths; empty inputs.

#[path = "../common/mod.rs"]
mod common;

use std::collections::HashMap;
use std::path::PathBuf;

use common::{ctx, fixture};
use mrgnet::io::features::{read_features, Features};
use mrgnet::io::jigsaws::trial_from_parts;
use mrgnet::io::kinematics::{model_inputs, parse_kinematics};
use mrgnet::model::{Inputs, Session, Video, Weights};
use mrgnet::{Context, ContextOptions};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

use common::Entry;

/// The seed-0 golden weights, edited by `edit`, serialised again.
fn edited(edit: impl FnOnce(&mut Vec<Entry>, &mut HashMap<String, String>)) -> Vec<u8> {
    common::edited_case("features_mrgnet_seed0", edit)
}

/// The error of loading `bytes` as weights: the metadata is checked when the file is read,
/// each tensor when the session takes it.
fn load_err(bytes: &[u8]) -> String {
    let e = match Weights::from_bytes("w.safetensors", bytes) {
        Err(e) => e,
        Ok(w) => Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w)
            .err()
            .expect("must be refused"),
    };
    e.to_string()
}

/// An edit of the golden metadata: `key` set to the JSON `value` at `version` (with
/// `zero_delay`, which versions from 2 have), causal or not.
fn with_key(
    key: &'static str,
    value: &'static str,
    version: u32,
    causal: bool,
) -> impl FnOnce(&mut Vec<Entry>, &mut HashMap<String, String>) {
    move |_, m| {
        let mut v = m["mrgnet"].replace(
            "\"version\": 1",
            &format!("\"{key}\": {value}, \"version\": {version}"),
        );
        v = v.replace(
            "\"variant\": \"mrgnet\",",
            "\"variant\": \"mrgnet\", \"zero_delay\": false,",
        );
        if causal {
            v = v.replace("\"causal\": false", "\"causal\": true");
        }
        m.insert("mrgnet".into(), v);
    }
}

fn session() -> (Session, Weights) {
    let w = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    let _ = ctx();
    (
        Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap(),
        w,
    )
}

/// Features without frame numbers are placed from the transcription's first frame; rows that
/// run on well past its last most likely start earlier, and are refused rather than read
/// against the wrong kinematics and labels. One row past it is dropped, as rounding leaves.
/// `rows` kinematics rows of small values, as text, and parsed.
fn small_kinematics(rows: usize) -> (String, mrgnet::io::kinematics::Kinematics) {
    let text: String = (0..rows)
        .map(|i| vec![format!("{}", i as f64 / 1000.0); 76].join(" ") + "\n")
        .collect();
    let kin = parse_kinematics("k.txt", &text, 76).unwrap();
    (text, kin)
}

/// The transcription the placement tests read: frames 60 to 150.
const FRAMES_60_TO_150: &str = "60 120 G1\n121 150 G2\n";

fn transcribed_60_to_150() -> Option<(String, Vec<mrgnet::io::transcription::Segment>)> {
    let segs = mrgnet::io::transcription::parse_transcription("T.txt", FRAMES_60_TO_150).unwrap();
    Some(("T.txt".to_string(), segs))
}

/// `t` rows of features without frame numbers, as a plain .npy gives them.
fn plain_features(t: usize) -> Features {
    Features {
        path: "f.npy".into(),
        t,
        dim: 128,
        data: vec![0.5; t * 128],
        frames: None,
    }
}

mod coverage;
mod trial_inputs;
mod versions;
mod weights_files;
