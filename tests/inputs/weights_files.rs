//! Weights files that are truncated, corrupt, misshapen or whose metadata is out of range.

use super::*;

#[test]
fn truncated_and_corrupt_weights_are_refused() {
    let bytes = std::fs::read(fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    let e = load_err(&bytes[..bytes.len() / 2]);
    assert!(
        e.starts_with("w.safetensors: not a valid safetensors file (truncated or corrupt?)"),
        "{e}"
    );
    let e = load_err(b"this is not a weights file at all");
    assert!(e.contains("not a valid safetensors file"), "{e}");
    // A header far larger than any weights file's is refused before it is parsed.
    let n = 20usize << 20;
    let mut big = (n as u64).to_le_bytes().to_vec();
    big.resize(8 + n, b' ');
    let e = load_err(&big);
    assert!(
        e.contains("a safetensors header of 20 MiB, more than any weights file's (at most 18 MiB)"),
        "{e}"
    );
    let e = Weights::load(&PathBuf::from("no/such/weights.safetensors"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.starts_with("no/such/weights.safetensors: cannot read"),
        "{e}"
    );
}

#[test]
fn missing_misshapen_and_unexpected_tensors_are_named() {
    let e = load_err(&edited(|t, _| {
        t.retain(|x| x.0 != "left.lstm.weight_hh_l0")
    }));
    assert!(
        e.contains("tensor 'left.lstm.weight_hh_l0' is missing"),
        "{e}"
    );
    let e = load_err(&edited(|t, _| {
        let x = t.iter_mut().find(|x| x.0 == "fc.bias").unwrap();
        x.2 = vec![5];
        x.3.truncate(20);
    }));
    assert!(
        e.contains("tensor 'fc.bias' has shape [5], the config implies [10]"),
        "{e}"
    );
    let e = load_err(&edited(|t, _| {
        t.push(("extra.weight".into(), Dtype::F32, vec![1], vec![0; 4]))
    }));
    assert!(
        e.contains("unexpected tensors for variant mrgnet: extra.weight"),
        "{e}"
    );
    let e = load_err(&edited(|t, _| {
        let x = t.iter_mut().find(|x| x.0 == "fc.bias").unwrap();
        x.1 = Dtype::F16;
        x.3.truncate(20);
    }));
    assert!(e.contains("tensor 'fc.bias' must be float32"), "{e}");
}

/// A batch norm's variance below 0 would fold to NaN weights, and a huge scale to infinite
/// ones; both are refused, and named.
#[test]
fn a_negative_batch_norm_variance_is_named() {
    let name = "resnet.layer1.0.bn2.running_var";
    let e = load_err(&common::edited_case("frames_mrgnet", |entries, _| {
        let (_, _, _, data) = entries.iter_mut().find(|(n, ..)| n == name).unwrap();
        data[4..8].copy_from_slice(&(-1.0f32).to_le_bytes());
    }));
    assert!(
        e.contains(&format!(
            "tensor '{name}' holds -1 at channel 1: a variance must be 0 or more"
        )),
        "{e}"
    );
    // A scale past float32 once folded: a huge gamma over a variance of 0.
    let bn = "resnet.layer1.0.bn2";
    let e = load_err(&common::edited_case("frames_mrgnet", |entries, _| {
        for (n, _, _, data) in entries.iter_mut() {
            if *n == format!("{bn}.weight") {
                data[..4].copy_from_slice(&3e38f32.to_le_bytes());
            } else if *n == format!("{bn}.running_var") {
                data[..4].copy_from_slice(&0f32.to_le_bytes());
            }
        }
    }));
    assert!(
        e.contains(&format!(
            "'resnet.layer1.0.conv2.weight' folded with batch norm '{bn}' overflows float32"
        )),
        "{e}"
    );
}

#[test]
fn an_arm_lstm_in_the_other_place_is_named() {
    fn to_bottleneck(m: &mut HashMap<String, String>) {
        let v = m["mrgnet"]
            .replace("\"version\": 1", "\"version\": 3")
            .replace(
                "\"variant\": \"mrgnet\",",
                "\"variant\": \"mrgnet\", \"arm_lstm\": \"bottleneck\", \"zero_delay\": false,",
            );
        m.insert("mrgnet".into(), v);
    }
    // The paper's tensors under a bottleneck config: the bottleneck LSTM is missing.
    let e = load_err(&edited(|_, m| to_bottleneck(m)));
    assert!(
        e.contains("tensor 'left.tcn.mid_lstm.weight_ih_l0' is missing (variant mrgnet, arm_lstm bottleneck"),
        "{e}"
    );
    // Both LSTMs (the fixture's encoder ends at 16 wide): the one beside is unexpected.
    let e = load_err(&edited(|t, m| {
        to_bottleneck(m);
        for arm in ["left", "right"] {
            for (n, shape) in [
                ("weight_ih_l0", vec![64, 16]),
                ("weight_hh_l0", vec![64, 16]),
                ("bias_ih_l0", vec![64]),
                ("bias_hh_l0", vec![64]),
            ] {
                let bytes = vec![0; 4 * shape.iter().product::<usize>()];
                t.push((format!("{arm}.tcn.mid_lstm.{n}"), Dtype::F32, shape, bytes));
            }
        }
    }));
    assert!(
        e.contains("unexpected tensors for variant mrgnet, arm_lstm bottleneck: ")
            && e.contains("left.lstm.weight_ih_l0"),
        "{e}"
    );
}

#[test]
fn bad_metadata_is_refused() {
    let e = load_err(&edited(|_, m| {
        m.remove("mrgnet");
    }));
    assert!(
        e.contains("no 'mrgnet' entry in the safetensors metadata"),
        "{e}"
    );
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"].replace("\"version\": 1", "\"version\": 12");
        m.insert("mrgnet".into(), v);
    }));
    assert!(
        e.contains("version 12, newer than this engine reads (versions 1 to 11): update mrgnet"),
        "{e}"
    );
    // A setting given twice: which one the writer meant is unknown (serde_json keeps the last).
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"].replace(
            "\"sample_rate_hz\": 10",
            "\"sample_rate_hz\": 10, \"sample_rate_hz\": 5",
        );
        m.insert("mrgnet".into(), v);
    }));
    assert!(
        e.starts_with("w.safetensors: metadata: key 'sample_rate_hz' is given twice"),
        "{e}"
    );
    // Normalisation the training tool never writes: a std so small that ordinary kinematics
    // would overflow (an error that would blame the kinematics file), a mean past f32.
    for (key, value, want) in [
        (
            "left_std",
            1e-12,
            "metadata: normalisation std must be at least 1e-9",
        ),
        (
            "left_mean",
            1e300,
            "metadata: 'left_mean'[0] is 1e+300: beyond the range of f32",
        ),
    ] {
        let e = load_err(&edited(|_, m| {
            let mut v: serde_json::Value = serde_json::from_str(&m["mrgnet"]).unwrap();
            v["normalisation"][key][0] = value.into();
            m.insert("mrgnet".into(), v.to_string());
        }));
        assert!(e.contains(want), "{e}");
    }
    // A version that is not a plain integer is refused too.
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"].replace("\"version\": 1", "\"version\": 1.0");
        m.insert("mrgnet".into(), v);
    }));
    assert!(
        e.contains("version 1.0; this engine reads 'mrgnet-weights' versions 1 to 11"),
        "{e}"
    );
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"].replace("\"mrgnet\", \"num_classes\"", "\"mrg\", \"num_classes\"");
        m.insert("mrgnet".into(), v);
    }));
    assert!(e.contains("unknown variant 'mrg'"), "{e}");
    // An arm LSTM placement or arm inputs the format does not know are refused by name; an
    // older file (the fixture is version 1) cannot hold the bottleneck, which version 3 added,
    // nor the arm inputs version 4 added.
    for (key, value, want) in [
        ("arm_lstm", "middle", "unknown arm_lstm 'middle'"),
        (
            "arm_lstm",
            "bottleneck",
            "arm_lstm 'bottleneck' needs format version 3; this file is version 1",
        ),
        (
            "arm_inputs",
            "quaternion",
            "unknown arm_inputs 'quaternion'",
        ),
        (
            "arm_inputs",
            "matrix",
            "arm_inputs 'matrix' needs format version 4; this file is version 1",
        ),
        (
            "arm_inputs",
            "matrix_centred",
            "arm_inputs 'matrix_centred' needs format version 6; this file is version 1",
        ),
    ] {
        let e = load_err(&edited(|_, m| {
            let with = format!("\"variant\": \"mrgnet\", \"{key}\": \"{value}\",");
            let v = m["mrgnet"].replace("\"variant\": \"mrgnet\",", &with);
            m.insert("mrgnet".into(), v);
        }));
        assert!(e.contains(want), "{e}");
    }
    // Nor zero delay, which version 2 added: read as an ordinary causal model, it would run
    // another model than the one trained.
    let e = load_err(&edited(|_, m| {
        let with = "\"variant\": \"mrgnet\", \"zero_delay\": true,";
        let v = m["mrgnet"].replace("\"variant\": \"mrgnet\",", with);
        m.insert("mrgnet".into(), v);
    }));
    assert!(
        e.contains("'zero_delay' needs format version 2; this file is version 1"),
        "{e}"
    );
    for (value, version, want) in [
        (
            "phases",
            4,
            "unknown upsample 'phases' (expected 'hold' or 'nearest')",
        ),
        (
            "nearest",
            1,
            "upsample 'nearest' needs format version 4; this file is version 1",
        ),
    ] {
        let e = load_err(&edited(|_, m| {
            let v = m["mrgnet"].replace(
                "\"version\": 1",
                &format!("\"upsample\": \"{value}\", \"version\": {version}"),
            );
            m.insert("mrgnet".into(), v);
        }));
        assert!(e.contains(want), "{e}");
    }
    // The 19 recorded variables need 19 inputs per arm (a version-4 file, which must say
    // whether it is zero-delay).
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"]
            .replace("\"version\": 1", "\"version\": 4")
            .replace(
                "\"variant\": \"mrgnet\",",
                "\"variant\": \"mrgnet\", \"arm_inputs\": \"matrix\", \"zero_delay\": false,",
            );
        m.insert("mrgnet".into(), v);
    }));
    assert!(
        e.contains("arm_dim 13 does not match arm_inputs 'matrix', which has 19 per arm"),
        "{e}"
    );
    // Centring takes the trial's mean pose, which a causal model does not have.
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"]
            .replace("\"version\": 1", "\"version\": 6")
            .replace("\"causal\": false", "\"causal\": true")
            .replace("\"arm_dim\": 13", "\"arm_dim\": 19")
            .replace(
                "\"variant\": \"mrgnet\",",
                "\"variant\": \"mrgnet\", \"arm_inputs\": \"matrix_centred\", \"zero_delay\": false,",
            );
        m.insert("mrgnet".into(), v);
    }));
    assert!(
        e.contains("arm_inputs 'matrix_centred' subtracts the trial's mean pose, so it applies to offline models only; this one is causal"),
        "{e}"
    );
    // NaN in a weight shows up when it is read (at session creation), naming the tensor.
    let w = Weights::from_bytes(
        "w.safetensors",
        &edited(|t, _| {
            let x = t.iter_mut().find(|x| x.0 == "fc.bias").unwrap();
            x.3[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
        }),
    )
    .unwrap();
    let s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w)
        .err()
        .unwrap()
        .to_string();
    assert!(s.contains("tensor 'fc.bias' has a non-finite value"), "{s}");
}

#[test]
fn an_ensemble_file_is_checked_member_by_member() {
    let members =
        |k: &'static str, version: u32, causal: bool| with_key("members", k, version, causal);
    for (k, version, causal, want) in [
        (
            "2",
            4,
            false,
            "'members' needs format version 5; this file is version 4",
        ),
        (
            "9",
            5,
            false,
            "'members' must be an integer from 1 to 8, got 9",
        ),
        (
            "2",
            5,
            true,
            "an ensemble (2 members) must be an offline or zero-delay model taking features; this \
             one is causal with a decision delay",
        ),
    ] {
        let e = load_err(&edited(members(k, version, causal)));
        assert!(e.contains(want), "{e}");
    }
    // A single model's tensors under an ensemble's config: member 0's are missing.
    let two = edited(members("2", 5, false));
    let w = Weights::from_bytes("w.safetensors", &two).unwrap();
    let s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w)
        .err()
        .unwrap()
        .to_string();
    assert!(
        s.contains("tensor 'member0.video_tcn.")
            && s.contains("is missing (variant mrgnet, 2 members"),
        "{s}"
    );
    // Metadata built by hand rather than parsed is checked as well.
    let mut w = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    w.meta.members = 0;
    let s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w)
        .err()
        .unwrap()
        .to_string();
    assert!(s.contains("0 members: a file holds one model"), "{s}");
}

#[test]
fn metadata_integers_outside_their_range_are_refused_by_name() {
    // Once a panic (an index past usize::MAX overflowed), now a range from docs/weights.md.
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"].replace(
            "\"left_first_column\": 38",
            "\"left_first_column\": 18446744073709551615",
        );
        m.insert("mrgnet".into(), v);
    }));
    assert!(
        e.contains(
            "'left_first_column' must be an integer from 0 to 10000, got 18446744073709551615"
        ),
        "{e}"
    );
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"].replace("\"source_rate_hz\": 30", "\"source_rate_hz\": 31");
        m.insert("mrgnet".into(), v);
    }));
    assert!(e.contains("the source rate a whole multiple of it"), "{e}");
    let e = load_err(&edited(|_, m| {
        let v = m["mrgnet"].replace("\"G1\"", "\"G1\u{feff}\"");
        m.insert("mrgnet".into(), v);
    }));
    assert!(e.contains("gesture name 1 'G1\\u{feff}'"), "{e}");
    // Names that would break a CSV header or a transcription line, or that show as nothing.
    for (name, shown) in [("G 1", "G 1"), ("G,1", "G,1"), ("\u{200b}", "\\u{200b}")] {
        let e = load_err(&edited(|_, m| {
            let v = m["mrgnet"].replace("\"G1\"", &format!("\"{name}\""));
            m.insert("mrgnet".into(), v);
        }));
        assert!(
            e.contains(&format!("gesture name 1 '{shown}' must be 1 to 32 letters")),
            "{e}"
        );
    }
    // A name listed twice, and a list whose length is not the class count: a header may list
    // a million names, refused by its length before any name is looked at.
    let gestures = |list: String| {
        edited(move |_, m| {
            let mut v: serde_json::Value = serde_json::from_str(&m["mrgnet"]).unwrap();
            v["gestures"] = serde_json::from_str(&list).unwrap();
            m.insert("mrgnet".into(), v.to_string());
        })
    };
    let twice = r#"["G1","G2","G3","G4","G5","G6","G8","G9","G10","G1"]"#;
    let e = load_err(&gestures(twice.into()));
    assert!(e.contains("gesture 'G1' is listed twice"), "{e}");
    let many = serde_json::to_string(&(0..1_000_000).map(|i| format!("g{i}")).collect::<Vec<_>>())
        .unwrap();
    // (Checked name by name against the ones before, as it was, this took minutes.)
    let e = load_err(&gestures(many));
    assert!(e.contains("1000000 gesture names for 10 classes"), "{e}");
    // The slowest sample rate allowed, and one below it.
    let rate = |hz: &str| {
        edited(|_, m| {
            let v = m["mrgnet"]
                .replace(
                    "\"sample_rate_hz\": 10",
                    &format!("\"sample_rate_hz\": {hz}"),
                )
                .replace(
                    "\"source_rate_hz\": 30",
                    &format!("\"source_rate_hz\": {hz}"),
                );
            m.insert("mrgnet".into(), v);
        })
    };
    assert!(Weights::from_bytes("w.safetensors", &rate("0.01")).is_ok());
    let e = load_err(&rate("0.001"));
    assert!(e.contains("the sample rate must be 0.01 to 1000 Hz"), "{e}");
    // A feature rate the model's samples cannot be taken from, or that is no whole step of the
    // source: refused; a whole multiple of the sample rate, dividing the source's, is read.
    let feature = |hz: &str| {
        edited(|_, m| {
            let v = m["mrgnet"].replacen(
                "\"sample_rate_hz\": 10",
                &format!("\"feature_rate_hz\": {hz}, \"sample_rate_hz\": 10"),
                1,
            );
            m.insert("mrgnet".into(), v);
        })
    };
    for hz in ["5", "15", "20", "60", "\"10\""] {
        let e = load_err(&feature(hz));
        assert!(e.contains("feature_rate_hz"), "{hz}: {e}");
    }
    let w = Weights::from_bytes("w.safetensors", &feature("30")).unwrap();
    assert_eq!((w.meta.feature_stride(), w.meta.sample_stride()), (1, 3));
}

#[test]
fn weights_that_overflow_are_an_error_not_a_result() {
    // Finite weights whose logits overflow float32: every probability would be NaN.
    let w = Weights::from_bytes(
        "w.safetensors",
        &edited(|t, _| {
            let x = t.iter_mut().find(|x| x.0 == "fc.weight").unwrap();
            for c in x.3.chunks_mut(4) {
                let v = f32::from_le_bytes(c.try_into().unwrap());
                c.copy_from_slice(&(v.signum() * 3e38).to_le_bytes());
            }
        }),
    )
    .unwrap();
    let s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap();
    let e = s
        .run(&Inputs {
            t: 5,
            video: Some(Video::Features(vec![0.5; 5 * 128])),
            left: Some(vec![0.5; 5 * 13]),
            right: Some(vec![0.5; 5 * 13]),
            speeds: Vec::new(),
        })
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("w.safetensors: the model's outputs are not finite")
            && e.contains("first appear in 'logits' at sample 0"),
        "{e}"
    );
}
