//! The `mrgnet` binary as a user runs it.

#[path = "../common/mod.rs"]
mod common;

use std::process::Command;

fn mrgnet(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .args(args)
        .env_remove("MRGNET_ADAPTER")
        .env_remove("MRGNET_BACKEND")
        .output()
        .expect("run mrgnet");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// Runs mrgnet, which must fail with a message holding each of `says`.
fn refused(args: &[&str], says: &[&str]) {
    let (ok, _, stderr) = mrgnet(args);
    assert!(!ok, "{args:?} did not fail");
    for s in says {
        assert!(stderr.contains(s), "missing '{s}' in:\n{stderr}");
    }
}

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn data() -> std::path::PathBuf {
    root().join("../shared/jigsaws")
}

const GOLDEN_WEIGHTS: &str = "tests/fixtures/features_mrgnet_seed0.weights.safetensors";

/// Whether the JIGSAWS data is there. A developer without it gets the data tests skipped;
/// CI (`CI` set) must have it, so there a missing folder fails the test instead.
fn has_data() -> bool {
    let ok = data().join("Suturing/transcriptions").is_dir();
    if !ok {
        let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false");
        assert!(
            !ci,
            "CI is set but there is no JIGSAWS data at {}",
            data().display()
        );
        eprintln!("skipped: no JIGSAWS data at {}", data().display());
    }
    ok
}

/// Trial C001's kinematics and transcription in the data folder, and a fresh output folder
/// named by `tag` for one test.
struct C001 {
    kinematics: std::path::PathBuf,
    transcription: std::path::PathBuf,
    out: std::path::PathBuf,
}

fn c001(tag: &str) -> C001 {
    let s = data().join("Suturing");
    C001 {
        kinematics: s.join("kinematics/AllGestures/Suturing_C001.txt.gz"),
        transcription: s.join("transcriptions/Suturing_C001.txt"),
        out: std::env::temp_dir().join(format!("mrgnet-{tag}-{}", std::process::id())),
    }
}

/// `mrgnet predict` of Suturing_C001 from the data folder with `weights` into `out`; its stdout.
fn predict_c001(weights: &std::path::Path, out: &std::path::Path) -> String {
    let (ok, stdout, stderr) = mrgnet(&[
        "predict",
        "--weights",
        weights.to_str().unwrap(),
        "--trial",
        "Suturing_C001",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    stdout
}

const STREAM_WEIGHTS: &str = "tests/fixtures/features_pure_kin_zero_delay.weights.safetensors";

/// The first `n` rows of C001's kinematics, one line each, as a logger would write them.
fn kinematics_lines(n: usize) -> Vec<String> {
    let text = mrgnet::io::read::read_text(&c001("lines").kinematics).unwrap();
    text.lines().take(n).map(String::from).collect()
}

fn stream_stdin(input: &str) -> (bool, String, String) {
    stream_stdin_with(STREAM_WEIGHTS, input)
}

fn stream_stdin_with(weights: &str, input: &str) -> (bool, String, String) {
    let w = root().join(weights);
    let args = ["stream", "--stdin", "--weights", w.to_str().unwrap()];
    common::mrgnet_with_input(&args, input.as_bytes())
}

mod basics;
mod predict;
mod stream;
