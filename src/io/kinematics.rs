//! JIGSAWS kinematics: 76 whitespace-separated columns per row, one row per 30 Hz video frame,
//! plain `.txt` or gzip-compressed. Turned into the model's inputs per arm as the weights'
//! metadata says (`model.arm_inputs`: the paper's 13, with the rotation matrix as ZYX Euler
//! angles; the 19 as recorded, or less the trial's mean pose; or 7 without rotation), then
//! z-scored.

use std::path::Path;

use crate::config::{ArmInputs, Normalisation, WeightsMeta};
use crate::error::{shown, Error, Result};

/// Rows of a kinematics file, `columns` values each.
#[derive(Debug, Clone)]
pub struct Kinematics {
    pub path: String,
    pub columns: usize,
    pub rows: Vec<f64>,
}

impl Kinematics {
    pub fn len(&self) -> usize {
        self.rows.len() / self.columns
    }
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
    pub fn row(&self, i: usize) -> &[f64] {
        &self.rows[i * self.columns..(i + 1) * self.columns]
    }
}

pub use crate::io::read::{decode_text, read_text};

/// Parse kinematics text; every row must have `columns` finite numbers. Blank lines may only
/// end the file: row i is frame i, so a gap would shift every row after it.
pub fn parse_kinematics(path: &str, text: &str, columns: usize) -> Result<Kinematics> {
    let mut rows = Vec::new();
    let mut blank = None;
    for (n, line) in text.lines().enumerate() {
        let at = || format!("{path}:{}", n + 1);
        if line.trim().is_empty() {
            blank = blank.or(Some(n + 1));
            continue;
        }
        if let Some(b) = blank {
            return Err(Error::file(
                format!("{path}:{b}"),
                "a blank line before more rows: each row is a 30 Hz frame, so the rows after \
                 it would be read a frame off",
            ));
        }
        let before = rows.len();
        for tok in line.split_whitespace() {
            rows.push(parse_value(tok, at)?);
        }
        let got = rows.len() - before;
        if got != columns {
            return Err(Error::file(
                at(),
                format!("{got} columns, expected {columns} (JIGSAWS kinematics have 76)"),
            ));
        }
    }
    if rows.is_empty() {
        return Err(Error::file(path, "no kinematics rows"));
    }
    Ok(Kinematics {
        path: path.to_string(),
        columns,
        rows,
    })
}

/// One number of a kinematics row (a file's or a live stream's): finite, and within f32's
/// range, since the model computes in f32 and a value past it would reach the GPU as infinity.
pub fn parse_value(tok: &str, at: impl Fn() -> String) -> Result<f64> {
    let v: f64 = tok
        .parse()
        .map_err(|_| Error::file(at(), format!("'{}' is not a number", shown(tok))))?;
    if !v.is_finite() {
        return Err(Error::file(
            at(),
            format!("NaN or infinite value '{}'", shown(tok)),
        ));
    }
    if (v as f32).is_infinite() {
        return Err(Error::file(
            at(),
            format!("'{}' is beyond the range of f32", shown(tok)),
        ));
    }
    Ok(v)
}

/// What a row whose z-scored inputs overflow f32 is told.
pub const Z_OVERFLOW: &str =
    "a kinematic value is too large: z-scored, it is beyond the range of f32";

pub fn read_kinematics(path: &Path, columns: usize) -> Result<Kinematics> {
    parse_kinematics(&path.display().to_string(), &read_text(path)?, columns)
}

/// ZYX Euler angles (roll, pitch, yaw) of a row-major rotation matrix, as the training tool:
/// roll = atan2(R32, R33), pitch = asin(-R31), yaw = atan2(R21, R11).
pub fn rotation_to_euler(r: &[f64]) -> [f64; 3] {
    [
        r[7].atan2(r[8]),
        (-r[6]).clamp(-1.0, 1.0).asin(),
        r[3].atan2(r[0]),
    ]
}

/// The pose variables of an arm's 19: position (3) and rotation matrix (9).
pub const POSE: usize = 12;

/// Each arm's pose to subtract, left then right (`matrix_centred`: the trial's mean).
pub type ArmPoses = [[f64; POSE]; 2];

/// What models other than `matrix_centred` subtract: nothing.
pub const NO_POSE: ArmPoses = [[0.0; POSE]; 2];

/// Each arm's mean pose over the rows at `trial_rows` (in range, at least one), what a
/// `matrix_centred` model subtracts, as the training tool centres a trial.
fn mean_poses(kin: &Kinematics, trial_rows: &[usize], meta: &WeightsMeta) -> ArmPoses {
    let mut poses = NO_POSE;
    for (pose, first) in poses
        .iter_mut()
        .zip([meta.left_first_column, meta.right_first_column])
    {
        for &f in trial_rows {
            for (p, x) in pose.iter_mut().zip(&kin.row(f)[first..first + POSE]) {
                *p += x;
            }
        }
        pose.iter_mut().for_each(|p| *p /= trial_rows.len() as f64);
    }
    poses
}

/// One arm's raw inputs from a row (`kind.width()` of them), the arm's 19 variables starting
/// at `first`, appended to `out`; `pose` is what `matrix_centred` subtracts.
pub fn arm_inputs(
    row: &[f64],
    first: usize,
    kind: ArmInputs,
    pose: &[f64; POSE],
    out: &mut Vec<f64>,
) {
    let a = &row[first..first + 19];
    match kind {
        ArmInputs::Euler => {
            out.extend(&a[0..3]);
            out.extend(rotation_to_euler(&a[3..12]));
            out.extend(&a[12..19]);
        }
        ArmInputs::Matrix => out.extend(a),
        ArmInputs::MatrixCentred => {
            out.extend(a[..POSE].iter().zip(pose).map(|(x, p)| x - p));
            out.extend(&a[POSE..]);
        }
        ArmInputs::NoRotation => {
            out.extend(&a[0..3]);
            out.extend(&a[12..15]);
            out.push(a[18]);
        }
    }
}

/// `[T, arm_dim]` z-scored inputs of both arms at the given 30 Hz frame numbers; a
/// `matrix_centred` model's trial pose is the mean over the rows at `trial_rows`, every row the
/// trial is read at (`frames` among them): a features file's rows, as the training tool
/// centres, or without one, every feature-rate row from the start to the end of the inputs.
pub fn model_inputs(
    kin: &Kinematics,
    frames: &[usize],
    trial_rows: &[usize],
    meta: &WeightsMeta,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let norm = meta
        .normalisation
        .as_ref()
        .ok_or_else(|| Error::shape("kinematics", "the weights have no kinematic normalisation"))?;
    if kin.columns != meta.kin_columns {
        return Err(Error::file(
            &kin.path,
            format!(
                "{} columns, the model expects {}",
                kin.columns, meta.kin_columns
            ),
        ));
    }
    // Only a centred model reads the rows between its samples.
    let centred = meta.model.arm_inputs == ArmInputs::MatrixCentred;
    let needed = if centred { trial_rows } else { &[] };
    if let Some(&f) = frames.iter().chain(needed).find(|&&f| f >= kin.len()) {
        return Err(Error::file(&kin.path, format!("has {} rows (frames), but frame {f} is needed: video and kinematics lengths do not match", kin.len())));
    }
    let poses = match (centred, trial_rows.is_empty()) {
        (false, _) => NO_POSE,
        (true, true) => {
            return Err(Error::usage(
                "arm_inputs 'matrix_centred': no rows of the trial to take its mean pose over",
            ))
        }
        (true, false) => mean_poses(kin, trial_rows, meta),
    };
    let n = frames.len() * meta.model.arm_dim;
    let (mut left, mut right) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for &f in frames {
        let (l, r) = row_inputs(kin.row(f), meta, norm, &poses)
            .ok_or_else(|| Error::file(&kin.path, format!("frame {f}: {Z_OVERFLOW}")))?;
        left.extend(l);
        right.extend(r);
    }
    Ok((left, right))
}

/// Both arms' `arm_dim` z-scored inputs from one row of `meta.kin_columns` values (a live
/// stream's row, with [`NO_POSE`]; `model_inputs` applies the same to every sample of a file),
/// `poses` subtracted as `arm_inputs` does; `None` if one overflows.
pub fn row_inputs(
    row: &[f64],
    meta: &WeightsMeta,
    norm: &Normalisation,
    poses: &ArmPoses,
) -> Option<(Vec<f32>, Vec<f32>)> {
    let kind = meta.model.arm_inputs;
    let z = |first: usize, pose: &[f64; POSE], mean: &[f32], std: &[f32]| -> Vec<f32> {
        let mut x = Vec::with_capacity(kind.width());
        arm_inputs(row, first, kind, pose, &mut x);
        x.iter()
            .zip(mean.iter().zip(std))
            .map(|(x, (m, s))| ((x - *m as f64) / *s as f64) as f32)
            .collect()
    };
    let (l, r) = (
        z(
            meta.left_first_column,
            &poses[0],
            &norm.left_mean,
            &norm.left_std,
        ),
        z(
            meta.right_first_column,
            &poses[1],
            &norm.right_mean,
            &norm.right_std,
        ),
    );
    // None where a value, finite as read, overflows f32 once z-scored ([`Z_OVERFLOW`]).
    l.iter().chain(&r).all(|x| x.is_finite()).then_some((l, r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_of_known_rotations() {
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let rz = [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0];
        let e = rotation_to_euler(&rz);
        assert!(e[0].abs() < 1e-12 && e[1].abs() < 1e-12 && (e[2] - 0.3).abs() < 1e-12);
        let rx = [1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c];
        let e = rotation_to_euler(&rx);
        assert!((e[0] - 0.3).abs() < 1e-12 && e[1].abs() < 1e-12 && e[2].abs() < 1e-12);
    }

    #[test]
    fn each_kind_of_arm_inputs_takes_its_columns() {
        // Column j holds j, but for an identity rotation (Euler angles 0) of the arm at 38.
        let mut row: Vec<f64> = (0..76).map(|j| j as f64).collect();
        row[41..50].copy_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let pose: [f64; POSE] = std::array::from_fn(|j| j as f64);
        let got = |kind| {
            let mut x = Vec::new();
            arm_inputs(&row, 38, kind, &pose, &mut x);
            x
        };
        let euler = [
            38.0, 39.0, 40.0, 0.0, 0.0, 0.0, 50.0, 51.0, 52.0, 53.0, 54.0, 55.0, 56.0,
        ];
        assert_eq!(got(ArmInputs::Euler), euler);
        assert_eq!(got(ArmInputs::Matrix), row[38..57]);
        assert_eq!(
            got(ArmInputs::NoRotation),
            [38.0, 39.0, 40.0, 50.0, 51.0, 52.0, 56.0]
        );
        // Only the centred kind takes the pose off, and only from the 12 pose variables.
        let centred: Vec<f64> = (0..19)
            .map(|j| row[38 + j] - if j < POSE { j as f64 } else { 0.0 })
            .collect();
        assert_eq!(got(ArmInputs::MatrixCentred), centred);
        for kind in [
            ArmInputs::Euler,
            ArmInputs::Matrix,
            ArmInputs::NoRotation,
            ArmInputs::MatrixCentred,
        ] {
            assert_eq!(got(kind).len(), kind.width());
        }
    }

    #[test]
    fn bad_rows_name_the_line() {
        let row = vec!["0.5"; 76].join(" ");
        let short = vec!["0.5"; 75].join(" ");
        let err = parse_kinematics("k.txt", &format!("{row}\n{short}\n"), 76)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "k.txt:2: 75 columns, expected 76 (JIGSAWS kinematics have 76)"
        );
        let err = parse_kinematics(
            "k.txt",
            &format!("{row}\n{}\n", row.replacen("0.5", "nan", 1)),
            76,
        )
        .unwrap_err()
        .to_string();
        assert!(err.starts_with("k.txt:2: NaN"), "{err}");
        let err = parse_kinematics("k.txt", &format!("{}\n", row.replacen("0.5", "x1", 1)), 76)
            .unwrap_err()
            .to_string();
        assert!(err.contains("k.txt:1: 'x1' is not a number"), "{err}");
        assert!(parse_kinematics("k.txt", "\n\n", 76)
            .unwrap_err()
            .to_string()
            .contains("no kinematics rows"));
        // Blank lines may end the file, but not stand between rows (nor before the first).
        let kin = parse_kinematics("k.txt", &format!("{row}\n{row}\n\n \n"), 76).unwrap();
        assert_eq!(kin.len(), 2);
        for text in [format!("{row}\n\n  \n{row}\n"), format!("\n{row}\n")] {
            let err = parse_kinematics("k.txt", &text, 76)
                .unwrap_err()
                .to_string();
            let line = if text.starts_with('\n') { 1 } else { 2 };
            assert!(
                err.starts_with(&format!("k.txt:{line}: a blank line before more rows")),
                "{err}"
            );
        }
    }
}
