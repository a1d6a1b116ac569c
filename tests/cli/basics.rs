//! Adapters, the demo, missing defaults, output folders checked first and the stage benchmark's counters.

use super::*;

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
