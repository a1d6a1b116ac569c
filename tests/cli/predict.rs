//! `mrgnet predict`, `eval` and `compare` on real trials and on explicit files.

use super::*;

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
