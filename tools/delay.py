"""The delay filter of a live model (recipe fields `lookahead`, `hold_window`, `hold_margin`):
how a latency budget is spent on labels that hold still. The engine runs the same rule
(src/model/delay.rs), in the stream and in the whole-trial run alike.

Sample j's label is decided from q_j, the mean class probabilities of samples j - window to
j + lookahead (fewer at a trial's ends): the label before it is kept unless the class with the
largest mean beats the kept one's by more than `margin`. q_j needs no sample after
j + lookahead, so the label of sample j is final once sample j + lookahead has come: the delay
is the look-ahead. The window averages flicker away, at the cost of lag; the margin keeps a
label through a brief doubt. A negative window -a (a up to the look-ahead) starts the mean a
samples after j: a causal model's labels lag its input, so a later output may say more about
sample j than its own (format 11)."""

from __future__ import annotations

import numpy as np

# The longest look-ahead and past window, in the model's samples (18 s at 3.3 Hz, 6 s at 10 Hz:
# past the 2 s the live search offers; the engine's range), and the largest margin.
MAX_FILTER_SAMPLES = 60
MAX_HOLD_MARGIN = 1.0
# A filter that changes nothing: look-ahead, window, margin.
NO_DELAY = (0, 0, 0.0)


def delay_filter(probs: np.ndarray, lookahead: int, window: int, margin: float) -> np.ndarray:
    """Labels of the samples whose class probabilities are `probs` [n, classes]."""
    n = len(probs)
    sums = np.concatenate([np.zeros((1, probs.shape[1])), np.cumsum(probs, axis=0)])
    j = np.arange(n)
    if window < -lookahead:
        raise ValueError(f"a window of {window} starts the mean past the look-ahead of {lookahead}")
    hi = np.minimum(j + lookahead + 1, n)
    # A mean that starts after the sample starts at the last one at a trial's end.
    lo = np.clip(j - window, 0, hi - 1)
    means = (sums[hi] - sums[lo]) / (hi - lo)[:, None]
    best = means.argmax(axis=1)
    out = np.empty(n, dtype=np.int64)
    kept = -1
    for i in range(n):
        b = best[i]
        if kept < 0 or (b != kept and means[i, b] > means[i, kept] + margin):
            kept = b
        out[i] = kept
    return out


def delay_seconds(lookahead: int, sample_stride: int, rate_hz: float = 10.0) -> float:
    """The delay of a look-ahead of `lookahead` samples of a model taking every
    `sample_stride`-th sample at `rate_hz`."""
    return lookahead * sample_stride / rate_hz


def lookahead_within(budget_s: float, sample_stride: int, rate_hz: float = 10.0) -> int:
    """The longest look-ahead, in the model's samples, whose delay is within `budget_s`."""
    return int(np.floor(budget_s * rate_hz / sample_stride + 1e-9))
