"""Bootstrap intervals of few-seed results."""

from __future__ import annotations

import numpy as np
import pytest

from srlfd.stats import bootstrap_diff, bootstrap_mean, verdict


def test_bootstrap_mean_brackets_the_mean_and_is_reproducible():
    values = [0.2, 0.4, 0.5, 0.9, 1.0]
    ci = bootstrap_mean(values)
    assert ci.low < np.mean(values) < ci.high
    assert min(values) <= ci.low and ci.high <= max(values)
    assert bootstrap_mean(values) == ci  # seeded
    assert bootstrap_mean([0.7] * 5).low == pytest.approx(0.7)  # no spread, no interval


def test_difference_verdicts():
    assert verdict(bootstrap_diff([0.9, 0.95, 1.0], [0.1, 0.2, 0.15])) == "holds"
    assert verdict(bootstrap_diff([0.1, 0.2, 0.15], [0.9, 0.95, 1.0])) == "reversed"
    assert verdict(bootstrap_diff([0.2, 0.9, 0.5], [0.3, 0.8, 0.6])) == "tie"
    with pytest.raises(ValueError, match="at least one value"):
        bootstrap_mean([])


def test_iqm_ignores_the_outer_quartiles():
    from srlfd.stats import iqm

    assert iqm([0.0, 0.5, 0.6, 0.7, 1.0, 0.55, 0.65, 0.0]) == pytest.approx(np.mean([0.5, 0.55, 0.6, 0.65]))


def test_difference_with_one_seed_on_one_side_resamples_the_other():
    """A one-seed group (a study with its first run in) against a group of five: the one value is held fixed,
    the five are resampled (scipy refuses a one-value sample; this once raised ValueError)."""
    five = [0.5, 0.6, 0.7, 0.8, 0.9]
    d = bootstrap_diff([0.9], five)
    assert d.estimate == pytest.approx(0.2)
    assert 0.0 <= d.low < 0.2 < d.high <= 0.4
    assert bootstrap_diff([0.9], five) == d  # reproducible
    flipped = bootstrap_diff(five, [0.9])
    assert (flipped.low, flipped.high) == pytest.approx((-d.high, -d.low))
