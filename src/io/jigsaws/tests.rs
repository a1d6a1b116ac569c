//! The JIGSAWS layout's and placement's unit tests.

use super::place::*;
use super::*;
use crate::config::Upsample;
use crate::io::features::Features;
use crate::model::Weights;
use crate::trial::{SpeedRun, Video};

fn pure_kin_meta() -> WeightsMeta {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/features_pure_kin.weights.safetensors");
    Weights::load(&p).unwrap().meta
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mrgnet-own-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_trial_listed_twice_in_a_fold_is_refused() {
    let d = scratch("split-twice");
    let split = d.join("Suturing/splits/split_1");
    std::fs::create_dir_all(d.join("Suturing/transcriptions")).unwrap();
    std::fs::create_dir_all(&split).unwrap();
    std::fs::write(split.join("test.txt"), "Suturing_B001\nSuturing_B002\n\n").unwrap();
    let ds = Dataset::open(&d, "Suturing").unwrap();
    assert_eq!(
        ds.test_trials(1).unwrap(),
        ["Suturing_B001", "Suturing_B002"]
    );
    std::fs::write(
        split.join("test.txt"),
        "Suturing_B001\nSuturing_B002\nSuturing_B001\n",
    )
    .unwrap();
    let want = format!(
        "{}:3: trial 'Suturing_B001' is listed twice",
        split.join("test.txt").display()
    );
    assert_eq!(ds.test_trials(1).unwrap_err().to_string(), want);
    // Looking for the fold that tests a trial reports it too, rather than "no fold".
    assert_eq!(ds.split_of("Suturing_C001").unwrap_err().to_string(), want);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn rows_with_frame_numbers_outside_the_transcription_are_dropped() {
    // A whole video's rows (frames 1, 4, ..., 58) of which frames 4 to 30 are transcribed.
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/features_mrgnet_seed0.weights.safetensors");
    let meta = Weights::load(&p).unwrap().meta;
    let dim = meta.model.feature_dim;
    let feats = |frames: Vec<usize>| Features {
        path: "f.safetensors".into(),
        t: frames.len(),
        dim,
        data: (0..frames.len() * dim).map(|i| (i / dim) as f32).collect(),
        frames: Some(frames),
    };
    let row = vec!["0.5"; 76].join(" ");
    let kin =
        crate::io::kinematics::parse_kinematics("k.txt", &vec![row; 70].join("\n"), 76).unwrap();
    let segs =
        crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 30 G2\n").unwrap();
    let truth = || Some(("t.txt".into(), segs.clone()));
    let whole: Vec<usize> = (0..20).map(|i| 1 + 3 * i).collect();
    let t = trial_from_parts("T", feats(whole), Some(&kin), truth(), &meta).unwrap();
    assert_eq!(t.frames, vec![4, 7, 10, 13, 16, 19, 22, 25, 28]);
    // The first row kept is the video's second (frame 4), the last its ninth.
    let Some(Video::Features(v)) = &t.inputs.video else {
        panic!("features")
    };
    assert_eq!((v[0], v[v.len() - 1]), (1.0, 9.0));
    // Rows placed by --start-frame before the transcription lose the same rows.
    let mut placed = feats(vec![0; 20]);
    placed.frames = None;
    let span = Some(transcribed_span(&segs));
    let (video, fr, _, _) = features_at_samples(placed.clone(), 1, true, span, &meta).unwrap();
    assert_eq!(fr, t.frames);
    let Video::Features(v) = video else {
        panic!("features")
    };
    assert_eq!((v[0], v[v.len() - 1]), (1.0, 9.0));
    // Rows that miss the transcription altogether are refused, naming the file.
    let late: Vec<usize> = (40..50).collect();
    let e = trial_from_parts("T", feats(late), Some(&kin), truth(), &meta).unwrap_err();
    assert_eq!(
        e.to_string(),
        "f.safetensors: none of its 10 rows (frames 40 to 49) lies within the \
         transcription's frames 4 to 30"
    );
    let e = features_at_samples(placed, 40, true, span, &meta).unwrap_err();
    assert_eq!(
        e.to_string(),
        "f.safetensors: none of its 20 rows (from frame 40) lies within the \
         transcription's frames 4 to 30"
    );
}

#[test]
fn features_without_frame_numbers_are_placed_as_for_own_files() {
    // What a browser gives: a plain [T, D] tensor, the kinematics text and a transcription.
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/features_mrgnet_seed0.weights.safetensors");
    let meta = Weights::load(&p).unwrap().meta;
    let dim = meta.model.feature_dim;
    // Ten rows: one more than the transcription spans (frame 31), as rounding can leave.
    let feats = Features {
        path: "f.npy".into(),
        t: 10,
        dim,
        data: vec![0.5; 10 * dim],
        frames: None,
    };
    let row = vec!["0.5"; 76].join(" ");
    let kin =
        crate::io::kinematics::parse_kinematics("k.txt", &vec![row; 40].join("\n"), 76).unwrap();
    let segs =
        crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 30 G2\n").unwrap();
    let t = trial_from_parts("T", feats, Some(&kin), Some(("t.txt".into(), segs)), &meta).unwrap();
    // From the first transcribed frame, every third, the row past frame 30 dropped.
    assert_eq!(t.frames, vec![4, 7, 10, 13, 16, 19, 22, 25, 28]);
    assert_eq!(t.inputs.t, 9);
    // A model at a third of the feature rate reads the same rows at 10 Hz and takes every
    // third, rather than taking them as rows at its own rate.
    let mut slow = meta.clone();
    slow.sample_rate_hz = slow.source_rate_hz / 9.0;
    let feats = Features {
        path: "f.npy".into(),
        t: 10,
        dim,
        data: (0..10 * dim).map(|x| x as f32).collect(),
        frames: None,
    };
    let segs =
        crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 30 G2\n").unwrap();
    let t = trial_from_parts("T", feats, Some(&kin), Some(("t.txt".into(), segs)), &slow).unwrap();
    assert_eq!(t.frames, vec![4, 13, 22]);
    let Some(Video::Features(v)) = &t.inputs.video else {
        panic!("features expected")
    };
    assert_eq!(v[dim], 3.0 * dim as f32);
    assert_eq!(t.rows.unwrap().sample_of_row.len(), 9);
}

#[test]
fn a_model_with_speeds_gets_the_trial_at_each_from_the_rows_between_its_samples() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/features_mrgnet_seed0.weights.safetensors");
    let mut meta = Weights::load(&p).unwrap().meta;
    meta.sample_rate_hz = meta.source_rate_hz / 9.0;
    meta.speeds = vec![0.75, 1.0, 1.25];
    let dim = meta.model.feature_dim;
    // Ten rows at 10 Hz from frame 4; each row's features hold its row number.
    let feats = Features {
        path: "f.npy".into(),
        t: 10,
        dim,
        data: (0..10 * dim).map(|x| (x / dim) as f32).collect(),
        frames: None,
    };
    let rows: Vec<String> = (0..40)
        .map(|f| vec![format!("{f}"); 76].join(" "))
        .collect();
    let kin = crate::io::kinematics::parse_kinematics("k.txt", &rows.join("\n"), 76).unwrap();
    let segs =
        crate::io::transcription::parse_transcription("t.txt", "4 20 G1\n21 31 G2\n").unwrap();
    let t = trial_from_parts("T", feats, Some(&kin), Some(("t.txt".into(), segs)), &meta).unwrap();
    assert_eq!(t.frames, vec![4, 13, 22, 31]);
    let speeds = &t.inputs.speeds;
    assert_eq!(
        speeds.iter().map(|r| r.speed).collect::<Vec<_>>(),
        [0.75, 1.25]
    );
    // As the training tool's speed_rows: rows 0, 2, 4, 6, 9 (2.25 apart) and 0, 3, 7 (3.75).
    let first = |r: &SpeedRun| match &r.inputs.video {
        Some(Video::Features(v)) => v.chunks(dim).map(|row| row[0] as usize).collect::<Vec<_>>(),
        _ => panic!("features expected"),
    };
    assert_eq!(first(&speeds[0]), [0, 2, 4, 6, 9]);
    // Rows read at their own rate: at 30 Hz, 6.75 rows apart (the same times, finer).
    let at_30hz: Vec<usize> = (0..30).collect();
    assert_eq!(meta.speed_rows(&at_30hz, 0.75), [0, 6, 13, 20, 27]);
    assert_eq!(first(&speeds[1]), [0, 3, 7]);
    // Own samples at rows 0, 3, 6, 9: row 3 is as near rows 2 and 4 (the later); 6 is row 6.
    assert_eq!(speeds[0].nearest, [0, 2, 3, 4]);
    assert_eq!(speeds[1].nearest, [0, 1, 2, 2]);
    // The arms at each run's own frames (the kinematics' row is its frame number).
    assert_eq!(speeds[1].inputs.t, 3);
    assert_eq!(
        speeds[1].inputs.left.as_ref().unwrap().len(),
        3 * meta.model.arm_dim
    );
    // Features with a row per sample only leave nothing to run at another speed from.
    let sparse = Features {
        path: "s.safetensors".into(),
        t: 4,
        dim,
        data: vec![0.5; 4 * dim],
        frames: Some(vec![4, 13, 22, 31]),
    };
    let segs = crate::io::transcription::parse_transcription("t.txt", "4 31 G1\n").unwrap();
    let err = trial_from_parts("T", sparse, Some(&kin), Some(("t.txt".into(), segs)), &meta)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("s.safetensors") && err.contains("only a row per sample"),
        "{err}"
    );
}

#[test]
fn nearest_samples_take_the_later_of_two_as_near() {
    // As the training tool's `nearest`: strides 3 and 2, and rows past the last sample.
    let rows: Vec<usize> = (0..8).collect();
    assert_eq!(nearest_samples(&[0, 3, 6], &rows), [0, 0, 1, 1, 1, 2, 2, 2]);
    assert_eq!(nearest_samples(&[0, 2, 4], &rows[..6]), [0, 1, 1, 2, 2, 2]);
    assert_eq!(holding_samples(&[0, 3, 6], &rows), [0, 0, 0, 1, 1, 1, 2, 2]);
}

#[test]
fn a_model_that_takes_every_third_row_is_scored_at_every_row() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/features_pure_vis.weights.safetensors");
    let mut meta = Weights::load(&p).unwrap().meta;
    // One sample every 9 frames (3.3 Hz) from features every 3 (10 Hz).
    meta.sample_rate_hz = meta.source_rate_hz / 9.0;
    let dim = meta.model.feature_dim;
    let frames: Vec<usize> = (0..8).map(|i| 4 + 3 * i).collect();
    let feats = Features {
        path: "split.safetensors".into(),
        t: 8,
        dim,
        data: (0..8 * dim).map(|x| x as f32).collect(),
        frames: Some(frames),
    };
    let segs =
        crate::io::transcription::parse_transcription("t.txt", "4 12 G1\n13 27 G2\n").unwrap();
    let t = trial_from_parts("T", feats, None, Some(("t.txt".into(), segs)), &meta).unwrap();
    assert_eq!(t.frames, vec![4, 13, 22]);
    let Some(Video::Features(v)) = &t.inputs.video else {
        panic!("features expected")
    };
    assert_eq!(
        (v[0], v[dim], v[2 * dim]),
        (0.0, 3.0 * dim as f32, 6.0 * dim as f32)
    );
    let s = t.rows.as_ref().unwrap();
    assert_eq!(s.sample_of_row, [0, 0, 0, 1, 1, 1, 2, 2]);
    assert_eq!(s.truth.as_deref(), Some(&[0, 0, 0, 1, 1, 1, 1, 1][..]));
    // Sample 0 says G2 (1): the rows it holds are wrong, the others right.
    let m = t.score(&[1, 1, 1]).unwrap().unwrap();
    assert_eq!(m.accuracy, 5.0 / 8.0 * 100.0);
    let e = t.score(&[1, 1]).unwrap_err().to_string();
    assert!(e.contains("'T': 2 labels for 3 samples"), "{e}");
    assert_eq!(s.frames, (0..8).map(|i| 4 + 3 * i).collect::<Vec<_>>());
    // The same 8 rows and transcription, for another model.
    let again = |meta: &WeightsMeta| {
        let feats = Features {
            path: "split.safetensors".into(),
            t: 8,
            dim,
            data: vec![0.0; 8 * dim],
            frames: Some((0..8).map(|i| 4 + 3 * i).collect()),
        };
        let segs =
            crate::io::transcription::parse_transcription("t.txt", "4 12 G1\n13 27 G2\n").unwrap();
        trial_from_parts("T", feats, None, Some(("t.txt".into(), segs)), meta).unwrap()
    };
    // With `upsample: nearest`, rows 1 and 2 after a sample are nearer it and the next.
    meta.upsample = Upsample::Nearest;
    let n = again(&meta);
    assert_eq!(
        n.rows.as_ref().unwrap().sample_of_row,
        [0, 0, 1, 1, 1, 2, 2, 2]
    );
    // Row 2 (frame 10, G1) takes sample 1's G2: 7 of 8 right.
    assert_eq!(
        n.score(&[0, 1, 1]).unwrap().unwrap().accuracy,
        7.0 / 8.0 * 100.0
    );
    meta.upsample = Upsample::Hold;
    // A model at the features' rate is scored at its samples.
    meta.sample_rate_hz = meta.source_rate_hz / 3.0;
    let t = again(&meta);
    assert!(t.rows.is_none() && t.truth.as_deref() == Some(&[0, 0, 0, 1, 1, 1, 1, 1][..]));
}

#[test]
fn own_files_name_the_trial_after_the_first_input() {
    let f = OwnFiles {
        kinematics: Some("x/Suturing_B001.txt.gz".into()),
        features: Some("y/feats.npy".into()),
        ..Default::default()
    };
    assert!(!f.is_empty());
    assert_eq!(f.trial_name(), "Suturing_B001");
    // As a browser names them: no folder, or one of another system's.
    assert_eq!(trial_named_after("Suturing_B001.txt"), "Suturing_B001");
    assert_eq!(trial_named_after("C:\\data\\k.txt.gz"), "k");
    assert_eq!(trial_named_after("feats.npy"), "feats");
    let named = OwnFiles {
        trial: Some("mine".into()),
        ..f
    };
    assert_eq!(named.trial_name(), "mine");
    assert!(OwnFiles::default().is_empty());
    assert_eq!(OwnFiles::default().trial_name(), "trial");
}

#[test]
fn own_files_sample_the_transcribed_span_at_the_model_rate() {
    let d = scratch("span");
    let row = vec!["0.5"; 76].join(" ");
    let kin = d.join("k.txt");
    std::fs::write(&kin, vec![row; 40].join("\n")).unwrap();
    let tr = d.join("t.txt");
    std::fs::write(&tr, "4 20 G1\n21 30 G2\n").unwrap();
    let meta = pure_kin_meta();
    let files = OwnFiles {
        kinematics: Some(kin.clone()),
        transcription: Some(tr),
        ..Default::default()
    };
    let t = files.load(&meta).unwrap();
    // Every third row from the first transcribed frame to the last.
    assert_eq!(t.frames, vec![4, 7, 10, 13, 16, 19, 22, 25, 28]);
    assert_eq!(t.inputs.t, 9);
    let g1 = meta.gestures.iter().position(|g| g == "G1").unwrap();
    assert_eq!(t.truth.as_ref().unwrap()[..6], [g1; 6]);
    assert!(t.rows.is_none());
    // A model below its 10 Hz feature rate takes every third of those rows and is scored at
    // all of them, as when it reads features.
    let mut slow = meta.clone();
    slow.sample_rate_hz = slow.source_rate_hz / 9.0;
    let t = files.load(&slow).unwrap();
    assert_eq!(t.frames, vec![4, 13, 22]);
    let s = t.rows.as_ref().unwrap();
    assert_eq!(s.sample_of_row, [0, 0, 0, 1, 1, 1, 2, 2, 2]);
    assert_eq!(s.truth.as_ref().map(Vec::len), Some(9));
    // Rows placed by --start-frame before the transcription are dropped, on the grid it set.
    let early = OwnFiles {
        start_frame: Some(2),
        ..files.clone()
    };
    assert_eq!(
        early.load(&meta).unwrap().frames,
        vec![5, 8, 11, 14, 17, 20, 23, 26, 29]
    );
    // --start-frame moves the first sample; without a transcription the rows set the end.
    let later = OwnFiles {
        kinematics: Some(kin),
        start_frame: Some(30),
        ..Default::default()
    };
    assert_eq!(later.load(&meta).unwrap().frames, vec![30, 33, 36, 39]);
    let past = OwnFiles {
        start_frame: Some(usize::MAX),
        ..later.clone()
    };
    let e = past.load(&meta).unwrap_err().to_string();
    assert!(
        e.contains("--start-frame 18446744073709551615 is past the largest frame number"),
        "{e}"
    );
    let none = OwnFiles {
        transcription: files.transcription.clone(),
        ..Default::default()
    };
    let e = none.load(&meta).unwrap_err().to_string();
    assert!(
        e.contains("needs the robot's kinematics: --kinematics"),
        "{e}"
    );
    std::fs::remove_dir_all(d).ok();
}

#[test]
fn features_place_a_kinematics_only_models_own_files_as_its_data_folder_trial() {
    use safetensors::tensor::{Dtype, TensorView};
    let d = scratch("kin-feats");
    let meta = pure_kin_meta();
    let dim = meta.model.feature_dim;
    let text: String = (0..60)
        .map(|i| vec![format!("{}", i as f64 / 100.0); 76].join(" ") + "\n")
        .collect();
    std::fs::write(d.join("k.txt"), &text).unwrap();
    std::fs::write(d.join("t.txt"), "4 30 G1\n31 40 G2\n").unwrap();
    // Rows from frame 2, every third: the first within the transcription is frame 5, one
    // after its first frame (4), where the kinematics alone would start.
    let data: Vec<u8> = vec![0.5f32; 16 * dim]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let frames: Vec<u8> = (0..16i32).flat_map(|i| (2 + 3 * i).to_le_bytes()).collect();
    let bytes = safetensors::serialize(
        vec![
            (
                "T",
                TensorView::new(Dtype::F32, vec![16, dim], &data).unwrap(),
            ),
            (
                "T.frames",
                TensorView::new(Dtype::I32, vec![16], &frames).unwrap(),
            ),
        ],
        None,
    )
    .unwrap();
    std::fs::write(d.join("f.safetensors"), bytes).unwrap();
    let files = OwnFiles {
        trial: Some("T".into()),
        kinematics: Some(d.join("k.txt")),
        features: Some(d.join("f.safetensors")),
        transcription: Some(d.join("t.txt")),
        ..Default::default()
    };
    let got = files.load(&meta).unwrap();
    let kin = read_kinematics(&d.join("k.txt"), meta.kin_columns).unwrap();
    let truth = Some((
        "t.txt".to_string(),
        read_transcription(&d.join("t.txt")).unwrap(),
    ));
    let feats = read_features(&d.join("f.safetensors"), Some("T")).unwrap();
    let want = trial_from_parts("T", feats, Some(&kin), truth, &meta).unwrap();
    assert_eq!(got.frames, want.frames);
    assert_eq!(got.frames[0], 5);
    assert_eq!(got.inputs.left, want.inputs.left);
    assert_eq!(got.truth, want.truth);
    // The features are not the model's input: it takes no video.
    assert!(got.inputs.video.is_none());
    let alone = OwnFiles {
        features: None,
        ..files
    };
    assert_eq!(alone.load(&meta).unwrap().frames[0], 4);
    std::fs::remove_dir_all(d).ok();
}

#[test]
fn kinematics_alone_are_placed_as_own_files_without_features() {
    let d = scratch("kin-alone");
    // Rows that differ, so that a sample taken from the wrong row shows.
    let text: String = (0..40)
        .map(|i| vec![format!("{}", i as f64 / 100.0); 76].join(" ") + "\n")
        .collect();
    std::fs::write(d.join("k.txt"), &text).unwrap();
    std::fs::write(d.join("t.txt"), "4 20 G1\n21 30 G2\n").unwrap();
    let kin = crate::io::kinematics::parse_kinematics("k.txt", &text, 76).unwrap();
    let segs = read_transcription(&d.join("t.txt")).unwrap();
    let mut slow = pure_kin_meta();
    slow.sample_rate_hz = slow.source_rate_hz / 9.0;
    for meta in [pure_kin_meta(), slow] {
        let files = OwnFiles {
            kinematics: Some(d.join("k.txt")),
            transcription: Some(d.join("t.txt")),
            ..Default::default()
        };
        let want = files.load(&meta).unwrap();
        let truth = Some(("t.txt".to_string(), segs.clone()));
        let got = trial_from_kinematics("k", &kin, truth, &meta).unwrap();
        assert_eq!(got.frames, want.frames);
        assert_eq!(got.inputs.left, want.inputs.left);
        assert_eq!(got.inputs.right, want.inputs.right);
        assert_eq!(got.truth, want.truth);
        let rows = |t: &Trial| t.rows.as_ref().map(|r| r.sample_of_row.clone());
        assert_eq!(rows(&got), rows(&want));
        // Without a transcription the first row is frame 0.
        assert_eq!(
            trial_from_kinematics("k", &kin, None, &meta)
                .unwrap()
                .frames[0],
            0
        );
    }
    // Kinematics that end before the transcription does are named.
    let half: String = text.lines().take(20).map(|l| format!("{l}\n")).collect();
    let short = crate::io::kinematics::parse_kinematics("short.txt", &half, 76).unwrap();
    let truth = Some(("t.txt".to_string(), segs.clone()));
    let e = trial_from_kinematics("k", &short, truth, &pure_kin_meta()).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("short.txt: its rows end at frame"),
        "{e}"
    );
    // A model that takes video is refused without features.
    let mut vis = pure_kin_meta();
    vis.model.variant = crate::config::Variant::PureVis;
    let e = trial_from_kinematics("k", &kin, None, &vis)
        .unwrap_err()
        .to_string();
    assert!(e.contains("'k': this model needs video features"), "{e}");
    std::fs::remove_dir_all(d).ok();
}
