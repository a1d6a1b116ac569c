//! `mrgnet stream` replaying a trial and from standard input.

use super::*;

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
