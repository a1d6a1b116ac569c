//! Frame accuracy, edit score and segmental F1@k, defined exactly as in `tools/metrics.py` and
//! tested on the same cases (`tests/fixtures/metrics_cases.json`).

/// Runs of equal labels as (label, start, end exclusive).
pub fn segments(seq: &[usize]) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=seq.len() {
        if i == seq.len() || seq[i] != seq[start] {
            out.push((seq[start], start, i));
            start = i;
        }
    }
    out
}

/// Frame accuracy in %. The caller ensures equal, non-empty lengths ([`TrialMetrics::compute`]
/// checks).
pub fn accuracy(pred: &[usize], truth: &[usize]) -> f64 {
    pred.iter().zip(truth).filter(|(a, b)| a == b).count() as f64 / pred.len() as f64 * 100.0
}

fn levenshtein(a: &[usize], b: &[usize]) -> usize {
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, x) in a.iter().enumerate() {
        let mut cur = vec![i + 1];
        for (j, y) in b.iter().enumerate() {
            cur.push(
                (prev[j + 1] + 1)
                    .min(cur[j] + 1)
                    .min(prev[j] + usize::from(x != y)),
            );
        }
        prev = cur;
    }
    prev[b.len()]
}

/// (1 - Levenshtein(segment labels) / max(#segments)) * 100.
pub fn edit_score(pred: &[usize], truth: &[usize]) -> f64 {
    let p: Vec<usize> = segments(pred).iter().map(|s| s.0).collect();
    let t: Vec<usize> = segments(truth).iter().map(|s| s.0).collect();
    (1.0 - levenshtein(&p, &t) as f64 / p.len().max(t.len()) as f64) * 100.0
}

/// Segmental F1 at IoU `overlap`, in %, as Lea et al. and MS-TCN define it: each predicted
/// segment in order takes the true segment of its label with the highest IoU among all of them
/// (the first on a tie); a true positive when that IoU >= overlap and that true segment is not
/// matched yet, else a false positive. Unmatched true segments are false negatives.
pub fn f1_at(pred: &[usize], truth: &[usize], overlap: f64) -> f64 {
    let (ps, ts) = (segments(pred), segments(truth));
    let mut hit = vec![false; ts.len()];
    let (mut tp, mut fp) = (0usize, 0usize);
    for &(label, s, e) in &ps {
        let mut best: Option<(usize, f64)> = None;
        for (j, &(tl, ts_, te)) in ts.iter().enumerate() {
            if tl != label {
                continue;
            }
            let inter = e.min(te) as f64 - s.max(ts_) as f64;
            let iou = if inter > 0.0 {
                inter / (e.max(te) - s.min(ts_)) as f64
            } else {
                0.0
            };
            if iou > best.map_or(0.0, |b| b.1) {
                best = Some((j, iou));
            }
        }
        match best {
            Some((j, iou)) if iou >= overlap && !hit[j] => {
                tp += 1;
                hit[j] = true;
            }
            _ => fp += 1,
        }
    }
    let fn_ = ts.len() - hit.iter().filter(|u| **u).count();
    if tp == 0 {
        return 0.0;
    }
    let (p, r) = (tp as f64 / (tp + fp) as f64, tp as f64 / (tp + fn_) as f64);
    2.0 * p * r / (p + r) * 100.0
}

/// The five numbers reported per trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialMetrics {
    pub accuracy: f64,
    pub edit: f64,
    pub f1_10: f64,
    pub f1_25: f64,
    pub f1_50: f64,
}

impl TrialMetrics {
    /// All five metrics; the sequences must be equally long and non-empty.
    pub fn compute(pred: &[usize], truth: &[usize]) -> crate::Result<Self> {
        if pred.len() != truth.len() || pred.is_empty() {
            return Err(crate::Error::usage(format!(
                "metrics need equally long, non-empty sequences: {} predictions, {} labels",
                pred.len(),
                truth.len()
            )));
        }
        Ok(TrialMetrics {
            accuracy: accuracy(pred, truth),
            edit: edit_score(pred, truth),
            f1_10: f1_at(pred, truth, 0.10),
            f1_25: f1_at(pred, truth, 0.25),
            f1_50: f1_at(pred, truth, 0.50),
        })
    }
    pub fn as_array(&self) -> [f64; 5] {
        [self.accuracy, self.edit, self.f1_10, self.f1_25, self.f1_50]
    }
}

pub const METRIC_NAMES: [&str; 5] = ["accuracy", "edit", "F1@10", "F1@25", "F1@50"];

/// Mean and (population) standard deviation of each metric over trials, as numpy's defaults.
pub fn mean_std(rows: &[TrialMetrics]) -> [(f64, f64); 5] {
    let mut out = [(0.0, 0.0); 5];
    for (k, o) in out.iter_mut().enumerate() {
        let v: Vec<f64> = rows.iter().map(|r| r.as_array()[k]).collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        *o = (m, s);
    }
    out
}

#[cfg(test)]
mod tests {
    // The same cases as tools/tests/test_metrics.py.
    use super::*;

    fn rep(parts: &[(usize, usize)]) -> Vec<usize> {
        parts
            .iter()
            .flat_map(|&(l, n)| std::iter::repeat_n(l, n))
            .collect()
    }

    #[test]
    fn segments_are_runs() {
        assert_eq!(
            segments(&[1, 1, 2, 2, 2, 1]),
            vec![(1, 0, 2), (2, 2, 5), (1, 5, 6)]
        );
    }

    #[test]
    fn accuracy_counts_frames() {
        assert_eq!(accuracy(&[1, 2, 3, 4], &[1, 2, 0, 4]), 75.0);
    }

    #[test]
    fn edit_score_counts_segment_edits() {
        let truth = [1, 1, 2, 2, 3, 3];
        assert_eq!(edit_score(&truth, &truth), 100.0);
        assert!(
            (edit_score(&[1, 2, 1, 2, 2, 3], &truth) - (1.0 - 2.0 / 5.0) * 100.0).abs() < 1e-12
        );
        assert_eq!(edit_score(&[1, 1, 1, 2, 3, 3], &truth), 100.0);
    }

    #[test]
    fn f1_iou_thresholds() {
        let truth = rep(&[(0, 10), (1, 10)]);
        let pred = rep(&[(0, 14), (1, 6)]);
        assert_eq!(f1_at(&pred, &truth, 0.5), 100.0);
        assert!((f1_at(&pred, &truth, 0.65) - 50.0).abs() < 1e-12);
        assert_eq!(f1_at(&pred, &truth, 0.75), 0.0);
    }

    #[test]
    fn f1_each_true_segment_matches_once() {
        let truth = rep(&[(0, 10)]);
        let pred = rep(&[(0, 5), (1, 1), (0, 4)]);
        assert!((f1_at(&pred, &truth, 0.1) - 50.0).abs() < 1e-12);
    }

    #[test]
    fn f1_takes_the_best_true_segment_even_if_matched() {
        // The audit's case (tools/tests/test_metrics.py): tp 1, fp 3, fn 2 at 0.1.
        let letters = |s: &str| s.bytes().map(usize::from).collect::<Vec<_>>();
        let f1 = f1_at(&letters("AAAAAABAAAAAAC"), &letters("AAAAAAAAAABBAA"), 0.1);
        assert!((f1 - 200.0 / 7.0).abs() < 1e-12, "{f1}");
    }

    #[test]
    fn metrics_match_the_shared_cases() {
        // Written by `python -m tools golden --only metrics_cases`: hand-made cases and random
        // ones, F1 from a plain reference of the standard rule.
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/metrics_cases.json"
        );
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let cases = doc["cases"].as_array().unwrap();
        assert!(cases.len() > 3000);
        for c in cases {
            let seq = |k: &str| -> Vec<usize> {
                c[k].as_str().unwrap().bytes().map(usize::from).collect()
            };
            let (truth, pred) = (seq("truth"), seq("pred"));
            let m = TrialMetrics::compute(&pred, &truth).unwrap();
            let want = ["accuracy", "edit", "f1_10", "f1_25", "f1_50"];
            for (got, key) in m.as_array().iter().zip(want) {
                let w = c[key].as_f64().unwrap();
                assert!(
                    (got - w).abs() < 1e-9,
                    "{truth:?} {pred:?} {key}: {got} vs {w}"
                );
            }
            assert_eq!(
                segments(&pred).len() as u64,
                c["segments"].as_u64().unwrap()
            );
        }
    }
}
