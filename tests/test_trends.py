"""Trendlines: an analytic line, normalisation by each patient's maximum, weekly means."""

import numpy as np
import pytest

from estimation.trends import linear_trend, trend_document, trend_text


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


def test_flat_values_have_an_interval_of_no_change() -> None:
    # Regression: linregress gives a nan standard error for flat values, and the nan interval broke
    # the progress endpoint's JSON. They lie on their line exactly: the interval is [0, 0].
    assert linear_trend(np.array([1, 2, 3]), np.array([1.0, 1.0, 1.0])).increase_ci_pct == (0.0, 0.0)


def test_it_normalises_each_patient_by_their_own_maximum_before_averaging() -> None:
    records = [("A", 1, 10.0), ("A", 2, 20.0), ("B", 1, 3.0), ("B", 2, 3.0)]
    doc = trend_document(records)
    assert doc["weeks"] == [1, 2]
    assert doc["mean"] == pytest.approx([(0.5 + 1.0) / 2, (1.0 + 1.0) / 2], rel=1e-12)


class TestIncreaseInterval:
    def test_it_is_the_slope_plus_minus_students_t_times_its_standard_error(self) -> None:
        # Weeks 1-4, values 0, 0.01, 0.01, 0.03: Sxx = 5, slope = sum((w - 2.5) y) / Sxx = 0.009, the
        # slope's standard error sqrt(RSS / (n - 2) / Sxx), t(0.975, 2) = 4.302653 (tables), the
        # increase over weeks 1-4 is 300 x slope.
        weeks, values = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 0.01, 0.01, 0.03])
        slope = np.sum((weeks - 2.5) * values) / 5.0
        residuals = values - (values.mean() + slope * (weeks - 2.5))
        stderr = np.sqrt(np.sum(residuals**2) / 2 / 5.0)
        low, high = linear_trend(weeks, values).increase_ci_pct
        expected = 300.0 * (slope - 4.302653 * stderr), 300.0 * (slope + 4.302653 * stderr)
        assert (low, high) == pytest.approx(expected, rel=1e-6)  # t to seven digits

    def test_it_holds_the_true_increase_95_percent_of_the_time(self) -> None:
        # 4,000 seeded noisy lines of 6 weeks around a known slope: the interval holds the true
        # increase 95 % of the time, within 0.7 points (two binomial standard errors).
        rng = np.random.default_rng(3)
        weeks = np.arange(1.0, 7.0)
        held = 0
        for _ in range(4000):
            low, high = linear_trend(weeks, 0.7 + 0.02 * weeks + rng.normal(0, 0.05, 6)).increase_ci_pct
            held += low <= 100 * 0.02 * 5 <= high
        assert held / 4000 == pytest.approx(0.95, abs=0.007)

    def test_two_weeks_leave_no_interval_and_every_document_names_it(self) -> None:
        assert linear_trend(np.array([1.0, 2.0]), np.array([0.5, 0.6])).increase_ci_pct is None
        assert trend_document([("A", 1, 1.0)])["increase_ci_pct"] is None
        assert len(trend_document([("A", w, 1.0 + 0.1 * w) for w in (1, 2, 3)])["increase_ci_pct"]) == 2


def test_the_legend_states_the_increase_its_interval_and_r2() -> None:
    line = linear_trend(np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 0.01, 0.01, 0.03])).to_dict()
    low, high = line["increase_ci_pct"]
    assert trend_text(line) == f"+2.7 pp (95 % CI {low:+.1f} to {high:+.1f}), r² {line['r2']:.2f}"  # 300 x 0.009
    assert trend_text(line, r_squared="r2").endswith(f"r2 {line['r2']:.2f}")
    two_weeks = linear_trend(np.array([1.0, 2.0]), np.array([0.5, 0.6])).to_dict()
    assert trend_text(two_weeks) == "+10.0 pp, r² 1.00"
