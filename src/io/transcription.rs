//! JIGSAWS transcriptions: `start end G#` per line, 30 Hz frame numbers, inclusive.

use std::path::Path;

use crate::error::{shown, Error, Result};

/// The largest frame number accepted anywhere (414 days at 30 Hz), so that frame arithmetic (a
/// segment's end, a sample's frame) cannot overflow, even in a 32-bit usize (wasm32).
pub const MAX_FRAME: usize = 1 << 30;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segment {
    pub start: usize,
    pub end: usize,
    pub gesture: String,
}

pub fn parse_transcription(path: &str, text: &str) -> Result<Vec<Segment>> {
    let mut segs: Vec<Segment> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let at = || format!("{path}:{}", n + 1);
        let parts: Vec<&str> = line.split_whitespace().collect();
        if parts.is_empty() {
            continue;
        }
        if parts.len() != 3 {
            return Err(Error::file(
                at(),
                format!("expected 'start end gesture', got '{}'", shown(line.trim())),
            ));
        }
        let (Ok(start), Ok(end)) = (parts[0].parse::<usize>(), parts[1].parse::<usize>()) else {
            return Err(Error::file(
                at(),
                format!(
                    "frame numbers must be non-negative integers, got '{}'",
                    shown(line.trim())
                ),
            ));
        };
        if end < start {
            return Err(Error::file(
                at(),
                format!("segment ends ({end}) before it starts ({start})"),
            ));
        }
        if end > MAX_FRAME {
            return Err(Error::file(
                at(),
                format!("frame {end} is past the largest frame number, {MAX_FRAME}"),
            ));
        }
        if let Some(prev) = segs.last() {
            if start <= prev.end {
                let (why, rule) = if start < prev.start {
                    ("starts before", "; segments must be in order")
                } else {
                    ("overlaps", "")
                };
                return Err(Error::file(
                    at(),
                    format!(
                        "segment starting at {start} {why} the previous one ({} to {}){rule}",
                        prev.start, prev.end
                    ),
                ));
            }
        }
        segs.push(Segment {
            start,
            end,
            gesture: parts[2].to_string(),
        });
    }
    if segs.is_empty() {
        return Err(Error::file(path, "no segments"));
    }
    Ok(segs)
}

pub fn read_transcription(path: &Path) -> Result<Vec<Segment>> {
    let shown = path.display().to_string();
    let text = crate::io::read::read_text(path)?;
    parse_transcription(&shown, &text)
}

/// The class index of each sample frame; a frame in no segment, or a gesture the model does not
/// know, is an error.
pub fn labels_at(
    path: &str,
    segs: &[Segment],
    frames: &[usize],
    gestures: &[String],
) -> Result<Vec<usize>> {
    frames
        .iter()
        .map(|&f| {
            let i = segs.partition_point(|s| s.start <= f);
            let seg = i
                .checked_sub(1)
                .map(|i| &segs[i])
                .filter(|s| f <= s.end)
                .ok_or_else(|| {
                    // Where the frame falls, so that the gap can be found in the file.
                    let place = match (i.checked_sub(1).map(|b| &segs[b]), segs.get(i)) {
                        (Some(b), Some(a)) => format!(
                            "between the segment ending at {} and the one starting at {}",
                            b.end, a.start
                        ),
                        (Some(b), None) => {
                            format!("after the last segment, which ends at {}", b.end)
                        }
                        (None, Some(a)) => {
                            format!("before the first segment, which starts at {}", a.start)
                        }
                        (None, None) => "the transcription has no segments".into(),
                    };
                    Error::file(
                        path,
                        format!("frame {f} lies in no transcribed segment: {place}"),
                    )
                })?;
            gestures
                .iter()
                .position(|g| *g == seg.gesture)
                .ok_or_else(|| {
                    Error::file(
                        path,
                        format!(
                            "gesture '{}' (the segment from {} to {}) is not one of the model's {}",
                            shown(&seg.gesture),
                            seg.start,
                            seg.end,
                            gestures.join(" ")
                        ),
                    )
                })
        })
        .collect()
}

/// Per-sample labels back to a transcription. A sample at frame `f` stands for the frames up to
/// the next sample; the last one for `stride` frames.
pub fn segments_from_labels(
    labels: &[usize],
    frames: &[usize],
    gestures: &[String],
    stride: usize,
) -> Result<Vec<Segment>> {
    if labels.len() != frames.len()
        || frames.windows(2).any(|w| w[1] <= w[0])
        || labels.iter().any(|&l| l >= gestures.len())
    {
        return Err(Error::usage(format!(
            "segments need one increasing frame number per label and labels below {}: {} labels, {} frames",
            gestures.len(),
            labels.len(),
            frames.len()
        )));
    }
    let mut out = Vec::new();
    let mut i = 0;
    while i < labels.len() {
        let mut j = i;
        while j + 1 < labels.len() && labels[j + 1] == labels[i] {
            j += 1;
        }
        let end = if j + 1 < frames.len() {
            frames[j + 1] - 1
        } else {
            frames[j] + stride - 1
        };
        out.push(Segment {
            start: frames[i],
            end,
            gesture: gestures[labels[i]].clone(),
        });
        i = j + 1;
    }
    Ok(out)
}

pub fn format_transcription(segs: &[Segment]) -> String {
    segs.iter()
        .map(|s| format!("{} {} {}\n", s.start, s.end, s.gesture))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let g: Vec<String> = ["G1", "G2"].iter().map(|s| s.to_string()).collect();
        let segs = parse_transcription("t.txt", "10 15 G1\n16 30 G2\n").unwrap();
        let frames = [10, 13, 16, 19, 22];
        let labels = labels_at("t.txt", &segs, &frames, &g).unwrap();
        assert_eq!(labels, vec![0, 0, 1, 1, 1]);
        let back = segments_from_labels(&labels, &frames, &g, 3).unwrap();
        assert!(segments_from_labels(&labels, &[10, 13], &g, 3).is_err());
        assert_eq!(format_transcription(&back), "10 15 G1\n16 24 G2\n");
        let e = labels_at("t.txt", &segs, &[31], &g)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(
                "frame 31 lies in no transcribed segment: after the last segment, which ends at 30"
            ),
            "{e}"
        );
        let gap = parse_transcription(
            "t.txt",
            "10 15 G1
20 30 G2
",
        )
        .unwrap();
        let e = labels_at("t.txt", &gap, &[17], &g).unwrap_err().to_string();
        assert!(
            e.contains("between the segment ending at 15 and the one starting at 20"),
            "{e}"
        );
        let e = labels_at("t.txt", &gap, &[3], &g).unwrap_err().to_string();
        assert!(
            e.contains("before the first segment, which starts at 10"),
            "{e}"
        );
        // A field past the gesture is refused, and the line is shown escaped and cut short.
        let e = parse_transcription(
            "t.txt",
            "10 15 G1
16 30 G2 extra
",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("t.txt:2:") && e.contains("got '16 30 G2 extra'"),
            "{e}"
        );
        let long = format!("16 30 G2 \u{1b}[31m{}", "x".repeat(5000));
        let e = parse_transcription("t.txt", &long).unwrap_err().to_string();
        assert!(!e.contains('\u{1b}') && e.len() < 300, "{e}");
        // The release's CRLF lines with a space before the line end are three fields.
        assert_eq!(
            parse_transcription("t.txt", "80 219 G1 \r\n")
                .unwrap()
                .len(),
            1
        );
        let e = parse_transcription("t.txt", "10 15 G1\n12 30 G2\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("t.txt:2:") && e.contains("overlaps the previous one (10 to 15)"),
            "{e}"
        );
        let e = parse_transcription("t.txt", "10 15 G1\n2 8 G2\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.txt:2: segment starting at 2 starts before the previous one"),
            "{e}"
        );
        let e = parse_transcription("t.txt", "10 1073741825 G1\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.txt:1: frame 1073741825 is past the largest frame number"),
            "{e}"
        );
        let e = labels_at(
            "t.txt",
            &parse_transcription("t.txt", "0 9 G7\n").unwrap(),
            &[0],
            &g,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("gesture 'G7' (the segment from 0 to 9) is not one of the model's G1 G2"),
            "{e}"
        );
    }
}
