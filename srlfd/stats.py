"""Few-seed statistics as RL papers report them (Agarwal et al., 2021): the interquartile mean (IQM) and
bootstrap confidence intervals of a mean and of a difference of means.

Intervals are ``scipy.stats.bootstrap`` percentile intervals: resample the seeds with replacement (each group on
its own for a difference), recompute the statistic, take the ``(1 - level) / 2`` and ``(1 + level) / 2``
quantiles. With 5 seeds the interval is wide, which is the point: a difference is called a win only when its whole
interval is above 0. Resampling is seeded, so a report is reproducible digit for digit. (rliable, the field's
library, computes the same intervals for one task; it does not import on this stack: its ``arch`` dependency
breaks under pandas 3.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Interval", "iqm", "bootstrap_mean", "bootstrap_diff", "verdict"]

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


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50 % of ``values`` (robust to one outlying seed)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(values, dtype=np.float64), 0.25))


def _interval(
    samples: tuple[np.ndarray, ...], statistic: object, level: float, seed: int, n: int
) -> tuple[float, float]:
    from scipy.stats import bootstrap

    if any(x.size == 0 for x in samples):
        raise ValueError("bootstrap needs at least one value")
    if all(np.ptp(x) == 0 for x in samples):  # no spread: every resample gives the same statistic
        value = float(statistic(*samples))  # type: ignore[operator]
        return value, value
    # A one-seed group resamples to itself: hold it fixed and resample the others (scipy needs two or more values
    # in each sample it resamples).
    varying = [i for i, x in enumerate(samples) if x.size > 1]

    def held(*resampled: np.ndarray, axis: int = -1) -> np.ndarray:
        args = list(samples)
        for i, x in zip(varying, resampled, strict=True):
            args[i] = x
        return statistic(*args, axis=axis)  # type: ignore[operator]

    res = bootstrap(
        tuple(samples[i] for i in varying),
        held,
        n_resamples=n,
        confidence_level=level,
        method="percentile",
        vectorized=True,
        random_state=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


def _diff_of_means(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(a, axis=axis) - np.mean(b, axis=axis)


def bootstrap_mean(
    values: Sequence[float], level: float = 0.95, seed: int = 0, n: int = N_RESAMPLES
) -> Interval:
    """Mean of ``values`` (one per seed) with its percentile-bootstrap interval."""
    x = np.asarray(values, dtype=np.float64)
    lo, hi = _interval((x,), _mean, level, seed, n)
    return Interval(float(np.mean(x)), lo, hi, level)


def bootstrap_diff(
    a: Sequence[float], b: Sequence[float], level: float = 0.95, seed: int = 0, n: int = N_RESAMPLES
) -> Interval:
    """``mean(a) - mean(b)`` for two independent groups of seeds, each resampled on its own."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    lo, hi = _interval((x, y), _diff_of_means, level, seed, n)
    return Interval(float(np.mean(x) - np.mean(y)), lo, hi, level)


def verdict(diff: Interval) -> str:
    """``holds`` (interval above 0), ``reversed`` (below 0) or ``tie`` (it contains 0)."""
    if diff.low > 0:
        return "holds"
    if diff.high < 0:
        return "reversed"
    return "tie"
