//! Each weights format version's fields, read only where they apply and checked.

use super::*;

#[test]
fn min_segment_is_read_from_version_7_for_offline_models_only() {
    let with = |field: &'static str, version: u32, causal: bool| {
        with_key("min_segment", field, version, causal)
    };
    let w = Weights::from_bytes("w.safetensors", &edited(with("5", 7, false))).unwrap();
    assert_eq!(w.meta.min_segment, 5);
    let plain = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    assert_eq!(plain.meta.min_segment, 0);
    for (field, version, causal, want) in [
        (
            "5",
            6,
            false,
            "'min_segment' needs format version 7; this file is version 6",
        ),
        (
            "101",
            7,
            false,
            "'min_segment' must be an integer from 0 to 100, got 101",
        ),
        (
            "2.5",
            7,
            false,
            "'min_segment' must be an integer from 0 to 100, got 2.5",
        ),
        (
            "5",
            7,
            true,
            "so it applies to offline models only; this one is causal",
        ),
    ] {
        let e = load_err(&edited(with(field, version, causal)));
        assert!(e.contains(want), "{e}");
    }
}

#[test]
fn speeds_are_read_from_version_8_for_offline_models_between_whose_samples_are_rows() {
    // The fixture's model takes every row of its 10 Hz features; at 3.3 Hz it skips two.
    let with = |field: &'static str, version: u32, causal: bool, slow: bool| {
        let key = with_key("speeds", field, version, causal);
        move |e: &mut Vec<Entry>, m: &mut HashMap<String, String>| {
            key(e, m);
            if slow {
                let v = m["mrgnet"].replace(
                    "\"sample_rate_hz\": 10",
                    "\"sample_rate_hz\": 3.3333333333333335, \"feature_rate_hz\": 10",
                );
                m.insert("mrgnet".into(), v);
            }
        }
    };
    let w = Weights::from_bytes(
        "w.safetensors",
        &edited(with("[0.75, 1, 1.25]", 8, false, true)),
    )
    .unwrap();
    assert_eq!(w.meta.speeds, [0.75, 1.0, 1.25]);
    let plain = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    assert_eq!(plain.meta.speeds, [1.0]);
    for (field, version, causal, slow, want) in [
        (
            "[0.75, 1]",
            7,
            false,
            true,
            "'speeds' needs format version 8; this file is version 7",
        ),
        ("0.75", 8, false, true, "'speeds' must be a list of numbers"),
        (
            "[0.75, \"1\"]",
            8,
            false,
            true,
            "'speeds' must be a list of numbers",
        ),
        ("[0.75, 1.25]", 8, false, true, "one of them 1"),
        (
            "[1, 0.75]",
            8,
            false,
            true,
            "increasing speeds from 0.5 to 1.5",
        ),
        (
            "[0.25, 1]",
            8,
            false,
            true,
            "increasing speeds from 0.5 to 1.5",
        ),
        (
            "[0.6, 0.7, 0.8, 0.9, 1, 1.1]",
            8,
            false,
            true,
            "1 to 5 increasing speeds",
        ),
        (
            "[0.75, 1]",
            8,
            true,
            true,
            "an offline model taking features; this one is causal",
        ),
        (
            "[0.75, 1]",
            8,
            false,
            false,
            "this model takes every row of its inputs",
        ),
    ] {
        let e = load_err(&edited(with(field, version, causal, slow)));
        assert!(e.contains(want), "{field}: {e}");
    }
}

#[test]
fn delays_are_read_from_version_9_for_zero_delay_models_and_checked() {
    // The fixture's model samples at 10 Hz: a look-ahead of 3 samples is 0.3 s.
    let ok = r#"[{"seconds": 0, "lookahead": 0, "window": 3, "margin": 0.1}, {"seconds": 0.3, "lookahead": 3, "window": 3, "margin": 0.2}]"#;
    // A zero-delay causal model (`with_key` makes a causal one that labels 8 at a time).
    let live = |field: &'static str, version: u32| {
        let key = with_key("delays", field, version, true);
        move |e: &mut Vec<Entry>, m: &mut HashMap<String, String>| {
            key(e, m);
            let v = m["mrgnet"].replace("\"zero_delay\": false", "\"zero_delay\": true");
            m.insert("mrgnet".into(), v);
        }
    };
    let w = Weights::from_bytes("w.safetensors", &edited(live(ok, 9))).unwrap();
    let d = &w.meta.delays;
    assert_eq!(d.len(), 2);
    assert_eq!((d[1].lookahead, d[1].window, d[1].margin), (3, 3, 0.2));
    // From version 11, a mean that starts after the sample.
    let late = r#"[{"seconds": 0.3, "lookahead": 3, "window": -3, "margin": 0.2}]"#;
    let w = Weights::from_bytes("w.safetensors", &edited(live(late, 11))).unwrap();
    assert_eq!(w.meta.delays[0].window, -3);
    // Offline, and causal labelling 8 at a time: refused.
    for causal in [false, true] {
        let e = load_err(&edited(with_key("delays", ok, 9, causal)));
        assert!(
            e.contains("a delay filter is for a live model (causal with zero delay"),
            "{e}"
        );
    }
    let nine = (0..9)
        .map(|k| {
            format!(
                r#"{{"seconds": {}, "lookahead": {k}, "window": 0, "margin": 0}}"#,
                k as f64 / 10.0
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let nine: &'static str = Box::leak(format!("[{nine}]").into_boxed_str());
    for (field, version, want) in [
        (
            ok,
            8,
            "'delays' needs format version 9; this file is version 8",
        ),
        (nine, 9, "'delays': 9 filters, at most 8"),
        ("{}", 9, "'delays' must be a list of filters"),
        (
            r#"[{"seconds": 0, "lookahead": 0.5, "window": 0, "margin": 0}]"#,
            9,
            "'delays' 0: expected",
        ),
        (
            r#"[{"seconds": 0, "lookahead": 0, "window": 0}]"#,
            9,
            "'delays' 0: expected",
        ),
        (
            r#"[{"seconds": 0, "lookahead": 0, "window": 61, "margin": 0}]"#,
            9,
            "at most 60 samples",
        ),
        (
            r#"[{"seconds": 6.1, "lookahead": 61, "window": 0, "margin": 0}]"#,
            9,
            "at most 60 samples",
        ),
        (
            r#"[{"seconds": 0, "lookahead": 0, "window": 0, "margin": 1.5}]"#,
            9,
            "margin 1.5 is not from 0 to 1",
        ),
        (
            r#"[{"seconds": 0, "lookahead": 0, "window": 0, "margin": -0.1}]"#,
            9,
            "margin -0.1 is not from 0 to 1",
        ),
        (
            r#"[{"seconds": 1, "lookahead": 3, "window": 0, "margin": 0}]"#,
            9,
            "but a look-ahead of 3 samples at 10 Hz is 0.3 s",
        ),
        (
            r#"[{"seconds": 0.3, "lookahead": 3, "window": 0, "margin": 0}, {"seconds": 0.1, "lookahead": 1, "window": 0, "margin": 0}]"#,
            9,
            "look-aheads must increase",
        ),
        (
            late,
            10,
            "'delays' 0: a negative window needs format version 11; this file is version 10",
        ),
        (
            r#"[{"seconds": 0.3, "lookahead": 3, "window": -4, "margin": 0}]"#,
            11,
            "window -4 starts the mean after the look-ahead of 3 samples",
        ),
        (
            r#"[{"seconds": 0, "lookahead": 0, "window": 2.5, "margin": 0}]"#,
            11,
            "'delays' 0: expected",
        ),
    ] {
        let e = load_err(&edited(live(field, version)));
        assert!(e.contains(want), "{field}: {e}");
    }
}

#[test]
fn a_look_ahead_is_read_from_version_10_for_zero_delay_models_and_checked() {
    // `model.future` beside the model's other fields, with the file's version and timing.
    let model = |future: &'static str, version: u32, timing: &'static str| {
        move |_: &mut Vec<Entry>, m: &mut HashMap<String, String>| {
            let v = m["mrgnet"]
                .replace("\"version\": 1", &format!("\"version\": {version}"))
                .replace("\"causal\": false", timing)
                .replace(
                    "\"variant\": \"mrgnet\",",
                    &format!("\"variant\": \"mrgnet\", \"future\": {future},"),
                );
            m.insert("mrgnet".into(), v);
        }
    };
    const LIVE: &str = "\"causal\": true, \"zero_delay\": true";
    let w = Weights::from_bytes("w.safetensors", &edited(model("3", 10, LIVE))).unwrap();
    assert_eq!(w.meta.model.future, 3);
    let w = Weights::from_bytes("w.safetensors", &edited(model("0", 10, LIVE))).unwrap();
    assert_eq!(w.meta.model.future, 0);
    for (future, version, timing, want) in [
        (
            "3",
            9,
            LIVE,
            "'future' needs format version 10; this file is version 9",
        ),
        ("61", 10, LIVE, "future"),
        ("1.5", 10, LIVE, "future"),
        (
            "3",
            10,
            "\"causal\": false, \"zero_delay\": false",
            "future 3 is a zero-delay model's look-ahead; this model is offline",
        ),
        (
            "3",
            10,
            "\"causal\": true, \"zero_delay\": false",
            "this model is causal with a delay of its own",
        ),
    ] {
        let e = load_err(&edited(model(future, version, timing)));
        assert!(e.contains(want), "{future} v{version} {timing}: {e}");
    }
}
