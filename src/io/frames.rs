//! Video as a folder of frames (png/jpg), one file per 30 Hz frame in name order: the sampled
//! frames are resized to the model's square input (bilinear), scaled to [0, 1] and normalised
//! with the ImageNet mean and std, as the training tool's frames mode expects.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// `a` against `b` with runs of digits compared as numbers, so `frame_2` comes before
/// `frame_10` as an exporter that does not pad its numbers means it to; names equal so far
/// are then compared as text.
fn natural_order(a: &str, b: &str) -> std::cmp::Ordering {
    use std::cmp::Ordering;
    let (mut x, mut y) = (a, b);
    while let (Some(cx), Some(cy)) = (x.chars().next(), y.chars().next()) {
        let order = if cx.is_ascii_digit() && cy.is_ascii_digit() {
            let run = |s: &str| s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
            let (nx, ny) = (run(x), run(y));
            let (dx, dy) = (
                x[..nx].trim_start_matches('0'),
                y[..ny].trim_start_matches('0'),
            );
            // Numbers of any length: fewer digits is smaller, then digit by digit.
            let o = dx.len().cmp(&dy.len()).then_with(|| dx.cmp(dy));
            (x, y) = (&x[nx..], &y[ny..]);
            o
        } else {
            (x, y) = (&x[cx.len_utf8()..], &y[cy.len_utf8()..]);
            cx.cmp(&cy)
        };
        if order != Ordering::Equal {
            return order;
        }
    }
    x.len().cmp(&y.len()).then_with(|| a.cmp(b))
}

/// The image files of a folder, in the order of their names with numbers compared as numbers
/// (`frame_2.png` before `frame_10.png`).
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let shown = dir.display().to_string();
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::file(&shown, format!("cannot list the frames folder: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    files.sort_by(|a, b| natural_order(&a.to_string_lossy(), &b.to_string_lossy()));
    if files.is_empty() {
        return Err(Error::file(&shown, "no .png or .jpg frames in this folder"));
    }
    Ok(files)
}

/// `[T, 3, size, size]` for the given frame numbers (indices into the sorted files).
pub fn load_frames(dir: &Path, frames: &[usize], size: usize) -> Result<Vec<f32>> {
    let files = list_frames(dir)?;
    let bytes = (frames.len() as u64).saturating_mul((3 * size * size * 4) as u64);
    let what = format!("{} frames of 3x{size}x{size}", frames.len());
    if let Some(m) = crate::io::read::over_cap(&what, bytes) {
        return Err(Error::file(dir.display(), m));
    }
    let cap = crate::io::read::max_input_bytes();
    let mut out = Vec::with_capacity(frames.len() * 3 * size * size);
    for &f in frames {
        let path = files.get(f).ok_or_else(|| {
            Error::file(
                dir.display(),
                format!("has {} frames, sample frame {f} is needed", files.len()),
            )
        })?;
        let bad =
            |e: image::ImageError| Error::file(path.display(), format!("cannot decode image: {e}"));
        let bytes = crate::io::read::read_file(path)?;
        let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| Error::io(path.display(), "read", &e))?;
        // A small file may declare a huge image: bound what decoding may allocate.
        let mut limits = image::Limits::default();
        limits.max_alloc = Some(cap);
        reader.limits(limits);
        let img = reader.decode().map_err(bad)?;
        normalised(&img, size, &mut out);
    }
    Ok(out)
}

/// One image as the model takes it: resized to `size` x `size` (bilinear), scaled to [0, 1],
/// normalised with the ImageNet mean and std, channels first; appended to `out`.
fn normalised(img: &image::DynamicImage, size: usize, out: &mut Vec<f32>) {
    let rgb = img
        .resize_exact(
            size as u32,
            size as u32,
            image::imageops::FilterType::Triangle,
        )
        .to_rgb8();
    for c in 0..3 {
        out.extend(
            rgb.pixels()
                .map(|p| (p[c] as f32 / 255.0 - MEAN[c]) / STD[c]),
        );
    }
}

/// Frames in memory, `[N, height, width, 3]` RGB bytes (what a video decoder gives), as
/// [`load_frames`] takes a folder's: `[T, 3, size, size]` for the given frame numbers.
pub fn rgb_frames(
    rgb: &[u8],
    (n, height, width): (usize, usize, usize),
    frames: &[usize],
    size: usize,
) -> Result<Vec<f32>> {
    let per = height * width * 3;
    if height == 0 || width == 0 || rgb.len() != n * per {
        return Err(Error::usage(format!(
            "frames: {} bytes for {n} frames of {height}x{width}x3",
            rgb.len()
        )));
    }
    let mut out = Vec::with_capacity(frames.len() * 3 * size * size);
    for &f in frames {
        let bytes = rgb.get(f * per..(f + 1) * per).ok_or_else(|| {
            Error::usage(format!("frames: {n} frames, sample frame {f} is needed"))
        })?;
        let img = image::RgbImage::from_raw(width as u32, height as u32, bytes.to_vec())
            .ok_or_else(|| Error::usage(format!("frames: frame {f} is not {height}x{width}x3")))?;
        normalised(&image::DynamicImage::ImageRgb8(img), size, &mut out);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::natural_order;

    #[test]
    fn numbers_in_frame_names_sort_as_numbers() {
        let mut names = [
            "f_10.png",
            "f_2.png",
            "f_1.png",
            "f_0002.png",
            "g.png",
            "f_100.png",
        ];
        names.sort_by(|a, b| natural_order(a, b));
        assert_eq!(
            names,
            [
                "f_1.png",
                "f_0002.png",
                "f_2.png",
                "f_10.png",
                "f_100.png",
                "g.png"
            ]
        );
        let padded = ["frame_0009.png", "frame_0010.png"];
        assert_eq!(
            natural_order(padded[0], padded[1]),
            std::cmp::Ordering::Less
        );
        let long = "9".repeat(40);
        assert_eq!(
            natural_order(&format!("a{long}"), "a1"),
            std::cmp::Ordering::Greater
        );
    }
}
