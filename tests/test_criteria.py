"""Return-to-sport criteria: LSI by its formula, MDC95 on data whose measurement noise is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation import limb_symmetry_index, minimal_detectable_change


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
