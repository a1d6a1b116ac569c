//! The delay filter of a live model (weights format 9, `delays`): how a latency budget is spent
//! on labels that hold still. The training tool runs the same rule (tools/delay.py).
//!
//! Sample j's label is decided from the mean class probabilities of samples j - window to
//! j + lookahead (fewer at the ends; a negative window, format 11, starts the mean after j, as a
//! causal model's labels lag its input): the label before it is kept unless the class with the
//! largest mean beats the kept one's by more than `margin`. Nothing after sample
//! j + lookahead is read, so the label is final `lookahead` samples late, in the whole-trial run
//! and in the stream alike ([`Delayed`]).

use std::collections::VecDeque;

pub use crate::config::DelayFilter;
use crate::error::{Error, Result};
use crate::model::stream::Final;

impl DelayFilter {
    /// Whether it changes nothing (no look-ahead, window or margin): the model's own labels
    /// stand, as the training tool leaves them.
    pub fn is_identity(&self) -> bool {
        self.lookahead == 0 && self.window == 0 && self.margin == 0.0
    }

    /// The first sample sample `j`'s mean reads, when the last is `hi`: `window` before it (a
    /// negative window: after it), within the trial and never past `hi`.
    fn start(&self, j: usize, hi: usize) -> usize {
        (j as isize - self.window).clamp(0, hi as isize) as usize
    }

    /// How many samples before a sample its decision reads (none for a window that starts after).
    fn behind(&self) -> usize {
        self.window.max(0) as usize
    }

    /// The label of a sample whose window's mean probabilities are `mean`, after `kept`.
    fn decide(&self, kept: Option<usize>, mean: &[f64]) -> usize {
        let best = argmax(mean);
        match kept {
            Some(k) if best != k && mean[best] <= mean[k] + self.margin => k,
            _ => best,
        }
    }

    /// The labels of a whole trial whose class probabilities are `probs` `[t, classes]`.
    pub fn labels(&self, probs: &[f32], classes: usize) -> Vec<usize> {
        let t = probs.len() / classes.max(1);
        let mut kept = None;
        (0..t)
            .map(|j| {
                let hi = (j + self.lookahead).min(t - 1);
                let lo = self.start(j, hi);
                let rows = (lo..=hi).map(|i| &probs[i * classes..(i + 1) * classes]);
                let label = self.decide(kept, &mean(rows, classes));
                kept = Some(label);
                label
            })
            .collect()
    }
}

/// The rows `[t, width]` of a model's outputs as the samples of a model with a look-ahead of
/// `future` take them: row j is output j + future, the last `future` rows the last output.
pub fn look_ahead<T: Copy>(rows: &[T], width: usize, future: usize) -> Vec<T> {
    let t = rows.len() / width.max(1);
    if future == 0 || t == 0 {
        return rows.to_vec();
    }
    (0..t)
        .flat_map(|j| {
            let i = (j + future).min(t - 1);
            rows[i * width..(i + 1) * width].iter().copied()
        })
        .collect()
}

fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

fn mean<'a>(rows: impl Iterator<Item = &'a [f32]>, classes: usize) -> Vec<f64> {
    let mut sum = vec![0.0f64; classes];
    let mut n = 0usize;
    for r in rows {
        for (s, &p) in sum.iter_mut().zip(r) {
            *s += p as f64;
        }
        n += 1;
    }
    sum.iter().map(|s| s / n.max(1) as f64).collect()
}

/// A stream's delay filter: takes the model's finals in sample order and gives each back,
/// relabelled, once the `lookahead` samples after it have come (the rest at [`Delayed::finish`]).
/// It keeps only the samples a decision reads, and the sample decided: at most
/// `max(window, 0) + lookahead + 1`.
#[derive(Debug, Clone)]
pub struct Delayed {
    filter: DelayFilter,
    classes: usize,
    /// Samples `first..first + held.len()`.
    held: VecDeque<Final>,
    first: usize,
    /// The next sample to decide.
    next: usize,
    kept: Option<usize>,
}

impl Delayed {
    pub fn new(filter: DelayFilter, classes: usize) -> Self {
        Delayed {
            filter,
            classes,
            held: VecDeque::new(),
            first: 0,
            next: 0,
            kept: None,
        }
    }

    pub fn filter(&self) -> &DelayFilter {
        &self.filter
    }

    /// Take the model's final for the next sample; give back the sample decided by it, if any.
    /// A final out of turn (a stream that lost samples to an error) is refused: the windows
    /// would be of other samples.
    pub fn push(&mut self, f: Final) -> Result<Option<Final>> {
        let want = self.first + self.held.len();
        if f.sample != want {
            return Err(Error::usage(format!(
                "the stream's delay filter expected sample {want}, got {} (samples were lost to \
                 an earlier error): reset the stream",
                f.sample
            )));
        }
        self.held.push_back(f);
        let newest = want;
        Ok((newest >= self.next + self.filter.lookahead).then(|| self.decide(newest)))
    }

    /// The input has ended: every sample not yet decided, decided from what came.
    pub fn finish(&mut self) -> Vec<Final> {
        let Some(newest) = (self.first + self.held.len()).checked_sub(1) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        while self.next <= newest {
            out.push(self.decide(newest));
        }
        out
    }

    /// Decide sample `next` from the samples up to `newest`, and drop those no later decision reads.
    fn decide(&mut self, newest: usize) -> Final {
        let j = self.next;
        let hi = (j + self.filter.lookahead).min(newest);
        let lo = self.filter.start(j, hi);
        let rows = (lo..=hi).map(|i| &self.held[i - self.first].probs[..]);
        let label = self.filter.decide(self.kept, &mean(rows, self.classes));
        self.kept = Some(label);
        let mut out = self.held[j - self.first].clone();
        out.label = label;
        self.next += 1;
        while self.first + self.filter.behind() < self.next {
            self.held.pop_front();
            self.first += 1;
        }
        out
    }

    pub fn reset(&mut self) {
        *self = Delayed::new(self.filter, self.classes);
    }
}

/// A stream's look-ahead inside the model (`model.future`): takes the model's finals in order
/// and gives back each sample's once the output that labels it has come, `future` samples
/// later ([`look_ahead`]'s rows, one at a time); at the end, the last samples from the last output.
#[derive(Debug, Clone)]
pub struct Ahead {
    future: usize,
    /// The model's newest output (its `sample` the count of outputs less one).
    last: Option<Final>,
}

impl Ahead {
    pub fn new(future: usize) -> Self {
        Ahead { future, last: None }
    }

    /// Take the model's output at the next sample; give back the sample it labels, if any.
    pub fn push(&mut self, f: Final) -> Option<Final> {
        let labels = f.sample.checked_sub(self.future).map(|sample| Final {
            sample,
            ..f.clone()
        });
        self.last = Some(f);
        labels
    }

    /// The input has ended: the samples no later output labels, each from the last.
    pub fn finish(&mut self) -> Vec<Final> {
        let Some(last) = self.last.take() else {
            return Vec::new();
        };
        let outputs = last.sample + 1;
        (outputs.saturating_sub(self.future)..outputs)
            .map(|sample| Final {
                sample,
                ..last.clone()
            })
            .collect()
    }

    pub fn reset(&mut self) {
        *self = Ahead::new(self.future);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // tools/tests/test_delay.py's hand-worked case: the tool and the engine agree on it.
    const P: [[f32; 2]; 7] = [
        [0.9, 0.1],
        [0.8, 0.2],
        [0.4, 0.6],
        [0.9, 0.1],
        [0.7, 0.3],
        [0.2, 0.8],
        [0.1, 0.9],
    ];

    fn f(lookahead: usize, window: isize, margin: f64) -> DelayFilter {
        DelayFilter {
            seconds: 0.0,
            lookahead,
            window,
            margin,
        }
    }

    #[test]
    fn the_rule_by_hand() {
        let p: Vec<f32> = P.iter().flatten().copied().collect();
        assert_eq!(f(0, 0, 0.0).labels(&p, 2), [0, 0, 1, 0, 0, 1, 1]);
        assert_eq!(f(0, 0, 0.3).labels(&p, 2), [0, 0, 0, 0, 0, 1, 1]);
        assert_eq!(f(1, 0, 0.0).labels(&p, 2), [0, 0, 0, 0, 1, 1, 1]);
        assert_eq!(f(0, 1, 0.0).labels(&p, 2), [0, 0, 0, 0, 0, 1, 1]);
        // A mean that starts after the sample (tools/tests/test_delay.py's too).
        assert_eq!(f(1, -1, 0.0).labels(&p, 2), [0, 1, 0, 0, 1, 1, 1]);
        assert_eq!(f(2, -1, 0.0).labels(&p, 2), [0, 0, 0, 1, 1, 1, 1]);
    }

    #[test]
    fn the_stream_gives_the_trials_labels_each_lookahead_late() {
        let mut rng = crate::rng::Rng::new(7);
        let classes = 5;
        let p: Vec<f32> = (0..300 * classes).map(|_| rng.uniform()).collect();
        for filt in [
            f(0, 0, 0.0),
            f(1, 0, 0.1),
            f(3, 6, 0.2),
            f(6, 13, 0.05),
            f(1, -1, 0.0),
            f(3, -2, 0.1),
            f(6, -6, 0.2),
        ] {
            let want = filt.labels(&p, classes);
            let mut d = Delayed::new(filt, classes);
            let mut got = Vec::new();
            for j in 0..300 {
                let probs = p[j * classes..(j + 1) * classes].to_vec();
                let fin = Final {
                    sample: j,
                    label: 0,
                    logits: probs.clone(),
                    probs,
                };
                if let Some(out) = d.push(fin).unwrap() {
                    assert_eq!(out.sample + filt.lookahead, j, "released as soon as final");
                    got.push(out.label);
                }
                assert!(d.held.len() <= filt.behind() + filt.lookahead + 1);
            }
            got.extend(d.finish().iter().map(|o| o.label));
            assert_eq!(got, want, "{filt:?}");
            assert!(d.finish().is_empty(), "a second finish gives nothing");
        }
    }

    #[test]
    fn the_look_ahead_streams_the_trials_rows_each_future_late() {
        let mut rng = crate::rng::Rng::new(11);
        for (t, future) in [(40, 0), (40, 1), (40, 4), (3, 5), (1, 2)] {
            let p: Vec<f32> = (0..t * 2).map(|_| rng.uniform()).collect();
            let want = look_ahead(&p, 2, future);
            let mut a = Ahead::new(future);
            let mut got = Vec::new();
            for j in 0..t {
                let out = a.push(Final {
                    sample: j,
                    label: j,
                    logits: p[j * 2..j * 2 + 2].to_vec(),
                    probs: p[j * 2..j * 2 + 2].to_vec(),
                });
                assert_eq!(out.as_ref().map(|o| o.sample), j.checked_sub(future));
                got.extend(out);
            }
            got.extend(a.finish());
            assert_eq!(
                got.iter().map(|o| o.sample).collect::<Vec<_>>(),
                (0..t).collect::<Vec<_>>()
            );
            assert_eq!(
                got.iter().flat_map(|o| o.probs.clone()).collect::<Vec<_>>(),
                want,
                "{t} {future}"
            );
            let labels: Vec<usize> = got.iter().map(|o| o.label).collect();
            assert_eq!(labels, look_ahead(&(0..t).collect::<Vec<_>>(), 1, future));
            assert!(a.finish().is_empty(), "a second finish gives nothing");
        }
        assert_eq!(look_ahead(&[1, 2, 3, 4, 5, 6], 2, 1), [3, 4, 5, 6, 5, 6]);
    }

    #[test]
    fn a_final_out_of_turn_is_refused() {
        let mut d = Delayed::new(f(2, 1, 0.0), 2);
        let fin = |sample| Final {
            sample,
            label: 0,
            logits: vec![0.0, 0.0],
            probs: vec![0.5, 0.5],
        };
        assert!(d.push(fin(0)).unwrap().is_none());
        let e = d.push(fin(2)).unwrap_err().to_string();
        assert!(e.contains("expected sample 1, got 2"), "{e}");
        d.reset();
        assert!(d.push(fin(0)).unwrap().is_none());
    }
}
