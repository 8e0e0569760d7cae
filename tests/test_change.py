"""The within-series change slope and correlation (estimation.change) on series whose change is known."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from estimation.change import change_agreement


def _series(count: int = 8, weeks: int = 6, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    true = 1000.0 * np.exp(rng.normal(0, 0.1, size=(count, weeks)) + np.linspace(0, 0.3, weeks))
    keys = np.repeat(np.arange(count), weeks)
    return true.ravel(), keys


def test_it_reads_slope_one_where_each_series_is_off_by_its_own_factor() -> None:
    true, keys = _series()
    # A factor constant within each series (a patient's bias) is no change: slope and r exactly 1.
    estimated = true * (1.0 + 0.1 * keys)
    found = change_agreement(estimated, true, list(keys))
    assert_allclose([found.slope, found.correlation], [1.0, 1.0], rtol=1e-12)
    assert found.series == 8 and found.tests == 48


def test_it_reads_the_power_of_a_shrunk_change() -> None:
    true, keys = _series()
    # log(estimate) = 0.6 log(true) + series constant: every deviation is read at 0.6 of its size.
    estimated = true**0.6 * 50.0
    found = change_agreement(estimated, true, list(keys))
    assert_allclose(found.slope, 0.6, rtol=1e-12)
    assert_allclose(found.slope_interval, (0.6, 0.6), atol=1e-9)


def test_its_interval_holds_the_true_slope_under_noise() -> None:
    true, keys = _series(count=40)
    rng = np.random.default_rng(7)
    estimated = true * np.exp(rng.normal(0, 0.05, true.size))
    found = change_agreement(estimated, true, list(keys))
    low, high = found.slope_interval
    # 40 series x 6 weeks at a noise of half the change's spread: the 95 % interval is about +-0.1 wide.
    assert low < 1.0 < high and high - low < 0.3
    assert 0.8 < found.correlation < 0.98


def test_it_leaves_out_series_too_short_to_have_a_change() -> None:
    true = np.array([100.0, 110.0, 120.0, 100.0, 130.0])
    assert change_agreement(true, true, ["a", "a", "a", "b", "b"], min_tests=3) is None


def test_it_refuses_pairs_that_do_not_agree_in_length() -> None:
    with pytest.raises(ValueError, match="must agree"):
        change_agreement([1.0, 2.0], [1.0], ["a", "a"])


def test_a_constant_truth_is_no_change_not_a_round_off_correlation() -> None:
    """Regression: equal weekly values left log deviations of 1e-16, read as a change (numpy warned on 0 / 0)."""
    weeks = 12
    series = ["left"] * weeks + ["right"] * weeks
    flat = [900.0] * weeks + [950.0] * weeks
    with np.errstate(all="raise"):
        assert change_agreement(flat, flat, series) is None
        true, keys = _series()
        agreement = change_agreement(np.full_like(true, 1000.0), true, keys)  # an estimate that never moves
    assert agreement.slope == pytest.approx(0.0, abs=1e-12) and agreement.correlation == 0.0
