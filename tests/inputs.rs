//! Bad inputs get clear errors naming the file, tensor or line: truncated, corrupt or
//! mismatched weights; wrong kinematics; NaN; mismatched lengths; empty inputs.

mod common;

use std::collections::HashMap;
use std::path::PathBuf;

use common::{ctx, fixture};
use mrgnet::io::features::{read_features, Features};
use mrgnet::io::jigsaws::trial_from_parts;
use mrgnet::io::kinematics::{model_inputs, parse_kinematics};
use mrgnet::model::{Inputs, Session, Video, Weights};
use mrgnet::{Context, ContextOptions};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

use common::Entry;

/// The seed-0 golden weights, edited by `edit`, serialised again.
fn edited(edit: impl FnOnce(&mut Vec<Entry>, &mut HashMap<String, String>)) -> Vec<u8> {
    common::edited_case("features_mrgnet_seed0", edit)
}

/// The error of loading `bytes` as weights: the metadata is checked when the file is read,
/// each tensor when the session takes it.
fn load_err(bytes: &[u8]) -> String {
    let e = match Weights::from_bytes("w.safetensors", bytes) {
        Err(e) => e,
        Ok(w) => Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w)
            .err()
            .expect("must be refused"),
    };
    e.to_string()
}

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

/// An edit of the golden metadata: `key` set to the JSON `value` at `version` (with
/// `zero_delay`, which versions from 2 have), causal or not.
fn with_key(
    key: &'static str,
    value: &'static str,
    version: u32,
    causal: bool,
) -> impl FnOnce(&mut Vec<Entry>, &mut HashMap<String, String>) {
    move |_, m| {
        let mut v = m["mrgnet"].replace(
            "\"version\": 1",
            &format!("\"{key}\": {value}, \"version\": {version}"),
        );
        v = v.replace(
            "\"variant\": \"mrgnet\",",
            "\"variant\": \"mrgnet\", \"zero_delay\": false,",
        );
        if causal {
            v = v.replace("\"causal\": false", "\"causal\": true");
        }
        m.insert("mrgnet".into(), v);
    }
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

fn session() -> (Session, Weights) {
    let w = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    let _ = ctx();
    (
        Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap(),
        w,
    )
}

#[test]
fn inputs_that_do_not_fit_the_model_are_refused() {
    let (s, _) = session();
    let ok = |t: usize| Inputs {
        t,
        video: Some(Video::Features(vec![0.1; t * 128])),
        left: Some(vec![0.1; t * 13]),
        right: Some(vec![0.1; t * 13]),
        speeds: Vec::new(),
    };
    s.run(&ok(3)).unwrap();
    let e = s
        .run(&Inputs {
            t: 0,
            video: Some(Video::Features(vec![])),
            left: Some(vec![]),
            right: Some(vec![]),
            speeds: Vec::new(),
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("the trial has no samples"), "{e}");
    let mut x = ok(5);
    x.left = Some(vec![0.1; 4 * 13]);
    let e = s.run(&x).unwrap_err().to_string();
    assert!(
        e.contains("left-arm kinematics has 52 values, expected 5 samples x 13"),
        "{e}"
    );
    let mut x = ok(5);
    x.video = Some(Video::Features(vec![f32::NAN; 5 * 128]));
    assert!(s
        .run(&x)
        .unwrap_err()
        .to_string()
        .contains("video features contains NaN"));
    let mut x = ok(5);
    x.right = None;
    assert!(s
        .run(&x)
        .unwrap_err()
        .to_string()
        .contains("variant mrgnet needs right-arm kinematics"));
    let mut x = ok(5);
    x.video = Some(Video::Frames(vec![0.0; 5 * 3 * 64 * 64]));
    assert!(s
        .run(&x)
        .unwrap_err()
        .to_string()
        .contains("this model takes video as Features"));
}

#[test]
fn kinematics_shorter_than_the_video_is_refused() {
    let (_, w) = session();
    let row = vec!["0.25"; 76].join(" ");
    let kin = parse_kinematics("k.txt", &format!("{row}\n{row}\n{row}\n"), 76).unwrap();
    let e = model_inputs(&kin, &[0, 3], &[0, 3], &w.meta)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("k.txt: has 3 rows (frames), but frame 3 is needed"),
        "{e}"
    );
    let kin = parse_kinematics("k.txt", &format!("{}\n", vec!["0.25"; 70].join(" ")), 70).unwrap();
    let e = model_inputs(&kin, &[0], &[0], &w.meta)
        .unwrap_err()
        .to_string();
    assert!(e.contains("k.txt: 70 columns, the model expects 76"), "{e}");
}

#[test]
fn a_centred_model_takes_the_trials_mean_pose_off() {
    let mut w = Weights::load(&fixture(
        "features_mrgnet_bottleneck_matrix.weights.safetensors",
    ))
    .unwrap();
    // Row i holds i + column / 100: over rows 0, 3, ..., 15 the mean pose is 7.5 + column / 100.
    let text: String = (0..18)
        .map(|i| {
            let row: Vec<String> = (0..76)
                .map(|c| format!("{}", i as f64 + c as f64 / 100.0))
                .collect();
            row.join(" ") + "\n"
        })
        .collect();
    let kin = parse_kinematics("k.txt", &text, 76).unwrap();
    // Six feature rows at frames 0, 3, ..., 15; a model at a third of their rate takes rows 0
    // and 3 (frames 0 and 9), and centres on all six, as the training tool does.
    let feats = || Features {
        path: "f.safetensors".into(),
        t: 6,
        dim: 128,
        data: vec![0.5; 6 * 128],
        frames: Some((0..6).map(|r| 3 * r).collect()),
    };
    w.meta.sample_rate_hz = w.meta.feature_rate_hz / 3.0;
    let inputs = |meta: &mrgnet::config::WeightsMeta| {
        let t = trial_from_parts("T", feats(), Some(&kin), None, meta).unwrap();
        assert_eq!(t.frames, [0, 9]);
        (t.inputs.left.unwrap(), t.inputs.right.unwrap())
    };
    let plain = inputs(&w.meta);
    w.meta.model.arm_inputs = mrgnet::config::ArmInputs::MatrixCentred;
    let centred = inputs(&w.meta);
    let norm = w.meta.normalisation.clone().unwrap();
    let arms = [
        (
            w.meta.left_first_column,
            &norm.left_mean,
            &norm.left_std,
            &plain.0,
            &centred.0,
        ),
        (
            w.meta.right_first_column,
            &norm.right_mean,
            &norm.right_std,
            &plain.1,
            &centred.1,
        ),
    ];
    for (first, mean, std, plain, centred) in arms {
        let z = |x: f64, j: usize| ((x - mean[j] as f64) / std[j] as f64) as f32;
        for (s, frame) in [0.0, 9.0].into_iter().enumerate() {
            for j in 0..19 {
                let raw = frame + (first + j) as f64 / 100.0;
                let pose = 7.5 + (first + j) as f64 / 100.0;
                let want = if j < 12 { raw - pose } else { raw };
                assert!((plain[s * 19 + j] - z(raw, j)).abs() < 1e-5);
                assert!(
                    (centred[s * 19 + j] - z(want, j)).abs() < 1e-5,
                    "column {}, sample {s}: {} against {}",
                    first + j,
                    centred[s * 19 + j],
                    z(want, j)
                );
            }
        }
    }
    // A row the mean needs past the kinematics' end is refused like a sample's; a model that
    // does not centre needs only its samples.
    let e = model_inputs(&kin, &[0], &[0, 18], &w.meta)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("k.txt: has 18 rows (frames), but frame 18 is needed"),
        "{e}"
    );
    w.meta.model.arm_inputs = mrgnet::config::ArmInputs::Matrix;
    assert!(model_inputs(&kin, &[0], &[0, 18], &w.meta).is_ok());
}

#[test]
fn kinematics_past_the_range_of_f32_are_refused_by_line_or_frame() {
    let (_, mut w) = session();
    let row = vec!["0.25"; 76].join(" ");
    let e = parse_kinematics(
        "k.txt",
        &format!(
            "{row}
{}
",
            row.replacen("0.25", "1e39", 1)
        ),
        76,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("k.txt:2: '1e39' is beyond the range of f32"),
        "{e}"
    );
    // Finite in f32 as read, but not once z-scored by a small std.
    w.meta.normalisation.as_mut().unwrap().left_std[0] = 0.01;
    let mut big: Vec<&str> = vec!["0.25"; 76];
    big[w.meta.left_first_column] = "3e38";
    let kin = parse_kinematics(
        "k.txt",
        &format!(
            "{row}
{}
",
            big.join(" ")
        ),
        76,
    )
    .unwrap();
    let e = model_inputs(&kin, &[0, 1], &[0, 1], &w.meta)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("k.txt: frame 1: a kinematic value is too large"),
        "{e}"
    );
}

#[test]
fn features_files_are_checked() {
    let dir = std::env::temp_dir().join(format!("mrgnet-feat-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, tensors: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)>| {
        let views: Vec<(String, TensorView)> = tensors
            .iter()
            .map(|(n, d, s, b)| (n.to_string(), TensorView::new(*d, s.clone(), b).unwrap()))
            .collect();
        let p = dir.join(name);
        std::fs::write(&p, safetensors::serialize(views, None).unwrap()).unwrap();
        p
    };
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    // A split file: the trial's frames must be increasing.
    let p = write(
        "split.safetensors",
        vec![
            ("T1", Dtype::F32, vec![2, 3], f32s(&[0.0; 6])),
            (
                "T1.frames",
                Dtype::I32,
                vec![2],
                [9i32, 3].iter().flat_map(|x| x.to_le_bytes()).collect(),
            ),
        ],
    );
    let e = read_features(&p, Some("T1")).unwrap_err().to_string();
    assert!(e.contains("'T1.frames' must be increasing"), "{e}");
    let e = read_features(&p, Some("T2")).unwrap_err().to_string();
    assert!(e.contains("no features for trial 'T2'"), "{e}");
    let frames = |shape: Vec<usize>, v: &[i64]| {
        let rows: Vec<f32> = (0..v.len() * 3).map(|x| x as f32).collect();
        let p = write(
            "frames.safetensors",
            vec![
                ("T1", Dtype::F32, vec![v.len(), 3], f32s(&rows)),
                (
                    "T1.frames",
                    Dtype::I64,
                    shape,
                    v.iter().flat_map(|x| x.to_le_bytes()).collect(),
                ),
            ],
        );
        read_features(&p, Some("T1"))
    };
    // One frame number per row; none past the largest, so frame arithmetic cannot overflow.
    let e = frames(vec![1, 2], &[3, 6]).unwrap_err().to_string();
    assert!(
        e.contains("'T1.frames' must be one frame number per row, got shape [1, 2]"),
        "{e}"
    );
    let e = frames(vec![2], &[3, 1 << 33]).unwrap_err().to_string();
    assert!(
        e.contains("must be increasing frame numbers from 0 to 1073741824"),
        "{e}"
    );
    // Rows at a rate the model's cannot be taken from: 15 Hz rows for a 10 Hz model, and rows
    // unevenly spaced.
    for (fr, rows) in [
        ([80, 82, 84], "80 and 82 of rows 0 and 1 are 2"),
        ([80, 83, 85], "83 and 85 of rows 1 and 2 are 2"),
    ] {
        let e = frames(vec![3], &fr)
            .unwrap()
            .at_stride(3)
            .unwrap_err()
            .to_string();
        assert!(e.contains(&format!("frames.safetensors: its frame numbers (`.frames`) {rows} apart; the model takes a sample every 3 frames, so the rows must be evenly spaced by 3 or a divisor of it")), "{e}");
    }
    // Rows at the model's rate are all taken; at a multiple of it, every k-th from the first.
    let f = frames(vec![3], &[80, 83, 86])
        .unwrap()
        .at_stride(3)
        .unwrap();
    assert_eq!((f.t, f.frames.as_deref()), (3, Some(&[80, 83, 86][..])));
    let f = frames(vec![3], &[80, 83, 86])
        .unwrap()
        .at_stride(6)
        .unwrap();
    assert_eq!((f.t, f.frames.as_deref()), (2, Some(&[80, 86][..])));
    assert_eq!(f.data, [0.0, 1.0, 2.0, 6.0, 7.0, 8.0]);
    // A user's own files are read so: 15 Hz frame numbers for a 10 Hz model are refused, and
    // 30 Hz ones give every third row.
    let meta = Weights::load(&fixture("features_pure_vis.weights.safetensors"))
        .unwrap()
        .meta;
    let dim = meta.model.feature_dim;
    let own = |fr: &[i64]| {
        let p = write(
            "own.safetensors",
            vec![
                (
                    "x",
                    Dtype::F32,
                    vec![fr.len(), dim],
                    f32s(&vec![0.5; fr.len() * dim]),
                ),
                (
                    "x.frames",
                    Dtype::I64,
                    vec![fr.len()],
                    fr.iter().flat_map(|x| x.to_le_bytes()).collect(),
                ),
            ],
        );
        mrgnet::io::jigsaws::OwnFiles {
            features: Some(p),
            ..Default::default()
        }
        .load(&meta)
    };
    let e = own(&[80, 82, 84]).unwrap_err().to_string();
    assert!(e.contains("80 and 82 of rows 0 and 1 are 2 apart"), "{e}");
    let t = own(&[80, 81, 82, 83, 84, 85, 86]).unwrap();
    assert_eq!((t.frames, t.inputs.t), (vec![80, 83, 86], 3));
    let p = write(
        "nan.safetensors",
        vec![(
            "x",
            Dtype::F32,
            vec![2, 3],
            f32s(&[0.0, 1.0, f32::NAN, 0.0, 0.0, 0.0]),
        )],
    );
    let e = read_features(&p, None).unwrap_err().to_string();
    assert!(e.contains("tensor 'x' has a non-finite value"), "{e}");
    let p = write(
        "rank.safetensors",
        vec![("x", Dtype::F32, vec![6], f32s(&[0.0; 6]))],
    );
    assert!(read_features(&p, None)
        .unwrap_err()
        .to_string()
        .contains("features must be [T, D], got shape [6]"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_folder_of_frames_runs_a_frames_mode_model() {
    use mrgnet::io::frames::load_frames;
    let dir = std::env::temp_dir().join(format!("mrgnet-frames-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for i in 0..7u8 {
        let img = image::RgbImage::from_fn(80, 60, |x, y| {
            image::Rgb([(x as u8).wrapping_mul(3), (y as u8).wrapping_mul(4), i * 30])
        });
        img.save(dir.join(format!("frame_{i:04}.png"))).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
    // Every 3rd frame, resized to 64x64, normalised with the ImageNet statistics.
    let frames = load_frames(&dir, &[0, 3, 6], 64).unwrap();
    assert_eq!(frames.len(), 3 * 3 * 64 * 64);
    let blue_of_frame_6 = frames[2 * 3 * 64 * 64 + 2 * 64 * 64];
    assert!(
        (blue_of_frame_6 - (180.0 / 255.0 - 0.406) / 0.225).abs() < 1e-5,
        "{blue_of_frame_6}"
    );
    let e = load_frames(&dir, &[9], 64).unwrap_err().to_string();
    assert!(e.contains("has 7 frames, sample frame 9 is needed"), "{e}");

    let w = Weights::load(&fixture("frames_mrgnet.weights.safetensors")).unwrap();
    let s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap();
    let out = s
        .run(&Inputs {
            t: 3,
            video: Some(Video::Frames(frames)),
            left: Some(vec![0.0; 39]),
            right: Some(vec![0.0; 39]),
            speeds: Vec::new(),
        })
        .unwrap();
    assert_eq!(out.labels.len(), 3);
    assert!(out.probs.iter().all(|p| p.is_finite()));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn npy_features_are_read_and_checked() {
    use mrgnet::io::tensors::read_npy;
    let dir = std::env::temp_dir().join(format!("mrgnet-npy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let npy_with = |header: &str, body: &[u8]| {
        let mut header = header.to_string();
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend((header.len() as u16).to_le_bytes());
        b.extend(header.as_bytes());
        b.extend(body);
        b
    };
    let npy = |descr: &str, shape: &str, body: &[u8]| {
        let header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        npy_with(&header, body)
    };
    let vals: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let p = dir.join("f.npy");
    std::fs::write(&p, npy("<f4", "(3, 2)", &vals)).unwrap();
    let t = read_npy(&p).unwrap();
    assert_eq!(
        (t.shape.clone(), t.data.clone()),
        (vec![3, 2], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    );
    let f = read_features(&p, None).unwrap();
    assert_eq!((f.t, f.dim, f.frames), (3, 2, None));
    std::fs::write(&p, npy("<f4", "(3, 2)", &vals[..20])).unwrap();
    assert!(read_npy(&p)
        .unwrap_err()
        .to_string()
        .contains("needs 24 bytes of data, the file has 20 (truncated?)"));
    std::fs::write(&p, npy("<i8", "(3,)", &[0; 24])).unwrap();
    assert!(read_npy(&p)
        .unwrap_err()
        .to_string()
        .contains("dtype must be little-endian float32 or float16"));
    // Headers as other writers spell them: double quotes, no space after a colon. Fortran
    // order is refused however it is spaced; the dtype is the 'descr' value's, not any text.
    let err = |header: &str| {
        std::fs::write(&p, npy_with(header, &vals)).unwrap();
        read_npy(&p).map(|t| t.shape).map_err(|e| e.to_string())
    };
    assert_eq!(
        err("{\"descr\":\"<f4\",\"fortran_order\":False,\"shape\":(2,3)}"),
        Ok(vec![2, 3])
    );
    let e = err("{'descr':'<f4','fortran_order':True,'shape':(3, 2)}").unwrap_err();
    assert!(e.contains("Fortran order is not supported"), "{e}");
    let e =
        err("{'descr': '>f4', 'fortran_order': False, 'shape': (3, 2), 'x': '<f4'}").unwrap_err();
    assert!(
        e.contains("dtype must be little-endian float32 or float16"),
        "{e}"
    );
    // A .npy file is told by its magic, whatever its name.
    let upper = dir.join("F.NPY");
    std::fs::write(&upper, npy("<f4", "(3, 2)", &vals)).unwrap();
    assert_eq!(read_features(&upper, None).unwrap().t, 3);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn live_lines_that_are_not_a_frame_name_their_line() {
    use mrgnet::io::live::{parse_line, read_line, MAX_LINE_BYTES};
    let mut meta = Weights::load(&fixture("features_mrgnet_zero_delay.weights.safetensors"))
        .unwrap()
        .meta;
    // The fixture's normalisation is the identity; a real position's std is near 1 cm.
    meta.normalisation.as_mut().unwrap().left_std[0] = 0.01;
    let n = mrgnet::io::live::columns(&meta);
    assert_eq!(n, 76 + 128);
    let line = |v: &str, at: usize| {
        let mut t = vec!["0.5"; n];
        t[at] = v;
        t.join(" ")
    };
    let f = parse_line("stdin", 3, &line("0.5", 0), &meta).unwrap();
    assert_eq!(f.features.as_ref().map(Vec::len), Some(128));
    assert!(f.arms.is_some());
    let err = |l: &str| parse_line("stdin", 7, l, &meta).unwrap_err().to_string();
    for (l, want) in [
        (line("nan", 5), "stdin:7: NaN or infinite value 'nan'"),
        (line("-inf", 80), "stdin:7: NaN or infinite value '-inf'"),
        (line("x1", 2), "stdin:7: 'x1' is not a number"),
        (
            line("1e39", 100),
            "stdin:7: '1e39' is beyond the range of f32",
        ),
        // Finite in f32, but not once z-scored.
        (
            line("3e38", meta.left_first_column),
            "stdin:7: a kinematic value is too large",
        ),
        (
            vec!["0.5"; 76].join(" "),
            "stdin:7: 76 numbers, expected 204: 76 kinematic columns and 128 video features",
        ),
        (String::new(), "stdin:7: 0 numbers, expected 204"),
    ] {
        assert!(err(&l).contains(want), "{}", err(&l));
    }

    // Lines are read up to a cap, so input without newlines cannot grow memory without bound.
    let text = format!("1 2\r\n3\n{}", "9".repeat(MAX_LINE_BYTES + 1));
    let mut r = std::io::Cursor::new(text.into_bytes());
    let mut buf = String::new();
    assert!(read_line(&mut r, "stdin", 1, &mut buf).unwrap());
    assert_eq!(buf, "1 2");
    assert!(read_line(&mut r, "stdin", 2, &mut buf).unwrap());
    assert_eq!(buf, "3");
    let e = read_line(&mut r, "stdin", 3, &mut buf).unwrap_err();
    assert!(
        e.to_string().contains("stdin:3: line longer than 1 MiB"),
        "{e}"
    );
    let mut r = std::io::Cursor::new(b"4 5\n\xff\n".to_vec());
    assert!(read_line(&mut r, "stdin", 1, &mut buf).unwrap());
    let e = read_line(&mut r, "stdin", 2, &mut buf).unwrap_err();
    assert!(e.to_string().contains("stdin:2: not UTF-8 text"), "{e}");
    assert!(!read_line(&mut r, "stdin", 3, &mut buf).unwrap());
}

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

/// Features without frame numbers are placed from the transcription's first frame; rows that
/// run on well past its last most likely start earlier, and are refused rather than read
/// against the wrong kinematics and labels. One row past it is dropped, as rounding leaves.
/// `rows` kinematics rows of small values, as text, and parsed.
fn small_kinematics(rows: usize) -> (String, mrgnet::io::kinematics::Kinematics) {
    let text: String = (0..rows)
        .map(|i| vec![format!("{}", i as f64 / 1000.0); 76].join(" ") + "\n")
        .collect();
    let kin = parse_kinematics("k.txt", &text, 76).unwrap();
    (text, kin)
}

/// The transcription the placement tests read: frames 60 to 150.
const FRAMES_60_TO_150: &str = "60 120 G1\n121 150 G2\n";

fn transcribed_60_to_150() -> Option<(String, Vec<mrgnet::io::transcription::Segment>)> {
    let segs = mrgnet::io::transcription::parse_transcription("T.txt", FRAMES_60_TO_150).unwrap();
    Some(("T.txt".to_string(), segs))
}

/// `t` rows of features without frame numbers, as a plain .npy gives them.
fn plain_features(t: usize) -> Features {
    Features {
        path: "f.npy".into(),
        t,
        dim: 128,
        data: vec![0.5; t * 128],
        frames: None,
    }
}

#[test]
fn plain_features_that_run_past_the_transcription_are_refused() {
    let w = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    let (text, kin) = small_kinematics(300);
    let (truth, feats) = (transcribed_60_to_150, plain_features);
    // Frames 60, 63, ..., 150, and one row more (153).
    for t in [31, 32] {
        let trial = trial_from_parts("T", feats(t), Some(&kin), truth(), &w.meta).unwrap();
        assert_eq!((trial.frames[0], trial.frames.len()), (60, 31));
    }
    let e = trial_from_parts("T", feats(61), Some(&kin), truth(), &w.meta)
        .map(|_| ())
        .expect_err("refused")
        .to_string();
    assert!(
        e.starts_with("f.npy: 61 rows without frame numbers, placed from the transcription's first frame 60 one every 3 frames, run 30 rows past its last frame 150"),
        "{e}"
    );
    assert!(e.contains("--start-frame"), "{e}");
    // On the command line, a first frame given is the user's word: the same rows from frame 63,
    // up to the transcription's end (but not from one that leaves its start unscored).
    let dir = std::env::temp_dir().join(format!("mrgnet-placed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let data: Vec<u8> = vec![0.5f32; 61 * 128]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let view = TensorView::new(Dtype::F32, vec![61, 128], &data).unwrap();
    let bytes = safetensors::serialize(vec![("x", view)], None).unwrap();
    std::fs::write(dir.join("f.safetensors"), bytes).unwrap();
    std::fs::write(dir.join("T.txt"), FRAMES_60_TO_150).unwrap();
    std::fs::write(dir.join("k.txt"), &text).unwrap();
    let own = |start_frame| {
        mrgnet::io::jigsaws::OwnFiles {
            features: Some(dir.join("f.safetensors")),
            transcription: Some(dir.join("T.txt")),
            kinematics: Some(dir.join("k.txt")),
            start_frame,
            ..Default::default()
        }
        .load(&w.meta)
    };
    let e = own(None).map(|_| ()).expect_err("refused").to_string();
    assert!(e.contains("run 30 rows past its last frame 150"), "{e}");
    let t = own(Some(63)).unwrap();
    assert_eq!((t.frames[0], t.frames.len()), (63, 30));
    let e = own(Some(90)).map(|_| ()).expect_err("refused").to_string();
    assert!(
        e.contains("f.safetensors: its rows start at frame 90, 30 frames after the transcription's first frame (60)"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn inputs_that_leave_part_of_the_transcription_uncovered_are_refused() {
    let w = Weights::load(&fixture("features_mrgnet_seed0.weights.safetensors")).unwrap();
    assert_eq!(w.meta.sample_stride(), 3);
    let (text, kin) = small_kinematics(300);
    let (truth, feats) = (transcribed_60_to_150, plain_features);
    // Rows from frame 60 one every 3: 30 end at 147, within a row's step of the
    // transcription's last frame (the release's own files end up to 3 frames early): kept.
    let trial = trial_from_parts("T", feats(30), Some(&kin), truth(), &w.meta).unwrap();
    assert_eq!(*trial.frames.last().unwrap(), 147);
    // 29 end at 144, and would be scored as if the trial stopped there.
    let e = trial_from_parts("T", feats(29), Some(&kin), truth(), &w.meta)
        .map(|_| ())
        .expect_err("refused")
        .to_string();
    assert!(
        e.starts_with("f.npy: its rows end at frame 144, 6 frames before the transcription's last frame (150)"),
        "{e}"
    );
    // Rows with frame numbers of their own that start later than the transcription, likewise;
    // and a --start-frame, which places rows without them, is refused beside them.
    let numbered = |from: usize| Features {
        frames: Some((0..30).map(|i| from + 3 * i).collect()),
        ..feats(30)
    };
    assert!(trial_from_parts("T", numbered(63), Some(&kin), truth(), &w.meta).is_ok());
    let e = trial_from_parts("T", numbered(66), Some(&kin), truth(), &w.meta)
        .map(|_| ())
        .expect_err("refused")
        .to_string();
    assert!(
        e.starts_with("f.npy: its rows start at frame 66, 6 frames after the transcription's first frame (60)"),
        "{e}"
    );
    // A kinematics-only model's samples come from the kinematics: those too short are named.
    let pk = Weights::load(&fixture("features_pure_kin.weights.safetensors")).unwrap();
    let dir = std::env::temp_dir().join(format!("mrgnet-short-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("T.txt"), FRAMES_60_TO_150).unwrap();
    let own = |rows: usize| {
        let lines: Vec<&str> = text.lines().take(rows).collect();
        std::fs::write(dir.join("k.txt"), lines.join("\n")).unwrap();
        mrgnet::io::jigsaws::OwnFiles {
            kinematics: Some(dir.join("k.txt")),
            transcription: Some(dir.join("T.txt")),
            ..Default::default()
        }
        .load(&pk.meta)
    };
    // A --start-frame beside features that carry their frame numbers would be ignored.
    let data: Vec<u8> = vec![0.5f32; 30 * 128]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let frames: Vec<u8> = (0..30i32)
        .flat_map(|i| (60 + 3 * i).to_le_bytes())
        .collect();
    let bytes = safetensors::serialize(
        vec![
            (
                "T",
                TensorView::new(Dtype::F32, vec![30, 128], &data).unwrap(),
            ),
            (
                "T.frames",
                TensorView::new(Dtype::I32, vec![30], &frames).unwrap(),
            ),
        ],
        None,
    )
    .unwrap();
    std::fs::write(dir.join("split.safetensors"), bytes).unwrap();
    std::fs::write(dir.join("k.txt"), &text).unwrap();
    let split = |start_frame| {
        mrgnet::io::jigsaws::OwnFiles {
            trial: Some("T".into()),
            features: Some(dir.join("split.safetensors")),
            kinematics: Some(dir.join("k.txt")),
            transcription: Some(dir.join("T.txt")),
            start_frame,
            ..Default::default()
        }
        .load(&w.meta)
    };
    assert_eq!(split(None).unwrap().frames[0], 60);
    let e = split(Some(60))
        .map(|_| ())
        .expect_err("refused")
        .to_string();
    assert!(
        e.contains("--start-frame places rows without frame numbers; "),
        "{e}"
    );
    assert_eq!(*own(150).unwrap().frames.last().unwrap(), 147);
    let e = own(100).map(|_| ()).expect_err("refused").to_string();
    assert!(
        e.starts_with(&format!(
            "{}: its rows end at frame 99, 51 frames before the transcription's last frame (150)",
            dir.join("k.txt").display()
        )),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rows_finer_than_the_feature_rate_are_reported_at_their_own_step() {
    // A model at a third of its 10 Hz feature rate that gives every row the nearest sample's
    // outputs, given features at 30 Hz (a divisor of its sample stride, so accepted).
    let mut w = Weights::load(&fixture(
        "features_mrgnet_bottleneck_matrix.weights.safetensors",
    ))
    .unwrap();
    w.meta.sample_rate_hz = w.meta.feature_rate_hz / 3.0;
    w.meta.upsample = mrgnet::config::Upsample::Nearest;
    let (_, kin) = small_kinematics(200);
    let feats = Features {
        path: "f.safetensors".into(),
        t: 90,
        dim: 128,
        data: vec![0.5; 90 * 128],
        frames: Some((60..150).collect()),
    };
    let segs =
        mrgnet::io::transcription::parse_transcription("T.txt", "60 120 G1\n121 149 G2\n").unwrap();
    let trial = trial_from_parts(
        "T",
        feats,
        Some(&kin),
        Some(("T.txt".into(), segs)),
        &w.meta,
    )
    .unwrap();
    let _ = ctx();
    let s = Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap();
    let p = mrgnet::report::predict(&s, &trial).unwrap();
    // One output per 30 Hz row, 1/30 s apart, the last standing for its own frame only.
    assert_eq!((p.frames.len(), p.stride, p.rate_hz), (90, 1, 30.0));
    assert_eq!(p.segments.last().unwrap().end, 149);
}
