//! The `mrgnet` binary as a user runs it.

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

#[test]
fn info_lists_adapters_and_limits() {
    let (ok, stdout, stderr) = mrgnet(&["info"]);
    assert!(ok, "{stderr}");
    for needle in [
        "backend",
        "max storage binding",
        "workgroup",
        "mrgnet would be using adapter",
    ] {
        assert!(stdout.contains(needle), "missing '{needle}' in:\n{stdout}");
    }
}

#[test]
fn unknown_adapter_fails_with_the_list() {
    refused(
        &["info", "--adapter", "nonexistent-adapter"],
        &["no adapter matches 'nonexistent-adapter'", "adapters found"],
    );
}

#[test]
fn backend_from_the_environment() {
    let out = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .arg("info")
        .env("MRGNET_BACKEND", "metal-ish")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("unknown backend 'metal-ish'"),
        "{stderr}"
    );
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

#[test]
fn demo_runs_the_shipped_model_on_a_real_trial() {
    if !has_data() {
        return;
    }
    let out = std::env::temp_dir().join(format!("mrgnet-demo-{}", std::process::id()));
    let (ok, stdout, stderr) = mrgnet(&["demo", "--out", out.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    // The shipped model takes every 3rd of the 1852 10 Hz feature rows.
    assert!(stdout.contains("Suturing_B001: 618 samples"), "{stdout}");
    assert!(
        stdout.contains("accuracy") && stdout.contains("edit"),
        "{stdout}"
    );
    let png = image::open(out.join("ribbon.png")).expect("a readable ribbon PNG");
    assert!(png.width() >= 1200 && png.height() > 150);
    for f in ["predictions.csv", "predictions.json", "transcription.txt"] {
        assert!(out.join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn demo_without_data_says_where_jigsaws_comes_from() {
    refused(
        &["demo", "--data", "/nonexistent/jigsaws"],
        &["no JIGSAWS Suturing data here", "official layout"],
    );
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

#[test]
fn predict_from_explicit_files_writes_every_output() {
    if !has_data() {
        return;
    }
    let C001 {
        kinematics: kin,
        transcription: tr,
        out,
    } = c001("predict");
    let feats = data().join("Suturing/features/split_2.safetensors");
    let w = root().join(GOLDEN_WEIGHTS);
    let args = [
        "predict",
        "--weights",
        w.to_str().unwrap(),
        "--trial",
        "Suturing_C001",
        "--kinematics",
        kin.to_str().unwrap(),
        "--features",
        feats.to_str().unwrap(),
        "--transcription",
        tr.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let (ok, stdout, stderr) = mrgnet(&args);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("Suturing_C001:") && stdout.contains("accuracy"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with("sample,frame,time_s,gesture,truth,p_G1"),
        "{header}"
    );
    let transcription = std::fs::read_to_string(out.join("transcription.txt")).unwrap();
    assert!(
        transcription
            .lines()
            .all(|l| l.split_whitespace().count() == 3 && l.contains(" G")),
        "{transcription}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn predict_kinematics_only_samples_the_transcribed_frames() {
    // Without video the kinematics set the sample frames: every stride-th frame from the first
    // transcribed one to the last that has a kinematics row.
    if !has_data() {
        return;
    }
    let C001 {
        kinematics: kin,
        transcription: tr,
        out,
    } = c001("kin-only");
    let w = root().join("tests/fixtures/features_pure_kin.weights.safetensors");
    let (ok, _, stderr) = mrgnet(&[
        "predict",
        "--weights",
        w.to_str().unwrap(),
        "--kinematics",
        kin.to_str().unwrap(),
        "--transcription",
        tr.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let text = std::fs::read_to_string(&tr).unwrap();
    let bounds: Vec<usize> = text
        .split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect();
    let mut rows = String::new();
    std::io::Read::read_to_string(
        &mut flate2::read::GzDecoder::new(std::fs::File::open(&kin).unwrap()),
        &mut rows,
    )
    .unwrap();
    let rows = rows.lines().filter(|l| !l.trim().is_empty()).count();
    let (first, last) = (bounds[0], (*bounds.last().unwrap()).min(rows - 1));
    let csv = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    let frames: Vec<usize> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    let want: Vec<usize> = (first..=last).step_by(3).collect();
    assert_eq!(frames, want);
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn predict_names_a_missing_kinematics_file() {
    let w = root().join(GOLDEN_WEIGHTS);
    let f = root().join("tests/fixtures/features_mrgnet_seed0.golden.safetensors");
    refused(
        &[
            "predict",
            "--weights",
            w.to_str().unwrap(),
            "--features",
            f.to_str().unwrap(),
            "--trial",
            "input.video",
            "--kinematics",
            "/nonexistent/k.txt",
        ],
        &["/nonexistent/k.txt: cannot read"],
    );
}

#[test]
fn predict_refuses_a_transcription_or_start_frame_it_would_not_use() {
    // A trial of the data folder is read with the folder's own: the user's would be ignored.
    let w = root().join(GOLDEN_WEIGHTS);
    for (flag, value) in [("--transcription", "/tmp/mine.txt"), ("--start-frame", "5")] {
        refused(
            &[
                "predict",
                "--weights",
                w.to_str().unwrap(),
                "--trial",
                "Suturing_B001",
                flag,
                value,
            ],
            &[format!("{flag} goes with your own files").as_str()],
        );
    }
    // And --split, which picks the data folder's features, beside a features file of one's own.
    let f = root().join("tests/fixtures/features_mrgnet_seed0.golden.safetensors");
    refused(
        &[
            "predict",
            "--weights",
            w.to_str().unwrap(),
            "--features",
            f.to_str().unwrap(),
            "--trial",
            "input.video",
            "--split",
            "2",
        ],
        &["--split picks the data folder's features"],
    );
}

#[test]
fn eval_prints_a_table_for_a_fold() {
    if !has_data() {
        return;
    }
    let w = root().join(GOLDEN_WEIGHTS);
    let (ok, stdout, stderr) = mrgnet(&["eval", "--weights", w.to_str().unwrap(), "--split", "1"]);
    assert!(ok, "{stderr}");
    for t in ["Suturing_B001", "Suturing_B005", "mean ± std", "5 trials"] {
        assert!(stdout.contains(t), "missing {t} in\n{stdout}");
    }
    assert!(stderr.contains("5/5"), "progress: {stderr}");
}

#[test]
fn eval_names_each_skipped_trial_and_keeps_the_finished_ones() {
    if !has_data() {
        return;
    }
    // Suturing_G001 has no kinematics in the data: skipped and named, the other four scored.
    let w = root().join(GOLDEN_WEIGHTS);
    let dir = std::env::temp_dir().join(format!("mrgnet-eval-{}", std::process::id()));
    let csv = dir.join("t.csv");
    let args = ["eval", "--weights", w.to_str().unwrap(), "--split", "6"];
    let (ok, stdout, stderr) = mrgnet(&[&args[..], &["--csv", csv.to_str().unwrap()]].concat());
    assert!(ok, "{stderr}");
    assert!(stdout.contains("4 trials scored, 1 skipped"), "{stdout}");
    assert!(
        stdout.contains("skipped Suturing_G001: ") && stdout.contains("no kinematics"),
        "{stdout}"
    );
    let table = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(table.lines().count(), 6, "{table}");
    assert!(
        table.contains("\nSuturing_G001,,,,,,")
            && table.contains("no kinematics for 'Suturing_G001'"),
        "{table}"
    );
    // --fail-fast stops at the first bad trial, with its error, after printing what it has.
    let (ok, stdout, stderr) = mrgnet(&[&args[..], &["--fail-fast"]].concat());
    assert!(
        !ok && stderr.contains("no kinematics for 'Suturing_G001'"),
        "{stderr}"
    );
    assert!(stdout.contains("0 trials scored"), "{stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn compare_draws_each_model_under_the_truth_with_predicts_metrics() {
    if !has_data() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("mrgnet-compare-{}", std::process::id()));
    let a = root().join(GOLDEN_WEIGHTS);
    let b = root().join("tests/fixtures/features_mrgnet_bottleneck.weights.safetensors");
    let png = dir.join("compare.png");
    let (ok, stdout, stderr) = mrgnet(&[
        "compare",
        "--trial",
        "Suturing_C001",
        "--model",
        &format!("paper graph={}", a.display()),
        "--model",
        b.to_str().unwrap(),
        "--model",
        &format!("again={}", a.display()),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    // Three models, one device (the process's device counter, and one adapter line).
    assert!(stderr.contains("3 models on 1 device(s)"), "{stderr}");
    assert_eq!(stderr.matches("using adapter").count(), 1, "{stderr}");
    // Each model's metrics are predict's for the same weights and trial.
    for (name, w) in [
        ("paper graph", &a),
        ("features_mrgnet_bottleneck.weights", &b),
    ] {
        let out = dir.join(name.replace(' ', "_"));
        let p = predict_c001(w, &out);
        let metrics = p.lines().find(|l| l.contains("accuracy")).unwrap().trim();
        assert!(
            stdout.contains(&format!("{name}: ")) && stdout.contains(metrics),
            "{name}: '{metrics}' not in\n{stdout}"
        );
    }
    // Ground truth and three models: two bands more than predict's ribbon.
    let single = image::open(dir.join("paper_graph/ribbon.png")).unwrap();
    let all = image::open(&png).expect("a readable PNG");
    assert_eq!(all.height(), single.height() + 2 * 54);
    // A model that cannot be read is named, and no picture is written.
    let png2 = dir.join("none.png");
    let (ok, _, stderr) = mrgnet(&[
        "compare",
        "--model",
        "x=/nonexistent/w.safetensors",
        "--out",
        png2.to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("/nonexistent/w.safetensors: cannot")
            && stderr.contains("Pass --model FILE"),
        "{stderr}"
    );
    assert!(!png2.exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn stream_without_its_default_weights_says_how_to_train_them() {
    // Run where weights/ is not, so the default path is missing whether or not it ships.
    let dir = std::env::temp_dir().join(format!("mrgnet-stream-default-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .args(["stream", "--trial", "Suturing_B001", "--fast"])
        .current_dir(&dir)
        .output()
        .expect("run mrgnet");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("mrgnet_suturing_causal_features.safetensors: cannot read")
            && stderr.contains("zero-delay causal model")
            && stderr.contains("--zero-delay`"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

const STREAM_WEIGHTS: &str = "tests/fixtures/features_pure_kin_zero_delay.weights.safetensors";

#[test]
fn stream_replays_a_trial_and_writes_what_predict_writes() {
    if !has_data() {
        return;
    }
    let C001 { out, .. } = c001("stream");
    let w = root().join("tests/fixtures/features_mrgnet_zero_delay.weights.safetensors");
    let (ok, stdout, stderr) = mrgnet(&[
        "stream",
        "--weights",
        w.to_str().unwrap(),
        "--trial",
        "Suturing_C001",
        "--fast",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("streaming Suturing_C001: ") && stdout.contains("as fast as possible"),
        "{stdout}"
    );
    assert!(
        stdout.contains("decision delay 0 samples; latency per sample p50"),
        "{stdout}"
    );
    // The stream's labels are the offline run's: the same transcription as predict writes.
    let streamed = std::fs::read_to_string(out.join("transcription.txt")).unwrap();
    let offline = out.with_extension("offline");
    predict_c001(&w, &offline);
    assert_eq!(
        streamed,
        std::fs::read_to_string(offline.join("transcription.txt")).unwrap()
    );
    // And its logits, sample by sample, on this real trial (the bound: 1e-4).
    let samples = |dir: &std::path::Path| -> Vec<serde_json::Value> {
        let text = std::fs::read_to_string(dir.join("predictions.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["samples"].as_array().unwrap().clone()
    };
    let (a, b) = (samples(&out), samples(&offline));
    assert!(
        a.len() > 1000 && a.len() == b.len(),
        "{} {}",
        a.len(),
        b.len()
    );
    let mut worst = 0f64;
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x["label"], y["label"]);
        for (p, q) in x["logits"]
            .as_array()
            .unwrap()
            .iter()
            .zip(y["logits"].as_array().unwrap())
        {
            worst = worst.max((p.as_f64().unwrap() - q.as_f64().unwrap()).abs());
        }
    }
    assert!(
        worst < 1e-4,
        "streamed logits differ from offline by {worst}"
    );
    for f in ["predictions.csv", "predictions.json", "ribbon.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    std::fs::remove_dir_all(&out).ok();
    std::fs::remove_dir_all(&offline).ok();
}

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

#[test]
fn stream_from_stdin_writes_a_json_line_per_label_and_stops_at_a_bad_line() {
    if !has_data() {
        return;
    }
    let lines = kinematics_lines(300);
    let (ok, stdout, stderr) = stream_stdin(&(lines.join("\n") + "\n"));
    assert!(ok, "{stderr}");
    // One sample every third frame: frames 0, 3, ..., 297.
    let labels: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(labels.len(), 100, "{stdout}");
    assert_eq!(
        (labels[99]["sample"].as_u64(), labels[99]["frame"].as_u64()),
        (Some(99), Some(297))
    );
    assert!(labels[0]["gesture"].as_str().unwrap().starts_with('G'));
    assert_eq!(labels[0]["probs"].as_array().unwrap().len(), 10);
    // Line 151 is cut short: the error names it, and the 50 labels before it were written.
    let mut bad = lines.clone();
    bad[150] = bad[150]
        .split_whitespace()
        .take(40)
        .collect::<Vec<_>>()
        .join(" ");
    let (ok, stdout, stderr) = stream_stdin(&(bad.join("\n") + "\n"));
    assert!(!ok);
    assert!(
        stderr.contains("stdin:151: 40 numbers, expected 76: 76 kinematic columns"),
        "{stderr}"
    );
    assert_eq!(
        stdout.lines().count(),
        50,
        "the labels of frames 0, 3, ..., 147 kept"
    );
}

#[test]
fn stream_from_stdin_gives_a_delayed_models_last_group_at_the_end_of_input() {
    // 62 frames of 76 kinematic columns and 128 features: samples 0 to 20, one every third
    // frame; groups of 8 end at samples 7 and 15, and 16 to 20 come when the input ends.
    let lines: Vec<String> = (0..62)
        .map(|f| {
            let v: Vec<String> = (0..204)
                .map(|c| format!("{:.3}", ((f * 204 + c) as f32 * 0.37).sin()))
                .collect();
            v.join(" ")
        })
        .collect();
    let (ok, stdout, stderr) = stream_stdin_with(
        "tests/fixtures/features_mrgnet_causal.weights.safetensors",
        &(lines.join("\n") + "\n"),
    );
    assert!(ok, "{stderr}");
    assert!(
        stderr.contains("decision delay up to 7 samples"),
        "{stderr}"
    );
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let field = |k: &str| {
        lines
            .iter()
            .map(|v| v[k].as_u64().unwrap())
            .collect::<Vec<u64>>()
    };
    assert_eq!(field("sample"), (0..21).collect::<Vec<u64>>(), "{stdout}");
    // Final 7 to 0 samples after their own within a group; the last group's at sample 20.
    let want: Vec<u64> = (0..8)
        .rev()
        .chain((0..8).rev())
        .chain((0..5).rev())
        .collect();
    assert_eq!(field("delay"), want, "{stdout}");
    // An input that ends before its first frame is an error, not an empty, finished stream.
    for (empty, read) in [("", "(no lines)"), ("\n  \n", "(2 lines, all blank)")] {
        let (ok, stdout, stderr) = stream_stdin_with(
            "tests/fixtures/features_mrgnet_causal.weights.safetensors",
            empty,
        );
        assert!(!ok && stdout.is_empty(), "{stdout}");
        assert!(
            stderr.contains(&format!("stdin: no frames before the end of input {read}")),
            "{stderr}"
        );
    }
}

#[test]
fn outputs_are_checked_before_any_work() {
    // The output folder would be under a file: refused at once, naming it.
    let file = std::env::temp_dir().join(format!("mrgnet-notadir-{}", std::process::id()));
    std::fs::write(&file, "x").unwrap();
    let out = file.join("sub");
    let w = root().join(GOLDEN_WEIGHTS);
    refused(
        &[
            "predict",
            "--weights",
            w.to_str().unwrap(),
            "--kinematics",
            "/nonexistent/k.txt",
            "--features",
            "/nonexistent/f.npy",
            "--out",
            out.to_str().unwrap(),
        ],
        &[format!("{}: cannot create the output folder", out.display()).as_str()],
    );
    std::fs::remove_file(&file).ok();
}

#[test]
fn bench_stage_reports_one_submit_and_one_read_back_per_inference() {
    let w = root().join(GOLDEN_WEIGHTS);
    let temporal = |t: &str| {
        let w = w.to_str().unwrap();
        mrgnet(&[
            "bench",
            "stage",
            "--weights",
            w,
            "--stage",
            "temporal",
            "--t",
            t,
            "--runs",
            "2",
        ])
    };
    let (ok, stdout, stderr) = temporal("300");
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    let c = &v["counters"];
    assert_eq!(
        (c["submits"].as_u64(), c["read_backs"].as_u64()),
        (Some(1), Some(1)),
        "{v}"
    );
    // Logits, probabilities (10 classes) and labels of 300 samples: nothing else comes back.
    assert_eq!(
        c["bytes_read_back"].as_u64(),
        Some((300 * 10 * 2 + 300) * 4)
    );
    // Tiles past the matrix edges add work, but never less than what is needed.
    assert!(c["flops_executed"].as_u64() >= c["flops_necessary"].as_u64());
    assert!(c["peak_gpu_bytes"].as_u64().unwrap() > 0);
    assert_eq!(v["times_ms"].as_array().map(|a| a.len()), Some(2));
    // Sizes past what the stage is for are refused before anything is allocated.
    let (ok, _, stderr) = temporal("1000000000");
    assert!(
        !ok && stderr.contains("1000000000 is not in 1..=100000"),
        "{stderr}"
    );
    // So are inputs beyond the input cap, which a wide model's features reach sooner.
    let (ok, _, stderr) = mrgnet(&[
        "bench",
        "stage",
        "--weights",
        w.to_str().unwrap(),
        "--stage",
        "temporal",
        "--t",
        "100000",
        "--max-input-mib",
        "1",
    ]);
    assert!(
        !ok && stderr.contains(
            "--stage temporal's random inputs take 58 MiB, more than the input cap of 1 MiB"
        ),
        "{stderr}"
    );
}

#[test]
fn stream_refuses_models_that_see_ahead_and_options_live_input_cannot_use() {
    let w = root().join(GOLDEN_WEIGHTS);
    refused(&["stream", "--stdin", "--weights", w.to_str().unwrap()], &["features_mrgnet_seed0.weights.safetensors: streaming needs a causal model, this is an offline model"]);
    let s = root().join(STREAM_WEIGHTS);
    for flag in [["--split", "2"], ["--speed", "4"]] {
        refused(
            &[
                "stream",
                "--stdin",
                "--weights",
                s.to_str().unwrap(),
                flag[0],
                flag[1],
            ],
            &[format!("'{} <", flag[0]).as_str(), "cannot be used with"],
        );
    }
    // A speed so slow that a sample would wait past an hour (or past what a Duration holds),
    // refused before any data is read.
    for (speed, shown) in [("1e-300", "1.000e-300"), ("1e-5", "1.000e-5")] {
        refused(
            &[
                "stream",
                "--trial",
                "Suturing_B001",
                "--data",
                "/nonexistent",
                "--weights",
                s.to_str().unwrap(),
                "--speed",
                speed,
            ],
            &[
                format!("--speed {shown} replays a sample every").as_str(),
                "give a speed of at least 2.778e-5",
            ],
        );
    }
}
