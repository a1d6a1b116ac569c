//! A zero-delay stream's deep convolution steps, spread over the pushes between them. Level l
//! of an encoder steps every 2^l pushes (a decoder's level m every 2^(levels - 1 - m)), and
//! the push where every level is due did all their work: 2 to 6 times a mean push's, so that
//! push set the stream's p99. But a step's window holds only one input that its own push
//! makes (the newest); the older taps read inputs that the pushes before it made. So a step
//! due every 4th push or less often has its older taps summed at one push between, into the
//! place the step writes, and the due push adds the newest tap (and the norm): an encoder's
//! at the push after its last step, a decoder's at the push before its next, so that the
//! two land on different light pushes. A step due every push or every other is not spread:
//! each dispatch costs a software adapter about as much as a deep step's older taps, and a
//! level-1 share would land on the push that an encoder's share already makes heavier. The
//! sums run in the same order as a whole step's (`stream::conv_step_taps`), so the labels
//! do not move by a bit. With 3 levels the heaviest push does about half its former work,
//! for one dispatch more every other push per ED-TCN. A delayed model's level waits for a
//! group's last sample anyway and steps whole.

use std::ops::Range;

/// Which side of an ED-TCN a convolution is on.
#[derive(Debug, Clone, Copy)]
pub(super) enum Side {
    Encoder,
    Decoder,
}

/// The push between two due steps (its offset after the first, 1 to period - 1) that sums a
/// convolution's older taps, or None where it is not spread.
pub(super) fn share_push(period: usize, side: Side) -> Option<usize> {
    (period >= 4).then_some(match side {
        Side::Encoder => 1,
        Side::Decoder => period - 1,
    })
}

/// What push `t` records of a convolution step due every `period`-th push, kernel `k`, whose
/// older taps are summed at offset `at` ([`share_push`]): the step it adds to, its taps, and
/// whether the step is due (complete after them, so normalised and then read). At a due push
/// the step is t / period: every tap for step 0 (no share came before it) or where nothing is
/// spread, else only the newest. At offset `at`, the older taps of step t / period + 1. None
/// at the other pushes.
pub(super) fn share(
    t: usize,
    period: usize,
    k: usize,
    at: Option<usize>,
) -> Option<(usize, Range<usize>, bool)> {
    let (step, r) = (t / period, t % period);
    match (r, at) {
        (0, Some(_)) if step > 0 && k > 1 => Some((step, k - 1..k, true)),
        (0, _) => Some((step, 0..k, true)),
        (r, Some(a)) if r == a && k > 1 => Some((step + 1, 0..k - 1, false)),
        _ => None,
    }
}

/// The streams pushed at this tick (`ts[b]`: stream b's sample, None if not pushed), grouped
/// by what they record of a step due every `period`-th push (one dispatch a group; none is
/// empty): each group's taps, whether its step is due, and per stream its step (None outside
/// the group). With `at` None, each step whole at its due push.
pub(super) type Group = (Range<usize>, bool, Vec<Option<usize>>);

pub(super) fn groups(
    ts: &[Option<usize>],
    period: usize,
    k: usize,
    at: Option<usize>,
) -> Vec<Group> {
    let mut out: Vec<Group> = Vec::new();
    for (b, t) in ts.iter().enumerate() {
        let Some((step, taps, due)) = t.and_then(|t| share(t, period, k, at)) else {
            continue;
        };
        let at = match out.iter().position(|g| g.0 == taps && g.1 == due) {
            Some(i) => i,
            None => {
                out.push((taps, due, vec![None; ts.len()]));
                out.len() - 1
            }
        };
        out[at].2[b] = Some(step);
    }
    out
}

/// The most groups one tick can hold for a step due every `period`-th push: a due step 0, a
/// later one, and the share between, where it is spread.
pub(super) fn most_groups(period: usize) -> usize {
    match share_push(period, Side::Encoder) {
        Some(_) => 3,
        None => 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_step_sums_each_tap_once_in_order_and_ends_at_its_due_push() {
        for k in [1, 2, 3, 9, 33] {
            for period in [1, 2, 4, 8, 16] {
                for side in [Side::Encoder, Side::Decoder] {
                    let at = share_push(period, side);
                    let what = format!("k {k} period {period} {side:?}");
                    // The taps each step got, in the order the pushes gave them.
                    let mut got: Vec<Vec<usize>> = vec![Vec::new(); 8];
                    let mut due_at = [None; 8];
                    for t in 0..8 * period {
                        let Some((step, taps, due)) = share(t, period, k, at) else {
                            continue;
                        };
                        // Every input the share reads is made by then (input i of a level
                        // comes at push i * period), and its step is not due yet.
                        if !due {
                            assert!(
                                (step - 1) * period < t && t < step * period,
                                "{what} push {t}"
                            );
                        }
                        if step < 8 {
                            assert!(
                                due_at[step].is_none(),
                                "{what}: step {step} after its due push"
                            );
                            got[step].extend(taps);
                            if due {
                                assert_eq!(t, step * period, "{what}");
                                due_at[step] = Some(t);
                            }
                        }
                    }
                    for (step, taps) in got.iter().enumerate() {
                        assert_eq!(*taps, (0..k).collect::<Vec<_>>(), "{what} step {step}");
                        assert!(due_at[step].is_some(), "{what} step {step}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_deep_step_leaves_its_due_push_one_tap_and_sums_the_rest_at_one_push_between() {
        let enc = share_push(4, Side::Encoder);
        let dec = share_push(4, Side::Decoder);
        assert_eq!((enc, dec), (Some(1), Some(3)));
        assert_eq!(share_push(2, Side::Encoder), None);
        assert_eq!(share(0, 4, 9, enc), Some((0, 0..9, true)));
        assert_eq!(share(1, 4, 9, enc), Some((1, 0..8, false)));
        assert_eq!(share(2, 4, 9, enc), None);
        assert_eq!(share(3, 4, 9, dec), Some((1, 0..8, false)));
        assert_eq!(share(4, 4, 9, enc), Some((1, 8..9, true)));
        assert_eq!(share(6, 2, 9, None), Some((3, 0..9, true)));
        // Not spread (a delayed model's decoder): each step whole at its due push.
        assert_eq!(share(4, 4, 9, None), Some((1, 0..9, true)));
        assert_eq!(share(5, 4, 9, None), None);
        assert_eq!(share(5, 2, 9, None), None);
    }

    #[test]
    fn streams_at_different_phases_take_a_dispatch_per_share() {
        let ts = [Some(4), Some(5), None, Some(9), Some(0), Some(8)];
        let g = groups(&ts, 4, 9, Some(1));
        assert_eq!(
            g,
            vec![
                (8..9, true, vec![Some(1), None, None, None, None, Some(2)]),
                (0..8, false, vec![None, Some(2), None, Some(3), None, None]),
                (0..9, true, vec![None, None, None, None, Some(0), None]),
            ]
        );
        assert!(g.len() <= most_groups(4));
    }
}
