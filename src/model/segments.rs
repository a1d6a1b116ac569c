//! The labels' post-step of a model with `min_segment` (weights format 7): segments shorter
//! than it are merged into a neighbour. The same rule as the training tool's
//! `train.merge_short`, which scored it on the validation users: it runs on the CPU after the
//! one read-back, since it walks the segments one merge at a time.

/// `labels` (one per sample) with every segment shorter than `min_len` samples relabelled: the
/// shortest first (the earliest of equals), with the label of the neighbour whose class has
/// the larger sum of `probs` (`[T, classes]`) over the segment's samples (the left one of
/// equals); a trial's first and last segments have one neighbour. Each step leaves a segment
/// fewer, so it ends; one segment is left as it is, however short.
pub fn merge_short(labels: &[usize], probs: &[f32], classes: usize, min_len: usize) -> Vec<usize> {
    let mut out = labels.to_vec();
    loop {
        // (start, end) of each segment.
        let mut segments = Vec::new();
        let mut start = 0;
        for t in 1..=out.len() {
            if t == out.len() || out[t] != out[start] {
                segments.push((start, t));
                start = t;
            }
        }
        if segments.len() < 2 {
            return out;
        }
        // The shortest short segment, the earliest of equals.
        let Some((i, &(s, e))) = segments
            .iter()
            .enumerate()
            .filter(|(_, (s, e))| e - s < min_len)
            .min_by_key(|(i, (s, e))| (e - s, *i))
        else {
            return out;
        };
        let mass = |c: usize| -> f64 { (s..e).map(|t| f64::from(probs[t * classes + c])).sum() };
        let left = (i > 0).then(|| out[s - 1]);
        let right = (i + 1 < segments.len()).then(|| out[e]);
        let to = match (left, right) {
            (Some(l), Some(r)) => {
                if mass(r) > mass(l) {
                    r
                } else {
                    l
                }
            }
            (Some(l), None) => l,
            (None, Some(r)) => r,
            (None, None) => unreachable!("two segments at least"),
        };
        out[s..e].fill(to);
    }
}

#[cfg(test)]
mod tests {
    use super::merge_short;

    /// Probabilities that favour each sample's label by `p`, the rest spread evenly.
    fn favouring(labels: &[usize], classes: usize, p: f32) -> Vec<f32> {
        let mut out = vec![(1.0 - p) / (classes - 1) as f32; labels.len() * classes];
        for (t, &l) in labels.iter().enumerate() {
            out[t * classes + l] = p;
        }
        out
    }

    // The training tool's cases (tools/tests/test_recipe.py): the two rules give the same labels
    // on each, ties and order included.
    #[test]
    fn a_short_segment_takes_the_likelier_neighbours_label() {
        let a = [0, 0, 0, 1, 2, 2, 2];
        let mut p = favouring(&a, 4, 0.7);
        p[3 * 4 + 2] = 0.25;
        assert_eq!(merge_short(&a, &p, 4, 2), [0, 0, 0, 2, 2, 2, 2]);
        p[3 * 4] = 0.3;
        assert_eq!(merge_short(&a, &p, 4, 2), [0, 0, 0, 0, 2, 2, 2]);
        // The left one of equals.
        p[3 * 4] = p[3 * 4 + 2];
        assert_eq!(merge_short(&a, &p, 4, 2), [0, 0, 0, 0, 2, 2, 2]);
    }

    #[test]
    fn the_shortest_goes_first_and_the_ends_have_one_neighbour() {
        let b = [0, 0, 1, 3, 3, 2, 2, 2, 3, 3];
        let mut p = favouring(&b, 4, 0.7);
        p[2 * 4 + 3] = 0.2;
        assert_eq!(merge_short(&b, &p, 4, 3), [3, 3, 3, 3, 3, 2, 2, 2, 2, 2]);
        p[2 * 4] = 0.3;
        assert_eq!(merge_short(&b, &p, 4, 3), [0, 0, 0, 0, 0, 2, 2, 2, 2, 2]);
        let c = [1, 0, 0, 0, 0, 2];
        assert_eq!(merge_short(&c, &favouring(&c, 4, 0.7), 4, 2), [0; 6]);
        assert_eq!(
            merge_short(&[1, 1], &favouring(&[1, 1], 4, 0.7), 4, 5),
            [1, 1]
        );
        // The earliest of equally short segments goes first: the first, to its one neighbour.
        assert_eq!(
            merge_short(&[0, 1], &favouring(&[0, 1], 4, 0.7), 4, 5),
            [1, 1]
        );
        // Where the order decides: latest first would send the 2 to the 1s.
        let e = [0, 0, 0, 1, 2, 3, 3, 3];
        let mut p = favouring(&e, 4, 0.7);
        p[3 * 4 + 2] = 0.2;
        p[4 * 4 + 1] = 0.2;
        assert_eq!(merge_short(&e, &p, 4, 2), [0, 0, 0, 2, 2, 3, 3, 3]);
        assert_eq!(merge_short(&[], &[], 4, 5), Vec::<usize>::new());
    }

    #[test]
    fn random_labels_keep_no_short_segment_and_zero_or_one_change_nothing() {
        let mut rng = crate::rng::Rng::new(7);
        let labels: Vec<usize> = (0..200).map(|_| (rng.next_u64() % 4) as usize).collect();
        let probs: Vec<f32> = (0..800).map(|_| rng.uniform().abs()).collect();
        assert_eq!(merge_short(&labels, &probs, 4, 0), labels);
        assert_eq!(merge_short(&labels, &probs, 4, 1), labels);
        let out = merge_short(&labels, &probs, 4, 5);
        let mut run = 1;
        for t in 1..=out.len() {
            if t == out.len() || out[t] != out[t - 1] {
                assert!(run >= 5, "a segment of {run} samples ends at {t}");
                run = 1;
            } else {
                run += 1;
            }
        }
    }
}
