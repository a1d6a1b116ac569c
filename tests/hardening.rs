//! Hostile use of the command line, one test per class of defect: outputs that would overwrite
//! inputs, a reader that closes standard output, two runs into one folder, a live line cut off,
//! metadata errors blamed on the wrong field, unbounded messages, late checks, options that
//! would be ignored.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn data() -> PathBuf {
    root().join("../shared/jigsaws")
}

/// Whether the JIGSAWS data is there; under CI (`CI` set) it must be.
fn has_data() -> bool {
    let ok = data().join("Suturing/transcriptions").is_dir();
    let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false");
    assert!(ok || !ci, "CI is set but there is no JIGSAWS data");
    ok
}

const WEIGHTS: &str = "tests/fixtures/features_mrgnet_seed0.weights.safetensors";
const LIVE_WEIGHTS: &str = "tests/fixtures/features_pure_kin_zero_delay.weights.safetensors";

fn mrgnet(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .args(args)
        .env_remove("MRGNET_ADAPTER")
        .env_remove("MRGNET_BACKEND")
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

fn refused(args: &[&str], says: &[&str]) -> String {
    let (ok, _, stderr) = mrgnet(args);
    assert!(!ok, "{args:?} did not fail");
    for s in says {
        assert!(stderr.contains(s), "missing '{s}' in:\n{stderr}");
    }
    stderr
}

/// A fresh folder for one test.
fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mrgnet-hard-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn an_output_that_would_overwrite_an_input_is_refused_before_any_work() {
    let d = scratch("overwrite");
    let w = d.join("c.safetensors");
    std::fs::copy(root().join(WEIGHTS), &w).unwrap();
    let before = std::fs::read(&w).unwrap();
    // compare's picture and eval's table over the weights, directly and through `..` and a
    // link: refused at once, the weights untouched.
    let via_dots = d.join("sub/../c.safetensors");
    for out in [w.clone(), via_dots] {
        refused(
            &["compare", "--model", s(&w), "--out", s(&out)],
            &["an input of this run"],
        );
        refused(
            &["eval", "--weights", s(&w), "--split", "1", "--csv", s(&out)],
            &["an input of this run"],
        );
    }
    #[cfg(unix)]
    {
        let link = d.join("link.png");
        std::os::unix::fs::symlink(&w, &link).unwrap();
        refused(
            &["compare", "--model", s(&w), "--out", s(&link)],
            &["an input of this run"],
        );
    }
    assert_eq!(std::fs::read(&w).unwrap(), before);
    // The ground truth a prediction is scored against, in the output folder.
    if has_data() {
        let truth = d.join("transcription.txt");
        std::fs::copy(
            data().join("Suturing/transcriptions/Suturing_C001.txt"),
            &truth,
        )
        .unwrap();
        let kept = std::fs::read(&truth).unwrap();
        let k = data().join("Suturing/kinematics/AllGestures/Suturing_C001.txt.gz");
        let f = data().join("Suturing/features/split_2.safetensors");
        let stderr = refused(
            &[
                "predict",
                "--weights",
                s(&w),
                "--kinematics",
                s(&k),
                "--features",
                s(&f),
                "--trial",
                "Suturing_C001",
                "--transcription",
                s(&truth),
                "--out",
                s(&d),
            ],
            &[
                "transcription.txt: an output would be written over",
                "an input of this run",
            ],
        );
        assert!(!stderr.contains("inference"), "{stderr}");
        assert_eq!(std::fs::read(&truth).unwrap(), kept);
        assert!(!d.join("predictions.csv").exists());
        // Nothing is written into the data folder either.
        refused(
            &[
                "demo",
                "--weights",
                s(&w),
                "--out",
                s(&data().join("Suturing/out")),
            ],
            &["which this run reads"],
        );
        assert!(!data().join("Suturing/out").exists());
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Runs mrgnet with its standard output closed before it writes anything, as `| head -0`
/// would: it must end as it would have, without a panic.
fn with_closed_stdout(args: &[&str]) -> (bool, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{args:?}:\n{stderr}");
    (o.status.success(), stderr)
}

#[test]
fn a_closed_stdout_ends_the_output_not_the_run() {
    let (ok, stderr) = with_closed_stdout(&["info"]);
    assert!(ok, "{stderr}");
    if !has_data() {
        return;
    }
    let d = scratch("pipe");
    let w = root().join(WEIGHTS);
    let (ok, stderr) = with_closed_stdout(&[
        "predict",
        "--weights",
        s(&w),
        "--trial",
        "Suturing_C001",
        "--out",
        s(&d.join("p")),
    ]);
    assert!(ok, "{stderr}");
    let live = root().join("tests/fixtures/features_mrgnet_zero_delay.weights.safetensors");
    let (ok, stderr) = with_closed_stdout(&[
        "stream",
        "--weights",
        s(&live),
        "--trial",
        "Suturing_C001",
        "--fast",
        "--out",
        s(&d.join("s")),
    ]);
    assert!(ok, "{stderr}");
    // Every file is written all the same.
    for dir in ["p", "s"] {
        for f in mrgnet::report::PREDICTION_FILES {
            assert!(d.join(dir).join(f).is_file(), "{dir}/{f}");
        }
    }
    let (ok, stderr) = with_closed_stdout(&["eval", "--weights", s(&w), "--split", "2"]);
    assert!(ok, "{stderr}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_second_run_into_a_folder_another_is_writing_is_refused() {
    let d = scratch("lock");
    // Another run holds the folder (its lock, as `OutputDir::prepare` takes it).
    let held = std::fs::File::create(d.join(mrgnet::io::outputs::LOCK_FILE)).unwrap();
    held.lock().unwrap();
    let w = root().join(WEIGHTS);
    refused(
        &[
            "predict",
            "--weights",
            s(&w),
            "--trial",
            "Suturing_C001",
            "--out",
            s(&d),
        ],
        &["another mrgnet run is writing its files in this folder"],
    );
    drop(held);
    std::fs::remove_dir_all(&d).unwrap();
}

fn stream_stdin(input: &[u8]) -> (bool, String, String) {
    stream_stdin_args(&[], input)
}

fn stream_stdin_args(extra: &[&str], input: &[u8]) -> (bool, String, String) {
    stream_stdin_with(&root().join(LIVE_WEIGHTS), extra, input)
}

fn stream_stdin_with(weights: &Path, extra: &[&str], input: &[u8]) -> (bool, String, String) {
    let args = [&["--weights", s(weights)], extra].concat();
    stream_stdin_in_root(&args, input)
}

/// `mrgnet stream --stdin ARGS` run from the checkout's root, `input` on its standard input.
fn stream_stdin_in_root(args: &[&str], input: &[u8]) -> (bool, String, String) {
    common::mrgnet_with_input(&[&["stream", "--stdin"], args].concat(), input)
}

#[test]
fn a_live_line_cut_off_by_the_end_of_input_is_not_a_frame() {
    let line = (0..76)
        .map(|i| format!("0.{i}"))
        .collect::<Vec<_>>()
        .join(" ");
    let whole = format!("{line}\n{line}\n{line}\n");
    let (ok, out, stderr) = stream_stdin(whole.as_bytes());
    assert!(ok, "{stderr}");
    // A 10 Hz model takes every 3rd line: one sample, its label written.
    assert_eq!(out.lines().count(), 1, "{out}");
    // The producer died inside the last number of line 4.
    let cut = format!("{whole}{}", &line[..line.len() - 2]);
    let (ok, out, stderr) = stream_stdin(cut.as_bytes());
    assert!(!ok);
    assert!(
        stderr.contains("stdin:4: the input ends inside this line"),
        "{stderr}"
    );
    assert_eq!(
        out.lines().count(),
        1,
        "the labels before it are written: {out}"
    );
    // A byte order mark before the first line is taken as the file readers take it.
    let (ok, out, stderr) = stream_stdin(format!("\u{feff}{whole}").as_bytes());
    assert!(ok && out.lines().count() == 1, "{stderr}");
}

/// `weights` with its metadata edited by `edit`, written into `dir`.
fn edited(dir: &Path, name: &str, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let bytes = std::fs::read(root().join(WEIGHTS)).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let mut meta: serde_json::Value =
        serde_json::from_str(header["__metadata__"]["mrgnet"].as_str().unwrap()).unwrap();
    edit(&mut meta);
    header["__metadata__"]["mrgnet"] = serde_json::Value::String(meta.to_string());
    let mut h = header.to_string().into_bytes();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let path = dir.join(name);
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(&bytes[8 + n..]);
    std::fs::write(&path, out).unwrap();
    path
}

#[test]
fn metadata_errors_name_the_field_that_is_wrong_and_stay_short() {
    let d = scratch("meta");
    // Rates are checked before speeds, so a bad rate is blamed, not the speeds.
    for rate in [0.0, -30.0, 1e300] {
        let w = edited(&d, "rate.safetensors", |m| {
            m["source_rate_hz"] = rate.into()
        });
        let e = refused(
            &["stream", "--stdin", "--weights", s(&w)],
            &["source_rate_hz"],
        );
        assert!(!e.contains("speeds"), "{e}");
    }
    // A million speeds: the count and the bound, a few values.
    let w = edited(&d, "speeds.safetensors", |m| {
        m["version"] = 8.into();
        m["model"]["zero_delay"] = false.into();
        m["speeds"] = serde_json::json!(vec![1.0; 1_000_000]);
    });
    let e = refused(
        &["predict", "--weights", s(&w), "--trial", "Suturing_C001"],
        &["'speeds'", "(1000000 values)", "1 to 5 increasing speeds"],
    );
    assert!(e.len() < 1000, "{} bytes", e.len());
    // Normalisation within f32 but far from any trained: refused at load, naming the field,
    // not blamed on the first kinematic value.
    let w = edited(&d, "norm.safetensors", |m| {
        let n = m["normalisation"]["left_mean"].as_array().unwrap().len();
        m["normalisation"]["left_mean"] = serde_json::json!(vec![1e30; n]);
        m["normalisation"]["left_std"] = serde_json::json!(vec![1e-9; n]);
    });
    refused(
        &["predict", "--weights", s(&w), "--trial", "Suturing_C001"],
        &["norm.safetensors", "normalisation left_mean[0]"],
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn every_model_of_a_comparison_is_checked_before_the_first_runs() {
    let w = root().join(WEIGHTS);
    let (ok, stdout, stderr) = mrgnet(&[
        "compare",
        "--model",
        s(&w),
        "--model",
        "/nonexistent/b.safetensors",
        "--out",
        s(&std::env::temp_dir().join("mrgnet-hard-compare.png")),
    ]);
    assert!(
        !ok && stderr.contains("/nonexistent/b.safetensors"),
        "{stderr}"
    );
    // No model ran: nothing was printed of the first.
    assert!(!stdout.contains("segments"), "{stdout}");
}

#[test]
fn options_that_would_be_ignored_or_are_not_numbers_are_refused() {
    let w = root().join(WEIGHTS);
    refused(
        &[
            "predict",
            "--weights",
            s(&w),
            "--kinematics",
            "k.txt",
            "--features",
            "f.npy",
            "--frames",
            "/nonexistent",
        ],
        &["--frames", "cannot be used with", "--features"],
    );
    refused(
        &["stream", "--stdin", "--fast"],
        &["--fast", "cannot be used with"],
    );
    refused(
        &["stream", "--trial", "Suturing_C001", "--speed", "inf"],
        &["--speed must be a finite number above 0, got inf"],
    );
}

#[test]
fn a_delay_the_model_does_not_offer_is_refused_before_any_line_is_read() {
    let line = vec!["0.5"; 76].join(" ") + "\n";
    for (delay, says) in [
        (
            "-1",
            "a delay must be a number of seconds, 0 or more; got -1",
        ),
        ("NaN", "a delay must be a number of seconds"),
    ] {
        let (ok, out, stderr) = stream_stdin_args(&[&format!("--delay={delay}")], line.as_bytes());
        assert!(!ok && stderr.contains(says), "{delay}: {stderr}");
        assert!(out.is_empty(), "{delay}: {out}");
        // Without --weights too, before the first line (none comes) is awaited.
        let (ok, _, stderr) = mrgnet(&["stream", "--stdin", &format!("--delay={delay}")]);
        assert!(!ok && stderr.contains(says), "{delay}: {stderr}");
    }
    // A zero-delay model without filters meets any budget with its own labels, and says so.
    let (ok, out, stderr) = stream_stdin_args(&["--delay", "1"], line.repeat(3).as_bytes());
    assert!(ok && out.lines().count() == 1, "{stderr}");
    assert!(
        stderr.contains("no delay filter to spend --delay 1 on"),
        "{stderr}"
    );
    // A model that labels 8 at a time cannot meet a budget under its 7 samples (0.7 s).
    let grouped = root().join("tests/fixtures/features_mrgnet_causal.weights.safetensors");
    let (ok, out, stderr) = stream_stdin_with(&grouped, &["--delay", "0.5"], b"");
    assert!(!ok && out.is_empty(), "{out}");
    assert!(
        stderr.contains("its labels come up to 0.7 s after their samples"),
        "{stderr}"
    );
    let (ok, _, stderr) = mrgnet(&["stream", "--stdin", "--delay", "abc"]);
    assert!(
        !ok && stderr.contains("invalid value 'abc' for '--delay <SECONDS>'"),
        "{stderr}"
    );
}

#[test]
fn a_failed_run_leaves_no_empty_output_folder() {
    let d = scratch("empty").join("new");
    refused(
        &[
            "predict",
            "--weights",
            s(&root().join(WEIGHTS)),
            "--kinematics",
            "/nonexistent/k.txt",
            "--features",
            "/nonexistent/f.npy",
            "--out",
            s(&d),
        ],
        &["/nonexistent/"],
    );
    assert!(!d.exists(), "{} was left", d.display());
    std::fs::remove_dir_all(d.parent().unwrap()).unwrap();
}

#[test]
fn a_100_hz_logger_gives_the_labels_of_its_30_hz_replay() {
    for bad in ["0", "-5", "inf", "1e9"] {
        let (ok, _, stderr) = stream_stdin_args(&[&format!("--input-rate={bad}")], b"");
        assert!(
            !ok && stderr.contains("--input-rate must be a number of Hz"),
            "{bad}: {stderr}"
        );
    }
    refused(
        &["stream", "--trial", "Suturing_C001", "--input-rate", "100"],
        &["cannot be used with '--input-rate"],
    );
    if !has_data() {
        return;
    }
    let k = data().join("Suturing/kinematics/AllGestures/Suturing_C001.txt.gz");
    let text = mrgnet::io::read::read_text(&k).unwrap();
    let rows: Vec<&str> = text.lines().take(600).collect();
    let at_30 = rows.join("\n") + "\n";
    // The same motion logged at 100 Hz: each line holds the 30 Hz row nearest its time.
    let n = rows.len() * 100 / 30;
    let at_100: String = (0..n)
        .map(|i| rows[((i as f64 * 0.3).round() as usize).min(rows.len() - 1)].to_string() + "\n")
        .collect();
    let (ok, want, stderr) = stream_stdin(at_30.as_bytes());
    assert!(ok, "{stderr}");
    let (ok, got, stderr) = stream_stdin_args(&["--input-rate", "100"], at_100.as_bytes());
    assert!(ok, "{stderr}");
    assert!(want.lines().count() >= 190, "{want}");
    assert_eq!(
        got, want,
        "a 100 Hz replay's labels differ from the 30 Hz one's"
    );
    // The shipped kinematics-only live model, with a latency budget of 1 s.
    let kin = root().join("weights/pure_kin_suturing_live.safetensors");
    let (ok, want, stderr) = stream_stdin_with(&kin, &["--delay", "1"], at_30.as_bytes());
    assert!(ok && stderr.contains("delay 0.9 s"), "{stderr}");
    let (ok, got, stderr) = stream_stdin_with(
        &kin,
        &["--delay", "1", "--input-rate", "100"],
        at_100.as_bytes(),
    );
    assert!(ok, "{stderr}");
    assert!(want.lines().count() >= 60, "{want}");
    assert_eq!(got, want, "the kinematics model at 100 Hz, a budget of 1 s");
}

#[test]
fn without_weights_the_first_lines_length_picks_the_shipped_live_model() {
    let run = |input: &[u8]| stream_stdin_in_root(&[], input);
    let line = |n: usize| vec!["0.25"; n].join(" ") + "\n";
    // A blank line first: it is read to find the model, and read again by the stream.
    let kin = format!("\n{}", line(76).repeat(9));
    let (ok, out, stderr) = run(kin.as_bytes());
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains(
            "76 numbers per line: streaming with weights/pure_kin_suturing_live.safetensors"
        ),
        "{stderr}"
    );
    assert_eq!(
        out.lines().count(),
        1,
        "9 lines at 30 Hz are one 3.3 Hz sample: {out}"
    );
    let (ok, _, stderr) = run(line(76 + 128).repeat(3).as_bytes());
    assert!(ok, "{stderr}");
    assert!(stderr.contains("204 numbers per line: streaming with weights/mrgnet_suturing_causal_features.safetensors"), "{stderr}");
    let (ok, out, stderr) = run(line(50).as_bytes());
    assert!(!ok && out.is_empty());
    assert!(
        stderr.contains("stdin:1: 50 numbers; the shipped live models take 76 (weights/pure_kin_suturing_live.safetensors) or 204 (weights/mrgnet_suturing_causal_features.safetensors)"),
        "{stderr}"
    );
    // A bad second line is named by its own number, the first having been read twice.
    let (ok, out, stderr) = run(format!("{}0.5 x\n", line(76)).as_bytes());
    assert!(
        !ok && out.lines().count() == 1,
        "the first line's label, then the error: {out}"
    );
    assert!(stderr.contains("stdin:2:"), "{stderr}");
}

#[test]
fn a_kernel_family_that_does_not_exist_is_refused() {
    let o = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .arg("info")
        .env("MRGNET_KERNELS", "tpu")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("MRGNET_KERNELS 'tpu': gpu or cpu"),
        "{stderr}"
    );
    for family in ["gpu", "cpu"] {
        let o = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
            .arg("info")
            .env("MRGNET_KERNELS", family)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains(&format!("; {family} kernels")), "{stdout}");
    }
}

#[test]
fn a_bad_live_line_first_gives_the_labels_a_delayed_model_holds() {
    let w = root().join("tests/fixtures/features_mrgnet_causal.weights.safetensors");
    let line = (0..76 + 128)
        .map(|i| format!("0.{}", i % 10))
        .collect::<Vec<_>>()
        .join(" ");
    // 10 frames (samples 0, 3, 6 and 9 of a 10 Hz model: half a group of 8), then a bad line.
    let input = format!("{}x\n", format!("{line}\n").repeat(10));
    let (ok, out, err) = stream_stdin_with(&w, &[], input.as_bytes());
    assert!(!ok && err.contains("stdin:11"), "{err}");
    assert_eq!(
        out.lines().count(),
        4,
        "the held group's labels first:\n{out}"
    );
}

#[test]
fn a_live_stream_whose_reader_leaves_ends_cleanly() {
    use std::io::Write;
    let line = (0..76)
        .map(|i| format!("0.{i}"))
        .collect::<Vec<_>>()
        .join(" ");
    let mut child = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .args([
            "stream",
            "--stdin",
            "--weights",
            s(&root().join(LIVE_WEIGHTS)),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let _ = child
        .stdin
        .take()
        .unwrap()
        .write_all(format!("{line}\n").repeat(300).as_bytes());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && !err.contains("panicked"), "{err}");
    assert!(err.contains("standard output closed"), "{err}");
}
