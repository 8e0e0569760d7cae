"""Return-to-sport criteria: LSI by its formula, MDC95 on data whose noise is known, and the MDC band on the charts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation import limb_symmetry_index, minimal_detectable_change
from sessions.charts import progress_figure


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
    band = figure.layout.shapes[0]
    assert (band.y0, band.y1) == pytest.approx((0.5 - 0.1, 0.5 + 0.1))  # week 1's 10 of 20 +- 2 of 20
    ringed = next(t for t in figure.data if t.name == "change beyond the MDC95")
    assert list(ringed.x) == [3, 4]  # +1 is noise; +4 and +10 are beyond 2
    assert not progress_figure(weeks, {}, "reps_normalized", "Repetitions").layout.shapes
