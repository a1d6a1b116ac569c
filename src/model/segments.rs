//! The labels' post-step of a model with `min_segment` (weights format 7): segments shorter
//! than it are merged into a neighbour. The same rule as the training tool's
//! `train.merge_short`, which scored it on the validation users: it runs on the CPU after the
//! one read-back, since it walks the segments one merge at a time.

use std::collections::BTreeSet;

/// `labels` (one per sample) with every segment shorter than `min_len` samples relabelled: the
/// shortest first (the earliest of equals), with the label of the neighbour whose class has
/// the larger sum of `probs` (`[T, classes]`) over the segment's samples (the left one of
/// equals); a trial's first and last segments have one neighbour. Each step leaves a segment
/// fewer, so it ends; one segment is left as it is, however short.
///
/// The segments are a linked list and the short ones an ordered set, so a trial whose labels
/// flicker costs O(S log S) for S segments rather than a pass over the trial per merge.
pub fn merge_short(labels: &[usize], probs: &[f32], classes: usize, min_len: usize) -> Vec<usize> {
    struct Segment {
        label: usize,
        start: usize,
        end: usize,
        prev: Option<usize>,
        next: Option<usize>,
    }
    let runs = crate::metrics::segments(labels);
    let mut segs: Vec<Segment> = runs
        .iter()
        .enumerate()
        .map(|(id, &(label, start, end))| Segment {
            label,
            start,
            end,
            prev: id.checked_sub(1),
            next: (id + 1 < runs.len()).then_some(id + 1),
        })
        .collect();
    let key = |s: &Segment, id: usize| (s.end - s.start, s.start, id);
    let mut short: BTreeSet<(usize, usize, usize)> = segs
        .iter()
        .enumerate()
        .filter(|(_, s)| s.end - s.start < min_len)
        .map(|(id, s)| key(s, id))
        .collect();
    let mut alive = segs.len();
    while alive >= 2 {
        // The shortest short segment, the earliest of equals.
        let Some((_, _, i)) = short.pop_first() else {
            break;
        };
        let (s, e) = (segs[i].start, segs[i].end);
        let mass = |c: usize| -> f64 { (s..e).map(|t| f64::from(probs[t * classes + c])).sum() };
        let (left, right) = (segs[i].prev, segs[i].next);
        let to = match (left.map(|l| segs[l].label), right.map(|r| segs[r].label)) {
            (Some(l), Some(r)) => {
                if mass(r) > mass(l) {
                    r
                } else {
                    l
                }
            }
            (Some(c), None) | (None, Some(c)) => c,
            // Two segments at least, so one neighbour at least.
            (None, None) => break,
        };
        // The segment takes its new label and joins every neighbour that has it.
        let joined: Vec<usize> = [left, Some(i), right]
            .into_iter()
            .flatten()
            .filter(|&j| j == i || segs[j].label == to)
            .collect();
        let (first, last) = (joined[0], joined[joined.len() - 1]);
        for &j in &joined {
            if j != i {
                short.remove(&key(&segs[j], j));
            }
        }
        let next = segs[last].next;
        segs[first].label = to;
        segs[first].end = segs[last].end;
        segs[first].next = next;
        if let Some(n) = next {
            segs[n].prev = Some(first);
        }
        alive -= joined.len() - 1;
        if segs[first].end - segs[first].start < min_len {
            short.insert(key(&segs[first], first));
        }
    }
    let mut out = Vec::with_capacity(labels.len());
    // Segment 0 is the trial's first and stays so: a join keeps its leftmost segment.
    let mut at = (!segs.is_empty()).then_some(0);
    while let Some(id) = at {
        out.extend(std::iter::repeat_n(
            segs[id].label,
            segs[id].end - segs[id].start,
        ));
        at = segs[id].next;
    }
    out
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
        assert_no_segment_shorter(&merge_short(&labels, &probs, 4, 5), 5);
    }

    fn assert_no_segment_shorter(out: &[usize], min_len: usize) {
        for (_, s, e) in crate::metrics::segments(out) {
            assert!(
                e - s >= min_len,
                "a segment of {} samples ends at {e}",
                e - s
            );
        }
    }

    /// The rule as written: find the segments again after every merge.
    fn reference(labels: &[usize], probs: &[f32], classes: usize, min_len: usize) -> Vec<usize> {
        let mut out = labels.to_vec();
        loop {
            let segments: Vec<(usize, usize)> = crate::metrics::segments(&out)
                .into_iter()
                .map(|(_, s, e)| (s, e))
                .collect();
            let short = segments
                .iter()
                .enumerate()
                .filter(|(_, (s, e))| e - s < min_len)
                .min_by_key(|(i, (s, e))| (e - s, *i));
            let (Some((i, &(s, e))), true) = (short, segments.len() >= 2) else {
                return out;
            };
            let mass =
                |c: usize| -> f64 { (s..e).map(|t| f64::from(probs[t * classes + c])).sum() };
            let to = match (i > 0, i + 1 < segments.len()) {
                (true, true) if mass(out[e]) > mass(out[s - 1]) => out[e],
                (true, _) => out[s - 1],
                _ => out[e],
            };
            out[s..e].fill(to);
        }
    }

    #[test]
    fn the_linked_segments_merge_as_the_rule_does_and_a_flickering_trial_stays_cheap() {
        let mut rng = crate::rng::Rng::new(11);
        for case in 0..300 {
            let (t, classes) = (1 + case % 60, 2 + case % 5);
            let labels: Vec<usize> = (0..t)
                .map(|_| (rng.next_u64() % classes as u64) as usize)
                .collect();
            // Quarters, so that sums tie and the left one of equals is exercised.
            let probs: Vec<f32> = (0..t * classes)
                .map(|_| (rng.next_u64() % 5) as f32 / 4.0)
                .collect();
            let min_len = case % 9;
            assert_eq!(
                merge_short(&labels, &probs, classes, min_len),
                reference(&labels, &probs, classes, min_len),
                "case {case}: {labels:?}, min_len {min_len}"
            );
        }
        // Half a million samples that change at every one: a pass over the trial per merge would
        // take hours here.
        let labels: Vec<usize> = (0..500_000).map(|t| t % 3).collect();
        let probs: Vec<f32> = (0..labels.len() * 3).map(|_| rng.uniform().abs()).collect();
        assert_no_segment_shorter(&merge_short(&labels, &probs, 3, 5), 5);
    }
}
