//! JIGSAWS kinematics: 76 whitespace-separated columns per row, one row per 30 Hz video frame,
//! plain `.txt` or gzip-compressed. Turned into the model's 13 inputs per arm as the weights'
//! metadata says: position, rotation matrix -> ZYX Euler angles, velocities, gripper; z-scored.

use std::path::Path;

use crate::config::{Normalisation, WeightsMeta};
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

/// Parse kinematics text; every row must have `columns` finite numbers.
pub fn parse_kinematics(path: &str, text: &str, columns: usize) -> Result<Kinematics> {
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let at = || format!("{path}:{}", n + 1);
        let before = rows.len();
        for tok in line.split_whitespace() {
            rows.push(parse_value(tok, at)?);
        }
        let got = rows.len() - before;
        if got != 0 && got != columns {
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

/// One arm's 13 raw inputs from a row, the arm's 19 variables starting at `first`.
pub fn arm_inputs(row: &[f64], first: usize) -> [f64; 13] {
    let a = &row[first..first + 19];
    let e = rotation_to_euler(&a[3..12]);
    [
        a[0], a[1], a[2], e[0], e[1], e[2], a[12], a[13], a[14], a[15], a[16], a[17], a[18],
    ]
}

/// `[T, 13]` z-scored inputs of both arms at the given 30 Hz frame numbers.
pub fn model_inputs(
    kin: &Kinematics,
    frames: &[usize],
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
    if let Some(&f) = frames.iter().find(|&&f| f >= kin.len()) {
        return Err(Error::file(&kin.path, format!("has {} rows (frames), but sample frame {f} is needed: video and kinematics lengths do not match", kin.len())));
    }
    let mut left = Vec::with_capacity(frames.len() * 13);
    let mut right = Vec::with_capacity(frames.len() * 13);
    for &f in frames {
        let (l, r) = row_inputs(kin.row(f), meta, norm)
            .ok_or_else(|| Error::file(&kin.path, format!("frame {f}: {Z_OVERFLOW}")))?;
        left.extend(l);
        right.extend(r);
    }
    Ok((left, right))
}

/// Both arms' 13 z-scored inputs from one row of `meta.kin_columns` values (a live stream's
/// row; `model_inputs` applies the same to every sample of a file); `None` if one overflows.
pub fn row_inputs(
    row: &[f64],
    meta: &WeightsMeta,
    norm: &Normalisation,
) -> Option<([f32; 13], [f32; 13])> {
    let z = |first: usize, mean: &[f32], std: &[f32]| -> [f32; 13] {
        let x = arm_inputs(row, first);
        std::array::from_fn(|j| ((x[j] - mean[j] as f64) / std[j] as f64) as f32)
    };
    let (l, r) = (
        z(meta.left_first_column, &norm.left_mean, &norm.left_std),
        z(meta.right_first_column, &norm.right_mean, &norm.right_std),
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
    }
}
