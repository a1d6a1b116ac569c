//! `mrgnet bench stream --profile`: the profiled replay times every dispatch the timed replay
//! made, kernel by kernel, and nothing else. The stream commands run a software adapter's
//! compute on the submitting thread unless the user chose its threads, and the JSON says how.

mod common;

#[test]
fn a_profiled_stream_times_each_dispatch_of_a_replay() {
    let Some(data) = common::jigsaws() else {
        eprintln!("skipped: no JIGSAWS data");
        return;
    };
    let w = common::fixture("features_pure_kin_zero_delay.weights.safetensors");
    let args = [
        "bench",
        "stream",
        "--weights",
        w.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--json",
    ];
    let profiled = [&args[..], &["--profile"]].concat();
    let (ok, stdout, stderr) = common::mrgnet_with_env(&profiled, b"", &[("LP_NUM_THREADS", None)]);
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["lp_num_threads"], "0", "{v}");
    let samples = v["samples"].as_f64().unwrap();
    let per_sample = v["per_sample"]["dispatches"].as_f64().unwrap();
    let profile = v["profile"].as_array().expect("a profile");
    let dispatches: u64 = profile
        .iter()
        .map(|k| k["dispatches"].as_u64().unwrap())
        .sum();
    // The profiled replay is the first delay's again: the same dispatches, each timed.
    assert_eq!(dispatches, (per_sample * samples).round() as u64, "{v}");
    assert!(
        profile.iter().all(|k| k["ms"].as_f64().unwrap() > 0.0),
        "{v}"
    );
    assert!(
        profile.iter().any(|k| k["kernel"] == "stream::pool_step"),
        "{v}"
    );
    assert!(stderr.contains("profiled run:"), "{stderr}");
    // The user's own choice of threads is kept, and reported.
    let (ok, stdout, stderr) =
        common::mrgnet_with_env(&args, b"", &[("LP_NUM_THREADS", Some("1"))]);
    assert!(ok, "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["lp_num_threads"], "1", "{v}");
    // Many streams at once are timed their own way: the two options do not mix.
    let (ok, _, stderr) = common::mrgnet_with_input(
        &[
            "bench",
            "stream",
            "--weights",
            w.to_str().unwrap(),
            "--streams",
            "2",
            "--profile",
        ],
        b"",
    );
    assert!(!ok && stderr.contains("cannot be used with"), "{stderr}");
}
