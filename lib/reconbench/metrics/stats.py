"""Uncertainty of a mean over samples (frames, scenes): the percentile bootstrap.

    bootstrap_ci(x) = (q_{(1-level)/2}, q_{(1+level)/2}) of the means of `n_boot` resamples of x drawn
    with replacement (Efron & Tibshirani 1993, the percentile interval), from a seeded generator so the
    same values give the same interval.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np


def bootstrap_ci(values: Iterable[float], level: float = 0.95, n_boot: int = 2000, seed: int = 0
                 ) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of the finite `values`; (nan, nan) for none, (v, v) for one.

    >>> bootstrap_ci([2.0, 2.0, 2.0])
    (2.0, 2.0)
    >>> lo, hi = bootstrap_ci(np.arange(100.0)); bool(lo < 49.5 < hi), bool(hi - lo < 15)
    (True, True)
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap_ci: level must be in (0, 1), got {level}")
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], np.float64)
    if not x.size:
        return float("nan"), float("nan")
    if x.size == 1:
        return float(x[0]), float(x[0])
    idx = np.random.default_rng(seed).integers(0, x.size, (n_boot, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)
