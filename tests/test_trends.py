"""Trendlines: an analytic line, normalisation by each patient's maximum, weekly means."""

import numpy as np
import pytest

from estimation.trends import linear_trend, trend_document


def test_it_fits_an_exact_line() -> None:
    weeks = np.arange(1, 13)
    trend = linear_trend(weeks, 0.8 + 0.01 * weeks)
    assert trend.slope_per_week == pytest.approx(0.01, rel=1e-10)
    assert trend.intercept == pytest.approx(0.8, rel=1e-10)
    assert trend.r2 == pytest.approx(1.0, abs=1e-12)
    assert trend.increase_pct == pytest.approx(11.0, rel=1e-10)  # 100 * 0.01 * (12 - 1)


def test_it_has_no_trend_from_one_week_and_no_r2_for_flat_values() -> None:
    assert linear_trend(np.array([3, 3]), np.array([1.0, 2.0])) is None
    assert linear_trend(np.array([1, 2, 3]), np.array([1.0, 1.0, 1.0])).r2 is None


def test_it_normalises_each_patient_by_their_own_maximum_before_averaging() -> None:
    records = [("A", 1, 10.0), ("A", 2, 20.0), ("B", 1, 3.0), ("B", 2, 3.0)]
    doc = trend_document(records)
    assert doc["weeks"] == [1, 2]
    assert doc["mean"] == pytest.approx([(0.5 + 1.0) / 2, (1.0 + 1.0) / 2], rel=1e-12)
