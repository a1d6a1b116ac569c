//! A trial's inputs against its transcription: rows past it, parts it leaves uncovered, finer rows.

use super::*;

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
