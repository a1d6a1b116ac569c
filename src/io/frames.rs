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
    let mut out = Vec::with_capacity(frames.len() * 3 * size * size);
    for &f in frames {
        let path = files.get(f).ok_or_else(|| {
            Error::file(
                dir.display(),
                format!("has {} frames, sample frame {f} is needed", files.len()),
            )
        })?;
        let img = image::open(path)
            .map_err(|e| Error::file(path.display(), format!("cannot decode image: {e}")))?;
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
