//! Video as a folder of frames (png/jpg), one file per 30 Hz frame in name order: the sampled
//! frames are resized to the model's square input (bilinear), scaled to [0, 1] and normalised
//! with the ImageNet mean and std, as the training tool's frames mode expects.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The image files of a folder, sorted by name.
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
    files.sort();
    if files.is_empty() {
        return Err(Error::file(&shown, "no .png or .jpg frames in this folder"));
    }
    Ok(files)
}

/// `[T, 3, size, size]` for the given frame numbers (indices into the sorted files).
pub fn load_frames(dir: &Path, frames: &[usize], size: usize) -> Result<Vec<f32>> {
    let files = list_frames(dir)?;
    let cap = crate::io::read::max_input_bytes();
    let bytes = (frames.len() as u64).saturating_mul((3 * size * size * 4) as u64);
    if bytes > cap {
        return Err(Error::file(
            dir.display(),
            format!(
                "{} frames of 3x{size}x{size} take {} MiB, more than the input cap of {} MiB; raise it with --max-input-mib N or {}=N",
                frames.len(),
                bytes >> 20,
                cap >> 20,
                crate::io::read::MAX_INPUT_ENV
            ),
        ));
    }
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
    Ok(out)
}
