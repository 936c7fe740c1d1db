"""Few-seed statistics as RL papers report them: bootstrap confidence intervals of a mean and of a difference.

Percentile bootstrap (Efron): resample the seeds with replacement, recompute the statistic, take the
``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles. With 5 seeds the interval is wide, which is the point: a
difference is called a win only when its whole interval is above 0. Resampling is seeded, so a report is
reproducible digit for digit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Interval", "bootstrap_mean", "bootstrap_diff", "verdict"]

N_RESAMPLES = 10_000


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval ``[low, high]`` at ``level``."""

    estimate: float
    low: float
    high: float
    level: float = 0.95

    def __str__(self) -> str:
        return f"{self.estimate:.3f} [{self.low:.3f}, {self.high:.3f}]"


def _resampled_means(values: Sequence[float], rng: np.random.Generator, n: int) -> np.ndarray:
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("bootstrap needs at least one value")
    return x[rng.integers(0, x.size, size=(n, x.size))].mean(axis=1)


def bootstrap_mean(
    values: Sequence[float], level: float = 0.95, seed: int = 0, n: int = N_RESAMPLES
) -> Interval:
    """Mean of ``values`` (one per seed) with its percentile-bootstrap interval."""
    means = _resampled_means(values, np.random.default_rng(seed), n)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return Interval(float(np.mean(values)), float(lo), float(hi), level)


def bootstrap_diff(
    a: Sequence[float], b: Sequence[float], level: float = 0.95, seed: int = 0, n: int = N_RESAMPLES
) -> Interval:
    """``mean(a) - mean(b)`` for two independent groups of seeds, each resampled on its own."""
    rng = np.random.default_rng(seed)
    d = _resampled_means(a, rng, n) - _resampled_means(b, rng, n)
    lo, hi = np.quantile(d, [(1 - level) / 2, (1 + level) / 2])
    return Interval(float(np.mean(a) - np.mean(b)), float(lo), float(hi), level)


def verdict(diff: Interval) -> str:
    """``holds`` (interval above 0), ``reversed`` (below 0) or ``tie`` (it contains 0)."""
    if diff.low > 0:
        return "holds"
    if diff.high < 0:
        return "reversed"
    return "tie"
