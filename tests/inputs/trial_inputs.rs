//! Kinematics, features, frames and live lines that do not fit the model.

use super::*;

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
