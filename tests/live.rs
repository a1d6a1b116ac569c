//! `mrgnet stream` over several live inputs at once (`--stdin` and `--input PATH`): one batch,
//! each line tagged with its stream, each stream's lines those it gives alone; an input that
//! fails ends its own stream only.

mod common;

use std::path::{Path, PathBuf};

const KIN_LIVE: &str = "weights/pure_kin_suturing_live.safetensors";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `mrgnet stream ARGS` from the checkout's root, `input` on standard input.
fn stream(args: &[&str], input: &str) -> (bool, String, String) {
    common::mrgnet_with_input(&[&["stream"], args].concat(), input.as_bytes())
}

/// Each stream's JSON lines, without their `stream` tag, by stream.
fn by_stream(out: &str, n: usize) -> Vec<Vec<serde_json::Value>> {
    let mut got = vec![Vec::new(); n];
    for line in out.lines() {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        let i = v["stream"].as_u64().expect("a stream tag") as usize;
        v.as_object_mut().unwrap().remove("stream");
        got[i].push(v);
    }
    got
}

fn kinematics(data: &Path, trial: &str, lines: std::ops::Range<usize>) -> String {
    let k = data.join(format!("Suturing/kinematics/AllGestures/{trial}.txt.gz"));
    let text = mrgnet::io::read::read_text(&k).unwrap();
    let rows: Vec<&str> = text.lines().skip(lines.start).take(lines.len()).collect();
    rows.join("\n") + "\n"
}

#[test]
fn several_live_inputs_stream_as_one_batch_each_as_it_would_alone() {
    let Some(data) = common::jigsaws() else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("mrgnet-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let a = kinematics(&data, "Suturing_C001", 0..450);
    let b = kinematics(&data, "Suturing_D001", 0..300);
    // The third fails at its last line, after 200 good ones.
    let c = kinematics(&data, "Suturing_C001", 100..300) + "1 2 3\n";
    let (pb, pc) = (dir.join("b.txt"), dir.join("c.txt"));
    std::fs::write(&pb, &b).unwrap();
    std::fs::write(&pc, &c).unwrap();
    let base = ["--weights", KIN_LIVE, "--delay", "1"];
    let (ok, out, err) = stream(
        &[
            &base[..],
            &[
                "--stdin",
                "--input",
                pb.to_str().unwrap(),
                "--input",
                pc.to_str().unwrap(),
            ],
        ]
        .concat(),
        &a,
    );
    assert!(!ok, "the bad line of the third input fails the run");
    assert!(err.contains("3 inputs (streams 0 to 2: stdin, "), "{err}");
    assert!(err.contains(&format!("{}:201", pc.display())), "{err}");
    let got = by_stream(&out, 3);
    for (i, (input, ok_alone)) in [(&a, true), (&b, true), (&c, false)]
        .into_iter()
        .enumerate()
    {
        let (ok, alone, err) = stream(&[&base[..], &["--stdin"]].concat(), input);
        assert_eq!(ok, ok_alone, "stream {i} alone: {err}");
        let want = by_stream(&alone, 1).remove(0);
        assert!(want.len() >= 20, "stream {i}: {} labels", want.len());
        assert_eq!(got[i], want, "stream {i} in the batch against alone");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn several_inputs_need_a_zero_delay_model_and_inputs_that_open() {
    let grouped = root().join("tests/fixtures/features_mrgnet_causal.weights.safetensors");
    let (ok, _, err) = stream(
        &[
            "--weights",
            grouped.to_str().unwrap(),
            "--stdin",
            "--input",
            "/dev/null",
        ],
        "",
    );
    assert!(
        !ok && err.contains("batched streams need a zero-delay model"),
        "{err}"
    );
    let (ok, _, err) = stream(&["--stdin", "--input", "/nonexistent/robot.txt"], "");
    assert!(!ok && err.contains("/nonexistent/robot.txt"), "{err}");
    let (ok, _, err) = stream(&["--trial", "Suturing_C001", "--input", "/dev/null"], "");
    assert!(!ok && err.contains("cannot be used with"), "{err}");
}
