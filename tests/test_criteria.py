"""Return-to-sport criteria: LSI by its formula, MDC95 on data whose noise is known, and the MDC band on the charts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation import limb_symmetry_index, lsi_interval, lsi_mdc95, minimal_detectable_change, threshold_status
from sessions.charts import lsi_figure, progress_figure


def test_the_lsi_is_involved_over_uninvolved() -> None:
    assert limb_symmetry_index(850.0, 1000.0) == pytest.approx(85.0, rel=1e-15)
    assert limb_symmetry_index(None, 1000.0) is None and limb_symmetry_index(850.0, 0.0) is None


def test_the_mdc_recovers_a_known_measurement_noise_under_a_training_trend() -> None:
    """300 subjects x 12 weeks, true levels and steady gains differ, noise sigma = 25 N.

    MDC95 = 1.96 x sqrt(2) x 25 = 69.3 N. With 3,000 degrees of freedom the SEM's sampling error is
    about 1/sqrt(2 x 3000) = 1.3 %; 5 % is four of those.
    """
    rng = np.random.default_rng(2018)
    weeks = np.arange(12)
    series = [rng.uniform(600, 1200) + rng.uniform(-5, 20) * weeks + rng.normal(0, 25.0, 12) for _ in range(300)]
    change = minimal_detectable_change(series)
    assert change.sem == pytest.approx(25.0, rel=0.05)
    assert change.mdc95 == pytest.approx(1.959963984540054 * math.sqrt(2) * 25.0, rel=0.05)
    assert (change.subjects, change.differences) == (300, 3300)


def test_the_mdc_needs_repeated_tests() -> None:
    assert minimal_detectable_change([[10.0, 11.0]]) is None  # one difference: no spread to measure
    assert minimal_detectable_change([]) is None


def _week(week: int, reps: float, best: float) -> dict:
    value = {"estimated": reps, "measured": None}
    normalised = {"estimated": reps / best, "measured": None}
    return {"week": week, "reps": value, "reps_normalized": normalised}


def test_the_chart_draws_changes_within_the_mdc_as_noise_and_rings_the_others() -> None:
    weeks = [_week(1, 10, 20), _week(2, 11, 20), _week(3, 14, 20), _week(4, 20, 20)]
    figure = progress_figure(weeks, {}, "reps_normalized", "Repetitions", mdc95=2.0)
    band = figure.layout["shapes"][0]
    assert (band["y0"], band["y1"]) == pytest.approx((0.5 - 0.1, 0.5 + 0.1))  # week 1's 10 of 20 +- 2 of 20
    ringed = next(t for t in figure.data if t["name"] == "change beyond the MDC95")
    assert ringed["x"] == [3, 4]  # +1 is noise; +4 and +10 are beyond 2
    assert "shapes" not in progress_figure(weeks, {}, "reps_normalized", "Repetitions").layout


def test_it_says_since_when_a_threshold_is_met_or_not() -> None:
    """The wording cannot be read as met today when the latest week is short."""
    relapsed = threshold_status({1: 80.0, 3: 92.0, 5: 95.0, 7: 85.0, 8: 88.0}, 90.0)
    assert (relapsed.met, relapsed.first_met_week, relapsed.since_week) == (False, 3, 7)
    assert relapsed.text == "first met in week 3, not met since week 7"
    recovered = threshold_status({1: 80.0, 2: 91.0, 3: 85.0, 4: 90.0, 5: 96.0}, 90.0)
    assert recovered.text == "met since week 4, first in week 2"  # exactly the threshold meets it
    assert threshold_status({1: 91.0, 2: 95.0}, 90.0).text == "met since week 1"
    assert threshold_status({1: 60.0, 2: 70.0}, 90.0).text == "not yet met"
    assert threshold_status({}, 90.0).text == "no week with both legs tested yet"


def test_the_lsi_interval_adds_the_legs_log_half_widths_in_quadrature() -> None:
    # Each leg +- 10 % in log (x exp(+-0.1)): the ratio's half-width is 0.1 sqrt(2).
    e = math.exp(0.1)
    low, high = lsi_interval(900.0, (900.0 / e, 900.0 * e), 1000.0, (1000.0 / e, 1000.0 * e))
    half = 0.1 * math.sqrt(2.0)
    assert (low, high) == pytest.approx((90.0 * math.exp(-half), 90.0 * math.exp(half)), rel=1e-12)
    assert lsi_interval(900.0, (0.0, 950.0), 1000.0, (950.0, 1050.0)) is None


def test_the_lsi_mdc_is_sqrt2_times_the_relative_mdc_on_simulated_legs() -> None:
    """Two legs, each with 5 % log-normal noise week to week: the LSI's MDC95 by simulation and by formula.

    20,000 pairs of weeks: the 95th percentile of |LSI change| has a sampling error under 1 %; 3 %
    also covers the formula's first-order approximation at 5 % noise.
    """
    rng = np.random.default_rng(38)
    sigma, lsi = 0.05, 80.0
    noise = rng.normal(0.0, sigma, (20_000, 4))
    week_a = lsi * np.exp(noise[:, 0] - noise[:, 1])
    week_b = lsi * np.exp(noise[:, 2] - noise[:, 3])
    simulated = float(np.quantile(np.abs(week_b - week_a), 0.95))
    relative_mdc95 = 1.959963984540054 * math.sqrt(2.0) * sigma  # one leg's MDC95 as a share of its value
    assert lsi_mdc95(lsi, relative_mdc95) == pytest.approx(simulated, rel=0.03)


def test_the_lsi_chart_draws_the_threshold_the_band_and_weeks_since_surgery() -> None:
    rows = [
        {"week": 1, "lsi_pct": 70.0, "interval": None},
        {"week": 2, "lsi_pct": 74.0, "interval": [70.0, 78.0]},
        {"week": 3, "lsi_pct": 92.0, "interval": None},
    ]
    figure = lsi_figure(rows, 90.0, "LSI", mdc95_share=0.1, since_surgery={1: 10, 2: 11, 3: 12})
    band = figure.layout["shapes"][0]
    half = math.sqrt(2.0) * 0.1 * 70.0  # 9.9 points
    assert (band["y0"], band["y1"]) == pytest.approx((70.0 - half, 70.0 + half), rel=1e-12)
    threshold = next(t for t in figure.data if t["name"] == "clinic's threshold 90 %")
    assert threshold["y"] == [90.0, 90.0] and threshold["x"] == [10, 12]
    assert next(t for t in figure.data if t["name"] == "change beyond the MDC95")["x"] == [12]
    assert figure.layout["xaxis"]["title"]["text"] == "weeks since surgery"
    unknown = lsi_figure(rows, 90.0, "LSI", since_surgery={1: 10})  # a week without a dated session
    assert unknown.layout["xaxis"]["title"]["text"] == "programme week" and "shapes" not in unknown.layout
