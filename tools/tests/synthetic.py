"""Shared by the training tool's tests: a small model's settings and synthetic trials."""

import numpy as np

from tools import jigsaws


SMALL = dict(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5)


def synthetic_trials(n=4, t=24, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        out.append(
            jigsaws.Trial(
                f"Suturing_{'BCDE'[i % 4]}00{i}",
                np.arange(t) * 3,
                rng.standard_normal((t, 12)).astype(np.float32),
                rng.standard_normal((t, 13)),
                rng.standard_normal((t, 13)),
                np.repeat(np.arange(4), t // 4),
            )
        )
    return out
